"""ODriveAxis client against VirtualODrive over python-can's virtual bus."""

from __future__ import annotations

import math
import struct
import time

import can
import pytest

from firmware_io.drivers import DriveStatus, WheelDriver
from firmware_io.odrive.client import DriveSendError, ODriveAxis
from firmware_io.odrive.codec import (
    AxisState,
    ControlMode,
    InputMode,
    ODriveError,
    ProcedureResult,
    SetInputTorque,
)
from hil.odrive import BAD_FRAME_KINDS, VirtualODrive


def test_odrive_axis_is_a_wheel_driver(make_rig):
    rig = make_rig()
    assert isinstance(rig.axis, WheelDriver)
    assert rig.axis.snapshot().status in (DriveStatus.UNKNOWN, DriveStatus.DISARMED)


def test_startup_defaults_and_feedback(make_rig):
    rig = make_rig(direction=-1)
    rig.drive.set_feedback(10.0, 5.0)
    hb = rig.settle()
    assert hb.axis_state is AxisState.IDLE and hb.axis_error == ODriveError.NONE
    assert rig.axis.wait_for("encoder", 1.0, newer_than=time.monotonic())
    s = rig.axis.snapshot()
    assert s.status is DriveStatus.DISARMED
    assert s.motor_pos_rev == 10.0 and s.motor_vel_rev_s == 5.0
    assert s.wheel_angle_rad == pytest.approx(-2 * math.pi)  # 10 rev / gear 10, mirrored
    assert s.wheel_speed_rad_s == pytest.approx(-math.pi)
    assert s.rim_speed_m_s == pytest.approx(-math.pi * 0.0625)
    assert s.ages["encoder"] < 0.1 and s.ages["heartbeat"] < 0.1
    assert s.ages["torques"] == math.inf and s.feedback_age_s == s.ages["encoder"]


def test_arm_torque_disarm(wait_until, make_rig):
    rig = make_rig()
    assert rig.drive.state().control_mode is ControlMode.POSITION  # firmware default
    rig.axis.arm()
    assert rig.axis.snapshot().status in (DriveStatus.ARMING, DriveStatus.ARMED)
    hb = rig.settle()
    assert hb.axis_state is AxisState.CLOSED_LOOP_CONTROL
    assert hb.procedure_result is ProcedureResult.BUSY
    st = rig.drive.state()
    assert (st.control_mode, st.input_mode) == (ControlMode.TORQUE, InputMode.PASSTHROUGH)
    assert rig.axis.snapshot().status is DriveStatus.ARMED and rig.axis.snapshot().ok

    rig.axis.set_wheel_torque(2.0)  # wheel side: 2.0 / gear 10 = 0.2 N m at the motor
    wait_until(lambda: rig.drive.torque_command() != 0.0)
    assert rig.drive.torque_command() == pytest.approx(0.2, rel=1e-6)
    assert rig.axis.snapshot().torque_command_nm == pytest.approx(2.0, rel=1e-6)
    rig.axis.set_motor_torque(-0.1)
    wait_until(lambda: rig.drive.torque_command() < 0)
    assert rig.drive.torque_command() == pytest.approx(-0.1, rel=1e-6)

    rig.axis.disarm()
    hb = rig.settle()
    assert hb.axis_state is AxisState.IDLE
    assert hb.procedure_result is ProcedureResult.CANCELLED
    assert rig.drive.torque_command() == 0.0
    assert rig.axis.snapshot().status is DriveStatus.DISARMED


def test_torque_limits(wait_until, make_rig):
    rig = make_rig(gear_ratio=1.0, torque_constant_nm_a=0.05)
    rig.axis.arm()
    rig.settle()
    rig.axis.set_limits(100.0, 2.0)  # 2 A * 0.05 N m/A = 0.1 N m
    rig.axis.set_motor_torque(0.3)
    wait_until(lambda: rig.drive.state().current_limit_a == 2.0)
    wait_until(lambda: rig.drive.torque_command() != 0)
    assert rig.drive.torque_command() == pytest.approx(0.1)
    assert rig.drive.torque_limit() == pytest.approx(0.1)
    rig.axis.set_motor_torque(-5.0)
    wait_until(lambda: rig.drive.torque_command() < 0)
    assert rig.drive.torque_command() == pytest.approx(-0.1)
    # velocity limiter of torque mode: at +vel_limit no more positive torque
    rig.axis.set_limits(3.0, 2.0)
    rig.axis.set_motor_torque(0.05)
    rig.drive.set_feedback(0.0, 3.0)
    wait_until(lambda: rig.drive.state().velocity_limit_rev_s == 3.0)
    wait_until(lambda: rig.drive.state().input_torque_nm == pytest.approx(0.05))
    assert rig.drive.torque_command() == pytest.approx(0.0)
    rig.drive.set_feedback(0.0, -3.0)
    assert rig.drive.torque_command() == pytest.approx(0.05)


def test_velocity_mode(wait_until, make_rig):
    rig = make_rig(gear_ratio=1.0, vel_gain_nm_per_rev_s=0.1)
    rig.axis.set_controller_mode(ControlMode.VELOCITY, InputMode.VEL_RAMP)
    rig.axis.request_state(AxisState.CLOSED_LOOP_CONTROL)
    rig.settle()
    rig.axis.set_input_vel(1.0, 0.05)
    wait_until(lambda: rig.drive.state().input_vel_rev_s == 1.0)
    assert rig.drive.torque_command() == pytest.approx(0.1 * 1.0 + 0.05)


def test_input_mode_inactive_ignores_setpoints(make_rig):
    rig = make_rig(gear_ratio=1.0)
    rig.axis.set_controller_mode(ControlMode.TORQUE, InputMode.INACTIVE)
    rig.axis.request_state(AxisState.CLOSED_LOOP_CONTROL)
    rig.axis.set_motor_torque(0.2)
    rig.settle()
    assert rig.drive.torque_command() == 0.0


def test_closed_loop_refused_while_errored(make_rig):
    rig = make_rig()
    rig.drive.force_error(ODriveError.DRV_FAULT)
    hb = rig.settle()
    assert hb.axis_error == ODriveError.DRV_FAULT
    rig.axis.arm()
    hb = rig.settle()
    assert hb.axis_state is AxisState.IDLE
    assert hb.procedure_result is ProcedureResult.DISARMED
    assert rig.drive.state().disarm_reason & ODriveError.DRV_FAULT
    s = rig.axis.snapshot()
    assert s.status is DriveStatus.FAULT and s.error_names == ("DRV_FAULT",)
    assert rig.drive.torque_command() == 0.0

    rig.axis.clear_faults()
    hb = rig.settle()
    assert hb.axis_error == ODriveError.NONE
    assert rig.drive.state().disarm_reason == ODriveError.NONE
    rig.axis.arm()
    assert rig.settle().axis_state is AxisState.CLOSED_LOOP_CONTROL


def test_forced_error_disarms_and_persistent_error_returns(make_rig):
    rig = make_rig()
    rig.axis.arm()
    rig.settle()
    rig.drive.force_error(ODriveError.MOTOR_OVER_TEMP, persistent=True)
    hb = rig.settle()
    assert hb.axis_state is AxisState.IDLE and hb.procedure_result is ProcedureResult.DISARMED
    rig.axis.clear_errors()
    assert rig.settle().axis_error == ODriveError.MOTOR_OVER_TEMP  # condition persists
    rig.drive.release_error(ODriveError.MOTOR_OVER_TEMP)
    rig.axis.clear_errors(identify=True)
    assert rig.settle().axis_error == ODriveError.NONE
    assert rig.drive.state().identify is True


@pytest.mark.parametrize("timeout_s", [0.08, 0.15])
def test_watchdog_expiry_timing(make_sim_rig, timeout_s):
    """On one simulated clock (no thread, 1 ms steps): fed, the drive stays
    armed; unfed, it expires exactly one timeout after the last feed, says so
    in the next heartbeat, and needs Clear_Errors before it arms again."""
    hb_period = 0.02
    rig = make_sim_rig(heartbeat_period_s=hb_period)
    rig.drive.configure_watchdog(True, timeout_s)
    rig.axis.arm()
    closed = AxisState.CLOSED_LOOP_CONTROL
    rig.step_until(lambda: rig.drive.state().axis_state is closed, 0.01)
    for _ in range(int(2 * timeout_s / 0.02)):  # fed every 20 ms: stays armed
        rig.axis.set_wheel_torque(1.0)
        rig.step(20)
    assert rig.drive.state().axis_state is closed
    rig.axis.set_wheel_torque(1.0)
    t_last_feed = rig.clock()

    def expired_heartbeat():
        hb = rig.axis.raw_snapshot()
        if hb.heartbeat and hb.heartbeat.axis_error & ODriveError.WATCHDOG_TIMER_EXPIRED:
            return hb.received_at["heartbeat"]
        return None

    t_seen = rig.step_until(expired_heartbeat, timeout_s + 1.0)
    expired_at = rig.drive.state().watchdog_expired_at
    assert expired_at is not None
    # the feed reaches the drive in the next 1 ms step; it expires the
    # timeout after that, to the step
    assert expired_at - t_last_feed == pytest.approx(timeout_s + 0.001, abs=1e-6)
    assert 0.0 < t_seen - expired_at <= hb_period + 0.001
    assert rig.axis.raw_snapshot().heartbeat.axis_state is AxisState.IDLE
    assert rig.drive.torque_command() == 0.0
    # needs Clear_Errors and a new closed-loop request
    rig.axis.arm()
    rig.step(50)
    assert rig.drive.state().axis_state is AxisState.IDLE
    rig.axis.clear_errors()
    rig.axis.arm()
    rig.step_until(lambda: rig.drive.state().axis_state is closed, 0.01)


def test_feed_watchdog_resends_last_input(make_sim_rig):
    rig = make_sim_rig(gear_ratio=1.0)
    rig.drive.configure_watchdog(True, 0.06)
    rig.axis.arm()
    rig.axis.set_motor_torque(0.05)
    for _ in range(20):  # 0.3 s, fed every 15 ms
        rig.axis.feed_watchdog()
        assert rig.axis.since_last_input() == 0.0
        rig.step(15)
    assert rig.drive.state().axis_state is AxisState.CLOSED_LOOP_CONTROL
    assert rig.drive.torque_command() == pytest.approx(0.05)
    rig.step(30)
    assert rig.axis.since_last_input() == pytest.approx(0.045, abs=1e-9)


def test_feed_watchdog_without_prior_input_sends_zero(wait_until, make_rig):
    rig = make_rig()
    assert rig.axis.since_last_input() == math.inf
    rig.axis.feed_watchdog()
    wait_until(lambda: rig.drive.state().last_feed_at is not None)
    assert rig.drive.state().input_torque_nm == 0.0


def test_estop_latches(make_rig):
    rig = make_rig()
    rig.axis.arm()
    rig.settle()
    rig.axis.set_wheel_torque(1.0)
    rig.axis.estop()
    hb = rig.settle()
    assert hb.axis_state is AxisState.IDLE
    assert hb.axis_error & ODriveError.ESTOP_REQUESTED
    assert rig.drive.torque_command() == 0.0
    rig.axis.arm()  # refused until cleared
    hb = rig.settle()
    assert hb.axis_state is AxisState.IDLE and hb.axis_error & ODriveError.ESTOP_REQUESTED
    assert rig.axis.snapshot().status is DriveStatus.FAULT
    rig.axis.clear_errors()
    assert rig.settle().axis_error == ODriveError.NONE
    rig.axis.arm()
    assert rig.settle().axis_state is AxisState.CLOSED_LOOP_CONTROL


def test_rtr_answers(wait_until, make_rig):
    rig = make_rig(
        gear_ratio=2.0, torque_constant_nm_a=0.1, bus_voltage_v=36.0, velocity_limit_rev_s=10.0
    )
    rig.drive.set_feedback(1.0, 2.0)
    rig.axis.arm()
    rig.settle()
    rig.axis.set_motor_torque(0.25)
    wait_until(lambda: rig.drive.torque_command() > 0)
    for kind in ("torques", "bus", "error", "encoder"):
        t0 = time.monotonic()
        getattr(
            rig.axis,
            {
                "torques": "request_torques",
                "bus": "request_bus_voltage_current",
                "error": "request_errors",
                "encoder": "request_encoder_estimates",
            }[kind],
        )()
        assert rig.axis.wait_for(kind, 1.0, newer_than=t0), kind
    raw = rig.axis.raw_snapshot()
    assert raw.torques.torque_target_nm == pytest.approx(0.25)
    assert raw.torques.torque_estimate_nm == pytest.approx(0.25)
    assert raw.bus.bus_voltage_v == pytest.approx(36.0)
    # electrical = mechanical (0.25 N m at 2 rev/s) + copper loss 1.5 Iq^2 (R_motor + R_fet)
    iq = 0.25 / 0.1
    electrical = 0.25 * 2.0 * 2 * math.pi + 1.5 * iq**2 * (0.05 + 0.01)
    assert raw.bus.bus_current_a == pytest.approx(electrical / 36.0, rel=1e-5)
    assert raw.error.active_errors == ODriveError.NONE
    s = rig.axis.snapshot()
    assert s.torque_estimate_nm == pytest.approx(0.5)  # wheel side: x gear 2
    assert s.bus_voltage_v == pytest.approx(36.0)
    with pytest.raises(ValueError):
        rig.axis.request("heartbeat")
    with pytest.raises(ValueError):
        rig.axis.age("nonsense")


def test_cyclic_optional_messages(make_rig):
    rig = make_rig(error_period_s=0.02, torques_period_s=0.02, bus_period_s=0.02)
    t0 = time.monotonic()
    for kind in ("error", "torques", "bus"):
        assert rig.axis.wait_for(kind, 1.0, newer_than=t0)


def test_rates(make_rig):
    rig = make_rig(heartbeat_period_s=0.05, encoder_period_s=0.01)
    rig.settle()
    n0 = rig.axis.raw_snapshot().frames_received
    time.sleep(0.5)
    n = rig.axis.raw_snapshot().frames_received - n0
    expected = 0.5 / 0.05 + 0.5 / 0.01  # 60 frames
    assert 0.8 * expected <= n <= 1.1 * expected, n


def test_staleness_and_silence(wait_until, make_rig):
    rig = make_rig()
    rig.settle()
    assert not rig.axis.is_stale("encoder", 0.05)
    rig.drive.set_silent(True)
    time.sleep(0.1)
    assert rig.axis.is_stale("encoder", 0.05) and rig.axis.is_stale("heartbeat", 0.05)
    assert rig.axis.age("encoder") >= 0.09
    assert rig.axis.snapshot().ages["encoder"] >= 0.09
    assert rig.drive.state().tx_dropped > 0
    # a silent drive still obeys commands
    rig.axis.arm()
    wait_until(lambda: rig.drive.state().axis_state is AxisState.CLOSED_LOOP_CONTROL)
    rig.drive.set_silent(False)
    wait_until(lambda: not rig.axis.is_stale("encoder", 0.05))
    assert rig.settle().axis_state is AxisState.CLOSED_LOOP_CONTROL


def test_drop_fraction(make_rig):
    rig = make_rig(seed=1234)
    rig.drive.set_drop_fraction(0.5)
    time.sleep(0.3)
    st = rig.drive.state()
    raw = rig.axis.raw_snapshot()
    assert st.tx_dropped > 10 and raw.frames_received > 10
    ratio = st.tx_dropped / (st.tx_dropped + st.tx_frames)
    assert 0.3 < ratio < 0.7
    rig.drive.set_drop_fraction(1.0)
    time.sleep(0.05)
    assert rig.axis.is_stale("encoder", 0.04)
    with pytest.raises(ValueError):
        rig.drive.set_drop_fraction(1.5)


def test_tx_delay(make_sim_rig):
    """On the simulated clock (1 ms steps): a 60 ms delay delivers the answer
    60 ms after the step that handled the request; without it, in that step
    (a wall-clock version of this missed its 120 ms bound on a loaded host)."""
    rig = make_sim_rig(encoder_period_s=0.0, heartbeat_period_s=0.5)
    rig.step()
    rig.drive.set_tx_delay(0.06)
    t0 = rig.clock()
    rig.axis.request_errors()
    t_seen = rig.step_until(lambda: rig.axis.age("error") < math.inf, 1.0)
    delay = rig.axis.raw_snapshot().received_at["error"] - t0
    assert delay == pytest.approx(0.061, abs=1e-9)  # the step that took it, + 60 ms
    assert t_seen == pytest.approx(t0 + 0.061, abs=1e-9)  # seen by the host in that step
    rig.drive.set_tx_delay(0.0)
    t0 = rig.clock()
    rig.axis.request_errors()
    rig.step()
    assert rig.axis.raw_snapshot().received_at["error"] - t0 == pytest.approx(0.001, abs=1e-9)


def test_bad_frames_counted_not_raised(wait_until, make_rig):
    rig = make_rig()
    rig.settle()
    for kind in BAD_FRAME_KINDS:
        rig.drive.inject_bad_frame(kind)
    # short, truncated, nan are malformed; unknown_cmd is unknown; bad_enum
    # (axis state 99) is well-formed and delivered
    wait_until(lambda: rig.axis.raw_snapshot().malformed_frames == 3)
    raw = rig.axis.raw_snapshot()
    assert raw.unknown_frames == 1
    assert raw.last_malformed and "\n" not in raw.last_malformed
    assert rig.axis.snapshot().malformed_frames == 3
    # the receive thread survived
    assert rig.axis.wait_for("encoder", 1.0, newer_than=time.monotonic())
    with pytest.raises(ValueError):
        rig.drive.inject_bad_frame("nonsense")


def test_malformed_commands_ignored_by_drive(wait_until, make_rig):
    rig = make_rig()
    rig.host_bus.send(can.Message(arbitration_id=0x027, data=b"\x08", is_extended_id=False))
    rig.host_bus.send(can.Message(arbitration_id=0x027, data=bytes(7), is_extended_id=False))
    wait_until(lambda: rig.drive.state().rx_malformed == 2)
    assert rig.settle().axis_state is AxisState.IDLE
    # the 4-byte form older hosts send is a command: SENSORLESS_CONTROL (5),
    # which this virtual drive does not do, and an unknown state (99)
    for state in (5, 99):
        before = rig.drive.state().rx_frames
        rig.host_bus.send(can.Message(arbitration_id=0x027, data=bytes([state, 0, 0, 0]),
                                      is_extended_id=False))
        wait_until(lambda b=before: rig.drive.state().rx_frames > b)
        st = rig.settle()
        assert st.axis_state is AxisState.IDLE
        assert st.procedure_result is ProcedureResult.INVALID_STATE
    assert rig.drive.state().rx_malformed == 2
    # 8-byte (DBC) and 4-byte (older hosts) Set_Input_Torque both reach the drive
    for data in (struct.pack("<f4x", 0.25), struct.pack("<f", 0.5)):
        rig.host_bus.send(can.Message(arbitration_id=0x02E, data=data, is_extended_id=False))
        torque = struct.unpack_from("<f", data)[0]
        wait_until(lambda t=torque: rig.drive.state().input_torque_nm == t)
    assert rig.drive.state().rx_malformed == 2


def test_other_nodes_and_foreign_frames_ignored(wait_until, make_rig, make_bus):
    rig = make_rig(node_id=1)
    other = make_bus()
    other.send(can.Message(arbitration_id=0x041, data=bytes(7), is_extended_id=False))  # node 2
    other.send(can.Message(arbitration_id=0x029, data=bytes(8), is_extended_id=True))
    arb, data = SetInputTorque(1, 0.1).encode()
    other.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    other.send(can.Message(arbitration_id=0x029, is_remote_frame=True, dlc=8, is_extended_id=False))
    other.send(can.Message(is_error_frame=True))
    rig.settle()
    raw = rig.axis.raw_snapshot()
    assert raw.malformed_frames == 0 and raw.unknown_frames == 0
    wait_until(lambda: rig.axis.raw_snapshot().error_frames == 1)


def test_calibration_and_state_requests(wait_until, make_rig):
    rig = make_rig(calibrated=False, calibration_time_s=0.06)
    rig.axis.arm()
    hb = rig.settle()
    assert hb.axis_state is AxisState.IDLE and hb.procedure_result is ProcedureResult.NOT_CALIBRATED
    rig.axis.request_state(AxisState.FULL_CALIBRATION_SEQUENCE)
    hb = rig.settle()
    assert hb.axis_state is AxisState.FULL_CALIBRATION_SEQUENCE
    assert hb.procedure_result is ProcedureResult.BUSY
    wait_until(lambda: rig.axis.raw_snapshot().heartbeat.axis_state is AxisState.IDLE)
    assert rig.settle().procedure_result is ProcedureResult.SUCCESS
    assert rig.drive.state().calibrated
    rig.axis.request_state(AxisState.HOMING)
    assert rig.settle().procedure_result is ProcedureResult.INVALID_STATE
    rig.axis.request_state(AxisState.STARTUP_SEQUENCE)
    assert rig.settle().procedure_result is ProcedureResult.SUCCESS
    rig.axis.arm()
    assert rig.settle().axis_state is AxisState.CLOSED_LOOP_CONTROL


def test_two_axes_share_one_host_bus(make_bus, wait_until):
    host = make_bus()
    drives = [VirtualODrive(make_bus(), n, heartbeat_period_s=0.02).start() for n in (0, 1)]
    left = ODriveAxis(host, 0, 10.0, 0.0625, direction=-1)
    right = ODriveAxis(host, 1, 10.0, 0.0625)
    try:
        drives[0].set_feedback(1.0, 0.0)
        drives[1].set_feedback(2.0, 0.0)
        # An encoder frame composed before set_feedback may still arrive after
        # it on a loaded machine: wait for the values, not for a frame.
        wait_until(lambda: left.snapshot().motor_pos_rev == 1.0
                   and right.snapshot().motor_pos_rev == 2.0, 2.0, what="both feedbacks")
        left.close()
        left.close()  # idempotent
        t1 = time.monotonic()
        assert right.wait_for("heartbeat", 1.0, newer_than=t1)
    finally:
        right.close()
        for d in drives:
            d.stop()
    assert can.Notifier.find_instances(host) == ()


def test_explicit_notifier(make_bus):
    host = make_bus()
    notifier = can.Notifier(host, [], timeout=0.05)
    drive = VirtualODrive(make_bus(), 5, heartbeat_period_s=0.02).start()
    axis = ODriveAxis(host, 5, notifier=notifier)
    try:
        assert axis.wait_for("heartbeat", 1.0)
    finally:
        axis.close()
        drive.stop()
    assert not notifier.stopped  # not ours to stop
    notifier.stop()


def test_send_failure_raises_one_line(make_rig):
    rig = make_rig()
    rig.host_bus.shutdown()
    with pytest.raises(DriveSendError) as info:
        rig.axis.set_wheel_torque(0.1)
    assert "\n" not in str(info.value) and "node 1" in str(info.value)
    assert rig.axis.raw_snapshot().send_errors == 1


def test_client_argument_validation(make_bus):
    bus = make_bus()
    with pytest.raises(ValueError):
        ODriveAxis(bus, 1, gear_ratio=0.0)
    with pytest.raises(ValueError):
        ODriveAxis(bus, 1, wheel_radius_m=math.nan)
    with pytest.raises(ValueError):
        ODriveAxis(bus, 1, direction=2)
    with pytest.raises(ValueError):
        ODriveAxis(bus, 64)
    axis = ODriveAxis(bus, 1)
    try:
        with pytest.raises(ValueError):
            axis.set_wheel_torque(math.nan)
        assert "node_id=1" in repr(axis)
        assert axis.errors == ODriveError.NONE
    finally:
        axis.close()


def test_virtual_drive_validation(make_bus):
    with pytest.raises(ValueError):
        VirtualODrive(make_bus(), 1, heartbeat_period_s=-1)
    drive = VirtualODrive(make_bus(), 1)
    with pytest.raises(ValueError):
        drive.configure_watchdog(True, 0.0)
    with pytest.raises(ValueError):
        drive.set_tx_delay(-1.0)
    drive.set_feedback(math.nan, math.inf)  # a blown-up plant must not kill the drive
    with drive:
        time.sleep(0.05)
        assert drive.state().tx_frames > 0


def test_unknown_axis_state_keeps_the_error_word(make_bus):
    """Heartbeats carrying DRV_FAULT with state 5 (SENSORLESS_CONTROL in
    0.6.10) or 99 (no firmware's): the client delivers the error word and the
    raw state, and stops calling the drive ARMED."""
    axis = ODriveAxis(make_bus(), 1, 10.0)
    tx = make_bus()
    try:
        for state, err, status in ((8, 0, DriveStatus.ARMED), (5, 0x20, DriveStatus.FAULT),
                                   (8, 0, DriveStatus.ARMED), (99, 0x20, DriveStatus.FAULT)):
            t = time.monotonic()
            tx.send(can.Message(arbitration_id=0x021, is_extended_id=False,
                                data=struct.pack("<IBBBx", err, state, 0, 0)))
            assert axis.wait_for("heartbeat", 1.0, newer_than=t)
            snap = axis.snapshot()
            assert (snap.status, snap.axis_state, snap.errors) == (status, state, err)
            if err:
                assert snap.error_names == ("DRV_FAULT",)
                assert axis.errors == ODriveError.DRV_FAULT
        assert axis.raw_snapshot().malformed_frames == 0
    finally:
        axis.close()
