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
| 0x01 | Heartbeat               | drive | 8     |      | u32 err, u8 state, u8 proc, u8 traj |
| 0x02 | Estop                   | host  | 0     |      |                               |
| 0x03 | Get_Error               | drive | 8     |      | u32 active, u32 disarm        |
| 0x07 | Set_Axis_State          | host  | 8     | 4    | u32 state                     |
| 0x09 | Get_Encoder_Estimates   | drive | 8     |      | f32 pos rev, f32 vel rev/s    |
| 0x0B | Set_Controller_Mode     | host  | 8     |      | u32 control, u32 input        |
| 0x0D | Set_Input_Vel           | host  | 8     |      | f32 vel rev/s, f32 torque_ff N m |
| 0x0E | Set_Input_Torque        | host  | 8     | 4    | f32 torque N m                |
| 0x0F | Set_Limits              | host  | 8     |      | f32 vel limit rev/s, f32 current A |
| 0x17 | Get_Bus_Voltage_Current | drive | 8     |      | f32 V, f32 A                  |
| 0x18 | Clear_Errors            | host  | 1     | 0    | u8 identify                   |
| 0x1C | Get_Torques             | drive | 8     |      | f32 target N m, f32 estimate N m |

"dir": who sends it (drive -> host, or host -> drive).

"also": the shorter forms older hosts send (slipd itself sent 4-byte
Set_Axis_State and Set_Input_Torque before it followed the DBC; 0.5-era hosts
send Clear_Errors empty). They decode as if zero-padded to the DBC length and
are always encoded at the DBC length. Every other length is refused with a
one-line :class:`~firmware_io.errors.FrameLengthError`. In the heartbeat only
bit 0 of byte 6 (trajectory done) is defined; the other bits of bytes 6-7 are
reserved: ignored on decode, zero on encode.

Enumerations (axis state, procedure result, control and input mode) decode
to their :mod:`enum` member where the value is known and to the plain ``int``
otherwise: a value this table does not know (a newer firmware's state, say)
never drops a frame, so the error words next to it always reach the client.
Error words are :class:`ODriveError` flags and keep unknown bits.

Remote (RTR) frames are valid only for the ``Get_*`` messages (cmd 0x03,
0x09, 0x17, 0x1C) and must carry no data; they decode to
:class:`RemoteRequest`.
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


def error_names(value: int) -> tuple[str, ...]:
    """Names of the set bits of an ODrive error word; unknown bits as hex."""
    names: list[str] = []
    rest = int(value)
    for member in ODriveError:
        if member.value and rest & member.value:
            names.append(member.name or hex(member.value))
            rest &= ~member.value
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


# Field kinds: "f32", "u32", "u8", "bool" (1 bit in a u8), or an IntEnum/IntFlag type
# (encoded as the struct code given next to it).
_FieldSpec = tuple[str, str, object]


@dataclass(frozen=True)
class _Frame:
    """Common base: node id, validation, encode."""

    CMD_ID: ClassVar[int] = -1
    IS_REMOTE: ClassVar[bool] = False
    NAME: ClassVar[str] = ""
    FROM_DRIVE: ClassVar[bool] = False
    RTR_REQUESTABLE: ClassVar[bool] = False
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
        values = []
        for name, _code, kind in self.LAYOUT:
            value = getattr(self, name)
            values.append(int(value) if kind != "f32" else value)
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
    if kind == "bool":
        if isinstance(value, bool):
            return value
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
        raise ValueRangeError(f"{where} must be a bool, got {value!r}")
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueRangeError(f"{where} must be an int, got {type(value).__name__}")
    bits = {"I": 32, "B": 8}[code]
    if not 0 <= value < (1 << bits):
        raise ValueRangeError(f"{where} = {value} outside u{bits}")
    if kind in ("u32", "u8"):
        return int(value)
    assert isinstance(kind, type)
    if issubclass(kind, enum.IntFlag):
        return kind(value)
    return _member_or_int(kind, value)  # type: ignore[arg-type]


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


MESSAGE_TYPES: tuple[type[_Frame], ...] = (
    Heartbeat,
    Estop,
    GetError,
    SetAxisState,
    EncoderEstimates,
    SetControllerMode,
    SetInputVel,
    SetInputTorque,
    SetLimits,
    BusVoltageCurrent,
    ClearErrors,
    Torques,
)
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
    if kind in ("u8", "u32"):
        return _dec_int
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
    Heartbeat
    | Estop
    | GetError
    | SetAxisState
    | EncoderEstimates
    | SetControllerMode
    | SetInputVel
    | SetInputTorque
    | SetLimits
    | BusVoltageCurrent
    | ClearErrors
    | Torques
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
    "AxisState",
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
