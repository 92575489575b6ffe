"""The slide test with the virtual robot's plant off the daemon's [robot],
lockstep HIL (the daemon's configuration and estimator parameters, 5 mm
fixes at 20 Hz): 5 m at 1 m/s on a dry floor, 3 m/s^2 without a jerk limit,
governed. Measured (slide cycles, least mu_hat, time to goal governed /
ungoverned): matched 0, 1.20, 1.024; wheel inertia x0.4 0, 1.20, 1.049;
x2.5 0, 1.20, 1.017; mass x0.7 0, 1.20, 1.205; x1.3 0, 1.20, 1.019. (The
time lost with a lighter plant is the probes': the grip they show is read
through the configured mass and inertia, below what the stop needs.)
"""

from __future__ import annotations

import pytest

from hil.lockstep import lockstep_rig
from slipd import scenarios
from slipd.safety import State

TRAPEZOID = {"type": "line", "length_m": 5.0, "v_max_mps": 1.0, "a_max_mps2": 3.0,
             "d_max_mps2": 3.0}
LIMITS = {"a_max_mps2": 3.0, "d_max_mps2": 3.0, "j_max_mps3": 0.0}  # 0: trapezoid


def _plant(inertia_factor: float, mass_factor: float):
    p = scenarios.traction_plant_params(scenarios.floor_by_name("floor-a"))
    r = scenarios.paper_robot(scenarios.WHEEL_INERTIA_KG_M2)
    r.wheel_inertia_kg_m2 *= inertia_factor
    r.mass_kg *= mass_factor
    r.yaw_inertia_kg_m2 *= mass_factor
    p.robot = r
    return p


@pytest.mark.parametrize("factors", [(0.4, 1.0), (1.0, 0.7)], ids=["inertia-x0.4", "mass-x0.7"])
def test_no_slide_on_a_dry_trapezoid_with_a_lighter_plant(factors):
    with lockstep_rig("floor-a", seed=1, sections={"limits": LIMITS},
                      robot_kwargs={"plant_params": _plant(*factors)}) as ls:
        sup = ls.sup
        ls.wait_ready()
        sup.start(TRAPEZOID)
        ls.run_until(lambda: sup.state is State.RUNNING, 5.0, "running")
        slides0 = sup.loop.telemetry.slide_cycles
        mu_min = 9.0
        while sup.state in (State.RUNNING, State.STOPPING, State.ARMING):
            tel = sup.loop.telemetry
            mu_min = min(mu_min, tel.mu_hat_l, tel.mu_hat_r)
            ls.run_for(0.01)
        assert sup.fault is None, sup.fault
        assert sup.loop.telemetry.slide_cycles == slides0
        assert mu_min / 1.17 >= 0.8
        assert ls.robot.truth()["x_m"] == pytest.approx(5.0, abs=0.03)
