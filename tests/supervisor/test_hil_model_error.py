"""Issue 13's model-error scenarios in lockstep HIL: the daemon (its
configuration; the virtual robot's sensors: 5 mm position fixes at 20 Hz,
8192 CPR behind 20:1, IMU noise) against a virtual robot whose plant differs
from the daemon's [robot]. The true pose against the loop's reference every
10 ms (as conftest.Rig.drive_and_measure), in simulated time: the same figures
on any machine.

Measured (RMS / max true position error, 3 m line at 1 m/s, 1 m/s^2, dry
floor unless said otherwise):

* no model error, nn: 2.27 / 4.68 mm; nn-residual 1.85 / 3.26 mm (the floor
  these sensors set: the fixes' noise goes into the pose the loop tracks);
* radius-error (the plant's wheel radii 3 % under [robot]), nn: 11.18 /
  16.66 mm without the kinematic compensation, 2.76 / 6.20 mm with
  [compensation] enabled (nn-residual 2.79 / 6.62 mm);
* payload (the plant's mass and yaw inertia +30 %): nn 2.49 mm, ct 2.29 mm,
  nn-residual 1.89 mm RMS (0.83x the better of the two; 0.30x in slipd sim);
* ice-patch (ice at x in [2, 3] m, governor on), seeds 1-5: ct 38.2-50.1 mm
  (mean 43.9), nn-residual 37.2-50.1 mm (mean 43.3), nn mean 43.4 mm RMS.
"""

from __future__ import annotations

import math

from slipd import scenarios
from slipd.lockstep import lockstep_rig
from slipd.safety import State

LINE = {"type": "line", "length_m": 3.0}
SAMPLE_PERIOD_S = 0.01


def radius_error_robot() -> dict:
    return {"wheel_radius_m": scenarios.radius_error_robot().wheel_radius_m}


def payload_robot() -> dict:
    p = scenarios.traction_plant_params(scenarios.floor_by_name("floor-a"))
    p.robot = scenarios.payload_robot()
    return {"plant_params": p}


def drive(floor: str, kind: str, robot_kwargs: dict | None = None,
          compensation: bool = False, seed: int = 1) -> dict[str, float]:
    """LINE in lockstep; every controller compared on the same seed (the
    same sensor noise). The true position error against the loop's
    reference every 10 ms while the plan runs, as conftest's
    Rig.drive_and_measure. The governor's probing is off: it reshapes the
    reference where the floor changes, and these tests compare the
    controllers on one reference (tests/supervisor/test_hil_ice_tail.py
    tests probing)."""
    with lockstep_rig(floor, seed=seed, robot_kwargs=robot_kwargs,
                      sections={"controller": {"kind": kind},
                                "compensation": {"enabled": compensation},
                                "governor": {"probing": False}}) as ls:
        sup = ls.sup
        ls.wait_ready()
        sup.start(LINE)
        ls.run_until(lambda: sup.state is State.RUNNING, 5.0, "running")
        t_end = ls.clock() + 30.0
        errs = []
        while sup.state in (State.RUNNING, State.STOPPING, State.ARMING):
            tel, tr = sup.loop.telemetry, ls.robot.truth()
            errs.append(math.hypot(tr["x_m"] - tel.ref_x_m, tr["y_m"] - tel.ref_y_m))
            ls.run_for(SAMPLE_PERIOD_S)
            assert ls.clock() < t_end, "the line did not end"
        assert sup.fault is None, sup.fault
        tr, tel = ls.robot.truth(), sup.loop.telemetry
        return {"rms_error_m": math.sqrt(sum(e * e for e in errs) / len(errs)),
                "max_error_m": max(errs),
                "final_error_m": math.hypot(tr["x_m"] - tel.ref_x_m, tr["y_m"] - tel.ref_y_m)}


def test_radius_error_compensated_in_lockstep(record_property):
    off = drive("floor-a", "nn", radius_error_robot())
    on = drive("floor-a", "nn", radius_error_robot(), compensation=True)
    record_property("tracking", {"off": off, "on": on})
    print(f"radius-error nn: off {off}, on {on}")
    assert off["rms_error_m"] >= 0.009, off        # the lag of a 3 % steady slip
    assert on["rms_error_m"] <= 0.0035, on         # 11.18 -> 2.76 mm
    assert on["rms_error_m"] <= 0.3 * off["rms_error_m"]
    assert on["max_error_m"] <= 0.008 and on["final_error_m"] <= 0.003, on


def test_payload_nn_residual_in_lockstep(record_property):
    rms = {k: drive("floor-a", k, payload_robot())["rms_error_m"]
           for k in ("nn", "ct", "nn-residual")}
    record_property("rms", rms)
    print(f"payload: {rms}")
    assert rms["nn-residual"] <= 0.85 * min(rms["nn"], rms["ct"]), rms   # measured 0.83x


def test_ice_patch_nn_residual_not_worse_than_ct_in_lockstep(record_property):
    for seed in (1, 3):
        rms = {k: drive("ice-patch", k, seed=seed)["rms_error_m"] for k in ("ct", "nn-residual")}
        record_property(f"rms_seed{seed}", rms)
        # measured 38.2 / 37.2 mm (seed 1), 42.5 / 42.0 mm (seed 3): the
        # wheels spin up on the strip
        assert rms["nn-residual"] <= rms["ct"] <= 0.05, rms
