"""ODrive CAN Simple codec: round trips, golden vectors, strict refusals."""

from __future__ import annotations

import math
import struct

import pytest

from firmware_io import errors
from firmware_io.odrive import codec
from firmware_io.odrive.codec import (
    AxisState,
    BusVoltageCurrent,
    ClearErrors,
    ControlMode,
    EncoderEstimates,
    Estop,
    GetError,
    Heartbeat,
    InputMode,
    ODriveError,
    ProcedureResult,
    RemoteRequest,
    SetAxisState,
    SetControllerMode,
    SetInputTorque,
    SetInputVel,
    SetLimits,
    Torques,
    decode,
)

SAMPLES = [
    Heartbeat(
        3,
        ODriveError.DRV_FAULT | ODriveError.WATCHDOG_TIMER_EXPIRED,
        AxisState.CLOSED_LOOP_CONTROL,
        ProcedureResult.BUSY,
        True,
    ),
    Estop(63),
    GetError(0, ODriveError.ESTOP_REQUESTED, ODriveError.CALIBRATION_ERROR),
    SetAxisState(1, AxisState.CLOSED_LOOP_CONTROL),
    EncoderEstimates(2, 12.5, -3.25),
    SetControllerMode(5, ControlMode.TORQUE, InputMode.PASSTHROUGH),
    SetInputVel(1, -2.5, 0.25),
    SetInputTorque(7, 0.125),
    SetLimits(9, 20.0, 15.5),
    BusVoltageCurrent(4, 24.5, -1.5),
    ClearErrors(6, 1),
    Torques(8, 0.5, 0.375),
    codec.Version(2, 2, 4, 1, 0, 0, 6, 10, 0),
    codec.RxSdo(1, codec.SdoOpcode.WRITE, 0x1234, 0, codec.sdo_value_from_float(0.1)),
    codec.TxSdo(1, 0, 0x0102, 0, 0xDEADBEEF),
    codec.Address(0x3F, 5, 0x3A5C_1234_5678),
    codec.SetInputPos(3, -12.25, 1.5, -0.125),
    codec.SetTrajVelLimit(1, 4.0),
    codec.SetTrajAccelLimits(1, 2.0, 3.0),
    codec.SetTrajInertia(1, 0.015625),
    codec.Iq(0, 3.5, 3.25),
    codec.Temperature(0, 41.5, 60.0),
    codec.Reboot(1, codec.RebootAction.SAVE_CONFIGURATION),
    codec.SetAbsolutePosition(1, 100.5),
    codec.SetPosGain(1, 20.0),
    codec.SetVelGains(1, 0.125, 0.25),
    codec.Powers(1, 48.0, 45.5),
    codec.EnterDfuMode(1),
]

# ODrive's DBC for firmware 0.6.10 (firmware_io/dbc/odrive-cansimple-0.6.10.dbc):
# 8 data bytes for every message except Estop, Enter_DFU_Mode (0), Reboot and
# Clear_Errors (1). tests/firmware_io/test_odrive_dbc_conformance.py reads them
# from the DBC itself.
EXPECTED_LENGTHS = {
    0x00: 8, 0x01: 8, 0x02: 0, 0x03: 8, 0x04: 8, 0x05: 8, 0x06: 8, 0x07: 8,
    0x09: 8, 0x0B: 8, 0x0C: 8, 0x0D: 8, 0x0E: 8, 0x0F: 8, 0x11: 8, 0x12: 8,
    0x13: 8, 0x14: 8, 0x15: 8, 0x16: 1, 0x17: 8, 0x18: 1, 0x19: 8, 0x1A: 8,
    0x1B: 8, 0x1C: 8, 0x1D: 8, 0x1F: 0,
}  # fmt: skip
# the shorter forms older hosts send, accepted on decode: the 4-byte forms of
# the messages whose signals fit 4 bytes, Clear_Errors and Reboot empty (0.5),
# an empty Address (the discovery request, like its RTR)
ALSO_ACCEPTED = {0x07: (4,), 0x0E: (4,), 0x11: (4,), 0x13: (4,), 0x19: (4,), 0x1A: (4,),
                 0x16: (0,), 0x18: (0,), 0x06: (0,)}


def test_every_message_type_has_a_sample():
    assert {type(m) for m in SAMPLES} == set(codec.MESSAGE_TYPES)
    assert set(codec.BY_CMD_ID) == set(EXPECTED_LENGTHS)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: m.NAME)
def test_round_trip(msg):
    arb_id, data = msg.encode()
    assert arb_id == msg.node_id << 5 | msg.CMD_ID
    assert len(data) == EXPECTED_LENGTHS[msg.CMD_ID] == type(msg).payload_length()
    back = decode(arb_id, data)
    assert back == msg
    assert type(back) is type(msg)
    assert back.encode() == (arb_id, data)


def test_golden_set_input_vel():
    arb_id, data = SetInputVel(1, -2.5, 0.25).encode()
    assert arb_id == 0x02D
    assert data == bytes.fromhex("00 00 20 c0 00 00 80 3e")
    assert decode(0x02D, bytes.fromhex("000020c00000803e")) == SetInputVel(1, -2.5, 0.25)


def test_golden_layouts():
    # Set_Axis_State node 0 -> CLOSED_LOOP: id 0x007, u32 8, zero-padded to 8 bytes
    assert SetAxisState(0, AxisState.CLOSED_LOOP_CONTROL).encode() == (
        0x007, b"\x08\0\0\0\0\0\0\0")
    # Heartbeat: u32 error, u8 state, u8 result, u8 traj flag, pad
    hb = Heartbeat(1, ODriveError.ESTOP_REQUESTED, AxisState.IDLE, ProcedureResult.DISARMED)
    assert hb.encode() == (0x021, bytes.fromhex("00 00 00 02 01 03 00 00"))
    assert Estop(2).encode() == (0x042, b"")
    assert SetInputTorque(1, 1.0).encode() == (0x02E, struct.pack("<f", 1.0) + bytes(4))
    assert ClearErrors(0).encode() == (0x018, b"\x00")


def test_golden_new_messages():
    # Set_Input_Pos: f32 pos, int16 vel_ff and torque_ff in 0.001 steps
    assert codec.SetInputPos(1, 1.0, 1.5, -0.25).encode() == (
        0x02C, struct.pack("<fhh", 1.0, 1500, -250))
    assert codec.SetInputPos(1, 0.0, 0.0014, 0.0).vel_ff_rev_s == 1 * codec.FF16_SCALE
    with pytest.raises(errors.ValueRangeError):
        codec.SetInputPos(1, 0.0, 32.8, 0.0)  # beyond int16 counts
    # RxSdo: u8 opcode, u16 endpoint, u8 reserved, u32 value
    sdo = codec.RxSdo(0, codec.SdoOpcode.WRITE, 0x0123, 0, codec.sdo_value_from_float(0.5))
    assert sdo.encode() == (0x004, bytes.fromhex("01 23 01 00") + struct.pack("<f", 0.5))
    assert codec.sdo_value_to_float(sdo.value) == 0.5
    # Address: u8 node id, 48-bit serial
    assert codec.Address(0x3F, 2, 0x0000_0102_0304).encode() == (
        0x7E6, bytes.fromhex("02 04 03 02 01 00 00 00"))
    assert decode(0x7E6, b"") == RemoteRequest(0x3F, 0x06)  # discovery request
    assert decode(0x7E6, b"", is_remote=True) == RemoteRequest(0x3F, 0x06)
    # Reboot: one action byte; empty = reboot
    assert codec.Reboot(0, codec.RebootAction.SAVE_CONFIGURATION).encode() == (0x016, b"\x01")
    assert decode(0x016, b"") == codec.Reboot(0, codec.RebootAction.REBOOT)
    assert decode(0x016, b"\x07").action == 7  # unknown action kept
    assert codec.EnterDfuMode(0).encode() == (0x01F, b"")
    v = decode(0x000, bytes([2, 4, 4, 0, 0, 6, 10, 0]))
    assert v.firmware == (0, 6, 10) and v.hw_version_major == 4
    # Get_* answer RTRs
    assert {0x00, 0x06, 0x14, 0x15, 0x1D} <= codec.REQUESTABLE_CMD_IDS


def test_enum_values_match_odrive_0_6():
    assert AxisState.IDLE == 1 and AxisState.CLOSED_LOOP_CONTROL == 8
    assert AxisState.ENCODER_INDEX_SEARCH == 6 and AxisState.ENCODER_OFFSET_CALIBRATION == 7
    assert (ControlMode.VOLTAGE, ControlMode.TORQUE, ControlMode.VELOCITY) == (0, 1, 2)
    assert ControlMode.POSITION == 3 and InputMode.PASSTHROUGH == 1
    assert ODriveError.WATCHDOG_TIMER_EXPIRED == 0x1000000
    assert ODriveError.ESTOP_REQUESTED == 0x2000000
    assert ODriveError.DRV_FAULT == 0x20
    assert ODriveError.CALIBRATION_ERROR == 0x40000000


def test_coercion_of_plain_ints():
    m = SetAxisState(1, 8)
    assert m.requested_state is AxisState.CLOSED_LOOP_CONTROL
    assert decode(*m.encode()).requested_state is AxisState.CLOSED_LOOP_CONTROL
    g = decode(0x023, struct.pack("<II", 0x20, 0x80000000))
    assert g.active_errors == ODriveError.DRV_FAULT
    assert int(g.disarm_reason) == 0x80000000  # unknown bit kept, not dropped
    assert codec.error_names(0x80000020) == ("DRV_FAULT", "0x80000000")


def test_heartbeat_reserved_bits_ignored():
    data = bytes.fromhex("00 00 00 00 08 01 fe ff")  # traj bit 0 clear, reserved bits set
    hb = decode(0x001, data)
    assert hb.trajectory_done is False and hb.axis_state is AxisState.CLOSED_LOOP_CONTROL
    assert decode(0x001, bytes.fromhex("00000000080101 00".replace(" ", ""))).trajectory_done


def test_clear_errors_empty_payload_accepted():
    assert decode(0x038, b"") == ClearErrors(1, 0)
    with pytest.raises(errors.FrameLengthError):
        decode(0x038, b"\x00\x00")


def test_short_forms_of_older_hosts_accepted():
    # Set_Axis_State and Set_Input_Torque as 4 bytes (slipd before it followed
    # the DBC, and other older hosts): same frame as the 8-byte form
    assert decode(0x027, struct.pack("<I", 8)) == SetAxisState(1, AxisState.CLOSED_LOOP_CONTROL)
    assert decode(0x027, struct.pack("<I4x", 8)) == SetAxisState(1, AxisState.CLOSED_LOOP_CONTROL)
    assert decode(0x02E, struct.pack("<f", -0.5)) == SetInputTorque(1, -0.5)
    assert decode(0x02E, struct.pack("<f4x", -0.5)) == SetInputTorque(1, -0.5)
    # padding bytes are not looked at (cantools does not either)
    assert decode(0x02E, struct.pack("<f", -0.5) + b"\xff" * 4) == SetInputTorque(1, -0.5)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: m.NAME)
def test_every_length_0_to_8(msg):
    """Frames of every length 0-8: the DBC length and the older short forms
    decode to the same frame; every other length is one clear line."""
    arb_id, data = msg.encode()
    accepted = {EXPECTED_LENGTHS[msg.CMD_ID], *ALSO_ACCEPTED.get(msg.CMD_ID, ())}
    for n in range(9):
        cut = (data + bytes(9))[:n]
        if n in accepted:
            back = decode(arb_id, cut)
            if n == len(data):
                assert back == msg
            elif msg.CMD_ID == 0x06:
                assert back == RemoteRequest(msg.node_id, 0x06)
            else:  # read as zero-padded to the DBC length
                assert back == decode(arb_id, cut + bytes(len(data) - n))
                assert back.encode() == (arb_id, cut + bytes(len(data) - n))
            continue
        with pytest.raises(errors.FrameLengthError) as info:
            decode(arb_id, cut)
        assert info.value.code == 10
        text = str(info.value)
        assert "\n" not in text
        assert msg.NAME in text and f"got {n}" in text and f"needs {len(data)}" in text


def test_long_payload_refused():
    with pytest.raises(errors.FrameLengthError):
        decode(0x029, bytes(9))


@pytest.mark.parametrize("cmd", sorted(set(range(32)) - set(EXPECTED_LENGTHS)))
def test_unknown_command_refused(cmd):
    with pytest.raises(errors.UnknownCommandError) as info:
        decode(cmd | 1 << 5, bytes(8))
    assert info.value.code == 11


@pytest.mark.parametrize("arb_id", [-1, 0x800, 0x1FFFFFFF, 1 << 40])
def test_bad_arbitration_id(arb_id):
    with pytest.raises(errors.ArbitrationIdError) as info:
        decode(arb_id, bytes(8))
    assert info.value.code == 12


def test_extended_id_refused():
    with pytest.raises(errors.ArbitrationIdError):
        decode(0x029, bytes(8), is_extended_id=True)


@pytest.mark.parametrize("node", [-1, 64, 1000])
def test_node_id_out_of_range(node):
    with pytest.raises(errors.NodeIdError) as info:
        SetInputTorque(node, 0.0)
    assert info.value.code == 13
    with pytest.raises(errors.NodeIdError):
        codec.arbitration_id(node, 1)
    with pytest.raises(errors.NodeIdError):
        RemoteRequest(node, 0x09)


def test_node_id_type():
    with pytest.raises(errors.NodeIdError):
        SetInputTorque(True, 0.0)  # type: ignore[arg-type]
    with pytest.raises(errors.NodeIdError):
        SetInputTorque(1.0, 0.0)  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("cmd", [0x09, 0x0D, 0x0E, 0x0F, 0x11, 0x12, 0x13, 0x14, 0x15, 0x17,
                                 0x19, 0x1A, 0x1B, 0x1C, 0x1D])
def test_non_finite_refused_both_ways(cmd, bad):
    cls = codec.BY_CMD_ID[cmd]
    n = len(cls.LAYOUT)
    for i in range(n):
        values = [1.0] * n
        values[i] = bad
        with pytest.raises(errors.NonFiniteError) as info:
            cls(1, *values)
        assert info.value.code == 14
        data = struct.pack("<" + "f" * n, *values)
        with pytest.raises(errors.NonFiniteError):
            decode(1 << 5 | cmd, data)


def test_float32_overflow_and_types_refused():
    with pytest.raises(errors.ValueRangeError):
        SetInputTorque(0, 1e39)
    with pytest.raises(errors.ValueRangeError):
        SetInputTorque(0, "1.0")  # type: ignore[arg-type]
    with pytest.raises(errors.ValueRangeError):
        SetInputTorque(0, True)  # type: ignore[arg-type]


def test_unknown_enum_values_kept_as_ints():
    """A value the tables do not know never drops the frame: it is kept as
    the plain int, and the error words beside it arrive."""
    # 5 is SENSORLESS_CONTROL in 0.6.10
    assert decode(0x027, struct.pack("<I4x", 5)).requested_state is AxisState.SENSORLESS_CONTROL
    sa = decode(0x027, struct.pack("<I4x", 99)).requested_state
    assert sa == 99 and type(sa) is int
    m = decode(0x02B, struct.pack("<II", 4, 99))
    assert (m.control_mode, m.input_mode) == (4, 99)
    assert type(m.control_mode) is int and type(m.input_mode) is int
    for state in (5, 99):
        hb = decode(0x021, struct.pack("<IBBBx", ODriveError.DRV_FAULT, state, 16, 0))
        assert hb.axis_error == ODriveError.DRV_FAULT
        assert int(hb.axis_state) == state and hb.procedure_result == 16
        assert hb.encode() == (0x021, struct.pack("<IBBBx", 0x20, state, 16, 0))
    assert Heartbeat(0, 0, 99).axis_state == 99  # constructed the same way
    assert codec.enum_name(AxisState, 99) == "99 (unknown AxisState)"
    assert codec.enum_name(AxisState, 5) == "SENSORLESS_CONTROL"


def test_out_of_range_values_refused():
    with pytest.raises(errors.ValueRangeError):
        SetAxisState(0, 1 << 32)
    with pytest.raises(errors.ValueRangeError):
        ClearErrors(0, 256)
    with pytest.raises(errors.ValueRangeError):
        Heartbeat(0, trajectory_done=2)  # type: ignore[arg-type]


@pytest.mark.parametrize("cmd", sorted(codec.REQUESTABLE_CMD_IDS))
def test_remote_requests(cmd):
    req = decode(cmd | 2 << 5, b"", is_remote=True)
    assert req == RemoteRequest(2, cmd)
    assert req.response_type.CMD_ID == cmd
    assert req.dlc == 8
    assert req.encode() == (cmd | 2 << 5, b"")
    with pytest.raises(errors.RemoteFrameError) as info:
        decode(cmd | 2 << 5, bytes(8), is_remote=True)
    assert info.value.code == 16


@pytest.mark.parametrize("cmd", sorted(set(EXPECTED_LENGTHS) - codec.REQUESTABLE_CMD_IDS))
def test_remote_frame_for_command_refused(cmd):
    with pytest.raises(errors.RemoteFrameError):
        decode(cmd | 1 << 5, b"", is_remote=True)
    with pytest.raises(errors.RemoteFrameError):
        RemoteRequest(1, cmd)


def test_payload_type_checked():
    with pytest.raises(errors.FrameLengthError):
        decode(0x029, 8)  # type: ignore[arg-type]
    assert decode(0x029, bytearray(8)) == EncoderEstimates(1, 0.0, 0.0)
    assert decode(0x029, memoryview(bytes(8))) == EncoderEstimates(1, 0.0, 0.0)


def test_frame_errors_are_value_errors_and_pickle():
    import pickle

    e = errors.FrameLengthError("a\nb")
    assert isinstance(e, ValueError) and str(e) == "a b"
    assert str(pickle.loads(pickle.dumps(e))) == "a b"


def test_error_names_equal_the_flags_own_decoding():
    """The precomputed bit table decodes as iterating ODriveError does."""
    import random

    def by_the_enum(value: int) -> tuple[str, ...]:
        names, rest = [], value
        for member in codec.ODriveError:
            if member.value and rest & member.value:
                names.append(member.name)
                rest &= ~member.value
        return tuple(names) + tuple(f"0x{1 << b:08x}" for b in range(32) if rest >> b & 1)

    rng = random.Random(3)
    values = [0, 1, 0xFFFFFFFF, 0x80000020] + [rng.getrandbits(32) for _ in range(500)]
    for v in values:
        assert codec.error_names(v) == by_the_enum(v), hex(v)
