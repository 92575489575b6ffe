"""Generate ``slipd_odrive.dbc`` from the codec's message table.

Usage: ``python -m firmware_io.dbc.generate [--nodes 0,1] [-o FILE]``.
Messages are named ``Axis<node>_<CAN Simple name>`` and have ODrive's
lengths; signal names, value names (axis states, procedure results, modes,
the error words' bits) and layouts follow ODrive's own DBC for firmware
0.6.10 (``odrive-cansimple-0.6.10.dbc`` next to this file; a test compares
the two signal by signal). Floats are IEEE-754 (``SIG_VALTYPE_ 1``).
"""

from __future__ import annotations

import argparse
import enum
import sys
from collections.abc import Iterable

from firmware_io.dbc import DBC_PATH
from firmware_io.odrive import codec

# codec field name -> DBC signal name
SIGNAL_NAMES: dict[tuple[int, str], str] = {
    (0x00, "protocol_version"): "Protocol_Version",
    (0x00, "hw_version_major"): "Hw_Version_Major",
    (0x00, "hw_version_minor"): "Hw_Version_Minor",
    (0x00, "hw_version_variant"): "Hw_Version_Variant",
    (0x00, "fw_version_major"): "Fw_Version_Major",
    (0x00, "fw_version_minor"): "Fw_Version_Minor",
    (0x00, "fw_version_revision"): "Fw_Version_Revision",
    (0x00, "fw_version_unreleased"): "Fw_Version_Unreleased",
    (0x04, "opcode"): "Opcode",
    (0x04, "endpoint_id"): "Endpoint_ID",
    (0x04, "reserved"): "Reserved",
    (0x04, "value"): "Value",
    (0x05, "reserved0"): "Reserved0",
    (0x05, "endpoint_id"): "Endpoint_ID",
    (0x05, "reserved1"): "Reserved1",
    (0x05, "value"): "Value",
    (0x06, "address_node_id"): "Node_ID",
    (0x06, "serial_number"): "Serial_Number",
    (0x0C, "input_pos_rev"): "Input_Pos",
    (0x0C, "vel_ff_rev_s"): "Vel_FF",
    (0x0C, "torque_ff_nm"): "Torque_FF",
    (0x11, "traj_vel_limit_rev_s"): "Traj_Vel_Limit",
    (0x12, "traj_accel_limit_rev_s2"): "Traj_Accel_Limit",
    (0x12, "traj_decel_limit_rev_s2"): "Traj_Decel_Limit",
    (0x13, "traj_inertia_nm_per_rev_s2"): "Traj_Inertia",
    (0x14, "iq_setpoint_a"): "Iq_Setpoint",
    (0x14, "iq_measured_a"): "Iq_Measured",
    (0x15, "fet_temperature_c"): "FET_Temperature",
    (0x15, "motor_temperature_c"): "Motor_Temperature",
    (0x16, "action"): "Action",
    (0x19, "position_rev"): "Position",
    (0x1A, "pos_gain_rev_s_per_rev"): "Pos_Gain",
    (0x1B, "vel_gain_nm_per_rev_s"): "Vel_Gain",
    (0x1B, "vel_integrator_gain_nm_per_rev"): "Vel_Integrator_Gain",
    (0x1D, "electrical_power_w"): "Electrical_Power",
    (0x1D, "mechanical_power_w"): "Mechanical_Power",
    (0x01, "axis_error"): "Axis_Error",
    (0x01, "axis_state"): "Axis_State",
    (0x01, "procedure_result"): "Procedure_Result",
    (0x01, "trajectory_done"): "Trajectory_Done_Flag",
    (0x03, "active_errors"): "Active_Errors",
    (0x03, "disarm_reason"): "Disarm_Reason",
    (0x07, "requested_state"): "Axis_Requested_State",
    (0x09, "pos_rev"): "Pos_Estimate",
    (0x09, "vel_rev_s"): "Vel_Estimate",
    (0x0B, "control_mode"): "Control_Mode",
    (0x0B, "input_mode"): "Input_Mode",
    (0x0D, "vel_rev_s"): "Input_Vel",
    (0x0D, "torque_ff_nm"): "Input_Torque_FF",
    (0x0E, "torque_nm"): "Input_Torque",
    (0x0F, "velocity_limit_rev_s"): "Velocity_Limit",
    (0x0F, "current_limit_a"): "Current_Limit",
    (0x17, "bus_voltage_v"): "Bus_Voltage",
    (0x17, "bus_current_a"): "Bus_Current",
    (0x18, "identify"): "Identify",
    (0x1C, "torque_target_nm"): "Torque_Target",
    (0x1C, "torque_estimate_nm"): "Torque_Estimate",
}
UNITS: dict[str, str] = {
    "Pos_Estimate": "rev",
    "Vel_Estimate": "rev/s",
    "Input_Vel": "rev/s",
    "Input_Torque_FF": "Nm",
    "Input_Torque": "Nm",
    "Velocity_Limit": "rev/s",
    "Current_Limit": "A",
    "Bus_Voltage": "V",
    "Bus_Current": "A",
    "Torque_Target": "Nm",
    "Torque_Estimate": "Nm",
    "Input_Pos": "rev",
    "Vel_FF": "rev/s",
    "Torque_FF": "Nm",
    "Traj_Vel_Limit": "rev/s",
    "Traj_Accel_Limit": "rev/s^2",
    "Traj_Decel_Limit": "rev/s^2",
    "Traj_Inertia": "Nm/(rev/s^2)",
    "Iq_Setpoint": "A",
    "Iq_Measured": "A",
    "FET_Temperature": "deg C",
    "Motor_Temperature": "deg C",
    "Position": "rev",
    "Pos_Gain": "(rev/s) / rev",
    "Vel_Gain": "Nm / (rev/s)",
    "Vel_Integrator_Gain": "Nm / rev",
    "Electrical_Power": "W",
    "Mechanical_Power": "W",
}
# ODrive's DBC marks the SDO endpoint id a multiplexer (with no multiplexed
# signals: the value's type depends on the endpoint).
MULTIPLEXERS = frozenset({"Endpoint_ID"})
_BITS = {"I": 32, "H": 16, "h": 16, "B": 8, "f": 32, "6s": 48}


def value_names(kind: type[enum.IntEnum] | type[enum.IntFlag]) -> dict[int, str]:
    """The value table ODrive's DBC gives a signal of this type (an error
    word's table lists its bits)."""
    if kind is codec.ControlMode:
        return {m.value: f"{m.name}_CONTROL" for m in kind}
    if kind is codec.RebootAction:  # ODrive's names are the functions called
        return {m.value: m.name.lower() for m in kind}
    out: dict[int, str] = {}
    for name, member in kind.__members__.items():  # NONE = 0 too; aliases after
        out.setdefault(int(member), name)
    return out


def _signals(cls: type) -> Iterable[tuple[str, int, int, bool, object]]:
    """(name, start bit, length, is_float, kind) in little-endian layout."""
    start = 0
    for field, code, kind in cls.LAYOUT:
        bits = _BITS[code]
        length = 1 if kind == "bool" else bits
        yield SIGNAL_NAMES[(cls.CMD_ID, field)], start, length, code == "f", kind
        start += bits


def generate(nodes: Iterable[int] = (0, 1)) -> str:
    nodes = list(nodes)
    lines = [
        'VERSION ""',
        "",
        "NS_ :",
        "\tCM_",
        "\tVAL_",
        "\tSIG_VALTYPE_",
        "\tBO_TX_BU_",
        "",
        "BS_:",
        "",
        "BU_: Master " + " ".join(f"ODrive_Axis{n}" for n in nodes),
        "",
    ]
    valtypes: list[str] = []
    senders: list[str] = []
    values: list[str] = []
    comments: list[str] = [
        'CM_ "ODrive CAN Simple (firmware 0.6) frames used by slipd, lengths and layouts '
        "as in ODrive Robotics' DBC for firmware 0.6.10; generated by "
        'firmware_io.dbc.generate from firmware_io.odrive.codec. Do not edit.";'
    ]
    for node in nodes:
        drive = f"ODrive_Axis{node}"
        for cls in codec.MESSAGE_TYPES:
            arb_id = codec.arbitration_id(node, cls.CMD_ID)
            sender, receiver = (drive, "Master") if cls.FROM_DRIVE else ("Master", drive)
            name = f"Axis{node}_{cls.NAME}"
            lines.append(f"BO_ {arb_id} {name}: {cls.LENGTH} {sender}")
            if cls.BOTH_WAYS:
                senders.append(f"BO_TX_BU_ {arb_id} : Master,{drive};")
            for sig, start, length, is_float, kind in _signals(cls):
                if is_float:
                    # unsigned as in ODrive's DBC (the sign is the float's own)
                    sign, rng = "+", "[-3.4028235e+38|3.4028235e+38]"
                    valtypes.append(f"SIG_VALTYPE_ {arb_id} {sig} : 1;")
                    factor = "1"
                elif kind == "ff16":  # int16 counts of FF16_SCALE
                    sign, factor = "-", f"{codec.FF16_SCALE:g}"
                    lo, hi = -32768 * codec.FF16_SCALE, 32767 * codec.FF16_SCALE
                    rng = f"[{lo:g}|{hi:g}]"
                else:
                    sign, rng, factor = "+", f"[0|{(1 << length) - 1}]", "1"
                unit = UNITS.get(sig, "")
                mux = " M" if sig in MULTIPLEXERS else ""
                lines.append(f' SG_ {sig}{mux} : {start}|{length}@1{sign} ({factor},0) {rng} '
                             f'"{unit}" {receiver}')
                if isinstance(kind, type) and issubclass(kind, (enum.IntEnum, enum.IntFlag)):
                    table = " ".join(f'{v} "{n}"' for v, n in value_names(kind).items())
                    values.append(f"VAL_ {arb_id} {sig} {table} ;")
            lines.append("")
    return "\n".join(lines + senders + [""] + comments + [""] + valtypes + [""] + values) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", default="0,1", help="comma-separated node ids (default 0,1)")
    ap.add_argument("-o", "--output", default=str(DBC_PATH), help="output file ('-' = stdout)")
    args = ap.parse_args(argv)
    text = generate(int(n) for n in args.nodes.split(","))
    if args.output == "-":
        sys.stdout.write(text)
    else:
        with open(args.output, "w", encoding="ascii") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
