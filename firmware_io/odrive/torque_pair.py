"""Both wheels' Set_Input_Torque in one system call.

Every control period the loop sends one Set_Input_Torque (0x0E, 8 data
bytes per ODrive's DBC: Input_Torque float32 little-endian, then zero
padding) to each of the two drives. :class:`TorquePairSender` hands both
frames to the core's ``FrameIo.send`` (one ``sendmmsg()``) when both axes
are ODrive axes on one bus that has a batch path (firmware_io.frame_batch);
the frames are byte for byte what :meth:`ODriveAxis.set_motor_torque`
sends. Anything unusual (a torque that is not a finite float32, a bus
without a batch path) goes through the axes' own methods, with their errors.
"""

from __future__ import annotations

from typing import Any

from firmware_io.frame_batch import batch_io
from firmware_io.odrive.client import _TORQUE_STRUCT, ODriveAxis
from firmware_io.odrive.codec import _F32_MAX, SetInputTorque


class TorquePairSender:
    """Wheel torques [N m] to two ODrive axes, both frames in one call."""

    __slots__ = ("left", "right", "_io", "_ids", "_scale_l", "_scale_r", "_pack")

    def __init__(self, left: ODriveAxis, right: ODriveAxis, io: Any) -> None:
        self.left, self.right = left, right
        self._io = io
        self._ids = ((left.node_id << 5) | SetInputTorque.CMD_ID,
                     (right.node_id << 5) | SetInputTorque.CMD_ID)
        # wheel -> motor side, as ODriveAxis.set_wheel_torque computes it
        self._scale_l = (left.direction, left.gear_ratio)
        self._scale_r = (right.direction, right.gear_ratio)
        self._pack = _TORQUE_STRUCT.pack

    @classmethod
    def for_axes(cls, left: Any, right: Any) -> TorquePairSender | None:
        """A sender for these two drives, or None if they are not two ODrive
        axes on one bus with a batch path (then send through each axis)."""
        if not (isinstance(left, ODriveAxis) and isinstance(right, ODriveAxis)):
            return None
        if left.bus is not right.bus or left.node_id == right.node_id:
            return None
        io = batch_io(left.bus)
        return None if io is None else cls(left, right, io)

    def send(self, left_wheel_nm: float, right_wheel_nm: float) -> None:
        """Set_Input_Torque to both axes (feeds both watchdogs). A frame the
        batch could not send goes through its axis's own send, which raises
        DriveSendError naming the axis if it cannot either."""
        dl, gl = self._scale_l
        dr, gr = self._scale_r
        tl = dl * left_wheel_nm / gl
        tr = dr * right_wheel_nm / gr
        if not (-_F32_MAX <= tl <= _F32_MAX and -_F32_MAX <= tr <= _F32_MAX):  # NaN too
            self.left.set_motor_torque(tl)  # the codec's error for the bad value
            self.right.set_motor_torque(tr)
            return
        try:
            sent = self._io.send(((self._ids[0], self._pack(tl)),
                                  (self._ids[1], self._pack(tr))))
        except OSError:
            sent = 0  # the axes' own sends report it, in their words
        if sent >= 1:
            self.left.note_torque_sent(tl)
        else:
            self.left.set_motor_torque(tl)
        if sent >= 2:
            self.right.note_torque_sent(tr)
        else:
            # Buffer full after the first frame: the axis's own send waits
            # up to its send timeout for room, and raises if there is none.
            self.right.set_motor_torque(tr)


__all__ = ["TorquePairSender"]
