"""ODrive "CAN Simple" codec, firmware 0.6.x.

Arbitration id (11 bit) = ``node_id << 5 | cmd_id``; node 0..63, cmd 0..31.
Payloads are little-endian; floats are IEEE-754 binary32.

Each supported message is a frozen dataclass whose fields are validated on
construction (so encoding and decoding share one validation path) and whose
``encode()`` returns ``(arbitration_id, payload_bytes)``. :func:`decode`
dispatches on the command id and is strict: wrong payload length, unknown
command, 29-bit or out-of-range id, NaN/inf floats, unknown enum values and
misplaced remote frames all raise a :class:`~firmware_io.errors.FrameError`
subclass. Nothing else escapes :func:`decode`.

Payload lengths are those of ODrive's DBC for firmware 0.6.10
(``firmware_io/dbc/odrive-cansimple-0.6.10.dbc``): 8 data bytes for every
message except Estop and Enter_DFU_Mode (0) and Reboot and Clear_Errors (1).
A layout shorter than its message is zero-padded on encode; the padding is
ignored on decode.

| cmd  | message                 | dir   | bytes | also | layout                        |
|------|-------------------------|-------|-------|------|-------------------------------|
| 0x00 | Get_Version             | drive | 8     |      | u8 x 8: protocol, hw x 3, fw x 4 |
| 0x01 | Heartbeat               | drive | 8     |      | u32 err, u8 state, u8 proc, u8 traj |
| 0x02 | Estop                   | host  | 0     |      |                               |
| 0x03 | Get_Error               | drive | 8     |      | u32 active, u32 disarm        |
| 0x04 | RxSdo                   | host  | 8     |      | u8 op, u16 endpoint, u8 -, u32 value |
| 0x05 | TxSdo                   | drive | 8     |      | u8 -, u16 endpoint, u8 -, u32 value |
| 0x06 | Address                 | both  | 8     | 0    | u8 node id, u48 serial number |
| 0x07 | Set_Axis_State          | host  | 8     | 4    | u32 state                     |
| 0x09 | Get_Encoder_Estimates   | drive | 8     |      | f32 pos rev, f32 vel rev/s    |
| 0x0B | Set_Controller_Mode     | host  | 8     |      | u32 control, u32 input        |
| 0x0C | Set_Input_Pos           | host  | 8     |      | f32 pos, i16 vel/torque ff x 0.001 |
| 0x0D | Set_Input_Vel           | host  | 8     |      | f32 vel rev/s, f32 torque_ff N m |
| 0x0E | Set_Input_Torque        | host  | 8     | 4    | f32 torque N m                |
| 0x0F | Set_Limits              | host  | 8     |      | f32 vel limit rev/s, f32 current A |
| 0x11 | Set_Traj_Vel_Limit      | host  | 8     | 4    | f32 rev/s                     |
| 0x12 | Set_Traj_Accel_Limits   | host  | 8     |      | f32 accel, f32 decel rev/s^2  |
| 0x13 | Set_Traj_Inertia        | host  | 8     | 4    | f32 N m / (rev/s^2)           |
| 0x14 | Get_Iq                  | drive | 8     |      | f32 setpoint A, f32 measured A |
| 0x15 | Get_Temperature         | drive | 8     |      | f32 FET C, f32 motor C        |
| 0x16 | Reboot                  | host  | 1     | 0    | u8 action                     |
| 0x17 | Get_Bus_Voltage_Current | drive | 8     |      | f32 V, f32 A                  |
| 0x18 | Clear_Errors            | host  | 1     | 0    | u8 identify                   |
| 0x19 | Set_Absolute_Position   | host  | 8     | 4    | f32 pos rev                   |
| 0x1A | Set_Pos_Gain            | host  | 8     | 4    | f32 (rev/s) / rev             |
| 0x1B | Set_Vel_Gains           | host  | 8     |      | f32 gain, f32 integrator gain |
| 0x1C | Get_Torques             | drive | 8     |      | f32 target N m, f32 estimate N m |
| 0x1D | Get_Powers              | drive | 8     |      | f32 electrical W, f32 mechanical W |
| 0x1F | Enter_DFU_Mode          | host  | 0     |      | (never sent by the daemon)    |

"dir": who sends it (drive -> host, host -> drive, or both). The 28 commands are
the whole CAN Simple set of firmware 0.6.10.

"also": the shorter forms older hosts send (slipd itself sent 4-byte
Set_Axis_State and Set_Input_Torque before it followed the DBC; the other
messages whose signals fit 4 bytes were 4 bytes in older firmware; 0.5-era
hosts send Clear_Errors and Reboot empty). They decode as if zero-padded to the DBC length and
are always encoded at the DBC length. Every other length is refused with a
one-line :class:`~firmware_io.errors.FrameLengthError`. In the heartbeat only
bit 0 of byte 6 (trajectory done) is defined; the other bits of bytes 6-7 are
reserved: ignored on decode, zero on encode.

Enumerations (axis state, procedure result, control and input mode) decode
to their :mod:`enum` member where the value is known and to the plain ``int``
otherwise: a value this table does not know (a newer firmware's state, say)
never drops a frame, so the error words next to it always reach the client.
Error words are :class:`ODriveError` flags and keep unknown bits.

Remote (RTR) frames are valid only for the ``Get_*`` messages and Address
(cmd 0x00, 0x03, 0x06, 0x09, 0x14, 0x15, 0x17, 0x1C, 0x1D) and must carry no
data; they decode to :class:`RemoteRequest`, as does an empty Address frame
(ODrive's discovery request).
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, ClassVar

from firmware_io.errors import (
    ArbitrationIdError,
    FrameLengthError,
    NodeIdError,
    NonFiniteError,
    RemoteFrameError,
    UnknownCommandError,
    ValueRangeError,
)

MAX_NODE_ID = 63
MAX_CMD_ID = 31
MAX_STD_ID = 0x7FF
_F32_MAX = 3.4028234663852886e38


class AxisState(enum.IntEnum):
    """``ODrive.Axis.AxisState`` (0.6.10). A decoded state not in this table
    is kept as a plain ``int`` (see :func:`enum_name`)."""

    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    SENSORLESS_CONTROL = 5
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11
    ENCODER_HALL_POLARITY_CALIBRATION = 12
    ENCODER_HALL_PHASE_CALIBRATION = 13
    ANTICOGGING_CALIBRATION = 14


class ControlMode(enum.IntEnum):
    """``ODrive.Controller.ControlMode``."""

    VOLTAGE = 0
    TORQUE = 1
    VELOCITY = 2
    POSITION = 3


class InputMode(enum.IntEnum):
    """``ODrive.Controller.InputMode`` (0.6)."""

    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    MIX_CHANNELS = 4
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6
    MIRROR = 7
    TUNING = 8


class ProcedureResult(enum.IntEnum):
    """``ODrive.ProcedureResult`` (0.6)."""

    SUCCESS = 0
    BUSY = 1
    CANCELLED = 2
    DISARMED = 3
    NO_RESPONSE = 4
    POLE_PAIR_CPR_MISMATCH = 5
    PHASE_RESISTANCE_OUT_OF_RANGE = 6
    PHASE_INDUCTANCE_OUT_OF_RANGE = 7
    UNBALANCED_PHASES = 8
    INVALID_MOTOR_TYPE = 9
    ILLEGAL_HALL_STATE = 10
    TIMEOUT = 11
    HOMING_WITHOUT_ENDSTOP = 12
    INVALID_STATE = 13
    NOT_CALIBRATED = 14
    NOT_CONVERGING = 15


class RebootAction(enum.IntEnum):
    """Reboot's ``Action`` byte (0.6.10)."""

    REBOOT = 0
    SAVE_CONFIGURATION = 1
    ERASE_CONFIGURATION = 2
    ENTER_DFU_MODE = 3


class SdoOpcode(enum.IntEnum):
    """RxSdo's ``Opcode``."""

    READ = 0
    WRITE = 1


class ODriveError(enum.IntFlag):
    """``ODrive.Error`` bits (0.6). Bits unknown to this table are kept."""

    NONE = 0
    INITIALIZING = 0x1
    SYSTEM_LEVEL = 0x2
    TIMING_ERROR = 0x4
    MISSING_ESTIMATE = 0x8
    BAD_CONFIG = 0x10
    DRV_FAULT = 0x20
    MISSING_INPUT = 0x40
    DC_BUS_OVER_VOLTAGE = 0x100
    DC_BUS_UNDER_VOLTAGE = 0x200
    DC_BUS_OVER_CURRENT = 0x400
    DC_BUS_OVER_REGEN_CURRENT = 0x800
    CURRENT_LIMIT_VIOLATION = 0x1000
    MOTOR_OVER_TEMP = 0x2000
    INVERTER_OVER_TEMP = 0x4000
    VELOCITY_LIMIT_VIOLATION = 0x8000
    POSITION_LIMIT_VIOLATION = 0x10000
    WATCHDOG_TIMER_EXPIRED = 0x1000000
    ESTOP_REQUESTED = 0x2000000
    SPINOUT_DETECTED = 0x4000000
    BRAKE_RESISTOR_DISARMED = 0x8000000
    THERMISTOR_DISCONNECTED = 0x10000000
    CALIBRATION_ERROR = 0x40000000


# (bit, name) of ODriveError's members in iteration order, taken once: a
# status request decodes both drives' words, and iterating the Flag itself
# costs ~90 enum attribute lookups a word (under the interpreter lock the
# control loop waits for)
_ERROR_BITS = tuple((m.value, m.name or hex(m.value)) for m in ODriveError if m.value)


def error_names(value: int) -> tuple[str, ...]:
    """Names of the set bits of an ODrive error word; unknown bits as hex."""
    rest = int(value)
    if not rest:
        return ()
    names: list[str] = []
    for bit_value, name in _ERROR_BITS:
        if rest & bit_value:
            names.append(name)
            rest &= ~bit_value
    bit = 1
    while rest:
        if rest & bit:
            names.append(f"0x{bit:08x}")
            rest &= ~bit
        bit <<= 1
    return tuple(names)


def enum_name(kind: type[enum.IntEnum], value: int) -> str:
    """``kind(value).name`` if known, else ``"<value> (unknown <kind>)"``."""
    try:
        return kind(value).name
    except ValueError:
        return f"{int(value)} (unknown {kind.__name__})"


def _member_or_int(kind: type[enum.IntEnum], value: int) -> enum.IntEnum | int:
    try:
        return kind(value)
    except ValueError:
        return int(value)


def arbitration_id(node_id: int, cmd_id: int) -> int:
    """``node_id << 5 | cmd_id`` with range checks."""
    _check_node(node_id)
    if not isinstance(cmd_id, int) or not 0 <= cmd_id <= MAX_CMD_ID:
        raise UnknownCommandError(f"command id {cmd_id!r} outside 0..{MAX_CMD_ID}")
    return (node_id << 5) | cmd_id


def split_arbitration_id(arb_id: int) -> tuple[int, int]:
    """Return ``(node_id, cmd_id)`` of an 11-bit id."""
    if not isinstance(arb_id, int) or not 0 <= arb_id <= MAX_STD_ID:
        raise ArbitrationIdError(f"arbitration id {arb_id!r} is not an 11-bit id")
    return arb_id >> 5, arb_id & 0x1F


def _check_node(node_id: object) -> None:
    if isinstance(node_id, bool) or not isinstance(node_id, int):
        raise NodeIdError(f"node id must be an int, got {type(node_id).__name__}")
    if not 0 <= node_id <= MAX_NODE_ID:
        raise NodeIdError(f"node id {node_id} outside 0..{MAX_NODE_ID}")


# Field kinds: "f32", "u32", "u16", "u8", "u48" (struct code "6s"), "bool" (1 bit
# in a u8), "ff16" (int16 counts of FF16_SCALE, carried as the float it stands
# for), or an IntEnum/IntFlag type (encoded as the struct code given next to it).
FF16_SCALE = 0.001  # Set_Input_Pos Vel_FF / Torque_FF: the DBC's factor (the
FF16_COUNTS_PER_UNIT = 1000.0  # drive's default input_vel_scale/input_torque_scale)
_FieldSpec = tuple[str, str, object]


@dataclass(frozen=True)
class _Frame:
    """Common base: node id, validation, encode."""

    CMD_ID: ClassVar[int] = -1
    IS_REMOTE: ClassVar[bool] = False
    NAME: ClassVar[str] = ""
    FROM_DRIVE: ClassVar[bool] = False
    RTR_REQUESTABLE: ClassVar[bool] = False
    BOTH_WAYS: ClassVar[bool] = False  # sent by the host and by the drive (Address)
    # (field name, struct code, kind)
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = ()
    # Data length in ODrive's DBC (0.6.10); a shorter layout is zero-padded.
    LENGTH: ClassVar[int] = 8
    # Shorter lengths also accepted on decode (older hosts), read zero-padded.
    ALT_LENGTHS: ClassVar[tuple[int, ...]] = ()

    node_id: int

    def __post_init__(self) -> None:
        _check_node(self.node_id)
        for name, code, kind in self.LAYOUT:
            value = getattr(self, name)
            object.__setattr__(self, name, _validate(self, name, code, kind, value))

    @classmethod
    def struct(cls) -> struct.Struct:
        return _STRUCTS[cls]

    @classmethod
    def payload_length(cls) -> int:
        return _STRUCTS[cls].size

    @property
    def arbitration_id(self) -> int:
        return (self.node_id << 5) | self.CMD_ID

    def encode(self) -> tuple[int, bytes]:
        values: list[object] = []
        for name, _code, kind in self.LAYOUT:
            value = getattr(self, name)
            if kind == "f32":
                values.append(value)
            elif kind == "ff16":
                values.append(round(value * FF16_COUNTS_PER_UNIT))
            elif kind == "u48":
                values.append(int(value).to_bytes(6, "little"))
            else:
                values.append(int(value))
        return self.arbitration_id, _STRUCTS[type(self)].pack(*values)

    @classmethod
    def _decode_payload(cls, node_id: int, data: bytes) -> _Frame:
        st = _STRUCTS[cls]
        if len(data) != st.size:
            if len(data) in cls.ALT_LENGTHS:
                return cls._decode_alt(node_id, data)
            also = "".join(f" or {n}" for n in cls.ALT_LENGTHS)
            raise FrameLengthError(
                f"{cls.NAME} (cmd 0x{cls.CMD_ID:02X}) from node {node_id} needs "
                f"{st.size}{also} data bytes, got {len(data)}"
            )
        # Fast path: struct already guarantees the integer ranges and float32
        # representability, so only finiteness and enum membership are checked
        # here (same rules and errors as __post_init__, without re-validating).
        frame = object.__new__(cls)
        values = frame.__dict__
        values["node_id"] = node_id
        for (name, convert), value in zip(_DECODERS[cls], st.unpack(data), strict=True):
            values[name] = convert(cls, name, value)
        return frame

    @classmethod
    def _decode_alt(cls, node_id: int, data: bytes) -> _Frame:
        return cls._decode_payload(node_id, data + bytes(_STRUCTS[cls].size - len(data)))


def _validate(frame: _Frame, name: str, code: str, kind: object, value: object) -> object:
    where = f"{frame.NAME}.{name}"
    if kind == "f32":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueRangeError(f"{where} must be a number, got {type(value).__name__}")
        value = float(value)
        if not math.isfinite(value):
            raise NonFiniteError(f"{where} is not finite ({value!r})")
        if abs(value) > _F32_MAX:
            raise ValueRangeError(f"{where} = {value!r} does not fit a float32")
        return value
    if kind == "ff16":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueRangeError(f"{where} must be a number, got {type(value).__name__}")
        if not math.isfinite(value):
            raise NonFiniteError(f"{where} is not finite ({value!r})")
        counts = round(value * FF16_COUNTS_PER_UNIT)
        if not -32768 <= counts <= 32767:
            raise ValueRangeError(f"{where} = {value!r} outside the int16 range of "
                                  f"1/{FF16_COUNTS_PER_UNIT:g} steps")
        return counts * FF16_SCALE  # the value the frame carries (as decoded)
    if kind == "bool":
        if isinstance(value, bool):
            return value
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
        raise ValueRangeError(f"{where} must be a bool, got {value!r}")
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueRangeError(f"{where} must be an int, got {type(value).__name__}")
    bits = {"I": 32, "H": 16, "B": 8, "6s": 48}[code]
    if not 0 <= value < (1 << bits):
        raise ValueRangeError(f"{where} = {value} outside u{bits}")
    if kind in ("u32", "u16", "u8", "u48"):
        return int(value)
    assert isinstance(kind, type)
    if issubclass(kind, enum.IntFlag):
        return kind(value)
    return _member_or_int(kind, value)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Version(_Frame):
    """Get_Version: protocol, hardware and firmware version (answer to an RTR)."""

    CMD_ID: ClassVar[int] = 0x00
    NAME: ClassVar[str] = "Get_Version"
    FROM_DRIVE: ClassVar[bool] = True
    RTR_REQUESTABLE: ClassVar[bool] = True
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("protocol_version", "B", "u8"),
        ("hw_version_major", "B", "u8"),
        ("hw_version_minor", "B", "u8"),
        ("hw_version_variant", "B", "u8"),
        ("fw_version_major", "B", "u8"),
        ("fw_version_minor", "B", "u8"),
        ("fw_version_revision", "B", "u8"),
        ("fw_version_unreleased", "B", "u8"),
    )

    protocol_version: int = 2
    hw_version_major: int = 0
    hw_version_minor: int = 0
    hw_version_variant: int = 0
    fw_version_major: int = 0
    fw_version_minor: int = 0
    fw_version_revision: int = 0
    fw_version_unreleased: int = 0

    @property
    def firmware(self) -> tuple[int, int, int]:
        return (self.fw_version_major, self.fw_version_minor, self.fw_version_revision)

    @property
    def hardware(self) -> tuple[int, int, int]:
        """(major, minor, variant): how ODrive's endpoint tables name a board."""
        return (self.hw_version_major, self.hw_version_minor, self.hw_version_variant)


@dataclass(frozen=True)
class Heartbeat(_Frame):
    CMD_ID: ClassVar[int] = 0x01
    NAME: ClassVar[str] = "Heartbeat"
    FROM_DRIVE: ClassVar[bool] = True
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("axis_error", "I", ODriveError),
        ("axis_state", "B", AxisState),
        ("procedure_result", "B", ProcedureResult),
        ("trajectory_done", "B", "bool"),
    )

    axis_error: ODriveError = ODriveError.NONE
    axis_state: AxisState | int = AxisState.IDLE
    procedure_result: ProcedureResult | int = ProcedureResult.SUCCESS
    trajectory_done: bool = False


@dataclass(frozen=True)
class Estop(_Frame):
    CMD_ID: ClassVar[int] = 0x02
    NAME: ClassVar[str] = "Estop"
    LENGTH: ClassVar[int] = 0


@dataclass(frozen=True)
class GetError(_Frame):
    CMD_ID: ClassVar[int] = 0x03
    NAME: ClassVar[str] = "Get_Error"
    FROM_DRIVE: ClassVar[bool] = True
    RTR_REQUESTABLE: ClassVar[bool] = True
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("active_errors", "I", ODriveError),
        ("disarm_reason", "I", ODriveError),
    )

    active_errors: ODriveError = ODriveError.NONE
    disarm_reason: ODriveError = ODriveError.NONE


def sdo_value_from_float(value: float) -> int:
    """The 32-bit SDO ``Value`` carrying a float32 endpoint's value."""
    return int.from_bytes(struct.pack("<f", value), "little")


def sdo_value_to_float(value: int) -> float:
    """A float32 endpoint's value from the 32-bit SDO ``Value``."""
    return float(struct.unpack("<f", int(value).to_bytes(4, "little"))[0])


@dataclass(frozen=True)
class RxSdo(_Frame):
    """Read or write one endpoint (id from the firmware's ``flat_endpoints.json``).
    ``value`` is the endpoint's value as 32 raw bits (its type and length
    depend on the endpoint: :func:`sdo_value_from_float` for a float)."""

    CMD_ID: ClassVar[int] = 0x04
    NAME: ClassVar[str] = "RxSdo"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("opcode", "B", SdoOpcode),
        ("endpoint_id", "H", "u16"),
        ("reserved", "B", "u8"),
        ("value", "I", "u32"),
    )

    opcode: SdoOpcode | int = SdoOpcode.READ
    endpoint_id: int = 0
    reserved: int = 0
    value: int = 0


@dataclass(frozen=True)
class TxSdo(_Frame):
    """The drive's answer to an RxSdo READ: the endpoint's value as 32 raw bits."""

    CMD_ID: ClassVar[int] = 0x05
    NAME: ClassVar[str] = "TxSdo"
    FROM_DRIVE: ClassVar[bool] = True
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("reserved0", "B", "u8"),
        ("endpoint_id", "H", "u16"),
        ("reserved1", "B", "u8"),
        ("value", "I", "u32"),
    )

    reserved0: int = 0
    endpoint_id: int = 0
    reserved1: int = 0
    value: int = 0


@dataclass(frozen=True)
class Address(_Frame):
    """Node discovery and addressing. Host -> drive: ``serial_number`` takes
    ``address_node_id`` (serial 0 matches any); drive -> host: its serial and
    node id. An empty Address frame (or its RTR) asks every drive for its
    address and decodes to :class:`RemoteRequest` (cmd 0x06)."""

    CMD_ID: ClassVar[int] = 0x06
    NAME: ClassVar[str] = "Address"
    RTR_REQUESTABLE: ClassVar[bool] = True
    BOTH_WAYS: ClassVar[bool] = True
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("address_node_id", "B", "u8"),
        ("serial_number", "6s", "u48"),
    )
    ALT_LENGTHS: ClassVar[tuple[int, ...]] = (0,)

    address_node_id: int = 0
    serial_number: int = 0

    @classmethod
    def _decode_alt(cls, node_id: int, data: bytes) -> RemoteRequest:  # type: ignore[override]
        return RemoteRequest(node_id, cls.CMD_ID)


@dataclass(frozen=True)
class SetAxisState(_Frame):
    CMD_ID: ClassVar[int] = 0x07
    NAME: ClassVar[str] = "Set_Axis_State"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (("requested_state", "I", AxisState),)
    ALT_LENGTHS: ClassVar[tuple[int, ...]] = (4,)

    requested_state: AxisState | int = AxisState.IDLE


@dataclass(frozen=True)
class EncoderEstimates(_Frame):
    """Get_Encoder_Estimates: motor-side position [rev] and velocity [rev/s]."""

    CMD_ID: ClassVar[int] = 0x09
    NAME: ClassVar[str] = "Get_Encoder_Estimates"
    FROM_DRIVE: ClassVar[bool] = True
    RTR_REQUESTABLE: ClassVar[bool] = True
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("pos_rev", "f", "f32"),
        ("vel_rev_s", "f", "f32"),
    )

    pos_rev: float = 0.0
    vel_rev_s: float = 0.0


@dataclass(frozen=True)
class SetControllerMode(_Frame):
    CMD_ID: ClassVar[int] = 0x0B
    NAME: ClassVar[str] = "Set_Controller_Mode"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("control_mode", "I", ControlMode),
        ("input_mode", "I", InputMode),
    )

    control_mode: ControlMode | int = ControlMode.TORQUE
    input_mode: InputMode | int = InputMode.PASSTHROUGH


@dataclass(frozen=True)
class SetInputPos(_Frame):
    """Position setpoint [rev] with velocity [rev/s] and torque [N m] feed-forward
    as int16 counts of 0.001 (the drive's default ``input_vel_scale`` and
    ``input_torque_scale``, 1000): the fields hold the value the frame carries."""

    CMD_ID: ClassVar[int] = 0x0C
    NAME: ClassVar[str] = "Set_Input_Pos"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("input_pos_rev", "f", "f32"),
        ("vel_ff_rev_s", "h", "ff16"),
        ("torque_ff_nm", "h", "ff16"),
    )

    input_pos_rev: float = 0.0
    vel_ff_rev_s: float = 0.0
    torque_ff_nm: float = 0.0


@dataclass(frozen=True)
class SetInputVel(_Frame):
    CMD_ID: ClassVar[int] = 0x0D
    NAME: ClassVar[str] = "Set_Input_Vel"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("vel_rev_s", "f", "f32"),
        ("torque_ff_nm", "f", "f32"),
    )

    vel_rev_s: float = 0.0
    torque_ff_nm: float = 0.0


@dataclass(frozen=True)
class SetInputTorque(_Frame):
    """Motor-side torque setpoint [N m]."""

    CMD_ID: ClassVar[int] = 0x0E
    NAME: ClassVar[str] = "Set_Input_Torque"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (("torque_nm", "f", "f32"),)
    ALT_LENGTHS: ClassVar[tuple[int, ...]] = (4,)

    torque_nm: float = 0.0


@dataclass(frozen=True)
class SetLimits(_Frame):
    CMD_ID: ClassVar[int] = 0x0F
    NAME: ClassVar[str] = "Set_Limits"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("velocity_limit_rev_s", "f", "f32"),
        ("current_limit_a", "f", "f32"),
    )

    velocity_limit_rev_s: float = 0.0
    current_limit_a: float = 0.0


@dataclass(frozen=True)
class SetTrajVelLimit(_Frame):
    CMD_ID: ClassVar[int] = 0x11
    NAME: ClassVar[str] = "Set_Traj_Vel_Limit"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("traj_vel_limit_rev_s", "f", "f32"),
    )
    ALT_LENGTHS: ClassVar[tuple[int, ...]] = (4,)

    traj_vel_limit_rev_s: float = 0.0


@dataclass(frozen=True)
class SetTrajAccelLimits(_Frame):
    CMD_ID: ClassVar[int] = 0x12
    NAME: ClassVar[str] = "Set_Traj_Accel_Limits"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("traj_accel_limit_rev_s2", "f", "f32"),
        ("traj_decel_limit_rev_s2", "f", "f32"),
    )

    traj_accel_limit_rev_s2: float = 0.0
    traj_decel_limit_rev_s2: float = 0.0


@dataclass(frozen=True)
class SetTrajInertia(_Frame):
    CMD_ID: ClassVar[int] = 0x13
    NAME: ClassVar[str] = "Set_Traj_Inertia"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("traj_inertia_nm_per_rev_s2", "f", "f32"),
    )
    ALT_LENGTHS: ClassVar[tuple[int, ...]] = (4,)

    traj_inertia_nm_per_rev_s2: float = 0.0


@dataclass(frozen=True)
class Iq(_Frame):
    CMD_ID: ClassVar[int] = 0x14
    NAME: ClassVar[str] = "Get_Iq"
    FROM_DRIVE: ClassVar[bool] = True
    RTR_REQUESTABLE: ClassVar[bool] = True
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("iq_setpoint_a", "f", "f32"),
        ("iq_measured_a", "f", "f32"),
    )

    iq_setpoint_a: float = 0.0
    iq_measured_a: float = 0.0


@dataclass(frozen=True)
class Temperature(_Frame):
    CMD_ID: ClassVar[int] = 0x15
    NAME: ClassVar[str] = "Get_Temperature"
    FROM_DRIVE: ClassVar[bool] = True
    RTR_REQUESTABLE: ClassVar[bool] = True
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("fet_temperature_c", "f", "f32"),
        ("motor_temperature_c", "f", "f32"),
    )

    fet_temperature_c: float = 0.0
    motor_temperature_c: float = 0.0


@dataclass(frozen=True)
class Reboot(_Frame):
    """Reboot, save or erase the configuration, or enter DFU (axis must be IDLE).
    An empty Reboot (0.5-era hosts) is action 0, reboot."""

    CMD_ID: ClassVar[int] = 0x16
    NAME: ClassVar[str] = "Reboot"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (("action", "B", RebootAction),)
    LENGTH: ClassVar[int] = 1
    ALT_LENGTHS: ClassVar[tuple[int, ...]] = (0,)

    action: RebootAction | int = RebootAction.REBOOT


@dataclass(frozen=True)
class BusVoltageCurrent(_Frame):
    CMD_ID: ClassVar[int] = 0x17
    NAME: ClassVar[str] = "Get_Bus_Voltage_Current"
    FROM_DRIVE: ClassVar[bool] = True
    RTR_REQUESTABLE: ClassVar[bool] = True
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("bus_voltage_v", "f", "f32"),
        ("bus_current_a", "f", "f32"),
    )

    bus_voltage_v: float = 0.0
    bus_current_a: float = 0.0


@dataclass(frozen=True)
class ClearErrors(_Frame):
    CMD_ID: ClassVar[int] = 0x18
    NAME: ClassVar[str] = "Clear_Errors"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (("identify", "B", "u8"),)
    LENGTH: ClassVar[int] = 1
    ALT_LENGTHS: ClassVar[tuple[int, ...]] = (0,)

    identify: int = 0


@dataclass(frozen=True)
class SetAbsolutePosition(_Frame):
    CMD_ID: ClassVar[int] = 0x19
    NAME: ClassVar[str] = "Set_Absolute_Position"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("position_rev", "f", "f32"),
    )
    ALT_LENGTHS: ClassVar[tuple[int, ...]] = (4,)

    position_rev: float = 0.0


@dataclass(frozen=True)
class SetPosGain(_Frame):
    CMD_ID: ClassVar[int] = 0x1A
    NAME: ClassVar[str] = "Set_Pos_Gain"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("pos_gain_rev_s_per_rev", "f", "f32"),
    )
    ALT_LENGTHS: ClassVar[tuple[int, ...]] = (4,)

    pos_gain_rev_s_per_rev: float = 0.0


@dataclass(frozen=True)
class SetVelGains(_Frame):
    CMD_ID: ClassVar[int] = 0x1B
    NAME: ClassVar[str] = "Set_Vel_Gains"
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("vel_gain_nm_per_rev_s", "f", "f32"),
        ("vel_integrator_gain_nm_per_rev", "f", "f32"),
    )

    vel_gain_nm_per_rev_s: float = 0.0
    vel_integrator_gain_nm_per_rev: float = 0.0


@dataclass(frozen=True)
class Torques(_Frame):
    CMD_ID: ClassVar[int] = 0x1C
    NAME: ClassVar[str] = "Get_Torques"
    FROM_DRIVE: ClassVar[bool] = True
    RTR_REQUESTABLE: ClassVar[bool] = True
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("torque_target_nm", "f", "f32"),
        ("torque_estimate_nm", "f", "f32"),
    )

    torque_target_nm: float = 0.0
    torque_estimate_nm: float = 0.0


@dataclass(frozen=True)
class Powers(_Frame):
    CMD_ID: ClassVar[int] = 0x1D
    NAME: ClassVar[str] = "Get_Powers"
    FROM_DRIVE: ClassVar[bool] = True
    RTR_REQUESTABLE: ClassVar[bool] = True
    LAYOUT: ClassVar[tuple[_FieldSpec, ...]] = (
        ("electrical_power_w", "f", "f32"),
        ("mechanical_power_w", "f", "f32"),
    )

    electrical_power_w: float = 0.0
    mechanical_power_w: float = 0.0


@dataclass(frozen=True)
class EnterDfuMode(_Frame):
    """Puts the drive into DFU mode. Encodable; the daemon never sends it."""

    CMD_ID: ClassVar[int] = 0x1F
    NAME: ClassVar[str] = "Enter_DFU_Mode"
    LENGTH: ClassVar[int] = 0


MESSAGE_TYPES: tuple[type[_Frame], ...] = (
    Version,
    Heartbeat,
    Estop,
    GetError,
    RxSdo,
    TxSdo,
    Address,
    SetAxisState,
    EncoderEstimates,
    SetControllerMode,
    SetInputPos,
    SetInputVel,
    SetInputTorque,
    SetLimits,
    SetTrajVelLimit,
    SetTrajAccelLimits,
    SetTrajInertia,
    Iq,
    Temperature,
    Reboot,
    BusVoltageCurrent,
    ClearErrors,
    SetAbsolutePosition,
    SetPosGain,
    SetVelGains,
    Torques,
    Powers,
    EnterDfuMode,
)
assert len(MESSAGE_TYPES) == 28  # the whole CAN Simple 0.6 set
BY_CMD_ID: dict[int, type[_Frame]] = {cls.CMD_ID: cls for cls in MESSAGE_TYPES}


def _struct_of(cls: type[_Frame]) -> struct.Struct:
    fmt = "<" + "".join(code for _n, code, _k in cls.LAYOUT)
    used = struct.calcsize(fmt)
    assert used <= cls.LENGTH, cls
    assert all(n < cls.LENGTH for n in cls.ALT_LENGTHS), cls
    return struct.Struct(fmt + "x" * (cls.LENGTH - used))


_STRUCTS: dict[type, struct.Struct] = {cls: _struct_of(cls) for cls in MESSAGE_TYPES}
USED_LENGTHS: dict[type, int] = {
    cls: struct.calcsize("<" + "".join(code for _n, code, _k in cls.LAYOUT))
    for cls in MESSAGE_TYPES
}

_Converter = Callable[[type[_Frame], str, Any], Any]


def _dec_f32(cls: type[_Frame], name: str, value: float) -> float:
    if value - value != 0.0:  # NaN or +-inf
        raise NonFiniteError(f"{cls.NAME}.{name} is not finite ({value!r})")
    return value


def _dec_int(cls: type[_Frame], name: str, value: int) -> int:
    return value


def _dec_u48(cls: type[_Frame], name: str, value: bytes) -> int:
    return int.from_bytes(value, "little")


def _dec_ff16(cls: type[_Frame], name: str, value: int) -> float:
    return value * FF16_SCALE


def _dec_bool(cls: type[_Frame], name: str, value: int) -> bool:
    return bool(value & 1)


def _dec_enum(kind: type[enum.IntEnum]) -> _Converter:
    members = {m.value: m for m in kind}

    def convert(cls: type[_Frame], name: str, value: int) -> enum.IntEnum | int:
        # An unknown value is kept as the plain int: never a reason to drop
        # the frame (the error words beside it must reach the client).
        return members.get(value, value)

    return convert


def _dec_flag(kind: type[enum.IntFlag]) -> _Converter:
    def convert(cls: type[_Frame], name: str, value: int) -> enum.IntFlag:
        return kind(value)

    return convert


def _decoder(kind: object) -> _Converter:
    if kind == "f32":
        return _dec_f32
    if kind == "bool":
        return _dec_bool
    if kind in ("u8", "u16", "u32"):
        return _dec_int
    if kind == "u48":
        return _dec_u48
    if kind == "ff16":
        return _dec_ff16
    assert isinstance(kind, type)
    return _dec_flag(kind) if issubclass(kind, enum.IntFlag) else _dec_enum(kind)


_DECODERS: dict[type, tuple[tuple[str, _Converter], ...]] = {
    cls: tuple((name, _decoder(kind)) for name, _code, kind in cls.LAYOUT) for cls in MESSAGE_TYPES
}
REQUESTABLE_CMD_IDS = frozenset(cls.CMD_ID for cls in MESSAGE_TYPES if cls.RTR_REQUESTABLE)

# Sanity: every dataclass field except node_id is in LAYOUT, in order.
for _cls in MESSAGE_TYPES:
    assert [f.name for f in fields(_cls)][1:] == [n for n, _c, _k in _cls.LAYOUT], _cls
del _cls


@dataclass(frozen=True)
class RemoteRequest:
    """An RTR frame asking ``node_id`` for a ``Get_*`` message."""

    IS_REMOTE: ClassVar[bool] = True
    node_id: int
    cmd_id: int

    def __post_init__(self) -> None:
        _check_node(self.node_id)
        if self.cmd_id not in REQUESTABLE_CMD_IDS:
            raise RemoteFrameError(
                f"command 0x{self.cmd_id:02X} cannot be requested by a remote frame"
            )

    @property
    def arbitration_id(self) -> int:
        return (self.node_id << 5) | self.cmd_id

    @property
    def response_type(self) -> type[_Frame]:
        return BY_CMD_ID[self.cmd_id]

    @property
    def dlc(self) -> int:
        """DLC to put in the RTR frame: the length of the requested response."""
        return self.response_type.payload_length()

    def encode(self) -> tuple[int, bytes]:
        return self.arbitration_id, b""

    @classmethod
    def for_message(cls, node_id: int, message_type: type[_Frame]) -> RemoteRequest:
        return cls(node_id, message_type.CMD_ID)


Frame = (
    Version
    | Heartbeat
    | Estop
    | GetError
    | RxSdo
    | TxSdo
    | Address
    | SetAxisState
    | EncoderEstimates
    | SetControllerMode
    | SetInputPos
    | SetInputVel
    | SetInputTorque
    | SetLimits
    | SetTrajVelLimit
    | SetTrajAccelLimits
    | SetTrajInertia
    | Iq
    | Temperature
    | Reboot
    | BusVoltageCurrent
    | ClearErrors
    | SetAbsolutePosition
    | SetPosGain
    | SetVelGains
    | Torques
    | Powers
    | EnterDfuMode
)


def decode(
    arbitration_id: int,
    data: bytes | bytearray | memoryview,
    is_remote: bool = False,
    *,
    is_extended_id: bool = False,
) -> Frame | RemoteRequest:
    """Decode one CAN frame. Raises only :class:`FrameError` subclasses."""
    if is_extended_id:
        raise ArbitrationIdError(
            f"29-bit id 0x{arbitration_id:08X} is not CAN Simple"
            if isinstance(arbitration_id, int)
            else "29-bit id is not CAN Simple"
        )
    node_id, cmd_id = split_arbitration_id(arbitration_id)
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise FrameLengthError(f"payload of type {type(data).__name__} is not bytes")
    payload = bytes(data)
    if len(payload) > 8:
        raise FrameLengthError(f"classic CAN payload is at most 8 bytes, got {len(payload)}")
    cls = BY_CMD_ID.get(cmd_id)
    if cls is None:
        raise UnknownCommandError(
            f"unsupported CAN Simple command 0x{cmd_id:02X} (id 0x{arbitration_id:03X})"
        )
    if is_remote:
        if not cls.RTR_REQUESTABLE:
            raise RemoteFrameError(f"remote frame for {cls.NAME} (id 0x{arbitration_id:03X})")
        if payload:
            raise RemoteFrameError(f"remote frame for {cls.NAME} carries {len(payload)} data bytes")
        return RemoteRequest(node_id, cmd_id)
    return cls._decode_payload(node_id, payload)  # type: ignore[return-value]


__all__ = [
    "Address",
    "AxisState",
    "EnterDfuMode",
    "FF16_SCALE",
    "Iq",
    "Powers",
    "Reboot",
    "RebootAction",
    "RxSdo",
    "SdoOpcode",
    "SetAbsolutePosition",
    "SetInputPos",
    "SetPosGain",
    "SetTrajAccelLimits",
    "SetTrajInertia",
    "SetTrajVelLimit",
    "SetVelGains",
    "Temperature",
    "TxSdo",
    "Version",
    "sdo_value_from_float",
    "sdo_value_to_float",
    "BY_CMD_ID",
    "BusVoltageCurrent",
    "ClearErrors",
    "ControlMode",
    "EncoderEstimates",
    "Estop",
    "Frame",
    "GetError",
    "Heartbeat",
    "InputMode",
    "MESSAGE_TYPES",
    "ODriveError",
    "ProcedureResult",
    "REQUESTABLE_CMD_IDS",
    "RemoteRequest",
    "SetAxisState",
    "SetControllerMode",
    "SetInputTorque",
    "SetInputVel",
    "SetLimits",
    "Torques",
    "arbitration_id",
    "USED_LENGTHS",
    "decode",
    "enum_name",
    "error_names",
    "split_arbitration_id",
]
