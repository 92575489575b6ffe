"""What is simulated is what runs: `slipd sim --daemon-config` (slipd.twin:
the daemon's Cycle in C++ between the sensor models and the plant) and the
daemon in lockstep against the virtual robot give the same figures on the
same scenario.

floor-c-rush (ice, peak mu 0.05; a 5 m line at 1 m/s, 1 m/s^2, 4 m/s^3 that
the floor cannot give), governor on. Measured: time to goal 7.819 s
simulated, 7.565 s in lockstep (3.4 %); overshoot 2.2 and 16.5 mm; mu_hat
0.052 and 0.063. With the estimator's one parameter set (issue 13, item 5)
the two runs agree less closely than before (0.2 %, mu_hat 0.054 both): on
ice the held peak of the observed friction rides on the plant's +-0.2 N m
wheel disturbance (+-24 % of ice's 0.05), so which moment the last slide
ends at sets mu_hat, and the two runs' noise draws end it at different
moments. The bounds below are the measured spread with some margin.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from hil.lockstep import lockstep_rig
from slipd import config, scenarios, twin
from slipd.metrics import GOAL_SPEED_MPS, GOAL_TOLERANCE_M
from slipd.safety import State

SCENARIO = "floor-c-rush"
SLIPD = str(Path(sys.executable).parent / "slipd")


def _spec(sc: scenarios.Scenario) -> dict:
    lim = scenarios.RUSH_LIMITS  # the rush scenarios' profile
    return {"type": "line", "length_m": sc.trajectory.path.length_m, "v_max_mps": lim.v_max,
            "a_max_mps2": lim.a_max, "d_max_mps2": lim.d_max, "j_max_mps3": lim.j_max}


def _lockstep(sc: scenarios.Scenario) -> dict:
    goal = sc.goal_xy_m
    with lockstep_rig("floor-c", seed=sc.sensors.seed,
                      sections={"governor": {"enabled": True},
                                "state": {"restore_weights": False}}) as ls:
        ls.wait_ready()
        ls.sup.start(_spec(sc))
        ls.wait_state(State.RUNNING, 1.0)
        t0 = ls.t_s - ls.dt_s  # the first RUNNING cycle is the reference's t = 0
        reached = None
        x_max = -math.inf
        while ls.sup.state in (State.RUNNING, State.STOPPING):
            ls.step()
            tr = ls.robot.truth()
            x_max = max(x_max, tr["x_m"])
            if reached is None and math.hypot(tr["x_m"] - goal[0], tr["y_m"] - goal[1]) < \
                    GOAL_TOLERANCE_M and abs(tr["v_mps"]) < GOAL_SPEED_MPS:
                reached = ls.t_s - t0
            assert ls.t_s - t0 < 30.0, "no end"
        assert ls.sup.fault is None, ls.sup.fault
        return {"time_to_goal": reached, "overshoot": x_max - goal[0],
                "mu_hat_final": min(ls.sup.status()["traction"]["mu_hat"])}


def test_simulation_and_lockstep_agree_on_the_rush_on_ice():
    sc = scenarios.build(SCENARIO)
    cfg = config.from_dict({"governor": {"enabled": True}})
    sim = twin.run_daemon_scenario(sc, cfg).metrics
    hil = _lockstep(sc)
    print(f"sim {sim['time_to_goal']:.3f} s, lockstep {hil['time_to_goal']:.3f} s; overshoot "
          f"{sim['overshoot']:.4f} / {hil['overshoot']:.4f} m; mu_hat {sim['mu_hat_final']:.4f} / "
          f"{hil['mu_hat_final']:.4f}")
    assert hil["time_to_goal"] is not None
    assert sim["time_to_goal"] == pytest.approx(hil["time_to_goal"], rel=0.05)
    assert sim["overshoot"] < 0.02 and hil["overshoot"] < 0.02
    assert sim["mu_hat_final"] == pytest.approx(hil["mu_hat_final"], rel=0.25)
    for run in (sim, hil):  # both within 30 % of the ice's peak
        assert abs(run["mu_hat_final"] / 0.05 - 1.0) < 0.3


def test_daemon_scenario_takes_the_daemons_view():
    cfg = config.from_dict({"controller": {"gains": {"kv": 33}}})
    sc = twin.daemon_scenario(SCENARIO, cfg)
    assert list(sc.gains.kv) == [33.0, 33.0]
    assert sc.sensors.position_noise_m == twin.VIRTUAL_ROBOT_FIX_NOISE_M
    assert sc.sensors.position_period_steps == 50  # 20 Hz at 1 kHz
    assert sc.sensors.delay_steps == 1
    with pytest.raises(ValueError, match="500 Hz"):
        twin.daemon_scenario(SCENARIO, config.from_dict({"loop": {"rate_hz": 500}}))


def test_sim_cli_daemon_config(tmp_path):
    out = tmp_path / "sim.json"
    p = subprocess.run([SLIPD, "sim", "--scenario", SCENARIO, "--daemon-config", "--json",
                        str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "daemon's configuration" in p.stdout
    doc = json.loads(out.read_text())
    assert doc["governor"] is True and doc["results"]["nn"]["overshoot"] < 0.02
    bad = subprocess.run([SLIPD, "sim", "--daemon-config", str(tmp_path / "missing.toml")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr
