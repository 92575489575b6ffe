"""WIT standard serial protocol (WitMotion WT901 / HWT905 family).

Packet: 11 bytes = ``0x55, type, 8 data bytes (four int16 little-endian),
checksum`` where checksum is the low byte of the sum of the first 10 bytes.

| type | content                        | scale                         |
|------|--------------------------------|-------------------------------|
| 0x51 | accel x, y, z, temperature     | /32768 * 16 g; temp /100 degC |
| 0x52 | angular rate x, y, z, temp     | /32768 * 2000 deg/s; /100 degC|
| 0x53 | roll, pitch, yaw, version      | /32768 * 180 deg; version u16 |
| 0x59 | quaternion q0..q3              | /32768                        |

Decoded packets are frozen dataclasses holding both the raw words and SI
values (m/s^2, rad/s, rad). :func:`decode_packet` is strict (raises
:class:`~firmware_io.errors.FrameError` subclasses). :class:`WitParser` is
the streaming reader: it never raises, resynchronises after garbage and torn
packets, and emits each packet as soon as its last byte arrives.

Resynchronisation rule: a candidate is ``0x55`` followed by a type byte in
0x50..0x5F (the range the WIT protocol uses). A candidate whose checksum
fails costs only its ``0x55`` byte; scanning restarts at the next byte, so a
valid packet directly after garbage is recovered as soon as it is complete —
unless an 11-byte window that starts in the garbage and overlaps it happens
to be a valid packet itself (checksum collision, probability <= 1/256 per
such window), which no checksum-based reader can tell apart.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import ClassVar

from firmware_io.errors import (
    FrameLengthError,
    ValueRangeError,
    WitChecksumError,
    WitSyncError,
    WitUnknownTypeError,
)

HEADER = 0x55
PACKET_LEN = 11
TYPE_ACCEL = 0x51
TYPE_GYRO = 0x52
TYPE_ANGLE = 0x53
TYPE_QUATERNION = 0x59
# Types the protocol defines (time, accel, gyro, angle, mag, port, pressure,
# lon/lat, GPS, quaternion, satellites, ...) all live in 0x50..0x5F.
TYPE_RANGE = range(0x50, 0x60)

STANDARD_GRAVITY = 9.80665
ACCEL_SCALE_G = 16.0 / 32768.0
GYRO_SCALE_DEG_S = 2000.0 / 32768.0
ANGLE_SCALE_DEG = 180.0 / 32768.0
QUAT_SCALE = 1.0 / 32768.0
TEMP_SCALE_C = 1.0 / 100.0
_DEG = math.pi / 180.0

_WORDS = struct.Struct("<hhhh")


def checksum(data: bytes | bytearray | memoryview) -> int:
    """Low byte of the sum of the first 10 bytes."""
    return sum(data[:10]) & 0xFF


def encode_words(ptype: int, words: tuple[int, int, int, int]) -> bytes:
    """Build one packet from a type and four int16 words."""
    if not 0 <= ptype <= 0xFF:
        raise ValueRangeError(f"WIT packet type {ptype!r} is not a byte")
    if len(words) != 4:
        raise FrameLengthError(f"WIT packet needs 4 data words, got {len(words)}")
    for w in words:
        if isinstance(w, bool) or not isinstance(w, int) or not -32768 <= w <= 32767:
            raise ValueRangeError(f"WIT data word {w!r} outside int16")
    body = bytes((HEADER, ptype)) + _WORDS.pack(*words)
    return body + bytes((checksum(body),))


def _quantize(value: float, scale: float, what: str) -> int:
    if not math.isfinite(value):
        raise ValueRangeError(f"WIT {what} {value!r} is not finite")
    return max(-32768, min(32767, round(value / scale)))


def _u16(word: int) -> int:
    return word & 0xFFFF


@dataclass(frozen=True)
class WitAccel:
    """0x51: acceleration [m/s^2] (raw in units of 16 g / 32768) and temperature."""

    TYPE: ClassVar[int] = TYPE_ACCEL
    raw: tuple[int, int, int, int]
    accel_m_s2: tuple[float, float, float]
    temperature_c: float

    @classmethod
    def from_raw(cls, raw: tuple[int, int, int, int]) -> WitAccel:
        k = ACCEL_SCALE_G * STANDARD_GRAVITY
        return cls(raw, (raw[0] * k, raw[1] * k, raw[2] * k), raw[3] * TEMP_SCALE_C)

    @classmethod
    def from_si(
        cls, accel_m_s2: tuple[float, float, float], temperature_c: float = 25.0
    ) -> WitAccel:
        k = ACCEL_SCALE_G * STANDARD_GRAVITY
        raw = tuple(_quantize(a, k, "acceleration") for a in accel_m_s2) + (
            _quantize(temperature_c, TEMP_SCALE_C, "temperature"),
        )
        return cls.from_raw(raw)  # type: ignore[arg-type]

    def encode(self) -> bytes:
        return encode_words(self.TYPE, self.raw)


@dataclass(frozen=True)
class WitGyro:
    """0x52: angular rate [rad/s] (raw in units of 2000 deg/s / 32768) and temperature."""

    TYPE: ClassVar[int] = TYPE_GYRO
    raw: tuple[int, int, int, int]
    rate_rad_s: tuple[float, float, float]
    temperature_c: float

    @property
    def yaw_rate_rad_s(self) -> float:
        return self.rate_rad_s[2]

    @classmethod
    def from_raw(cls, raw: tuple[int, int, int, int]) -> WitGyro:
        k = GYRO_SCALE_DEG_S * _DEG
        return cls(raw, (raw[0] * k, raw[1] * k, raw[2] * k), raw[3] * TEMP_SCALE_C)

    @classmethod
    def from_si(
        cls, rate_rad_s: tuple[float, float, float], temperature_c: float = 25.0
    ) -> WitGyro:
        k = GYRO_SCALE_DEG_S * _DEG
        raw = tuple(_quantize(w, k, "angular rate") for w in rate_rad_s) + (
            _quantize(temperature_c, TEMP_SCALE_C, "temperature"),
        )
        return cls.from_raw(raw)  # type: ignore[arg-type]

    def encode(self) -> bytes:
        return encode_words(self.TYPE, self.raw)


@dataclass(frozen=True)
class WitAngle:
    """0x53: roll, pitch, yaw [rad] in [-pi, pi); firmware version word (u16)."""

    TYPE: ClassVar[int] = TYPE_ANGLE
    raw: tuple[int, int, int, int]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    version: int

    @classmethod
    def from_raw(cls, raw: tuple[int, int, int, int]) -> WitAngle:
        k = ANGLE_SCALE_DEG * _DEG
        return cls(raw, raw[0] * k, raw[1] * k, raw[2] * k, _u16(raw[3]))

    @classmethod
    def from_si(
        cls, roll_rad: float, pitch_rad: float, yaw_rad: float, version: int = 0
    ) -> WitAngle:
        """Angles are wrapped to [-pi, pi) first (the device's range)."""
        k = ANGLE_SCALE_DEG * _DEG
        words = []
        for name, a in (("roll", roll_rad), ("pitch", pitch_rad), ("yaw", yaw_rad)):
            if not math.isfinite(a):
                raise ValueRangeError(f"WIT {name} {a!r} is not finite")
            wrapped = (a + math.pi) % (2.0 * math.pi) - math.pi
            w = round(wrapped / k)
            words.append(w - 65536 if w >= 32768 else w)  # +pi wraps to -pi
        if not 0 <= version <= 0xFFFF:
            raise ValueRangeError(f"WIT version {version!r} outside u16")
        v = version - 65536 if version >= 32768 else version
        return cls.from_raw((words[0], words[1], words[2], v))

    def encode(self) -> bytes:
        return encode_words(self.TYPE, self.raw)


@dataclass(frozen=True)
class WitQuaternion:
    """0x59: unit quaternion (q0 = w, q1, q2, q3), raw / 32768."""

    TYPE: ClassVar[int] = TYPE_QUATERNION
    raw: tuple[int, int, int, int]
    q: tuple[float, float, float, float]

    @classmethod
    def from_raw(cls, raw: tuple[int, int, int, int]) -> WitQuaternion:
        return cls(raw, tuple(w * QUAT_SCALE for w in raw))  # type: ignore[arg-type]

    @classmethod
    def from_si(cls, q: tuple[float, float, float, float]) -> WitQuaternion:
        return cls.from_raw(tuple(_quantize(x, QUAT_SCALE, "quaternion") for x in q))  # type: ignore[arg-type]

    def encode(self) -> bytes:
        return encode_words(self.TYPE, self.raw)


WitPacket = WitAccel | WitGyro | WitAngle | WitQuaternion
PACKET_TYPES: dict[int, type] = {
    TYPE_ACCEL: WitAccel,
    TYPE_GYRO: WitGyro,
    TYPE_ANGLE: WitAngle,
    TYPE_QUATERNION: WitQuaternion,
}


def decode_packet(data: bytes | bytearray | memoryview) -> WitPacket:
    """Strictly decode exactly one 11-byte packet."""
    if len(data) != PACKET_LEN:
        raise FrameLengthError(f"WIT packet is {PACKET_LEN} bytes, got {len(data)}")
    if data[0] != HEADER:
        raise WitSyncError(f"WIT packet starts with 0x{data[0]:02X}, expected 0x55")
    expected = checksum(data)
    if data[10] != expected:
        raise WitChecksumError(
            f"WIT checksum 0x{data[10]:02X} != 0x{expected:02X} (type 0x{data[1]:02X})"
        )
    cls = PACKET_TYPES.get(data[1])
    if cls is None:
        raise WitUnknownTypeError(f"WIT packet type 0x{data[1]:02X} is not decoded")
    return cls.from_raw(_WORDS.unpack_from(data, 2))


@dataclass(frozen=True)
class WitParserStats:
    packets: int  # decoded packets emitted
    bad_checksums: int  # header + valid type byte, checksum mismatch
    dropped_bytes: int  # bytes discarded while hunting for sync
    unknown_types: int  # valid packets of a type not decoded (0x50, 0x54, ...)
    bytes_fed: int


class WitParser:
    """Streaming WIT parser. ``feed(data)`` returns the packets completed by ``data``.

    Never raises on any input. Keeps at most ``PACKET_LEN - 1`` unconsumed
    bytes between calls (a torn packet), so memory is bounded regardless of
    input. Not thread-safe: one reader thread owns it.
    """

    def __init__(self) -> None:
        self._tail = b""
        self.packets = 0
        self.bad_checksums = 0
        self.dropped_bytes = 0
        self.unknown_types = 0
        self.bytes_fed = 0

    def stats(self) -> WitParserStats:
        return WitParserStats(
            self.packets, self.bad_checksums, self.dropped_bytes, self.unknown_types, self.bytes_fed
        )

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a packet (< 11)."""
        return len(self._tail)

    def reset(self) -> None:
        """Forget a partial packet (e.g. after a reconnect)."""
        self.dropped_bytes += len(self._tail)
        self._tail = b""

    def feed(self, data: bytes | bytearray | memoryview) -> list[WitPacket]:
        try:
            chunk = bytes(data)
        except (TypeError, ValueError):
            return []
        self.bytes_fed += len(chunk)
        buf = self._tail + chunk if self._tail else chunk
        out: list[WitPacket] = []
        n = len(buf)
        pos = 0
        find = buf.find
        unpack = _WORDS.unpack_from
        types = PACKET_TYPES
        while True:
            start = find(b"\x55", pos)
            if start < 0:
                self.dropped_bytes += n - pos
                pos = n
                break
            self.dropped_bytes += start - pos
            pos = start
            if n - pos < 2:
                break  # header at the very end: wait for the type byte
            ptype = buf[pos + 1]
            if ptype not in TYPE_RANGE:
                self.dropped_bytes += 1
                pos += 1
                continue
            if n - pos < PACKET_LEN:
                break  # torn packet: keep it for the next feed
            if (sum(buf[pos : pos + 10]) & 0xFF) != buf[pos + 10]:
                self.bad_checksums += 1
                self.dropped_bytes += 1
                pos += 1
                continue
            cls = types.get(ptype)
            if cls is None:
                self.unknown_types += 1
            else:
                out.append(cls.from_raw(unpack(buf, pos + 2)))
                self.packets += 1
            pos += PACKET_LEN
        self._tail = buf[pos:]
        return out


__all__ = [
    "HEADER",
    "PACKET_LEN",
    "PACKET_TYPES",
    "STANDARD_GRAVITY",
    "TYPE_ACCEL",
    "TYPE_ANGLE",
    "TYPE_GYRO",
    "TYPE_QUATERNION",
    "WitAccel",
    "WitAngle",
    "WitGyro",
    "WitPacket",
    "WitParser",
    "WitParserStats",
    "WitQuaternion",
    "checksum",
    "decode_packet",
    "encode_words",
]
