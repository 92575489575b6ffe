"""CiA 402 words and CiA 301 codes: controlword commands, the statusword's
state table, EMCY error-code classes, SDO abort codes.

Values are the specifications' (CiA 402-2 "device control", CiA 301
"emergency object" and "SDO abort codes"); tests hold them to the tables
independently of this module and to canopen's own constants
(canopen.profiles.p402).
"""

from __future__ import annotations

import enum

# -- controlword 0x6040 (CiA 402-2, table "device control commands") -----------
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080  # bit 7: acts on its rising edge


class DriveState(enum.Enum):
    """The power drive system's states (CiA 402-2 figure "state machine")."""

    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


# (mask, value) of the statusword's bits 0-3, 5, 6 per state (CiA 402-2
# table "state coding"): xxxx xxxx x0xx 0000 not ready to switch on, ...
STATE_CODING: tuple[tuple[DriveState, int, int], ...] = (
    (DriveState.NOT_READY_TO_SWITCH_ON, 0x004F, 0x0000),
    (DriveState.SWITCH_ON_DISABLED, 0x004F, 0x0040),
    (DriveState.READY_TO_SWITCH_ON, 0x006F, 0x0021),
    (DriveState.SWITCHED_ON, 0x006F, 0x0023),
    (DriveState.OPERATION_ENABLED, 0x006F, 0x0027),
    (DriveState.QUICK_STOP_ACTIVE, 0x006F, 0x0007),
    (DriveState.FAULT_REACTION_ACTIVE, 0x004F, 0x000F),
    (DriveState.FAULT, 0x004F, 0x0008),
)

SW_VOLTAGE_ENABLED = 1 << 4
SW_WARNING = 1 << 7
SW_MANUFACTURER_8 = 1 << 8  # manufacturer-specific in CiA 402 (some drives: "in sync")
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_FOLLOWING = 1 << 12  # cyclic synchronous modes: the drive follows the command value


def drive_state(statusword: int) -> DriveState | None:
    """The state a statusword codes, None for a coding the table lacks
    (e.g. 0x0001: "ready to switch on" without "quick stop" and bit 5)."""
    sw = int(statusword) & 0xFFFF
    for state, mask, value in STATE_CODING:
        if sw & mask == value:
            return state
    return None


def describe_statusword(statusword: int) -> str:
    """``0x0637 (operation enabled, following)``, for messages."""
    sw = int(statusword) & 0xFFFF
    state = drive_state(sw)
    parts = [state.value if state is not None else "undefined state coding"]
    if sw & SW_WARNING:
        parts.append("warning")
    if sw & SW_INTERNAL_LIMIT:
        parts.append("internal limit")
    if sw & SW_FOLLOWING:
        parts.append("following")
    if sw & SW_MANUFACTURER_8:
        parts.append("bit 8 (manufacturer: in sync on some drives)")
    return f"0x{sw:04X} ({', '.join(parts)})"


def next_command(state: DriveState | None, want_enabled: bool) -> int:
    """The controlword that moves a drive one transition towards operation
    enabled (``want_enabled``) or towards switch on disabled / ready to
    switch on (torque off). Fault is left alone here: a fault reset is the
    caller's decision (clear_faults)."""
    if not want_enabled:
        if state in (DriveState.OPERATION_ENABLED, DriveState.SWITCHED_ON,
                     DriveState.QUICK_STOP_ACTIVE):
            return CW_SHUTDOWN if state is not DriveState.QUICK_STOP_ACTIVE \
                else CW_DISABLE_VOLTAGE
        return CW_SHUTDOWN if state is DriveState.READY_TO_SWITCH_ON else CW_DISABLE_VOLTAGE
    if state is DriveState.SWITCH_ON_DISABLED:
        return CW_SHUTDOWN          # transition 2
    if state is DriveState.READY_TO_SWITCH_ON:
        return CW_SWITCH_ON         # transition 3
    if state in (DriveState.SWITCHED_ON, DriveState.OPERATION_ENABLED):
        return CW_ENABLE_OPERATION  # transition 4 (and staying)
    if state is DriveState.QUICK_STOP_ACTIVE:
        return CW_DISABLE_VOLTAGE   # transition 12: out of quick stop, then up again
    return CW_DISABLE_VOLTAGE


# -- modes of operation 0x6060 / 0x6061, supported modes 0x6502 ----------------
class OpMode(enum.IntEnum):
    PROFILE_POSITION = 1
    VELOCITY = 2
    PROFILE_VELOCITY = 3
    PROFILE_TORQUE = 4
    HOMING = 6
    INTERPOLATED_POSITION = 7
    CYCLIC_SYNC_POSITION = 8
    CYCLIC_SYNC_VELOCITY = 9
    CYCLIC_SYNC_TORQUE = 10


# 0x6502 bit per mode (CiA 402-2: bit 0 pp, 1 vl, 2 pv, 3 tq, 5 hm, 6 ip,
# 7 csp, 8 csv, 9 cst)
SUPPORTED_MODE_BIT: dict[OpMode, int] = {
    OpMode.PROFILE_POSITION: 0, OpMode.VELOCITY: 1, OpMode.PROFILE_VELOCITY: 2,
    OpMode.PROFILE_TORQUE: 3, OpMode.HOMING: 5, OpMode.INTERPOLATED_POSITION: 6,
    OpMode.CYCLIC_SYNC_POSITION: 7, OpMode.CYCLIC_SYNC_VELOCITY: 8,
    OpMode.CYCLIC_SYNC_TORQUE: 9,
}


# -- SI unit velocity 0x60A9 (CiA 402-2 / ETG.6010 "SI unit" encoding) ---------
# UNSIGNED32: byte 3 (bits 24-31) the prefix, a power of ten as a signed byte;
# byte 2 (bits 16-23) the numerator's unit, byte 1 (bits 8-15) the
# denominator's, byte 0 reserved (0). Revolution is 0xB4 and minute 0x47, so
# rpm is 0x00B44700 and 0.001 rpm (prefix -3 = 0xFD) 0xFDB44700: Nanotec's
# "60A9h SI Unit Velocity" (bits 24-31 exponent, 16-23 position unit, 8-15
# time unit, preset 00B44700h) and Synapticon SOMANET's 0x60A9 table (1, 0.1,
# 0.01, 0.001 rpm = 0x00B44700, 0xFFB44700, 0xFEB44700, 0xFDB44700), which
# Maxon's EPOS4 follows. The velocity actual value 0x606C is in these units.
# Only these four are known here: a drive reporting anything else (a linear
# unit such as 0xFD010300 mm/s, another prefix, a non-zero reserved byte) is
# refused rather than guessed at.
SI_REVOLUTION = 0xB4
SI_MINUTE = 0x47
VELOCITY_UNIT_CODES: dict[str, int] = {
    "rpm": 0x00B44700,
    "0.1rpm": 0xFFB44700,
    "0.01rpm": 0xFEB44700,
    "0.001rpm": 0xFDB44700,
}
# The default of a drive without user units: 0x606C in position increments
# per second (the encoder's counts, ``counts_per_rev`` per motor revolution).
INCREMENTS_PER_S = "increments_per_s"
VELOCITY_UNITS = (INCREMENTS_PER_S, *VELOCITY_UNIT_CODES)


def velocity_unit_name(code: int) -> str | None:
    """The slipd name of a 0x60A9 value (``"0.001rpm"``), None if unknown."""
    code = int(code) & 0xFFFFFFFF
    for name, value in VELOCITY_UNIT_CODES.items():
        if value == code:
            return name
    return None


def describe_si_unit(code: int) -> str:
    """``0xFDB44700 (0.001 rpm)``, or the fields of an unknown encoding."""
    code = int(code) & 0xFFFFFFFF
    name = velocity_unit_name(code)
    if name is not None:
        return f"0x{code:08X} ({name.replace('rpm', ' rpm').strip()})"
    prefix = (code >> 24) - 256 if code >> 31 else code >> 24
    return (f"0x{code:08X} (prefix 10^{prefix}, unit 0x{(code >> 16) & 0xFF:02X} / "
            f"0x{(code >> 8) & 0xFF:02X}, reserved 0x{code & 0xFF:02X})")


def rev_s_per_unit(unit: str, counts_per_rev: int) -> float:
    """Motor revolutions per second of one unit of 0x606C in ``unit``."""
    if unit == INCREMENTS_PER_S:
        return 1.0 / int(counts_per_rev)
    code = VELOCITY_UNIT_CODES[unit]  # KeyError: not a unit slipd knows
    prefix = (code >> 24) - 256 if code >> 31 else code >> 24
    return 10.0 ** prefix / 60.0


def supported_modes(word: int) -> list[OpMode]:
    return [m for m, bit in SUPPORTED_MODE_BIT.items() if int(word) >> bit & 1]


def torque_mode(word: int) -> OpMode | None:
    """Cyclic synchronous torque if the drive has it, else profile torque,
    else None (the drive cannot be torque-commanded)."""
    modes = supported_modes(word)
    for m in (OpMode.CYCLIC_SYNC_TORQUE, OpMode.PROFILE_TORQUE):
        if m in modes:
            return m
    return None


# -- EMCY (CiA 301 table "emergency error codes"; CiA 402 refines them) -------
EMCY_CLASSES: tuple[tuple[int, int, str], ...] = (
    (0x0000, 0xFF00, "error reset or no error"),
    (0x1000, 0xFF00, "generic error"),
    (0x2000, 0xF000, "current"),
    (0x3000, 0xF000, "voltage"),
    (0x4000, 0xF000, "temperature"),
    (0x5000, 0xFF00, "device hardware"),
    (0x6000, 0xF000, "device software"),
    (0x7000, 0xFF00, "additional modules"),
    (0x8000, 0xF000, "monitoring"),
    (0x9000, 0xFF00, "external error"),
    (0xF000, 0xFF00, "additional functions"),
    (0xFF00, 0xFF00, "device specific"),
)

# A few codes worth their own words (CiA 301 / CiA 402-2 annex).
EMCY_NAMES: dict[int, str] = {
    0x2310: "continuous over-current",
    0x2320: "short circuit at outputs",
    0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage",
    0x4210: "excess temperature device",
    0x4310: "excess temperature drive",
    0x5530: "data storage (non-volatile memory)",
    0x7121: "motor blocked",
    0x7305: "incremental sensor 1 fault",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode",
    0x8130: "life guard error or heartbeat error",
    0x8140: "recovered from bus off",
    0x8210: "PDO not processed due to length error",
    0x8250: "RPDO timeout",
    0x8400: "velocity speed controller",
    0x8611: "following error",
    0x8700: "sync controller",
}


def emcy_class(code: int) -> str:
    """The CiA 301 class of an EMCY code; codes the table's exact rows miss
    (CiA 402's 0x5530, 0x7121, ...) by their first hex digit."""
    code = int(code) & 0xFFFF
    for value, mask, name in EMCY_CLASSES:
        if code & mask == value:
            return name
    for value, _, name in EMCY_CLASSES:
        if code & 0xF000 == value & 0xF000 and value & 0x0F00 == 0:
            return name
    return "unknown class"


def describe_emcy(code: int, register: int = 0) -> str:
    """``EMCY 0x2310 (current: continuous over-current), error register 0x03``."""
    code = int(code) & 0xFFFF
    name = EMCY_NAMES.get(code)
    cls = emcy_class(code)
    what = f"{cls}: {name}" if name else cls
    return f"EMCY 0x{code:04X} ({what}), error register 0x{int(register) & 0xFF:02X}"


# -- SDO abort codes (CiA 301 table "SDO abort codes") -------------------------
SDO_ABORTS: dict[int, str] = {
    0x05030000: "toggle bit not alternated",
    0x05040000: "SDO protocol timed out",
    0x05040001: "command specifier not valid or unknown",
    0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write only object",
    0x06010002: "attempt to write a read only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "the number and length of the objects to be mapped would exceed PDO length",
    0x06040043: "general parameter incompatibility",
    0x06040047: "general internal incompatibility in the device",
    0x06060000: "access failed due to a hardware error",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06090011: "sub-index does not exist",
    0x06090030: "invalid value for parameter",
    0x06090031: "value of parameter written too high",
    0x06090032: "value of parameter written too low",
    0x08000000: "general error",
    0x08000020: "data cannot be transferred or stored to the application",
    0x08000021: "data cannot be transferred because of local control",
    0x08000022: "data cannot be transferred because of the present device state",
    0x060A0023: "resource not available: SDO connection",
}


def describe_abort(code: int) -> str:
    code = int(code) & 0xFFFFFFFF
    return f"SDO abort 0x{code:08X} ({SDO_ABORTS.get(code, 'unknown abort code')})"


# NMT states in a heartbeat (CiA 301), the toggle bit 7 masked off
NMT_STATES: dict[int, str] = {0x00: "boot-up", 0x04: "stopped", 0x05: "operational",
                              0x7F: "pre-operational"}
NMT_OPERATIONAL = 0x05
NMT_PRE_OPERATIONAL = 0x7F

# -- COB-IDs (CiA 301 predefined connection set) ----------------------------------
COB_NMT = 0x000
COB_SYNC = 0x080
COB_EMCY = 0x080      # + node id
COB_TPDO = (0x180, 0x280, 0x380, 0x480)   # + node id
COB_RPDO = (0x200, 0x300, 0x400, 0x500)   # + node id
COB_SDO_TX = 0x580    # server -> client, + node id
COB_SDO_RX = 0x600    # client -> server, + node id
COB_HEARTBEAT = 0x700  # + node id

# CiA 402 multi-axis devices: the objects of axis n (0-based) at 0x6000 + n * 0x800
AXIS_OFFSET = 0x800


def axis_index(index: int, axis: int) -> int:
    """The object index of a 0x6xxx profile object for ``axis`` (0 or 1)."""
    return int(index) + AXIS_OFFSET * int(axis)


__all__ = [name for name in dir() if name.isupper() or name in (
    "DriveState", "OpMode", "axis_index", "describe_abort", "describe_emcy",
    "describe_si_unit", "describe_statusword", "drive_state", "emcy_class", "next_command",
    "rev_s_per_unit", "supported_modes", "torque_mode", "velocity_unit_name")]
