"""The supervisor's side of the drive link's queue: the frames the control
loop does not keep (SDO answers, health answers, error frames, other nodes')
handed to their Python listeners off the loop's thread.

The loop's poll leaves them in the link's bounded queue (overflow counted,
never waited on) and signals; this thread wakes on the signal, or every
``idle_s`` at the latest, and dispatches what is queued
(:meth:`firmware_io.poller.BusPoller.dispatch_queued`). In lockstep there is
no thread: the rig calls :meth:`FrameDrain.drain` once per period, after the
loop's step.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

log = logging.getLogger("slipd.frames")


class FrameDrain:
    """Dispatches a poller's queued frames in a thread of its own (or when
    :meth:`drain` is called)."""

    def __init__(self, poller: Any, *, idle_s: float = 0.05) -> None:
        self.poller = poller
        self.idle_s = float(idle_s)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def signal(self) -> None:
        """Frames are queued (called by the polling thread: only sets an event)."""
        self._wake.set()

    def drain(self) -> int:
        """Dispatch everything queued now; returns the frames handed on."""
        n = 0
        while (got := self.poller.dispatch_queued()) > 0:
            n += got
        return n

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="slipd-frames", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.idle_s)
            self._wake.clear()
            try:
                self.drain()
            except Exception:  # noqa: BLE001 - a listener's bug must not end the drain
                log.exception("dispatching a received frame failed")


__all__ = ["FrameDrain"]
