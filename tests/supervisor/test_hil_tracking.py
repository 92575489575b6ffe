"""Tracking against the virtual robot (in process, python-can `virtual` bus):
a line and a circle on each floor, driven in lockstep (one simulated clock:
the same figures on any machine), the true pose (VirtualRobot.truth)
compared with the loop's reference every 10 ms. A wall-clock test checks
the one receive path (the loop's poll; no receive thread).

Bounds (true position error against the reference), about 1.5-2x the
lockstep figures (which are the same on every machine):

============  ==========================  ============  ==============
floor         motion                      max error     final error
============  ==========================  ============  ==============
floor-a/b     2 m line, 1 m/s, 1 m/s^2    < 0.008 m     < 0.004 m
floor-c (ice) 1 m line, 0.5 m/s, 0.3 m/s^2 < 0.006 m    < 0.003 m
ice-patch     3 m line across the strip   < 0.2 m       < 0.010 m
floor-a/b,    half circle r = 0.8 m,      < 0.006 m     < 0.004 m
ice-patch     0.5 m/s
floor-c (ice) the same half circle        < 0.09 m      < 0.005 m
============  ==========================  ============  ==============

Each runs on the virtual ODrives and on the virtual CiA 402 nodes (the
``protocol`` fixture) with the same bounds.

Measured in lockstep (the daemon's defaults: governor on, the loop draining
the bus), ODrive (CiA 402 within 0.1 mm unless given): line max / final error
floor-a 5.4 / 2.3 mm, floor-b 5.5 / 2.3 mm, floor-c 3.8 / 1.5 mm, ice-patch
134 / 3.2 mm (CiA 402 127 / 3.4; the wheels spin up on the strip at 1 m/s);
circle floor-a, floor-b and ice-patch 3.5 / 2.0 mm, floor-c 57 / 1.2 mm
(lateral slip on ice).
"""

from __future__ import annotations

import math

import can
import pytest

from firmware_io.odrive.codec import AxisState
from hil.lockstep import lockstep_rig
from slipd.safety import State

LINES = {
    "floor-a": ({"type": "line", "length_m": 2.0}, 0.008, 0.004),
    "floor-b": ({"type": "line", "length_m": 2.0}, 0.008, 0.004),
    "floor-c": ({"type": "line", "length_m": 1.0, "v_max_mps": 0.5, "a_max_mps2": 0.3,
                 "d_max_mps2": 0.3}, 0.006, 0.003),
    # The stop is on the strip's far edge after the robot has slid past the
    # slowed reference: where it comes to rest varies with the noise draws.
    # Final error, seeds 1-4, both protocols (lockstep): 2.4-5.5 mm, mean
    # 4.1 mm (odrive 3.2 / 5.1 / 2.4 / 5.1, cia402 3.4 / 5.0 / 3.2 / 5.5)
    # since the body's speed counts for "at rest" as well as the wheels'
    # (limits.stop_body_speed_max_mps); 2.4-22.6 mm, mean 7.2 mm, before,
    # when a wheel standing on the ice ended the stop while the body slid
    # back (test_ice_patch_stop_ends_at_rest). Seeds 5-12 give 2.7-12.2 mm,
    # mean 6.3 mm: the largest (seed 7) is a lateral offset at rest.
    "ice-patch": ({"type": "line", "length_m": 3.0}, 0.2, 0.010),
}
CIRCLE_BOUNDS = {"floor-c": (0.09, 0.005)}  # (max, final) [m]; others: 0.006, 0.004
CIRCLE = {"type": "circle", "radius_m": 0.8, "turns": 0.5, "v_max_mps": 0.5,
          "a_max_mps2": 0.3, "d_max_mps2": 0.3, "a_lat_max_mps2": 0.3}


# A CiA 402 drive arms in 3 ms (it answers every SYNC), an ODrive at its next
# heartbeat (~0.1 s); [drives] arm_settle_s (0.1 s at zero torque) gives the
# estimators, reset at arming, the same time at rest on both, so floor-c's
# line holds one bound (tests/supervisor/test_cia402.py).
def _line_cases() -> list:
    return [pytest.param(floor, proto, id=f"{floor}-{proto}")
            for floor in LINES for proto in ("odrive", "cia402")]


@pytest.mark.parametrize(("floor", "protocol"), _line_cases())
def test_line(make_rig, wait_until, floor, record_property, protocol):
    spec, max_bound, final_bound = LINES[floor]
    rig = make_rig(floor, protocol=protocol)
    m = rig.drive_and_measure(spec)
    record_property("tracking", m)
    print(f"{protocol} {floor} line: {m}")
    assert rig.sup.fault is None, rig.sup.fault
    assert m["max_error_m"] < max_bound, m
    assert m["final_error_m"] < final_bound, m
    assert rig.sup.status()["state"] == "idle"
    # the drives themselves are idle with zero torque (the disarm the daemon
    # sent in its last cycle reaches them in the robot's next step)
    wait_until(lambda: all(d.state().axis_state == AxisState.IDLE and d.torque_command() == 0.0
                           for d in rig.robot.drives), 0.002, what="drives idle, torque 0")
    wait_until(lambda: all(d["status"] == "disarmed" for d in rig.sup.status()["drives"]), 2.0,
               what="host sees the drives disarmed")


# Noise draws with which the ice-patch line's stop ended, while only the
# wheels counted, with the robot sliding back off the strip's far edge (true
# speed -0.075 and -0.066 m/s, 7.8 and 12.4 mm travelled in the 0.3 s the
# wheels "stood", final error 22.4 and 26.1 mm); with the body counted too:
# +0.002 and +0.005 m/s, 0.2 and 0.6 mm, 5.0 and 5.8 mm, after holding the
# final pose 1.9 and 2.1 s instead of 0.3 and 0.4 s.
ICE_SLIDES = [pytest.param(2, "cia402", id="seed2-cia402"),
              pytest.param(5, "cia402", id="seed5-cia402")]


@pytest.mark.parametrize(("seed", "protocol"), ICE_SLIDES)
def test_ice_patch_stop_ends_at_rest(seed, protocol):
    """At the end of the ice-patch line a wheel can stand on the ice while
    the body slides (the controller's torque at the goal exceeds what the
    ice holds): the stop ends "at rest" only once the body's speed (the
    traction observer's, from the position fixes) is below
    limits.stop_body_speed_max_mps too. Checked against the truth when the
    loop reports the stop finished: the robot's true speed is below that
    limit and it stayed put over the stop_settle_s the loop judged. (Not
    the second after: the drives are idle then and the virtual robot's
    wheel disturbance, 0.2 N m sin 2t, rolls any idle robot 15-20 mm a
    second, on the dry floor too.)"""
    spec = LINES["ice-patch"][0]
    with lockstep_rig("ice-patch", seed=seed, protocol=protocol) as ls:
        sup = ls.sup
        lim = sup.cfg.limits
        ls.wait_ready(5.0)
        sup.start(spec)
        ls.wait_state(State.STOPPING, 20.0)
        t0 = ls.t_s
        track = []
        while sup.state is State.STOPPING:
            assert ls.t_s - t0 < sup.cfg.stop.max_duration_s + 0.1, "the stop did not end"
            ls.step(1)
            tr = ls.robot.truth()
            track.append((ls.t_s, tr["x_m"], tr["y_m"], tr["v_mps"]))
        t_end, x_end, y_end, v_end = track[-1]
        tel = sup.loop.telemetry
        final_m = math.hypot(x_end - tel.ref_x_m, y_end - tel.ref_y_m)
        moved_m = max(math.hypot(x - x_end, y - y_end)
                      for t, x, y, _ in track if t >= t_end - lim.stop_settle_s - 1e-9)
        print(f"{protocol} seed {seed}: at rest after {t_end - t0:.2f} s, true speed "
              f"{v_end:+.4f} m/s, moved {moved_m * 1e3:.2f} mm over the last "
              f"{lim.stop_settle_s:g} s, final error {final_m * 1e3:.2f} mm")
        assert sup.fault is None, sup.fault
        assert sup.state is State.IDLE and sup.loop.last_stop["outcome"] == "at rest"
        assert abs(v_end) < lim.stop_body_speed_max_mps, v_end
        assert moved_m < 0.003, moved_m
        assert final_m < LINES["ice-patch"][2], final_m


@pytest.mark.parametrize("floor", list(LINES))
def test_circle(make_rig, floor, record_property, protocol):
    rig = make_rig(floor, protocol=protocol)
    m = rig.drive_and_measure(CIRCLE)
    record_property("tracking", m)
    print(f"{protocol} {floor} circle: {m}")
    assert rig.sup.fault is None, rig.sup.fault
    max_bound, final_bound = CIRCLE_BOUNDS.get(floor, (0.006, 0.004))
    assert m["max_error_m"] < max_bound, m
    assert m["final_error_m"] < final_bound, m


def test_default_receive_is_the_loops_poll(make_rig, wait_until):
    rig = make_rig("floor-a", realtime=True)
    wait_until(lambda: rig.sup.status()["can"]["frames"] > 100, 3.0, what="frames polled")
    can_status = rig.sup.status()["can"]
    assert can_status["receive"] == "loop" and can_status["errors"] == 0, can_status
    # the IMU's port is read by the loop too; its thread only reconnects
    assert rig.sup.imu.polled and rig.sup.imu._thread.name == "wit-imu-keeper"
    assert rig.sup.status()["imu"]["connected"]
    # no Notifier (thread) receives on the daemon's bus
    assert [n for n in can.Notifier.find_instances(rig.sup._bus) if not n.stopped] == []
