"""The core's WIT stream parser (slipd_core.WitStream) against the Python
parser (firmware_io.imu.wit.WitParser; and the client's fallback on it,
for firmware_io without the core) and the protocol text of the BRIEF:
same packets, same counters, same held-back bytes, for streams of good
packets, torn packets, garbage and bad checksums cut at random points."""

from __future__ import annotations

import math
import random

import numpy as np

from firmware_io.imu.client import _PythonStream
from firmware_io.imu.wit import (
    PACKET_TYPES,
    WitAngle,
    WitGyro,
    WitParser,
    checksum,
    encode_words,
)
from slipd_core import WitStream

KINDS = {0x51: 0, 0x52: 1, 0x53: 2, 0x59: 3}


def _stream(rng: random.Random, n: int) -> bytes:
    out = bytearray()
    for _ in range(n):
        r = rng.random()
        words = tuple(rng.randrange(-32768, 32768) for _ in range(4))
        if r < 0.6:  # a packet of a decoded type
            out += encode_words(rng.choice(list(PACKET_TYPES)), words)
        elif r < 0.7:  # a valid packet of a type not decoded (0x50, 0x54, ...)
            out += encode_words(rng.choice([0x50, 0x54, 0x55, 0x5F]), words)
        elif r < 0.8:  # bad checksum
            p = bytearray(encode_words(rng.choice(list(PACKET_TYPES)), words))
            p[10] ^= rng.randrange(1, 256)
            out += p
        elif r < 0.9:  # garbage, often with headers in it
            out += bytes(rng.choice([0x55, 0x53, rng.randrange(256)])
                         for _ in range(rng.randrange(1, 15)))
        else:  # a torn packet: its first bytes only
            out += encode_words(0x53, words)[:rng.randrange(1, 11)]
    return bytes(out)


def test_stream_agrees_with_python_parser() -> None:
    rng = random.Random(23)
    for trial in range(40):
        data = _stream(rng, 200)
        py, core, fallback = WitParser(), WitStream(), _PythonStream()
        latest: dict[int, tuple[tuple[int, ...], float]] = {}
        pos, t = 0, 0.0
        while pos < len(data):
            cut = rng.randrange(0, 40)
            chunk = data[pos:pos + cut]
            pos += cut
            t += 1e-3
            packets = py.feed(chunk)
            for p in packets:
                latest[KINDS[p.TYPE]] = (p.raw, t)
            assert core.feed(chunk, t) == len(packets) == fallback.feed(chunk, t)
            assert np.array_equal(core.latest_yaw(t), fallback.latest_yaw(t), equal_nan=True)
            assert (core.packets, core.bad_checksums, core.dropped_bytes, core.unknown_types,
                    core.bytes_fed) == (py.packets, py.bad_checksums, py.dropped_bytes,
                                        py.unknown_types, py.bytes_fed), trial
            assert core.pending == py.pending
            for k in range(4):
                got = latest.get(k)
                assert core.words(k) == (None if got is None else got[0])
                assert core.received_at(k) == (None if got is None else got[1])
                assert fallback.words(k) == core.words(k)
                assert fallback.received_at(k) == core.received_at(k)
        assert py.bad_checksums > 0 and py.unknown_types > 0 and py.packets > 50
        py.reset()
        core.reset()
        assert core.dropped_bytes == py.dropped_bytes and core.pending == 0
        assert fallback.packets == core.packets and fallback.bytes_fed == core.bytes_fed


def test_yaw_and_rate_in_si_as_the_python_packets() -> None:
    core = WitStream()
    assert core.latest_yaw(0.0)[2] == math.inf
    angle = WitAngle.from_si(0.1, -0.2, 2.5)
    core.feed(angle.encode(), 1.0)
    yaw, rate, age = core.latest_yaw(1.5)
    assert math.isnan(yaw) and math.isnan(rate) and age == math.inf  # no gyro yet
    gyro = WitGyro.from_si((0.0, 0.1, -1.25))
    core.feed(gyro.encode(), 1.2)
    assert core.latest_yaw(1.5) == (angle.yaw_rad, gyro.rate_rad_s[2], 0.5)


def test_brief_packet_layout() -> None:
    # BRIEF: 0x55, type, four little-endian int16, checksum = low byte of the
    # sum of the first 10 bytes; yaw = word 2 of 0x53 * 180 / 32768 deg.
    body = bytes([0x55, 0x53, 0, 0, 0, 0, 0x00, 0x40, 0x01, 0x00])
    pkt = body + bytes([sum(body) & 0xFF])
    assert pkt[10] == checksum(pkt)
    core = WitStream()
    assert core.feed(pkt, 0.0) == 1
    assert core.words(2) == (0, 0, 0x4000, 1)
    core.feed(encode_words(0x52, (0, 0, 0, 0)), 0.0)
    assert core.latest_yaw(0.0)[0] == 0x4000 * 180.0 / 32768.0 * math.pi / 180.0
    bad = bytearray(pkt)
    bad[10] ^= 1
    assert core.feed(bytes(bad), 0.0) == 0 and core.bad_checksums == 1
