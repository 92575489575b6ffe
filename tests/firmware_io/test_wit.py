"""WIT codec and streaming parser (deterministic cases)."""

from __future__ import annotations

import math

import pytest

from firmware_io import errors
from firmware_io.imu import wit
from firmware_io.imu.wit import WitAccel, WitAngle, WitGyro, WitParser, WitQuaternion

GOLDEN_ANGLE = bytes.fromhex("55 53 00 00 00 00 00 40 34 12 2e")  # yaw 90 deg, version 0x1234


def test_golden_angle_packet():
    p = wit.decode_packet(GOLDEN_ANGLE)
    assert isinstance(p, WitAngle)
    assert p.raw == (0, 0, 0x4000, 0x1234)
    assert p.yaw_rad == pytest.approx(math.pi / 2)
    assert p.roll_rad == 0.0 and p.version == 0x1234
    assert p.encode() == GOLDEN_ANGLE
    assert wit.checksum(GOLDEN_ANGLE) == 0x2E


def test_scales():
    a = WitAccel.from_raw((2048, -2048, 32767, 2512))
    assert a.accel_m_s2[0] == pytest.approx(9.80665)
    assert a.accel_m_s2[1] == pytest.approx(-9.80665)
    assert a.accel_m_s2[2] == pytest.approx(16 * 9.80665 * 32767 / 32768)
    assert a.temperature_c == pytest.approx(25.12)
    g = WitGyro.from_raw((16384, 0, -16384, 0))
    assert g.rate_rad_s[0] == pytest.approx(math.radians(1000.0))
    assert g.yaw_rate_rad_s == pytest.approx(-math.radians(1000.0))
    ang = WitAngle.from_raw((-32768, 16384, -16384, -1))
    assert ang.roll_rad == pytest.approx(-math.pi)
    assert ang.pitch_rad == pytest.approx(math.pi / 2)
    assert ang.version == 0xFFFF
    q = WitQuaternion.from_raw((32767, 0, -16384, 0))
    assert q.q == pytest.approx((32767 / 32768, 0.0, -0.5, 0.0))


@pytest.mark.parametrize(
    "packet",
    [
        WitAccel.from_si((0.1, -9.8, 9.80665), 31.5),
        WitGyro.from_si((0.01, -0.2, 1.5), -5.0),
        WitAngle.from_si(0.1, -0.2, 3.0, 7),
        WitQuaternion.from_si((0.5, -0.5, 0.5, -0.5)),
    ],
    ids=lambda p: type(p).__name__,
)
def test_round_trip(packet):
    data = packet.encode()
    assert len(data) == 11 and data[0] == 0x55 and data[1] == packet.TYPE
    assert wit.decode_packet(data) == packet
    assert WitParser().feed(data) == [packet]


def test_si_quantisation_and_clamping():
    g = WitGyro.from_si((0.0, 0.0, 0.5))
    assert g.yaw_rate_rad_s == pytest.approx(0.5, abs=math.radians(2000 / 32768))
    big = WitGyro.from_si((1e9, -1e9, 0.0))
    assert big.raw[:2] == (32767, -32768)
    a = WitAngle.from_si(0.0, 0.0, math.pi)  # +pi wraps to -pi
    assert a.raw[2] == -32768 and a.yaw_rad == pytest.approx(-math.pi)
    a = WitAngle.from_si(0.0, 0.0, 2 * math.pi + 0.5)
    assert a.yaw_rad == pytest.approx(0.5, abs=1e-4)
    with pytest.raises(errors.ValueRangeError):
        WitAngle.from_si(0.0, math.nan, 0.0)
    with pytest.raises(errors.ValueRangeError):
        WitGyro.from_si((0.0, math.inf, 0.0))
    with pytest.raises(errors.ValueRangeError):
        WitAngle.from_si(0.0, 0.0, 0.0, version=70000)


def test_encode_words_validation():
    with pytest.raises(errors.ValueRangeError):
        wit.encode_words(0x53, (0, 0, 40000, 0))
    with pytest.raises(errors.ValueRangeError):
        wit.encode_words(0x153, (0, 0, 0, 0))
    with pytest.raises(errors.FrameLengthError):
        wit.encode_words(0x53, (0, 0, 0))  # type: ignore[arg-type]


def test_decode_packet_strict():
    with pytest.raises(errors.FrameLengthError) as info:
        wit.decode_packet(GOLDEN_ANGLE[:10])
    assert info.value.code == 10
    with pytest.raises(errors.WitSyncError) as info:
        wit.decode_packet(b"\x54" + GOLDEN_ANGLE[1:])
    assert info.value.code == 20
    with pytest.raises(errors.WitChecksumError) as info:
        wit.decode_packet(GOLDEN_ANGLE[:10] + b"\x2f")
    assert info.value.code == 21
    unknown = wit.encode_words(0x54, (1, 2, 3, 4))  # magnetometer: valid, not decoded
    with pytest.raises(errors.WitUnknownTypeError) as info:
        wit.decode_packet(unknown)
    assert info.value.code == 22


def _stream(n: int = 30) -> tuple[bytes, list]:
    packets = []
    for i in range(n):
        packets.append(WitAccel.from_si((0.01 * i, 0.0, 9.8)))
        packets.append(WitGyro.from_si((0.0, 0.0, 0.02 * i)))
        packets.append(WitAngle.from_si(0.0, 0.0, 0.03 * i))
    return b"".join(p.encode() for p in packets), packets


def test_parser_every_split_point():
    data, packets = _stream(3)
    for cut in range(len(data) + 1):
        p = WitParser()
        out = p.feed(data[:cut]) + p.feed(data[cut:])
        assert out == packets
        assert p.stats().bad_checksums == 0 and p.stats().dropped_bytes == 0


def test_parser_byte_by_byte_emits_on_last_byte():
    data, packets = _stream(2)
    p = WitParser()
    for i, b in enumerate(data):
        out = p.feed(bytes([b]))
        if (i + 1) % 11 == 0:
            assert out == [packets[i // 11]]
        else:
            assert out == []


def test_parser_burst():
    data, packets = _stream(100)
    p = WitParser()
    assert p.feed(data) == packets
    assert p.packets == 300 and p.pending == 0 and p.bytes_fed == len(data)


def test_parser_garbage_then_packet():
    p = WitParser()
    garbage = bytes(range(0x00, 0x50))  # no 0x55
    assert p.feed(garbage + GOLDEN_ANGLE) == [wit.decode_packet(GOLDEN_ANGLE)]
    assert p.dropped_bytes == len(garbage)


def test_parser_bad_checksum_drops_only_header():
    p = WitParser()
    bad = GOLDEN_ANGLE[:10] + b"\x00"
    out = p.feed(bad + GOLDEN_ANGLE)
    assert out == [wit.decode_packet(GOLDEN_ANGLE)]
    assert p.bad_checksums == 1
    assert p.dropped_bytes == 11  # header, then 10 bytes hunting (no 0x55 inside)


def test_parser_torn_packet_then_valid():
    p = WitParser()
    torn = GOLDEN_ANGLE[:6]
    out = p.feed(torn + GOLDEN_ANGLE)  # device reset mid-packet
    assert out == [wit.decode_packet(GOLDEN_ANGLE)]
    assert p.bad_checksums == 1


def test_parser_header_with_bad_type_byte():
    p = WitParser()
    assert p.feed(b"\x55\x00\x55\x99" + GOLDEN_ANGLE) == [wit.decode_packet(GOLDEN_ANGLE)]
    assert p.dropped_bytes == 4 and p.bad_checksums == 0


def test_parser_unknown_type_counted_and_skipped():
    p = WitParser()
    mag = wit.encode_words(0x54, (1, 2, 3, 4))
    assert p.feed(mag + GOLDEN_ANGLE + wit.encode_words(0x50, (0, 0, 0, 0))) == [
        wit.decode_packet(GOLDEN_ANGLE)
    ]
    assert p.unknown_types == 2 and p.packets == 1


def test_parser_buffer_is_bounded():
    p = WitParser()
    p.feed(b"\x55\x53" * 50_000)  # all headers, no valid packet
    assert p.pending < 11
    assert p.packets == 0 and p.bad_checksums > 0
    st = p.stats()
    assert st.dropped_bytes + p.pending == st.bytes_fed


def test_parser_reset_and_bad_input():
    p = WitParser()
    p.feed(GOLDEN_ANGLE[:5])
    assert p.pending == 5
    p.reset()
    assert p.pending == 0 and p.dropped_bytes == 5
    assert p.feed(GOLDEN_ANGLE[5:]) == []
    assert p.feed(None) == []  # type: ignore[arg-type]
    assert p.feed(bytearray(GOLDEN_ANGLE)) == [wit.decode_packet(GOLDEN_ANGLE)]
