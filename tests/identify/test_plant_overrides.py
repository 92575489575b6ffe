"""Plant overrides (slipd.plant_overrides): the virtual robot's plant off
the daemon's configuration, with one-line errors for bad input."""

from __future__ import annotations

import pytest

from hil.lockstep import lockstep_rig
from slipd import scenarios
from slipd.plant_overrides import parse_plant_overrides


def test_values_factors_and_aliases() -> None:
    o = parse_plant_overrides(["wheel_inertia=0.02", "mass=x1.3", "coulomb=x2",
                               "tyre_stiffness=x0.5", "latency_s=0.002"])
    p = o.plant_params("floor-a")
    base = scenarios.traction_plant_params(scenarios.floor_by_name("floor-a"))
    assert p.robot.wheel_inertia_kg_m2 == pytest.approx(0.02)
    assert p.robot.mass_kg == pytest.approx(1.3 * base.robot.mass_kg)
    assert p.wheel_coulomb_nm == pytest.approx(2 * base.wheel_coulomb_nm)
    # half the tread stiffness: twice the relaxation length
    assert p.relaxation_length_m == pytest.approx(2 * base.relaxation_length_m)
    assert p.robot.yaw_inertia_kg_m2 == base.robot.yaw_inertia_kg_m2  # untouched
    assert o.latency_steps(1000.0) == 2
    kw = o.robot_kwargs("floor-a", 1000.0)
    assert kw["sensor_params"].delay_steps == 2
    assert "mass_kg x1.3" in o.describe()
    assert not parse_plant_overrides([])
    assert parse_plant_overrides({"mass": "x0.77"}).factors == {"mass_kg": 0.77}


@pytest.mark.parametrize("item, words", [
    ("foo=1", "unknown plant parameter 'foo'"),
    ("mass", "expected NAME=VALUE"),
    ("mass=-3", "mass_kg must be > 0 kg"),
    ("mass=heavy", "is not a number"),
    ("mass=inf", "must be finite"),
    ("wheel_viscous_nms=-0.1", "must be >= 0"),
    ("driven_load_share=1.5", "(0, 1]"),
    ("tyre_stiffness=0.5", "is a factor"),
    ("mass=x0", "factor must be in"),
    ("latency_s=x2", "seconds, not a factor"),
])
def test_bad_input_one_line(item: str, words: str) -> None:
    with pytest.raises(ValueError) as info:
        parse_plant_overrides([item])
    msg = str(info.value)
    assert words in msg and "\n" not in msg and msg.startswith(f"--plant {item}")


def test_twice_refused() -> None:
    with pytest.raises(ValueError, match="given twice"):
        parse_plant_overrides(["mass=39", "mass_kg=40"])


def test_lockstep_rig_plant_differs_from_config() -> None:
    with lockstep_rig("floor-a", plant=["wheel_inertia=x0.4", "mass=x1.3"]) as ls:
        plant = ls.robot.plant_params
        assert plant.robot.wheel_inertia_kg_m2 == pytest.approx(0.02)
        assert plant.robot.mass_kg == pytest.approx(1.3 * 69.263)
        # the daemon's configuration is untouched
        assert ls.sup.cfg.robot.wheel_inertia_kg_m2 == 0.05
        assert ls.sup.cfg.robot.mass_kg == 69.263


def test_virtual_robot_cli_refuses_bad_plant(capsys: pytest.CaptureFixture[str]) -> None:
    from slipd.cli import main

    rc = main(["virtual-robot", "--can-interface", "virtual", "--can-channel", "vr-bad",
               "--plant", "mass=-1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "mass_kg must be > 0" in err[0]
