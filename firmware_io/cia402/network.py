"""The host's side of a CANopen bus for slipd: canopen's Network without its
receive thread, SDO waits that can be pumped, the SYNC and heartbeat slipd
produces once per control cycle.

* No ``Network.connect()``: canopen would start a python-can Notifier. The
  network's :class:`canopen.network.MessageListener` is handed to slipd's
  :class:`~firmware_io.poller.BusPoller` instead: the loop drains the bus at
  the start of a cycle into the drive link (firmware_io.cia402.link), which
  keeps the TPDOs, heartbeats and EMCYs; the rest (SDO answers) reach
  canopen (``network.notify``) from the supervisor's drain of the link's
  queue, as the ODrive's non-cyclic frames do.
* SDO: canopen's client (framing, expedited and segmented transfers, abort
  codes) with its wait replaced by :class:`PumpedSdoClient`: when a
  ``deliver`` callable is given (lockstep), waiting for an answer means
  delivering the frames on the bus (the virtual node answers when its frames
  reach it, the daemon's poller then takes the answer), never sleeping on the
  wall clock. Without it canopen's own timed wait is used (a real bus, the
  loop thread delivers). SDO runs at start-up, arming and reconfiguration,
  and for the DC link voltage of a node without a TPDO for it in the
  supervisor's housekeeping: never in the loop's thread.
* :meth:`Cia402Network.end_cycle` runs at the end of every control cycle
  (after the RPDOs): SYNC (COB-ID 0x080, if this host is the SYNC producer)
  and, every ``heartbeat_period_s``, the host's own heartbeat
  (0x700 + ``master_node_id``, state operational) that the drives consume
  (0x1016): a host that dies stops both, and the drives' fault reaction
  brakes the wheels.
"""

from __future__ import annotations

import logging
import queue
import struct
import time
from collections.abc import Callable
from typing import Any

import can
import canopen
from canopen.sdo.client import SdoClient
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from firmware_io.cia402.codec import COB_HEARTBEAT, COB_SYNC, NMT_OPERATIONAL

log = logging.getLogger("firmware_io.cia402")

Clock = Callable[[], float]
# deliver() moves the frames on the bus one round (both ends take theirs).
Deliver = Callable[[], None]
# How many delivery rounds an SDO answer may take in lockstep (it takes one).
DELIVERY_ROUNDS = 4


class PumpedSdoClient(SdoClient):
    """canopen's SDO client whose wait for an answer delivers the bus's frames
    (``deliver``) instead of blocking, when a deliver callable is set."""

    deliver: Deliver | None = None

    def read_response(self) -> bytes:
        deliver = self.deliver
        if deliver is None:
            return super().read_response()
        for _ in range(DELIVERY_ROUNDS):
            try:
                response = self.responses.get_nowait()
                break
            except queue.Empty:
                deliver()
        else:
            try:
                response = self.responses.get_nowait()
            except queue.Empty:
                raise SdoCommunicationError("No SDO response received") from None
        (command,) = struct.unpack_from("B", response)
        if command == 0x80:  # abort transfer (CiA 301 ccs/scs 4)
            (code,) = struct.unpack_from("<L", response, 4)
            raise SdoAbortedError(code)
        return response


class Cia402Network:
    """canopen Network on slipd's bus; see the module docstring.

    ``sync_producer``: send SYNC at the end of each cycle (False when another
    master produces it). ``master_node_id``: this host's heartbeat id (its
    drives consume it), ``heartbeat_period_s`` its period (0 = none).
    """

    def __init__(self, bus: can.BusABC, *, clock: Clock = time.monotonic,
                 sync_producer: bool = True, master_node_id: int = 0x7F,
                 heartbeat_period_s: float = 0.05, cycle_period_s: float = 0.001,
                 deliver: Deliver | None = None) -> None:
        if not 1 <= int(master_node_id) <= 127:
            raise ValueError(f"master_node_id must be 1..127, got {master_node_id!r}")
        self.bus = bus
        self.network = canopen.Network(bus)  # no connect(): no Notifier thread
        self.listener = self.network.listeners[0]
        self._clock = clock
        self.sync_producer = bool(sync_producer)
        self.master_node_id = int(master_node_id)
        self.cycle_period_s = float(cycle_period_s)
        self._hb_every = (max(1, round(heartbeat_period_s / cycle_period_s))
                          if heartbeat_period_s > 0 else 0)
        self._cycles = 0
        self.deliver = deliver
        self.syncs_sent = 0
        self.send_errors = 0
        self.last_send_error = ""
        self._nodes: dict[int, canopen.RemoteNode] = {}
        self._sync_msg = can.Message(arbitration_id=COB_SYNC, data=b"", is_extended_id=False)
        self._hb_msg = can.Message(arbitration_id=COB_HEARTBEAT + self.master_node_id,
                                   data=bytes([NMT_OPERATIONAL]), is_extended_id=False)
        self.sync_listeners: list[Callable[[], None]] = []
        # Called before the SYNC: an axis sends a command the loop did not
        # send this cycle (a fault reset's two controlwords while idle).
        self.before_sync: list[Callable[[], None]] = []

    def node(self, node_id: int, eds: str | Any) -> canopen.RemoteNode:
        """The remote node ``node_id`` described by ``eds`` (a path or an
        ObjectDictionary); one per id (two axes of one node share it)."""
        found = self._nodes.get(node_id)
        if found is not None:
            return found
        node = canopen.RemoteNode(node_id, eds)
        # canopen's PDO maps hold this client: its class is swapped, not the
        # object, so that their SDO transfers wait the same way.
        for client in node.sdo_channels:
            client.__class__ = PumpedSdoClient
            client.deliver = self.deliver
        self.network.add_node(node)
        self._nodes[node_id] = node
        return node

    def send(self, can_id: int, data: bytes) -> None:
        """One classic frame now (canopen's send path and lock)."""
        self.network.send_message(can_id, data)

    def end_cycle(self) -> None:
        """SYNC (if producing) and the host heartbeat when due. Never raises:
        a failed send is counted; the drives' SYNC and heartbeat monitoring
        and the loop's checks of their answers act on it."""
        self._cycles += 1
        try:
            for fn in self.before_sync:
                fn()
            if self.sync_producer:
                with self.network.send_lock:
                    self.bus.send(self._sync_msg)
                self.syncs_sent += 1
                for fn in self.sync_listeners:
                    fn()
            if self._hb_every and self._cycles % self._hb_every == 0:
                with self.network.send_lock:
                    self.bus.send(self._hb_msg)
        except (can.CanError, OSError) as exc:
            self.send_errors += 1
            self.last_send_error = " ".join(str(exc).split()) or type(exc).__name__

    def sync_now(self) -> None:
        """An extra SYNC outside the cycle (estop): synchronous RPDOs act at a
        SYNC, and a quick stop should not wait for the next cycle."""
        if self.sync_producer:
            try:
                with self.network.send_lock:
                    self.bus.send(self._sync_msg)
            except (can.CanError, OSError) as exc:
                self.send_errors += 1
                self.last_send_error = " ".join(str(exc).split()) or type(exc).__name__

    def nmt(self, node_id: int, command: str) -> None:
        """NMT command to one node ('OPERATIONAL', 'PRE-OPERATIONAL', 'RESET', ...)."""
        self._nodes[node_id].nmt.state = command

    def close(self) -> None:
        for node_id in list(self._nodes):
            try:
                del self.network[node_id]
            except Exception:  # noqa: BLE001 - teardown: best effort
                log.debug("removing node %d failed", node_id, exc_info=True)
        self._nodes.clear()


__all__ = ["DELIVERY_ROUNDS", "Cia402Network", "PumpedSdoClient"]
