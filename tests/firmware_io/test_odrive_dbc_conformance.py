"""The codec against ODrive's own DBC for firmware 0.6.10, with cantools.

``firmware_io/dbc/odrive-cansimple-0.6.10.dbc`` is ODrive Robotics' file,
copied unchanged (its hash is checked here). Message by message and signal by
signal: every message slipd knows has the DBC's id, length, direction and
signals; slipd's encoding decodes strictly with cantools (exact length, no
excess) to the same values, and cantools' encoding decodes with slipd to the
same frame.
"""

from __future__ import annotations

import hashlib
import math

import cantools
import odrive_frames
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_io import errors
from firmware_io.dbc import DBC_PATH, ODRIVE_DBC_PATH
from firmware_io.dbc.generate import SIGNAL_NAMES, value_names
from firmware_io.odrive import codec

ODRIVE_SHA256 = "b7fef5e257c1ce6e3095a57d9f999ed5d2004c9bb2b05aae4914378b2fbd4b5c"
ODRIVE = cantools.database.load_file(str(ODRIVE_DBC_PATH))
SLIPD = cantools.database.load_file(str(DBC_PATH))
ODRIVE_NODES = range(8)  # the DBC spells out nodes 0-7


def odrive_message(node: int, cls: type) -> cantools.database.Message:
    return ODRIVE.get_message_by_frame_id(node << 5 | cls.CMD_ID)


def strict_decode(msg: cantools.database.Message, data: bytes) -> dict:
    """cantools at its strictest: exact length, raw enum values."""
    return msg.decode(data, decode_choices=False, scaling=True,
                      allow_truncated=False, allow_excess=False)


def signal_values(frame: codec._Frame) -> dict[str, float | int]:
    out: dict[str, float | int] = {}
    for field, _code, kind in frame.LAYOUT:
        value = getattr(frame, field)
        out[SIGNAL_NAMES[(frame.CMD_ID, field)]] = (
            float(value) if kind in ("f32", "ff16") else int(value))
    return out


def test_reference_file_is_odrives_0_6_10_dbc():
    assert hashlib.sha256(ODRIVE_DBC_PATH.read_bytes()).hexdigest() == ODRIVE_SHA256
    assert ODRIVE.version == "0.6.10"
    assert len({m.frame_id & 0x1F for m in ODRIVE.messages}) == 28  # the CAN Simple 0.6 set


def test_codec_knows_the_whole_set():
    """Every command of ODrive's DBC, by id and by name."""
    theirs = {m.frame_id & 0x1F: m.name.split("_", 1)[1] for m in ODRIVE.messages}
    assert {cls.CMD_ID: cls.NAME for cls in codec.MESSAGE_TYPES} == theirs


def test_lengths_as_the_dbc_says():
    """8 data bytes for every message but Estop and Enter_DFU_Mode (0) and
    Reboot and Clear_Errors (1)."""
    lengths = {m.name.split("_", 1)[1]: m.length for m in ODRIVE.messages}
    assert {n: v for n, v in lengths.items() if v != 8} == {
        "Estop": 0, "Enter_DFU_Mode": 0, "Reboot": 1, "Clear_Errors": 1}
    for cls in codec.MESSAGE_TYPES:
        assert cls.LENGTH == cls.payload_length() == lengths[cls.NAME], cls.NAME


@pytest.mark.parametrize("node", ODRIVE_NODES)
@pytest.mark.parametrize("cls", codec.MESSAGE_TYPES, ids=lambda c: c.NAME)
def test_message_table_matches_odrive(node, cls):
    msg = odrive_message(node, cls)
    assert msg.name == f"Axis{node}_{cls.NAME}"
    assert not msg.is_extended_frame
    assert msg.length == cls.LENGTH
    assert {s.name for s in msg.signals} == {
        SIGNAL_NAMES[(cls.CMD_ID, f)] for f, _c, _k in cls.LAYOUT}
    if cls.BOTH_WAYS:
        assert msg.senders == ["Master", f"ODrive_Axis{node}"]
    else:
        assert msg.senders == [f"ODrive_Axis{node}" if cls.FROM_DRIVE else "Master"]


@pytest.mark.parametrize("cls", codec.MESSAGE_TYPES, ids=lambda c: c.NAME)
def test_signals_match_odrive(cls):
    """slipd_odrive.dbc (generated from the codec's layout) agrees with
    ODrive's DBC signal by signal: position, width, sign, float, scale, value
    names."""
    for node in (0, 1):
        theirs = odrive_message(node, cls)
        ours = SLIPD.get_message_by_frame_id(node << 5 | cls.CMD_ID)
        assert (ours.name, ours.length, ours.senders) == (theirs.name, theirs.length,
                                                          theirs.senders)
        assert len(ours.signals) == len(theirs.signals)
        for t in theirs.signals:
            o = ours.get_signal_by_name(t.name)
            assert (o.start, o.length, o.byte_order, o.is_signed, o.is_float,
                    o.scale, o.offset, o.is_multiplexer) == (
                        t.start, t.length, t.byte_order, t.is_signed, t.is_float,
                        t.scale, t.offset, t.is_multiplexer), t.name
            want = {int(k): str(v) for k, v in (t.choices or {}).items()}
            got = {int(k): str(v) for k, v in (o.choices or {}).items()}
            assert got == want, t.name


def test_enum_tables_match_odrive():
    """Every value name ODrive's DBC gives is slipd's, by value (state 5
    SENSORLESS_CONTROL included), and the error words' tables are ODrive's."""
    tables = {
        (0x01, "Axis_State"): codec.AxisState,
        (0x01, "Procedure_Result"): codec.ProcedureResult,
        (0x01, "Axis_Error"): codec.ODriveError,
        (0x03, "Active_Errors"): codec.ODriveError,
        (0x03, "Disarm_Reason"): codec.ODriveError,
        (0x07, "Axis_Requested_State"): codec.AxisState,
        (0x0B, "Control_Mode"): codec.ControlMode,
        (0x0B, "Input_Mode"): codec.InputMode,
    }
    for (cmd, sig), kind in tables.items():
        choices = ODRIVE.get_message_by_frame_id(cmd).get_signal_by_name(sig).choices
        assert {int(k): str(v) for k, v in choices.items()} == value_names(kind), sig
    assert codec.AxisState.SENSORLESS_CONTROL == 5


def _check_against_odrive(frame: codec._Frame) -> None:
    arb_id, data = frame.encode()
    msg = ODRIVE.get_message_by_frame_id(arb_id)
    assert len(data) == msg.length
    # slipd -> cantools (strict)
    decoded = strict_decode(msg, data) if msg.signals else {}
    expected = signal_values(frame)
    assert set(decoded) == set(expected)
    for name, value in expected.items():
        assert decoded[name] == value, name
        assert isinstance(decoded[name], float) == isinstance(value, float), name
    # cantools -> slipd
    encoded = bytes(msg.encode(expected, scaling=True, strict=True)) if msg.signals \
        else bytes(msg.length)
    assert encoded == data
    assert codec.decode(arb_id, encoded) == frame


@settings(max_examples=600, deadline=None)
@given(frame=odrive_frames.frames(nodes=st.sampled_from(ODRIVE_NODES)))
def test_codec_and_odrive_dbc_agree(frame):
    _check_against_odrive(frame)


@pytest.mark.parametrize("cls", codec.MESSAGE_TYPES, ids=lambda c: c.NAME)
def test_each_message_both_ways(cls):
    """One frame of every type with every field non-zero where it can be
    (no type left to chance), and its all-zero frame."""
    args = []
    for i, (_f, code, kind) in enumerate(cls.LAYOUT):
        if kind == "f32":
            args.append(-1.5 - i)
        elif kind == "ff16":
            args.append(-1.25 + i * 0.001)
        elif kind == "bool":
            args.append(True)
        elif code == "6s":
            args.append(0x123456789ABC)
        else:
            args.append(5 + i)
    for frame in (cls(3, *args), cls(7)):
        _check_against_odrive(frame)


def test_unknown_enum_values_agree_with_cantools():
    # axis state 99 with DRV_FAULT: cantools decodes it raw, so does slipd
    msg = odrive_message(1, codec.Heartbeat)
    data = bytes(msg.encode({"Axis_Error": 0x20, "Axis_State": 99, "Procedure_Result": 0,
                             "Trajectory_Done_Flag": 0}))
    hb = codec.decode(msg.frame_id, data)
    assert hb.axis_state == 99 and hb.axis_error == codec.ODriveError.DRV_FAULT


@pytest.mark.parametrize("cls", codec.MESSAGE_TYPES, ids=lambda c: c.NAME)
def test_every_length_0_to_8(cls):
    """Frames of every length 0-8 for every command: the DBC's length and the
    short forms older hosts send decode; every other length is refused with a
    one-line FrameLengthError, as cantools refuses it."""
    for node in (0, 5):
        arb_id, data = cls(node).encode()
        msg = odrive_message(node, cls)
        for n in range(9):
            cut = (data + bytes(9))[:n]
            if n == msg.length or n in cls.ALT_LENGTHS:
                assert isinstance(codec.decode(arb_id, cut), (cls, codec.RemoteRequest))
                continue
            with pytest.raises(errors.FrameLengthError) as info:
                codec.decode(arb_id, cut)
            text = str(info.value)
            assert "\n" not in text and cls.NAME in text and f"got {n}" in text
            if msg.signals:
                with pytest.raises(cantools.database.errors.DecodeError):
                    strict_decode(msg, cut)


def test_short_forms_are_zero_padded_dbc_frames():
    """The 4-byte forms older hosts send are the DBC frame without its
    zero padding: they decode to what cantools decodes from the padded one."""
    short = [cls for cls in codec.MESSAGE_TYPES if 4 in cls.ALT_LENGTHS]
    assert {codec.SetAxisState, codec.SetInputTorque} <= set(short)
    for cls in short:
        frame = cls(2, *[8 if k is codec.AxisState else 0.75 for _f, _c, k in cls.LAYOUT])
        arb_id, data = frame.encode()
        assert data[4:] == bytes(4)
        assert codec.decode(arb_id, data[:4]) == frame
        assert strict_decode(odrive_message(2, cls), data) == signal_values(frame)


def test_remote_requests_have_the_dbc_length():
    for cmd in codec.REQUESTABLE_CMD_IDS:
        req = codec.RemoteRequest(1, cmd)
        assert req.dlc == ODRIVE.get_message_by_frame_id(1 << 5 | cmd).length
        assert math.isfinite(req.dlc)
