"""Tracking against the virtual robot (in process, python-can `virtual` bus):
a line and a circle on each floor, driven in lockstep (one simulated clock:
the same figures on any machine), the true pose (VirtualRobot.truth)
compared with the loop's reference every 10 ms. Two wall-clock tests check
the receive modes (threads, the loop's poll).

Bounds (true position error against the reference):

============  ==========================  ============  ==============
floor         motion                      max error     final error
============  ==========================  ============  ==============
floor-a/b     2 m line, 1 m/s, 1 m/s^2    < 0.05 m      < 0.03 m
floor-c (ice) 1 m line, 0.5 m/s, 0.3 m/s^2 < 0.08 m     < 0.05 m
ice-patch     3 m line across the strip   < 0.25 m      < 0.05 m
floor-a/b,    half circle r = 0.8 m,      < 0.08 m      < 0.05 m
ice-patch     0.5 m/s
floor-c (ice) the same half circle        < 0.20 m      < 0.05 m
============  ==========================  ============  ==============

Measured (one run, quiet 2-core machine, the daemon's defaults: governor on,
the loop draining the bus): line max / final error floor-a 5 / 2 mm,
floor-b 6 / 2 mm, floor-c 3 / 0.6 mm, ice-patch 153 / 7 mm (the wheels spin
up on the strip at 1 m/s; 98 / 1.3 mm with the governor off); circle
floor-a 4 / 2 mm, floor-b 4 / 2 mm, floor-c 56 / 4 mm (lateral slip on
ice), ice-patch 4 / 2 mm. The bounds leave room for a loaded CI box (the
daemon and the robot share one GIL here).
"""

from __future__ import annotations

import can
import pytest

from firmware_io.odrive.codec import AxisState

LINES = {
    "floor-a": ({"type": "line", "length_m": 2.0}, 0.05, 0.03),
    "floor-b": ({"type": "line", "length_m": 2.0}, 0.05, 0.03),
    "floor-c": ({"type": "line", "length_m": 1.0, "v_max_mps": 0.5, "a_max_mps2": 0.3,
                 "d_max_mps2": 0.3}, 0.08, 0.05),
    "ice-patch": ({"type": "line", "length_m": 3.0}, 0.25, 0.05),
}
CIRCLE = {"type": "circle", "radius_m": 0.8, "turns": 0.5, "v_max_mps": 0.5,
          "a_max_mps2": 0.3, "d_max_mps2": 0.3, "a_lat_max_mps2": 0.3}


@pytest.mark.parametrize("floor", list(LINES))
def test_line(make_rig, wait_until, floor, record_property):
    spec, max_bound, final_bound = LINES[floor]
    rig = make_rig(floor)
    m = rig.drive_and_measure(spec)
    record_property("tracking", m)
    print(f"{floor} line: {m}")
    assert rig.sup.fault is None, rig.sup.fault
    assert m["max_error_m"] < max_bound, m
    assert m["final_error_m"] < final_bound, m
    assert rig.sup.status()["state"] == "idle"
    # the drives themselves are idle with zero torque
    assert all(d.state().axis_state == AxisState.IDLE for d in rig.robot.drives)
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)
    wait_until(lambda: all(d["status"] == "disarmed" for d in rig.sup.status()["drives"]), 2.0,
               what="host sees the drives disarmed")


@pytest.mark.parametrize("floor", list(LINES))
def test_circle(make_rig, floor, record_property):
    rig = make_rig(floor)
    m = rig.drive_and_measure(CIRCLE)
    record_property("tracking", m)
    print(f"{floor} circle: {m}")
    assert rig.sup.fault is None, rig.sup.fault
    assert m["max_error_m"] < (0.20 if floor == "floor-c" else 0.08), m
    assert m["final_error_m"] < 0.05, m


def test_line_with_receive_threads(make_rig, wait_until):
    """[can] and [imu] receive = "thread": a python-can Notifier and an IMU
    reader thread receive instead of the loop's polls (the default, which
    every other test here runs with)."""
    spec, max_bound, final_bound = LINES["floor-a"]
    rig = make_rig("floor-a", sections={"can": {"receive": "thread"},
                                        "imu": {"receive": "thread"}}, realtime=True)
    assert rig.sup.status()["can"] == {"receive": "thread"}
    assert not rig.sup.imu.polled and rig.sup.imu._thread.name == "wit-imu-reader"
    assert [n for n in can.Notifier.find_instances(rig.sup._bus) if not n.stopped] != []
    m = rig.drive_and_measure(spec)
    assert rig.sup.fault is None, rig.sup.fault
    # Wall clock on a possibly loaded machine: the run completes and settles
    # at the goal; the tracking figures are the lockstep tests' business.
    assert m["max_error_m"] < 4 * max_bound, m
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
