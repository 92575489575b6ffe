"""Fault reaction by stop category (IEC 60204-1), in lockstep against the
virtual robot: a category 1 fault brakes along the path at what the floor
allows and then idles the drives; a category 0 fault (a drive, an estop)
idles them in the very next cycle. Every figure here is simulated time and
the same on an idle or a loaded machine."""

from __future__ import annotations

import math
import struct

import can
import numpy as np
import pytest

from firmware_io.odrive.codec import AxisState, ODriveError
from slipd.ctl import status_lines
from slipd.safety import FaultCode, State
from slipd.telemetry.recordings import read_recording

LINE = {"type": "line", "length_m": 40.0, "v_max_mps": 1.0}


def _cruise(rig, wait_until, v_mps=1.0):
    """Start LINE and run until the robot moves at 0.98 v_mps."""
    wait_until(lambda: rig.ready(), 5.0, what="drives and IMU heard from")
    rig.sup.start({**LINE, "v_max_mps": v_mps})
    rig.wait_until(lambda: rig.robot.truth()["v_mps"] > 0.98 * v_mps, 20.0, what="cruise")


def _fault_raised(rig):
    """Step until a fault is latched; the robot's true pose then."""
    rig.wait_until(lambda: rig.sup.fault is not None, 2.0, what="a fault")
    return rig.robot.truth()


def _watch_until_idle(rig, limit_s):
    """Step 1 ms at a time until the drives are idle and the state is FAULT:
    the largest |y| (the path is y = 0) and how long the stop took."""
    y_max, t0 = 0.0, rig.clock()
    while not (rig.sup.state is State.FAULT and
               all(d.state().axis_state == AxisState.IDLE for d in rig.robot.drives)):
        assert rig.clock() - t0 < limit_s, (rig.sup.state, rig.sup.fault)
        assert rig.sup.state in (State.FAULT_STOP, State.FAULT), rig.sup.state
        rig.ls.step(1)
        y_max = max(y_max, abs(rig.robot.truth()["y_m"]))
    return y_max, rig.clock() - t0


def test_imu_lost_at_1mps_stops_within_0_6_m(make_rig, wait_until, protocol):
    """The issue's figure: IMU lost at 1 m/s on floor-a. Category 1: at rest
    0.23 m from where the fault was raised (braking at stop.decel_max_mps2 =
    2 m/s^2; v^2/2a = 0.25 m), torque zero at the end, drives idle. The
    same controlled stop on CiA 402 drives (``protocol``)."""
    rig = make_rig("floor-a", protocol=protocol)
    _cruise(rig, wait_until)
    rig.robot.unplug_imu()
    at = _fault_raised(rig)
    f = rig.sup.fault
    assert f.code is FaultCode.IMU_STALE and rig.sup.state is State.FAULT_STOP
    st = rig.sup.status()
    assert st["state"] == "fault_stop" and st["fault"]["code"] == 30
    assert st["reference"] is not None  # still following one while braking
    y_max, took = _watch_until_idle(rig, 3.0)
    tr = rig.robot.truth()
    travelled = math.hypot(tr["x_m"] - at["x_m"], tr["y_m"] - at["y_m"])
    assert travelled < 0.6, travelled
    assert 0.15 < travelled, travelled  # it braked at 2 m/s^2, not harder than asked
    assert y_max < 0.01 and abs(tr["v_mps"]) < 0.05
    assert took < 1.5, took
    # torque zero at the end, the fault says how its stop ended
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)
    st = rig.sup.status()
    assert st["state"] == "fault" and st["torque"]["tau_nm"] == [0.0, 0.0]
    assert st["reference"] is None
    assert "controlled stop: at rest" in st["fault"]["reason"]
    assert st["stop"]["kind"] == "fault" and st["stop"]["category"] == 1
    assert st["stop"]["decel_mps2"] == pytest.approx(2.0)
    rig.run_for(0.15)  # the next heartbeats (every 100 ms) report the drives' state by name
    idle = "ready to switch on" if protocol == "cia402" else "IDLE"
    assert [d["axis_state_name"] for d in rig.sup.status()["drives"]] == [idle, idle]
    lines = "\n".join(status_lines(rig.sup.status()))  # what slipctl status prints
    assert "none (not driving)" in lines and f"axis {idle}" in lines
    assert "fault category 1  at rest  at 2.00 m/s^2" in lines, lines


def test_fault_recording_holds_the_whole_controlled_stop(make_rig, wait_until):
    """A category 1 fault's flight recording is written once its stop has
    ended: braking in FAULT_STOP with torque, then FAULT with none."""
    rig = make_rig("floor-a")
    _cruise(rig, wait_until)
    rig.robot.unplug_imu()
    _fault_raised(rig)
    _watch_until_idle(rig, 3.0)
    rig.run_for(0.2)
    rec = rig.sup.status()["recording"]
    assert rec["fault_dumps"] == 1, rec
    doc = read_recording(rec["last_fault_dump"])
    assert "controlled stop: at rest" in doc["meta"]["fault"]["reason"]
    cols = doc["columns"]
    codes = {s: float(i) for i, s in enumerate(State)}
    stop = cols["state_code"] == codes[State.FAULT_STOP]
    assert stop.sum() > 500  # >= 0.5 s of braking, every cycle
    assert np.max(np.abs(cols["tau_l_nm"][stop])) > 2.0  # braking torque
    assert cols["state_code"][-1] == codes[State.FAULT]
    assert cols["tau_l_nm"][-1] == 0.0 and cols["tau_r_nm"][-1] == 0.0


def test_imu_lost_category_0_coasts(make_rig, wait_until):
    """The same fault in category 0 (stop.imu = 0, what slipd did before):
    torque zero the next cycle, and the robot rolls on for metres."""
    rig = make_rig("floor-a", sections={"stop": {"imu": 0}})
    _cruise(rig, wait_until)
    rig.robot.unplug_imu()
    at = _fault_raised(rig)
    assert rig.sup.state is State.FAULT
    rig.ls.step(1)
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)
    rig.run_for(5.0)
    tr = rig.robot.truth()
    assert tr["x_m"] - at["x_m"] > 3.0 and tr["v_mps"] > 0.1


def test_ice_controlled_stop_stays_on_the_path(make_rig, wait_until):
    """On ice (floor-c, mu 0.05) the stop brakes at what mu_hat allows
    (governed: brake_margin * mu_hat * g * load share, ~0.3 m/s^2) and the
    robot stays within 0.1 m of its path all the way to rest."""
    rig = make_rig("floor-c")
    _cruise(rig, wait_until)
    mu = min(rig.sup.loop.traction.estimate.mu_hat)
    assert mu < 0.1  # the governor has learned the floor
    rig.robot.unplug_imu()
    at = _fault_raised(rig)
    assert rig.sup.state is State.FAULT_STOP
    y_max, took = _watch_until_idle(rig, rig.sup.cfg.stop.max_duration_s + 0.5)
    tr = rig.robot.truth()
    assert y_max < 0.1, y_max
    assert abs(tr["v_mps"]) < 0.05
    travelled = tr["x_m"] - at["x_m"]
    # what the floor allows: at most brake_margin * mu * g * 0.8 (plus the
    # governor's lead), far more than on the dry floor
    a_floor = 0.8 * 0.06 * 9.80665 * 0.8
    assert travelled > 0.98 ** 2 / (2 * a_floor), travelled
    assert "controlled stop: at rest" in rig.sup.fault.reason, rig.sup.fault


def test_ungoverned_plan_brakes_along_its_path(make_rig, wait_until):
    """Without the governor the loop brakes the planned path itself."""
    rig = make_rig("floor-a", sections={"governor": {"enabled": False}})
    _cruise(rig, wait_until)
    rig.robot.unplug_imu()
    at = _fault_raised(rig)
    y_max, _ = _watch_until_idle(rig, 3.0)
    tr = rig.robot.truth()
    assert math.hypot(tr["x_m"] - at["x_m"], tr["y_m"]) < 0.6 and y_max < 0.01
    assert rig.sup.status()["stop"]["reference"] == "path brake"


def test_drive_fault_idles_in_the_next_cycle(make_rig, wait_until):
    """A drive fault is category 0 whatever [stop] says: the cycle that sees
    it sends zero torque to both drives and idles them."""
    rig = make_rig("floor-a", sections={"stop": {"imu": 1, "tracking": 1, "weights": 1,
                                                 "overrun": 1}})
    _cruise(rig, wait_until)
    rig.robot.force_drive_error(0, "DRV_FAULT")
    rig.wait_until(lambda: rig.sup.fault is not None, 1.0, what="fault")
    assert rig.sup.state is State.FAULT and rig.sup.fault.code is FaultCode.DRIVE_ERROR
    rig.ls.step(1)  # the frames sent in that cycle reach the drives
    right = rig.robot.drives[1]
    assert right.torque_command() == 0.0
    assert right.state().axis_state is AxisState.IDLE
    st = rig.sup.status()
    assert st["torque"]["tau_nm"] == [0.0, 0.0] and st["reference"] is None


def test_estop_idles_in_the_next_cycle(make_rig, wait_until):
    rig = make_rig("floor-a")
    _cruise(rig, wait_until)
    rig.sup.estop()
    rig.ls.step(1)
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)
    assert all(d.state().axis_state is AxisState.IDLE for d in rig.robot.drives)


def test_estop_during_a_controlled_stop(make_rig, wait_until):
    rig = make_rig("floor-a")
    _cruise(rig, wait_until)
    rig.robot.unplug_imu()
    _fault_raised(rig)
    rig.run_for(0.05)
    assert rig.sup.state is State.FAULT_STOP
    rig.sup.estop()
    rig.ls.step(1)
    assert rig.sup.state is State.ESTOP
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)


def test_drive_fault_during_a_controlled_stop_escalates(make_rig, wait_until):
    rig = make_rig("floor-a")
    _cruise(rig, wait_until)
    rig.robot.unplug_imu()
    _fault_raised(rig)
    rig.run_for(0.1)
    assert rig.sup.state is State.FAULT_STOP
    rig.robot.force_drive_error(1, "DRV_FAULT")
    rig.wait_until(lambda: rig.sup.state is State.FAULT, 0.5, what="escalated")
    rig.ls.step(1)
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)
    f = rig.sup.fault
    assert f.code is FaultCode.IMU_STALE  # the fault the stop began with stays latched
    assert "escalated to category 0" in f.reason and "DRV_FAULT" in f.reason
    # one stop, category 0 from the escalation on: the robot coasts
    stop = rig.sup.status()["stop"]
    assert stop["category"] == 0 and stop["kind"] == "fault" and stop["outcome"] is None
    assert stop["escalated_from"]["category"] == 1
    assert stop["escalated_from"]["outcome"].startswith("escalated")
    assert stop["duration_s"] > 0.1 and stop["fault"] == int(FaultCode.IMU_STALE)
    rig.run_for(0.1)  # housekeeping logs the events
    codes = [x["code"] for x in rig.sup.status()["faults_recent"]]
    assert codes[-2:] == [30, 22]


def test_diverging_pose_error_escalates(make_rig, wait_until):
    """Fixes walking off to the side: the tracking error (category 1)
    begins a controlled stop; the pose error keeps growing, so the stop is
    not under control and escalates to category 0."""
    # No fix gate: these fixes are the outliers it would refuse.
    rig = make_rig("floor-a", sections={"limits": {"tracking_error_max_m": 0.05},
                                        "estimation": {"fix_gate_sigma": 0.0}})
    _cruise(rig, wait_until, 0.5)
    for k in range(200):  # the fixes walk away sideways at 2 m/s
        rig.sup.position_fix(rig.sup.estimator.x_m, 0.01 * k, rig.clock(), 0.001)
        rig.run_for(0.005)
        if rig.sup.state is State.FAULT:
            break
    f = rig.sup.fault
    assert rig.sup.state is State.FAULT and f.code is FaultCode.TRACKING_ERROR
    assert "escalated to category 0" in f.reason and "stop.divergence_m" in f.reason


def test_controlled_stop_is_bounded(make_rig, wait_until):
    """A controlled stop that cannot reach rest within stop.max_duration_s
    (braking capped at 0.2 m/s^2 from 1 m/s needs 5 s) idles anyway."""
    rig = make_rig("floor-a", sections={"stop": {"decel_max_mps2": 0.2,
                                                 "max_duration_s": 1.0}})
    _cruise(rig, wait_until)
    rig.robot.unplug_imu()
    _fault_raised(rig)
    t0 = rig.clock()
    rig.wait_state(State.FAULT, 2.0)
    assert rig.clock() - t0 == pytest.approx(1.0, abs=0.01)
    rig.ls.step(1)
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)
    assert "not at rest within stop.max_duration_s = 1 s" in rig.sup.fault.reason
    assert rig.robot.truth()["v_mps"] > 0.5  # it was still moving: idled anyway


def test_operator_stop_category_0(make_rig, wait_until):
    rig = make_rig("floor-a", sections={"stop": {"operator": 0}})
    _cruise(rig, wait_until)
    rig.sup.stop()
    rig.ls.step(2)
    assert rig.sup.state is State.IDLE and rig.sup.fault is None
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)
    assert rig.sup.status()["stop"]["category"] == 0


@pytest.mark.parametrize("state, name", [(1, "IDLE (axis state 1)"),
                                         (5, "SENSORLESS_CONTROL (axis state 5)"),
                                         (99, "axis state 99 (unknown)")])
def test_unexpected_state_names_state_and_disarm_reason(make_rig, wait_until, state, name):
    """A heartbeat of any state but CLOSED_LOOP_CONTROL, without an error,
    while armed: category 0, named, and the drive's Get_Error answer (asked
    for by RTR) added to the fault. The drive disarmed itself for a
    transient undervoltage (state 1), or reports a state slipd never asked
    for (5, 99) with nothing in its disarm reason."""
    rig = make_rig("floor-a")
    _cruise(rig, wait_until, 0.5)
    drive = rig.robot.drives[1]
    if state == 1:
        rig.robot.transient_drive_error(1, "DC_BUS_UNDER_VOLTAGE")
    else:
        data = struct.pack("<IBBBx", 0, state, 0, 0)
        drive.bus.send(can.Message(arbitration_id=1 << 5 | 0x01, data=data,
                                   is_extended_id=False))
    rig.wait_until(lambda: rig.sup.fault is not None, 0.5, what="fault")
    f = rig.sup.fault
    assert rig.sup.state is State.FAULT and f.code is FaultCode.DRIVE_LEFT_CLOSED_LOOP
    assert "right drive (node 1)" in f.reason and name in f.reason, f.reason
    rig.wait_until(lambda: "Get_Error" in rig.sup.fault.reason, 0.05, what="Get_Error answer")
    reason = rig.sup.status()["fault"]["reason"]
    if state == 1:
        assert "disarm reason DC_BUS_UNDER_VOLTAGE (0x00000200)" in reason, reason
    else:
        assert "disarm reason NONE" in reason, reason
    assert "\n" not in reason


def test_reset_in_idle_clears_latched_drive_errors(make_rig, wait_until):
    """Drives latched in WATCHDOG_TIMER_EXPIRED before the daemon came up (a
    restart): start is refused naming the error, reset in IDLE sends
    Clear_Errors, and then the robot drives."""
    rig = make_rig("floor-a")
    for i in (0, 1):
        rig.robot.force_drive_error(i, ODriveError.WATCHDOG_TIMER_EXPIRED)
    wait_until(lambda: rig.sup.loop.left.errors and rig.sup.loop.right.errors, 1.0,
               what="latched errors heard")
    assert rig.sup.state is State.IDLE
    with pytest.raises(Exception, match="WATCHDOG_TIMER_EXPIRED"):
        rig.sup.start({"type": "line", "length_m": 0.3})
    out = rig.sup.reset()
    assert out == {"state": "idle", "cleared": ["left", "right"]}
    wait_until(lambda: rig.ready() and not rig.sup.loop.left.errors and
               not rig.sup.loop.right.errors, 1.0, what="errors cleared")
    assert all(d.state().active_errors == ODriveError.NONE for d in rig.robot.drives)
    rig.sup.start({"type": "line", "length_m": 0.3})
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE and rig.sup.fault is None


def test_position_fixes_lost_brakes_under_control(make_rig, wait_until):
    """estimation.fix_timeout_s > 0 makes the fixes required: when they stop
    while driving, fault 32 (category 1 by default) brakes along the path on
    odometry and the IMU, then idles the drives."""
    rig = make_rig("floor-a", sections={"estimation": {"fix_timeout_s": 0.2}})
    _cruise(rig, wait_until)
    rig.robot.on_position_fix = None  # the position sensor goes quiet
    at = _fault_raised(rig)
    f = rig.sup.fault
    assert f.code is FaultCode.POSITION_FIXES_LOST and rig.sup.state is State.FAULT_STOP
    assert "estimation.fix_timeout_s = 0.2 s" in f.reason
    y_max, _ = _watch_until_idle(rig, 3.0)
    tr = rig.robot.truth()
    assert math.hypot(tr["x_m"] - at["x_m"], tr["y_m"] - at["y_m"]) < 0.6 and y_max < 0.02
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)


def test_position_fixes_required_from_arming(make_rig, wait_until):
    """Required fixes that never come: the run stops fix_timeout_s after arming."""
    rig = make_rig("floor-a", fixes=False, sections={"estimation": {"fix_timeout_s": 0.3}})
    wait_until(lambda: rig.ready(), 5.0, what="drives and IMU heard from")
    rig.sup.start(LINE)
    rig.wait_state(State.FAULT, 5.0)
    assert rig.sup.fault.code is FaultCode.POSITION_FIXES_LOST
    assert "none since arming" in rig.sup.fault.reason


def test_velocity_mode_fault_stop(make_rig, wait_until):
    """Velocity mode brakes through its generator at what the floor allows
    (2 m/s^2 here, not limits.d_max_mps2 = 1), turning as it was."""
    rig = make_rig("floor-a")
    wait_until(lambda: rig.ready(), 5.0, what="drives and IMU heard from")
    rig.sup.set_velocity(0.8, 0.4, timeout_s=0)
    wait_until(lambda: abs(rig.robot.truth()["v_mps"] - 0.8) < 0.02, 5.0, what="at 0.8 m/s")
    rig.robot.unplug_imu()
    at = _fault_raised(rig)
    assert rig.sup.state is State.FAULT_STOP
    _watch_until_idle(rig, 3.0)
    tr = rig.robot.truth()
    travelled = math.hypot(tr["x_m"] - at["x_m"], tr["y_m"] - at["y_m"])
    assert 0.1 < travelled < 0.8 ** 2 / (2 * 1.0), travelled  # harder than d_max would
    st = rig.sup.status()["stop"]
    assert st["reference"] == "velocity generator" and st["decel_mps2"] == pytest.approx(2.0)
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)


def test_controlled_stop_on_the_timer_loop(make_rig, wait_until):
    """The wall-clock rig (RateTimer loop thread, robot thread): the same
    reaction, asserted as behaviour only (the machine may be loaded): the
    IMU fault brakes in FAULT_STOP, ends in FAULT with the fault it began
    with and no torque at the drives."""
    rig = make_rig("floor-a", realtime=True)
    wait_until(lambda: rig.ready(), 10.0, what="drives and IMU heard from")
    rig.sup.set_velocity(0.4, 0.0, timeout_s=0)
    wait_until(lambda: rig.robot.truth()["v_mps"] > 0.3, 10.0, what="moving")
    rig.robot.unplug_imu()
    wait_until(lambda: rig.sup.state in (State.FAULT_STOP, State.FAULT), 10.0, what="fault")
    wait_until(lambda: rig.sup.state is State.FAULT, 10.0, what="stop ended")
    f = rig.sup.fault
    assert f.code is FaultCode.IMU_STALE and "controlled stop" in f.reason, f
    wait_until(lambda: all(d.torque_command() == 0.0 for d in rig.robot.drives), 3.0,
               what="zero torque at the drives")
