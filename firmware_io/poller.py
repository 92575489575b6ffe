"""Receiving CAN frames in the caller's thread: a Notifier without a thread.

python-can's :class:`can.Notifier` runs one thread per bus that blocks in
``recv()`` and wakes for every frame. In a daemon whose control loop already
wakes every millisecond that thread is overhead: each frame (an encoder
estimate from each drive every 2 ms) is a wake-up, a GIL hand-off to and from
the loop thread, and a cold cache, which cost ~80 us of CPU per frame on the
bench machine, where the same frame costs the loop ~35 us to drain. :class:`BusPoller`
instead drains whatever the bus has buffered, without blocking, when the
loop calls :meth:`BusPoller.poll` at the start of its cycle (before it reads
the drives' latest feedback), and hands each frame to its listeners as the
Notifier would. The frames then wait in the kernel's socket buffer for at
most one period, which is what the loop's "latest value at cycle start"
already allowed.

It is a drop-in for the ``notifier`` argument of :class:`ODriveAxis` and
:class:`firmware_io.bus.ListenerAttachment` (``add_listener`` /
``remove_listener`` / ``listeners``). A listener with ``frame_route()``
(the ODrive axis) names its CAN Simple node and a handler, and on a bus with
``recv_raw_nowait()`` (firmware_io.bus's udp_multicast) its node's classic
frames reach that handler as ``(id, data, remote)`` without a can.Message.
With a drive link attached (:meth:`BusPoller.attach_link`) a poll hands every
frame to the link and dispatches only error frames (the bus's health is
judged in the period): what else the link does not keep waits in its queue
for :meth:`BusPoller.dispatch_queued`, the supervisor's call.

Receive errors (a malformed datagram) go to ``on_error`` if given, else to
the listeners' ``on_error``, and the poll goes on with the next frame; a
second error in one poll ends it. They never raise into the loop.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import can

from firmware_io.frame_batch import batch_io

# handler(arbitration_id, data, is_remote) of a routed listener
FrameHandler = Callable[[int, bytes, bool], None]

# A poll stops after this many frames so that a backlog (after a stall) costs
# a bounded time per cycle; the rest is taken over the next cycles. At 1 kHz
# with two drives a normal cycle finds 1-3 frames.
DEFAULT_MAX_FRAMES = 64


class BusPoller:
    """Dispatches a bus's buffered frames to listeners when :meth:`poll` is
    called (from one thread, the control loop's)."""

    def __init__(self, bus: can.BusABC, listeners: list[Any] | None = None, *,
                 max_frames: int = DEFAULT_MAX_FRAMES,
                 on_error: Callable[[Exception], None] | None = None,
                 use_batch: bool = True) -> None:
        if max_frames < 1:
            raise ValueError(f"max_frames must be >= 1, got {max_frames!r}")
        self.bus = bus
        self.max_frames = max_frames
        # Given: receive errors go to it (in the polling thread; it should
        # only queue), instead of to the listeners' on_error.
        self._on_error = on_error
        self._lock = threading.Lock()
        # Copied on write: poll() iterates tuples without taking the lock.
        self._listeners: tuple[Any, ...] = ()
        # node id -> handlers of listeners with frame_route() (see _rebuild)
        self._routes: dict[int, tuple[FrameHandler, ...]] = {}
        self._unrouted: tuple[Any, ...] = ()
        # Called with each error frame only (slipd.bus_health), not with data frames.
        self._error_listeners: tuple[Callable[[can.Message], None], ...] = ()
        self.frames = 0          # frames dispatched
        self.errors = 0          # receive errors (bad datagrams, bus failures)
        self.last_error = ""
        self.backlog_polls = 0   # polls that stopped at max_frames
        self.stopped = False
        self._recv: Callable[[], can.Message | None] = lambda: bus.recv(0.0)
        # (arbitration_id, data, extended, remote, error) without a can.Message
        # (the no-echo udp_multicast bus): frames go straight to their route.
        self._recv_raw = getattr(bus, "recv_raw_nowait", None)
        # The core's batch receive on the bus's descriptor (firmware_io.frame_batch):
        # one recvmmsg() per poll instead of a recv per frame. None: python-can.
        self._batch = batch_io(bus) if use_batch else None
        self._batch_bad = 0
        # slipd_core's drive link (firmware_io.odrive.link): the cyclic drive
        # frames it keeps are taken before any listener sees them; None: none.
        self._link: Any | None = None
        self._clock: Callable[[], float] | None = None
        self._on_queued: Callable[[], None] | None = None
        self.dispatched = 0      # queued frames handed to the listeners
        for listener in listeners or ():
            self.add_listener(listener)

    @property
    def batched(self) -> bool:
        """Frames come through the core's batch receive (firmware_io.frame_batch)."""
        return self._batch is not None

    def attach_link(self, link: Any, clock: Callable[[], float],
                    on_queued: Callable[[], None] | None = None) -> None:
        """Hand every received frame to ``link`` (slipd_core.OdriveLink or
        Cia402Link), stamped with ``clock``: the cyclic frames of its drives
        stay in C++ (on a batch bus with no Python per frame); error frames
        reach the listeners in the same poll; the rest wait in the link's
        bounded queue (overflow counted) for :meth:`dispatch_queued`, which
        the supervisor calls in its own thread, so that poll() touches
        cyclic frames and error frames only. ``on_queued`` is
        called (in the polling thread; it must only signal) after a poll
        that left frames queued."""
        self._link, self._clock, self._on_queued = link, clock, on_queued

    def detach_link(self) -> None:
        """Frames reach the listeners in poll() again; what the link still
        holds is handed to them first."""
        self.dispatch_queued()
        self._link = None

    def dispatch_queued(self, max_frames: int = 256) -> int:
        """Hand the frames the link queued (SDO answers, health answers,
        error frames, other nodes') to the listeners, oldest first, at most
        ``max_frames``; returns how many (0 without a link). Called by one
        thread, the supervisor's (lockstep: the rig's step)."""
        link = self._link
        if link is None or self.stopped or not link.queued:
            return 0
        items = link.take_frames(max_frames)
        routes, unrouted = self._routes, self._unrouted
        for item in items:
            self._dispatch_raw(item[:5], routes, unrouted)
        self.dispatched += len(items)
        return len(items)

    @property
    def queue_dropped(self) -> int:
        """Frames the link's queue had no room for (the supervisor was late)."""
        return 0 if self._link is None else int(self._link.queue_dropped)

    # -- the Notifier interface ListenerAttachment uses ------------------------
    @property
    def listeners(self) -> list[Any]:
        return list(self._listeners)

    def add_listener(self, listener: Any) -> None:
        with self._lock:
            self._rebuild((*self._listeners, listener))

    def add_error_listener(self, fn: Callable[[can.Message], None]) -> None:
        """Also hand every error frame to ``fn`` (in the polling thread; it
        must not block or raise)."""
        with self._lock:
            self._error_listeners = (*self._error_listeners, fn)

    def remove_listener(self, listener: Any) -> None:
        with self._lock:
            items = list(self._listeners)
            items.remove(listener)  # ValueError if absent, as can.Notifier
            self._rebuild(tuple(items))

    def _rebuild(self, listeners: tuple[Any, ...]) -> None:
        # A listener with frame_route() -> (node_id, handler) takes the classic
        # 11-bit frames of CAN Simple node node_id (id >> 5) as handler(id, data,
        # remote); it gets error and extended frames as a can.Message.
        routes: dict[int, list[FrameHandler]] = {}
        unrouted = []
        for listener in listeners:
            route = getattr(listener, "frame_route", None)
            if route is None:
                unrouted.append(listener)
            else:
                node, handler = route()
                routes.setdefault(node, []).append(handler)
        self._routes = {node: tuple(h) for node, h in routes.items()}
        self._unrouted = tuple(unrouted)
        self._listeners = listeners

    def stop(self, timeout: float = 0.0) -> None:
        """Stop dispatching (poll() then returns 0). Has no thread to join."""
        del timeout
        self.stopped = True
        self._batch = None  # closes its duplicated descriptors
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
        if self._batch is not None:
            return self._poll_batch(self._batch)
        raw = self._recv_raw is not None
        recv = self._recv_raw if raw else self._recv
        assert recv is not None
        routes, unrouted = self._routes, self._unrouted
        link = self._link
        now = self._clock() if link is not None and self._clock is not None else 0.0
        n = 0
        failed = 0
        while n < self.max_frames:
            try:
                item = recv()
            except Exception as exc:  # noqa: BLE001 - can.CanError, OSError: report, go on
                self._report(exc)
                failed += 1
                if failed > 1:  # a second one: the bus itself is in trouble
                    break
                continue  # one bad datagram: the frames behind it are good
            if item is None:
                break
            n += 1
            if link is not None:
                f = (item.arbitration_id, bytes(item.data), item.is_extended_id,
                     item.is_remote_frame, item.is_error_frame) if not raw else item
                link.feed(*f, now)  # kept, or queued for dispatch_queued
                continue
            if not raw:  # a can.Message: every listener takes it as from a Notifier
                for listener in self._listeners:
                    listener(item)
                if item.is_error_frame:
                    for fn in self._error_listeners:
                        fn(item)
                continue
            self._dispatch_raw(item, routes, unrouted)
        else:
            self.backlog_polls += 1
        self.frames += n
        if link is not None:
            self._after_link_poll(link, routes, unrouted)
        return n

    def _after_link_poll(self, link: Any, routes: dict[int, tuple[FrameHandler, ...]],
                         unrouted: tuple[Any, ...]) -> None:
        # Error frames now (the bus's health is a judgement of this period),
        # and a signal to the supervisor's drain if frames wait for it.
        if link.error_queued:
            for item in link.take_error_frames():
                self._dispatch_raw(item[:5], routes, unrouted)
        if self._on_queued is not None and link.queued:
            self._on_queued()

    def _dispatch_raw(self, item: tuple[int, bytes, bool, bool, bool],
                      routes: dict[int, tuple[FrameHandler, ...]],
                      unrouted: tuple[Any, ...]) -> None:
        # One (id, data, extended, remote, error) frame, from recv_raw_nowait
        # or the core's batch: a classic frame to its node's route (and to
        # the unrouted listeners as a can.Message); an error or extended
        # frame to every listener as a can.Message, error frames also to the
        # error listeners.
        arb, data, extended, remote, error = item
        if error or extended:
            msg = _message(item)
            for listener in self._listeners:
                listener(msg)
            if error:
                for fn in self._error_listeners:
                    fn(msg)
            return
        handlers = routes.get(arb >> 5)
        if handlers is not None:
            for handler in handlers:
                handler(arb, data, remote)
        if unrouted:
            msg = _message(item)
            for listener in unrouted:
                listener(msg)

    def _poll_batch(self, batch: Any) -> int:
        # As poll()'s raw path, with the frames taken by the core in batches;
        # with a drive link, drained into it (cyclic frames kept in C++, the
        # rest queued there for dispatch_queued).
        routes, unrouted = self._routes, self._unrouted
        link = self._link
        now = self._clock() if link is not None and self._clock is not None else 0.0
        n = 0
        while n < self.max_frames:
            want = min(self.max_frames - n, 64)
            try:
                if link is not None:
                    got = link.drain(batch, now, want)
                    items = ()
                else:
                    items = batch.drain(want)
                    got = len(items)
            except OSError as exc:  # the socket itself failed: report, end this poll
                self._report(can.CanOperationError(f"Failed to receive from socket: {exc}"))
                break
            bad = batch.bad_datagrams
            if bad != self._batch_bad:
                # As python-can would raise for each: one report per poll.
                self._batch_bad = bad
                self._report(can.CanOperationError(
                    f"could not unpack received message: {batch.last_error}"))
            for item in items:
                self._dispatch_raw(item[:5], routes, unrouted)
            n += got
            if got < want:
                break
        else:
            self.backlog_polls += 1
        self.frames += n
        if link is not None:
            self._after_link_poll(link, routes, unrouted)
        return n


def _message(frame: tuple[int, bytes, bool, bool, bool]) -> can.Message:
    arb, data, extended, remote, error = frame
    return can.Message(arbitration_id=arb, data=data, is_extended_id=extended,
                       is_remote_frame=remote, is_error_frame=error,
                       dlc=len(data) if not remote else 0, check=False)


__all__ = ["DEFAULT_MAX_FRAMES", "BusPoller", "FrameHandler"]
