"""Drive health in the loop: bus voltage and current, FET and motor
temperatures and Iq, polled at a low rate.

The drives send these only when asked (their ``*_msg_rate_ms`` are 0 by
default and slipd leaves them so): the loop asks by RTR, one request in
every ``every`` cycles, round robin over (drive, kind), so a whole round of
6 requests takes ``drives.health_poll_period_s`` and the bus carries at most
one extra request and answer per ``every`` cycles. The answers arrive with
the drive's other frames (the loop drains the bus) and are judged here:

* the hotter of a drive's FET and motor temperature above
  ``drives.temperature_derate_c`` scales the torque limit down linearly, to
  0 at ``drives.temperature_fault_c``; at or above that the loop faults
  (DRIVE_OVER_TEMPERATURE) before the drive's own limit trips;
* a bus voltage under ``drives.undervoltage_fault_v`` faults
  (DRIVE_UNDERVOLTAGE); 0 (the default) derives it from the first voltage
  a drive reports: DERIVED_SHARE (80 %) of it (24 V read: 19.2 V), so a
  sagging 24 V bus faults long before the drive's own trip level (ODrive:
  about 10.5 V) would disarm it; ``drives.undervoltage_check = false``
  turns the check off.
* a kind a drive has not answered for ``STALE_ROUNDS`` rounds (a drive or
  filter that drops RTRs) is a warning, once per drive and kind until it
  answers again: the protection it feeds is blind meanwhile.

CiA 402 drives (protocol = "cia402") send their DC link circuit voltage
0x6079 without being asked, in a low-rate TPDO, or the supervisor's
housekeeping reads it over SDO where a node has no TPDO for it
(:meth:`firmware_io.cia402.client.Cia402Node.plan_dc_link`): here it is
only judged, ten times per ``drives.health_poll_period_s``, against
``drives.undervoltage_fault_v`` like an ODrive's bus voltage, and shown in
status (CiA 402 has no standard temperature or current object: those stay
unknown, and a drive's own over-temperature trip is its EMCY 0x4xxx). A
reading that is no voltage (over 1 kV) is ignored and said once per burst.

Nothing here blocks, allocates per cycle beyond a tuple, or logs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from firmware_io.bus import can_frame_bits
from firmware_io.cia402.client import Cia402Axis
from firmware_io.odrive.client import DriveSendError, ODriveAxis
from slipd.config import Config
from slipd.safety import FaultCode

KINDS: tuple[str, ...] = ("bus", "temperature", "iq")
STALE_ROUNDS = 5  # answers missing for this many polling rounds: warn
NAMES = ("left", "right")
CIA402_JUDGED_PER_PERIOD = 10  # CiA 402 voltages judged this often per poll period
# The derived threshold: this share of the first bus voltage the drives
# report (at rest, before any torque): 19.2 V on a 24 V supply; a full
# lithium pack (4.2 V a cell) faults at 3.36 V a cell, a full 24 V lead-acid
# one (25.5 V) at 20.4 V, under its empty 21 V.
DERIVED_SHARE = 0.8
MIN_READING_V = 5.0  # under this a drive is not powered: nothing to derive from


def derived_undervoltage(reading_v: float) -> float:
    """The undervoltage threshold [V] for a bus first read at ``reading_v``."""
    return DERIVED_SHARE * reading_v


class HealthMonitor:
    def __init__(self, cfg: Config, drivers: Sequence[Any], rate_hz: float) -> None:
        d = cfg.drives
        self.derate_c = d.temperature_derate_c
        self.fault_c = d.temperature_fault_c
        self.undervoltage_v = d.undervoltage_fault_v if d.undervoltage_check else 0.0
        self._derive = d.undervoltage_check and d.undervoltage_fault_v == 0
        self.undervoltage_source = ("off (drives.undervoltage_check = false)"
                                    if not d.undervoltage_check else
                                    "drives.undervoltage_fault_v" if not self._derive else
                                    "derived at the first bus voltage reading (none yet)")
        self._threshold_label = "drives.undervoltage_fault_v"
        self.axes: list[tuple[str, ODriveAxis]] = [
            (NAMES[i], a) for i, a in enumerate(drivers) if isinstance(a, ODriveAxis)]
        self._slots = [(axis, kind) for kind in KINDS for _n, axis in self.axes]
        # CiA 402 axes whose node reports its DC link voltage by itself
        self.cia: list[tuple[str, Cia402Axis]] = [
            (NAMES[i], a) for i, a in enumerate(drivers) if isinstance(a, Cia402Axis)]
        self._rejected_said: set[int] = set()  # nodes whose absurd readings were said
        period = d.health_poll_period_s
        if self._slots and period > 0:
            self.every = max(1, int(round(period * rate_hz / len(self._slots))))
        elif self.cia and period > 0:
            self.every = max(1, int(round(period * rate_hz / CIA402_JUDGED_PER_PERIOD)))
        else:
            self.every = 0
        self.rate_hz = rate_hz
        self.stale_after_s = STALE_ROUNDS * period
        self._since: float | None = None  # the first request (ages count from it)
        self._stale: set[tuple[int, str]] = set()  # (node, kind) warned about
        self.factor = 1.0  # the torque limit's share left by the temperatures
        # Last answers per side (left, right) for the recorder; NaN: none yet.
        self.bus_voltage_v: tuple[float, float] = (math.nan, math.nan)
        self.hottest_c: tuple[float, float] = (math.nan, math.nan)  # FET or motor
        self.requests = 0
        self.send_errors = 0

    @property
    def enabled(self) -> bool:
        return self.every > 0

    def bus_load_bits_per_s(self) -> float:
        """What the polling adds to the bus: one RTR and its 8-byte answer
        per ``every`` cycles (worst-case bit stuffing)."""
        if not self.enabled:
            return 0.0
        if self.cia:
            # a 4-byte TPDO per node every dc_link_every SYNCs, or an SDO
            # request and its answer (8 bytes each) per poll period
            bits = 0.0
            for node in {id(a.node): a.node for _n, a in self.cia}.values():
                if node.dc_link_tpdo is not None and node.dc_link_available:
                    bits += can_frame_bits(4) * self.rate_hz / node.dc_link_every
                elif node.dc_link_by_sdo:
                    bits += 2 * can_frame_bits(8) / node.dc_link_poll_s
            return bits
        # an RTR carries no data bytes on the wire; the answer carries 8
        return (can_frame_bits(0) + can_frame_bits(8)) * self.rate_hz / self.every

    def poll(self, cycle: int) -> bool:
        """On every ``every``-th cycle send the next request; True when it
        is time to judge the answers (:meth:`check`)."""
        if not self.every or cycle % self.every:
            return False
        if not self._slots:  # CiA 402: nothing to ask, the voltages come by themselves
            if self._since is None:
                self._since = self.cia[0][1]._clock()
            return True
        axis, kind = self._slots[(cycle // self.every) % len(self._slots)]
        if self._since is None:
            self._since = axis._clock()
        try:
            axis.request(kind)
            self.requests += 1
        except DriveSendError:
            self.send_errors += 1  # the torque sends report a failing bus
        return True

    def check(self) -> tuple[FaultCode, str] | None:
        """Update :attr:`factor` from the latest answers; the fault to raise,
        if any."""
        factor = 1.0
        fault: tuple[FaultCode, str] | None = None
        volts = [math.nan, math.nan]
        hottest = [math.nan, math.nan]
        for name, axis in self.axes:
            side = NAMES.index(name)
            temp, _ = axis.latest("temperature")
            if temp is not None:
                fet, motor = temp.fet_temperature_c, temp.motor_temperature_c  # type: ignore[union-attr]
                hot = max(fet, motor)
                hottest[side] = hot
                if hot >= self.fault_c and fault is None:
                    fault = (FaultCode.DRIVE_OVER_TEMPERATURE,
                             f"{name} drive (node {axis.node_id}) at {hot:.1f} C (FET "
                             f"{fet:.1f} C, motor {motor:.1f} C): at or over "
                             f"drives.temperature_fault_c = {self.fault_c:g} C")
                if hot > self.derate_c:
                    factor = min(factor, max(0.0, (self.fault_c - hot) /
                                             (self.fault_c - self.derate_c)))
            bus, _ = axis.latest("bus")
            if bus is not None:
                volts[side] = bus.bus_voltage_v  # type: ignore[union-attr]
            if bus is not None and self.undervoltage_v > 0 and fault is None:
                v = bus.bus_voltage_v  # type: ignore[union-attr]
                if v < self.undervoltage_v:
                    fault = (FaultCode.DRIVE_UNDERVOLTAGE,
                             f"{name} drive (node {axis.node_id}) bus at {v:.2f} V, under "
                             f"{self._threshold_name()} = {self.undervoltage_v:g} V")
        for name, cax in self.cia:
            side = NAMES.index(name)
            got = cax.node.dc_link
            if got is None:
                continue
            v = volts[side] = got[0]
            if self.undervoltage_v > 0 and fault is None and v < self.undervoltage_v:
                fault = (FaultCode.DRIVE_UNDERVOLTAGE,
                         f"{name} drive (CiA 402 node {cax.node_id}) DC link at {v:.2f} V "
                         f"(0x6079), under {self._threshold_name()} = "
                         f"{self.undervoltage_v:g} V")
        if self._derive:
            got = [v for v in volts if math.isfinite(v) and MIN_READING_V <= v < 1000.0]
            if got:
                self.undervoltage_v = derived_undervoltage(got[0])
                self._derive = False
                self.undervoltage_source = (f"derived: {DERIVED_SHARE:.0%} of the first "
                                            f"reading, {got[0]:.2f} V")
                self._threshold_label = (f"the derived threshold ({DERIVED_SHARE:.0%} of "
                                         f"the first reading, {got[0]:.2f} V)")
        self.factor = factor
        self.bus_voltage_v = (volts[0], volts[1])
        self.hottest_c = (hottest[0], hottest[1])
        return fault

    def _threshold_name(self) -> str:
        return self._threshold_label

    def stale(self, now: float) -> list[str]:
        """Warnings, once each, for a kind a drive has stopped answering."""
        out = []
        for name, cax in self.cia:
            n = cax.node
            if not n.dc_link_rejected_streak:
                self._rejected_said.discard(n.node_id)
            elif n.node_id not in self._rejected_said:
                self._rejected_said.add(n.node_id)
                out.append(f"{name} drive (CiA 402 node {n.node_id}): DC link circuit voltage "
                           f"0x6079 read {n.dc_link_rejected_mv} mV, over 1000 V: not a "
                           "voltage, ignored until it reads one again")
        if self._since is None or now - self._since < self.stale_after_s:
            return out
        for name, cax in self.cia:
            n = cax.node
            if not (n.dc_link_every and n.dc_link_available and n.dc_link_index is not None):
                continue  # said at configuration: this node gives no voltage
            got = n.dc_link
            key = (n.node_id, "bus")
            if got is not None and now - got[1] < self.stale_after_s:
                self._stale.discard(key)
            elif key not in self._stale:
                self._stale.add(key)
                age = "never" if got is None else f"not for {now - got[1]:.2f} s"
                out.append(f"{name} drive (CiA 402 node {n.node_id}) sent no DC link voltage "
                           f"0x6079 ({age}; {n.dc_link_source()}): its undervoltage check is "
                           "blind")
        for name, axis in self.axes:
            for kind in KINDS:
                _, at = axis.latest(kind)
                key = (axis.node_id, kind)
                if at is not None and now - at < self.stale_after_s:
                    self._stale.discard(key)
                elif key not in self._stale:
                    self._stale.add(key)
                    age = "never" if at is None else f"not for {now - at:.2f} s"
                    out.append(f"{name} drive (node {axis.node_id}) answered no {kind} request "
                               f"({age}): its health check is blind")
        return out

    def status(self) -> dict[str, Any]:
        drives = []
        for name, axis in self.axes:
            row: dict[str, Any] = {"name": name, "node_id": axis.node_id}
            bus, at_b = axis.latest("bus")
            temp, at_t = axis.latest("temperature")
            iq, at_i = axis.latest("iq")
            now = axis._clock()
            row["bus_voltage_v"] = bus.bus_voltage_v if bus else None  # type: ignore[union-attr]
            row["bus_current_a"] = bus.bus_current_a if bus else None  # type: ignore[union-attr]
            row["fet_temperature_c"] = temp.fet_temperature_c if temp else None  # type: ignore[union-attr]
            row["motor_temperature_c"] = temp.motor_temperature_c if temp else None  # type: ignore[union-attr]
            row["iq_measured_a"] = iq.iq_measured_a if iq else None  # type: ignore[union-attr]
            row["age_s"] = {k: (None if at is None else now - at)
                            for k, at in (("bus", at_b), ("temperature", at_t), ("iq", at_i))}
            drives.append(row)
        for name, cax in self.cia:
            n = cax.node
            got = n.dc_link
            now = cax._clock()
            drives.append({
                "name": name, "node_id": cax.node_id,
                "bus_voltage_v": None if got is None else got[0], "bus_current_a": None,
                "fet_temperature_c": None, "motor_temperature_c": None, "iq_measured_a": None,
                "age_s": {"bus": None if got is None else now - got[1]},
                "source": n.dc_link_source(), "rejected": n.dc_link_rejected,
                "error": n.dc_link_error or None})
        return {"enabled": self.enabled, "poll_every_cycles": self.every,
                "undervoltage_v": self.undervoltage_v or None,
                "undervoltage_source": self.undervoltage_source,
                "requests": self.requests, "send_errors": self.send_errors,
                "torque_derate": self.factor,
                "bus_load_bits_per_s": self.bus_load_bits_per_s(), "drives": drives}


__all__ = ["HealthMonitor", "KINDS", "derived_undervoltage"]
