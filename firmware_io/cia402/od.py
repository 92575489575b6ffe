"""Object dictionaries (EDS files) for the CiA 402 client: the files slipd
ships and the check that a drive maker's file has what slipd needs.

The check runs before any frame is sent: an EDS lacking an object the
client would map or write is refused with the objects it lacks, rather than
discovered as an SDO abort (or canopen's logged warning: ``PdoMap.
add_variable`` only logs a missing object) in the middle of configuring.
"""

from __future__ import annotations

from pathlib import Path

import canopen

from firmware_io.cia402.codec import axis_index

EDS_DIR = Path(__file__).resolve().parent / "eds"
SHIPPED_EDS = {1: EDS_DIR / "slipd-cia402-1axis.eds", 2: EDS_DIR / "slipd-cia402-2axis.eds"}

# Communication objects (CiA 301) the client writes or reads.
REQUIRED_COMM: dict[int, str] = {
    0x1000: "device type",
    0x1016: "consumer heartbeat time",
    0x1017: "producer heartbeat time",
}
# Profile objects (CiA 402) per axis.
REQUIRED_AXIS: dict[int, str] = {
    0x6040: "controlword",
    0x6041: "statusword",
    0x6060: "modes of operation",
    0x6061: "modes of operation display",
    0x6064: "position actual value",
    0x606C: "velocity actual value",
    0x6071: "target torque",
    0x6072: "max torque",
    0x6076: "motor rated torque",
    0x6077: "torque actual value",
    0x6502: "supported drive modes",
}
# Written when present (a drive without them keeps its own behaviour; said
# once as a warning): SYNC period, interpolation period, stop reactions.
OPTIONAL_AXIS: dict[int, str] = {
    0x605A: "quick stop option code",
    0x605E: "fault reaction option code",
    0x60C2: "interpolation time period",
    0x60B2: "torque offset",
}
OPTIONAL_COMM: dict[int, str] = {0x1006: "communication cycle period"}
# DC link circuit voltage (CiA 402-2, a device object: mV, UNSIGNED32):
# reported and judged where the EDS has it (firmware_io.cia402.client).
DC_LINK = 0x6079


class EdsError(ValueError):
    """An EDS file that cannot be used (unreadable, or lacking objects)."""


def load_od(path: str | Path, node_id: int) -> canopen.ObjectDictionary:
    """The object dictionary of ``path`` for ``node_id`` ($NODEID resolved)."""
    p = Path(path)
    if not p.is_file():
        raise EdsError(f"EDS file {p} does not exist")
    try:
        return canopen.import_od(str(p), node_id)
    except Exception as exc:  # noqa: BLE001 - configparser and canopen errors alike
        raise EdsError(f"EDS file {p} could not be read: {' '.join(str(exc).split())}") \
            from None


def missing_objects(od: canopen.ObjectDictionary, axis: int, n_pdo: int = 3) -> list[str]:
    """The objects slipd needs that ``od`` lacks, as ``0x6071 target torque``."""
    out = [f"0x{i:04X} {name}" for i, name in REQUIRED_COMM.items() if i not in od]
    for i, name in REQUIRED_AXIS.items():
        idx = axis_index(i, axis)
        if idx not in od:
            out.append(f"0x{idx:04X} {name}" + (f" (axis {axis})" if axis else ""))
    rpdo, tpdos = pdo_numbers(axis)
    for no in (rpdo,):
        for base, what in ((0x1400, "RPDO communication"), (0x1600, "RPDO mapping")):
            if base + no - 1 not in od:
                out.append(f"0x{base + no - 1:04X} {what} parameter {no}")
    for no in tpdos[:max(1, n_pdo - 1)]:
        for base, what in ((0x1800, "TPDO communication"), (0x1A00, "TPDO mapping")):
            if base + no - 1 not in od:
                out.append(f"0x{base + no - 1:04X} {what} parameter {no}")
    return out


def pdo_numbers(axis: int) -> tuple[int, tuple[int, int]]:
    """(RPDO number, (TPDO numbers)) slipd uses for ``axis`` of a node:
    axis 0 RPDO 1, TPDO 1-2; axis 1 RPDO 2, TPDO 3-4."""
    return 1 + axis, (1 + 2 * axis, 2 + 2 * axis)


__all__ = ["DC_LINK", "EDS_DIR", "OPTIONAL_AXIS", "OPTIONAL_COMM", "REQUIRED_AXIS", "REQUIRED_COMM",
           "SHIPPED_EDS", "EdsError", "load_od", "missing_objects", "pdo_numbers"]
