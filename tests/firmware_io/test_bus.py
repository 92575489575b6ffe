"""firmware_io.bus: opening buses with clear errors, frame conversion, shared notifiers."""

from __future__ import annotations

import time

import can
import pytest

from firmware_io.bus import BusOpenError, ListenerAttachment, open_bus, to_can_message
from firmware_io.odrive.codec import EncoderEstimates, RemoteRequest, SetInputTorque, decode


def test_open_virtual(channel):
    a = open_bus("virtual", channel, 1_000_000)
    b = open_bus("virtual", channel)
    try:
        arb, data = SetInputTorque(3, 0.5).encode()
        a.send(to_can_message(SetInputTorque(3, 0.5)))
        msg = b.recv(1.0)
        assert msg is not None and msg.arbitration_id == arb and bytes(msg.data) == data
        assert not msg.is_extended_id
    finally:
        a.shutdown()
        b.shutdown()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("nonsense", "can0", 1_000_000), "unknown interface"),
        (("virtual", "x", 2_000_000), "bitrate must be"),
        (("virtual", "x", 0), "bitrate must be"),
        (("socketcan", "can-does-not-exist9", 1_000_000), "socketcan:can-does-not-exist9"),
    ],
)
def test_open_errors_are_one_line(args, needle):
    with pytest.raises(BusOpenError) as info:
        open_bus(*args)
    msg = str(info.value)
    assert needle in msg and "\n" not in msg and msg.startswith("cannot open CAN bus")


def test_remote_request_message():
    msg = to_can_message(RemoteRequest.for_message(2, EncoderEstimates))
    assert msg.is_remote_frame and msg.dlc == 8 and len(msg.data) == 0
    assert msg.arbitration_id == 2 << 5 | 0x09
    assert decode(msg.arbitration_id, msg.data, msg.is_remote_frame) == RemoteRequest(2, 0x09)


def test_listener_attachment_shares_and_stops(make_bus):
    bus = make_bus()
    got: list[can.Message] = []

    class L(can.Listener):
        def on_message_received(self, msg):
            got.append(msg)

    first = ListenerAttachment(bus, L())
    second = ListenerAttachment(bus, L())
    assert first.notifier is second.notifier
    make_bus().send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    deadline = time.monotonic() + 1.0
    while len(got) < 2 and time.monotonic() < deadline:
        time.sleep(0.005)
    assert len(got) == 2
    first.detach()
    assert not second.notifier.stopped
    second.detach()
    second.detach()
    assert second.notifier.stopped
