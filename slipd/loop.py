"""The fixed-rate control loop: read, estimate, check, control, send.

One thread, timed by the core's absolute-deadline :class:`slipd.RateTimer`
(clock_nanosleep on CLOCK_MONOTONIC to ``loop.spin_us`` before the deadline,
then a busy-wait on the clock to it; GIL released throughout). Each
cycle:

1. drain the CAN bus and the IMU's port (what arrived since the last
   cycle, non-blocking, through firmware_io.poller.BusPoller and
   WitImuClient.poll: the one receiver of each), then read the latest drive
   feedback and IMU state (two ODrive or two CiA 402 axes: the core's drive
   link, firmware_io.link, both wheels in SI units in one call; other
   drives one by one; ``WitImuClient.latest_yaw``); never blocks on a device;
2. check freshness, drive errors and finiteness (faults, see slipd.safety);
3. one call into the C++ core, ``slipd_core.Cycle.step`` (GIL released):
   estimate pose, velocity and slip (the supervisor's
   slipd.estimation.CoreEstimator) and, while the drives are powered, the
   floor's grip under each wheel (slipd.traction, at about 500 Hz, on the
   torque applied over the period that just ended); take the reference: the
   trajectory's reference governor (slipd.governor: time-scaled to the
   estimated grip, waiting for the robot) when ``[governor] enabled``, else
   the precomputed grid row or the velocity-command generator (never
   governed; both computed here, in Python, and handed in); the controller
   (paper Eq. 8-20); torque and torque-rate limits; the tracking, heading
   and weight-norm checks, as a status; the telemetry row;
4. send both wheel torques (which also feeds the drives' watchdogs);
5. turn a failed check into a fault; publish telemetry; one flight
   recorder row.

What the cycle does not do: logging, file or socket I/O, planning, NumPy
array construction. Everything that may take long happens in the thread
that asked for it (the supervisor plans a trajectory or a stop profile and
hands the arrays over through a one-slot mailbox) or in the supervisor's
housekeeping thread (logging of faults and warnings, weight checkpoints).

Garbage collection: the collector is frozen and disabled while the loop runs
(``gc.freeze()`` moves everything alive at start into the permanent
generation, so later collections only walk the few objects created since).
The loop itself runs the young-generation collection in the slack of a cycle
*after* the torques are sent, every ``loop.gc_collect_period_s``, and a
full collection once a minute; the worst durations are in the telemetry.

Real-time scheduling: SCHED_FIFO at ``loop.realtime_priority``, CPU affinity
``loop.cpu_affinity`` (both per thread) and ``mlockall`` where permitted;
what is not granted is reported once as one warning, and the loop runs anyway.

Telemetry is a set of plain attributes on :class:`Telemetry`, written by the
loop thread every cycle and read by other threads without a lock: a reader may
see fields from two adjacent cycles, never a torn float.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import errno
import gc
import math
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_io.cia402.client import Cia402Axis
from firmware_io.clock import Clock
from firmware_io.drivers import DriverState, DriveStatus, WheelDriver
from firmware_io.link import WheelLink, link_for
from firmware_io.odrive.client import ODriveAxis
from firmware_io.odrive.codec import AxisState, ProcedureResult, error_names
from slipd.config import Config
from slipd.estimation import CoreEstimator
from slipd.excitation import Excitation
from slipd.health import HealthMonitor
from slipd.rt_loop import cycle_params
from slipd.safety import (
    BRAKING,
    DRIVING,
    Fault,
    FaultCode,
    State,
    StopCategory,
    can_transition,
    make_fault,
    stop_category,
)
from slipd_core import (
    CYCLE_COLUMNS,
    CYCLE_STATUS,
    CYCLE_WIDTH,
    FEEDBACK_COLUMNS,
    FEEDBACK_WIDTH,
    Controller,
    Cycle,
    RateTimer,
)
from slipd_core import Estimator as _CoreEstimatorBase

_TWO_PI = 2.0 * math.pi
_CLOSED_LOOP = int(AxisState.CLOSED_LOOP_CONTROL)
_AT_REST_MPS = 0.02
# A robot that stands moves again once it has left its place by this much
# (odometry): a standing robot is rocked and nudged (the virtual robot's
# 0.2 N m wheel disturbance rocks it by +-2 cm at up to 0.04 m/s) without
# going anywhere; a robot that rolls on leaves 5 cm within a fraction of a
# second.
_LEAVE_PLACE_M = 0.05
_LEAVE_PLACE_RAD = 0.1
_MAX_SETTLE_S = 3.0
# This many position fixes gated in a row: localisation is lost (at 6 sigma
# two in a row are not noise), and no stop ends "at rest" while it is.
LOST_GATED_IN_ROW = 2
_FULL_GC_PERIOD_S = 60.0
_GRAVITY_MPS2 = 9.80665
# How long a Get_Error answer is waited for after an unexpected axis state
# (the fault is raised at once; the answer is added to its reason).
_DISARM_QUERY_S = 0.2
# State as a number for the flight recorder (its columns are float64).
_STATE_CODES = {st: float(i) for i, st in enumerate(State)}
# The Cycle's telemetry row (slipd_core.CYCLE_COLUMNS) and status codes.
_COL = {name: off for name, off, _ in CYCLE_COLUMNS}
_ST_OK = CYCLE_STATUS["OK"]
_ST_REJECTED = CYCLE_STATUS["CONTROLLER_REJECTED_INPUT"]
_ST_TRACKING = CYCLE_STATUS["TRACKING_ERROR"]
_ST_HEADING = CYCLE_STATUS["HEADING_ERROR"]
_ST_WEIGHT = CYCLE_STATUS["WEIGHT_NORM"]
_ST_NAMES = {code: name for name, code in CYCLE_STATUS.items()}
_FIXES_COL = _COL["fixes_used"]
# The drive link's feedback row (slipd_core.FEEDBACK_COLUMNS).
_FB = {name: i for i, name in enumerate(FEEDBACK_COLUMNS)}
_FB_RIM, _FB_STATE, _FB_ERROR = _FB["rim_mps"], _FB["axis_state"], _FB["axis_error"]
_FB_PROCEDURE, _FB_ACTIVE, _FB_DISARM = (_FB["procedure_result"], _FB["active_errors"],
                                         _FB["disarm_reason"])
_FB_HB_AT, _FB_ENC_AT, _FB_ERR_AT = _FB["hb_at_s"], _FB["enc_at_s"], _FB["err_at_s"]
_FB_HB_AGE, _FB_ENC_AGE = _FB["hb_age_s"], _FB["enc_age_s"]
# CiA 402 statusword: bits 0-3, 5, 6 code the state; operation enabled
_SW_STATE_MASK, _SW_OPERATION_ENABLED = 0x006F, 0x0027
_BODY_SPEED_COL = _COL["body_speed_tr"]
# The controller's StepStatus, as the bindings word it (Controller.step_scalars).
_STEP_REASONS = {
    1: "measurement contains NaN or infinite values; step not taken",
    2: "reference contains NaN or infinite values; step not taken",
    3: "dt must be finite and > 0 s; step not taken",
}


# -- plans handed to the loop ---------------------------------------------------

@dataclass
class TrajectoryPlan:
    """A reference precomputed on the loop's time grid (rows: x, y, theta, v, w,
    dv, dw; see slipd.trajectory.REF_COLUMNS) plus the path arc length per row,
    which the stop planner needs."""

    grid: np.ndarray          # (N, 7)
    s_m: np.ndarray           # (N,)
    path: Any                 # slipd.trajectory.Path (for stop planning)
    decel_mps2: float
    spec: dict[str, Any]
    duration_s: float
    # slipd.governor.CoreGovernor built for this plan (None: the grid is
    # replayed as planned). Governed, the reference comes from it every
    # cycle, and a stop brakes the governed reference (the grid and any
    # StopPlan grid are not used).
    governor: Any = None


@dataclass
class StopPlan:
    """Deceleration along the path from grid row ``start_index`` to rest
    (``grid`` None in velocity mode: the generator ramps down itself)."""

    grid: np.ndarray | None
    start_index: int


@dataclass
class VelocityCommand:
    v_mps: float
    w_radps: float
    timeout_s: float          # 0 = none
    t_s: float                # monotonic time it was given


class PathBrake:
    """A reference that brakes along ``path`` from arc length ``s_m`` at
    ``v_mps`` to rest at ``decel_mps2``: one scalar path evaluation a period.
    A category 1 fault of an ungoverned plan brakes with it; it is built in
    the loop thread, where no grid may be planned."""

    __slots__ = ("path", "s_m", "v_mps", "decel_mps2")

    def __init__(self, path: Any, s_m: float, v_mps: float, decel_mps2: float) -> None:
        self.path = path
        self.s_m = min(max(float(s_m), 0.0), float(path.length_m))
        self.v_mps = max(0.0, float(v_mps))
        self.decel_mps2 = float(decel_mps2)

    def step(self, dt_s: float, ref: list[float]) -> bool:
        """Advance one period of ``dt_s``; write the reference row (x, y,
        theta, v, w, dv, dw) into ``ref``; True once at rest."""
        v0 = self.v_mps
        v1 = max(v0 - self.decel_mps2 * dt_s, 0.0)
        end = float(self.path.length_m)
        s1 = self.s_m + 0.5 * (v0 + v1) * dt_s
        if s1 >= end:  # the path ends first: rest at its end
            s1, v1 = end, 0.0
        self.s_m, self.v_mps = s1, v1
        x, y, th, kappa, dkappa = self.path.evaluate(s1)
        acc = (v1 - v0) / dt_s
        ref[0], ref[1], ref[2], ref[3] = x, y, th, v1
        ref[4], ref[5], ref[6] = kappa * v1, acc, dkappa * v1 * v1 + kappa * acc
        return v1 == 0.0


# -- drive reading -----------------------------------------------------------

class DriveReader:
    """Latest feedback of one wheel drive, in the loop's terms.

    Two ODrive or two CiA 402 axes are read through the core's drive link
    (LinkFeedback: one call for both wheels, store_link); an ODrive axis on
    its own through ``latest_feedback()``; other :class:`WheelDriver`
    implementations through ``snapshot()``.
    """

    __slots__ = ("driver", "name", "node", "_fast", "_cia402", "_scale", "rim_mps", "hb_age_s",
                 "enc_age_s", "axis_state", "errors", "hb_at", "enc_at", "procedure_result",
                 "err_at", "active_errors", "disarm_reason", "fault")

    def __init__(self, driver: WheelDriver, name: str) -> None:
        self.driver = driver
        self.name = name
        self.node = getattr(driver, "node_id", -1)
        self._fast = isinstance(driver, ODriveAxis)
        self._cia402 = isinstance(driver, Cia402Axis)
        if self._fast:
            d: ODriveAxis = driver  # type: ignore[assignment]
            self._scale = d.direction * _TWO_PI / d.gear_ratio * d.wheel_radius_m
        else:
            self._scale = 1.0
        self.rim_mps = math.nan
        self.hb_age_s = math.inf
        self.enc_age_s = math.inf
        self.axis_state = 0
        self.errors = 0
        self.hb_at: float | None = None
        self.enc_at: float | None = None
        self.procedure_result = 0
        # The latest Get_Error answer (ODrive only): when, and its two words.
        self.err_at: float | None = None
        self.active_errors = 0
        self.disarm_reason = 0
        # A driver that judges its own faults (CiA 402: EMCY, statusword,
        # NMT heartbeat, SYNC answers): fault() -> (FaultCode value, text) | None.
        self.fault: Callable[[], tuple[int, str] | None] | None = \
            None if self._fast else getattr(driver, "fault", None)

    def state_text(self) -> str:
        """The drive's state for a message (ODrive: the axis state's name)."""
        describe = getattr(self.driver, "describe_state", None)
        return describe() if describe is not None else _axis_state_name(self.axis_state)

    def read(self) -> None:
        if self._fast:
            self._store(*self.driver.latest_feedback())  # type: ignore[attr-defined]
        else:
            self._read_generic()

    def _store(self, stamp: float, hb: Any, enc: Any, err: Any, hb_at: float | None,
               enc_at: float | None, err_at: float | None) -> None:
        self.hb_at, self.enc_at = hb_at, enc_at
        self.hb_age_s = math.inf if hb_at is None else stamp - hb_at
        self.enc_age_s = math.inf if enc_at is None else stamp - enc_at
        self.rim_mps = math.nan if enc is None else enc.vel_rev_s * self._scale
        if hb is not None:
            self.axis_state = int(hb.axis_state)
            self.errors = int(hb.axis_error)
            self.procedure_result = int(hb.procedure_result)
        if err is not None and err_at is not None:
            if err_at != self.err_at:
                self.err_at = err_at
                self.active_errors = int(err.active_errors)
                self.disarm_reason = int(err.disarm_reason)
            if hb_at is None or err_at > hb_at:
                self.errors = self.active_errors

    def store_link(self, r: list[float]) -> None:
        """This wheel's row of the drive link's feedback (slipd_core.FEEDBACK_COLUMNS)."""
        if self._cia402:
            self._store_cia402(r)
            return
        hb_at, enc_at, err_at = r[_FB_HB_AT], r[_FB_ENC_AT], r[_FB_ERR_AT]
        self.hb_at = None if hb_at != hb_at else hb_at
        self.enc_at = None if enc_at != enc_at else enc_at
        self.hb_age_s = r[_FB_HB_AGE]
        self.enc_age_s = r[_FB_ENC_AGE]
        self.rim_mps = r[_FB_RIM]
        if hb_at == hb_at:
            self.axis_state = int(r[_FB_STATE])
            self.errors = int(r[_FB_ERROR])
            self.procedure_result = int(r[_FB_PROCEDURE])
        if err_at == err_at:
            if err_at != self.err_at:
                self.err_at = err_at
                self.active_errors = int(r[_FB_ACTIVE])
                self.disarm_reason = int(r[_FB_DISARM])
            if hb_at != hb_at or err_at > hb_at:
                self.errors = self.active_errors

    def _store_cia402(self, r: list[float]) -> None:
        # A CiA 402 row: the statusword's TPDO is the sign of life, the
        # velocity's the encoder; armed (operation enabled and wanted) reads
        # as an ODrive's closed loop; the latched EMCY code is the error.
        hb_at, enc_at = r[_FB_HB_AT], r[_FB_ENC_AT]
        self.hb_at = None if hb_at != hb_at else hb_at
        self.enc_at = None if enc_at != enc_at else enc_at
        self.hb_age_s = r[_FB_HB_AGE]
        self.enc_age_s = r[_FB_ENC_AGE]
        self.rim_mps = r[_FB_RIM]
        sw = int(r[_FB_STATE])
        armed = hb_at == hb_at and sw & _SW_STATE_MASK == _SW_OPERATION_ENABLED and \
            self.driver._want_enabled  # type: ignore[attr-defined]
        self.axis_state = _CLOSED_LOOP if armed else sw
        self.errors = int(r[_FB_ERROR])

    def _read_generic(self) -> None:
        s: DriverState = self.driver.snapshot()
        self.rim_mps = s.rim_speed_m_s
        self.hb_age_s = s.ages.get("heartbeat", math.inf)
        self.enc_age_s = s.ages.get("encoder", math.inf)
        self.hb_at = None if math.isinf(self.hb_age_s) else s.stamp - self.hb_age_s
        self.enc_at = None if math.isinf(self.enc_age_s) else s.stamp - self.enc_age_s
        self.axis_state = _CLOSED_LOOP if s.status is DriveStatus.ARMED else s.axis_state
        self.errors = s.errors

    def describe(self) -> str:
        return f"{self.name} drive (node {self.node})"


class LinkFeedback:
    """Both wheels' feedback from the core's drive link: one call into the
    core and one list per period (a caller-owned row, no allocation in C++)."""

    __slots__ = ("_buf", "_read")

    def __init__(self, link: WheelLink) -> None:
        self._buf = np.zeros((2, FEEDBACK_WIDTH))
        self._read = link.core.read

    def read(self, now: float, left: DriveReader, right: DriveReader) -> None:
        self._read(now, self._buf)
        rows = self._buf.tolist()
        left.store_link(rows[0])
        right.store_link(rows[1])


# -- telemetry ------------------------------------------------------------------

class Telemetry:
    """What the loop publishes each cycle (read lock-free; see module docstring)."""

    __slots__ = (
        "t_s", "cycles", "index", "mode", "x_m", "y_m", "theta_rad", "v_mps", "w_radps",
        "nu_l_mps", "nu_r_mps", "ref_x_m", "ref_y_m", "ref_theta_rad", "ref_v_mps",
        "ref_w_radps", "x_e_m", "y_e_m", "th_e_rad", "tau_l_nm", "tau_r_nm",
        "tau_law_l_nm", "tau_law_r_nm", "g_hat_l_nm", "g_hat_r_nm", "weight_norm",
        "saturated", "torque_limited", "slip_l", "slip_r", "slip_mean", "heading_source",
        "imu_age_s", "imu_degraded", "hb_age_l_s", "hb_age_r_s", "enc_age_l_s", "enc_age_r_s",
        "overrun_streak", "overruns", "send_errors", "gc_young_max_us", "gc_full_max_us",
        "gc_collections", "busy_max_us", "busy_sum_s", "command_timed_out", "max_pose_error_m",
        "nu_c_l_mps", "nu_c_r_mps", "state_code",
        "mu_hat_l", "mu_hat_r", "mu_conf_l", "mu_conf_r", "time_scale", "lead_m",
        # The friction the wheels transmit (|F|/N, filtered) and the cycles a
        # wheel was judged sliding since start (counted, so that a reader
        # sampling more slowly than the loop sees every slide): what the
        # traction map is written from.
        "mu_obs_l", "mu_obs_r", "slide_cycles",
        # The drives' health as last polled (slipd.health; NaN: not known).
        "bus_voltage_l_v", "bus_voltage_r_v", "drive_temp_l_c", "drive_temp_r_c",
        # Localisation: fixes gated in a row, jumps of the pose to the fixes.
        "fixes_gated_in_row", "relocalisations",
    )

    def __init__(self) -> None:
        for name in self.__slots__:
            setattr(self, name, 0.0)
        self.mode = "none"
        self.heading_source = "imu"
        self.saturated = False
        self.torque_limited = False
        self.imu_degraded = False
        self.command_timed_out = False
        self.cycles = 0
        self.index = 0
        self.overruns = 0
        self.send_errors = 0
        self.gc_collections = 0
        self.time_scale = 1.0
        self.bus_voltage_l_v = self.bus_voltage_r_v = math.nan
        self.drive_temp_l_c = self.drive_temp_r_c = math.nan

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.__slots__}


# -- the Cycle's limiter and traction estimator, as the supervisor reads them ----

class CycleLimiter:
    """The torque limiter inside the loop's :class:`slipd_core.Cycle`: its
    limit [N m] (set by the health derate and by gains) and whether the last
    period was limited, as the supervisor reads them."""

    __slots__ = ("_cycle",)

    def __init__(self, cycle: Cycle) -> None:
        self._cycle = cycle

    @property
    def tau_max_nm(self) -> float:
        return float(self._cycle.tau_max_nm)

    @tau_max_nm.setter
    def tau_max_nm(self, v: float) -> None:
        self._cycle.tau_max_nm = v

    @property
    def limited(self) -> bool:
        return bool(self._cycle.torque_limited)

    def reset(self) -> None:
        self._cycle.zero_torque()


class CycleTraction:
    """The traction estimator inside the loop's Cycle: ``estimate`` is a copy
    of its current slipd_core.TractionEstimate."""

    __slots__ = ("_cycle",)

    def __init__(self, cycle: Cycle) -> None:
        self._cycle = cycle

    @property
    def estimate(self) -> Any:
        return self._cycle.traction_estimate


# -- real-time setup -------------------------------------------------------------

def apply_realtime(priority: int, cpus: list[int], lock_memory: bool) -> list[str]:
    """Ask for SCHED_FIFO (calling thread), CPU affinity (calling thread) and
    mlockall; returns what was not granted (empty: all granted)."""
    denied: list[str] = []
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            denied.append(f"SCHED_FIFO priority {priority} ({_reason(exc)})")
    if cpus:
        try:
            os.sched_setaffinity(0, set(cpus))
        except (OSError, ValueError, AttributeError) as exc:
            denied.append(f"CPU affinity {sorted(cpus)} ({_reason(exc)})")
    if lock_memory:
        libc_name = ctypes.util.find_library("c")
        try:
            libc = ctypes.CDLL(libc_name or "libc.so.6", use_errno=True)
            mcl_current, mcl_future = 1, 2
            if libc.mlockall(mcl_current | mcl_future) != 0:
                err = ctypes.get_errno()
                denied.append(f"mlockall ({os.strerror(err)})")
        except OSError as exc:
            denied.append(f"mlockall ({_reason(exc)})")
    return denied


def _reason(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or " ".join(str(exc).split()) or type(exc).__name__


# -- the loop -------------------------------------------------------------------

class ControlLoop:
    """Owns the drives while running. All state transitions go through
    :meth:`transition` (thread-safe); commands arrive through :meth:`post`.

    ``on_event(kind, payload)`` is called from the loop thread, rarely, with
    ``kind`` in {"fault", "state", "warning"}: it must only queue (the
    supervisor's housekeeping thread does the logging).
    """

    def __init__(
        self,
        cfg: Config,
        controller: Controller,
        left: WheelDriver,
        right: WheelDriver,
        imu: Any | None,
        estimator: CoreEstimator,
        on_event: Callable[[str, Any], None] | None = None,
        polls: Sequence[Callable[[], int]] = (),
        *,
        clock: Clock = time.monotonic,
        lockstep: bool = False,
        end_of_cycle: Sequence[Callable[[], None]] = (),
    ) -> None:
        self.cfg = cfg
        # Every instant the loop handles comes from this clock: the
        # supervisor's (time.monotonic, or a SimClock in lockstep runs).
        self._clock = clock
        # Lockstep: no thread and no RateTimer; hil.lockstep.Lockstep calls
        # step_lockstep() once per period, after the virtual robot stepped.
        self.lockstep = bool(lockstep)
        self._lockstep_running = False
        # Called at the start of each cycle: drain the CAN bus into the
        # drives' latest feedback (firmware_io.poller.BusPoller.poll), read
        # the IMU's port (WitImuClient.poll); each returns what it took.
        self._polls = tuple(polls)
        # Called at the end of each cycle, after the torques went out: the
        # CiA 402 network's SYNC and heartbeat (firmware_io.cia402.network),
        # which must come every period whatever the state.
        self._end_cycle = tuple(end_of_cycle)
        self.controller = controller
        self.left = DriveReader(left, "left")
        self.right = DriveReader(right, "right")
        self.drivers = (left, right)
        # Two ODrive or two CiA 402 axes: the core's drive link
        # (firmware_io.link) holds their cyclic feedback, read for both
        # wheels in one call per period, and encodes both torques, sent in
        # one system call where the bus allows it ([can] batch_io). Other
        # drives are read and commanded one by one.
        self.link: WheelLink | None = link_for(left, right)
        if self.link is not None and not cfg.can.batch_io:
            self.link.io = None
        self._feedback = None if self.link is None else LinkFeedback(self.link)
        self.imu = imu
        self._imu_fast = callable(getattr(imu, "latest_yaw", None))
        self.estimator = estimator
        if not isinstance(estimator, _CoreEstimatorBase):
            raise TypeError("ControlLoop needs the core estimator (slipd.estimation."
                            f"CoreEstimator), got {type(estimator).__name__}")
        self.on_event = on_event or (lambda kind, payload: None)
        self.rate_hz = cfg.loop.rate_hz
        self.dt_s = 1.0 / self.rate_hz
        self.telemetry = Telemetry()
        # The numeric work of a period is one core call, Cycle.step (GIL
        # released): the estimator above; the floor's grip under each wheel
        # (slipd.traction) while the drives are powered, in every mode, at
        # about 500 Hz (every second cycle at 1 kHz) on the time-weighted mean
        # torque sent since its last update; the plan's governor or the
        # reference row; Controller.step (paper Eq. 8-20); torque and
        # torque-rate limits; the tracking, heading and weight-norm checks
        # (a status the loop turns into a fault). It writes one telemetry row
        # into self._row.
        p = cycle_params(cfg, controller)  # shared with the core's RtLoop (slipd.rt_loop)
        self.cycle = Cycle(controller, estimator, cfg.traction_params(), p)
        self._cycle_step = self.cycle.step
        self._row = np.zeros(CYCLE_WIDTH)
        self._cycle_gov: Any = None  # the governor set on the cycle
        self.traction = CycleTraction(self.cycle)
        self.limiter = CycleLimiter(self.cycle)
        # Bus voltage, temperatures, Iq: one RTR every few cycles, judged when
        # asked (slipd.health): the temperature derate scales the limiter.
        self.health = HealthMonitor(cfg, self.drivers, self.rate_hz)
        self._tau_sent_l = self._tau_sent_r = 0.0
        self._lock = threading.Lock()
        self._state = State.IDLE
        self._fault: Fault | None = None
        self._mailbox: list[Any] = []
        self._stop_evt = threading.Event()
        self._thread: threading.Thread | None = None
        self.realtime_denied: list[str] = []
        self.died: str = ""
        # run state (loop thread only)
        self._plan: TrajectoryPlan | None = None
        self._stop_plan: StopPlan | None = None
        self._vel: VelocityCommand | None = None
        # slipd identify's excitation: the torque comes from it, not the controller
        self._excite: Excitation | None = None
        self._t0 = 0.0
        self._t_arm = 0.0
        # Position fixes the estimator has used (the row's count) and when
        # the count last grew: estimation.fix_timeout_s.
        self._fixes_seen = 0
        self._fix_at = -math.inf
        self._relocs_seen = estimator.relocalisations
        self._rest_since: float | None = None
        self._final_since: float | None = None
        # The traction observer's body speed summed over the cycles since
        # _rest_since, and their count (the at-rest test's mean).
        self._rest_body_sum = 0.0
        self._rest_n = 0
        # The at-rest test's verdict outside a stop: since when it has seen
        # the robot move (None: at rest, or never seen moving), and the
        # speeds it saw last; a category 0 stop's start (its robot coasts).
        self._moving_since: float | None = None
        # Since it last stood: how far its wheels have taken it [m, rad].
        self._place_offset_m = self._place_turn_rad = 0.0
        self._motion = (math.nan, math.nan, math.nan)
        self._coast_t0: float | None = None
        # Torque cut while driving, seen by transition() in any thread:
        # (kind, when, fault), taken by the next cycle (_begin_coast).
        self._coast_pending: tuple[str, float, Fault | None] | None = None
        # RUNNING -> STOPPING because the path has ended (not a stop asked for).
        self._path_end = False
        self._ref = [0.0] * 7
        self._vref = [0.0, 0.0]     # velocity-mode generator (v, w)
        self._send_streak = 0
        self._overrun_streak = 0
        # Braking (STOPPING or FAULT_STOP), loop thread only: when it began,
        # whether the fault stop's reference is set up, its pose error at the
        # start (divergence is measured from there), the ungoverned plan's
        # brake and the deceleration the velocity generator brakes at.
        self._categories = cfg.stop.categories()
        self._brake_t0: float | None = None
        self._fstop_ready = False
        self._fstop_err0_m = 0.0
        self._path_brake: PathBrake | None = None
        self._brake_decel_mps2 = cfg.limits.d_max_mps2
        # The last controlled stop, for status: category, outcome, figures.
        self.last_stop: dict[str, Any] | None = None
        # Get_Error requests sent after an unexpected axis state: (reader, sent at).
        self._disarm_queries: list[tuple[DriveReader, float]] = []
        self._timer: RateTimer | None = None
        # Flight recorder (slipd.recorder.FlightRecorder): fed one row per
        # cycle from this thread, after the torques went out.
        self.recorder: Any | None = None
        # slipd.bus_health.BusHealth (error frames from the bus poller), or None.
        self.bus_health: Any | None = None

    # -- thread control ----------------------------------------------------
    @property
    def alive(self) -> bool:
        if self.lockstep:
            return self._lockstep_running
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        if self.alive:
            return
        self._stop_evt.clear()
        self.died = ""
        if self.lockstep:
            self._lockstep_running = True
            return
        self._thread = threading.Thread(target=self._run, name="slipd-loop", daemon=True)
        self._thread.start()

    def join(self, timeout_s: float = 2.0) -> None:
        self._stop_evt.set()
        self._lockstep_running = False
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def timer_stats(self) -> Any:
        return self._timer.stats() if self._timer is not None else None

    # -- state -------------------------------------------------------------
    @property
    def state(self) -> State:
        return self._state

    @property
    def fault(self) -> Fault | None:
        return self._fault

    @property
    def plan(self) -> TrajectoryPlan | None:
        return self._plan

    def transition(self, dst: State, fault: Fault | None = None) -> bool:
        """Change state if allowed; FAULT and FAULT_STOP latch the fault
        (FAULT after FAULT_STOP keeps the one the stop began with). Returns
        whether the state changed. Entry actions for FAULT are done here,
        in the calling thread, so that torque goes to zero at once."""
        with self._lock:
            src = self._state
            if src is dst or not can_transition(src, dst):
                return False
            self._state = dst
            latched = dst in (State.FAULT, State.FAULT_STOP) and src is not State.FAULT_STOP
            if latched:
                self._fault = fault
            elif dst is State.IDLE:
                self._fault = None
        if dst is State.FAULT:
            # (after a controlled stop the drives were idled where it ended)
            self._zero_and_idle(fault_stop=src is not State.FAULT_STOP)
        if dst in (State.FAULT, State.ESTOP) and src in (State.RUNNING, State.STOPPING) or \
                (src is State.FAULT_STOP and dst is State.ESTOP):
            # category 0: torque cut while driven (FAULT_STOP -> FAULT is the
            # end of a controlled stop, or an escalation, not a new stop)
            with self._lock:
                self._coast_pending = ("estop" if dst is State.ESTOP else "fault",
                                       self._clock(), fault if dst is State.FAULT else None)
        if latched:
            self.on_event("fault", fault)
        self.on_event("state", (src, dst))
        return True

    def raise_fault(self, code: FaultCode, reason: str) -> None:
        """Latch a fault and react by its stop category ([stop],
        slipd.safety.FAULT_GROUPS): category 1 while the robot is under
        control (RUNNING, STOPPING) brakes first (FAULT_STOP); anything else
        idles the drives at once (FAULT). During FAULT_STOP a category 0
        fault escalates the stop; a category 1 one changes nothing (the
        robot is already braking)."""
        fault = make_fault(code, reason, self._clock())
        cat = stop_category(code, self._categories)
        st = self._state
        if st is State.FAULT_STOP:
            if cat is StopCategory.IMMEDIATE:
                self._escalate(fault)
            return
        if cat is StopCategory.CONTROLLED and st in (State.RUNNING, State.STOPPING) and \
                self.transition(State.FAULT_STOP, fault):
            return
        self.transition(State.FAULT, fault)

    def _escalate(self, cause: Fault) -> None:
        """FAULT_STOP -> FAULT at once: torque zero, drives idle. The fault
        the stop began with stays latched, its reason saying what ended it."""
        with self._lock:
            if self._state is not State.FAULT_STOP:
                return
            self._state = State.FAULT
            first = self._fault
            if first is not None:
                self._fault = dataclasses.replace(
                    first, reason=f"{first.reason}; controlled stop escalated to category 0: "
                    f"{cause}")
        self._zero_and_idle(fault_stop=True)
        self._end_brake(f"escalated: {cause}")
        with self._lock:  # the robot coasts from here: last stop goes on as category 0
            self._coast_pending = ("fault", self._clock(), cause)
        self.on_event("fault", cause)
        self.on_event("state", (State.FAULT_STOP, State.FAULT))

    def force_idle(self) -> None:
        """Shutdown only (loop thread stopped): torque zero, drives idle, IDLE
        regardless of the state machine."""
        self._zero_and_idle()
        with self._lock:
            self._state = State.IDLE
            self._plan = self._stop_plan = self._vel = None

    def release_io(self) -> None:
        """Drop the drive link (and its duplicated bus descriptors) before
        the bus closes; later reads and sends go through the drives."""
        link, self.link, self._feedback = self.link, None, None
        if link is not None:
            link.close()

    def post(self, item: Any) -> None:
        """Hand a plan or command to the loop (taken at the next cycle)."""
        with self._lock:
            self._mailbox.append(item)

    def _zero_and_idle(self, fault_stop: bool = False) -> None:
        """Torque zero from the host and the drives idle. ``fault_stop`` (a
        category 0 stop): a drive that can stop itself does (``fault_stop``:
        a CiA 402 node's quick stop, its own ramp, then disabled); the
        others are disarmed and the robot coasts."""
        self.limiter.reset()
        self._tau_sent_l = self._tau_sent_r = 0.0
        # What status shows: the drives get 0 from now on.
        tel = self.telemetry
        tel.tau_l_nm = tel.tau_r_nm = tel.tau_law_l_nm = tel.tau_law_r_nm = 0.0
        link = self.link
        if link is not None:
            try:
                link.write(0.0, 0.0)
            except Exception:  # noqa: BLE001 - each drive's own send below says nothing more
                pass
        for d in self.drivers:
            if link is None:
                try:
                    d.set_wheel_torque(0.0)
                except Exception:  # noqa: BLE001 - a dead bus must not stop the others
                    pass
            try:
                stop = getattr(d, "fault_stop", None) if fault_stop else None
                (stop or d.disarm)()
            except Exception:  # noqa: BLE001
                pass

    # -- loop thread ---------------------------------------------------------
    def _run(self) -> None:
        cfg = self.cfg.loop
        self.realtime_denied = apply_realtime(cfg.realtime_priority, list(cfg.cpu_affinity),
                                              cfg.lock_memory)
        if self.realtime_denied:
            self.on_event("warning", "real-time settings not granted, running without: "
                          + "; ".join(self.realtime_denied))
        # The loop wakes with the GIL released; another thread holding it keeps
        # the loop waiting up to the interpreter's switch interval (5 ms by
        # default, five periods). A short interval bounds that wait.
        sys.setswitchinterval(cfg.switch_interval_s)
        timer = RateTimer(self.dt_s, cfg.spin_us * 1e-6)
        self._timer = timer
        gc.collect()
        gc.freeze()
        gc_was_enabled = gc.isenabled()
        gc.disable()
        tel = self.telemetry
        gc_every = max(1, int(round(cfg.gc_collect_period_s * self.rate_hz)))
        full_every = max(gc_every, int(round(_FULL_GC_PERIOD_S * self.rate_hz)))
        n = 0
        for poll in self._polls:
            # What queued up before the loop (re)started is old: take it all
            # now (bounded), so the first cycle reads the newest data.
            for _ in range(1000):
                if poll() == 0:
                    break
        last = self._clock()
        timer.start()
        try:
            while not self._stop_evt.is_set():
                on_time = timer.wait()
                now = self._clock()
                dt = now - last
                last = now
                # The controller integrates over the real interval, bounded so
                # that a long stall does not become one huge step.
                self._period(now, min(max(dt, 0.5 * self.dt_s), 10.0 * self.dt_s), on_time,
                             interval_s=dt)
                busy = self._clock() - now
                tel.busy_sum_s += busy
                if busy * 1e6 > tel.busy_max_us:
                    tel.busy_max_us = busy * 1e6
                n += 1
                if n % gc_every == 0:
                    # In the slack after the torques went out.
                    g0 = time.perf_counter()
                    full = n % full_every == 0
                    gc.collect(2 if full else 0)
                    us = (time.perf_counter() - g0) * 1e6
                    tel.gc_collections += 1
                    if full:
                        tel.gc_full_max_us = max(tel.gc_full_max_us, us)
                    else:
                        tel.gc_young_max_us = max(tel.gc_young_max_us, us)
        except BaseException as exc:  # noqa: BLE001 - the loop must not die silently
            self._died(exc)
        finally:
            gc.unfreeze()
            if gc_was_enabled:
                gc.enable()

    def step_lockstep(self, on_time: bool = True, late_s: float = 0.0) -> None:
        """Lockstep: one control period at the clock's present instant, with
        the nominal period as dt. What a timer cycle does except timing
        statistics and garbage collection, which depend on the machine, not
        on the run. There is no wall clock to miss a deadline on:
        ``on_time=False`` injects a missed deadline (counted as the timer's
        would be, towards the overrun-streak fault); ``late_s`` > 0 says the
        period came that much late (a stall: the driver has advanced the
        clock by it), towards the stall fault."""
        if not (self.lockstep and self._lockstep_running):
            raise RuntimeError("step_lockstep() needs a started lockstep loop")
        try:
            self._period(self._clock(), self.dt_s, on_time and late_s <= 0.0,
                         interval_s=self.dt_s + max(0.0, late_s))
        except Exception as exc:  # noqa: BLE001 - as the thread: fault, never die silently
            self._lockstep_running = False
            self._died(exc)

    def _period(self, now: float, dt: float, on_time: bool,
                interval_s: float | None = None) -> None:
        """What every period does, timed by RateTimer or by the lockstep
        driver: count a missed deadline, fault on a stall, run the cycle,
        one recorder row. ``interval_s``: the time since the last period."""
        tel = self.telemetry
        if on_time:
            self._overrun_streak = 0
        else:
            self._overrun_streak += 1
            tel.overruns += 1
        stall = self.cfg.loop.stall_fault_s
        # One long stall is not a streak of overruns but leaves the torque of
        # before it on the wheels all along: past the bound, fault (the cycle
        # below then sends the fault reaction).
        if stall > 0 and interval_s is not None and interval_s > stall and \
                self._state in DRIVING:
            self.raise_fault(FaultCode.LOOP_STALL,
                             f"one control period took {interval_s * 1e3:.1f} ms "
                             f"(loop.stall_fault_s = {stall * 1e3:g} ms)")
        self._cycle(now, dt)
        for end in self._end_cycle:
            end()
        rec = self.recorder
        if rec is not None:
            tel.state_code = _STATE_CODES[self._state]
            rec.record(tel)

    def _died(self, exc: BaseException) -> None:
        self.died = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        self.raise_fault(FaultCode.LOOP_DIED, f"control loop stopped: {self.died}")

    def _take_mail(self) -> None:
        with self._lock:
            items, self._mailbox = self._mailbox, []
        for item in items:
            if isinstance(item, Excitation):
                self._excite, self._plan, self._stop_plan, self._vel = item, None, None, None
                self.telemetry.mode = "identify"
                continue
            if isinstance(item, TrajectoryPlan | VelocityCommand):
                self._excite = None
            if isinstance(item, TrajectoryPlan):
                self._plan, self._stop_plan, self._vel = item, None, None
                self.telemetry.mode = "trajectory"
                self.telemetry.max_pose_error_m = 0.0
                self.telemetry.time_scale, self.telemetry.lead_m = 1.0, 0.0
                self._t0 = -1.0  # set on the first RUNNING cycle
                self._rest_since = self._final_since = None
            elif isinstance(item, VelocityCommand):
                # A command that arms a new run starts the generator where
                # the robot is, not where the last run's reference was left
                # (an estop or a fault keeps the old command).
                if (self._vel is None and self._plan is None) or \
                        self._state in (State.IDLE, State.ARMING):
                    self._vref[0] = self._vref[1] = 0.0
                    self._t0 = -1.0
                self._vel = item
                self._plan = None
                self.telemetry.mode = "velocity"
                self.telemetry.time_scale, self.telemetry.lead_m = 1.0, 0.0
            elif isinstance(item, StopPlan):
                # A governed plan stops through its governor (see _cycle).
                if item.grid is not None and (self._plan is None or
                                              self._plan.governor is None):
                    self._stop_plan = item
                self._rest_since = self._final_since = None

    # -- one cycle -----------------------------------------------------------
    def _cycle(self, now: float, dt: float) -> None:
        for poll in self._polls:
            poll()
        if self._mailbox:
            self._take_mail()
        health = self.bus_health
        if health is not None and health.take_bus_off():
            # Faulted in the cycle that reads the error frame: nothing sent
            # from now on reaches the drives, their watchdogs idle them.
            if self._state in DRIVING:
                self.raise_fault(FaultCode.CAN_BUS_OFF,
                                 f"CAN bus off ({health.last_error}): no frame reaches the "
                                 "drives; their watchdogs idle the wheels")
                return
            self.on_event("warning", f"CAN bus off ({health.last_error})")
        tel = self.telemetry
        tel.t_s = now
        tel.cycles += 1
        L, R = self.left, self.right
        fb = self._feedback
        if fb is not None:
            fb.read(now, L, R)
        else:
            L.read()
            R.read()
        if self.health.poll(tel.cycles) and not self._judge_health():
            return
        tel.hb_age_l_s, tel.hb_age_r_s = L.hb_age_s, R.hb_age_s
        tel.enc_age_l_s, tel.enc_age_r_s = L.enc_age_s, R.enc_age_s
        yaw, rate, imu_age = self._read_imu()
        tel.imu_age_s = imu_age
        if self._disarm_queries:
            self._answer_disarm_queries(now)
        state = self._state
        driving = state in DRIVING
        cfg = self.cfg
        if driving:
            if not self._check_inputs(state, now, imu_age, yaw, rate):
                return
            state = self._state  # a category 1 fault just began a FAULT_STOP
        braking = state in BRAKING
        if braking:
            if self._brake_t0 is None:
                self._begin_brake(state, now)
                if state is State.STOPPING and cfg.stop.operator == 0 and \
                        self.last_stop["kind"] == "operator":  # type: ignore[index]
                    self._finish_stop("stop.operator = 0: drives idled at once")
                    self._begin_coast("operator", now, None)
                    return
            if state is State.FAULT_STOP and not self._fstop_ready:
                self._begin_fault_stop()
        elif self._brake_t0 is not None:  # left braking otherwise (estop, a new command)
            self._end_brake(f"ended by {state.value}")
        if self._coast_pending is not None and not driving:
            with self._lock:  # transition() sets it from any thread
                kind, at, fault = self._coast_pending
                self._coast_pending = None
            self._begin_coast(kind, at, fault)
        imu_fresh = imu_age <= cfg.imu.stale_timeout_s
        if imu_fresh and not (math.isfinite(yaw) and math.isfinite(rate)):
            imu_fresh = False  # outside DRIVING a bad IMU value is only ignored
        degraded = not imu_fresh
        if degraded != tel.imu_degraded:
            tel.imu_degraded = degraded
            if driving and cfg.imu.on_stale == "degrade":
                self.on_event("warning", "IMU stale: heading from odometry" if degraded
                              else "IMU back: heading from IMU")
        if not imu_fresh:
            yaw = rate = math.nan
        running = state is State.RUNNING or braking
        ref: list[float] | None = None
        final = governed = False
        excite = self._excite if running else None
        if running and excite is None:
            plan = self._plan
            governed = plan is not None and plan.governor is not None
            if governed:
                assert plan is not None
                if plan.governor is not self._cycle_gov:
                    # STOPPING brakes the governed reference from where it is, at
                    # the plan's deceleration limit or the grip's, whichever is
                    # smaller (the grid and any StopPlan grid are not used).
                    self.cycle.set_governor(plan.governor.core, plan.decel_mps2)
                    self._cycle_gov = plan.governor
            else:
                final = self._reference(state, now, dt)
                ref = self._ref
        # Estimate, traction, reference, controller, limits, checks: one call.
        # All arguments positional (ref_final, governed, powered, control,
        # stopping, imu_fresh): keywords cost pybind11 about 1.5 us a call.
        tl, tr, status, final = self._cycle_step(
            now, dt, L.rim_mps, R.rim_mps, yaw, rate, ref, self._row, final, governed, driving,
            running and excite is None, braking, imu_fresh)
        row = self._row.tolist()
        o = _COL["pose_est"]
        tel.x_m, tel.y_m, tel.theta_rad, tel.v_mps, tel.w_radps = row[o:o + 5]
        if not (math.isfinite(tel.x_m) and math.isfinite(tel.y_m)
                and math.isfinite(tel.theta_rad)):
            # Gated inputs cannot make it so; if it happens anyway, nothing
            # may start from a pose like this (reset re-initialises it).
            if state is not State.FAULT and state is not State.ESTOP:
                self.raise_fault(FaultCode.NONFINITE_ESTIMATE,
                                 f"the pose estimate is not finite (x {tel.x_m!r} m, y "
                                 f"{tel.y_m!r} m, theta {tel.theta_rad!r} rad); reset")
            return
        est = self.estimator
        if est.relocalisations != self._relocs_seen:
            self._relocalised(state, est)
        tel.relocalisations = self._relocs_seen
        tel.fixes_gated_in_row = est.gated_in_row
        o = _COL["slip_est"]
        tel.slip_l, tel.slip_r, tel.slip_mean = row[o:o + 3]
        o = _COL["nu_meas"]
        nu_l, nu_r = tel.nu_l_mps, tel.nu_r_mps = row[o], row[o + 1]
        tel.heading_source = "imu" if row[_COL["heading_imu"]] else "odometry"
        o = _COL["mu_hat"]
        tel.mu_hat_l, tel.mu_hat_r, tel.mu_conf_l, tel.mu_conf_r = row[o:o + 4]
        o = _COL["mu_obs"]
        tel.mu_obs_l, tel.mu_obs_r = row[o], row[o + 1]
        o = _COL["sliding"]
        if row[o] or row[o + 1]:
            tel.slide_cycles += 1
        if status != _ST_OK and status < _ST_REJECTED:
            # The numeric input checks (_check_inputs has normally faulted first).
            self.raise_fault(FaultCode.NONFINITE_MEASUREMENT,
                             f"control cycle refused its input ({_ST_NAMES[status]}): wheel "
                             f"speeds {L.rim_mps!r}, {R.rim_mps!r} m/s, IMU yaw {yaw!r} rad, "
                             f"yaw rate {rate!r} rad/s, dt {dt!r} s")
            return
        if not running:
            # unpowered the traction observer does not run (it needs the
            # torque): the body speed is the pose estimator's
            self._idle_sample(now, dt, nu_l, nu_r, tel.v_mps)
        if state is State.ARMING:
            self._arming(now)
        elif excite is not None:
            self._excite_drive(excite, state, now, dt, rate)
        elif running:
            if governed:
                tel.index = int(row[_COL["virtual_time"]] * self.rate_hz + 0.5)
                tel.time_scale = row[_COL["time_scale"]]
                tel.lead_m = row[_COL["lead"]]
            self._drive(state, now, tl, tr, status, final, nu_l, nu_r, row)

    def _relocalised(self, state: State, est: CoreEstimator) -> None:
        """The pose jumped to the fixes: said (the supervisor warns, counts,
        records and drops a traction map the jump invalidates) and, while
        driving, judged like a tracking error: a jump beyond
        limits.tracking_error_max_m is a category 1 fault."""
        self._relocs_seen = est.relocalisations
        jump = float(est.last_relocalise_jump_m)
        kind = str(est.last_relocalise_kind)
        self.on_event("relocalised", {"kind": kind, "jump_m": jump, "state": state.value,
                                      "x_m": est.x_m, "y_m": est.y_m})
        lim = self.cfg.limits.tracking_error_max_m
        if state in DRIVING and state is not State.ARMING and jump > lim:
            self.raise_fault(FaultCode.TRACKING_ERROR,
                             f"re-localised ({kind}): the pose jumped {jump:.3f} m to the "
                             f"position fixes while driving, beyond limits.tracking_error_max_m "
                             f"= {lim:g} m")

    def localisation_lost(self) -> int:
        """Fixes gated in a row when that many say localisation is lost
        (LOST_GATED_IN_ROW), else 0."""
        n = int(self.estimator.gated_in_row)
        return n if n >= LOST_GATED_IN_ROW else 0

    def _read_imu(self) -> tuple[float, float, float]:
        imu = self.imu
        if imu is None:
            return math.nan, math.nan, math.inf
        if self._imu_fast:
            return imu.latest_yaw()  # type: ignore[no-any-return]
        s = imu.snapshot()
        at_a = s.received_at.get("angle")
        at_g = s.received_at.get("gyro")
        if at_a is None or at_g is None or not s.connected:
            return math.nan, math.nan, math.inf
        age = s.stamp - min(at_a, at_g)
        return s.yaw_rad, s.yaw_rate_rad_s, age

    def _check_inputs(self, state: State, now: float, imu_age: float, yaw: float,
                      rate: float) -> bool:
        """Freshness, errors and finiteness while the drives are powered.
        Returns False if a fault idled the drives (the cycle ends here); a
        category 1 fault (FAULT_STOP) lets the cycle go on braking."""
        d = self.cfg.drives
        fail = self._fail
        for r in (self.left, self.right):
            if r.fault is not None:
                own = r.fault()
                if own is not None:
                    return fail(FaultCode(own[0]), f"{r.name} drive: {own[1]}")
            # Arming cleared the drives' errors: a report from before that
            # is old (the arming waits for a fresh heartbeat, arm_timeout_s).
            if r.errors and not (state is State.ARMING and self._reported_before(r, self._t_arm)):
                names = "|".join(error_names(r.errors)) or hex(r.errors)
                return fail(FaultCode.DRIVE_ERROR,
                            f"{r.describe()} reports error {names} (0x{r.errors:08X})")
            if r.hb_age_s > d.heartbeat_timeout_s and now - self._t_arm > d.heartbeat_timeout_s:
                return fail(FaultCode.DRIVE_HEARTBEAT_STALE,
                            f"{r.describe()}: no heartbeat for {_age(r.hb_age_s)} "
                            f"(timeout {d.heartbeat_timeout_s:g} s)")
            if r.enc_age_s > d.encoder_timeout_s:
                return fail(FaultCode.DRIVE_ENCODER_STALE,
                            f"{r.describe()}: no encoder estimate for {_age(r.enc_age_s)} "
                            f"(timeout {d.encoder_timeout_s:g} s)")
            if not math.isfinite(r.rim_mps):
                return fail(FaultCode.NONFINITE_MEASUREMENT,
                            f"{r.describe()}: wheel speed is {r.rim_mps!r}")
            if state is not State.ARMING and r.axis_state != _CLOSED_LOOP and \
                    r.hb_at is not None and r.hb_at > self._t_arm:
                return fail(FaultCode.DRIVE_LEFT_CLOSED_LOOP, self._left_closed_loop(r, now))
        n = int(self._row[_FIXES_COL])  # written by the last cycle
        if n != self._fixes_seen:
            self._fixes_seen, self._fix_at = n, now
        fix_to = self.cfg.estimation.fix_timeout_s
        if self._excite is not None and self._excite.lifted:
            fix_to = 0.0  # on blocks the fixes stand still while the wheels turn
        if fix_to > 0 and now - max(self._fix_at, self._t_arm) > fix_to:
            seen = "none since arming" if self._fix_at < self._t_arm else \
                f"the last {_age(now - self._fix_at)} ago"
            if not fail(FaultCode.POSITION_FIXES_LOST,
                        f"no position fix used for {_age(now - max(self._fix_at, self._t_arm))} "
                        f"({seen}; estimation.fix_timeout_s = {fix_to:g} s)"):
                return False
        i = self.cfg.imu
        if imu_age <= i.stale_timeout_s:
            if not (math.isfinite(yaw) and math.isfinite(rate)):
                if not fail(FaultCode.NONFINITE_MEASUREMENT,
                            f"IMU yaw {yaw!r} rad, yaw rate {rate!r} rad/s"):
                    return False
        elif i.on_stale == "fault":
            what = "no IMU data" if math.isinf(imu_age) else f"no IMU data for {_age(imu_age)}"
            if not fail(FaultCode.IMU_STALE,
                        f"{what} (timeout {i.stale_timeout_s:g} s, on_stale = fault)"):
                return False
        if self._overrun_streak >= self.cfg.loop.overrun_streak_limit:
            if not fail(FaultCode.OVERRUN_STREAK,
                        f"{self._overrun_streak} consecutive loop deadlines missed at "
                        f"{self.rate_hz:g} Hz"):
                return False
        return True

    @staticmethod
    def _reported_before(r: DriveReader, t: float) -> bool:
        """The frames ``r``'s errors came in (heartbeat, Get_Error) all
        arrived at or before ``t``."""
        reports = [a for a in (r.hb_at, r.err_at) if a is not None]
        return bool(reports) and max(reports) <= t

    def _judge_health(self) -> bool:
        """Derate the torque limit by the drives' temperatures; fault on
        over-temperature or undervoltage while the drives are powered.
        Returns False if a fault was raised."""
        h = self.health
        for text in h.stale(self._clock()):
            self.on_event("warning", text)
        fault = h.check()
        tel = self.telemetry
        tel.bus_voltage_l_v, tel.bus_voltage_r_v = h.bus_voltage_v
        tel.drive_temp_l_c, tel.drive_temp_r_c = h.hottest_c
        if fault is not None and self._state in DRIVING and not self._fail(*fault):
            return False
        # the limiter never reaches 0: at temperature_fault_c the loop faults
        want = self.controller.gains.tau_max * max(h.factor, 1e-3)
        if self.limiter.tau_max_nm != want:
            self.limiter.tau_max_nm = want
        return True

    def _fail(self, code: FaultCode, reason: str) -> bool:
        """raise_fault; True while the drives are still powered after it
        (a controlled stop), False when they were idled."""
        self.raise_fault(code, reason)
        return self._state in DRIVING

    def _left_closed_loop(self, r: DriveReader, now: float) -> str:
        """The reason of an unexpected axis state while armed: the state by
        name (the raw value when 0.6.10 does not define it) and the disarm
        reason the drive gave last; a Get_Error request goes out so that its
        answer can be added to the fault (_answer_disarm_queries)."""
        v = int(r.axis_state)
        name = _axis_state_name(v)  # "IDLE", or "axis state 99 (unknown)"
        state = name if name.startswith("axis state") else f"{name} (axis state {v})"
        why = (f"{r.describe()} left closed loop without an error in its heartbeat: "
               f"{state}, procedure result {_procedure_result_name(r.procedure_result)}")
        drv = r.driver
        if isinstance(drv, ODriveAxis):
            try:
                drv.request_errors()
                self._disarm_queries.append((r, now))
            except Exception:  # noqa: BLE001 - the fault matters more than its detail
                pass
        if r.err_at is not None:
            why += f"; last Get_Error: {_disarm_text(r.active_errors, r.disarm_reason)}"
        return why

    def _answer_disarm_queries(self, now: float) -> None:
        """A Get_Error answer newer than its request: its active errors and
        disarm reason are added to the latched fault's reason."""
        keep: list[tuple[DriveReader, float]] = []
        for r, at in self._disarm_queries:
            if r.err_at is not None and r.err_at > at:
                self._amend_fault(f"{r.describe()} Get_Error: "
                                  f"{_disarm_text(r.active_errors, r.disarm_reason)}")
            elif now - at < _DISARM_QUERY_S:
                keep.append((r, at))
            else:
                self._amend_fault(f"{r.describe()} did not answer Get_Error within "
                                  f"{_DISARM_QUERY_S * 1e3:.0f} ms")
        self._disarm_queries = keep

    def _amend_fault(self, detail: str) -> None:
        with self._lock:
            f = self._fault
            if f is None:
                return
            self._fault = dataclasses.replace(f, reason=f"{f.reason}; {detail}")
            amended = self._fault
        self.on_event("fault_detail", amended)

    # -- arming ----------------------------------------------------------------
    def begin_arming(self) -> None:
        """Called by the supervisor after moving IDLE -> ARMING: clear errors,
        limits, torque mode, zero torque, closed loop."""
        d = self.cfg.drives
        self._t_arm = self._clock()
        self._place_offset_m = self._place_turn_rad = 0.0
        # Limiter, traction estimator and the torque sent back to zero (the
        # Cycle's lock: lands between two cycles).
        self.cycle.arm()
        self._tau_sent_l = self._tau_sent_r = 0.0
        for drv in self.drivers:
            drv.clear_faults()
            if isinstance(drv, ODriveAxis) and (d.velocity_limit_motor_rev_s > 0 or
                                                d.current_limit_a > 0):
                snap_vel = d.velocity_limit_motor_rev_s or 1e3
                snap_cur = d.current_limit_a or 1e3
                drv.set_limits(snap_vel, snap_cur)
            drv.arm()

    def _arming(self, now: float) -> None:
        self._send(0.0, 0.0)
        d = self.cfg.drives
        ready = True
        for r in (self.left, self.right):
            fresh = r.hb_at is not None and r.hb_at > self._t_arm
            if not (fresh and r.axis_state == _CLOSED_LOOP):
                ready = False
        if ready and now - self._t_arm >= d.arm_settle_s:
            if self.transition(State.RUNNING):
                return
        if now - self._t_arm > d.arm_timeout_s:
            for r in (self.left, self.right):
                fresh = r.hb_at is not None and r.hb_at > self._t_arm
                if not (fresh and r.axis_state == _CLOSED_LOOP):
                    seen = (r.state_text() if fresh
                            else "no heartbeat since the request")
                    self.raise_fault(
                        FaultCode.DRIVE_REFUSED_CLOSED_LOOP,
                        f"{r.describe()} did not enter closed loop within "
                        f"{d.arm_timeout_s:g} s ({seen}, procedure result "
                        f"{r.procedure_result})")
                    return

    # -- driving -----------------------------------------------------------------
    def _reference(self, state: State, now: float, dt: float) -> bool:
        """Fill self._ref; returns True when the reference is at rest and final."""
        ref = self._ref
        plan = self._plan
        if plan is not None:
            if self._t0 < 0:
                self._t0 = now
            k = int((now - self._t0) * self.rate_hz + 0.5)
            self.telemetry.index = k
            pb = self._path_brake
            if pb is not None:
                return pb.step(dt, ref)
            sp = self._stop_plan
            if sp is not None and k >= sp.start_index:
                g = sp.grid
                j = k - sp.start_index
                last = g.shape[0] - 1
                row = g[j if j < last else last]
                final = j >= last
            else:
                g = plan.grid
                last = g.shape[0] - 1
                row = g[k if k < last else last]
                final = k >= last
            ref[0], ref[1], ref[2], ref[3], ref[4], ref[5], ref[6] = row.tolist()
            return final
        vc = self._vel
        if vc is None:
            ref[3] = ref[4] = ref[5] = ref[6] = 0.0
            return True
        if self._t0 < 0:
            # Start the generated reference where the robot is.
            self._t0 = now
            est = self.estimator
            ref[0], ref[1], ref[2] = est.x_m, est.y_m, est.theta_rad
        lim = self.cfg.limits
        v_target, w_target = vc.v_mps, vc.w_radps
        timed_out = vc.timeout_s > 0 and now - vc.t_s > vc.timeout_s
        self.telemetry.command_timed_out = timed_out
        braking = state in BRAKING
        if timed_out or braking:
            v_target = w_target = 0.0
        v0, w0 = self._vref
        # accelerate in magnitude at a_max, decelerate at d_max (braking: at
        # what the floor allows, _begin_brake); governed, no faster than the
        # floor carries either way; a command that timed out brakes to rest
        # at the floor's grip like a controlled stop, but latches nothing
        grip = self.cfg.governor.enabled or timed_out
        if abs(v_target) > abs(v0) and v_target * v0 >= 0:
            a = lim.a_max_mps2
        else:
            a = self._brake_decel_mps2 if braking else lim.d_max_mps2
        if grip and not braking:
            a = min(a, self.floor_decel_mps2())
        v1 = v0 + min(max(v_target - v0, -a * dt), a * dt)
        aw = lim.dw_max_radps2 * dt
        w1 = w0 + min(max(w_target - w0, -aw), aw)
        self._vref[0], self._vref[1] = v1, w1
        th = ref[2]
        thm = th + 0.5 * w1 * dt
        ref[0] += v1 * math.cos(thm) * dt
        ref[1] += v1 * math.sin(thm) * dt
        ref[2] = th + w1 * dt
        ref[3], ref[4] = v1, w1
        ref[5], ref[6] = (v1 - v0) / dt, (w1 - w0) / dt
        return v1 == 0.0 and w1 == 0.0 and v_target == 0.0 and w_target == 0.0

    def _drive(self, state: State, now: float, tl: float, tr: float, status: int, final: bool,
               nu_l: float, nu_r: float, row: list[float]) -> None:
        """Send what the cycle computed, publish it, turn its check into a
        fault, and run the end of a path or of a stop."""
        tel = self.telemetry
        if status == _ST_REJECTED:
            self._send(0.0, 0.0)
            reason = _STEP_REASONS.get(int(row[_COL["step_status"]]), "step not taken")
            self.raise_fault(FaultCode.CONTROLLER_REJECTED_INPUT, f"controller step: {reason}")
            return
        if self._state is not state:  # an estop/fault from another thread meanwhile
            return
        self._send(tl, tr)
        # after the torques went out: checks and telemetry
        o = _COL["ref"]
        (tel.ref_x_m, tel.ref_y_m, tel.ref_theta_rad, tel.ref_v_mps,
         tel.ref_w_radps) = row[o:o + 5]
        o = _COL["pose_error"]
        xe, ye, the = tel.x_e_m, tel.y_e_m, tel.th_e_rad = row[o:o + 3]
        tel.tau_l_nm, tel.tau_r_nm = tl, tr
        o = _COL["tau_law"]
        tel.tau_law_l_nm, tel.tau_law_r_nm = row[o], row[o + 1]
        o = _COL["nu_c"]
        tel.nu_c_l_mps, tel.nu_c_r_mps = row[o], row[o + 1]
        o = _COL["g_hat"]
        tel.g_hat_l_nm, tel.g_hat_r_nm = row[o], row[o + 1]
        wn = tel.weight_norm = row[_COL["weight_norm"]]
        tel.saturated = row[_COL["saturated"]] != 0.0
        tel.torque_limited = row[_COL["torque_limited"]] != 0.0
        err = math.hypot(xe, ye)
        if err > tel.max_pose_error_m:
            tel.max_pose_error_m = err
        lim = self.cfg.limits
        # A failed check is a fault of its category: from RUNNING or STOPPING
        # a category 1 one begins a FAULT_STOP (braking from the next cycle),
        # during FAULT_STOP it changes nothing and a category 0 one escalates.
        if status == _ST_TRACKING:
            self.raise_fault(FaultCode.TRACKING_ERROR,
                             f"pose error {err:.3f} m exceeds {lim.tracking_error_max_m:g} m")
        elif status == _ST_HEADING:
            self.raise_fault(FaultCode.HEADING_ERROR,
                             f"heading error {the:.3f} rad exceeds "
                             f"{lim.heading_error_max_rad:g} rad")
        elif status == _ST_WEIGHT:
            self.raise_fault(FaultCode.WEIGHT_NORM,
                             f"weight norm {wn:.4g} exceeds {lim.weight_norm_max:g}")
        if self._state is not state:
            return
        if state is State.RUNNING:
            if final and self._plan is not None:
                # end of the path: STOPPING holds the final pose until at rest
                self._rest_since = self._final_since = None
                self._path_end = True
                self.transition(State.STOPPING)
            return
        # Braking (STOPPING, FAULT_STOP): a fault stop whose pose error grows
        # is not under control any more; no stop outlasts stop.max_duration_s.
        st = self.cfg.stop
        if state is State.FAULT_STOP and err > self._fstop_err0_m + st.divergence_m:
            self._escalate(make_fault(
                FaultCode.TRACKING_ERROR,
                f"pose error {err:.3f} m grew by more than stop.divergence_m = "
                f"{st.divergence_m:g} m from {self._fstop_err0_m:.3f} m during the "
                "controlled stop", now))
            return
        if self._brake_t0 is not None and now - self._brake_t0 > st.max_duration_s:
            self._finish_stop(f"not at rest within stop.max_duration_s = "
                              f"{st.max_duration_s:g} s; drives idled anyway")
            return
        # Disarm once the reference is final and the robot is at rest: both
        # wheels below _AT_REST_MPS for stop_settle_s, and the body's mean
        # speed over that time below limits.stop_body_speed_max_mps (on ice
        # the wheels can stand while the body slides; the traction
        # observer's speed is the one the position fixes correct, so it
        # counts only while fixes are used). A window the body moved in
        # starts another.
        if final:
            body = row[_BODY_SPEED_COL]
            settled = self._at_rest(now, nu_l, nu_r, body)
            if self._final_since is None:
                self._final_since = now
            lost = self.localisation_lost()
            if lost:
                # The wheels may stand while the robot slides where the fixes
                # say: not at rest until the estimate agrees with them again.
                settled = False
            if settled:
                self._finish_stop("at rest")
            elif lost and now - self._final_since > lim.stop_settle_s + _MAX_SETTLE_S:
                reason = f"localisation lost ({lost} fixes gated in a row)"
                if state is State.FAULT_STOP:
                    self._finish_stop(f"{reason}; drives idled")
                else:
                    self.raise_fault(FaultCode.POSITION_FIXES_LOST,
                                     f"{reason} at the end of a stop")
            elif now - self._final_since > lim.stop_settle_s + _MAX_SETTLE_S:
                self._finish_stop(f"reference at rest, robot not within "
                                  f"{lim.stop_settle_s + _MAX_SETTLE_S:g} s (wheels "
                                  f"{nu_l:+.3f} / {nu_r:+.3f} m/s, body now {body:+.3f} m/s); "
                                  "drives idled")

    def _at_rest(self, now: float, nu_l: float, nu_r: float, body_mps: float) -> bool:
        """The at-rest test, one cycle's sample: both wheels below
        _AT_REST_MPS for limits.stop_settle_s and the body not moving over
        that window (_body_moving); True once settled. A stop disarms on it;
        outside driving every cycle feeds it, and reset and start are
        refused while it says the robot moves (moving_s)."""
        if abs(nu_l) < _AT_REST_MPS and abs(nu_r) < _AT_REST_MPS:
            if self._rest_since is None:
                self._rest_since = now
                self._rest_body_sum, self._rest_n = 0.0, 0
            # the magnitude: a slide that reverses averages to nothing
            self._rest_body_sum += abs(body_mps)
            self._rest_n += 1
        else:
            self._rest_since = None
        settled = self._rest_since is not None and \
            now - self._rest_since >= self.cfg.limits.stop_settle_s
        if settled and self._body_moving(now):
            settled = False
            self._rest_since = now
            self._rest_body_sum, self._rest_n = 0.0, 0
        if settled:  # standing: from here on it moves again once it leaves its place
            self._moving_since = None
            self._place_offset_m = self._place_turn_rad = 0.0
        self._motion = (nu_l, nu_r, body_mps)
        return settled

    def moving_s(self) -> float | None:
        """How long the robot has been moving [s]: since torque was cut while
        it was driven, a stop idled it before it stood, or it left the place
        it stood on (_idle_sample); None once the at-rest test says it
        stands (or it was never seen moving)."""
        pending = self._coast_pending  # torque cut, the next cycle has not seen it yet
        since = self._moving_since if pending is None else pending[1]
        return None if since is None else max(0.0, self._clock() - since)

    def motion_text(self) -> str:
        """The speeds the at-rest test saw last, for a message."""
        nu_l, nu_r, body = self._motion
        return f"wheels {nu_l:+.2f} / {nu_r:+.2f} m/s, body {body:+.2f} m/s"

    def _idle_sample(self, now: float, dt: float, nu_l: float, nu_r: float,
                     body_mps: float) -> None:
        """Outside driving, every cycle: the at-rest test (the same one a
        stop ends on) and the figures of a category 0 stop, whose robot
        coasts until that test says it stands. A robot that stands moves
        again once its wheels have taken it _LEAVE_PLACE_M or
        _LEAVE_PLACE_RAD from where it stood (odometry, which position
        fixes do not jump): rocked or nudged in place it still stands."""
        n = int(self._row[_FIXES_COL])
        if n != self._fixes_seen:
            self._fixes_seen, self._fix_at = n, now
        # A drive that sends no encoder estimate leaves its last speed
        # frozen: that wheel is judged by the other one; with both silent
        # nothing is known, and nothing is refused for motion (a start is
        # refused for the silent drives anyway).
        to = self.cfg.drives.encoder_timeout_s
        stale_l, stale_r = self.left.enc_age_s > to, self.right.enc_age_s > to
        if stale_l and stale_r:
            self._moving_since = self._rest_since = None
            return
        if stale_l or stale_r:
            nu_l = nu_r = body_mps = nu_r if stale_l else nu_l
        settled = self._at_rest(now, nu_l, nu_r, body_mps)
        if self._moving_since is None and math.isfinite(nu_l) and math.isfinite(nu_r):
            self._place_offset_m += 0.5 * (nu_l + nu_r) * dt
            self._place_turn_rad += (nu_r - nu_l) / self.cfg.robot.track_m * dt
            if abs(self._place_offset_m) > _LEAVE_PLACE_M or \
                    abs(self._place_turn_rad) > _LEAVE_PLACE_RAD:
                self._moving_since = now
        ls, t0 = self.last_stop, self._coast_t0
        if t0 is None or ls is None:
            return
        est = self.estimator
        ls.update(duration_s=now - t0,
                  distance_m=math.hypot(est.x_m - ls["x0_m"], est.y_m - ls["y0_m"]))
        if settled:
            ls["outcome"] = "at rest (coasted)"
            self._coast_t0 = None

    def _begin_coast(self, kind: str, now: float, fault: Fault | None) -> None:
        """Torque was cut while the robot was driven (category 0: a fault,
        an estop, an operator stop with stop.operator = 0, a controlled stop
        escalated): a stop in last_stop, measured while the robot coasts."""
        est = self.estimator
        prev = self.last_stop
        # A controlled stop escalated to category 0 goes on as one stop: its
        # start, the robot coasting from the escalation.
        escalated = prev is not None and prev.get("category") == int(StopCategory.CONTROLLED) \
            and str(prev.get("outcome") or "").startswith("escalated")
        self.last_stop = {
            "kind": kind, "category": int(StopCategory.IMMEDIATE), "started_s": now,
            "x0_m": est.x_m, "y0_m": est.y_m, "v0_mps": est.v_mps,
            "decel_mps2": None, "reference": "none (drives idle: the robot coasts)",
            "outcome": None, "duration_s": 0.0, "distance_m": 0.0,
            "fault": None if fault is None else int(fault.code),
        }
        if escalated:
            assert prev is not None
            self.last_stop.update({k: prev[k] for k in ("started_s", "x0_m", "y0_m", "v0_mps")})
            self.last_stop.update(escalated_from=dict(prev), fault=prev.get("fault"))
            now = prev["started_s"]
        self._coast_t0 = now
        self._rest_since = None
        if self._moving_since is None:
            self._moving_since = now

    def _excite_drive(self, ex: Excitation, state: State, now: float, dt: float,
                      rate: float) -> None:
        """A cycle of slipd identify's excitation: its torque instead of the
        controller's; at its end, or on a bound it breached, brake to rest
        with it and idle the drives (any stop does the same)."""
        L, R, tel = self.left, self.right, self.telemetry
        if state is State.RUNNING:
            tl, tr = ex.step(now, dt, L.rim_mps, R.rim_mps, rate, tel.x_m, tel.y_m)
            if ex.done:
                if ex.reason:
                    self.on_event("warning", f"identification excitation stopped: {ex.reason}")
                self.transition(State.STOPPING)
        else:
            tl, tr, rest = ex.brake(L.rim_mps, R.rim_mps)
            if rest:
                self._finish_stop("identification excitation over")
                return
        if self._state is not state and self._state not in BRAKING:
            return
        self._send(tl, tr)
        self.cycle.set_torque_sent(tl, tr)
        tel.tau_l_nm, tel.tau_r_nm = tl, tr

    def _body_moving(self, now: float) -> bool:
        """The body's mean speed magnitude over the settle window says it moves
        (limits.stop_body_speed_max_mps; never without a position fix used
        within estimation.fix_max_age_s, nor when the limit is 0)."""
        vb = self.cfg.limits.stop_body_speed_max_mps
        if vb <= 0.0 or now - self._fix_at > self.cfg.estimation.fix_max_age_s:
            return False
        body_mean_mps = self._rest_body_sum / self._rest_n if self._rest_n else 0.0
        return not body_mean_mps < vb

    # -- braking -------------------------------------------------------------------
    def floor_decel_mps2(self) -> float:
        """The deceleration the floor allows now [m/s^2]: brake_margin times
        the tangential share of the grip mu_hat * g * driven_load_share (the
        smaller wheel's mu_hat; the reference's lateral acceleration |v w|
        takes its share of the friction ellipse), within stop.decel_min_mps2
        and stop.decel_max_mps2."""
        e = self.cycle.traction_estimate
        mu = min(float(e.mu_hat[0]), float(e.mu_hat[1]))
        g = self.cfg.governor
        a_mu = mu * _GRAVITY_MPS2 * g.driven_load_share
        tel = self.telemetry
        a_lat = abs(tel.ref_v_mps * tel.ref_w_radps)
        a = g.brake_margin * math.sqrt(max(a_mu * a_mu - a_lat * a_lat, 0.0))
        st = self.cfg.stop
        if not math.isfinite(a):
            a = st.decel_min_mps2
        return min(max(a, st.decel_min_mps2), st.decel_max_mps2)

    def _begin_brake(self, state: State, now: float) -> None:
        """First braking cycle (STOPPING or FAULT_STOP): start the clock of
        stop.max_duration_s and note where the robot is. An operator stop
        brakes at d_max_mps2 or what the floor allows, whichever is less."""
        self._brake_t0 = now
        est = self.estimator
        # The end of a path is no stop category: the plan ends at rest.
        path_end, self._path_end = self._path_end and state is State.STOPPING, False
        self.last_stop = {
            "kind": "end of path" if path_end else
                    "operator" if state is State.STOPPING else "fault",
            "category": None if path_end else int(StopCategory.CONTROLLED), "started_s": now,
            "x0_m": est.x_m, "y0_m": est.y_m, "v0_mps": est.v_mps,
            "decel_mps2": None, "reference": None, "outcome": None,
            "duration_s": None, "distance_m": None, "fault": None,
        }
        self._brake_decel_mps2 = min(self.cfg.limits.d_max_mps2, self.floor_decel_mps2())
        self.last_stop["decel_mps2"] = self._brake_decel_mps2
        plan = self._plan
        self.last_stop["reference"] = ("velocity generator" if plan is None else
                                       "governor" if plan.governor is not None else
                                       "stop plan")

    def _begin_fault_stop(self) -> None:
        """A category 1 fault: brake along the path at what the floor allows
        (floor_decel_mps2) from the reference where it is. Governed, the
        governor brakes (its own grip limit applies as well); an ungoverned
        plan brakes through a PathBrake; velocity mode through its generator.
        An operator stop already braking goes on as it is."""
        self._fstop_ready = True
        tel = self.telemetry
        self._fstop_err0_m = math.hypot(tel.x_e_m, tel.y_e_m)
        decel = self.floor_decel_mps2()
        self._brake_decel_mps2 = decel
        how = "velocity generator"
        plan = self._plan
        if plan is not None:
            if plan.governor is not None:
                if not plan.governor.stopping:
                    self.cycle.set_governor(plan.governor.core, decel)
                    self._cycle_gov = plan.governor
                how = "governor"
            else:
                sp = self._stop_plan
                k = min(max(int(tel.index), 0), plan.grid.shape[0] - 1)
                if sp is None or k < sp.start_index:
                    self._path_brake = PathBrake(plan.path, float(plan.s_m[k]),
                                                 float(plan.grid[k, 3]), decel)
                    self._stop_plan = None
                    how = "path brake"
                else:
                    how = "stop plan"
        ls = self.last_stop
        if ls is not None:
            ls.update(kind="fault", decel_mps2=decel, reference=how)
            f = self._fault
            if f is not None:
                ls["fault"] = int(f.code)
        self._rest_since = self._final_since = None

    def _end_brake(self, outcome: str) -> None:
        """Braking is over (at rest, timed out, escalated, interrupted): the
        figures of this stop into last_stop; the braking state cleared."""
        t0 = self._brake_t0
        ls = self.last_stop
        if t0 is not None and ls is not None:
            est = self.estimator
            ls.update(outcome=outcome, duration_s=self._clock() - t0,
                      distance_m=math.hypot(est.x_m - ls["x0_m"], est.y_m - ls["y0_m"]))
        self._brake_t0 = None
        self._fstop_ready = False
        self._path_brake = None
        self._brake_decel_mps2 = self.cfg.limits.d_max_mps2

    def _finish_stop(self, outcome: str) -> None:
        """End of a controlled stop: zero torque, drives idle, then IDLE
        (STOPPING) or FAULT (FAULT_STOP, the latched fault saying how the
        stop ended)."""
        with self._lock:
            st = self._state
            if st not in BRAKING:
                return
        self._send(0.0, 0.0)
        for d in self.drivers:
            try:
                d.disarm()
            except Exception:  # noqa: BLE001
                pass
        self._plan = self._stop_plan = self._vel = self._excite = None
        self._rest_since = self._final_since = None
        self.telemetry.mode = "none"
        self._zero_and_idle()
        self._end_brake(outcome)
        if outcome != "at rest" and self._moving_since is None:
            self._moving_since = self._clock()  # idled anyway: it may roll on
        if st is State.FAULT_STOP:
            ls = self.last_stop or {}
            self._amend_fault(f"controlled stop: {outcome} after {ls.get('duration_s', 0):.2f} s, "
                              f"{ls.get('distance_m', 0):.2f} m")
            self.transition(State.FAULT)
        else:
            self.transition(State.IDLE)

    def _send(self, tl: float, tr: float) -> None:
        try:
            link = self.link
            if link is not None:
                link.write(tl, tr)
            else:
                self.drivers[0].set_wheel_torque(tl)
                self.drivers[1].set_wheel_torque(tr)
            self._tau_sent_l, self._tau_sent_r = tl, tr
            self._send_streak = 0
        except Exception as exc:  # noqa: BLE001 - DriveSendError, CanError, OSError
            # The traction estimator is fed what went out, not what was asked.
            self.cycle.set_torque_sent(self._tau_sent_l, self._tau_sent_r)
            self._send_streak += 1
            self.telemetry.send_errors += 1
            if _interface_down(exc):
                # SocketCAN's answer while the controller is bus-off or the
                # link is down: no later send can succeed either.
                self.raise_fault(FaultCode.CAN_BUS_OFF,
                                 f"CAN interface down: {' '.join(str(exc).split())}")
            elif self._send_streak >= self.cfg.drives.send_error_streak_limit:
                self.raise_fault(FaultCode.DRIVE_SEND_FAILED,
                                 f"{self._send_streak} consecutive sends failed: "
                                 f"{' '.join(str(exc).split())}")


def _interface_down(exc: BaseException) -> bool:
    """A send error (or its cause, e.g. DriveSendError from can.CanError) that
    says the CAN interface is down: ENETDOWN or ENODEV."""
    seen = 0
    e: BaseException | None = exc
    while e is not None and seen < 4:
        code = getattr(e, "error_code", None) or getattr(e, "errno", None)
        if code in (errno.ENETDOWN, errno.ENODEV):
            return True
        e, seen = e.__cause__, seen + 1
    return False


def _age(age_s: float) -> str:
    return "ever (never received)" if math.isinf(age_s) else f"{age_s * 1e3:.0f} ms"


def _error_text(value: int) -> str:
    v = int(value)
    return "NONE" if v == 0 else f"{'|'.join(error_names(v))} (0x{v:08X})"


def _disarm_text(active: int, reason: int) -> str:
    return f"active errors {_error_text(active)}, disarm reason {_error_text(reason)}"


def axis_state_name(v: int) -> str:
    """An ODrive axis state by name; a value 0.6.10 does not define as
    ``"axis state 99 (unknown)"`` (the codec delivers it as a plain int)."""
    try:
        return AxisState(v).name
    except ValueError:
        return f"axis state {int(v)} (unknown)"


_axis_state_name = axis_state_name


def _procedure_result_name(v: int) -> str:
    try:
        return f"{ProcedureResult(v).name} ({int(v)})"
    except ValueError:
        return f"{int(v)} (unknown)"


__all__ = [
    "ControlLoop",
    "DriveReader",
    "StopPlan",
    "Telemetry",
    "TrajectoryPlan",
    "VelocityCommand",
    "apply_realtime",
    "axis_state_name",
]
