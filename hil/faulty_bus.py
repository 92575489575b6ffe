"""A bus wrapper that fails on purpose: send errors and a bus-off, injected.

The virtual bus never fails. To test how the daemon meets a failing bus,
:class:`FaultyBus` wraps the daemon's own bus object: ``fail_sends(errno)``
makes every ``send`` raise the python-can error a SocketCAN bus raises (a
``can.CanOperationError`` with that errno: ENETDOWN for a bus-off interface,
ENOBUFS for a full transmit queue) until ``heal()``. Everything else is the
wrapped bus's. The error frames a controller reports come from the other
end (``VirtualRobot.send_error_frame``), as on a real bus.
"""

from __future__ import annotations

import errno
import os
from typing import Any

import can


class FaultyBus(can.BusABC):  # type: ignore[misc]
    """Delegates to ``bus``; its sends fail while :meth:`fail_sends` holds."""

    def __init__(self, bus: can.BusABC) -> None:
        # BusABC.__init__ is not called: this is a wrapper, not a new channel.
        self._inner = bus
        self._fail_errno: int | None = None
        self.sends_failed = 0
        self.channel_info = f"faulty({getattr(bus, 'channel_info', '?')})"
        self._filters = None
        self._periodic_tasks: list[Any] = []

    def fail_sends(self, err: int = errno.ENETDOWN) -> None:
        self._fail_errno = err

    def heal(self) -> None:
        self._fail_errno = None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        err = self._fail_errno
        if err is not None:
            self.sends_failed += 1
            raise can.CanOperationError(f"Failed to transmit: {os.strerror(err)}",
                                        error_code=err)
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self._inner.recv(timeout), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self._inner.recv(timeout)

    def shutdown(self) -> None:
        self._inner.shutdown()

    def __getattr__(self, name: str) -> Any:
        # fileno(), state, protocol ... of the wrapped bus (not its batch
        # paths: data_frame_sender / recv_raw_nowait would bypass send()).
        if name in ("data_frame_sender", "recv_raw_nowait", "_tx", "_multicast"):
            raise AttributeError(name)
        return getattr(self._inner, name)


__all__ = ["FaultyBus"]
