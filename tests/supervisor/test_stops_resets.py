"""What an operator meets after a stop, in lockstep against the virtual
robot: a category 0 stop leaves the robot coasting, and reset and a new
start are refused until the at-rest test a controlled stop ends on says it
stands; every stop, category 0 included, is in "last stop"; a start right
after reset is not refused for the errors reset has just cleared; a plan
that starts heading away from the robot is refused when planned; a silent
drive is shown as silent."""

from __future__ import annotations

import math

import pytest

from slipd.ctl import status_lines
from slipd.safety import FaultCode, State
from slipd.supervisor import CommandError

LINE = {"type": "line", "length_m": 40.0, "v_max_mps": 1.0}


def _cruise(rig, wait_until, v_mps=1.0):
    wait_until(lambda: rig.ready(), 5.0, what="drives and IMU heard from")
    rig.sup.start({**LINE, "v_max_mps": v_mps})
    rig.wait_until(lambda: rig.robot.truth()["v_mps"] > 0.98 * v_mps, 20.0, what="cruise")


def test_reset_refused_while_the_robot_coasts(make_rig, wait_until):
    """Category 0 at 1 m/s (IMU lost, stop.imu = 0): the drives idle, the
    robot rolls on; reset is refused with how long it has been moving and
    the speeds, and accepted once the wheels and the body stand. The stop
    is in "last stop" (kind, category 0, distance, time) all along."""
    rig = make_rig("floor-a", sections={"stop": {"imu": 0}})
    _cruise(rig, wait_until, 0.5)
    rig.robot.unplug_imu()
    rig.wait_until(lambda: rig.sup.fault is not None, 2.0, what="a fault")
    assert rig.sup.state is State.FAULT
    rig.run_for(1.0)
    assert rig.robot.truth()["v_mps"] > 0.3  # still rolling
    with pytest.raises(CommandError, match=r"cannot reset: the robot has been moving for "
                                           r"1\.\d s \(wheels \+0\.\d\d / \+0\.\d\d m/s"):
        rig.sup.reset()
    assert rig.sup.state is State.FAULT  # refused: nothing changed
    st = rig.sup.status()["stop"]
    assert st["kind"] == "fault" and st["category"] == 0 and st["outcome"] is None
    assert st["fault"] == int(FaultCode.IMU_STALE)
    assert st["duration_s"] == pytest.approx(1.0, abs=0.01) and st["distance_m"] > 0.3
    line = next(x for x in status_lines(rig.sup.status()) if x.startswith("last stop"))
    assert "fault category 0  rolling  coasting (drives idle)" in line, line
    # at rest at last: reset goes through
    rig.wait_until(lambda: rig.sup.loop.moving_s() is None, 30.0, what="at rest")
    assert abs(rig.robot.truth()["v_mps"]) < 0.03
    st = rig.sup.status()["stop"]
    assert st["outcome"] == "at rest (coasted)" and st["distance_m"] > 1.0
    assert st["duration_s"] > 2.0
    rig.robot.replug_imu()
    assert rig.sup.reset()["state"] == "idle"


def test_operator_stop_category_0_refuses_a_start_while_rolling(make_rig, wait_until):
    """stop.operator = 0 idles the drives at once (IDLE, no fault): a new
    start is refused while the robot still rolls, and "last stop" measures
    the roll-out, not 0 m."""
    rig = make_rig("floor-a", sections={"stop": {"operator": 0}})
    _cruise(rig, wait_until)
    rig.sup.stop()
    rig.ls.step(2)
    assert rig.sup.state is State.IDLE
    rig.run_for(0.5)
    with pytest.raises(CommandError, match=r"cannot arm: the robot has been moving for 0\.5 s"):
        rig.sup.start({"type": "line", "length_m": 1.0})
    with pytest.raises(CommandError, match="cannot reset: the robot has been moving"):
        rig.sup.reset()
    assert rig.sup.state is State.IDLE
    st = rig.sup.status()["stop"]
    assert st["kind"] == "operator" and st["category"] == 0 and st["distance_m"] > 0.2


def test_estop_is_a_category_0_stop_in_last_stop(make_rig, wait_until):
    rig = make_rig("floor-a")
    _cruise(rig, wait_until)
    rig.sup.estop()
    rig.run_for(0.5)
    st = rig.sup.status()["stop"]
    assert st["kind"] == "estop" and st["category"] == 0 and st["distance_m"] > 0.2
    assert st["v0_mps"] > 0.8


def test_a_plan_that_ends_is_not_an_operator_stop(make_rig, wait_until):
    rig = make_rig("floor-a")
    wait_until(rig.ready, 5.0, what="ready")
    rig.sup.start({"type": "line", "length_m": 0.5, "v_max_mps": 0.5})
    rig.wait_state(State.RUNNING, 2.0)
    rig.wait_state(State.IDLE, 10.0)
    st = rig.sup.status()["stop"]
    assert st["kind"] == "end of path" and st["category"] is None
    assert st["outcome"] == "at rest"
    line = next(x for x in status_lines(rig.sup.status()) if x.startswith("last stop"))
    assert "end of path  at rest" in line and "category" not in line, line


def test_start_right_after_reset_is_not_refused(make_rig, wait_until):
    """An estop latches ESTOP_REQUESTED in both ODrives; reset clears it,
    and a start sent in the same instant (before any heartbeat could say so)
    arms: the arming waits for the heartbeat that shows the errors cleared."""
    rig = make_rig("floor-a")
    _cruise(rig, wait_until, 0.3)
    rig.sup.estop()
    rig.wait_until(lambda: all(r.errors for r in (rig.sup.loop.left, rig.sup.loop.right)),
                   1.0, what="ESTOP_REQUESTED in the heartbeats")
    rig.wait_until(lambda: rig.sup.loop.moving_s() is None, 10.0, what="at rest")
    assert rig.sup.reset()["state"] == "idle"
    assert rig.sup.loop.left.errors  # the heartbeat has not said otherwise yet
    rig.sup.start({"type": "line", "length_m": 0.5, "v_max_mps": 0.3})
    rig.wait_state({State.RUNNING, State.FAULT}, 2.0)
    assert rig.sup.state is State.RUNNING, rig.sup.fault


def test_a_drive_error_after_the_reset_still_refuses(make_rig, wait_until):
    """Errors a drive reports after the reset are not excused."""
    rig = make_rig("floor-a")
    wait_until(rig.ready, 5.0, what="ready")
    rig.sup.reset()
    rig.run_for(0.2)  # the Clear_Errors has reached the drives
    rig.robot.force_drive_error(0, "DRV_FAULT", persistent=True)
    rig.wait_until(lambda: rig.sup.loop.left.errors, 1.0, what="the error heard")
    with pytest.raises(CommandError, match="cannot arm: left drive .* reports DRV_FAULT"):
        rig.sup.start({"type": "line", "length_m": 0.5})


@pytest.mark.parametrize(("spec", "match"), [
    ({"type": "line", "length_m": 3.0, "heading_rad": 3.14},
     r"the line starts heading \+3\.14 rad from the robot's heading; at most 0\.50 rad"),
    ({"type": "waypoints", "points": [[0, 0], [-1, 0]]},
     r"the waypoints starts heading [+-]3\.14 rad"),
    ({"type": "line", "length_m": 1.0, "relative": False},
     r"the line starts 2\.00 m from the robot; at most 0\.25 m"),
])
def test_a_plan_the_robot_cannot_follow_from_its_pose_is_refused(make_rig, wait_until, spec,
                                                                   match):
    rig = make_rig("floor-a")
    wait_until(rig.ready, 5.0, what="ready")
    if spec.get("relative") is False:
        rig.sup.estimator.reset(2.0, 0.0, 0.0)
    with pytest.raises(CommandError, match=match):
        rig.sup.start(spec)
    assert rig.sup.state is State.IDLE
    rig.ls.step(5)
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)


def test_a_silent_drive_is_shown_as_silent(make_rig, wait_until):
    rig = make_rig("floor-a")
    wait_until(rig.ready, 5.0, what="ready")
    rig.robot.silence_drive(0)
    rig.run_for(2.4)
    left, right = rig.sup.status()["drives"]
    assert left["status"] == "silent" and left["silent"]
    assert left["silent_for_s"] == pytest.approx(2.4, abs=0.15)
    assert not right["silent"] and right["silent_for_s"] is None
    line = next(x for x in status_lines(rig.sup.status()) if x.startswith("drive left"))
    assert "SILENT for 2." in line and "CLOSED_LOOP" not in line and "IDLE" not in line, line


def test_status_lines_show_warning_age_and_imu_dropped_bytes():
    s = {"state": "idle", "warnings": [{"message": "health check is blind", "age_s": 185.0,
                                        "t_s": 1.0, "code": 0}],
         "imu": {"present": True, "connected": True, "age_s": 0.001, "dropped_bytes": 37}}
    text = "\n".join(status_lines(s))
    assert "3 min ago: health check is blind" in text
    assert "dropped bytes 37" in text


def test_warnings_in_status_carry_their_age(make_rig, wait_until):
    rig = make_rig("floor-a")
    rig.sup._warn("something happened")
    rig.run_for(1.5)
    w = rig.sup.status()["warnings"][-1]
    assert w["message"] == "something happened"
    assert w["age_s"] == pytest.approx(1.5, abs=0.01)
    assert math.isfinite(w["t_s"])


def test_a_robot_rocked_in_place_still_stands(make_rig, wait_until):
    """The virtual robot's wheel disturbance (0.2 N m at 2 rad/s) rocks a
    standing robot by about 2 cm at up to 0.04 m/s, above the at-rest
    test's 0.02 m/s: it has not left its place, so reset and start are
    not refused for it."""
    rig = make_rig("floor-a")
    peak = 0.0
    for _ in range(80):  # 4 s, more than a period of the disturbance
        rig.run_for(0.05)
        peak = max(peak, abs(rig.robot.truth()["v_mps"]))
        assert rig.sup.loop.moving_s() is None
    assert peak > 0.03  # it did rock faster than the at-rest threshold
    assert rig.sup.reset()["state"] == "idle"
    rig.sup.start({"type": "line", "length_m": 0.3})
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE and rig.sup.fault is None
