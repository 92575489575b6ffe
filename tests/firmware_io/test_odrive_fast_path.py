"""ODriveAxis's fast path for encoder estimates gives what decode() gives:
the same frame for finite payloads, the same counted error otherwise; and
frames routed by firmware_io.poller (no can.Message) land like Notifier ones."""

from __future__ import annotations

import math
import random
import struct

import can
import pytest

from firmware_io.odrive.client import ODriveAxis
from firmware_io.odrive.codec import EncoderEstimates, decode
from firmware_io.poller import BusPoller

ENC = struct.Struct("<ff")


def _payloads() -> list[bytes]:
    rng = random.Random(5)
    out = [ENC.pack(1.5, -0.25), ENC.pack(0.0, -0.0), ENC.pack(3.4e38, -3.4e38),
           ENC.pack(math.nan, 1.0), ENC.pack(1.0, math.inf), ENC.pack(-math.inf, 0.0)]
    out += [bytes(rng.randrange(256) for _ in range(8)) for _ in range(300)]
    return out


@pytest.mark.parametrize("routed", [False, True], ids=["message", "routed"])
def test_fast_path_equals_decode(make_bus, routed):
    bus = make_bus()
    axis = ODriveAxis(bus, 5, notifier=BusPoller(bus))
    try:
        arb = 5 << 5 | EncoderEstimates.CMD_ID
        malformed = 0
        for data in _payloads():
            before = axis.raw_snapshot()
            if routed:
                axis._on_frame(arb, data, False)
            else:
                axis._on_message(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
            after = axis.raw_snapshot()
            try:
                expected = decode(arb, data)
            except Exception as exc:  # noqa: BLE001 - what decode() rejects
                malformed += 1
                assert after.malformed_frames == before.malformed_frames + 1
                assert after.last_malformed == str(exc)
                assert after.encoder == before.encoder
                continue
            got = after.encoder
            assert type(got) is EncoderEstimates and got == expected
            assert after.frames_received == before.frames_received + 1
        assert malformed > 3
        # short and long payloads, and the remote request, go through decode()
        axis._on_frame(arb, b"\x00" * 7, False)
        assert axis.raw_snapshot().malformed_frames == malformed + 1
        axis._on_frame(arb, b"", True)  # an RTR for encoder estimates: not feedback
        assert axis.raw_snapshot().malformed_frames == malformed + 1
    finally:
        axis.close()


class _RawBus:
    """recv_raw_nowait() plays a script of raw frames (or exceptions)."""

    def __init__(self, script: list) -> None:
        self.script = list(script)

    def recv_raw_nowait(self):
        item = self.script.pop(0) if self.script else None
        if isinstance(item, Exception):
            raise item
        return item

    def recv(self, timeout: float | None = None):  # pragma: no cover - not used
        raise AssertionError("the raw path must not call recv()")


def test_poller_routes_raw_frames_by_node():
    got: list[can.Message] = []
    enc1 = (1 << 5 | 0x09, ENC.pack(2.0, 0.5), False, False, False)
    enc2 = (2 << 5 | 0x09, ENC.pack(7.0, 1.5), False, False, False)
    other = (9 << 5 | 0x09, ENC.pack(9.0, 9.0), False, False, False)
    error = (0x20000080, b"\x00" * 8, True, False, True)
    bus = _RawBus([enc1, enc2, other, can.CanOperationError("could not unpack received "
                                                             "message"), error, None])
    poller = BusPoller(bus, on_error=lambda exc: None)  # type: ignore[arg-type]
    a1 = ODriveAxis(bus, 1, notifier=poller)  # type: ignore[arg-type]
    a2 = ODriveAxis(bus, 2, notifier=poller)  # type: ignore[arg-type]
    poller.add_listener(got.append)  # an unrouted listener sees every frame as a Message
    assert poller.poll() == 4
    assert a1.latest_feedback()[2] == EncoderEstimates(1, 2.0, 0.5)
    assert a2.latest_feedback()[2] == EncoderEstimates(2, 7.0, 1.5)
    assert a1.raw_snapshot().frames_received == 1 and a2.raw_snapshot().frames_received == 1
    assert a1.raw_snapshot().error_frames == 1 and a2.raw_snapshot().error_frames == 1
    assert [m.arbitration_id for m in got] == [enc1[0], enc2[0], other[0], error[0]]
    assert got[3].is_error_frame and got[0].data == enc1[1]
    assert poller.errors == 1
    a1.close()
    a2.close()
    assert poller.listeners == [got.append]


@pytest.mark.parametrize(("direction", "gear_ratio"), [(1, 1.0), (-1, 1.0), (1, 9.0), (-1, 3.5)])
def test_wheel_angle_accessor_equals_the_snapshot(make_bus, direction, gear_ratio):
    """The odometry request's cheap accessor gives snapshot()'s angle to the
    bit, and NaN before the first encoder estimate."""
    bus = make_bus()
    axis = ODriveAxis(bus, 5, notifier=BusPoller(bus), direction=direction,
                      gear_ratio=gear_ratio)
    try:
        assert math.isnan(axis.wheel_angle_rad()) and math.isnan(axis.snapshot().wheel_angle_rad)
        arb = 5 << 5 | EncoderEstimates.CMD_ID
        for pos in (0.0, 1.25, -3.7, 1234.5678):
            axis._on_frame(arb, ENC.pack(pos, 0.5), False)
            assert axis.wheel_angle_rad() == axis.snapshot().wheel_angle_rad
    finally:
        axis.close()
