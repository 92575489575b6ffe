"""Parameter access over RxSdo / TxSdo: the endpoint table, the byte layout
against ODrive's DBC, and SdoSession against VirtualODrive on one simulated
clock (every timeout is simulated time: same result on any machine)."""

from __future__ import annotations

import json
import math

import cantools
import pytest

from firmware_io.dbc import ODRIVE_DBC_PATH
from firmware_io.odrive.codec import RxSdo, SdoOpcode, TxSdo, decode
from firmware_io.odrive.endpoints import (
    SHIPPED_DIR,
    Endpoint,
    EndpointError,
    EndpointTable,
    load_table,
)
from firmware_io.odrive.sdo import SdoError, SdoSession, SdoTimeout

ODRIVE = cantools.database.load_file(str(ODRIVE_DBC_PATH))
TABLE = EndpointTable.shipped()
# The ids slipd relies on, as in ODrive's flat_endpoints.json for 0.6.10.
KNOWN_IDS = {
    "vbus_voltage": 1, "can.config.baud_rate": 95, "axis0.config.watchdog_timeout": 200,
    "axis0.config.enable_watchdog": 201, "axis0.config.can.heartbeat_msg_rate_ms": 231,
    "axis0.config.can.encoder_msg_rate_ms": 232, "axis0.config.motor.torque_constant": 259,
    "axis0.config.motor.current_soft_max": 271, "axis0.controller.config.control_mode": 382,
    "axis0.controller.config.input_mode": 383, "axis0.controller.config.vel_limit": 388,
    "save_configuration": 606,
}


def session(rig, **kw) -> SdoSession:
    return SdoSession(rig.axis, rig.drive.endpoints, pump=rig.step, **kw)


def test_shipped_table_states_its_origin_and_version():
    doc = json.loads((SHIPPED_DIR / "flat_endpoints-0.6.10.json").read_text())
    assert doc["fw_version"] == "0.6.10" and "SlimeVR-Testing-Gyro" in doc["_origin"]
    assert TABLE.firmware == (0, 6, 10) and TABLE.hw_version == "6.2.0"
    for path, eid in KNOWN_IDS.items():
        assert TABLE[path].id == eid, path


def test_table_errors_are_one_line(tmp_path):
    bad = tmp_path / "t.json"
    for text, words in [
        ("{", "not JSON"),
        ('{"endpoints": {"a": {"id": 1, "type": "float"}}}', "fw_version"),
        ('{"fw_version": "0.6.11", "endpoints": {}}', "endpoints"),
        ('{"fw_version": "0.6", "endpoints": {"a": {"id": 1, "type": "float"}}}',
         "MAJOR.MINOR"),
        ('{"fw_version": "0.6.11", "endpoints": {"a": {"id": 70000, "type": "float"}}}',
         "u16"),
        ('{"fw_version": "0.6.11", "endpoints": {"a": {"id": 1, "type": "float"}, '
         '"b": {"id": 1, "type": "bool"}}}', "used by"),
    ]:
        bad.write_text(text)
        with pytest.raises(EndpointError, match=words) as info:
            EndpointTable.load(bad)
        assert "\n" not in str(info.value)
    with pytest.raises(EndpointError, match="cannot read"):
        load_table(tmp_path / "missing.json")
    with pytest.raises(EndpointError, match="ships endpoint tables"):
        EndpointTable.shipped("0.6.11")
    with pytest.raises(EndpointError, match="not in the table"):
        TABLE["axis0.nonsense"]
    # a user's newer file in ODrive's own format loads
    bad.write_text(json.dumps({"fw_version": "0.6.11", "hw_version": "6.2.0",
                               "endpoints": {"axis0.config.enable_watchdog":
                                             {"id": 205, "type": "bool"}}}))
    assert load_table(bad)["axis0.config.enable_watchdog"].id == 205
    assert load_table("").fw_version == "0.6.10"


@pytest.mark.parametrize("etype,value,raw", [
    ("bool", True, 1), ("bool", False, 0), ("uint8", 255, 255), ("uint32", 0xDEADBEEF, 0xDEADBEEF),
    ("int32", -1, 0xFFFFFFFF), ("float", 1.0, 0x3F800000), ("float", math.inf, 0x7F800000),
])
def test_value_encoding(etype, value, raw):
    e = Endpoint("x", 1, etype)
    assert e.encode(value) == raw
    assert e.decode(raw) == value


@pytest.mark.parametrize("etype,value", [
    ("bool", 2), ("uint8", 256), ("uint8", -1), ("uint32", 1.5), ("float", math.nan),
    ("float", "1"), ("uint64", 1), ("int32", 2**31),
])
def test_values_a_type_cannot_carry_are_refused(etype, value):
    with pytest.raises(EndpointError):
        Endpoint("x", 1, etype).encode(value)


def test_answers_with_bits_beyond_the_type_are_refused():
    with pytest.raises(EndpointError, match="beyond"):
        Endpoint("x", 1, "uint8").decode(0x100)
    with pytest.raises(EndpointError, match="not 0 or 1"):
        Endpoint("x", 1, "bool").decode(2)


def test_sdo_frames_decode_strictly_with_odrives_dbc():
    e = TABLE["axis0.config.watchdog_timeout"]
    arb, data = RxSdo(3, SdoOpcode.WRITE, e.id, 0, e.encode(0.05)).encode()
    sig = ODRIVE.get_message_by_frame_id(arb).decode(data, decode_choices=False,
                                                     allow_truncated=False, allow_excess=False)
    assert (sig["Opcode"], sig["Endpoint_ID"], sig["Reserved"]) == (1, 200, 0)
    assert sig["Value"] == e.encode(0.05)
    arb, data = TxSdo(3, 0, e.id, 0, e.encode(0.05)).encode()
    sig = ODRIVE.get_message_by_frame_id(arb).decode(data, decode_choices=False,
                                                     allow_truncated=False, allow_excess=False)
    assert sig["Endpoint_ID"] == 200 and e.decode(sig["Value"]) == pytest.approx(0.05)
    # and cantools' encoding is what the codec decodes
    raw = ODRIVE.get_message_by_name("Axis0_RxSdo").encode(
        {"Opcode": 0, "Endpoint_ID": 201, "Reserved": 0, "Value": 0})
    frame = decode(0x04, raw)
    assert isinstance(frame, RxSdo) and frame.endpoint_id == 201


def test_read_write_verify_and_functions(make_sim_rig):
    rig = make_sim_rig(watchdog_enabled=False, torque_constant_nm_a=0.04)
    s = session(rig)
    assert s.check_version().firmware == (0, 6, 10)
    assert s.read("axis0.config.enable_watchdog") is False
    assert s.read("axis0.config.motor.torque_constant") == pytest.approx(0.04)
    assert s.read("axis0.controller.config.control_mode") == 3  # POSITION, firmware default
    assert s.read("axis0.config.can.encoder_msg_rate_ms") == 5  # the rig's 5 ms
    assert s.read("vbus_voltage") == pytest.approx(24.0)
    s.write("axis0.config.watchdog_timeout", 0.05)
    s.write("axis0.config.enable_watchdog", True)
    s.write("axis0.controller.config.control_mode", 1)
    assert rig.drive.state().watchdog_enabled and rig.drive.state().watchdog_timeout_s == \
        pytest.approx(0.05)
    s.call("save_configuration")
    rig.step(2)
    assert rig.drive.state().saves == 1
    rig.drive.reboot()
    assert s.read("axis0.config.enable_watchdog") is True  # saved
    with pytest.raises(SdoError, match="refused by the drive"):
        s.write("axis0.controller.config.control_mode", 9)  # not a ControlMode
    with pytest.raises(SdoError, match="read-back|reads back"):
        s.write("vbus_voltage", 12.0)  # read-only: ignored by the drive
    with pytest.raises(SdoError, match="function"):
        s.read("save_configuration")
    with pytest.raises(SdoError, match="is a bool"):
        s.write("axis0.config.enable_watchdog", 3)
    assert rig.drive.state().sdo_refused == 2


def test_different_firmware_is_refused_before_any_access(make_sim_rig):
    rig = make_sim_rig(firmware_version=(0, 6, 11))
    s = session(rig)
    with pytest.raises(SdoError, match="firmware 0.6.11.*is for 0.6.10") as info:
        s.read("axis0.config.enable_watchdog")
    assert "\n" not in str(info.value)
    assert rig.drive.state().sdo_reads == 0  # nothing was asked


def test_another_board_is_refused_too(make_sim_rig):
    rig = make_sim_rig(hardware_version=(4, 4, 58))
    with pytest.raises(SdoError, match="hardware 4.4.58.*for hardware 6.2.0.*between boards"):
        session(rig).read("axis0.config.enable_watchdog")
    assert rig.drive.state().sdo_reads == 0
    # a table that names no board is taken for any board of its firmware
    doc = json.loads((SHIPPED_DIR / "flat_endpoints-0.6.10.json").read_text())
    del doc["hw_version"]
    s = SdoSession(rig.axis, EndpointTable.from_dict(doc), pump=rig.step)
    assert s.read("axis0.config.enable_watchdog") is False


@pytest.mark.parametrize("fault", ["silent", "wrong_endpoint", "short"])
def test_no_usable_answer_times_out_on_the_simulated_clock(make_sim_rig, fault):
    rig = make_sim_rig()
    s = session(rig, timeout_s=0.05, attempts=2)
    s.check_version()
    rig.drive.set_sdo_fault(fault)
    t0 = rig.clock()
    with pytest.raises(SdoTimeout, match="no answer to the read of axis0.config.enable_watchdog"):
        s.read("axis0.config.enable_watchdog")
    assert rig.clock() - t0 == pytest.approx(0.1, abs=0.0011)  # 2 attempts x 50 ms
    if fault == "short":
        assert rig.axis.raw_snapshot().malformed_frames == 2
    rig.drive.set_sdo_fault(None)
    assert s.read("axis0.config.enable_watchdog") is False


def test_an_answer_its_type_cannot_carry_is_an_error(make_sim_rig):
    rig = make_sim_rig()
    s = session(rig)
    rig.drive.set_sdo_fault("bad_value")
    with pytest.raises(SdoError, match="enable_watchdog"):
        s.read("axis0.config.enable_watchdog")


def test_silent_drive_gives_no_version(make_sim_rig):
    rig = make_sim_rig()
    rig.drive.set_silent(True)
    with pytest.raises(SdoTimeout, match="Get_Version"):
        session(rig, timeout_s=0.02).check_version()


def test_every_length_of_every_command_leaves_the_drive_unchanged(make_sim_rig, make_bus):
    """Frames of every length 0-8 for every command id the drive does not
    take at that length: counted as malformed, nothing else changes."""
    import can

    from firmware_io.odrive.codec import BY_CMD_ID

    rig = make_sim_rig()
    rig.step(5)
    before = {p: rig.drive.param(p) for p in TABLE.paths() if p in rig.drive._params}
    st0 = rig.drive.state()
    host = make_bus()
    sent = 0
    for cmd in range(32):
        cls = BY_CMD_ID.get(cmd)
        for n in range(9):
            if cls is not None and (n == cls.LENGTH or n in cls.ALT_LENGTHS):
                continue  # a well-formed frame: not bad input
            host.send(can.Message(arbitration_id=1 << 5 | cmd, data=bytes([0xA5] * n),
                                  is_extended_id=False))
            sent += 1
            rig.step()
    st = rig.drive.state()
    assert st.rx_malformed - st0.rx_malformed == sent
    assert st.axis_state == st0.axis_state and st.active_errors == st0.active_errors
    after = {p: rig.drive.param(p) for p in before}
    volatile = {"axis0.motor.fet_thermistor.temperature",
                "axis0.motor.motor_thermistor.temperature"}
    assert {k: v for k, v in after.items() if k not in volatile} == \
        {k: v for k, v in before.items() if k not in volatile}
