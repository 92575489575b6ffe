"""Tracking against the virtual robot (in process, python-can `virtual` bus):
a line and a circle on each floor, driven in lockstep (one simulated clock:
the same figures on any machine), the true pose (VirtualRobot.truth)
compared with the loop's reference every 10 ms. Two wall-clock tests check
the receive modes (threads, the loop's poll).

Bounds (true position error against the reference), about 1.5-2x the
lockstep figures (which are the same on every machine):

============  ==========================  ============  ==============
floor         motion                      max error     final error
============  ==========================  ============  ==============
floor-a/b     2 m line, 1 m/s, 1 m/s^2    < 0.008 m     < 0.004 m
floor-c (ice) 1 m line, 0.5 m/s, 0.3 m/s^2 < 0.006 m    < 0.003 m
ice-patch     3 m line across the strip   < 0.2 m       < 0.025 m
floor-a/b,    half circle r = 0.8 m,      < 0.006 m     < 0.004 m
ice-patch     0.5 m/s
floor-c (ice) the same half circle        < 0.09 m      < 0.005 m
============  ==========================  ============  ==============

Each runs on the virtual ODrives and on the virtual CiA 402 nodes (the
``protocol`` fixture) with the same bounds.

Measured in lockstep (the daemon's defaults: governor on, the loop draining
the bus), ODrive (CiA 402 within 0.1 mm unless given): line max / final error
floor-a 5.4 / 2.3 mm, floor-b 5.5 / 2.3 mm, floor-c 3.8 / 1.5 mm, ice-patch
134 / 8.0 mm (CiA 402 127 / 5.9; the wheels spin up on the strip at 1 m/s);
circle floor-a, floor-b and ice-patch 3.5 / 2.0 mm, floor-c 57 / 1.2 mm
(lateral slip on ice). The receive-thread run is on the wall
clock and keeps the wall-clock bounds (0.05 / 0.03 m).
"""

from __future__ import annotations

import can
import pytest

from firmware_io.odrive.codec import AxisState

LINES = {
    "floor-a": ({"type": "line", "length_m": 2.0}, 0.008, 0.004),
    "floor-b": ({"type": "line", "length_m": 2.0}, 0.008, 0.004),
    "floor-c": ({"type": "line", "length_m": 1.0, "v_max_mps": 0.5, "a_max_mps2": 0.3,
                 "d_max_mps2": 0.3}, 0.006, 0.003),
    # The stop is on the strip's far edge after the robot has slid past the
    # slowed reference: where it comes to rest varies with the noise draws
    # (seeds 1-4, both protocols: 2.4-24.7 mm, mean 7.5 mm; 1.7-10.1 mm,
    # mean 5.7 mm, before the probe decelerated at its own level). The wheels
    # count as at rest while the body still creeps on the ice; the run ends
    # wherever that leaves it.
    "ice-patch": ({"type": "line", "length_m": 3.0}, 0.2, 0.025),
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


def test_line_with_receive_threads(make_rig, wait_until):
    """[can] and [imu] receive = "thread": a python-can Notifier and an IMU
    reader thread receive instead of the loop's polls (the default, which
    every other test here runs with)."""
    spec = LINES["floor-a"][0]
    rig = make_rig("floor-a", sections={"can": {"receive": "thread"},
                                        "imu": {"receive": "thread"}}, realtime=True)
    assert rig.sup.status()["can"] == {"receive": "thread"}
    assert not rig.sup.imu.polled and rig.sup.imu._thread.name == "wit-imu-reader"
    assert [n for n in can.Notifier.find_instances(rig.sup._bus) if not n.stopped] != []
    m = rig.drive_and_measure(spec)
    assert rig.sup.fault is None, rig.sup.fault
    # Wall clock on a possibly loaded machine: the run completes and settles
    # at the goal; the tracking figures are the lockstep tests' business.
    assert m["max_error_m"] < 0.05, m
    assert m["final_error_m"] < 0.03, m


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
