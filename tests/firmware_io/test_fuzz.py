"""Hypothesis fuzzing of the CAN Simple decoder and the WIT stream parser."""

from __future__ import annotations

import struct

import odrive_frames
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from firmware_io.errors import FrameError
from firmware_io.imu import wit
from firmware_io.imu.wit import PACKET_LEN, TYPE_RANGE, WitParser
from firmware_io.odrive import codec

FUZZ = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# ---------------------------------------------------------------- CAN decoder

def valid_frames():
    return odrive_frames.frames()


def _decode_checked(arb_id, data, is_remote=False, is_extended_id=False):
    """Decode; only FrameError may escape; a success must re-encode consistently."""
    try:
        msg = codec.decode(arb_id, data, is_remote, is_extended_id=is_extended_id)
    except FrameError as exc:
        assert isinstance(exc.code, int) and exc.code >= 10
        assert "\n" not in str(exc)
        return None
    enc_id, enc_data = msg.encode()
    assert enc_id == arb_id
    assert codec.decode(enc_id, enc_data, is_remote) == msg  # idempotent
    if not isinstance(msg, (codec.RemoteRequest, codec.Heartbeat, codec.ClearErrors)):
        # every bit of the layout is meaningful: exact round trip (padding and
        # the shorter forms older hosts send are encoded zero-padded)
        used = codec.USED_LENGTHS[type(msg)]
        assert enc_data[:used] == (bytes(data) + bytes(8))[:used]
        assert enc_data[used:] == bytes(len(enc_data) - used)
    return msg


@FUZZ
@given(
    arb_id=st.one_of(st.integers(0, 0x7FF), st.integers(-(2**31), 2**31)),
    data=st.binary(max_size=12),
    is_remote=st.booleans(),
    is_extended=st.booleans(),
)
def test_can_decoder_random_frames(arb_id, data, is_remote, is_extended):
    _decode_checked(arb_id, data, is_remote, is_extended)


@FUZZ
@given(frame=valid_frames(), data=st.data())
def test_can_decoder_round_trip_and_mutations(frame, data):
    arb_id, payload = frame.encode()
    assert codec.decode(arb_id, payload) == frame
    if payload:
        bit = data.draw(st.integers(0, 8 * len(payload) - 1))
        flipped = bytearray(payload)
        flipped[bit // 8] ^= 1 << (bit % 8)
        _decode_checked(arb_id, bytes(flipped))
        cut = data.draw(st.integers(0, len(payload) - 1))
        _decode_checked(arb_id, payload[:cut])
    id_bit = data.draw(st.integers(0, 10))
    _decode_checked(arb_id ^ (1 << id_bit), payload)
    _decode_checked(arb_id, payload + data.draw(st.binary(min_size=1, max_size=4)))


@FUZZ
@given(words=st.lists(st.integers(0, 2**32 - 1), min_size=2, max_size=2))
def test_can_decoder_nan_payloads(words):
    # every u32 bit pattern in float slots: NaN/inf patterns must be refused, others kept
    data = struct.pack("<II", *words)
    msg = _decode_checked(0x029, data)
    if msg is None:
        floats = struct.unpack("<ff", data)
        assert any(f != f or f in (float("inf"), float("-inf")) for f in floats)


# ---------------------------------------------------------------- WIT parser


def reference_parse(buf: bytes):
    """Direct transcription of the documented resync rule (slow, obviously right)."""
    out, i, bad, dropped, unknown = [], 0, 0, 0, 0
    while i < len(buf):
        if buf[i] != 0x55:
            dropped += 1
            i += 1
            continue
        if i + 1 >= len(buf):
            break
        if buf[i + 1] not in TYPE_RANGE:
            dropped += 1
            i += 1
            continue
        if i + PACKET_LEN > len(buf):
            break
        window = buf[i : i + PACKET_LEN]
        if wit.checksum(window) != window[10]:
            bad += 1
            dropped += 1
            i += 1
            continue
        if window[1] in wit.PACKET_TYPES:
            out.append(wit.decode_packet(window))
        else:
            unknown += 1
        i += PACKET_LEN
    return out, bad, dropped, unknown, len(buf) - i


def _feed_chunked(parser: WitParser, data: bytes, cuts: list[int]):
    out = []
    prev = 0
    for c in sorted(set(min(c, len(data)) for c in cuts)) + [len(data)]:
        out += parser.feed(data[prev:c])
        prev = c
    return out


words16 = st.tuples(*[st.integers(-32768, 32767)] * 4)
packet_bytes = st.builds(
    wit.encode_words, st.sampled_from([0x50, 0x51, 0x52, 0x53, 0x54, 0x59]), words16
)
# Streams mixing valid packets, garbage, torn packets and 0x55-rich noise.
chunks = st.one_of(
    packet_bytes,
    st.binary(max_size=24),
    packet_bytes.flatmap(lambda p: st.integers(1, 10).map(lambda k: p[:k])),
    st.lists(st.sampled_from([0x55, 0x51, 0x52, 0x53, 0x00, 0xFF]), max_size=16).map(bytes),
)


@FUZZ
@given(parts=st.lists(chunks, max_size=20), cuts=st.lists(st.integers(0, 400), max_size=12))
def test_wit_parser_matches_reference_under_any_chunking(parts, cuts):
    data = b"".join(parts)
    p = WitParser()
    out = _feed_chunked(p, data, cuts)
    ref_out, bad, dropped, unknown, pending = reference_parse(data)
    assert out == ref_out
    s = p.stats()
    assert (s.bad_checksums, s.dropped_bytes, s.unknown_types, p.pending) == (
        bad,
        dropped,
        unknown,
        pending,
    )
    assert s.packets == len(out) and s.bytes_fed == len(data)
    assert p.pending < PACKET_LEN
    assert s.dropped_bytes + PACKET_LEN * (s.packets + s.unknown_types) + p.pending == len(data)


@FUZZ
@given(data=st.binary(max_size=600), cuts=st.lists(st.integers(0, 600), max_size=20))
def test_wit_parser_never_raises_on_random_bytes(data, cuts):
    p = WitParser()
    _feed_chunked(p, data, cuts)
    assert p.pending < PACKET_LEN


def _false_sync_overlapping(garbage: bytes, packet: bytes) -> bool:
    """Is there a checksum-valid window starting in ``garbage`` that overlaps ``packet``?"""
    buf = garbage + packet
    for i in range(max(0, len(garbage) - PACKET_LEN + 1), len(garbage)):
        w = buf[i : i + PACKET_LEN]
        if len(w) == PACKET_LEN and w[0] == 0x55 and w[1] in TYPE_RANGE:
            if wit.checksum(w) == w[10]:
                return True
    return False


@FUZZ
@given(
    garbage=st.one_of(
        st.binary(max_size=64),
        st.lists(st.sampled_from([0x55, 0x53, 0x52, 0x00]), max_size=40).map(bytes),
    ),
    ptype=st.sampled_from([0x51, 0x52, 0x53, 0x59]),
    words=words16,
)
def test_wit_valid_packet_after_garbage_recovered_within_one_packet(garbage, ptype, words):
    packet = wit.encode_words(ptype, words)
    assume(not _false_sync_overlapping(garbage, packet))
    expected = wit.decode_packet(packet)
    p = WitParser()
    p.feed(garbage)
    # byte by byte: nothing is emitted for the packet until its last byte,
    # and the last byte emits it (latency <= one packet length after garbage)
    for b in packet[:-1]:
        assert expected not in p.feed(bytes([b]))
    assert p.feed(packet[-1:])[-1] == expected


@FUZZ
@given(
    n=st.integers(2, 12),
    words=st.lists(words16, min_size=12, max_size=12),
    which=st.integers(0, 11),
    bit=st.integers(0, 87),
)
def test_wit_bit_flip_in_stream(n, words, which, bit):
    packets = [wit.encode_words(0x53, w) for w in words[:n]]
    which %= n
    corrupted = bytearray(packets[which])
    corrupted[bit // 8] ^= 1 << (bit % 8)
    stream = b"".join(packets[:which]) + bytes(corrupted) + b"".join(packets[which + 1 :])
    p = WitParser()
    out = p.feed(stream)
    assert out == reference_parse(stream)[0]
    # everything before the flip is intact
    assert out[:which] == [wit.decode_packet(x) for x in packets[:which]]
    if bytes(corrupted) != packets[which]:
        tail_ok = not _false_sync_overlapping(
            b"".join(packets[:which]) + bytes(corrupted),
            packets[which + 1] if which + 1 < n else b"",
        )
        if which + 1 < n and tail_ok:
            assert wit.decode_packet(packets[-1]) == out[-1]
