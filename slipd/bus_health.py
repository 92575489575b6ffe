"""The CAN bus's own health: error frames and the controller's state.

The drives can be silent because they are off, or because the bus itself is
in trouble: a missing terminator or a shorted pair drives the controller
through error-warning and error-passive to bus-off, where it sends nothing.
SocketCAN reports each step as an error frame (firmware_io.can_errors).
:class:`BusHealth` takes them from the bus poller (or a Notifier), keeps the
bus state and counters for ``status``, and tells the control loop, once per
event, that the bus went off: the loop faults (CAN_BUS_OFF) in the cycle
that reads it instead of waiting for the drives' heartbeats to go stale.

Recovery: with ``restart-ms`` set on the interface (systemd's
``RestartSec=``, systemd/80-slipd-can0.network) the kernel restarts the
controller and reports CAN_ERR_RESTARTED; a frame from any drive also shows
the bus carries traffic again. Either returns the state to error-active,
and ``slipctl reset`` then arms as usual.
"""

from __future__ import annotations

import threading
from typing import Any

import can

from firmware_io.can_errors import (
    BUS_OFF,
    ERROR_ACTIVE,
    CanErrorReport,
    decode_error_frame,
)


class BusHealth:
    """Error-frame listener: bus state, counters, and a bus-off latch for the loop."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.state = ERROR_ACTIVE
        self.error_frames = 0
        self.bus_off_count = 0
        self.restarts = 0
        self.last_error = ""
        self._bus_off_unread = False

    # -- listener interfaces --------------------------------------------------
    def on_error_frame(self, msg: can.Message) -> None:
        """An error frame from the bus (BusPoller.add_error_listener)."""
        self.report(decode_error_frame(msg.arbitration_id, msg.data))

    def __call__(self, msg: can.Message) -> None:
        # as a Notifier listener: it sees every frame, takes the error frames
        if msg.is_error_frame:
            self.on_error_frame(msg)
        elif self.state == BUS_OFF:
            self.traffic()

    on_message_received = __call__

    def stop(self) -> None:
        pass

    # -- state ---------------------------------------------------------------
    def report(self, r: CanErrorReport) -> None:
        with self._lock:
            self.error_frames += 1
            self.last_error = r.describe()
            if r.state == BUS_OFF and self.state != BUS_OFF:
                self.bus_off_count += 1
                self._bus_off_unread = True
            if "restarted" in r.classes:
                self.restarts += 1
            if r.state is not None:
                self.state = r.state

    def traffic(self) -> None:
        """A frame arrived: a bus that carries frames is not off."""
        if self.state == BUS_OFF:
            with self._lock:
                self.state = ERROR_ACTIVE

    def take_bus_off(self) -> bool:
        """True once per bus-off event (the loop's check, each cycle)."""
        if not self._bus_off_unread:
            return False
        with self._lock:
            unread, self._bus_off_unread = self._bus_off_unread, False
        return unread

    def as_dict(self) -> dict[str, Any]:
        with self._lock:
            return {"state": self.state, "error_frames": self.error_frames,
                    "bus_off_count": self.bus_off_count, "restarts": self.restarts,
                    "last_error": self.last_error}


__all__ = ["BusHealth"]
