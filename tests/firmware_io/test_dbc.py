"""slipd_odrive.dbc agrees with the codec (cantools both ways)."""

from __future__ import annotations

import cantools
import odrive_frames
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_io.dbc import DBC_PATH
from firmware_io.dbc.generate import SIGNAL_NAMES, generate, main
from firmware_io.odrive import codec

DB = cantools.database.load_file(str(DBC_PATH))
NODES = (0, 1)


def test_committed_dbc_is_up_to_date():
    assert DBC_PATH.read_text(encoding="ascii") == generate(NODES)


def test_generator_cli(tmp_path, capsys):
    out = tmp_path / "x.dbc"
    assert main(["--nodes", "0,1,2", "-o", str(out)]) == 0
    db = cantools.database.load_file(str(out))
    assert len(db.messages) == 3 * len(codec.MESSAGE_TYPES)
    assert db.get_message_by_name("Axis2_Heartbeat").frame_id == 2 << 5 | 1
    assert main(["--nodes", "5", "-o", "-"]) == 0
    assert "Axis5_Set_Input_Torque" in capsys.readouterr().out


@pytest.mark.parametrize("node", NODES)
@pytest.mark.parametrize("cls", codec.MESSAGE_TYPES, ids=lambda c: c.NAME)
def test_message_table(node, cls):
    msg = DB.get_message_by_name(f"Axis{node}_{cls.NAME}")
    assert msg.frame_id == node << 5 | cls.CMD_ID
    assert not msg.is_extended_frame
    assert msg.length == cls.payload_length() == cls.LENGTH
    assert {s.name for s in msg.signals} == {
        SIGNAL_NAMES[(cls.CMD_ID, f)] for f, _c, _k in cls.LAYOUT
    }
    expected_sender = f"ODrive_Axis{node}" if cls.FROM_DRIVE else "Master"
    if cls.BOTH_WAYS:
        assert msg.senders == ["Master", f"ODrive_Axis{node}"]
    else:
        assert msg.senders == [expected_sender]


def _signal_values(frame) -> dict[str, float | int]:
    out = {}
    for field, _code, kind in frame.LAYOUT:
        value = getattr(frame, field)
        out[SIGNAL_NAMES[(frame.CMD_ID, field)]] = (
            float(value) if kind in ("f32", "ff16") else int(value))
    return out


@settings(max_examples=300, deadline=None)
@given(frame=odrive_frames.frames(nodes=st.sampled_from(NODES)))
def test_codec_to_cantools_and_back(frame):
    arb_id, data = frame.encode()
    msg = DB.get_message_by_frame_id(arb_id)
    decoded = (msg.decode(data, decode_choices=False, allow_excess=False)
               if msg.signals else {})
    expected = _signal_values(frame)
    assert set(decoded) == set(expected)
    for name, value in expected.items():
        assert decoded[name] == value, name
    # cantools -> codec
    encoded = msg.encode(expected, strict=True) if msg.signals else bytes(msg.length)
    assert bytes(encoded) == data
    assert codec.decode(arb_id, bytes(encoded)) == frame


def test_golden_vector_via_cantools():
    msg = DB.get_message_by_name("Axis1_Set_Input_Vel")
    data = msg.encode({"Input_Vel": -2.5, "Input_Torque_FF": 0.25})
    assert msg.frame_id == 0x02D
    assert data == bytes.fromhex("000020c00000803e")
    assert codec.decode(msg.frame_id, data) == codec.SetInputVel(1, -2.5, 0.25)


def test_choices_match_enums():
    hb = DB.get_message_by_name("Axis0_Heartbeat")
    choices = hb.get_signal_by_name("Axis_State").choices
    assert {int(k): str(v) for k, v in choices.items()} == {
        m.value: m.name for m in codec.AxisState
    }
