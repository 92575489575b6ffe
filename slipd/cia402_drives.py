"""The supervisor's CiA 402 drives: the two wheels' axes on one canopen
Network, built from ``[drives]`` (protocol = "cia402"), and their start-up
configuration.

The configuration is SDO and runs where the loop does not wait on it: at
:meth:`Cia402Drives.configure` (the supervisor calls it when it opens,
after the loop started, and again before a start if it had failed), on the
caller's thread. In lockstep the SDO answers are delivered by pumping the
rig's bus (``deliver``), never by sleeping.

Each node's DC link circuit voltage 0x6079 comes in a low-rate TPDO of its
own where the node has a TPDO to spare, else over SDO from
:meth:`Cia402Drives.poll_dc_link`, which the supervisor's housekeeping
calls (its thread; in lockstep the rig's step), never the loop; why in
:meth:`firmware_io.cia402.client.Cia402Node.plan_dc_link`. Every SDO user
here (configuration, reconfiguration, the voltage reads) holds one lock: a
node has one SDO server channel, and two transfers to it at once would
take each other's answers.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from typing import Any

import can

from firmware_io.cia402.busload import dc_link_every
from firmware_io.cia402.client import Cia402Axis, Cia402ConfigError, Cia402Node, Cia402Settings
from firmware_io.cia402.network import Cia402Network
from slipd.config import Config

log = logging.getLogger("slipd.cia402")
# canopen logs every SDO transfer and PDO mapping step at INFO: dozens of
# lines per start-up in the daemon's log, none of which slipd's own messages
# (one line per failure, with the abort code) leave out.
logging.getLogger("canopen").setLevel(logging.WARNING)


class Cia402Drives:
    """Left and right :class:`Cia402Axis` and the network they share."""

    def __init__(self, cfg: Config, bus: can.BusABC, *, clock: Callable[[], float],
                 deliver: Callable[[], None] | None = None) -> None:
        d, r = cfg.drives, cfg.robot
        period = 1.0 / cfg.loop.rate_hz
        self.net = Cia402Network(bus, clock=clock, sync_producer=d.sync_producer,
                                 master_node_id=d.master_node_id,
                                 heartbeat_period_s=d.master_heartbeat_period_s,
                                 cycle_period_s=period, deliver=deliver)
        tau_max = float(cfg.gains().tau_max)
        settings = Cia402Settings(
            cycle_period_s=period, heartbeat_period_s=d.drive_heartbeat_period_s,
            heartbeat_timeout_s=d.heartbeat_timeout_s, master_node_id=d.master_node_id,
            drive_consumer_timeout_s=d.drive_consumer_timeout_s,
            counts_per_rev=d.counts_per_rev, max_torque_nm=tau_max / r.gear_ratio,
            quick_stop_option=d.quick_stop_option,
            fault_reaction_option=d.fault_reaction_option, torque_offset=d.torque_offset,
            sync_miss_limit=d.sync_miss_limit, emcy_storm_per_s=d.emcy_storm_per_s,
            velocity_unit=d.velocity_unit,
            # a quick stop the drive holds (0x605A 5-8) ends as a controlled stop does
            quick_stop_max_s=cfg.stop.max_duration_s,
            # profile torque's slope 0x6087: the loop's own rate limit, motor side
            torque_rate_nm_per_s=cfg.limits.torque_rate_max_nm_per_s / r.gear_ratio)
        used: dict[int, list[int]] = {}  # node id -> the axes of it that drive wheels
        for nid, ax in ((d.left_node_id, d.left_axis), (d.right_node_id, d.right_axis)):
            used.setdefault(nid, []).append(ax)
        eds = {d.left_node_id: d.left_eds_file, d.right_node_id: d.right_eds_file}
        if d.left_node_id == d.right_node_id:
            eds[d.left_node_id] = d.left_eds_file or d.right_eds_file
        self.nodes = {nid: Cia402Node(self.net, nid, eds[nid], max(axes) + 1, clock)
                      for nid, axes in used.items()}
        self.left = Cia402Axis(self.nodes[d.left_node_id], d.left_axis, r.gear_ratio,
                               r.wheel_radius_m, direction=d.left_direction,
                               settings=settings, clock=clock)
        self.right = Cia402Axis(self.nodes[d.right_node_id], d.right_axis, r.gear_ratio,
                                r.wheel_radius_m, direction=d.right_direction,
                                settings=settings, clock=clock)
        # DC link voltage: a TPDO every `every` SYNCs (one per health poll
        # period, within CiA 301's synchronous 1-240), or SDO at that period
        self.dc_link_every = dc_link_every(d.health_poll_period_s, cfg.loop.rate_hz)
        for nid, node in self.nodes.items():
            node.plan_dc_link(sorted(used[nid]), self.dc_link_every, d.health_poll_period_s,
                              required=d.undervoltage_fault_v > 0)
        self.sdo_lock = threading.RLock()
        self._next_dc_link: dict[int, float] = {}

    @property
    def listener(self) -> Any:
        """canopen's MessageListener, for the bus's poller or Notifier."""
        return self.net.listener

    def configure(self, only_failed: bool = False) -> list[str]:
        """Configure both axes over SDO; returns one line per failure (also
        kept in each axis's ``config_error``) and logs the warnings."""
        with self.sdo_lock:
            return self._configure(only_failed)

    def _configure(self, only_failed: bool) -> list[str]:
        problems = []
        for name, axis in (("left", self.left), ("right", self.right)):
            if only_failed and not axis.config_error and axis.mode is not None and \
                    axis.node.configured:
                continue  # (a node that sent a boot-up message is configured again)
            try:
                axis.configure()
            except Cia402ConfigError as exc:
                problems.append(f"{name} drive: {exc}")
                continue
            for text in axis.warnings:
                log.warning("%s drive: %s", name, text)
        return problems

    def reconfigure_rebooted(self) -> list[str]:
        """Configure the axes of nodes that rebooted since they were
        configured (each reboot once: a node that then fails keeps its
        config_error for the next start). Returns what failed."""
        problems = []
        for name, axis in (("left", self.left), ("right", self.right)):
            n = axis.node
            if n.configured or n.reboots == axis.reboots_handled:
                continue
            axis.reboots_handled = n.reboots
            try:
                with self.sdo_lock:
                    axis.configure()
                log.warning("%s drive: CiA 402 node %d rebooted; configured again", name,
                            n.node_id)
            except Cia402ConfigError as exc:
                problems.append(f"{name} drive rebooted and could not be configured: {exc}")
        return problems

    def poll_dc_link(self, now: float) -> list[str]:
        """Read 0x6079 over SDO of the nodes that have no TPDO for it, each
        every drives.health_poll_period_s (the caller's thread: never the
        loop's). Returns one line when a node stops answering it (not again
        until it answers); a node that fails is asked again after 1 s at the
        soonest, so that a silent one does not hold the caller for the SDO
        timeout every round."""
        lines = []
        for name, axis in (("left", self.left), ("right", self.right)):
            n = axis.node
            if axis.axis != n.dc_link_owner or not n.dc_link_by_sdo or not n.configured:
                continue
            if now < self._next_dc_link.get(n.node_id, -math.inf):
                continue
            self._next_dc_link[n.node_id] = now + n.dc_link_poll_s
            try:
                with self.sdo_lock:
                    axis.read_dc_link()
                n.dc_link_error = ""
            except Cia402ConfigError as exc:
                if not n.dc_link_error:
                    lines.append(f"{name} drive: DC link voltage not read: {exc}")
                n.dc_link_error = str(exc)
                self._next_dc_link[n.node_id] = now + max(1.0, n.dc_link_poll_s)
        return lines

    def end_cycle(self) -> None:
        self.net.end_cycle()

    def close(self) -> None:
        self.left.close()
        self.right.close()
        self.net.close()



__all__ = ["Cia402Drives"]
