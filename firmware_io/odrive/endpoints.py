"""ODrive endpoint tables (``flat_endpoints.json``) and SDO value encoding.

CAN Simple's RxSdo / TxSdo frames address a firmware property or function by
a 16-bit endpoint id. ODrive publishes the ids as ``flat_endpoints.json``
with each firmware release; they change between releases, so a table is
only valid for the firmware version it names, and for the board (its
``hw_version``) when it names one: the ids may differ between boards, whose
interfaces differ (GPIOs, thermistors).
Both are checked against the drive's Get_Version before any SDO access
(:meth:`EndpointTable.check_firmware`).

slipd ships the entries it uses for firmware 0.6.10
(``endpoints/flat_endpoints-0.6.10.json``, origin stated inside). Any file in
ODrive's format (``{"fw_version": ..., "hw_version": ..., "endpoints": {path:
{"id": n, "type": t}}}``) can be loaded instead, e.g. ODrive's full table for
a newer firmware.

SDO values travel in the 32-bit ``Value`` signal: the endpoint's value in its
own type, little-endian, zero-padded to 4 bytes. Types wider than 4 bytes
(uint64, int64) and endpoint references cannot be read or written over CAN
Simple; a function is called by writing 0 to its id.
"""

from __future__ import annotations

import json
import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

SHIPPED_DIR = Path(__file__).with_name("endpoints")
SHIPPED_VERSIONS: tuple[str, ...] = ("0.6.10",)

# type -> struct code of the value inside the 4-byte Value field
_VALUE_CODES: dict[str, str] = {
    "bool": "?", "uint8": "B", "uint16": "H", "uint32": "I",
    "int8": "b", "int16": "h", "int32": "i", "float": "f",
}
_INT_RANGES: dict[str, tuple[int, int]] = {
    "uint8": (0, 0xFF), "uint16": (0, 0xFFFF), "uint32": (0, 0xFFFFFFFF),
    "int8": (-0x80, 0x7F), "int16": (-0x8000, 0x7FFF), "int32": (-0x80000000, 0x7FFFFFFF),
}
_F32_MAX = 3.4028234663852886e38


class EndpointError(ValueError):
    """A bad endpoint table, an unknown endpoint, or a value its type cannot
    carry (one-line message)."""


@dataclass(frozen=True)
class Endpoint:
    path: str
    id: int
    type: str

    @property
    def is_function(self) -> bool:
        return self.type == "function"

    @property
    def sdo_capable(self) -> bool:
        """Readable/writable through the 4-byte SDO Value (or a function)."""
        return self.is_function or self.type in _VALUE_CODES

    def encode(self, value: Any) -> int:
        """``value`` as the SDO ``Value`` (u32). Raises :class:`EndpointError`."""
        if self.is_function:
            return 0
        code = _VALUE_CODES.get(self.type)
        if code is None:
            raise EndpointError(f"{self.path} is a {self.type}: not carried by a CAN Simple SDO")
        if self.type == "bool":
            if not isinstance(value, (bool, int)) or int(value) not in (0, 1):
                raise EndpointError(f"{self.path} is a bool, got {value!r}")
            packed = struct.pack("<?", bool(value))
        elif self.type == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise EndpointError(f"{self.path} is a float, got {value!r}")
            x = float(value)
            if math.isnan(x) or (math.isfinite(x) and abs(x) > _F32_MAX):
                raise EndpointError(f"{self.path} = {value!r} is not a float32 value")
            packed = struct.pack("<f", x)
        else:
            lo, hi = _INT_RANGES[self.type]
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise EndpointError(f"{self.path} is a {self.type} in [{lo}, {hi}], got {value!r}")
            packed = struct.pack("<" + code, value)
        return int.from_bytes(packed.ljust(4, b"\0"), "little")

    def decode(self, raw: int) -> Any:
        """The endpoint's value from the SDO ``Value`` (u32). A bool other than
        0/1 or a value with bits beyond its type raises :class:`EndpointError`."""
        code = _VALUE_CODES.get(self.type)
        if code is None:
            raise EndpointError(f"{self.path} is a {self.type}: no value to decode")
        data = int(raw).to_bytes(4, "little")
        size = struct.calcsize(code)
        if any(data[size:]):
            raise EndpointError(f"{self.path} ({self.type}) answer 0x{raw:08x} has bits "
                                f"beyond its {size} byte(s)")
        if self.type == "bool":
            if data[0] > 1:
                raise EndpointError(f"{self.path} (bool) answer {data[0]} is not 0 or 1")
            return bool(data[0])
        return struct.unpack("<" + code, data[:size])[0]


def _version_tuple(text: str, where: str) -> tuple[int, int, int]:
    parts = str(text).split(".")
    if len(parts) != 3 or not all(p.isdigit() for p in parts):
        raise EndpointError(f"{where}: version {text!r} is not MAJOR.MINOR.REVISION")
    return int(parts[0]), int(parts[1]), int(parts[2])


class EndpointTable:
    """The endpoints of one firmware version, by path."""

    def __init__(self, fw_version: str, hw_version: str | None,
                 endpoints: dict[str, Endpoint], source: str) -> None:
        self.fw_version = fw_version
        self.firmware: tuple[int, int, int] = _version_tuple(fw_version, source)
        self.hw_version = hw_version
        self.hardware: tuple[int, int, int] | None = (
            _version_tuple(hw_version, source) if hw_version is not None else None)
        self.source = source
        self._by_path = MappingProxyType(dict(endpoints))
        self._by_id = MappingProxyType({e.id: e for e in endpoints.values()})

    @classmethod
    def from_dict(cls, doc: Any, source: str = "<dict>") -> EndpointTable:
        if not isinstance(doc, dict):
            raise EndpointError(f"{source}: not a JSON object")
        fw = doc.get("fw_version")
        if not isinstance(fw, str):
            raise EndpointError(f"{source}: no \"fw_version\" string")
        raw = doc.get("endpoints")
        if not isinstance(raw, dict) or not raw:
            raise EndpointError(f"{source}: no \"endpoints\" object")
        endpoints: dict[str, Endpoint] = {}
        seen: dict[int, str] = {}
        for path, spec in raw.items():
            if not isinstance(spec, dict):
                raise EndpointError(f"{source}: endpoint {path!r} is not an object")
            eid, etype = spec.get("id"), spec.get("type")
            if isinstance(eid, bool) or not isinstance(eid, int) or not 0 <= eid <= 0xFFFF:
                raise EndpointError(f"{source}: endpoint {path!r} id {eid!r} is not a u16")
            if not isinstance(etype, str):
                raise EndpointError(f"{source}: endpoint {path!r} has no type")
            if eid in seen:
                raise EndpointError(f"{source}: id {eid} used by {seen[eid]!r} and {path!r}")
            seen[eid] = path
            endpoints[path] = Endpoint(path, eid, etype)
        hw = doc.get("hw_version")
        return cls(fw, hw if isinstance(hw, str) else None, endpoints, source)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> EndpointTable:
        p = Path(path)
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except OSError as exc:
            raise EndpointError(f"cannot read endpoint table {p}: {exc.strerror or exc}") from None
        except json.JSONDecodeError as exc:
            raise EndpointError(f"endpoint table {p} is not JSON: {exc.msg} at line "
                                f"{exc.lineno}") from None
        return cls.from_dict(doc, str(p))

    @classmethod
    def shipped(cls, fw_version: str = "0.6.10") -> EndpointTable:
        if fw_version not in SHIPPED_VERSIONS:
            raise EndpointError(f"slipd ships endpoint tables for firmware "
                                f"{', '.join(SHIPPED_VERSIONS)}, not {fw_version}; give "
                                "ODrive's flat_endpoints.json for it")
        return cls.load(SHIPPED_DIR / f"flat_endpoints-{fw_version}.json")

    def __getitem__(self, path: str) -> Endpoint:
        try:
            return self._by_path[path]
        except KeyError:
            raise EndpointError(f"endpoint {path!r} is not in the table for firmware "
                                f"{self.fw_version} ({self.source})") from None

    def __contains__(self, path: object) -> bool:
        return path in self._by_path

    def by_id(self, endpoint_id: int) -> Endpoint | None:
        return self._by_id.get(endpoint_id)

    def paths(self) -> tuple[str, ...]:
        return tuple(self._by_path)

    def check_firmware(self, firmware: tuple[int, int, int],
                       hardware: tuple[int, int, int] | None = None) -> None:
        """Raise :class:`EndpointError` unless ``firmware`` (from the drive's
        Get_Version) is the version this table was made for, and ``hardware``
        (major, minor, variant) its board when the table names one: boards
        differ in their interface (GPIOs, thermistors), so a table for another
        board may name other endpoints by the same ids."""
        if tuple(firmware) != self.firmware:
            fw = ".".join(str(x) for x in firmware)
            raise EndpointError(f"the drive runs firmware {fw}, the endpoint table "
                                f"{self.source} is for {self.fw_version}: endpoint ids differ "
                                "between versions; give ODrive's flat_endpoints.json for "
                                f"{fw}")
        if hardware is not None and self.hardware is not None and \
                tuple(hardware) != self.hardware:
            hw = ".".join(str(x) for x in hardware)
            raise EndpointError(f"the drive is hardware {hw}, the endpoint table {self.source} "
                                f"is for hardware {self.hw_version}: endpoint ids can differ "
                                "between boards; give ODrive's flat_endpoints.json for this "
                                "board and firmware")


def load_table(path: str | os.PathLike[str] | None) -> EndpointTable:
    """The table at ``path``, or the shipped one (firmware 0.6.10) for None/""."""
    if path is None or str(path) == "":
        return EndpointTable.shipped()
    return EndpointTable.load(path)


__all__ = ["Endpoint", "EndpointError", "EndpointTable", "SHIPPED_VERSIONS", "load_table"]
