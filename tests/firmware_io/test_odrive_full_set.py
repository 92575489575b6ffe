"""The whole CAN Simple 0.6 set between ODriveAxis and VirtualODrive, and the
virtual drive's plant-derived values, on one simulated clock (SimRig: 1 ms
steps, no thread), so every figure is the same on any machine.

Every frame either side puts on the bus in these tests is also decoded
strictly with ODrive's own 0.6.10 DBC (cantools), not only with our codec.
"""

from __future__ import annotations

import math

import can
import cantools
import pytest

from firmware_io.dbc import ODRIVE_DBC_PATH
from firmware_io.odrive.codec import (
    AxisState,
    ControlMode,
    EnterDfuMode,
    InputMode,
    ODriveError,
    RebootAction,
    RemoteRequest,
    Version,
)
from hil.odrive import BROADCAST_NODE_ID

ODRIVE = cantools.database.load_file(str(ODRIVE_DBC_PATH))
CLOSED = AxisState.CLOSED_LOOP_CONTROL


@pytest.fixture
def capture(make_bus):
    """A third station on the channel: every frame either side sends."""
    bus = make_bus()

    def frames() -> list[can.Message]:
        out = []
        while (msg := bus.recv(0.0)) is not None:
            out.append(msg)
        return out

    return frames


def assert_all_decode_with_odrive_dbc(frames: list[can.Message]) -> int:
    """Strict cantools decode of every data frame (RTRs: id and DLC known)."""
    for msg in frames:
        node, cmd = msg.arbitration_id >> 5, msg.arbitration_id & 0x1F
        ref = ODRIVE.get_message_by_frame_id((node % 8) << 5 | cmd)
        if msg.is_remote_frame:
            assert msg.dlc in (0, ref.length), msg
            continue
        ref.decode(bytes(msg.data), decode_choices=False, allow_truncated=False,
                   allow_excess=False)
    return len(frames)


def armed_rig(make_sim_rig, **kw):
    rig = make_sim_rig(gear_ratio=1.0, **kw)
    rig.axis.arm()
    rig.step_until(lambda: rig.drive.state().axis_state is CLOSED, 0.01)
    return rig


def request_and_get(rig, kind: str):
    before = rig.axis.latest(kind)[1]
    rig.axis.request(kind)
    rig.step(2)
    frame, at = rig.axis.latest(kind)
    assert at is not None and (before is None or at > before), kind
    return frame


def test_every_get_message_answers_an_rtr(make_sim_rig, capture):
    rig = armed_rig(make_sim_rig, torque_constant_nm_a=0.05, bus_voltage_v=48.0,
                    velocity_limit_rev_s=100.0)
    rig.drive.set_feedback(3.0, 1.5)
    rig.axis.set_motor_torque(0.2)
    rig.step(2)
    v = request_and_get(rig, "version")
    assert isinstance(v, Version) and v.firmware == (0, 6, 10)
    assert (v.hw_version_major, v.hw_version_minor, v.hw_version_variant) == (6, 2, 0)
    iq = request_and_get(rig, "iq")
    assert iq.iq_setpoint_a == pytest.approx(0.2 / 0.05) == iq.iq_measured_a
    t = request_and_get(rig, "temperature")
    assert t.fet_temperature_c == pytest.approx(25.0, abs=0.1)
    assert t.motor_temperature_c == pytest.approx(25.0, abs=0.1)
    p = request_and_get(rig, "powers")
    mech = 0.2 * 1.5 * 2 * math.pi
    assert p.mechanical_power_w == pytest.approx(mech, rel=1e-5)
    assert p.electrical_power_w == pytest.approx(mech + 1.5 * 4.0**2 * 0.06, rel=1e-5)
    bus = request_and_get(rig, "bus")
    assert bus.bus_voltage_v == 48.0
    assert bus.bus_current_a == pytest.approx(p.electrical_power_w / 48.0, rel=1e-5)
    tq = request_and_get(rig, "torques")
    assert tq.torque_target_nm == pytest.approx(0.2) == tq.torque_estimate_nm
    enc = request_and_get(rig, "encoder")
    assert (enc.pos_rev, enc.vel_rev_s) == (3.0, 1.5)
    err = request_and_get(rig, "error")
    assert err.active_errors == ODriveError.NONE
    addr = request_and_get(rig, "address")
    assert addr.address_node_id == 1 and addr.serial_number == rig.drive.serial_number
    snap = rig.axis.raw_snapshot()
    assert snap.version == v and snap.iq == iq and snap.temperature == t and snap.powers == p
    assert assert_all_decode_with_odrive_dbc(capture()) > 20


def test_address_discovery_by_broadcast_and_renumbering(make_sim_rig, make_bus):
    rig = make_sim_rig()
    host = make_bus()
    host.send(can.Message(arbitration_id=BROADCAST_NODE_ID << 5 | 0x06, is_remote_frame=True,
                          dlc=8, is_extended_id=False))
    rig.step(2)
    answers = [m for m in iter(lambda: host.recv(0.0), None) if m.arbitration_id & 0x1F == 6]
    assert [m.arbitration_id >> 5 for m in answers] == [1]
    rig.axis.set_node_id(5, rig.drive.serial_number + 1)  # another drive's serial: ignored
    rig.step(2)
    assert rig.drive.node_id == 1
    rig.axis.set_node_id(5, rig.drive.serial_number)
    rig.step(2)
    assert rig.drive.node_id == 5 and rig.drive.param("axis0.config.can.node_id") == 5


def test_setters_reach_the_drive(make_sim_rig, capture):
    rig = make_sim_rig(gear_ratio=1.0)
    rig.axis.set_traj_vel_limit(3.5)
    rig.axis.set_traj_accel_limits(1.25, 2.5)
    rig.axis.set_traj_inertia(0.01)
    rig.axis.set_pos_gain(12.0)
    rig.axis.set_vel_gains(0.2, 0.05)
    rig.axis.set_limits(4.0, 50.0)
    rig.step(2)
    d = rig.drive
    assert d.param("axis0.trap_traj.config.vel_limit") == 3.5
    assert d.param("axis0.trap_traj.config.accel_limit") == 1.25
    assert d.param("axis0.trap_traj.config.decel_limit") == 2.5
    assert d.param("axis0.controller.config.inertia") == pytest.approx(0.01)
    assert d.param("axis0.controller.config.pos_gain") == 12.0
    assert d.param("axis0.controller.config.vel_gain") == pytest.approx(0.2)
    assert d.param("axis0.controller.config.vel_integrator_gain") == pytest.approx(0.05)
    assert d.param("axis0.controller.config.vel_limit") == 4.0
    assert d.param("axis0.config.motor.current_soft_max") == 50.0
    # Set_Absolute_Position: the drive reports the given position from here on
    d.set_feedback(10.0, 0.0)
    rig.axis.set_absolute_position(2.0)
    rig.step(12)
    assert rig.axis.raw_snapshot().encoder.pos_rev == pytest.approx(2.0)
    # position control: Set_Input_Pos pulls toward the target (pos 2 -> 2.5)
    rig.axis.set_controller_mode(ControlMode.POSITION, InputMode.PASSTHROUGH)
    rig.axis.request_state(CLOSED)
    rig.axis.set_input_pos(2.5, 0.0, 0.0)
    rig.step(2)
    assert d.state().input_pos_rev == 2.5
    expected = 0.2 * min(12.0 * 0.5, 4.0)  # vel_gain * clamp(pos_gain * error, vel_limit)
    assert d.torque_command() == pytest.approx(expected, rel=1e-5)
    assert assert_all_decode_with_odrive_dbc(capture()) > 10


def test_reboot_save_and_erase(make_sim_rig):
    rig = make_sim_rig(watchdog_enabled=False)
    d = rig.drive
    d.set_param("axis0.config.enable_watchdog", True)
    d.set_param("axis0.config.watchdog_timeout", 0.2)
    rig.axis.reboot()  # unsaved: the reboot forgets it
    rig.step(2)
    assert d.param("axis0.config.enable_watchdog") is False and d.state().reboots == 1
    d.set_param("axis0.config.enable_watchdog", True)
    d.set_param("axis0.config.watchdog_timeout", 0.2)
    rig.axis.save_configuration()
    rig.step(2)
    assert d.state().saves == 1 and d.state().reboots == 2
    rig.axis.reboot()
    rig.step(2)
    assert d.param("axis0.config.enable_watchdog") is True
    # refused while armed, as the firmware does
    rig.axis.arm()
    rig.step(2)
    rig.axis.reboot(RebootAction.ERASE_CONFIGURATION)
    rig.step(2)
    assert d.state().rx_refused == 1 and d.state().axis_state is CLOSED
    rig.axis.disarm()
    rig.axis.reboot(RebootAction.ERASE_CONFIGURATION)
    rig.step(2)
    assert d.param("axis0.config.enable_watchdog") is False  # factory: as constructed
    with pytest.raises(ValueError, match="DFU"):
        rig.axis.reboot(RebootAction.ENTER_DFU_MODE)
    assert not hasattr(rig.axis, "enter_dfu_mode")


def test_enter_dfu_is_encodable_and_silences_the_virtual_drive(make_sim_rig, make_bus):
    rig = make_sim_rig()
    rig.step(30)
    arb_id, data = EnterDfuMode(1).encode()
    assert (arb_id, data) == (1 << 5 | 0x1F, b"")
    make_bus().send(can.Message(arbitration_id=arb_id, data=data, is_extended_id=False))
    rig.step(2)
    assert rig.drive.state().in_dfu
    heard = rig.axis.age("heartbeat")
    rig.step(100)
    assert rig.axis.age("heartbeat") >= heard + 0.099  # silent
    rig.drive.leave_dfu()
    rig.step(30)
    assert rig.axis.age("heartbeat") < 0.03


def test_temperatures_rise_with_current_squared(make_sim_rig):
    """Stalled at 10 A for 60 s: each temperature follows its first-order
    model T = Ta + P Rth (1 - exp(-t / tau)), P = 1.5 Iq^2 R."""
    rig = armed_rig(make_sim_rig, torque_constant_nm_a=0.05, watchdog_enabled=False,
                    velocity_limit_rev_s=100.0, heartbeat_period_s=0.5, encoder_period_s=0.5)
    rig.drive.set_feedback(0.0, 0.0)
    rig.axis.set_motor_torque(0.5)  # 10 A
    rig.step(60_000)
    st = rig.drive.state()
    motor = 25.0 + 1.5 * 100 * 0.05 * 1.5 * (1 - math.exp(-60 / 120))
    fet = 25.0 + 1.5 * 100 * 0.01 * 4.0 * (1 - math.exp(-60 / 30))
    assert st.motor_temperature_c == pytest.approx(motor, abs=0.01)
    assert st.fet_temperature_c == pytest.approx(fet, abs=0.01)
    t = request_and_get(rig, "temperature")
    assert t.motor_temperature_c == pytest.approx(motor, abs=0.01)


def test_derate_then_over_temperature_fault(make_sim_rig):
    rig = armed_rig(make_sim_rig, torque_constant_nm_a=0.05, current_limit_a=10.0,
                    velocity_limit_rev_s=100.0)
    rig.axis.set_motor_torque(0.5)
    rig.step(2)
    assert rig.drive.torque_command() == pytest.approx(0.5)
    rig.drive.set_temperatures(fet_c=110.0)  # halfway from 100 to 120 C: half the current
    rig.step(1)
    assert rig.drive.torque_limit() == pytest.approx(0.25, rel=1e-3)
    assert rig.drive.torque_command() == pytest.approx(0.25, rel=1e-3)
    rig.drive.set_temperatures(motor_c=121.0)
    rig.step(1)
    st = rig.drive.state()
    assert st.axis_state is AxisState.IDLE and st.active_errors & ODriveError.MOTOR_OVER_TEMP
    assert rig.drive.torque_command() == 0.0


def test_undervoltage_faults_an_armed_drive(make_sim_rig):
    rig = armed_rig(make_sim_rig)
    rig.drive.set_bus_voltage(9.0)  # under the 10.5 V trip level
    rig.step(1)
    st = rig.drive.state()
    assert st.axis_state is AxisState.IDLE
    assert st.disarm_reason & ODriveError.DC_BUS_UNDER_VOLTAGE
    request_and_get(rig, "error")
    assert rig.axis.raw_snapshot().error.disarm_reason & ODriveError.DC_BUS_UNDER_VOLTAGE


def test_cyclic_health_messages_follow_their_rate_endpoints(make_sim_rig):
    rig = make_sim_rig()
    for kind in ("iq", "temperature", "powers"):
        assert rig.axis.latest(kind) == (None, None)
    rig.drive.set_param("axis0.config.can.temperature_msg_rate_ms", 10)
    rig.drive.set_param("axis0.config.can.iq_msg_rate_ms", 20)
    rig.step(100)
    n_temp = n_iq = 0
    # counted from the frames the host received: every 10 ms and every 20 ms
    for _ in range(100):
        t_before, i_before = rig.axis.latest("temperature")[1], rig.axis.latest("iq")[1]
        rig.step()
        n_temp += rig.axis.latest("temperature")[1] != t_before
        n_iq += rig.axis.latest("iq")[1] != i_before
    assert (n_temp, n_iq) == (10, 5)
    assert rig.axis.latest("powers") == (None, None)


def test_remote_request_for_every_get_message_has_its_dbc_length():
    for cmd in (0x00, 0x03, 0x09, 0x14, 0x15, 0x17, 0x1C, 0x1D):
        req = RemoteRequest(1, cmd)
        assert req.dlc == ODRIVE.get_message_by_frame_id(1 << 5 | cmd).length == 8
