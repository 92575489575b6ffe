"""Writes the EDS files slipd ships for its virtual CiA 402 drive
(``slipd-cia402-1axis.eds``, ``slipd-cia402-2axis.eds``).

Run from this directory: ``python generate.py``. The files are checked in;
this script only says where their content comes from. Object layout per
CiA 301 (communication profile) and CiA 402-2 (drive profile; axis n of a
multi-axis device at 0x6000 + n * 0x800). Data types per CiA 301 table
"object dictionary data types": 0x0002 INTEGER8, 0x0003 INTEGER16,
0x0004 INTEGER32, 0x0005 UNSIGNED8, 0x0006 UNSIGNED16, 0x0007 UNSIGNED32.
"""

from __future__ import annotations

from pathlib import Path

I8, I16, I32, U8, U16, U32 = 0x0002, 0x0003, 0x0004, 0x0005, 0x0006, 0x0007
# The predefined connection set's four RPDOs and four TPDOs (CiA 301) in
# either file, as a real drive has them (EPOS4: 4 + 4): slipd maps two TPDOs
# per axis, and a one-axis node's TPDO 3 carries the DC link voltage.
N_PDO = 4

# index, name, type, access, default, mappable
AXIS_OBJECTS = [
    (0x603F, "Error code", U16, "ro", "0", 1),
    (0x6040, "Controlword", U16, "rw", "0", 1),
    (0x6041, "Statusword", U16, "ro", "0", 1),
    (0x605A, "Quick stop option code", I16, "rw", "2", 0),
    (0x605E, "Fault reaction option code", I16, "rw", "2", 0),
    (0x6060, "Modes of operation", I8, "rw", "0", 1),
    (0x6061, "Modes of operation display", I8, "ro", "0", 1),
    (0x6064, "Position actual value", I32, "ro", "0", 1),
    (0x606C, "Velocity actual value", I32, "ro", "0", 1),
    (0x6071, "Target torque", I16, "rw", "0", 1),
    (0x6072, "Max torque", U16, "rw", "1000", 1),
    (0x6076, "Motor rated torque", U32, "rw", "500", 0),
    (0x6077, "Torque actual value", I16, "ro", "0", 1),
    # per mille of rated torque per second; 0 = no ramp (Nanotec, Beckhoff preset)
    (0x6087, "Torque slope", U32, "rw", "0", 0),
    # CiA 402-2 / ETG.6010 SI unit encoding: 0x00B44700 rpm (the virtual
    # drive reports 0x606C in increments/s and answers reads of it with abort
    # 0x06020000 unless it is given a velocity unit)
    (0x60A9, "SI unit velocity", U32, "rw", "0x00B44700", 0),
    (0x60B2, "Torque offset", I16, "rw", "0", 1),
    # bits 3 (profile torque) and 9 (cyclic synchronous torque)
    (0x6502, "Supported drive modes", U32, "ro", "0x00000208", 0),
]


def var(index: int, name: str, dtype: int, access: str, default: str, pdo: int,
        sub: int | None = None) -> str:
    head = f"[{index:04X}]" if sub is None else f"[{index:04X}sub{sub:X}]"
    return (f"{head}\nParameterName={name}\nObjectType=0x7\nDataType=0x{dtype:04X}\n"
            f"AccessType={access}\nDefaultValue={default}\nPDOMapping={pdo}\n")


def record(index: int, name: str, subs: list[tuple[int, str, int, str, str]],
           otype: int = 0x9) -> str:
    out = [f"[{index:04X}]\nParameterName={name}\nObjectType=0x{otype:X}\n"
           f"SubNumber={len(subs)}\n"]
    for sub, sname, dtype, access, default in subs:
        out.append(var(index, sname, dtype, access, default, 0, sub))
    return "\n".join(out)


def eds(axes: int) -> str:
    n_pdo = N_PDO
    objs: list[tuple[int, str]] = []
    objs.append((0x1000, var(0x1000, "Device type", U32, "ro", "0x00020192", 0)))
    objs.append((0x1001, var(0x1001, "Error register", U8, "ro", "0", 0)))
    objs.append((0x1005, var(0x1005, "COB-ID SYNC", U32, "rw", "0x00000080", 0)))
    objs.append((0x1006, var(0x1006, "Communication cycle period", U32, "rw", "0", 0)))
    objs.append((0x1014, var(0x1014, "COB-ID EMCY", U32, "ro", "$NODEID+0x80", 0)))
    objs.append((0x1016, record(0x1016, "Consumer heartbeat time", [
        (0, "Highest sub-index supported", U8, "const", "1"),
        (1, "Consumer heartbeat time 1", U32, "rw", "0")], otype=0x8)))
    objs.append((0x1017, var(0x1017, "Producer heartbeat time", U16, "rw", "0", 0)))
    objs.append((0x1018, record(0x1018, "Identity object", [
        (0, "Highest sub-index supported", U8, "const", "4"),
        (1, "Vendor-ID", U32, "ro", "0"),
        (2, "Product code", U32, "ro", f"0x{0x5D402000 + axes:08X}"),
        (3, "Revision number", U32, "ro", "0x00010000"),
        (4, "Serial number", U32, "ro", "0")])))
    rpdo_base = (0x200, 0x300, 0x400, 0x500)
    tpdo_base = (0x180, 0x280, 0x380, 0x480)
    for i in range(n_pdo):
        objs.append((0x1400 + i, record(0x1400 + i, f"RPDO {i + 1} communication parameter", [
            (0, "Highest sub-index supported", U8, "const", "2"),
            (1, "COB-ID used by RPDO", U32, "rw", f"$NODEID+0x{rpdo_base[i]:X}"),
            (2, "Transmission type", U8, "rw", "255")])))
    for i in range(n_pdo):
        objs.append((0x1600 + i, record(0x1600 + i, f"RPDO {i + 1} mapping parameter",
                                        [(0, "Number of mapped objects", U8, "rw", "0")] +
                                        [(s, f"Mapped object {s}", U32, "rw", "0")
                                         for s in range(1, 9)])))
    for i in range(n_pdo):
        objs.append((0x1800 + i, record(0x1800 + i, f"TPDO {i + 1} communication parameter", [
            (0, "Highest sub-index supported", U8, "const", "5"),
            (1, "COB-ID used by TPDO", U32, "rw", f"$NODEID+0x{tpdo_base[i]:X}"),
            (2, "Transmission type", U8, "rw", "255"),
            (3, "Inhibit time", U16, "rw", "0"),
            (5, "Event timer", U16, "rw", "0")])))
    for i in range(n_pdo):
        objs.append((0x1A00 + i, record(0x1A00 + i, f"TPDO {i + 1} mapping parameter",
                                        [(0, "Number of mapped objects", U8, "rw", "0")] +
                                        [(s, f"Mapped object {s}", U32, "rw", "0")
                                         for s in range(1, 9)])))
    for a in range(axes):
        off = 0x800 * a
        suffix = "" if axes == 1 else f" axis {a + 1}"
        for index, name, dtype, access, default, pdo in AXIS_OBJECTS:
            objs.append((index + off, var(index + off, name + suffix, dtype, access,
                                          default, pdo)))
        if a == 0:
            # a device object (one DC link for the node's axes, as Beckhoff's
            # "6079 DC link circuit voltage (Device)"): UNSIGNED32 mV, ro, TPDO
            objs.append((0x6079, var(0x6079, "DC link circuit voltage", U32, "ro", "24000",
                                     1)))
        objs.append((0x60C2 + off, record(0x60C2 + off, "Interpolation time period" + suffix, [
            (0, "Highest sub-index supported", U8, "const", "2"),
            (1, "Interpolation time period value", U8, "rw", "1"),
            (2, "Interpolation time index", I8, "rw", "-3")])))
    objs.sort()
    mandatory = [0x1000, 0x1001, 0x1018]
    optional = [i for i, _ in objs if i < 0x2000 and i not in mandatory]
    profile = [i for i, _ in objs if i >= 0x6000]

    def listing(title: str, indices: list[int]) -> str:
        lines = [f"[{title}]", f"SupportedObjects={len(indices)}"]
        lines += [f"{k + 1}=0x{i:04X}" for k, i in enumerate(indices)]
        return "\n".join(lines) + "\n"

    head = (
        "; Generated by firmware_io/cia402/eds/generate.py; do not edit by hand.\n"
        "[FileInfo]\n"
        f"FileName=slipd-cia402-{axes}axis.eds\nFileVersion=1\nFileRevision=0\n"
        "EDSVersion=4.0\n"
        f"Description=slipd virtual CiA 402 drive, {axes} axis (cyclic synchronous and "
        "profile torque)\nCreatedBy=slipd\n\n"
        "[DeviceInfo]\nVendorName=slipd\nVendorNumber=0\n"
        f"ProductName=slipd virtual CiA 402 drive ({axes} axis)\n"
        f"ProductNumber=0x{0x5D402000 + axes:08X}\nRevisionNumber=0x00010000\n"
        "BaudRate_125=1\nBaudRate_250=1\nBaudRate_500=1\nBaudRate_1000=1\n"
        "SimpleBootUpMaster=0\nSimpleBootUpSlave=1\nGranularity=8\nDynamicChannelsSupported=0\n"
        "GroupMessaging=0\n"
        f"NrOfRXPDO={n_pdo}\nNrOfTXPDO={n_pdo}\nLSS_Supported=0\n\n"
        "[DummyUsage]\nDummy0001=0\nDummy0002=0\nDummy0003=0\nDummy0004=0\nDummy0005=0\n"
        "Dummy0006=0\nDummy0007=0\n\n"
    )
    body = "\n".join(text for _, text in objs)
    return (head + listing("MandatoryObjects", mandatory) + "\n"
            + listing("OptionalObjects", optional + profile) + "\n"
            + listing("ManufacturerObjects", []) + "\n" + body)


def main() -> None:
    here = Path(__file__).resolve().parent
    for axes in (1, 2):
        (here / f"slipd-cia402-{axes}axis.eds").write_text(eds(axes))


if __name__ == "__main__":
    main()
