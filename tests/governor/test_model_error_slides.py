"""The traction estimator's slide test on a robot the model does not match:
the plant's reflected wheel inertia x0.4 and x2.5, its mass (and yaw
inertia) x0.7 and x1.3 against the configuration the estimator is given, one
factor at a time, through the daemon's period in C++ (simulated time).

A wheel inertia or a mass below the configured one puts force into the
estimator's body side that is not there: its speed estimate trails the robot
while it accelerates, which read as a pushing slip. Measured on
``dry-trapezoid`` (5 m at 1 m/s, 3 m/s^2 without a jerk limit, governed)
with the plant's wheel inertia 0.02 kg m^2 against the configured 0.05:
without the model tolerance (``slide_inertia_error`` = ``slide_mass_error``
= 0, the former test) 38 cycles flagged sliding and mu_hat_final 0.60 on a
1.17 floor; with the plant's mass x0.7, 428 cycles and mu_hat 0.15. With the
tolerance (0.6 and 0.3): no slide in any of the four cases, mu_hat stays at
the prior. The same with the virtual robot's sensors (5 mm fixes at 10 Hz,
the slowest correction) on the 3 m/s^2 trapezoid.

Real slides are still found: the rush on ice (``floor-c-rush``, 1 m/s^2 on a
floor giving ~0.39) flags its first slide within 0.35-0.55 s with each of the
four plants (0.38 s matched); tests/governor/test_estimator_params.py keeps
the survey's targets on snow and ice.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from slipd import SURFACES, Floor, TractionPlant, scenarios, trajectory
from slipd.simulation import estimator_params_for, run_cycle

DRY_PEAK = SURFACES["dry"].peak_mu
PLANTS = {  # (wheel inertia factor, mass and yaw inertia factor)
    "inertia-x0.4": (0.4, 1.0),
    "inertia-x2.5": (2.5, 1.0),
    "mass-x0.7": (1.0, 0.7),
    "mass-x1.3": (1.0, 1.3),
}


def _plant_robot(inertia_factor: float, mass_factor: float):
    r = scenarios.paper_robot(scenarios.WHEEL_INERTIA_KG_M2)
    r.wheel_inertia_kg_m2 *= inertia_factor
    r.mass_kg *= mass_factor
    r.yaw_inertia_kg_m2 *= mass_factor
    return r


def _with_plant(sc: scenarios.Scenario, floor: str, factors: tuple[float, float]):
    """``sc`` with its plant's robot off the configured one by ``factors``
    (the controller and the estimators keep the configured model)."""
    robot = _plant_robot(*factors)

    def make_plant():
        p = scenarios.traction_plant_params(scenarios.floor_by_name(floor))
        p.robot = robot
        return TractionPlant(p)

    return dataclasses.replace(sc, make_plant=make_plant)


def _flags(hist) -> int:
    return int((np.asarray(hist["sliding"]) > 0.5).any(axis=1).sum())


@pytest.mark.parametrize("plant", list(PLANTS))
def test_dry_trapezoid_shows_no_slide_with_the_model_off(plant):
    sc = _with_plant(scenarios.build("dry-trapezoid"), "floor-a", PLANTS[plant])
    res = run_cycle(sc, "nn", governor=True)
    assert _flags(res.history) == 0, plant
    assert res.metrics["mu_hat_final"] / DRY_PEAK >= 0.8
    assert np.asarray(res.history["mu_hat"]).min() / DRY_PEAK >= 0.8


@pytest.mark.parametrize("plant", [*PLANTS, "matched"])
def test_the_probe_costs_little_with_the_model_off(plant):
    # The governor's probe reads the grip the floor shows; a model whose force
    # balance is off by a gain (here a lighter or heavier plant) read it short
    # (the governor held back: +17 % time with the mass x0.7) or long. The
    # estimator learns that gain from the fixes while grip holds and applies
    # it to the grip shown, so the probe costs what it costs when matched.
    factors = PLANTS.get(plant, (1.0, 1.0))
    sc = _with_plant(scenarios.build("dry-trapezoid"), "floor-a", factors)
    duration_s = sc.reference.shape[0] * sc.dt_s + 3.0
    governed = run_cycle(sc, "nn", governor=True, duration_s=duration_s)
    ungoverned = run_cycle(sc, "nn", governor=False, duration_s=duration_s)
    cost = governed.metrics["time_to_goal"] / ungoverned.metrics["time_to_goal"]
    assert cost <= 1.03, (plant, cost)
    assert _flags(governed.history) == 0, plant


@pytest.mark.parametrize("plant", list(PLANTS))
def test_slow_fixes_and_a_steep_trapezoid_show_no_slide(plant):
    # The virtual robot's sensors with 5 mm fixes at 10 Hz: the along-track
    # observer corrects slowest, so a model error moves its speed most.
    from slipd.scenarios import virtual_robot_sensor_params

    limits = trajectory.MotionLimits(1.0, 3.0, 3.0, math.inf)
    sc = scenarios._traction("dry-10hz", "dry, 3 m at 1 m/s, 3 m/s^2, 10 Hz fixes",
                             Floor(SURFACES["dry"]), 3.0, limits, seed=3,
                             plant_robot=_plant_robot(*PLANTS[plant]))
    s = virtual_robot_sensor_params()
    s.position_noise_m = 0.005
    s.position_period_steps = 100
    s.delay_steps = 1
    s.seed = 3
    res = run_cycle(dataclasses.replace(sc, sensors=s), "nn", governor=False)
    assert _flags(res.history) == 0, plant
    assert res.metrics["mu_hat_final"] / DRY_PEAK >= 0.8


def test_without_the_tolerance_a_light_wheel_reads_as_ice():
    # What the tolerance is for: the former test on the same run.
    sc = _with_plant(scenarios.build("dry-trapezoid"), "floor-a", PLANTS["inertia-x0.4"])
    params = estimator_params_for(sc, slide_inertia_error=0.0, slide_mass_error=0.0)
    res = run_cycle(sc, "nn", governor=True, estimator_params=params)
    assert _flags(res.history) > 0
    assert res.metrics["mu_hat_final"] / DRY_PEAK < 0.8


@pytest.mark.parametrize("plant", list(PLANTS))
def test_real_slides_on_ice_are_still_found(plant):
    sc = _with_plant(scenarios.build("floor-c-rush"), "floor-c", PLANTS[plant])
    res = run_cycle(sc, "nn", governor=False, duration_s=3.0)
    flagged = (np.asarray(res.history["sliding"]) > 0.5).any(axis=1)
    assert flagged.any(), plant
    assert res.history["t"][np.argmax(flagged)] <= 0.6
    # ... and mu_hat has left the prior for the ice (peak ~0.05).
    assert res.metrics["mu_hat_final"] < 0.2
