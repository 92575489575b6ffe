"""Receiving CAN frames in the caller's thread: a Notifier without a thread.

python-can's :class:`can.Notifier` runs one thread per bus that blocks in
``recv()`` and wakes for every frame. In a daemon whose control loop already
wakes every millisecond that thread is pure overhead: each frame (two
encoder estimates per millisecond) is a wake-up, a GIL hand-off to and from
the loop thread, and a cold cache, which cost ~80 us of CPU per frame on the
bench machine where the Python work itself takes ~20 us. :class:`BusPoller`
instead drains whatever the bus has buffered, without blocking, when the
loop calls :meth:`BusPoller.poll` at the start of its cycle (before it reads
the drives' latest feedback), and hands each frame to its listeners as the
Notifier would. The frames then wait in the kernel's socket buffer for at
most one period, which is what the loop's "latest value at cycle start"
already allowed.

It is a drop-in for the ``notifier`` argument of :class:`ODriveAxis` and
:class:`firmware_io.bus.ListenerAttachment` (``add_listener`` /
``remove_listener`` / ``listeners``). Receive errors (a malformed datagram)
go to ``on_error`` if given, else to the listeners' ``on_error``, and the
poll goes on with the next frame;
a second error in one poll ends it. They never raise into the loop.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import can

# A poll stops after this many frames so that a backlog (after a stall) costs
# a bounded time per cycle; the rest is taken over the next cycles. At 1 kHz
# with two drives a normal cycle finds 1-3 frames.
DEFAULT_MAX_FRAMES = 64


class BusPoller:
    """Dispatches a bus's buffered frames to listeners when :meth:`poll` is
    called (from one thread, the control loop's)."""

    def __init__(self, bus: can.BusABC, listeners: list[Any] | None = None, *,
                 max_frames: int = DEFAULT_MAX_FRAMES,
                 on_error: Callable[[Exception], None] | None = None) -> None:
        if max_frames < 1:
            raise ValueError(f"max_frames must be >= 1, got {max_frames!r}")
        self.bus = bus
        self.max_frames = max_frames
        # Given: receive errors go to it (in the polling thread; it should
        # only queue), instead of to the listeners' on_error.
        self._on_error = on_error
        self._lock = threading.Lock()
        # Copied on write: poll() iterates a tuple without taking the lock.
        self._listeners: tuple[Any, ...] = tuple(listeners or ())
        self.frames = 0          # frames dispatched
        self.errors = 0          # receive errors (each ended a poll)
        self.last_error = ""
        self.backlog_polls = 0   # polls that stopped at max_frames
        self.stopped = False
        # Without software filters, recv() of our udp_multicast bus and of
        # python-can's buses returns the frame as it comes; recv_nowait (the
        # no-echo udp_multicast bus) also skips the select() per frame.
        self._recv = getattr(bus, "recv_nowait", None) or (lambda: bus.recv(0.0))

    # -- the Notifier interface ListenerAttachment uses ------------------------
    @property
    def listeners(self) -> list[Any]:
        return list(self._listeners)

    def add_listener(self, listener: Any) -> None:
        with self._lock:
            self._listeners = (*self._listeners, listener)

    def remove_listener(self, listener: Any) -> None:
        with self._lock:
            items = list(self._listeners)
            items.remove(listener)  # ValueError if absent, as can.Notifier
            self._listeners = tuple(items)

    def stop(self, timeout: float = 0.0) -> None:
        """Stop dispatching (poll() then returns 0). Has no thread to join."""
        del timeout
        self.stopped = True
        for listener in self._listeners:
            stop = getattr(listener, "stop", None)
            if stop is not None:
                stop()

    def _report(self, exc: Exception) -> None:
        self.errors += 1
        self.last_error = " ".join(str(exc).split()) or type(exc).__name__
        if self._on_error is not None:
            self._on_error(exc)
            return
        for listener in self._listeners:
            on_error = getattr(listener, "on_error", None)
            if on_error is not None:
                on_error(exc)

    # -- the loop's call -------------------------------------------------------
    def poll(self) -> int:
        """Dispatch the frames buffered now, at most ``max_frames``; returns
        how many. Never blocks and never raises for a bus error."""
        if self.stopped:
            return 0
        recv = self._recv
        n = 0
        failed = 0
        while n < self.max_frames:
            try:
                msg = recv()
            except Exception as exc:  # noqa: BLE001 - can.CanError, OSError: report, go on
                self._report(exc)
                failed += 1
                if failed > 1:  # a second one: the bus itself is in trouble
                    break
                continue  # one bad datagram: the frames behind it are good
            if msg is None:
                break
            n += 1
            for listener in self._listeners:
                listener(msg)
        else:
            self.backlog_polls += 1
        self.frames += n
        return n


__all__ = ["DEFAULT_MAX_FRAMES", "BusPoller"]
