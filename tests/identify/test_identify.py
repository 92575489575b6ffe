"""slipd identify in lockstep against a virtual robot whose plant is off the
configuration (wheel inertia x0.4, mass x1.3, Coulomb friction x2), and its
refusals.

Measured (seed 1, odrive, the shortened excitation this test runs,
repeats=1): see the asserts' bounds; the full excitation (repeats=2,
``slipd identify --lockstep``) on the same plant: wheel inertia 0.3 %, mass
0.5 %, yaw inertia 1.6 %, wheel friction within 22 %.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.lockstep import lockstep_rig
from slipd.excitation import COLUMNS
from slipd.identify import IdentifyRefused, fit_wheels, identify_lockstep
from slipd.supervisor import CommandError

MASS = 69.263 * 1.3
YAW_INERTIA = 4.729
WHEEL_INERTIA = 0.05 * 0.4
VISCOUS, COULOMB = 0.01, 0.05 * 2


def test_identify_off_plant_lockstep() -> None:
    result, cfg = identify_lockstep(["wheel_inertia=x0.4", "mass=x1.3", "coulomb=x2"],
                                    repeats=1)
    v = {p.name: p for p in result.parameters}

    def rel(name: str, truth: float) -> float:
        return abs(v[name].value - truth) / truth

    for side in ("left", "right"):
        assert rel(f"wheel_inertia_{side}", WHEEL_INERTIA) <= 0.10
        assert rel(f"wheel_viscous_{side}", VISCOUS) <= 0.25
        assert rel(f"wheel_coulomb_{side}", COULOMB) <= 0.25
    assert rel("mass", MASS) <= 0.10
    assert rel("yaw_inertia", YAW_INERTIA) <= 0.10
    # the interval covers the truth for the well-excited parameters
    assert abs(v["mass"].value - MASS) <= 3 * v["mass"].ci95
    frag = result.toml_fragment(cfg)
    assert frag.startswith("[robot]")
    import tomllib

    robot = tomllib.loads(frag)["robot"]
    assert robot["mass_kg"] == pytest.approx(v["mass"].value, rel=1e-5)
    assert robot["track_m"] == cfg.robot.track_m  # not identified: as configured
    from slipd import config

    config.from_dict({"robot": robot})  # a valid [robot] section


def test_excitation_refused_unless_idle() -> None:
    from slipd.excitation import Excitation, ExcitationLimits

    with lockstep_rig("floor-a") as ls:
        cfg = ls.sup.cfg
        ex = Excitation("body", cfg.robot_params(), ExcitationLimits.from_config(cfg),
                        cfg.loop.rate_hz)
        with pytest.raises(CommandError):  # drives not heard from yet: cannot arm
            ls.sup.excite(ex)
        ls.wait_ready()
        ls.sup.start({"type": "line", "length_m": 0.5})
        ls.run_for(0.3)
        with pytest.raises(CommandError, match="state is"):
            ls.sup.excite(ex)


def test_excitation_stop_brakes_to_rest() -> None:
    from slipd.excitation import Excitation, ExcitationLimits
    from slipd.safety import State

    with lockstep_rig("floor-a") as ls:
        cfg = ls.sup.cfg
        ex = Excitation("body", cfg.robot_params(), ExcitationLimits.from_config(cfg),
                        cfg.loop.rate_hz)
        ls.wait_ready()
        ls.sup.excite(ex)
        ls.run_for(1.5)
        assert ls.sup.state is State.RUNNING and ls.sup.loop.telemetry.mode == "identify"
        ls.sup.stop()
        ls.wait_state(State.IDLE, 3.0)
        assert abs(ls.robot.truth()["v_mps"]) < 0.02
        assert ex.samples().shape[0] > 1000


def _samples(n: int, tau: np.ndarray, nu: np.ndarray) -> np.ndarray:
    s = np.zeros((n, len(COLUMNS)))
    s[:, 0] = np.arange(n) * 1e-3
    s[:, 1] = s[:, 2] = tau
    s[:, 3] = s[:, 4] = nu
    return s


def test_refuses_too_short_and_too_small() -> None:
    with pytest.raises(IdentifyRefused, match="too short"):
        fit_wheels(_samples(500, np.zeros(500), np.zeros(500)), 0.0625, 1000.0)
    n = 5000
    # Wheels standing still under a torque: nothing to fit.
    with pytest.raises(IdentifyRefused, match="excitation too small"):
        fit_wheels(_samples(n, np.full(n, 0.5), np.zeros(n)), 0.0625, 1000.0)
    # A pure sine of speed: inertia and Coulomb separate, but the torque is
    # noise the speeds do not explain.
    t = np.arange(n) * 1e-3
    rng = np.random.default_rng(1)
    with pytest.raises(IdentifyRefused, match="inconsistent|too small"):
        fit_wheels(_samples(n, rng.normal(0, 1.0, n), 0.2 * np.sin(2 * math.pi * 3 * t)),
                   0.0625, 1000.0)


def test_cli_refuses_plant_without_lockstep(capsys: pytest.CaptureFixture[str]) -> None:
    from slipd.cli import main

    rc = main(["identify", "--stage", "wheels", "--plant", "mass=39"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--lockstep" in err[0]
