"""A virtual CiA 402 drive node on canopen's LocalNode: one or two axes, the
object dictionary of an EDS file slipd ships (firmware_io/cia402/eds), on
the virtual robot's traction plant.

What it does, per CiA 301 / 402-2:

* One object dictionary: every access, SDO or PDO, goes through canopen's
  LocalNode (``get_data`` / ``set_data``) and this node's read and write
  callbacks. Reads of live objects (statusword 0x6041, position 0x6064,
  velocity 0x606C, torque 0x6077, mode display 0x6061, error code 0x603F,
  error register 0x1001, and the controlword and targets as applied) give
  the drive's values, the same a TPDO carries; a write, from an SDO
  download or an RPDO, is checked and acted on the same way (a controlword
  runs the state machine, 0x6060 changes the mode, 0x6071 the torque).
* SDO server: canopen's (the LocalNode's), on the EDS's objects. Writes are
  checked as a drive checks them: a PDO mapping entry for an object the EDS
  does not mark mappable is refused with abort 0x06040041, a mapping longer
  than 64 bits with 0x06040042, a mode of operation 0x6502 does not list
  with 0x06090030 (in an RPDO: that object is left unchanged).
* NMT: canopen's NmtSlave state (boot-up message at start); the heartbeat
  (0x700 + id, period 0x1017) is produced by :meth:`tick`, not by canopen's
  periodic-send thread. PDOs only in operational.
* PDOs as mapped over SDO (0x1400/0x1600, 0x1800/0x1A00: any mapping of the
  EDS's mappable objects, not only the one slipd writes; a new COB-ID
  applies at once): a synchronous RPDO (transmission type 0-240) is applied
  at the next SYNC, an asynchronous one (254/255) on receipt; TPDOs of type
  1-240 are sent every n-th SYNC with the feedback of the plant step that
  follows the SYNC, type 0 at a SYNC when their data changed, and 254/255
  (event-driven) when their data changes, no sooner than the inhibit time
  (sub 3) after the last, and when the event timer (sub 5) runs out.
* Error register 0x1001: a fault sets bit 0 and its class's bit (current,
  voltage, temperature, communication), the EMCY carries it; the fault
  reset clears it with an EMCY 0x0000 (error reset).
* The 402 state machine on the controlword (shutdown, switch on, enable
  operation, disable voltage, quick stop, fault reset on bit 7's rising
  edge); the statusword codes the state (CiA 402-2 table), bit 4 voltage
  enabled, bit 9 remote, bit 12 following the target in cyclic synchronous
  torque; profile torque (4) and cyclic synchronous torque (10). In profile
  torque the applied torque moves to the target at the torque slope 0x6087
  (per mille of rated torque per second, on the drive's clock; 0 = at once).
* DC link circuit voltage 0x6079 (mV; :meth:`VirtualCia402Node.
  set_dc_link_voltage`, 24 V at start), in any TPDO it is mapped into or
  over SDO; under ``undervoltage_trip_v`` (10.5 V) while enabled the drive
  trips by itself: EMCY 0x3220 (DC link under-voltage) and its fault reaction.
* Monitoring: the host's heartbeat as configured in 0x1016 and the SYNC
  (0x1006): a lost one raises EMCY 0x8130 (heartbeat) or 0x8700 (sync
  controller) and the fault reaction 0x605E; quick stop follows 0x605A.
  Both ramps brake the wheel (a velocity loop to rest at max torque 0x6072),
  so a robot whose host died stops by itself.
* Velocity actual value 0x606C in the unit its SI unit velocity 0x60A9
  (CiA 402-2 / ETG.6010 encoding) says: ``velocity_unit="rpm"`` (or
  "0.1rpm", "0.01rpm", "0.001rpm", or a raw 0x60A9 value) sets 0x60A9 and
  0x606C follows it, as an EPOS4 or a Nanotec drive reports rpm; the default
  ``"increments_per_s"`` is a drive without user units: 0x606C in encoder
  increments/s and 0x60A9 absent (an SDO read of it aborts 0x06020000). An
  unknown 0x60A9 value leaves 0x606C in increments/s.
* Injected faults for tests: an EMCY with any code (the drive then faults),
  an EMCY storm, a forced statusword, silence (no frame out, SDO unanswered),
  a refused PDO mapping, a drive without torque modes, objects the EDS lists
  that the drive lacks (``absent``: SDO aborts 0x06020000), writes refused
  with an abort code (``refuse_write``).

Lockstep (``start(threaded=False)``): frames are delivered by the virtual
robot's BusPoller into this node's canopen Network (``network.notify``), the
robot calls :meth:`tick` after each plant step; nothing runs in between.
Threaded: a python-can Notifier delivers, TPDOs go out on SYNC with the
latest feedback, a thread ticks every 2 ms.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import canopen
from canopen.sdo.exceptions import SdoAbortedError

from firmware_io.cia402 import codec
from firmware_io.cia402.codec import DriveState, OpMode
from firmware_io.cia402.od import SHIPPED_EDS

log = logging.getLogger("hil.cia402")

_TICK_S = 0.002            # threaded mode: heartbeat and monitoring resolution
# SYNC lost after this many 0x1006 periods, and no sooner than the consumer
# heartbeat time (0x1016) or 0.1 s: a host given a second of heartbeat room
# gets as much for its SYNC.
_SYNC_TIMEOUT_PERIODS = 20
_SYNC_TIMEOUT_MIN_S = 0.1
_BRAKE_GAIN_NM_PER_REV_S = 0.2  # motor-side velocity loop of the stop ramps
_AT_REST_REV_S = 0.05


@dataclass
class AxisState:
    """Snapshot of one virtual axis (tests, the virtual robot)."""

    node_id: int
    axis: int
    drive_state: DriveState
    statusword: int
    controlword: int
    mode: int
    target_permille: int
    torque_command_nm: float  # motor side
    axis_state: int           # 8 while operation enabled, else 1 (the ODrive view tests use)
    tx_frames: int
    tx_dropped: int
    rx_frames: int
    emcy_sent: int
    fault_reason: str


def error_register_bits(code: int) -> int:
    """The error register 0x1001 bits (CiA 301) an EMCY code sets: bit 0
    generic, always; bit 1 current (0x2xxx), bit 2 voltage (0x3xxx), bit 3
    temperature (0x4xxx), bit 4 communication (0x81xx, 0x82xx)."""
    code = int(code) & 0xFFFF
    bits = 0x01
    bits |= {0x2: 0x02, 0x3: 0x04, 0x4: 0x08}.get(code >> 12, 0)
    if code >> 8 in (0x81, 0x82):
        bits |= 0x10
    return bits


class _Axis:
    def __init__(self, node: VirtualCia402Node, axis: int) -> None:
        self.node = node
        self.axis = axis
        self.off = codec.AXIS_OFFSET * axis
        self.state = DriveState.SWITCH_ON_DISABLED
        self.controlword = 0
        self.target_permille = 0
        self.offset_permille = 0
        self.pos_rev = 0.0
        self.vel_rev_s = 0.0
        self.torque_nm = 0.0
        self.fault_reason = ""
        self.error_code = 0  # 0x603F: the EMCY code of the fault, 0 once reset
        self.forced_statusword: int | None = None
        self.refuse_enable = False  # injected: enable operation is not obeyed
        self.ramp_done_state = DriveState.SWITCH_ON_DISABLED
        self._slope_at: float | None = None  # profile torque: the last ramp step

    def obj(self, index: int) -> int:
        return index + self.off

    def od_int(self, index: int) -> int:
        return self.node.cached_int(self.obj(index))

    @property
    def mode(self) -> int:
        return self.od_int(0x6060)

    def statusword(self) -> int:
        if self.forced_statusword is not None:
            return self.forced_statusword
        coding = {
            DriveState.NOT_READY_TO_SWITCH_ON: 0x0000,
            DriveState.SWITCH_ON_DISABLED: 0x0040,
            DriveState.READY_TO_SWITCH_ON: 0x0031,
            DriveState.SWITCHED_ON: 0x0033,
            DriveState.OPERATION_ENABLED: 0x0037,
            DriveState.QUICK_STOP_ACTIVE: 0x0017,
            DriveState.FAULT_REACTION_ACTIVE: 0x001F,
            DriveState.FAULT: 0x0008,
        }[self.state]
        sw = coding | codec.SW_REMOTE
        if self.state is DriveState.OPERATION_ENABLED and self.mode == OpMode.CYCLIC_SYNC_TORQUE:
            sw |= codec.SW_FOLLOWING
        return sw

    # -- 402 state machine (CiA 402-2 transitions) ----------------------------------
    def on_controlword(self, cw: int) -> None:
        prev, self.controlword = self.controlword, cw
        st = self.state
        if st is DriveState.FAULT:
            if cw & 0x80 and not prev & 0x80:  # transition 15: fault reset
                self.state = DriveState.SWITCH_ON_DISABLED
                self.fault_reason = ""
                self.error_code = 0
                self.node.on_fault_reset()
            return
        if st is DriveState.FAULT_REACTION_ACTIVE:
            return
        if cw & 0x80:  # bit 7 set outside FAULT: no transition
            return
        disable_voltage = cw & 0x02 == 0
        quick_stop = cw & 0x06 == 0x02
        shutdown = cw & 0x07 == 0x06
        switch_on = cw & 0x0F == 0x07
        enable = cw & 0x0F == 0x0F
        if st is DriveState.SWITCH_ON_DISABLED:
            if shutdown:
                self.state = DriveState.READY_TO_SWITCH_ON                 # 2
        elif st is DriveState.READY_TO_SWITCH_ON:
            if switch_on or enable:
                self.state = DriveState.SWITCHED_ON                        # 3
            elif disable_voltage or quick_stop:
                self.state = DriveState.SWITCH_ON_DISABLED                 # 7
        elif st is DriveState.SWITCHED_ON:
            if enable and not self.refuse_enable:
                self.state = DriveState.OPERATION_ENABLED                  # 4
            elif shutdown:
                self.state = DriveState.READY_TO_SWITCH_ON                 # 6
            elif disable_voltage or quick_stop:
                self.state = DriveState.SWITCH_ON_DISABLED                 # 10
        elif st is DriveState.OPERATION_ENABLED:
            if switch_on:
                self.state = DriveState.SWITCHED_ON                        # 5
            elif shutdown:
                self.state = DriveState.READY_TO_SWITCH_ON                 # 8
            elif disable_voltage:
                self.state = DriveState.SWITCH_ON_DISABLED                 # 9
            elif quick_stop:
                self.state = DriveState.QUICK_STOP_ACTIVE                  # 11
                qs = self.od_int(0x605A) if self.node.has(self.obj(0x605A)) else 2
                self.ramp_done_state = (DriveState.QUICK_STOP_ACTIVE if qs in (5, 6, 7, 8)
                                        else DriveState.SWITCH_ON_DISABLED)
                if qs == 0:
                    self.state = DriveState.SWITCH_ON_DISABLED
        elif st is DriveState.QUICK_STOP_ACTIVE:
            if disable_voltage:
                self.state = DriveState.SWITCH_ON_DISABLED                 # 12
            elif enable and self.ramp_done_state is DriveState.QUICK_STOP_ACTIVE:
                self.state = DriveState.OPERATION_ENABLED                  # 16

    def raise_fault(self, reason: str, code: int = 0x1000) -> None:
        if self.state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
            return
        self.fault_reason = reason
        self.error_code = int(code) & 0xFFFF
        fr = self.od_int(0x605E) if self.node.has(self.obj(0x605E)) else 2
        moving = self.state in (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE)
        self.state = DriveState.FAULT_REACTION_ACTIVE if (moving and fr in (1, 2)) \
            else DriveState.FAULT                                           # 13 (14)

    # -- torque --------------------------------------------------------------------
    def update_torque(self) -> None:
        """Motor torque for the next plant step [N m]."""
        n = self.node
        rated = self.od_int(0x6076) * 1e-3
        tmax = self.od_int(0x6072) * 1e-3 * rated
        st = self.state
        if st is DriveState.OPERATION_ENABLED and self.mode in (OpMode.CYCLIC_SYNC_TORQUE,
                                                                OpMode.PROFILE_TORQUE):
            t = max(-tmax, min(tmax, (self.target_permille + self.offset_permille) * 1e-3 * rated))
            slope = self.od_int(0x6087) if self.mode == OpMode.PROFILE_TORQUE and \
                self.node.has(self.obj(0x6087)) else 0
            now = n._clock()
            if slope > 0:  # CiA 402-2 torque slope: the demand ramps to the target
                dt = 0.0 if self._slope_at is None else max(0.0, now - self._slope_at)
                step = slope * 1e-3 * rated * dt
                t = max(self.torque_nm - step, min(self.torque_nm + step, t))
            self._slope_at = now
            self.torque_nm = t
        elif st in (DriveState.QUICK_STOP_ACTIVE, DriveState.FAULT_REACTION_ACTIVE):
            self._slope_at = None
            v = self.vel_rev_s
            if abs(v) < _AT_REST_REV_S:
                self.torque_nm = 0.0
                if st is DriveState.FAULT_REACTION_ACTIVE:
                    self.state = DriveState.FAULT                           # 14
                elif self.ramp_done_state is DriveState.SWITCH_ON_DISABLED:
                    self.state = DriveState.SWITCH_ON_DISABLED              # 12
            else:
                self.torque_nm = max(-tmax, min(tmax, -_BRAKE_GAIN_NM_PER_REV_S * v))
        else:
            self._slope_at = None
            self.torque_nm = 0.0

    def velocity_per_rev_s(self) -> float:
        """Units of 0x606C per motor rev/s, as 0x60A9 says (absent or not
        known: increments/s)."""
        n = self.node
        idx = self.obj(0x60A9)
        name = None if idx in n.absent or not n.has(idx) else \
            codec.velocity_unit_name(self.od_int(0x60A9))
        if name is None:
            return float(n.counts_per_rev)
        return 1.0 / codec.rev_s_per_unit(name, n.counts_per_rev)

    def value(self, index: int) -> int | None:
        """The live value of this axis's object ``index`` (what the drive
        does now, for SDO reads and TPDOs alike), None for an object whose
        value is the one stored in the object dictionary."""
        base = index - self.off
        if base == 0x6041:
            return self.statusword()
        if base == 0x6064:
            v = int(round(self.pos_rev * self.node.counts_per_rev)) & 0xFFFFFFFF
            return v - (1 << 32) if v >= 1 << 31 else v
        if base == 0x606C:
            per = self.velocity_per_rev_s()
            return max(-(1 << 31), min((1 << 31) - 1, int(round(self.vel_rev_s * per))))
        if base == 0x6077:
            rated = self.od_int(0x6076) * 1e-3
            return max(-32768, min(32767, int(round(self.torque_nm / rated * 1000.0))))
        if base == 0x6061:
            return self.mode
        if base == 0x603F:
            return self.error_code
        if base == 0x6040:
            return self.controlword
        if base == 0x6071:
            return self.target_permille
        if base == 0x60B2:
            return self.offset_permille
        return None

    def written(self, base: int, value: int) -> bool:
        """An SDO or RPDO wrote ``value`` into this axis's object ``base``
        (its 0x6xxx index): the drive acts on it. True if it changes what
        the drive applies (controlword, targets, mode)."""
        if base == 0x6040:
            self.on_controlword(value)
        elif base == 0x6071:
            self.target_permille = value
        elif base == 0x60B2:
            self.offset_permille = value
        elif base != 0x6060:
            return False
        return True


class VirtualCia402Node:
    """A virtual CiA 402 node (``axes`` 1 or 2) on ``bus``. See the module
    docstring. ``clock``: seconds; the SimClock in lockstep."""

    def __init__(self, bus: can.BusABC, node_id: int, *, axes: int = 1,
                 eds: str | Path | None = None, counts_per_rev: int = 8192,
                 rated_torque_mnm: int = 500, supported_modes: int | None = None,
                 boot_heartbeat_ms: int = 100, clock: Callable[[], float] = time.monotonic,
                 network: canopen.Network | None = None,
                 velocity_unit: str | int = codec.INCREMENTS_PER_S,
                 undervoltage_trip_v: float = 10.5) -> None:
        if axes not in (1, 2):
            raise ValueError(f"axes must be 1 or 2, got {axes!r}")
        self.bus = bus
        self.node_id = int(node_id)
        self.axes_n = axes
        self.counts_per_rev = int(counts_per_rev)
        self._clock = clock
        self.network = network if network is not None else canopen.Network(bus)
        path = Path(eds) if eds is not None else SHIPPED_EDS[axes]
        self.local = canopen.LocalNode(self.node_id, canopen.import_od(str(path), self.node_id))
        self._cache: dict[tuple[int, int], int] = {}
        self._tables: dict[int, Any] = {}
        # Objects the EDS lists and this drive lacks (SDO: abort 0x06020000),
        # and writes it refuses: index -> abort code (tests).
        self.absent: set[int] = set()
        self.refuse_write: dict[int, int] = {}
        self.undervoltage_trip_mv = round(float(undervoltage_trip_v) * 1e3)
        self.lock = threading.RLock()
        self.error_register = 0  # 0x1001 (CiA 301): set by a fault, cleared by its reset
        # canopen's NmtSlave would start a periodic-send thread on a 0x1017
        # write; the heartbeat here is tick()'s.
        self.local._write_callbacks.remove(self.local.nmt.on_write)
        self.local.add_write_callback(self._on_sdo_write)
        self.local.add_read_callback(self._on_sdo_read)
        self.network[self.node_id] = self.local
        self.axes = [_Axis(self, a) for a in range(axes)]
        od = self.local.object_dictionary
        for a in self.axes:
            self._set(a.obj(0x6076), rated_torque_mnm)
            if supported_modes is not None:
                self._set(a.obj(0x6502), supported_modes)
            self.set_velocity_unit(velocity_unit, a.axis)
        self._set(0x1017, boot_heartbeat_ms)
        del od
        self.silent = False
        self.refuse_mapping = False
        self.tx_frames = 0
        self.tx_dropped = 0
        self.rx_frames = 0
        self.emcy_sent = 0
        self.syncs = 0
        self._sync_count = 0
        self._tpdo_due: list[int] = []
        self._pending_rpdo: dict[int, bytes] = {}
        self._hb_next = 0.0
        self._master_hb_at: float | None = None
        self._sync_at: float | None = None
        self._threaded = False
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._notifier: can.Notifier | None = None
        self._subscribed: list[int] = []
        self._master_id: int | None = None
        self._applying_sync = False  # synchronous RPDOs: the SYNC updates the torque
        # event-driven TPDOs (254/255) and type 0: pdo number -> (sent at, data)
        self._tpdo_sent: dict[int, tuple[float, bytes]] = {}
        self.network.subscribe(codec.COB_SYNC, self._on_sync)

    # -- object dictionary helpers --------------------------------------------------
    def has(self, index: int) -> bool:
        return index in self.local.object_dictionary

    def _var(self, index: int, sub: int = 0) -> Any:
        obj = self.local.object_dictionary[index]
        return obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[sub]

    def _set(self, index: int, value: int, sub: int = 0) -> None:
        self._cache.clear()
        self._tables.clear()
        self.local.data_store.setdefault(index, {})[sub] = self._var(index, sub).encode_raw(value)

    def _get(self, index: int, sub: int = 0) -> int:
        return int(self._var(index, sub).decode_raw(self.local.get_data(index, sub)))

    def cached_int(self, index: int, sub: int = 0) -> int:
        """An object's value, decoded once per SDO write (the SYNC path reads
        the PDO tables and the torque scale every cycle)."""
        key = (index, sub)
        v = self._cache.get(key)
        if v is None:
            v = self._cache[key] = self._get(index, sub)
        return v

    def set_velocity_unit(self, unit: str | int, axis: int = 0) -> None:
        """0x606C of ``axis`` in ``unit`` from now: a slipd name ("rpm",
        "0.001rpm", ..., "increments_per_s": 0x60A9 absent) or a raw 0x60A9."""
        idx = codec.axis_index(0x60A9, axis)
        if unit == codec.INCREMENTS_PER_S:
            self.absent.add(idx)
            return
        code = unit if isinstance(unit, int) else codec.VELOCITY_UNIT_CODES[unit]
        self.absent.discard(idx)
        self._set(idx, code)

    def set_dc_link_voltage(self, volts: float) -> None:
        """DC link circuit voltage 0x6079 from now [V] (the next TPDO or read)."""
        with self.lock:
            self._set(0x6079, max(0, min(0xFFFFFFFF, round(float(volts) * 1e3))))

    def _live(self, index: int, sub: int = 0) -> int | None:
        """The drive's own value of ``index`` (None: the stored one): what an
        SDO read and a TPDO both report."""
        if index == 0x1001:
            return self.error_register
        a = self._axis_of(index)
        return a.value(index) if a is not None and sub == 0 else None

    def _on_sdo_read(self, index: int, subindex: int, od: Any) -> int | None:
        if index in self.absent:
            raise SdoAbortedError(0x06020000)
        with self.lock:
            return self._live(index, subindex)

    def _on_sdo_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        """Every write, SDO and RPDO alike (canopen's LocalNode.set_data):
        checked as a drive checks it (raising refuses it), stored, then acted
        on."""
        if index in self.absent:
            raise SdoAbortedError(0x06020000)
        if index in self.refuse_write:
            raise SdoAbortedError(self.refuse_write[index])
        with self.lock:
            self._check_write(index, subindex, data)
            # Stored here, under the lock, so that nothing decodes the old
            # value in between (canopen stores the same bytes after this).
            self.local.data_store.setdefault(index, {})[subindex] = bytes(data)
            self._cache.pop((index, subindex), None)
            if 0x1400 <= index < 0x1C00:
                self._tables.clear()
                if index < 0x1600 and subindex in (1, 2):
                    self.refresh_subscriptions()  # a new COB-ID applies at once
            a = self._axis_of(index)
            if a is None:
                return
            base = index - a.off
            value = int(od.decode_raw(data)) if base in (0x6040, 0x6071, 0x60B2, 0x6060) else 0
            if a.written(base, value) and not self._applying_sync:
                a.update_torque()  # an SDO or asynchronous RPDO acts on receipt

    def _check_write(self, index: int, subindex: int, data: bytes) -> None:
        if 0x1600 <= index < 0x1800 or 0x1A00 <= index < 0x1C00:
            if subindex == 0:
                total = 0
                for s in range(1, int.from_bytes(data, "little") + 1):
                    try:
                        total += self._get(index, s) & 0xFF
                    except SdoAbortedError:
                        raise SdoAbortedError(0x06040041) from None
                if total > 64:
                    raise SdoAbortedError(0x06040042)
            else:
                entry = int.from_bytes(data, "little")
                if entry:
                    obj, sub = entry >> 16, (entry >> 8) & 0xFF
                    if self.refuse_mapping or not self.has(obj) or \
                            not getattr(self._var(obj, sub), "pdo_mappable", False):
                        raise SdoAbortedError(0x06040041)
        for a in self.axes:
            if index == a.obj(0x6060):
                mode = int.from_bytes(data, "little", signed=True)
                bit = codec.SUPPORTED_MODE_BIT.get(OpMode(mode)) if mode in \
                    OpMode._value2member_map_ else None
                if bit is None or not self._get(a.obj(0x6502)) >> bit & 1:
                    raise SdoAbortedError(0x06090030)

    # -- lifecycle --------------------------------------------------------------------
    def start(self, *, threaded: bool = True, deliver: bool = True) -> VirtualCia402Node:
        """Boot-up message, then pre-operational. ``threaded``: a thread
        ticks, and (``deliver``) a Notifier of its own delivers frames (else
        the caller delivers and ticks: lockstep)."""
        self._threaded = threaded
        now = self._clock()
        self._hb_next = now
        # Boot-up message, then pre-operational, set directly: canopen's
        # NmtSlave would start its periodic-send heartbeat thread on this
        # transition (the heartbeat is tick()'s, on the caller's clock).
        self._send(codec.COB_HEARTBEAT + self.node_id, b"\x00")
        self.local.nmt._state = codec.NMT_PRE_OPERATIONAL
        if threaded:
            if deliver:
                self._notifier = can.Notifier(self.bus, self.network.listeners, 0.1)
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=f"vcia402-{self.node_id}",
                                            daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self._notifier is not None:
            self._notifier.stop(1.0)
            self._notifier = None

    def _run(self) -> None:
        while not self._stop.wait(_TICK_S):
            try:
                self.tick(self._clock())
            except Exception:  # noqa: BLE001 - a virtual device logs and goes on
                log.exception("virtual CiA 402 node %d tick failed", self.node_id)

    # -- frames -----------------------------------------------------------------------
    def _send(self, can_id: int, data: bytes) -> None:
        if self.silent:
            self.tx_dropped += 1
            return
        try:
            self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
            self.tx_frames += 1
        except (can.CanError, OSError):
            self.tx_dropped += 1

    def _mapping(self, map_index: int) -> list[tuple[int, int, int]]:
        found = self._tables.get(map_index)
        if found is not None:
            return found  # type: ignore[no-any-return]
        n = self._get(map_index, 0)
        out = []
        for s in range(1, n + 1):
            e = self._get(map_index, s)
            out.append((e >> 16, (e >> 8) & 0xFF, e & 0xFF))
        self._tables[map_index] = out
        return out

    def _pdo_table(self, comm_base: int) -> list[tuple[int, int, int]]:
        """(pdo number 0-based, COB-ID, transmission type) of the valid PDOs."""
        found = self._tables.get(comm_base)
        if found is not None:
            return found  # type: ignore[no-any-return]
        self._tables[comm_base] = out = self._read_pdo_table(comm_base)
        return out

    def _read_pdo_table(self, comm_base: int) -> list[tuple[int, int, int]]:
        out = []
        for i in range(4):
            idx = comm_base + i
            if not self.has(idx):
                continue
            cob = self._get(idx, 1)
            if cob & 0x80000000:
                continue
            out.append((i, cob & 0x7FF, self._get(idx, 2)))
        return out

    def _axis_of(self, index: int) -> _Axis | None:
        for a in self.axes:
            if 0x6000 + a.off <= index < 0x6800 + a.off:
                return a
        return None

    def refresh_subscriptions(self) -> None:
        """Listen on the RPDO COB-IDs as configured now (after SDO writes)."""
        for cob in self._subscribed:
            self.network.unsubscribe(cob, self._on_rpdo)
        self._subscribed = []
        for _, cob, _ in self._pdo_table(0x1400):
            self.network.subscribe(cob, self._on_rpdo)
            self._subscribed.append(cob)

    def _on_rpdo(self, can_id: int, data: bytes, timestamp: float) -> None:
        with self.lock:
            self.rx_frames += 1
            if self.local.nmt._state != codec.NMT_OPERATIONAL:
                return
            for i, cob, trans in self._pdo_table(0x1400):
                if cob == can_id:
                    if trans <= 240:
                        self._pending_rpdo[i] = bytes(data)
                    else:
                        self._apply_rpdo(i, bytes(data))

    def _apply_rpdo(self, i: int, data: bytes) -> None:
        """Write each mapped object through the object dictionary, as an SDO
        write would (the same checks and actions)."""
        mapping = self._mapping(0x1600 + i)
        if sum(length for _, _, length in mapping) > 8 * len(data):
            return  # CiA 301: a too short RPDO is not processed
        bit = 0
        raw = int.from_bytes(data, "little")
        for index, sub, length in mapping:
            value = (raw >> bit) & ((1 << length) - 1)
            bit += length
            if index < 0x1000:
                continue  # a dummy entry (CiA 301: data types as place holders)
            try:
                self.local.set_data(index, sub, value.to_bytes((length + 7) // 8, "little"))
            except SdoAbortedError:
                continue  # a value the drive refuses (a mode it lacks): that object unchanged

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        with self.lock:
            self.syncs += 1
            self._sync_at = self._clock()
            if self.local.nmt._state != codec.NMT_OPERATIONAL:
                return
            pending, self._pending_rpdo = self._pending_rpdo, {}
            self._applying_sync = True
            try:
                for i, data_ in sorted(pending.items()):
                    self._apply_rpdo(i, data_)
            finally:
                self._applying_sync = False
            for a in self.axes:
                a.update_torque()
            self._sync_count += 1
            # 1-240: every n-th SYNC; 0: at a SYNC, if the data changed
            due = [i for i, _, trans in self._pdo_table(0x1800)
                   if trans == 0 or (trans <= 240 and self._sync_count % trans == 0)]
            if self._threaded:
                self._send_tpdos(due)
            else:
                self._tpdo_due = due

    def _tpdo_data(self, i: int) -> bytes | None:
        """TPDO ``i``'s data now (None: nothing mapped)."""
        raw = 0
        bit = 0
        for index, sub, length in self._mapping(0x1A00 + i):
            value = self._live(index, sub)
            if value is None:
                value = self.cached_int(index, sub)
            raw |= (value & ((1 << length) - 1)) << bit
            bit += length
        return raw.to_bytes((bit + 7) // 8, "little") if bit else None

    def _send_tpdos(self, due: list[int]) -> None:
        table = {i: (cob, trans) for i, cob, trans in self._pdo_table(0x1800)}
        for i in due:
            cob, trans = table[i]
            data = self._tpdo_data(i)
            if data is None:
                continue
            if trans == 0:
                last = self._tpdo_sent.get(i)
                if last is not None and last[1] == data:
                    continue
                self._tpdo_sent[i] = (self._clock(), data)
            self._send(cob, data)

    def _comm_ms(self, index: int, sub: int) -> int:
        return self.cached_int(index, sub) if self._has_sub(index, sub) else 0

    def _has_sub(self, index: int, sub: int) -> bool:
        obj = self.local.object_dictionary.get(index) if self.has(index) else None
        return obj is not None and not isinstance(obj, canopen.objectdictionary.ODVariable) \
            and sub in obj

    def _send_event_tpdos(self, now: float) -> None:
        """Transmission types 254/255 (CiA 301 event-driven): sent when the
        data changes, no sooner than the inhibit time (sub 3, 100 us) after
        the last one, and at the latest when the event timer (sub 5, ms)
        runs out since the last one."""
        for i, cob, trans in self._pdo_table(0x1800):
            if trans < 254:
                continue
            data = self._tpdo_data(i)
            if data is None:
                continue
            comm = 0x1800 + i
            last = self._tpdo_sent.get(i)
            if last is not None:
                since = now - last[0] + 1e-9
                timer_s = self._comm_ms(comm, 5) * 1e-3
                if data == last[1] and not (timer_s and since >= timer_s):
                    continue
                if since < self._comm_ms(comm, 3) * 1e-4:
                    continue
            self._tpdo_sent[i] = (now, data)
            self._send(cob, data)

    # -- the robot's side -------------------------------------------------------------
    def set_feedback(self, axis: int, pos_rev: float, vel_rev_s: float) -> None:
        """Motor-side position [rev] and velocity [rev/s] of ``axis``."""
        a = self.axes[axis]
        a.pos_rev, a.vel_rev_s = float(pos_rev), float(vel_rev_s)

    def torque_command(self, axis: int) -> float:
        """Motor torque [N m] ``axis`` applies in the next plant step."""
        return self.axes[axis].torque_nm

    def tick(self, now: float) -> None:
        """After a plant step: due TPDOs (the new feedback), heartbeat,
        the host's heartbeat and SYNC monitoring, the stop ramps."""
        with self.lock:
            if self.local.nmt._state == 0:
                # reset (NMT 0x81/0x82): the boot-up message, then the node
                # enters pre-operational by itself (CiA 301); canopen's
                # NmtSlave sends neither on a received reset command
                self._send(codec.COB_HEARTBEAT + self.node_id, b"\x00")
                self.local.nmt._state = codec.NMT_PRE_OPERATIONAL
                for a in self.axes:
                    a.state = DriveState.SWITCH_ON_DISABLED
                    a.error_code = 0
                    a.update_torque()
                self.error_register = 0
            due, self._tpdo_due = self._tpdo_due, []
            if due:
                self._send_tpdos(due)
            if self.local.nmt._state == codec.NMT_OPERATIONAL:
                for a in self.axes:
                    if a.state is DriveState.OPERATION_ENABLED and \
                            a.mode == OpMode.PROFILE_TORQUE:
                        a.update_torque()  # the torque slope runs on the drive's clock
                self._send_event_tpdos(now)
            elif self._tpdo_sent:
                self._tpdo_sent.clear()  # sent again at once when operational again
            hb_ms = self.cached_int(0x1017)
            if hb_ms > 0 and now >= self._hb_next:
                self._send(codec.COB_HEARTBEAT + self.node_id,
                           bytes([self.local.nmt._state & 0x7F]))
                self._hb_next = now + hb_ms * 1e-3 - 1e-9
            self._monitor(now)
            for a in self.axes:
                if a.state in (DriveState.QUICK_STOP_ACTIVE, DriveState.FAULT_REACTION_ACTIVE):
                    a.update_torque()

    def _monitor(self, now: float) -> None:
        consumer = self.cached_int(0x1016, 1) if self.has(0x1016) else 0
        master, limit_ms = consumer >> 16 & 0x7F, consumer & 0xFFFF
        if master and limit_ms and master != self._master_id:
            if self._master_id is not None:
                self.network.unsubscribe(codec.COB_HEARTBEAT + self._master_id,
                                         self._on_master_hb)
            self._master_id = master
            self.network.subscribe(codec.COB_HEARTBEAT + master, self._on_master_hb)
        enabled = any(a.state in (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE)
                      for a in self.axes)
        if not enabled:
            return
        if self.has(0x6079) and self.cached_int(0x6079) < self.undervoltage_trip_mv:
            self.fault(0x3220, f"DC link at {self.cached_int(0x6079) * 1e-3:.2f} V, under the "
                       f"{self.undervoltage_trip_mv * 1e-3:g} V trip")
            return
        if master and limit_ms and self._master_hb_at is not None and \
                now - self._master_hb_at > limit_ms * 1e-3:
            self.fault(0x8130, f"host heartbeat 0x{0x700 + master:03X} lost for "
                       f"{(now - self._master_hb_at) * 1e3:.0f} ms")
            return
        period_us = self.cached_int(0x1006) if self.has(0x1006) else 0
        if period_us and self._sync_at is not None:
            limit = max(_SYNC_TIMEOUT_MIN_S, _SYNC_TIMEOUT_PERIODS * period_us * 1e-6,
                        limit_ms * 1e-3)
            if now - self._sync_at > limit:
                self.fault(0x8700, f"no SYNC for {(now - self._sync_at) * 1e3:.0f} ms")

    def _on_master_hb(self, can_id: int, data: bytes, timestamp: float) -> None:
        self._master_hb_at = self._clock()

    # -- fault injection ------------------------------------------------------------
    def send_emcy(self, code: int, register: int | None = None) -> None:
        """An EMCY frame: ``code`` and the error register (None: 0x1001's)."""
        self.emcy_sent += 1
        if self.silent:
            self.tx_dropped += 1
            return
        self.local.emcy.send(code, self.error_register if register is None else register)
        self.tx_frames += 1

    def on_fault_reset(self) -> None:
        """An axis left FAULT: with none left, 0x1001 clears and the EMCY
        "error reset" (0x0000) with the new register goes out (CiA 301)."""
        if any(a.state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE)
               for a in self.axes):
            return
        self.error_register = 0
        self.send_emcy(0x0000)

    def fault(self, code: int, reason: str, axis: int | None = None) -> None:
        """The drive faults: EMCY ``code``, fault reaction (0x605E) on
        ``axis`` (None: every axis)."""
        with self.lock:
            targets = self.axes if axis is None else [self.axes[axis]]
            if all(a.state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE)
                   for a in targets):
                return
            for a in targets:
                a.raise_fault(reason, code)
                a.update_torque()
            self.error_register |= error_register_bits(code)
            self.send_emcy(code)

    def emcy_storm(self, n: int, code: int = 0x1000) -> None:
        """``n`` EMCY frames now (a drive babbling), without faulting."""
        for _ in range(int(n)):
            self.send_emcy(code, 0x01)

    def force_statusword(self, axis: int, value: int | None) -> None:
        self.axes[axis].forced_statusword = value

    def set_silent(self, silent: bool = True) -> None:
        """No frame out, no SDO answered (a node unplugged); still obeys."""
        self.silent = bool(silent)
        if silent:
            try:
                self.network.unsubscribe(self.local.sdo.rx_cobid, self.local.sdo.on_request)
            except (KeyError, ValueError):
                pass
        elif self.local.sdo.on_request not in self.network.subscribers.get(
                self.local.sdo.rx_cobid, []):
            self.network.subscribe(self.local.sdo.rx_cobid, self.local.sdo.on_request)

    def state(self, axis: int = 0) -> AxisState:
        a = self.axes[axis]
        return AxisState(
            node_id=self.node_id, axis=axis, drive_state=a.state, statusword=a.statusword(),
            controlword=a.controlword, mode=a.mode, target_permille=a.target_permille,
            torque_command_nm=a.torque_nm,
            axis_state=8 if a.state is DriveState.OPERATION_ENABLED else 1,
            tx_frames=self.tx_frames, tx_dropped=self.tx_dropped, rx_frames=self.rx_frames,
            emcy_sent=self.emcy_sent, fault_reason=a.fault_reason)


class VirtualCia402Axis:
    """One axis of a node, with the methods the virtual robot and the
    shared tests use on a drive (torque_command, set_feedback, state, ...)."""

    def __init__(self, node: VirtualCia402Node, axis: int) -> None:
        self.node = node
        self.axis = axis
        self.node_id = node.node_id

    def torque_command(self) -> float:
        return self.node.torque_command(self.axis)

    def set_feedback(self, pos_rev: float, vel_rev_s: float) -> None:
        self.node.set_feedback(self.axis, pos_rev, vel_rev_s)

    def state(self) -> AxisState:
        return self.node.state(self.axis)

    def set_silent(self, silent: bool = True) -> None:
        self.node.set_silent(silent)

    def force_error(self, code: int) -> None:
        self.node.fault(int(code), f"injected EMCY 0x{int(code):04X}", self.axis)

    def set_bus_voltage(self, volts: float) -> None:
        """The node's DC link voltage (both axes of a dual-channel node: one
        link), as VirtualODrive.set_bus_voltage."""
        self.node.set_dc_link_voltage(volts)


__all__ = ["AxisState", "VirtualCia402Axis", "VirtualCia402Node", "error_register_bits"]
