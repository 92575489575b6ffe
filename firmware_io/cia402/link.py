"""Two CiA 402 axes behind the core's hardware boundary (``slipd_core.Cia402Link``).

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

A link no poller drains (an axis before the daemon's link takes it, drives
whose bus the caller listens to) is fed from canopen's listener by a
:class:`NetworkFeed`: the frames still go to the same C++ decode, one
``consume`` call each.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from canopen.objectdictionary import SIGNED_TYPES

from firmware_io.cia402 import codec
from firmware_io.frame_batch import batch_io
from firmware_io.odrive.link import DriveSendFailed

if TYPE_CHECKING:
    from firmware_io.cia402.client import Cia402Axis
    from firmware_io.cia402.network import Cia402Network

# (index, subindex, bit length, signed) of one mapped object, as the core takes it
Entry = tuple[int, int, int, bool]


def _core() -> Any | None:
    try:
        import slipd_core as core
    except ImportError:
        return None
    return core


def _need_core() -> Any:
    core = _core()
    if core is None:
        raise RuntimeError("slipd's compiled core is not installed: no CiA 402 drive link")
    return core


class NetworkFeed:
    """Feeds ``link`` the frames its nodes send as canopen's listener
    delivers them (each TPDO 1-4, heartbeat and EMCY COB-ID of those
    nodes), stamped with ``clock`` [s]; with ``sync`` the SYNCs the network
    sends are counted there too. The link decodes them; frames it does not
    map are dropped by it."""

    def __init__(self, net: Cia402Network, link: Any, clock: Callable[[], float], *,
                 sync: bool) -> None:
        self.net, self.link, self._clock = net, link, clock
        cobs: set[int] = set()
        for node in set(link.nodes):
            cobs.update(cob + node for cob in (*codec.COB_TPDO, codec.COB_HEARTBEAT,
                                               codec.COB_EMCY))
        self.cobs = sorted(cobs)
        for cob in self.cobs:
            net.network.subscribe(cob, self._on_frame)
        self._sync = link.note_sync if sync else None
        if self._sync is not None:
            net.sync_listeners.append(self._sync)
        self.closed = False

    def _on_frame(self, can_id: int, data: bytes, timestamp: float) -> None:
        self.link.consume(can_id, bytes(data), False, False, False, self._clock())

    def close(self) -> None:
        """Stop feeding (idempotent)."""
        if self.closed:
            return
        self.closed = True
        for cob in self.cobs:
            try:
                self.net.network.unsubscribe(cob, self._on_frame)
            except (KeyError, ValueError):
                pass
        if self._sync is not None and self._sync in self.net.sync_listeners:
            self.net.sync_listeners.remove(self._sync)


def own_link(axis: Cia402Axis) -> tuple[Any, NetworkFeed]:
    """An axis's link before the daemon's link of both wheels takes it: the
    axis is wheel 0; wheel 1 is its node's other axis with nothing mapped
    (it only shares the node's heartbeat and EMCY). Fed from the network's
    listener, SYNCs counted."""
    core = _need_core()
    scale = (axis.direction, axis.gear_ratio, axis.wheel_radius_m)
    link = core.Cia402Link(axis.node_id, axis.node_id, axis.axis, 1 - axis.axis, scale, scale)
    return link, NetworkFeed(axis.node.net, link, axis._clock, sync=True)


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
        core = _need_core()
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
        self.feed: NetworkFeed | None = None
        left.attach_link(self.core, 0)
        right.attach_link(self.core, 1)
        self.net.sync_listeners.append(self.core.note_sync)

    def close(self) -> None:
        """Drop the duplicated descriptors before the bus closes; the axes
        keep reading this link, fed from then on from the network's
        listener (no poller drains it any more)."""
        self.io = None
        if self.feed is None:
            if self.core.note_sync in self.net.sync_listeners:
                self.net.sync_listeners.remove(self.core.note_sync)
            self.feed = NetworkFeed(self.net, self.core, self.left._clock, sync=True)
            self.left.set_feed(self.feed)
            self.right.set_feed(self.feed)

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
    from firmware_io.cia402.client import Cia402Axis

    if _core() is None:
        return None
    if not (isinstance(left, Cia402Axis) and isinstance(right, Cia402Axis)):
        return None
    if left.node.net is not right.node.net or \
            (left.node_id == right.node_id and left.axis == right.axis):
        return None
    return Cia402WheelLink(left, right)


__all__ = ["Cia402WheelLink", "NetworkFeed", "link_for", "od_entries", "own_link",
           "pdo_entries"]
