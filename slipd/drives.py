"""Find the drives on a CAN bus, read the configuration slipd depends on,
say what is wrong and why, and (``apply=True``) write the fixes and save.

The engine of ``slipd drives`` (``slipd/commands/drives.py`` opens the bus,
refuses ``--apply`` while the daemon runs, and prints). It runs on any bus
and any clock: ``world_step`` moves everything but this host on (in a
lockstep test the virtual drives and the simulated clock; on a real bus a
short sleep), so a test on a virtual bus gives the same answer on any
machine.

Discovery: heartbeats heard while listening (``listen_s``), answers to an
Address request broadcast to node 0x3F, and the configured nodes (reported
as silent if never heard). Each node is asked Get_Version; a firmware the
endpoint table was not made for is reported and not read (ids differ
between versions). Writes go only to an IDLE drive, are verified by reading
back, and are saved with Reboot(SAVE_CONFIGURATION); after the drive's
reboot every value is read again, so the table printed after ``--apply``
shows what the drive will boot with.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import can

from firmware_io.clock import Clock
from firmware_io.odrive.client import ODriveAxis
from firmware_io.odrive.codec import AxisState, Heartbeat, enum_name
from firmware_io.odrive.endpoints import EndpointError, EndpointTable
from firmware_io.odrive.sdo import SdoError, SdoSession
from firmware_io.poller import BusPoller
from slipd import drive_checks as dc
from slipd.config import Config

BROADCAST_NODE_ID = 0x3F
HEARTBEAT_CMD = 0x01
ADDRESS_CMD = 0x06
REBOOT_WAIT_S = 3.0  # a drive is back (heartbeat) within this after save + reboot


@dataclass
class DriveReport:
    """What ``survey`` found on one node."""

    node_id: int
    heard: bool = False
    state: str = "?"
    firmware: str = "?"
    hardware: str = "?"
    problem: str = ""  # why the node could not be read or fixed (one line)
    values: dict[str, Any] = field(default_factory=dict)
    findings: list[dc.Finding] = field(default_factory=list)
    applied: list[str] = field(default_factory=list)
    saved: bool = False

    @property
    def ok(self) -> bool:
        return not self.problem and bool(self.findings) and all(f.ok for f in self.findings)


class _Discovery(can.Listener):
    """Node ids seen sending heartbeats or Address answers."""

    def __init__(self) -> None:
        self.nodes: set[int] = set()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
            return
        node, cmd = msg.arbitration_id >> 5, msg.arbitration_id & 0x1F
        if cmd == HEARTBEAT_CMD or (cmd == ADDRESS_CMD and len(msg.data) == 8):
            self.nodes.add(node)


class Survey:
    """One run of ``slipd drives`` on ``bus``."""

    def __init__(self, bus: can.BusABC, cfg: Config, table: EndpointTable, *,
                 clock: Clock, world_step: Callable[[], None],
                 timeout_s: float = 0.1) -> None:
        self.bus, self.cfg, self.table = bus, cfg, table
        self._clock = clock
        self._world_step = world_step
        self.timeout_s = timeout_s
        self.poller = BusPoller(bus)
        self._discovery = _Discovery()
        self.poller.add_listener(self._discovery)
        self._axes: dict[int, ODriveAxis] = {}

    def close(self) -> None:
        for axis in self._axes.values():
            axis.close()
        self.poller.remove_listener(self._discovery)

    def __enter__(self) -> Survey:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def pump(self) -> None:
        self._world_step()
        self.poller.poll()

    def _run_for(self, seconds: float) -> None:
        end = self._clock() + seconds
        while self._clock() < end:
            self.pump()

    def _axis(self, node: int) -> ODriveAxis:
        if node not in self._axes:
            r = self.cfg.robot
            self._axes[node] = ODriveAxis(self.bus, node, r.gear_ratio, r.wheel_radius_m,
                                          notifier=self.poller, clock=self._clock)
        return self._axes[node]

    def discover(self, listen_s: float, nodes: Iterable[int] = ()) -> list[int]:
        """Node ids heard within ``listen_s`` (heartbeats, Address answers),
        with ``nodes`` added (asked for by name), sorted."""
        for node in nodes:
            self._axis(node)  # attach before listening: their heartbeats are kept
        self.bus.send(can.Message(arbitration_id=BROADCAST_NODE_ID << 5 | ADDRESS_CMD,
                                  is_remote_frame=True, dlc=8, is_extended_id=False))
        self._run_for(listen_s)
        found = sorted(self._discovery.nodes | set(nodes))
        return [n for n in found if n != BROADCAST_NODE_ID]

    def read_node(self, node: int) -> DriveReport:
        axis = self._axis(node)
        report = DriveReport(node)
        hb, _ = axis.latest("heartbeat")
        report.heard = node in self._discovery.nodes
        if isinstance(hb, Heartbeat):
            report.state = enum_name(AxisState, int(hb.axis_state))
        session = SdoSession(axis, self.table, pump=self.pump, clock=self._clock,
                             timeout_s=self.timeout_s)
        try:
            version = session.request_version()
            report.firmware = ".".join(str(x) for x in version.firmware)
            report.hardware = ".".join(str(x) for x in version.hardware)
            self.table.check_firmware(version.firmware, version.hardware)
            report.values = {p: session.read(p) for p in dc.CHECKED_PATHS if p in self.table}
        except EndpointError as exc:
            report.problem = f"node {node}: {exc}"
            return report
        except SdoError as exc:
            report.problem = str(exc)
            return report
        report.findings = dc.check_values(report.values, self.cfg)
        return report

    def apply(self, report: DriveReport) -> DriveReport:
        """Write ``report``'s fixes to its (idle) drive, save, re-read."""
        fixes = [f for f in report.findings if f.fixable]
        if report.problem or not fixes:
            return report
        if report.state != AxisState.IDLE.name:
            report.problem = (f"node {report.node_id} is {report.state}: slipd drives writes "
                              "only to an IDLE drive")
            return report
        axis = self._axis(report.node_id)
        session = SdoSession(axis, self.table, pump=self.pump, clock=self._clock,
                             timeout_s=self.timeout_s)
        # The timeout before the enable: the watchdog never runs on a stale one.
        fixes.sort(key=lambda f: f.path == dc.WATCHDOG_ENABLE)
        try:
            session.check_version()
            for f in fixes:
                session.write(f.path, f.fix)
                report.applied.append(f.path)
        except SdoError as exc:
            report.problem = f"{exc} (not saved; the drive keeps its saved configuration " \
                "at its next boot)"
            return report
        _, hb_before = axis.latest("heartbeat")
        axis.save_configuration()
        report.saved = True
        back = self._wait_heartbeat(axis, hb_before)
        if not back:
            report.problem = (f"node {report.node_id}: no heartbeat within {REBOOT_WAIT_S:g} s "
                              "of save_configuration")
            return report
        again = self.read_node(report.node_id)
        again.applied, again.saved = report.applied, True
        return again

    def _wait_heartbeat(self, axis: ODriveAxis, after: float | None) -> bool:
        end = self._clock() + REBOOT_WAIT_S
        while self._clock() < end:
            _, at = axis.latest("heartbeat")
            if at is not None and (after is None or at > after):
                return True
            self.pump()
        return False


def survey(bus: can.BusABC, cfg: Config, table: EndpointTable, *, clock: Clock,
           world_step: Callable[[], None], nodes: Iterable[int] = (),
           listen_s: float = 0.3, timeout_s: float = 0.1,
           apply: bool = False) -> list[DriveReport]:
    """Discover, read, check (and with ``apply`` fix) every drive on ``bus``."""
    with Survey(bus, cfg, table, clock=clock, world_step=world_step,
                timeout_s=timeout_s) as s:
        reports = [s.read_node(n) for n in s.discover(listen_s, nodes)]
        if apply:
            reports = [s.apply(r) for r in reports]
        return reports


def render(reports: list[DriveReport], table: EndpointTable) -> str:
    """The table ``slipd drives`` prints."""
    lines = [f"endpoint table: firmware {table.fw_version} ({table.source})"]
    if not reports:
        lines.append("no drive heard on the bus (no heartbeat, no Address answer)")
    for r in reports:
        heard = "" if r.heard else "  (not heard: no heartbeat)"
        lines.append(f"node {r.node_id}: firmware {r.firmware}, hardware {r.hardware}, "
                     f"{r.state}{heard}")
        if r.problem:
            lines.append(f"  PROBLEM  {r.problem}")
        width = max((len(f.path) for f in r.findings), default=0)
        for f in r.findings:
            mark = "fixed" if f.path in r.applied and f.ok else ("ok" if f.ok else "WRONG")
            row = f"  {mark:<6} {f.path:<{width}}  {dc.format_value(f.value):>10}  want {f.want}"
            if not f.ok:
                row += f"  -- {f.why}"
                if f.fixable:
                    row += f" (--apply sets {dc.format_value(f.fix)})"
            lines.append(row)
        if r.saved:
            lines.append("  saved (save_configuration) and read back after the reboot")
    return "\n".join(lines)


__all__ = ["DriveReport", "Survey", "render", "survey"]
