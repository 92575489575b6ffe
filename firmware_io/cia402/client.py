"""A CiA 402 drive axis as a slipd :class:`~firmware_io.drivers.WheelDriver`,
on the ``canopen`` library.

Start-up (:meth:`Cia402Axis.configure`, SDO, never in the loop thread; the
supervisor runs it when it opens and again at a start request if it had
failed): NMT pre-operational; device type 0x1000 must be CiA 402; supported
modes 0x6502 give cyclic synchronous torque (10) or, lacking it, profile
torque (4), and a drive with neither is refused; the SI unit velocity
0x60A9 read and judged (see Units, below); modes of operation 0x6060
written and its display 0x6061 read back; in profile torque, the torque
slope 0x6087 from the loop's torque rate limit (:func:`torque_slope`);
max torque 0x6072 from the configuration; quick stop option 0x605A and fault reaction option 0x605E
(the drive brakes by itself if the host dies); interpolation period 0x60C2
and communication cycle period 0x1006 from the loop rate; producer
heartbeat 0x1017 and the consumer time 0x1016 on the host's heartbeat; the
PDO mapping (RPDO: controlword 0x6040, target torque 0x6071 [, torque offset
0x60B2]; TPDO a: statusword 0x6041, velocity 0x606C, torque 0x6077; TPDO b:
position 0x6064, mode display 0x6061), each transmission type 1 (every
SYNC), and where the node has a TPDO to spare the DC link voltage 0x6079
in one of its own every few SYNCs (:meth:`Cia402Node.plan_dc_link`); NMT
operational. Every write is read back; an SDO abort is reported
with its code (CiA 301 text).

Cyclic (the loop's thread, no SDO): the TPDOs, the heartbeat and EMCY are
decoded in C++ by a drive link (firmware_io.cia402.link) with the mapping
configured here, and read from it: the daemon's link of both wheels
(:meth:`Cia402Axis.attach_link`), or until then the axis's own link, fed
from canopen's listener (:class:`firmware_io.cia402.link.NetworkFeed`).
Either is stamped with the loop's clock (lockstep: the SimClock).
The RPDO (:meth:`set_wheel_torque`, or the link's write with
:meth:`link_command`'s controlword) carries the
controlword that moves the 402 state machine one transition towards
operation enabled (armed) or ready to switch on (disarmed), and the target
torque in per mille of the rated torque 0x6076 (0 unless operation is
enabled). The SYNC after the RPDOs is the network's (end of cycle).

Units: torque N m (wheel side at the API, motor side on the wire via
``gear_ratio``), position increments per motor revolution
``counts_per_rev``, angles rad, speeds m/s. Velocity actual value 0x606C
in ``velocity_unit``: position increments/s, or the (fractions of) rpm a
drive with user units reports (its SI unit velocity 0x60A9, see
:data:`firmware_io.cia402.codec.VELOCITY_UNIT_CODES`); ``from_drive``
reads 0x60A9 at configuration (SDO, never in the loop) and refuses an
encoding slipd does not know. A configured unit that contradicts what the
drive's 0x60A9 says is refused too (CiA 402-2: 0x606C is in the drive's
velocity units), where the drive has the object.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from firmware_io.cia402 import codec
from firmware_io.cia402.codec import DriveState, OpMode, axis_index
from firmware_io.cia402.network import Cia402Network
from firmware_io.cia402.od import (
    DC_LINK,
    OPTIONAL_AXIS,
    SHIPPED_EDS,
    EdsError,
    load_od,
    missing_objects,
    pdo_numbers,
)
from firmware_io.drivers import DriverState, DriveStatus, WheelDriver

_TWO_PI = 2.0 * math.pi
# a motor this slow has ended its quick-stop ramp [rev/s] (0.05 rev/s: 2.5 mm/s
# at a 0.0625 m wheel through 20:1)
_AT_REST_MOTOR_REV_S = 0.05
# A 0x6079 reading above this is not a DC link voltage (a 400 V AC drive's
# link runs at 560-800 V; 0xFFFFFFFF is a common "not available"): ignored,
# counted and said, never taken for a voltage.
DC_LINK_MAX_MV = 1_000_000

# fault codes (slipd.safety.FaultCode values; firmware_io does not import slipd)
FAULT_HEARTBEAT = 20
FAULT_FEEDBACK = 21
FAULT_DRIVE = 22
FAULT_LEFT_ENABLED = 24
FAULT_SYNC_MISSED = 27
FAULT_EMCY_STORM = 60
FAULT_STATUSWORD = 61
FAULT_NMT_STATE = 62
FAULT_NOT_FOLLOWING = 63


FROM_DRIVE = "from_drive"  # Cia402Settings.velocity_unit: read 0x60A9 at configuration
_KNOWN_UNITS = ", ".join(f"{n} 0x{c:08X}" for n, c in codec.VELOCITY_UNIT_CODES.items())


class Cia402ConfigError(RuntimeError):
    """Start-up configuration of a drive failed (one line: node, object, why)."""


@dataclass(frozen=True)
class Cia402Settings:
    """What the client configures in a drive (SI units)."""

    cycle_period_s: float = 0.001          # SYNC period = the loop's
    heartbeat_period_s: float = 0.1        # the drive's producer heartbeat 0x1017
    heartbeat_timeout_s: float = 0.35      # host's consumer time for it
    master_node_id: int = 0x7F             # the host's heartbeat id
    drive_consumer_timeout_s: float = 0.2  # the drive's 0x1016 on the host's heartbeat
    counts_per_rev: int = 8192             # position increments per motor revolution
    max_torque_nm: float = 1.0             # motor side -> 0x6072
    quick_stop_option: int = 2             # 0x605A: quick stop ramp, then switch on disabled
    fault_reaction_option: int = 2         # 0x605E: quick stop ramp, then fault
    torque_offset: bool = False            # map 0x60B2 into the RPDO
    sync_miss_limit: int = 3               # SYNCs without the TPDO answer -> fault
    following_miss_limit: int = 5          # TPDOs in CST with bit 12 clear -> fault
    emcy_storm_per_s: int = 20             # EMCY frames in one second -> storm fault
    position_every_sync: int = 1           # transmission type of the position TPDO
    velocity_unit: str = codec.INCREMENTS_PER_S  # of 0x606C; or rpm.., or FROM_DRIVE
    torque_rate_nm_per_s: float = 20.0     # motor side -> 0x6087 in profile torque (mode 4)
    # A quick stop (estop, category 0 fault) the drive holds in quick stop
    # active (0x605A 5-8, or a ramp that does not end): disable voltage once
    # the motor is at rest, or after this at the latest
    quick_stop_max_s: float = 5.0


class Cia402Node:
    """What two axes of one node share: the canopen RemoteNode, the node's
    heartbeat and EMCY as received (stamped with the host's clock)."""

    def __init__(self, net: Cia402Network, node_id: int, eds: str | Path | None, axes: int,
                 clock: Callable[[], float]) -> None:
        if not 1 <= int(node_id) <= 127:
            raise ValueError(f"CANopen node id must be 1..127, got {node_id!r}")
        self.node_id = int(node_id)
        self.eds_path = Path(eds) if eds is not None else SHIPPED_EDS[2 if axes > 1 else 1]
        self.od = load_od(self.eds_path, self.node_id)
        self.net = net
        self._clock = clock
        self.node = net.node(self.node_id, self.od)
        # DC link voltage (plan_dc_link; off until planned)
        self._dc_link: tuple[float, float] | None = None  # (V, when) last taken
        self.dc_link_every = 0
        self.dc_link_poll_s = 0.0
        self.dc_link_required = False
        self.dc_link_owner = 0
        self.dc_link_index: int | None = None
        self.dc_link_tpdo: int | None = None
        self.dc_link_cob: int | None = None
        self.dc_link_available = True   # False: configuration found the drive lacks it
        self.dc_link_rejected = 0       # absurd readings ignored
        self.dc_link_rejected_streak = 0  # ... since the last voltage
        self.dc_link_rejected_mv = 0
        self.dc_link_error = ""         # the last SDO read's failure ("" when it answers)
        self.emcy_storm_at: float | None = None
        self._configured = False
        self._reboots = 0
        # Heartbeat, EMCY and the DC link TPDO are kept by each axis's drive
        # link (attach_link): axis -> (link, its wheel). The lowest axis's is
        # read; the boot-up count this node has judged, the DC reading taken.
        self._links: dict[int, tuple[Any, int]] = {}
        self._boot_link: Any | None = None
        self._boot_ups_seen = 0
        self._dc_taken_at: float | None = None
        # When slipd last commanded NMT operational: a heartbeat older than
        # that says nothing about the state now (NMT has no confirmation;
        # the next heartbeat is the confirmation).
        self.started_at: float | None = None

    # -- the drive link ---------------------------------------------------------------
    def attach_link(self, link: Any, wheel: int) -> None:
        """Read this node's heartbeat, EMCY and DC link TPDO from ``link``
        (slipd_core.Cia402Link, whose wheel ``wheel`` is one of its axes)
        for that axis from now on."""
        if link.nodes[wheel] != self.node_id:
            raise ValueError(f"link wheel {wheel} is node {link.nodes[wheel]}, not {self.node_id}")
        self._links[int(link.axes[wheel])] = (link, int(wheel))
        link, wheel = self._links[min(self._links)]
        if link is not self._boot_link:
            self._boot_link = link
            self._boot_ups_seen = link.raw(wheel)["boot_ups"]

    def _raw(self) -> dict[str, Any] | None:
        if not self._links:
            return None
        link, wheel = self._links[min(self._links)]
        return link.raw(wheel)  # type: ignore[no-any-return]

    def _judge_boot_ups(self) -> None:
        # A boot-up heartbeat while configured: the node reset and lost what
        # slipd configured (unless it stored it).
        raw = self._raw()
        if raw is None:
            return
        boots = raw["boot_ups"]
        if boots != self._boot_ups_seen:
            self._boot_ups_seen = boots
            if self._configured:
                self._configured = False
                self._reboots += 1

    def _take_link_dc(self) -> None:
        owner = self._links.get(self.dc_link_owner)
        if owner is None or self.dc_link_cob is None:
            return
        raw = owner[0].raw(owner[1])
        at = raw["dc_at"]
        if at is not None and at != self._dc_taken_at:
            self._dc_taken_at = at
            self.take_dc_link_mv(raw["dc_link_mv"], at)

    @property
    def hb_at(self) -> float | None:
        raw = self._raw()
        return None if raw is None else raw["hb_at"]

    @property
    def nmt_state(self) -> int:
        raw = self._raw()
        return -1 if raw is None else int(raw["nmt_state"])

    @property
    def emcy(self) -> tuple[float, int, int] | None:
        """The latched EMCY (when, code, error register) or None."""
        raw = self._raw()
        if raw is None or raw["emcy_at"] is None:
            return None
        return raw["emcy_at"], raw["emcy_code"], raw["emcy_register"]

    @property
    def emcy_count(self) -> int:
        raw = self._raw()
        return 0 if raw is None else int(raw["emcy_count"])

    @property
    def configured(self) -> bool:
        self._judge_boot_ups()
        return self._configured

    @configured.setter
    def configured(self, value: bool) -> None:
        self._judge_boot_ups()
        self._configured = bool(value)

    @property
    def reboots(self) -> int:
        self._judge_boot_ups()
        return self._reboots

    def emcy_rate(self) -> int:
        """EMCY frames within the last second."""
        if not self._links:
            return 0
        link, wheel = self._links[min(self._links)]
        return int(link.emcy_rate(wheel, self._clock()))

    def clear(self) -> None:
        self.emcy_storm_at = None
        for link, wheel in self._links.values():
            link.clear_emcy(wheel)

    # -- DC link circuit voltage 0x6079 ---------------------------------------------
    # CiA 402-2: UNSIGNED32 in mV, read only, TPDO-mappable; a device object
    # (one DC link for the node's axes: Beckhoff AX8000 "6079 DC link circuit
    # voltage (Device)"). It feeds drives.undervoltage_fault_v and status.
    #
    # Carried by a synchronous TPDO of its own, every ``every`` SYNCs
    # (transmission type 1-240, CiA 301), where the node has a predefined TPDO
    # (1-4) its axes leave free: a one-axis node's TPDO 3. That is how CANopen
    # masters carry monitoring values: process data in PDOs, SDO for
    # parameters. A periodic SDO read costs two 8-byte frames for a 4-byte
    # value, holds the node's one SDO server channel (CiA 301's default) that
    # `slipd drives`, a vendor tool or slipd's own reconfiguration then
    # collide with, and waits an unbounded time in a thread for its answer; the
    # PDO is one frame, blocks nothing, and arrives in the loop's drain with
    # the other feedback, stamped on the loop's clock. A dual-channel node's
    # four predefined TPDOs all carry its axes' feedback (TPDO 5 and up have
    # no predefined COB-ID slipd could take without knowing the rest of the
    # network), or an EDS may not mark 0x6079 mappable: then the voltage is
    # read over SDO every ``poll_period_s`` from the supervisor's
    # housekeeping thread (slipd.cia402_drives), never from the loop's.
    def plan_dc_link(self, used_axes: list[int], every: int, poll_period_s: float,
                     required: bool) -> None:
        """How this node's 0x6079 reaches slipd (see above). ``every`` 0:
        health reporting off. ``required``: drives.undervoltage_fault_v is
        set, so a node without 0x6079 cannot be configured."""
        od = self.od
        self.dc_link_owner = min(used_axes)   # the axis that configures it
        self.dc_link_required = bool(required) and every > 0
        self.dc_link_every = int(every)
        self.dc_link_poll_s = float(poll_period_s)
        self.dc_link_tpdo = self.dc_link_cob = None
        self.dc_link_index = next((i for i in (DC_LINK, *(axis_index(DC_LINK, a)
                                                           for a in used_axes)) if i in od), None)
        if not every or self.dc_link_index is None:
            return
        taken = {n for a in used_axes for n in pdo_numbers(a)[1]}
        free = [n for n in range(1, 5) if n not in taken and 0x1800 + n - 1 in od
                and 0x1A00 + n - 1 in od]
        if free and getattr(od[self.dc_link_index], "pdo_mappable", False):
            self.dc_link_tpdo = free[0]
            self.dc_link_cob = codec.COB_TPDO[free[0] - 1] + self.node_id

    @property
    def dc_link(self) -> tuple[float, float] | None:
        """The last DC link voltage taken: (V, when) or None."""
        self._take_link_dc()
        return self._dc_link

    @property
    def dc_link_by_sdo(self) -> bool:
        return bool(self.dc_link_every and self.dc_link_available and self.dc_link_index
                    is not None and self.dc_link_tpdo is None)

    def dc_link_source(self) -> str:
        """How the voltage comes, for status: ``TPDO 3 (0x381) every 100 SYNCs``."""
        if not self.dc_link_every:
            return "off"
        if self.dc_link_index is None:
            return "none (no 0x6079 in the EDS)"
        if not self.dc_link_available:
            return "none (the drive did not give 0x6079)"
        if self.dc_link_tpdo is not None:
            return (f"TPDO {self.dc_link_tpdo} (0x{self.dc_link_cob:03X}) every "
                    f"{self.dc_link_every} SYNCs")
        return f"SDO every {self.dc_link_poll_s:g} s (no free TPDO)"

    def take_dc_link_mv(self, mv: int, at: float | None = None) -> bool:
        """A 0x6079 reading: stored (volts, when: ``at``, else now) unless
        absurd (counted)."""
        if not 0 <= mv <= DC_LINK_MAX_MV:
            self.dc_link_rejected += 1
            self.dc_link_rejected_streak += 1
            self.dc_link_rejected_mv = int(mv)
            return False
        self.dc_link_rejected_streak = 0
        self._dc_link = (mv * 1e-3, self._clock() if at is None else at)
        return True


class Cia402Axis(WheelDriver):
    """One wheel on axis ``axis`` (0 or 1) of CiA 402 node ``node``."""

    def __init__(self, node: Cia402Node, axis: int, gear_ratio: float, wheel_radius_m: float,
                 *, direction: int = 1, settings: Cia402Settings | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if axis not in (0, 1):
            raise ValueError(f"axis must be 0 or 1, got {axis!r}")
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction!r}")
        self.node = node
        self.axis = int(axis)
        self.node_id = node.node_id
        self.gear_ratio = float(gear_ratio)
        self.wheel_radius_m = float(wheel_radius_m)
        self.direction = int(direction)
        self.settings = s = settings or Cia402Settings()
        self._clock = clock
        if s.velocity_unit not in (*codec.VELOCITY_UNITS, FROM_DRIVE):
            raise ValueError(f"velocity_unit must be one of {', '.join(codec.VELOCITY_UNITS)} "
                             f"or {FROM_DRIVE}, got {s.velocity_unit!r}")
        # 0x606C's unit and motor rev/s per unit of it; from_drive: known once
        # configured (NaN speeds until then; nothing arms unconfigured)
        self.velocity_unit: str | None = None if s.velocity_unit == FROM_DRIVE \
            else s.velocity_unit
        self._rev_s_per_vel = math.nan if self.velocity_unit is None \
            else codec.rev_s_per_unit(self.velocity_unit, s.counts_per_rev)
        missing = missing_objects(node.od, self.axis)
        if s.torque_offset and axis_index(0x60B2, self.axis) not in node.od:
            missing.append(f"0x{axis_index(0x60B2, self.axis):04X} torque offset")
        if missing:
            raise EdsError(f"EDS {node.eds_path} lacks what slipd needs for node "
                           f"{self.node_id} axis {self.axis}: {', '.join(missing)}")
        self.rpdo_no, self.tpdo_nos = pdo_numbers(self.axis)
        self.rpdo_cob = codec.COB_RPDO[self.rpdo_no - 1] + self.node_id
        self.tpdo_cobs = tuple(codec.COB_TPDO[n - 1] + self.node_id for n in self.tpdo_nos)
        # configured at start-up
        self.mode: OpMode | None = None
        self.torque_slope: int | None = None  # 0x6087 as written (profile torque only)
        self.rated_torque_nm = math.nan
        self.config_error = ""
        self.warnings: list[str] = []
        self.reboots_handled = 0  # node reboots the supervisor reconfigured after
        # what the node sent, decoded by the drive link this axis reads
        self._link: Any = None
        self._wheel = 0
        self._feed: Any | None = None  # the network listener feeding the link
        # commanded
        self._want_enabled = False
        self._estop = False
        self._estop_at: float | None = None  # when the quick stop was commanded
        self._reset_phase = 0      # fault reset: 1 = bit 7 low sent next, 2 = rising edge
        self._enabled_seen = False  # operation enabled since the last arm()
        self._armed_at: float | None = None
        self.controlword = codec.CW_DISABLE_VOLTAGE
        self.torque_command_nm = 0.0
        self.last_command_at: float | None = None
        net = node.net
        net.before_sync.append(self._before_sync)
        self._sent_this_cycle = False
        # Until the daemon's link of both wheels takes it (attach_link), the
        # axis's own: its node's frames decoded there, fed from canopen's
        # listener. The link's other wheel is the node's other axis, unmapped.
        from firmware_io.cia402.link import own_link

        link, self._feed = own_link(self)
        self.attach_link(link, 0)

    # -- start-up (SDO) ------------------------------------------------------------
    def _where(self) -> str:
        return f"node {self.node_id}" + (f" axis {self.axis}" if self.axis else "")

    def _sdo(self, index: int, sub: int | None = None) -> Any:
        var = self.node.node.sdo[index]
        return var if sub is None else var[sub]

    @contextlib.contextmanager
    def _sdo_errors(self, aborted: str, silent: str) -> Iterator[None]:
        """SDO failures as one-line Cia402ConfigError: an abort with its code's
        meaning after ``aborted``, no answer with ``silent`` in brackets."""
        try:
            yield
        except SdoAbortedError as exc:
            raise Cia402ConfigError(f"{self._where()}: {aborted}: "
                                    f"{codec.describe_abort(exc.code)}") from None
        except SdoCommunicationError as exc:
            raise Cia402ConfigError(f"{self._where()} did not answer ({silent}: {exc})") from None

    def _read(self, index: int, what: str, sub: int | None = None) -> int:
        with self._sdo_errors(f"reading 0x{index:04X} {what}",
                              f"SDO read of 0x{index:04X} {what}"):
            return int(self._sdo(index, sub).raw)

    def _write(self, index: int, value: int, what: str, sub: int | None = None,
               verify: bool = True) -> None:
        name = f"0x{index:04X}" + (f":{sub:02X}" if sub is not None else "")
        with self._sdo_errors(f"writing {name} {what} = {value}", f"SDO write of {name} {what}"):
            self._sdo(index, sub).raw = int(value)
        if verify:
            got = self._read(index, what, sub)
            if got != int(value):
                raise Cia402ConfigError(f"{self._where()}: {name} {what} written {value}, "
                                        f"read back {got}")

    def _has(self, index: int) -> bool:
        return index in self.node.od

    def configure(self) -> None:
        """Configure the drive over SDO (see the module docstring). Raises
        Cia402ConfigError with one line; sets ``config_error`` too."""
        try:
            self._configure()
            self.config_error = ""
        except Cia402ConfigError as exc:
            self.config_error = str(exc)
            raise

    def _configure(self) -> None:
        s = self.settings
        n = self.node
        ax = self.axis
        self.warnings = []
        n.net.nmt(self.node_id, "PRE-OPERATIONAL")
        dev = self._read(0x1000, "device type")
        if dev & 0xFFFF != 402:
            raise Cia402ConfigError(f"{self._where()}: device type 0x{dev:08X} is not a CiA 402 "
                                    f"drive (profile {dev & 0xFFFF}, want 402)")
        modes = self._read(axis_index(0x6502, ax), "supported drive modes")
        mode = codec.torque_mode(modes)
        if mode is None:
            have = ", ".join(m.name.lower() for m in codec.supported_modes(modes)) or "none"
            raise Cia402ConfigError(f"{self._where()} offers no torque mode: supported drive "
                                    f"modes 0x{modes:08X} ({have}); slipd needs cyclic "
                                    "synchronous torque (10) or profile torque (4)")
        # Read before anything is written: a unit slipd refuses changes nothing.
        unit = self._velocity_unit()
        self._check_dc_link()
        rated_mnm = self._read(axis_index(0x6076, ax), "motor rated torque")
        if rated_mnm <= 0:
            raise Cia402ConfigError(f"{self._where()}: motor rated torque 0x6076 is "
                                    f"{rated_mnm} mN m; the torque scale needs it > 0")
        self.rated_torque_nm = rated_mnm * 1e-3
        self._write(axis_index(0x6071, ax), 0, "target torque")
        self._write(axis_index(0x6060, ax), int(mode), "modes of operation")
        shown = self._read(axis_index(0x6061, ax), "modes of operation display")
        if shown != int(mode):
            raise Cia402ConfigError(f"{self._where()}: modes of operation {int(mode)} written, "
                                    f"the display 0x6061 shows {shown}")
        self.mode = mode
        self.torque_slope = None
        if mode is OpMode.PROFILE_TORQUE:
            # Profile torque ramps the target at the torque slope 0x6087 (CiA
            # 402-2: per mille of rated torque per second, UNSIGNED32; 0
            # turns the ramp off on some drives, e.g. Beckhoff AMP8000's
            # 0x6087, and is never written). A drive's own value may be any
            # ramp (a commissioning tool's slow one lags every command), so
            # slipd sets the loop's rate limit: the RPDO's steps already obey
            # it, and the drive then follows each within the cycle.
            idx = axis_index(0x6087, ax)
            if self._has(idx):
                slope = torque_slope(s.torque_rate_nm_per_s, self.rated_torque_nm)
                self._write(idx, slope, "torque slope [per mille of rated torque per s]")
                self.torque_slope = slope
            else:
                self.warnings.append(f"{self._where()}: EDS has no 0x{idx:04X} torque slope; "
                                     "in profile torque the drive ramps at its own rate")
        permille = min(65535, math.ceil(s.max_torque_nm / self.rated_torque_nm * 1000.0))
        self._write(axis_index(0x6072, ax), permille, "max torque [per mille]")
        for index, value in ((0x605A, s.quick_stop_option), (0x605E, s.fault_reaction_option)):
            idx = axis_index(index, ax)
            if self._has(idx):
                self._write(idx, value, OPTIONAL_AXIS[index])
            else:
                self.warnings.append(f"{self._where()}: EDS has no 0x{idx:04X} "
                                     f"{OPTIONAL_AXIS[index]}; the drive's own reaction stays")
        if s.quick_stop_option == 0:  # CiA 402-2: 0 = disable drive function
            self.warnings.append(f"{self._where()}: quick_stop_option = 0 (0x605A: disable drive "
                                 "function): an estop or a category 0 fault lets the wheels coast")
        if s.torque_offset:
            self._write(axis_index(0x60B2, ax), 0, "torque offset")
        ip = axis_index(0x60C2, ax)
        if self._has(ip):
            value, exp = interpolation_period(s.cycle_period_s)
            self._write(ip, value, "interpolation time period value", sub=1)
            self._write(ip, exp, "interpolation time index", sub=2)
        if self._has(0x1006):
            self._write(0x1006, round(s.cycle_period_s * 1e6), "communication cycle period [us]")
        self._write(0x1017, round(s.heartbeat_period_s * 1e3), "producer heartbeat time [ms]")
        consumer = (s.master_node_id << 16) | round(s.drive_consumer_timeout_s * 1e3)
        self._write(0x1016, consumer, "consumer heartbeat time", sub=1)
        self._map_pdos()
        self.velocity_unit = unit
        self._rev_s_per_vel = codec.rev_s_per_unit(unit, s.counts_per_rev)
        n.net.nmt(self.node_id, "OPERATIONAL")
        n.started_at = self._clock()
        n.configured = True
        # SYNCs before operational were not missed answers
        self._link.clear_sync_count(self._wheel)
        self.hand_over()

    def _velocity_unit(self) -> str:
        """The unit of 0x606C: the configured one, checked against the drive's
        SI unit velocity 0x60A9 where it has one, or (``from_drive``) the one
        0x60A9 gives. One Cia402ConfigError line for a unit it refuses."""
        want = self.settings.velocity_unit
        idx = axis_index(0x60A9, self.axis)
        fix = ("set [drives] velocity_unit to the unit of 0x606C (" +
               ", ".join(codec.VELOCITY_UNITS) + ")")
        if not self._has(idx):
            if want == FROM_DRIVE:
                raise Cia402ConfigError(f"{self._where()}: velocity_unit = from_drive, but the "
                                        f"EDS {self.node.eds_path.name} has no 0x{idx:04X} SI "
                                        f"unit velocity; {fix}")
            return want
        try:
            code: int | None = int(self._sdo(idx).raw)
        except SdoAbortedError as exc:
            if want == FROM_DRIVE:
                raise Cia402ConfigError(f"{self._where()}: velocity_unit = from_drive, but "
                                        f"reading 0x{idx:04X} SI unit velocity: "
                                        f"{codec.describe_abort(exc.code)}; {fix}") from None
            code = None  # listed in the EDS, absent in the drive: the configured unit stands
        except SdoCommunicationError as exc:
            raise Cia402ConfigError(f"{self._where()} did not answer (SDO read of 0x{idx:04X} "
                                    f"SI unit velocity: {exc})") from None
        if code is None:
            return want
        name = codec.velocity_unit_name(code)
        shown = codec.describe_si_unit(code)
        if want == FROM_DRIVE:
            if name is None:
                raise Cia402ConfigError(f"{self._where()}: SI unit velocity 0x{idx:04X} is "
                                        f"{shown}, not an encoding slipd knows ({_KNOWN_UNITS}); "
                                        f"{fix}")
            return name
        if name is not None and name != want:
            raise Cia402ConfigError(f"{self._where()}: [drives] velocity_unit = {want}, but the "
                                    f"drive's SI unit velocity 0x{idx:04X} is {shown}: its "
                                    f"velocity 0x606C is in {name}; set velocity_unit = "
                                    f"\"{name}\" or \"from_drive\"")
        if name is None:
            self.warnings.append(f"{self._where()}: SI unit velocity 0x{idx:04X} is {shown}, "
                                 f"which slipd does not know; 0x606C taken in {want} as "
                                 "configured")
        return want

    def _check_dc_link(self) -> None:
        """The node's 0x6079 read once (its owner axis): present, answering
        and sane, or refused when drives.undervoltage_fault_v needs it."""
        n = self.node
        if not n.dc_link_every or self.axis != n.dc_link_owner:
            return
        n.dc_link_available = True
        idx = n.dc_link_index
        if idx is None:
            why = f"EDS {n.eds_path.name} has no 0x{DC_LINK:04X} DC link circuit voltage"
        else:
            try:
                mv = int(self._sdo(idx).raw)
            except SdoAbortedError as exc:
                why = f"reading 0x{idx:04X} DC link circuit voltage: " \
                      f"{codec.describe_abort(exc.code)}"
            except SdoCommunicationError as exc:
                raise Cia402ConfigError(f"{self._where()} did not answer (SDO read of "
                                        f"0x{idx:04X} DC link circuit voltage: {exc})") from None
            else:
                if n.take_dc_link_mv(mv):
                    return
                why = _absurd_dc_link(idx, mv)
        n.dc_link_available = False
        if n.dc_link_required:
            raise Cia402ConfigError(f"{self._where()}: {why}; drives.undervoltage_fault_v cannot "
                                    "be checked: set it to 0 (the drive's own undervoltage trip "
                                    "stays, EMCY 0x3220)")
        self.warnings.append(f"{self._where()}: {why}: no bus voltage is reported for it")

    def read_dc_link(self) -> float:
        """DC link circuit voltage 0x6079 over SDO (configuration, or the
        supervisor's housekeeping for a node without a TPDO for it; never the
        loop). Returns volts; Cia402ConfigError (one line) on an abort, no
        answer, or an absurd value (which is not stored)."""
        n = self.node
        idx = n.dc_link_index if n.dc_link_index is not None else DC_LINK
        mv = self._read(idx, "DC link circuit voltage")
        if not n.take_dc_link_mv(mv):
            raise Cia402ConfigError(f"{self._where()}: {_absurd_dc_link(idx, mv)}")
        return mv * 1e-3

    def _pdo_plan(self) -> list[tuple[int, int, list[int], int, str]]:
        """(number, COB-ID, objects, transmission type, "RPDO"/"TPDO") of
        the PDOs this axis maps."""
        s = self.settings
        ax = self.axis
        rpdo = [axis_index(0x6040, ax), axis_index(0x6071, ax)]
        if s.torque_offset:
            rpdo.append(axis_index(0x60B2, ax))
        plan = [
            (self.rpdo_no, self.rpdo_cob, rpdo, 1, "RPDO"),
            (self.tpdo_nos[0], self.tpdo_cobs[0],
             [axis_index(0x6041, ax), axis_index(0x606C, ax), axis_index(0x6077, ax)], 1, "TPDO"),
            (self.tpdo_nos[1], self.tpdo_cobs[1],
             [axis_index(0x6064, ax), axis_index(0x6061, ax)], s.position_every_sync, "TPDO"),
        ]
        n = self.node
        if n.dc_link_tpdo is not None and n.dc_link_available and ax == n.dc_link_owner:
            # the node's DC link voltage, at a low rate (see Cia402Node.plan_dc_link)
            plan.append((n.dc_link_tpdo, n.dc_link_cob, [n.dc_link_index], n.dc_link_every,
                         "TPDO"))
        return plan

    def _map_pdos(self) -> None:
        node = self.node.node
        for no, cob, objects, trans, kind in self._pdo_plan():
            m = node.rpdo[no] if kind == "RPDO" else node.tpdo[no]
            m.clear()
            for index in objects:
                if m.add_variable(index) is None:  # canopen only logs a missing object
                    raise Cia402ConfigError(f"{self._where()}: 0x{index:04X} cannot be mapped "
                                            f"into {kind} {no} (not in the EDS)")
            m.cob_id = cob
            m.trans_type = trans
            m.enabled = True
            objs = ", ".join(f"0x{i:04X}" for i in objects)
            try:
                m.save()
                count = int(m.map_array[0].raw)
            except SdoAbortedError as exc:
                raise Cia402ConfigError(f"{self._where()} refused the {kind} {no} mapping "
                                        f"({objs}): {codec.describe_abort(exc.code)}") from None
            except SdoCommunicationError as exc:
                raise Cia402ConfigError(f"{self._where()} did not answer while mapping {kind} "
                                        f"{no}: {exc}") from None
            if count != len(objects):
                raise Cia402ConfigError(f"{self._where()}: {kind} {no} maps {count} objects "
                                        f"after writing {len(objects)} ({objs})")
            if kind == "TPDO":
                # The drive link decodes it (stamped with the loop's clock);
                # canopen's map callback would only duplicate the work.
                try:
                    self.node.net.network.unsubscribe(cob, m.on_message)
                except (KeyError, ValueError):
                    pass

    def _follow_watch(self) -> bool:
        # statuswords with bit 12 clear count only in CST while enabled
        return self.mode is OpMode.CYCLIC_SYNC_TORQUE and self._want_enabled

    def _update_follow_watch(self) -> None:
        self._link.set_follow_watch(self._wheel, self._follow_watch())

    # -- the drive link ---------------------------------------------------------------
    def attach_link(self, link: Any, wheel: int) -> None:
        """Take the cyclic feedback from ``link`` (slipd_core.Cia402Link,
        wheel 0 left / 1 right) from now on: its TPDOs, the node's heartbeat
        and EMCY are kept by the link and read from it when asked; the
        mapping and units are handed over now and after each configuration.
        The axis's own link and its feed are dropped (what they held with it)."""
        if link.nodes[wheel] != self.node_id or link.axes[wheel] != self.axis:
            raise ValueError(f"link wheel {wheel} is node {link.nodes[wheel]} axis "
                             f"{link.axes[wheel]}, not {self.node_id} axis {self.axis}")
        if self._link is not None and link is not self._link:
            self.set_feed(None)
        self._link, self._wheel = link, int(wheel)
        self.node.attach_link(link, wheel)
        self.hand_over()

    def set_feed(self, feed: Any | None) -> None:
        """What feeds this axis's link from now on: a network listener
        (:class:`firmware_io.cia402.link.NetworkFeed`, closed with the axis)
        or None (the loop's poller does)."""
        if self._feed is not None and self._feed is not feed:
            self._feed.close()
        self._feed = feed

    def hand_over(self) -> None:
        """Give the link this axis's units and PDO mapping: as canopen holds
        it once configured (what was written and read back), else the one
        configuration will write."""
        from firmware_io.cia402.link import od_entries, pdo_entries

        link, w = self._link, self._wheel
        s = self.settings
        link.set_units(w, float(s.counts_per_rev), self._rev_s_per_vel, self.rated_torque_nm)
        remote = self.node.node
        configured = self.mode is not None
        link.clear_tpdos(w)
        for no, cob, objects, _trans, kind in self._pdo_plan():
            if kind == "RPDO":
                m = remote.rpdo[no]
                link.set_rpdo(w, cob, pdo_entries(m) if configured and m.map else
                              od_entries(self.node.od, objects))
            else:
                m = remote.tpdo[no]
                link.add_tpdo(w, cob, pdo_entries(m) if configured and m.map else
                              od_entries(self.node.od, objects))
        self._update_follow_watch()

    def link_command(self, wheel_nm: float) -> tuple[int, bool]:
        """This period's controlword and whether the RPDO carries the torque
        (the link encodes it); the state machine's bookkeeping as a send."""
        cw, enabled = self._next_command(float(wheel_nm))
        self._sent_this_cycle = True
        self.controlword = cw
        self.last_command_at = self._clock()
        return cw, enabled

    def note_link_sent(self) -> None:
        """The link sent this axis's RPDO: the torque it carries, at the wheel."""
        link = self._link
        self.torque_command_nm = link.last_motor_torque_nm[self._wheel] * self.gear_ratio * \
            self.direction

    # -- received (what the link decoded) ----------------------------------------------
    @property
    def statusword(self) -> int:
        return int(self._link.statusword(self._wheel)[0])

    @property
    def sw_at(self) -> float | None:
        return self._link.statusword(self._wheel)[1]  # type: ignore[no-any-return]

    def _rx(self, key: str) -> Any:
        return self._link.raw(self._wheel)[key]

    @property
    def vel_raw(self) -> int:
        """0x606C as sent, in ``velocity_unit``."""
        return int(self._rx("velocity"))

    @property
    def pos_counts(self) -> int:
        return int(self._rx("position_counts"))

    @property
    def torque_permille(self) -> int:
        return int(self._rx("torque_permille"))

    @property
    def mode_display(self) -> int:
        return int(self._rx("mode_display"))

    @property
    def fb_at(self) -> float | None:
        return self._rx("vel_at")  # type: ignore[no-any-return]

    @property
    def pos_at(self) -> float | None:
        return self._rx("pos_at")  # type: ignore[no-any-return]

    @property
    def malformed(self) -> int:
        return int(self._rx("malformed"))

    @property
    def syncs_unanswered(self) -> int:
        return int(self._rx("syncs_unanswered"))

    @property
    def _not_following(self) -> int:
        return int(self._rx("not_following"))

    def _before_sync(self) -> None:
        # A synchronous RPDO acts at the SYNC: a fault reset needs bit 7 low
        # at one SYNC and high at the next, also while the loop sends nothing;
        # a quick stop held too long is ended the same way.
        if not self._sent_this_cycle and (self._reset_phase or self._quick_stop_over()):
            self._send_command(0.0)
        self._sent_this_cycle = False

    def _quick_stop_over(self) -> bool:
        """A commanded quick stop the drive still holds (quick stop active)
        that should end now: the motor at rest, or quick_stop_max_s passed."""
        if not self._estop or self.controlword == codec.CW_DISABLE_VOLTAGE or \
                self.state is not DriveState.QUICK_STOP_ACTIVE:
            return False
        at_rest = abs(self.vel_raw * self._rev_s_per_vel) < _AT_REST_MOTOR_REV_S
        return at_rest or (self._estop_at is not None and
                           self._clock() - self._estop_at >= self.settings.quick_stop_max_s)

    # -- WheelDriver -----------------------------------------------------------------
    @property
    def state(self) -> DriveState | None:
        return codec.drive_state(self.statusword) if self.sw_at is not None else None

    def arm(self) -> None:
        self._want_enabled = True
        self._estop = False
        self._enabled_seen = False
        self._armed_at = self._clock()
        self._update_follow_watch()

    def disarm(self) -> None:
        self._want_enabled = False
        self._update_follow_watch()
        self._send_command(0.0)

    def estop(self) -> None:
        """Quick stop (controlword 0x02): the drive brakes on its quick-stop
        ramp (0x605A) and leaves operation; latched until clear_faults/arm.
        Where the drive stays in quick stop active (0x605A 5-8), disable
        voltage follows once the motor is at rest, or after
        ``quick_stop_max_s``: a stop never ends with torque on."""
        self._want_enabled = False
        self._update_follow_watch()
        if not self._estop:
            self._estop_at = self._clock()
        self._estop = True
        self._send_command(0.0)
        self.node.net.sync_now()

    def fault_stop(self) -> None:
        """A category 0 stop: the drive's own quick stop (as :meth:`estop`),
        so that the drive brakes the wheel on its ramp before it disables,
        rather than letting the robot coast."""
        self.estop()

    def clear_faults(self) -> None:
        """Fault reset on the next commands (bit 7 low, then its rising edge)
        if the drive is in FAULT; the latched EMCY and storm are forgotten."""
        self.node.clear()
        self._estop = False
        if self.state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
            self._reset_phase = 1

    def set_wheel_torque(self, torque_nm: float) -> None:
        self._send_command(float(torque_nm))

    def _next_command(self, wheel_nm: float) -> tuple[int, bool]:
        """The controlword of the next RPDO and whether it carries the torque
        (the 402 state machine one step; a quick stop and a fault reset as
        latched). ValueError for a torque that is not finite while enabled."""
        state = self.state
        if self._estop:
            cw = codec.CW_DISABLE_VOLTAGE if self.controlword == codec.CW_DISABLE_VOLTAGE or \
                self._quick_stop_over() else codec.CW_QUICK_STOP
        elif self._reset_phase == 1:
            cw, self._reset_phase = codec.CW_DISABLE_VOLTAGE, 2
        elif self._reset_phase == 2:
            cw, self._reset_phase = codec.CW_FAULT_RESET, 0
        elif state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
            cw = codec.CW_DISABLE_VOLTAGE
        else:
            cw = codec.next_command(state, self._want_enabled)
        enabled = self._want_enabled and state is DriveState.OPERATION_ENABLED and not self._estop
        if enabled:
            self._enabled_seen = True
            if not math.isfinite(wheel_nm):
                raise ValueError(f"{self._where()}: torque {wheel_nm!r} N m is not finite")
        return cw, enabled

    def _send_command(self, wheel_nm: float) -> None:
        cw, enabled = self._next_command(wheel_nm)
        link = self._link
        # one RPDO encoder: the link's, with this axis's mapping
        link.set_command(self._wheel, cw, enabled)
        cob, data = link.rpdo_frame(self._wheel, wheel_nm if enabled else 0.0)
        self.node.net.send(cob, data)
        motor = link.last_motor_torque_nm[self._wheel]
        self._sent_this_cycle = True
        self.controlword = cw
        self.torque_command_nm = motor * self.gear_ratio * self.direction if enabled else 0.0
        self.last_command_at = self._clock()

    # -- judgement -----------------------------------------------------------------
    def fault(self) -> tuple[int, str] | None:
        """This drive's own fault, judged from what it sent (the loop asks
        while the drives are powered): (slipd fault code, one line) or None."""
        s = self.settings
        n = self.node
        now = self._clock()
        where = f"CiA 402 {self._where()}"
        if n.emcy_rate() >= s.emcy_storm_per_s:
            if n.emcy_storm_at is None:
                n.emcy_storm_at = now
            last = codec.describe_emcy(n.emcy[1], n.emcy[2]) if n.emcy else "EMCY 0x0000"
            return FAULT_EMCY_STORM, (f"{where}: EMCY storm, {n.emcy_rate()} EMCY frames "
                                      f"within 1 s (limit {s.emcy_storm_per_s}); last {last}")
        if n.emcy is not None:
            _, code, reg = n.emcy
            return FAULT_DRIVE, f"{where} reports {codec.describe_emcy(code, reg)}"
        if self.sw_at is not None:
            st = codec.drive_state(self.statusword)
            if st is None:
                sw = codec.describe_statusword(self.statusword)
                return FAULT_STATUSWORD, (f"{where}: statusword {sw} has a state coding "
                                          "CiA 402 does not define")
            if st in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
                return FAULT_DRIVE, (f"{where}: statusword "
                                     f"{codec.describe_statusword(self.statusword)}")
        if n.hb_at is None or now - n.hb_at > s.heartbeat_timeout_s:
            if self._armed_at is None or now - self._armed_at > s.heartbeat_timeout_s:
                age = "ever" if n.hb_at is None else f"{(now - n.hb_at) * 1e3:.0f} ms"
                return FAULT_HEARTBEAT, (f"{where}: no NMT heartbeat (COB-ID "
                                         f"0x{codec.COB_HEARTBEAT + self.node_id:03X}) for {age} "
                                         f"(consumer time {s.heartbeat_timeout_s * 1e3:.0f} ms)")
        elif n.nmt_state != codec.NMT_OPERATIONAL and \
                (n.started_at is None or n.hb_at >= n.started_at):
            name = codec.NMT_STATES.get(n.nmt_state, f"0x{n.nmt_state:02X}")
            return FAULT_NMT_STATE, (f"{where}: heartbeat reports NMT state {name}, not "
                                     "operational (reset or stopped): its PDOs stopped")
        if self.syncs_unanswered > s.sync_miss_limit:
            return FAULT_SYNC_MISSED, (f"{where}: no TPDO 0x{self.tpdo_cobs[0]:03X} answered the "
                                       f"last {self.syncs_unanswered} SYNCs (limit "
                                       f"{s.sync_miss_limit})")
        if self._not_following > s.following_miss_limit:
            return FAULT_NOT_FOLLOWING, (f"{where}: statusword "
                                         f"{codec.describe_statusword(self.statusword)} bit 12 "
                                         f"clear for {self._not_following} cycles: the drive "
                                         "ignores the target torque")
        if self._enabled_seen and self._want_enabled and \
                codec.drive_state(self.statusword) is not DriveState.OPERATION_ENABLED:
            return FAULT_LEFT_ENABLED, (f"{where} left operation enabled: statusword "
                                        f"{codec.describe_statusword(self.statusword)}")
        return None

    def arm_problem(self) -> str | None:
        """Why this drive cannot be armed now (None: it can)."""
        if self.config_error:
            return self.config_error
        if not self.node.configured or self.mode is None:
            again = " (it rebooted)" if self.node.reboots else ""
            return f"CiA 402 {self._where()} is not configured{again}"
        f = self.fault()
        if f is not None and f[0] != FAULT_LEFT_ENABLED:
            return f[1]
        return None

    def state_name(self) -> str:
        """The 402 state the last statusword codes (status' axis_state_name)."""
        if self.sw_at is None:
            return "no statusword"
        st = codec.drive_state(self.statusword)
        return st.value if st is not None else "undefined state coding"

    def describe_state(self) -> str:
        if self.sw_at is None:
            return "no statusword received"
        return f"statusword {codec.describe_statusword(self.statusword)}, controlword " \
               f"0x{self.controlword:04X}"

    def snapshot(self) -> DriverState:
        now = self._clock()
        k = self.direction * _TWO_PI / (self.settings.counts_per_rev * self.gear_ratio)
        kv = self.direction * _TWO_PI * self._rev_s_per_vel / self.gear_ratio
        have_fb = self.fb_at is not None
        speed = self.vel_raw * kv if have_fb else math.nan
        angle = self.pos_counts * k if self.pos_at is not None else math.nan
        st = self.state
        if st is DriveState.OPERATION_ENABLED and self._want_enabled:
            status = DriveStatus.ARMED
        elif st in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE) or self.node.emcy:
            status = DriveStatus.FAULT
        elif st is None:
            status = DriveStatus.UNKNOWN
        elif self._want_enabled:
            status = DriveStatus.ARMING
        else:
            status = DriveStatus.DISARMED
        emcy = self.node.emcy
        ages = {
            "heartbeat": math.inf if self.sw_at is None else now - self.sw_at,
            "encoder": math.inf if self.fb_at is None else now - self.fb_at,
            "nmt_heartbeat": math.inf if self.node.hb_at is None else now - self.node.hb_at,
            "position": math.inf if self.pos_at is None else now - self.pos_at,
        }
        rated = self.rated_torque_nm
        return DriverState(
            stamp=now, status=status, wheel_angle_rad=angle, wheel_speed_rad_s=speed,
            rim_speed_m_s=speed * self.wheel_radius_m, axis_state=self.statusword,
            errors=0 if emcy is None else emcy[1],
            error_names=() if emcy is None else (codec.describe_emcy(emcy[1], emcy[2]),),
            motor_pos_rev=self.pos_counts / self.settings.counts_per_rev,
            motor_vel_rev_s=self.vel_raw * self._rev_s_per_vel,
            torque_command_nm=self.torque_command_nm,
            torque_estimate_nm=(self.torque_permille * 1e-3 * rated * self.gear_ratio
                                * self.direction) if have_fb else math.nan,
            ages=ages,
            last_command_age_s=math.inf if self.last_command_at is None
            else now - self.last_command_at,
            malformed_frames=self.malformed,
        )

    def close(self) -> None:
        net = self.node.net
        self.set_feed(None)
        if self._before_sync in net.before_sync:
            net.before_sync.remove(self._before_sync)


def _absurd_dc_link(index: int, mv: int) -> str:
    return (f"DC link circuit voltage 0x{index:04X} reads {mv} mV, over "
            f"{DC_LINK_MAX_MV // 1000} V: not a voltage, ignored")


def torque_slope(rate_nm_per_s: float, rated_torque_nm: float) -> int:
    """0x6087 for a motor-side torque rate: per mille of the rated torque
    0x6076 per second, rounded up, within UNSIGNED32 and never 0 (off)."""
    if not (math.isfinite(rate_nm_per_s) and rate_nm_per_s > 0 and rated_torque_nm > 0):
        raise ValueError(f"torque rate {rate_nm_per_s!r} N m/s and rated torque "
                         f"{rated_torque_nm!r} N m must be finite and > 0")
    return max(1, min(0xFFFFFFFF, math.ceil(rate_nm_per_s / rated_torque_nm * 1000.0 - 1e-9)))


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 (value, index) with value * 10^index = ``period_s``, value
    1..255 (CiA 402-2: sub 1 UNSIGNED8, sub 2 INTEGER8 -128..63)."""
    for exp in (-3, -4, -5, -6, -2, -1, 0):
        v = period_s / 10.0 ** exp
        r = round(v)
        if 1 <= r <= 255 and abs(v - r) < 1e-6 * max(1.0, v):
            return r, exp
    raise ValueError(f"cycle period {period_s!r} s has no 0x60C2 representation")


__all__ = ["DC_LINK_MAX_MV", "FROM_DRIVE", "Cia402Axis", "Cia402ConfigError", "Cia402Node",
           "Cia402Settings", "interpolation_period", "torque_slope"]
