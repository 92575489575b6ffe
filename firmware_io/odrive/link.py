"""Two ODrive axes behind the core's hardware boundary (``slipd_core.OdriveLink``).

The cyclic frames both drives send (heartbeat, encoder estimates, and the
Get_Error / Get_Torques answers) are decoded and kept in C++; the control
loop reads both wheels' feedback in SI units (rim position [m], rim speed
[m/s], heartbeat state and error, receive times and ages [s]) with one call,
and commands both wheels' torques [N m at the wheel] with one call. The
wheel-to-motor conversion (direction, gear ratio, wheel radius) is the
link's, nowhere else.

Frames reach the link one of two ways: on a bus with a descriptor
(firmware_io.frame_batch: SocketCAN, the udp_multicast HIL bus)
:class:`firmware_io.poller.BusPoller` drains it with one ``recvmmsg()`` into
the link, with no Python per frame; on python-can's other buses (``virtual``
in lockstep) the poller hands each received frame to :meth:`OdriveLink.consume`.
Every frame the link does not keep (SDO answers, version, health answers,
other nodes' frames) is queued in C++ and handed to the axes' Python
handlers by the poller.

:class:`ODriveAxis` objects attached to a link read their cyclic feedback
from it (``latest()``, ``snapshot()``), so there is one store per frame.
"""

from __future__ import annotations

from typing import Any

import can

from firmware_io.frame_batch import batch_io
from firmware_io.odrive.client import ODriveAxis


def _core() -> Any | None:
    # The compiled core (slipd_core), imported when a link is built; None
    # without it.
    try:
        import slipd_core as core
    except ImportError:
        return None
    return core


def feedback_columns() -> dict[str, int]:
    """Column offsets of ``OdriveLink.read``'s rows by name (empty without the core)."""
    core = _core()
    return {} if core is None else {n: i for i, n in enumerate(core.FEEDBACK_COLUMNS)}


class DriveSendFailed(RuntimeError):
    """A torque frame could not go out (one-line message)."""


class OdriveWheelLink:
    """The link of a left and a right :class:`ODriveAxis` on one bus, with
    the bus's batch I/O where it has one."""

    def __init__(self, left: ODriveAxis, right: ODriveAxis) -> None:
        core = _core()
        if core is None:
            raise RuntimeError("slipd's compiled core is not installed: no drive link")
        if left.bus is not right.bus:
            raise ValueError("both wheels' ODrive axes must be on one bus")
        self.left, self.right = left, right
        self.bus = left.bus
        self.core = core.OdriveLink(left.node_id, right.node_id,
                               (left.direction, left.gear_ratio, left.wheel_radius_m),
                               (right.direction, right.gear_ratio, right.wheel_radius_m))
        # The bus's batch path (None: python-can sends frame by frame).
        self.io: Any | None = batch_io(self.bus)
        left.attach_link(self.core, 0)
        right.attach_link(self.core, 1)

    def close(self) -> None:
        """Detach the axes (they keep the last feedback) and drop the
        duplicated descriptors before the bus closes."""
        self.left.detach_link()
        self.right.detach_link()
        self.io = None

    def write(self, left_wheel_nm: float, right_wheel_nm: float) -> None:
        """Set_Input_Torque to both axes, the conversion the link's (feeds
        both watchdogs). A torque no frame can carry raises ValueError;
        a frame that cannot go out raises DriveSendError naming its axis."""
        core, io = self.core, self.io
        sent = 0
        if io is not None:
            try:
                sent = core.write(io, left_wheel_nm, right_wheel_nm)
            except OSError:
                sent = 0  # the axes' own sends say why, in their words
        if sent >= 2:
            self.left.note_link_torque()
            self.right.note_link_torque()
            return
        frames = core.torque_frames(left_wheel_nm, right_wheel_nm)
        axes = (self.left, self.right)
        for k in range(2):
            if k < sent:
                axes[k].note_link_torque()
            else:
                # No batch path, or the socket buffer was full after the
                # first frame: the axis's own send waits up to its send
                # timeout for room, and raises if there is none.
                axes[k].send_torque_frame(frames[k][1])


def link_for(left: Any, right: Any) -> OdriveWheelLink | None:
    """The link of two ODrive axes on one bus (None for other drives, two
    buses, one node twice, or no core)."""
    if _core() is None:
        return None
    if not (isinstance(left, ODriveAxis) and isinstance(right, ODriveAxis)):
        return None
    if left.bus is not right.bus or left.node_id == right.node_id:
        return None
    return OdriveWheelLink(left, right)


def message_of(frame: tuple[int, bytes, bool, bool, bool, float]) -> can.Message:
    arb, data, extended, remote, error, _at = frame
    return can.Message(arbitration_id=arb, data=data, is_extended_id=extended,
                       is_remote_frame=remote, is_error_frame=error,
                       dlc=len(data) if not remote else 0, check=False)


__all__ = ["OdriveWheelLink", "feedback_columns", "link_for", "message_of"]
