"""firmware_io.poller.BusPoller: frames reach their listeners only when the
owner polls, a poll is bounded, and receive errors are reported, not raised."""

from __future__ import annotations

import can
import pytest

from firmware_io.bus import to_can_message
from firmware_io.odrive.client import ODriveAxis
from firmware_io.odrive.codec import EncoderEstimates, Heartbeat
from firmware_io.poller import BusPoller


def test_axis_feedback_arrives_on_poll_only(make_bus):
    rx, tx = make_bus(), make_bus()
    poller = BusPoller(rx)
    axis = ODriveAxis(rx, 3, gear_ratio=2.0, notifier=poller)
    try:
        tx.send(to_can_message(EncoderEstimates(3, 1.5, -0.25)))
        tx.send(to_can_message(Heartbeat(3, 0, 8, 0, False)))
        tx.send(to_can_message(EncoderEstimates(4, 9.0, 9.0)))  # another node
        assert axis.latest_feedback()[2] is None  # nothing dispatched yet
        assert poller.poll() == 3
        _, hb, enc, _, hb_at, enc_at, _ = axis.latest_feedback()
        assert enc == EncoderEstimates(3, 1.5, -0.25)
        assert int(hb.axis_state) == 8 and hb_at is not None and enc_at is not None
        assert poller.poll() == 0
        assert poller.frames == 3 and poller.errors == 0
    finally:
        axis.close()
    assert poller.listeners == []


def test_poll_is_bounded_and_the_rest_waits(make_bus):
    rx, tx = make_bus(), make_bus()
    got: list[can.Message] = []
    poller = BusPoller(rx, [got.append], max_frames=4)
    for i in range(10):
        tx.send(can.Message(arbitration_id=0x20 + i, is_extended_id=False, data=b""))
    assert poller.poll() == 4
    assert poller.backlog_polls == 1
    assert poller.poll() == 4
    assert poller.poll() == 2
    assert [m.arbitration_id for m in got] == [0x20 + i for i in range(10)]
    assert poller.backlog_polls == 2


class _ScriptedBus:
    """recv() plays a script: Exception instances are raised, None ends it."""

    def __init__(self, script: list) -> None:
        self.script = list(script)

    def recv(self, timeout: float | None = None):
        item = self.script.pop(0) if self.script else None
        if isinstance(item, Exception):
            raise item
        return item


def test_one_bad_datagram_is_reported_and_the_frames_behind_it_still_come():
    good = can.Message(arbitration_id=0x29, is_extended_id=False, data=b"\x01")
    errors: list[Exception] = []
    got: list[can.Message] = []
    poller = BusPoller(_ScriptedBus([can.CanOperationError("could not unpack received message"),
                                     good, None]), [got.append], on_error=errors.append)
    assert poller.poll() == 1
    assert got == [good] and len(errors) == 1
    assert poller.errors == 1 and poller.last_error == "could not unpack received message"


def test_a_failing_bus_ends_the_poll_and_never_raises():
    class Listener(can.Listener):
        def __init__(self) -> None:
            self.errors: list[Exception] = []

        def on_message_received(self, msg: can.Message) -> None:
            raise AssertionError("no frame expected")

        def on_error(self, exc: Exception) -> None:
            self.errors.append(exc)

    listener = Listener()
    broken = [OSError(9, "Bad file descriptor")] * 50
    poller = BusPoller(_ScriptedBus(broken), [listener])
    assert poller.poll() == 0
    assert poller.errors == 2 and len(listener.errors) == 2  # without on_error: the listeners


def test_stopped_poller_dispatches_nothing(make_bus):
    rx, tx = make_bus(), make_bus()
    got: list[can.Message] = []
    poller = BusPoller(rx, [got.append])
    tx.send(can.Message(arbitration_id=1, is_extended_id=False, data=b""))
    poller.stop()
    assert poller.poll() == 0 and got == []


def test_bad_max_frames():
    with pytest.raises(ValueError, match="max_frames must be >= 1"):
        BusPoller(_ScriptedBus([]), max_frames=0)  # type: ignore[arg-type]
