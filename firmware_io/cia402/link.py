"""Two CiA 402 axes behind the core's hardware boundary (``slipd._core.Cia402Link``).

The cyclic frames the nodes send (the TPDOs, decoded with the mapping the
axes configured through canopen and hand over here, the heartbeats, the
EMCYs) are decoded and kept in C++; the control loop reads both wheels'
feedback in SI units (rim position [m], rim speed [m/s], statusword, receive
times and ages [s]) with one call, and commands both wheels' torques [N m at
the wheel] with one call, which encodes each axis's RPDO (its controlword
and the target torque in per mille of the rated torque 0x6076). The SYNC
that makes the drives act on them is the network's, after the RPDOs, once
per period (:meth:`firmware_io.cia402.network.Cia402Network.end_cycle`).

The controlword is the axis's 402 state machine
(:class:`~firmware_io.cia402.client.Cia402Axis`), which reads its statusword
from the link. Frames the link does not keep (SDO answers, NMT, other nodes)
are queued in C++ for the network's Python listener.
"""

from __future__ import annotations

from typing import Any

from canopen.objectdictionary import SIGNED_TYPES

from firmware_io.cia402.client import Cia402Axis
from firmware_io.frame_batch import batch_io
from firmware_io.odrive.link import DriveSendFailed

# (index, subindex, bit length, signed) of one mapped object, as the core takes it
Entry = tuple[int, int, int, bool]


def _core() -> Any | None:
    try:
        from slipd import _core as core
    except ImportError:
        return None
    return core


def pdo_entries(pdo_map: Any) -> list[Entry]:
    """A canopen PDO map's objects in order, as the core's link takes them."""
    return [(int(v.index), int(v.subindex), int(v.length), v.od.data_type in SIGNED_TYPES)
            for v in pdo_map.map]


def od_entries(od: Any, indices: list[int]) -> list[Entry]:
    """Objects of an object dictionary, each at its full length (the mapping
    slipd writes before it has been read back)."""
    out = []
    for index in indices:
        var = od[index]
        out.append((int(index), 0, len(var), var.data_type in SIGNED_TYPES))
    return out


class Cia402WheelLink:
    """The link of a left and a right :class:`Cia402Axis` on one network,
    with the bus's batch I/O where it has one."""

    def __init__(self, left: Cia402Axis, right: Cia402Axis) -> None:
        core = _core()
        if core is None:
            raise RuntimeError("slipd's compiled core is not installed: no drive link")
        if left.node.net is not right.node.net:
            raise ValueError("both wheels' CiA 402 axes must be on one network")
        self.left, self.right = left, right
        self.net = left.node.net
        self.bus = self.net.bus
        self.core = core.Cia402Link(
            left.node_id, right.node_id, left.axis, right.axis,
            (left.direction, left.gear_ratio, left.wheel_radius_m),
            (right.direction, right.gear_ratio, right.wheel_radius_m))
        self.io: Any | None = batch_io(self.bus)
        left.attach_link(self.core, 0)
        right.attach_link(self.core, 1)
        self.net.sync_listeners.append(self.core.note_sync)

    def close(self) -> None:
        """Detach the axes (they keep the last feedback) and drop the
        duplicated descriptors before the bus closes."""
        if self.core.note_sync in self.net.sync_listeners:
            self.net.sync_listeners.remove(self.core.note_sync)
        self.left.detach_link()
        self.right.detach_link()
        self.io = None

    def write(self, left_wheel_nm: float, right_wheel_nm: float) -> None:
        """Both RPDOs: each axis's next controlword, and its torque where
        operation is enabled (0 otherwise). A torque that is not finite
        raises ValueError; a frame that cannot go out raises DriveSendFailed."""
        core, io = self.core, self.io
        cw_l, on_l = self.left.link_command(left_wheel_nm)
        cw_r, on_r = self.right.link_command(right_wheel_nm)
        core.set_commands(cw_l, on_l, cw_r, on_r)
        sent = 0
        if io is not None:
            try:
                sent = core.write(io, left_wheel_nm, right_wheel_nm)
            except OSError:
                sent = 0  # the network's send below says why
        if sent < 2:
            frames = core.torque_frames(left_wheel_nm, right_wheel_nm)
            for cob, data in frames[sent:]:
                try:
                    self.net.send(cob, data)
                except Exception as exc:  # noqa: BLE001 - can.CanError, OSError
                    raise DriveSendFailed(f"CiA 402 RPDO 0x{cob:03X} not sent: "
                                          f"{' '.join(str(exc).split())}") from exc
        self.left.note_link_sent()
        self.right.note_link_sent()


def link_for(left: Any, right: Any) -> Cia402WheelLink | None:
    """The link of two CiA 402 axes on one network (None for other drives,
    one axis twice, or no core)."""
    if _core() is None:
        return None
    if not (isinstance(left, Cia402Axis) and isinstance(right, Cia402Axis)):
        return None
    if left.node.net is not right.node.net or \
            (left.node_id == right.node_id and left.axis == right.axis):
        return None
    return Cia402WheelLink(left, right)


__all__ = ["Cia402WheelLink", "link_for", "od_entries", "pdo_entries"]
