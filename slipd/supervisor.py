"""The supervisor: wires drives, IMU, estimator, controller, safety and the
reference into the control loop, and offers the thread-safe command API a
control socket (or the CLI, or a test) calls.

Commands (each returns a JSON-serialisable dict or raises
:class:`CommandError` with a one-line reason; none blocks for long):

==================================  ===========================================
``start(spec)``                     plan a trajectory and drive it (IDLE only)
``set_velocity(v, w, timeout_s)``   velocity-command mode (IDLE or velocity)
``stop()``                          decelerate along the path to rest, disarm
``estop()``                         drive Estop at once; latched until reset
``reset()``                         leave FAULT / ESTOP: clear drive errors
``clear_errors()``                  clear the drives' latched errors (not driving)
``set_gains(values)``               change gains at a step boundary
``get_gains()``                     all gains by name (slipd.gains)
``status()``                        everything a dashboard shows
``save_weights(path)``              atomic checkpoint now
``load_weights(path)``              restore (not while driving)
``position_fix(x, y, t_s, sigma)``  an absolute position fix
``fix(x, y)``                       an operator's fix: waits for its outcome
``pose_set(x, y, theta)``           the pose is this (IDLE only)
``relocalise()``                    the next fix sets the pose, gate or not
==================================  ===========================================

Trajectory specs (SI units; ``relative`` (default true) places the path at
the robot's current pose and heading, false takes it in world coordinates)::

    {"type": "line", "length_m": 3.0}
    {"type": "circle", "radius_m": 1.0, "turns": 1.0, "direction": 1}
    {"type": "figure_eight", "size_m": 1.0, "direction": 1}
    {"type": "waypoints", "points": [[0, 0], [1, 0.5], [2, 0]]}

each optionally with ``v_max_mps``, ``a_max_mps2``, ``d_max_mps2``,
``j_max_mps3``, ``a_lat_max_mps2`` (at most the configured ``[limits]``) and
``heading_rad`` (line, circle, figure_eight: relative to the robot's heading).
"""

from __future__ import annotations

import collections
import json
import logging
import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from firmware_io.clock import Clock
from firmware_io.drivers import WheelDriver
from slipd import trajectory
from slipd.bus_health import BusHealth
from slipd.config import Config
from slipd.estimation import CoreEstimator
from slipd.gains import gains_from_dict, gains_to_dict
from slipd.loop import (
    ControlLoop,
    StopPlan,
    Telemetry,
    TrajectoryPlan,
    VelocityCommand,
    axis_state_name,
)
from slipd.memory import return_freed_memory
from slipd.recorder import FlightRecorder
from slipd.safeio import file_in
from slipd.safety import DRIVING, Fault, State, WarningCode
from slipd.steady_slip import SteadySlip, SteadySlipError, read_steady_slip, save_steady_slip
from slipd.telemetry.worker import RecordingWorker
from slipd.traction_map import TractionMap, TractionMapError
from slipd.weights import (
    LegacyWeightsError,
    WeightsFileError,
    read_weights,
    save_weights,
    set_aside,
)
from slipd_core import Controller

log = logging.getLogger("slipd.supervisor")
# A fix stamped later than now by more than this is refused: a clock that
# runs ahead, not a measurement.
FIX_FUTURE_TOLERANCE_S = 0.05

MAX_TRAJECTORY_S = 600.0
# Bytes per loop period of a plan: the grid (7 float64) and the arc length;
# governed, the core's copy of the profile and the path (8 float64).
PLAN_ROW_BYTES = 8 * 8
GOVERNED_ROW_BYTES = 8 * 8
MAX_WAYPOINTS = 1000
MAX_HEADING_RAD = 20 * math.pi  # ten turns: beyond that an angle is a mistake
MIN_SIZE_M = 1e-3               # lengths, radii, sizes
MIN_LIMIT_SHARE = 1e-3          # a plan's limit is at least this share of the configured one
# status stays far below the socket's 64 KiB frame: 20 warnings and 20
# faults of at most this many characters each, plus the fixed fields.
MAX_MESSAGE_CHARS = 400
HOUSEKEEPING_PERIOD_S = 0.05
# Grip the wheels show counts for the traction map only this long after the
# last slide: the force reads high as a slide ends.
MAP_GRIP_SETTLE_S = 0.5
# A slide writes the map once the estimate is this confident: mu_hat has then
# nearly reached the peak it tracks (at 0.5 it was still ~3x the ice's).
MAP_SLIDE_CONFIDENCE = 0.9
_CAN_ERROR_LOG_PERIOD_S = 1.0
# Every numeric telemetry field goes into the flight recorder, once per cycle.
RECORDED_FIELDS = tuple(f for f in Telemetry.__slots__ if f not in ("mode", "heading_source"))

_LIMIT_KEYS = {
    "v_max_mps": "v_max", "a_max_mps2": "a_max", "d_max_mps2": "d_max",
    "j_max_mps3": "j_max", "a_lat_max_mps2": "a_lat_max",
}
_SPEC_KEYS = {
    "line": {"length_m", "heading_rad"},
    "circle": {"radius_m", "turns", "direction", "heading_rad"},
    "figure_eight": {"size_m", "direction", "heading_rad"},
    "waypoints": {"points", "start_heading_rad", "end_heading_rad"},
}


class CommandError(RuntimeError):
    """A command refused; the message is one line and says why."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


def _clip(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """``text`` cut to ``limit`` characters, saying how much was cut."""
    text = " ".join(str(text).split())
    if len(text) <= limit:
        return text
    keep = limit - 40  # the note takes at most 40
    return text[:keep] + f" ... [{len(text) - keep} more characters]"


def _clipped_fault(f: Fault) -> dict[str, Any]:
    d = f.as_dict()
    if isinstance(d.get("reason"), str):
        d["reason"] = _clip(d["reason"])
    return d


def _finite_or_none(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


class Supervisor:
    """See the module docstring. Use as a context manager, or open()/close().

    Devices are built from the configuration unless given: ``drivers=(left,
    right)`` (WheelDriver), ``imu`` (an opened-or-not firmware_io Imu), ``bus``
    (a python-can bus the ODrive clients use).
    """

    def __init__(
        self,
        cfg: Config,
        *,
        drivers: tuple[WheelDriver, WheelDriver] | None = None,
        imu: Any | None = None,
        bus: Any | None = None,
        clock: Clock = time.monotonic,
        lockstep: bool = False,
        bus_pump: Callable[[], Any] | None = None,
    ) -> None:
        self.cfg = cfg
        # One clock for the loop, the drive and IMU clients and every stamp
        # here; lockstep (hil.lockstep) gives a SimClock and runs no thread
        # of its own: the lockstep driver calls loop.step_lockstep() and
        # housekeeping_once().
        self._clock = clock
        self.lockstep = bool(lockstep)
        self._given_drivers = drivers
        # Lockstep with CiA 402 drives: delivers the frames on the rig's bus
        # to the virtual drives (VirtualRobot.deliver_frames), so that SDO at
        # start-up is answered without the loop or the wall clock.
        self._bus_pump = bus_pump
        self._cia402: Any | None = None  # slipd.cia402_drives.Cia402Drives
        self._given_imu = imu
        self._bus = bus
        self._own_bus = False
        self._poller: Any | None = None  # firmware_io.poller.BusPoller, the bus's one receiver
        # Error frames and the controller's state.
        self.bus_health = BusHealth()
        self._bus_off_count_seen = 0
        self._bus_off_seen_at = -math.inf
        self._can_errors_logged_at = -math.inf
        self._can_errors_unlogged = 0
        self._cmd_lock = threading.RLock()
        # Bumped by every stop and estop: a start planned across one is dropped.
        self._stop_generation = 0
        self._events: collections.deque[tuple[str, Any]] = collections.deque(maxlen=1024)
        self._faults: collections.deque[dict[str, Any]] = collections.deque(maxlen=20)
        # A category 1 fault's recording is written when its stop has ended.
        self._dump_after_stop = False
        self._warnings: collections.deque[dict[str, Any]] = collections.deque(maxlen=20)
        self._hk_stop = threading.Event()
        self._hk_thread: threading.Thread | None = None
        # the link's non-cyclic frames to their listeners (slipd.frame_drain)
        self._frame_drain: Any | None = None
        self._opened = False
        self.controller: Controller | None = None
        self.loop: ControlLoop | None = None
        self.estimator: CoreEstimator | None = None
        self.imu: Any | None = None
        self.drivers: tuple[WheelDriver, WheelDriver] | None = None
        self.weights_restored = False
        self.weights_note = ""
        self._last_checkpoint_s: float | None = None
        self._next_checkpoint_s = math.inf
        self._checkpoints = 0
        # The traction map: measured grip by floor position; the
        # housekeeping records it, plans brake on it, checkpoints keep it.
        gcfg = cfg.governor
        self.traction_map = (TractionMap(gcfg.map_cell_m, gcfg.map_memory_s)
                             if gcfg.traction_map else None)
        self._map_lock = threading.Lock()
        self.traction_map_note = ""
        self._map_slide_cycles = 0.0  # the loop's slide count at the last map write
        self._map_slide_t = -math.inf  # when the map last saw a slide [s, the clock]
        self.steady_slip_note = ""
        self._checkpoint_error = ""
        self._refused_checkpoint = False
        self._warnings_dropped = 0
        self._gated_seen = 0
        self._gated_warned_at = -math.inf
        self._relocalise_log: collections.deque[dict[str, Any]] = collections.deque(maxlen=10)
        self._cpu_prev: tuple[float, float] | None = None
        self._cpu_share = 0.0
        self._opened_at = self._clock()
        self.recorder: FlightRecorder | None = None
        self.position_udp: Any | None = None  # slipd.position_udp.FixListener
        self._record_lock = threading.Lock()
        self._pending_record: tuple[float, float, Path] | None = None  # (due, seconds, path)
        self._recordings: dict[str, Any] = {"fault_dumps": 0, "last_fault_dump": None,
                                            "last_record": None, "error": "",
                                            "directory_files": 0, "directory_bytes": 0,
                                            "removed": 0}
        self._arm_check: Any | None = None  # slipd.arm_check.ArmCheck (drives.require_watchdog)
        # When reset or clear-errors last told the drives to clear their errors.
        self._cleared_at: float | None = None
        # Recordings are encoded and written on a worker thread (inline in
        # lockstep); the live view and the metrics endpoint read
        # the recorder's ring buffer from their own threads.
        self._rec_worker = RecordingWorker(inline=self.lockstep)
        # Off the loop's process (slipd.telemetry.dump_writer) when running;
        # in lockstep in this thread, the same bytes, before housekeeping returns.
        self.recordings_in_child = not self.lockstep
        self.fault_counts: collections.Counter[tuple[int, str]] = collections.Counter()
        self.live: Any | None = None     # slipd.telemetry.live.LiveServer
        self.metrics: Any | None = None  # slipd.telemetry.metrics_server.MetricsServer

    # -- lifecycle -------------------------------------------------------------
    def open(self) -> Supervisor:
        if self._opened:
            return self
        cfg = self.cfg
        return_freed_memory()  # plans and recordings give their memory back (slipd.memory)
        table = None
        if cfg.drives.require_watchdog and cfg.drives.protocol != "cia402":
            from firmware_io.odrive.endpoints import load_table

            table = load_table(cfg.drives.endpoints_file)  # a bad file: before any device
        layout = cfg.rbf_layout()
        self.controller = Controller(cfg.controller.kind, cfg.robot_params(), cfg.gains(),
                                     layout.centres, layout.widths, layout.input_scale)
        self._remove_stale_temporaries()
        self._prune_recordings()
        self._restore_weights()
        self._restore_traction_map()
        self.estimator = CoreEstimator(cfg.estimation, cfg.robot.wheel_radius_m,
                                       cfg.robot.track_m)
        self._restore_steady_slip()
        try:
            self.drivers = self._given_drivers or self._open_drivers()
            self.imu = self._given_imu if self._given_imu is not None else self._open_imu()
        except BaseException:
            self._close_devices()
            raise
        polls = [self._poller.poll] if self._poller is not None else []
        if getattr(self.imu, "polled", False):
            polls.append(self.imu.poll)
        ends = [self._cia402.end_cycle] if self._cia402 is not None else []
        self.loop = ControlLoop(cfg, self.controller, self.drivers[0], self.drivers[1], self.imu,
                                self.estimator, on_event=self._on_loop_event, polls=polls,
                                clock=self._clock, lockstep=self.lockstep, end_of_cycle=ends)
        self.recorder = FlightRecorder(RECORDED_FIELDS, cfg.loop.rate_hz, cfg.telemetry.recorder_s)
        self.loop.recorder = self.recorder
        self.loop.bus_health = self.bus_health if self._poller is not None else None
        from firmware_io.cia402.link import Cia402WheelLink

        if self._poller is None and isinstance(self.loop.link, Cia402WheelLink):
            # CiA 402 drives handed in receive through their own listener:
            # no poller drains the core's link, so the loop drops it and the
            # link is fed from the network's listener
            self.loop.release_io()
        if self._poller is not None and self.loop.link is not None:
            # the drives' cyclic frames into the core's link, no Python per
            # frame; the rest to their listeners from this side's drain
            from slipd.frame_drain import FrameDrain

            drain = self._frame_drain = FrameDrain(self._poller)
            self._poller.attach_link(self.loop.link.core, self._clock, on_queued=drain.signal)
            if not self.lockstep:
                drain.start()
        # Before the loop starts: importing foxglove-sdk's native library and
        # binding the servers hold the GIL for tens of milliseconds.
        try:
            self._start_telemetry()
            self._start_position_udp()
        except BaseException:
            self._stop_telemetry()  # the live view, if the metrics endpoint failed
            self._close_devices()
            raise
        self.loop.start()
        if table is not None:
            self._start_arm_check(table)
        if self._cia402 is not None:
            # SDO now that the loop delivers frames (or the rig's pump does)
            for text in self._cia402.configure():
                log.warning("CiA 402 start-up: %s", text)
                self._events.append(("warning", f"CiA 402 start-up: {text}"))
        self._hk_stop.clear()
        period = cfg.state.checkpoint_period_s
        self._next_checkpoint_s = self._clock() + period if period > 0 else math.inf
        if not self.lockstep:
            self._hk_thread = threading.Thread(target=self._housekeeping,
                                               name="slipd-housekeeping", daemon=True)
            self._hk_thread.start()
        self._opened = True
        self._opened_at = self._clock()
        log.info("slipd supervisor up: %s controller, %d RBF nodes, loop %g Hz, config %s",
                 cfg.controller.kind, self.controller.n_nodes, cfg.loop.rate_hz, cfg.source)
        return self

    def _start_telemetry(self) -> None:
        """The optional live view and metrics endpoint ([telemetry]); a
        missing extra or a port in use fails the start with one line."""
        tm = self.cfg.telemetry
        if tm.live:
            from slipd.telemetry.live import LiveServer

            self.live = LiveServer(self, tm.live_address, tm.live_port, tm.live_decimation,
                                   time_offset_s=self._unix_offset_s()).start()
        if tm.metrics:
            from slipd.telemetry.metrics_server import MetricsServer

            self.metrics = MetricsServer(self, tm.metrics_address, tm.metrics_port).start()
        for what, srv in (("live view", self.live), ("metrics endpoint", self.metrics)):
            if srv is not None:
                log.info("%s on %s", what, srv.url)

    def _start_position_udp(self) -> None:
        """Fixes over UDP ([position] udp; slipd.position_udp)."""
        pc = self.cfg.position
        if pc.udp is None:
            return
        from slipd.position_udp import FixListener, parse_address

        addr, port = parse_address(pc.udp, pc.allow_remote)
        try:
            self.position_udp = FixListener(addr, port, self.position_fix, self._clock,
                                            self.cfg.estimation.fix_max_age_s,
                                            pc.max_clock_offset_s)
        except OSError as exc:
            raise OSError(f"position.udp {pc.udp}: cannot bind: {exc.strerror}") from None
        log.info("position fixes on udp %s", self.position_udp.address)

    def _stop_telemetry(self) -> None:
        if self.position_udp is not None:
            self.position_udp.close()
            self.position_udp = None
        for srv in (self.live, self.metrics):
            if srv is not None:
                srv.stop()
        self.live = self.metrics = None

    def _unix_offset_s(self) -> float:
        """Added to the loop's clock in recordings and the live view: the Unix
        epoch on the wall clock, 0 in lockstep (simulated time, so that a run
        gives the same file every time)."""
        return 0.0 if self.lockstep else time.time() - self._clock()

    def _open_drivers(self) -> tuple[WheelDriver, WheelDriver]:
        from firmware_io.bus import open_bus
        from firmware_io.netns import check_multicast_isolation
        from firmware_io.odrive.client import ODriveAxis

        cfg = self.cfg
        if self._bus is None:
            can_cfg = cfg.can_bus_config()
            check_multicast_isolation(can_cfg["interface"])
            self._bus = open_bus(can_cfg["interface"], can_cfg["channel"], can_cfg["bitrate"],
                                 **can_cfg["options"])
            self._own_bus = True
        d, r = cfg.drives, cfg.robot
        # The loop is the bus's one receiver: a Notifier beside it would
        # split the frames between the two.
        if _has_active_notifier(self._bus):
            raise RuntimeError("a python-can Notifier already receives on this CAN bus; the "
                               "control loop must be its only receiver: stop the Notifier")
        from firmware_io.poller import BusPoller

        notifier = self._poller = BusPoller(self._bus, on_error=self._on_can_error,
                                            use_batch=cfg.can.batch_io)
        notifier.add_error_listener(self.bus_health.on_error_frame)
        if d.protocol == "cia402":
            return self._open_cia402(notifier)
        left = ODriveAxis(self._bus, d.left_node_id, r.gear_ratio, r.wheel_radius_m,
                          direction=d.left_direction, notifier=notifier, clock=self._clock)
        right = ODriveAxis(self._bus, d.right_node_id, r.gear_ratio, r.wheel_radius_m,
                           direction=d.right_direction, notifier=notifier, clock=self._clock)
        return left, right

    def _open_cia402(self, poller: Any) -> tuple[WheelDriver, WheelDriver]:
        from slipd.cia402_drives import Cia402Drives

        deliver = None
        if self._bus_pump is not None:
            pump = self._bus_pump

            def deliver() -> None:
                pump()
                poller.poll()
                poller.dispatch_queued()

        drives = self._cia402 = Cia402Drives(self.cfg, self._bus, clock=self._clock,
                                             deliver=deliver)
        poller.add_listener(drives.listener)
        return drives.left, drives.right

    def _odrives(self) -> list[Any]:
        from firmware_io.odrive.client import ODriveAxis

        return [d for d in self.drivers or () if isinstance(d, ODriveAxis)]

    def _start_arm_check(self, table: Any) -> None:
        # Asked now, answered while the loop runs: arming never waits on the bus.
        from slipd.arm_check import ArmCheck

        self._arm_check = ArmCheck(self.cfg, table)
        for axis in self._odrives():
            self._arm_check.request(axis)

    def _can_status(self) -> dict[str, Any]:
        p = self._poller
        if p is None:  # drivers given by the caller, which receive for them
            return {}
        loop = self.loop
        return {"receive": "loop", "batch_io": p.batched, "frames": p.frames,
                "dispatched": p.dispatched, "queue_dropped": p.queue_dropped,
                "errors": p.errors, "last_error": p.last_error,
                "backlog_polls": p.backlog_polls, "bus": self.bus_health.as_dict(),
                "send_errors": loop.telemetry.send_errors if loop is not None else 0}

    def _on_can_error(self, exc: Exception) -> None:
        # Called in the loop thread: queue only (housekeeping logs it).
        self._events.append(("can", f"CAN receive error: {' '.join(str(exc).split())}"))

    def _open_imu(self) -> Any:
        from firmware_io.imu.client import WitImuClient

        i = self.cfg.imu
        client = WitImuClient(
            i.port, i.baudrate, reconnect=True, polled=True,
            on_disconnect=lambda why: self._events.append(("imu", f"IMU disconnected: {why}")),
            on_connect=lambda dev: self._events.append(("imu", f"IMU connected ({dev})")),
            clock=self._clock,
        )
        return client.open(require_present=i.required_at_start, wait_s=i.open_timeout_s,
                           threaded=not self.lockstep)

    def close(self) -> None:
        """Stop motion (zero torque, drives idle), checkpoint weights, stop threads."""
        if not self._opened:
            return
        loop = self.loop
        assert loop is not None
        with self._cmd_lock:
            if loop.state in DRIVING:
                log.warning("shutting down while %s: torque to zero, drives idle",
                            loop.state.value)
            loop.join()
            loop.force_idle()
        self._hk_stop.set()
        if self._hk_thread is not None:
            self._hk_thread.join(2.0)
        self._drain_events()
        self._stop_telemetry()
        self._rec_worker.close()
        self._checkpoint("shutdown")
        self._close_devices()
        self._opened = False

    def dispatch_frames(self) -> int:
        """Hand the frames the loop queued to their listeners now (lockstep
        calls it every period; a running daemon's drain thread does)."""
        drain = self._frame_drain
        return 0 if drain is None else drain.drain()

    def _close_devices(self) -> None:
        if self._frame_drain is not None:
            self._frame_drain.stop()
            self._frame_drain = None
        if self._poller is not None:
            self._poller.detach_link()
        if self.loop is not None:
            self.loop.release_io()
        if self._given_imu is None and self.imu is not None:
            self.imu.close()
        if self._given_drivers is None and self.drivers is not None:
            for d in self.drivers:
                d.close()
        if self._cia402 is not None:
            self._cia402.close()
            self._cia402 = None
        if self._poller is not None:
            self._poller.stop()
            self._poller = None
        if self._own_bus and self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def __enter__(self) -> Supervisor:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- weights ----------------------------------------------------------------
    def _weight_norm_bound(self) -> float:
        """The largest weight norm a file may bring: the projection bound
        w_max when projection is on (the loop never holds more), else the
        fault limit."""
        g = self.controller.gains if self.controller is not None else None
        w_max = float(g.w_max) if g is not None else 0.0
        return w_max * (1.0 + 1e-9) if w_max > 0 else self.cfg.limits.weight_norm_max

    def _remove_stale_temporaries(self) -> None:
        """atomic_write's temporaries (``.<name>.<random>.tmp``) left by a
        crash: nothing else writes such names in these directories."""
        for d in {Path(self.cfg.state.directory), self.cfg.recordings_dir}:
            try:
                stale = [p for p in d.glob(".*.tmp") if p.is_file() and not p.is_symlink()]
            except OSError:
                continue
            for p in stale:
                try:
                    p.unlink()
                    log.info("removed a stale temporary %s", p)
                except OSError as exc:
                    log.warning("cannot remove stale temporary %s: %s", p, exc.strerror)

    def _refuse_file(self, path: Path, why: str) -> str:
        """Move a refused checkpoint aside before the next checkpoint could
        overwrite it; returns the note."""
        try:
            kept = set_aside(path)
        except OSError as exc:
            return f"{why}; could not move it aside ({exc.strerror}): checkpoints are off"
        return f"{why}; kept as {kept.name}"

    def _restore_weights(self) -> None:
        path = self.cfg.weights_path
        if not self.cfg.state.restore_weights or not _has_network(self.controller):
            return
        if not path.exists() and not path.is_symlink():
            self.weights_note = f"no weights at {path}; starting from zero"
            return
        c = self.controller
        assert c is not None
        try:
            w = read_weights(path, c)
        except LegacyWeightsError as exc:
            # left where it is for the migration; no checkpoint overwrites it
            self._refused_checkpoint = True
            self.weights_note = "weights not restored: " + str(exc)
            self._warn(self.weights_note)
            return
        except WeightsFileError as exc:
            self._refused_checkpoint = True
            self.weights_note = "weights not restored: " + self._refuse_file(path, str(exc))
            self._warn(self.weights_note)
            return
        wn = float(np.linalg.norm(w))
        bound = self._weight_norm_bound()
        if not wn <= bound:
            self._refused_checkpoint = True
            self.weights_note = self._refuse_file(
                path, f"weights at {path} refused: norm {wn:.4g} exceeds {bound:.6g} "
                "(controller.gains.w_max, or limits.weight_norm_max without projection)")
            self._warn(self.weights_note)
            return
        c.set_weights(w)
        self._refused_checkpoint = False
        self.weights_restored = True
        self.weights_note = f"restored weights from {path} (norm {wn:.4g})"
        log.info("%s", self.weights_note)

    def _restore_traction_map(self) -> None:
        m = self.traction_map
        path = self.cfg.traction_map_path
        if m is None or not path.exists():
            return
        try:
            with self._map_lock:
                m.load(path, self._clock())
        except TractionMapError as exc:
            self.traction_map_note = f"traction map not restored: {exc}"
            self._warn(self.traction_map_note)
            return
        self.traction_map_note = f"restored traction map from {path} ({len(m)} cells)"
        log.info("%s", self.traction_map_note)

    def _save_traction_map(self) -> None:
        m = self.traction_map
        if m is None:
            return
        try:
            with self._map_lock:
                m.save(self.cfg.traction_map_path, self._clock())
        except OSError as exc:
            self._warn(f"cannot write the traction map to {self.cfg.traction_map_path}: "
                       f"{exc.strerror or exc}")

    def _restore_steady_slip(self) -> None:
        est, path = self.estimator, self.cfg.steady_slip_path
        if est is None or not self.cfg.state.restore_steady_slip or not path.exists():
            return
        try:
            s = read_steady_slip(path, self.cfg.robot.wheel_radius_m, self.cfg.robot.track_m)
        except SteadySlipError as exc:
            self.steady_slip_note = f"steady slip not restored: {exc}"
            self._warn(self.steady_slip_note)
            return
        if not est.restore_steady_slip(s.mean, s.sigma):  # checked alike: cannot happen
            self.steady_slip_note = f"steady slip not restored: the estimator refused {s}"
            self._warn(self.steady_slip_note)
            return
        self.steady_slip_note = (f"restored steady slip {s.mean:+.4f} (sigma {s.sigma:.4f}) "
                                 f"from {path}")
        log.info("%s", self.steady_slip_note)

    def _save_steady_slip(self) -> None:
        est = self.estimator
        if est is None:
            return
        slip = SteadySlip(est.steady_slip_mean, est.steady_slip_sigma,
                          self.cfg.robot.wheel_radius_m, self.cfg.robot.track_m)
        try:
            save_steady_slip(self.cfg.steady_slip_path, slip)
        except SteadySlipError as exc:  # a mean beyond +-0.5: not a steady slip to keep
            log.debug("steady slip not checkpointed: %s", exc)
        except OSError as exc:
            self._warn(f"cannot write the steady slip to {self.cfg.steady_slip_path}: "
                       f"{exc.strerror or exc}")

    def _record_traction(self, now: float) -> None:
        """Write the traction map from evidence only: mu_hat where the robot
        is when a wheel has slid since the last call (and the estimate is
        confident: a measured peak, not the prior); else the grip the wheels
        show there, which raises or forgets a cell remembering less. (The
        estimate's confidence fades over seconds after a slide: written from
        it alone, the ice's mu_hat spread over metres of dry floor where the
        robot merely cruised.)"""
        m, loop = self.traction_map, self.loop
        if m is None or loop is None:
            return
        tel = loop.telemetry
        slides = tel.slide_cycles
        slid = slides != self._map_slide_cycles
        self._map_slide_cycles = slides
        if slid:
            self._map_slide_t = now
        if loop.state not in DRIVING or not self._frame_consistent():
            return
        with self._map_lock:
            if slid:
                if min(tel.mu_conf_l, tel.mu_conf_r) >= MAP_SLIDE_CONFIDENCE:
                    m.observe(tel.x_m, tel.y_m, min(tel.mu_hat_l, tel.mu_hat_r), now)
            elif now - self._map_slide_t >= MAP_GRIP_SETTLE_S:
                m.show_grip(tel.x_m, tel.y_m, min(tel.mu_obs_l, tel.mu_obs_r), now)

    def _checkpoint(self, why: str, path: Path | None = None) -> Path | None:
        if path is None:
            self._save_traction_map()
            self._save_steady_slip()
        c = self.controller
        if c is None or not _has_network(c):
            return None
        w = np.asarray(c.get_weights())
        wn = float(np.linalg.norm(w))
        if not wn <= self.cfg.limits.weight_norm_max:
            self._checkpoint_error = f"checkpoint skipped: weight norm {wn:.4g} beyond limit"
            return None
        target = path or self.cfg.weights_path
        if target == self.cfg.weights_path and self._refused_checkpoint and target.exists():
            self._checkpoint_error = (f"checkpoint skipped: {target} was refused at start and "
                                      "could not be moved aside")
            return None
        try:
            save_weights(target, c, w)
        except OSError as exc:
            self._checkpoint_error = f"cannot write weights to {target}: {exc.strerror or exc}"
            self._warn(self._checkpoint_error)
            return None
        self._last_checkpoint_s = self._clock()
        self._checkpoints += 1
        self._checkpoint_error = ""
        log.debug("weights checkpoint (%s) -> %s", why, target)
        return target

    # -- events and housekeeping --------------------------------------------------
    def _on_loop_event(self, kind: str, payload: Any) -> None:
        self._events.append((kind, payload))  # deque.append: atomic, no lock

    def _warn(self, message: str, code: int = 0) -> None:
        if len(self._warnings) == self._warnings.maxlen:
            self._warnings_dropped += 1
        self._warnings.append({"code": code, "message": _clip(message), "t_s": self._clock()})
        log.warning("%s", _clip(message, 4 * MAX_MESSAGE_CHARS))

    def _drain_events(self) -> None:
        while self._events:
            kind, payload = self._events.popleft()
            if kind == "fault":
                f: Fault = payload
                self._faults.append(_clipped_fault(f))
                self.fault_counts[(int(f.code), f.code.name)] += 1
                log.error("%s", f)
                if self.cfg.telemetry.dump_on_fault:
                    latched = self.loop.fault if self.loop is not None else None
                    if self.loop is not None and self.loop.state is State.FAULT_STOP and \
                            latched is not None and \
                            (latched.code, latched.t_s) == (f.code, f.t_s):
                        # Dumped when its controlled stop ends, with the stop in it.
                        self._dump_after_stop = True
                    else:
                        self._dump_fault_recording(f)
            elif kind == "fault_detail":
                # The latched fault with more said about it (a Get_Error
                # answer, how its controlled stop ended): same code and time.
                f = payload
                for i, old in enumerate(self._faults):
                    if old["code"] == int(f.code) and old["t_s"] == f.t_s:
                        self._faults[i] = f.as_dict()
                log.error("%s", f)
            elif kind == "state":
                src, dst = payload
                log.info("state %s -> %s", src.value, dst.value)
                if src is State.STOPPING and dst is State.IDLE:
                    self._checkpoint("stop")
                if src is State.FAULT_STOP and self._dump_after_stop:
                    self._dump_after_stop = False
                    latched = self.loop.fault if self.loop is not None else None
                    if latched is not None:
                        self._dump_fault_recording(latched)
            elif kind == "warning":
                code = WarningCode.IMU_DEGRADED if str(payload).startswith("IMU") else 0
                self._warn(str(payload), int(code))
            elif kind == "relocalised":
                self._on_relocalised(payload)
            elif kind == "imu":
                log.info("%s", payload)
            elif kind == "log":
                log.warning("%s", payload)
            elif kind == "can":
                # A stream of bad datagrams must not become a stream of log lines.
                now = self._clock()
                if now - self._can_errors_logged_at >= _CAN_ERROR_LOG_PERIOD_S:
                    more = (f" ({self._can_errors_unlogged} more since the last)"
                            if self._can_errors_unlogged else "")
                    log.warning("%s%s", payload, more)
                    self._can_errors_logged_at = now
                    self._can_errors_unlogged = 0
                else:
                    self._can_errors_unlogged += 1

    def _on_relocalised(self, r: Mapping[str, Any]) -> None:
        """The pose jumped to the fixes (slipd.loop ControlLoop._relocalised):
        warned, counted in status and the recording; a traction map drawn
        in the frame before is dropped once the jump exceeds its cell."""
        jump = float(r["jump_m"])
        self._relocalise_log.append({"t_s": self._clock(), "kind": r["kind"], "jump_m": jump,
                                     "state": r["state"], "x_m": r["x_m"], "y_m": r["y_m"]})
        self._warn(f"re-localised ({r['kind']}): the pose jumped {jump:.3f} m to "
                   f"({r['x_m']:.3f}, {r['y_m']:.3f}) m while {r['state']}")
        m = self.traction_map
        if m is not None and jump > m.cell_m and len(m):
            with self._map_lock:
                n = len(m)
                self.traction_map = TractionMap(m.cell_m, m.memory_s, m.min_confidence)
            self.traction_map_note = (f"traction map dropped ({n} cells): the pose jumped "
                                      f"{jump:.3f} m, more than its {m.cell_m:g} m cell")
            self._warn(self.traction_map_note)

    def _warn_gated_fixes(self, now: float) -> None:
        """One warning a second at most while fixes are gated as outliers."""
        est = self.estimator
        if est is None or est.fixes_gated == self._gated_seen or \
                now - self._gated_warned_at < 1.0:
            return
        new = est.fixes_gated - self._gated_seen
        self._gated_seen = est.fixes_gated
        self._gated_warned_at = now
        self._warn(f"{new} position fix(es) gated: more than "
                   f"{self.cfg.estimation.fix_gate_sigma:g} sigma from the estimate "
                   f"({est.fixes_gated} in all, {est.gated_in_row} in a row); if the robot "
                   "was moved: slipctl pose set X Y, or slipctl relocalise")

    def _housekeeping(self) -> None:
        while not self._hk_stop.wait(HOUSEKEEPING_PERIOD_S):
            self.housekeeping_once()

    def housekeeping_once(self) -> None:
        """One round of housekeeping: log the loop's events, finish a due
        recording, checkpoint the weights when due. The housekeeping thread
        runs it every HOUSEKEEPING_PERIOD_S; in lockstep the driver does, on
        the simulated clock."""
        try:
            self._drain_events()
            now = self._clock()
            loop = self.loop
            self._finish_pending_record(now)
            self._warn_gated_fixes(now)
            self._note_bus_traffic()
            self._record_traction(now)
            if self._cia402 is not None and loop is not None and loop.state is State.IDLE:
                # a CiA 402 node that rebooted (boot-up message) while idle is
                # configured again here (SDO, off the loop thread), so that it
                # answers the SYNCs again before anyone asks for a start
                with self._cmd_lock:
                    for text in self._cia402.reconfigure_rebooted():
                        self._warn(f"CiA 402: {text}")
            if self._cia402 is not None:
                # the DC link voltage of a node without a TPDO for it: SDO,
                # here (off the loop thread), at drives.health_poll_period_s
                for text in self._cia402.poll_dc_link(now):
                    self._warn(f"CiA 402: {text}")
            if now >= self._next_checkpoint_s:
                self._next_checkpoint_s = now + self.cfg.state.checkpoint_period_s
                if loop is not None and loop.state in (State.RUNNING, State.STOPPING):
                    self._checkpoint("periodic")
        except Exception:  # noqa: BLE001 - housekeeping must survive a bug
            log.exception("housekeeping failed")

    def _note_bus_traffic(self) -> None:
        # A bus-off bus that carries the drives' heartbeats again is back
        # (a kernel restart without a CAN_ERR_RESTARTED report, or a frame
        # from before the restart report): error-active again.
        loop, health = self.loop, self.bus_health
        if health.bus_off_count != self._bus_off_count_seen:
            self._bus_off_count_seen = health.bus_off_count
            self._bus_off_seen_at = self._clock()
        if loop is None or health.state != "bus-off":
            return
        if all(r.hb_age_s < self.cfg.drives.heartbeat_timeout_s and r.hb_at is not None
               and r.hb_at > self._bus_off_seen_at for r in (loop.left, loop.right)):
            self.bus_health.traffic()

    # -- helpers ---------------------------------------------------------------
    def _require_open(self) -> ControlLoop:
        if not self._opened or self.loop is None:
            raise CommandError("the supervisor is not running")
        return self.loop

    def arm_check_pending(self) -> str | None:
        """Why a start would be refused now only because a drive's answers to
        the arm check (Get_Version, the watchdog reads) have not arrived, or
        None: a caller that starts right after opening polls this first."""
        if self._arm_check is None:
            return None
        for axis in self._odrives():
            why = self._arm_check.pending(axis)
            if why is not None:
                return why
        return None

    def _check_ready(self) -> None:
        """Preconditions for arming: drives heard from without errors, IMU
        present (when its staleness is a fault), loop alive."""
        loop = self._require_open()
        if not loop.alive:
            raise CommandError(f"the control loop is not running ({loop.died or 'stopped'}); "
                               "reset first")
        self._refuse_while_moving(loop, "arm")
        d = self.cfg.drives
        if self._cia402 is not None:
            # a start-up configuration that failed is tried again (SDO, here
            # in the command's thread, never in the loop's)
            self._cia402.configure(only_failed=True)
        for reader in (loop.left, loop.right):
            problem = getattr(reader.driver, "arm_problem", None)
            why = problem() if problem is not None else None
            if why is not None:
                raise CommandError(f"cannot arm: {reader.name} drive: {why}")
            if reader.hb_age_s > d.heartbeat_timeout_s:
                raise CommandError(f"cannot arm: {reader.describe()} is silent "
                                   f"(no heartbeat within {d.heartbeat_timeout_s:g} s)")
            if reader.enc_age_s > d.encoder_timeout_s:
                raise CommandError(f"cannot arm: {reader.describe()} sends no encoder estimates")
            if reader.errors and not self._reported_before_clear(reader):
                from firmware_io.odrive.codec import error_names

                names = "|".join(error_names(reader.errors)) or hex(reader.errors)
                raise CommandError(f"cannot arm: {reader.describe()} reports {names}; reset")
        if self.cfg.imu.on_stale == "fault" and loop.telemetry.imu_age_s > \
                self.cfg.imu.stale_timeout_s:
            raise CommandError("cannot arm: no fresh IMU data (imu.on_stale = fault)")
        if self._arm_check is not None:
            try:
                for axis in self._odrives():
                    why, warnings = self._arm_check.problem(axis)
                    if why is not None:
                        raise CommandError(f"cannot arm: {why}")
                    for text in warnings:
                        self._warn(text)
            finally:  # fresh answers for the next check, from every drive
                for axis in self._odrives():
                    self._arm_check.request(axis)

    def _reported_before_clear(self, reader: Any) -> bool:
        """The errors ``reader`` holds came in frames older than the last
        reset or clear-errors: the drive has not reported since it was told
        to clear them. A start then arms (arming clears them again) and the
        arming waits for a heartbeat that says so, within drives.arm_timeout_s."""
        at = self._cleared_at
        reports = [t for t in (reader.hb_at, getattr(reader, "err_at", None)) if t is not None]
        return at is not None and bool(reports) and max(reports) <= at

    def _arm(self, loop: ControlLoop) -> None:
        c = self.controller
        assert c is not None
        # Fresh integral error, learned weights kept (Controller.reset zeroes both).
        w = c.get_weights()
        c.reset()
        c.set_weights(w)
        loop.begin_arming()
        loop.transition(State.ARMING)

    def _limits(self, spec: Mapping[str, Any]) -> trajectory.MotionLimits:
        base = self.cfg.motion_limits()
        values = {v: getattr(base, v) for v in _LIMIT_KEYS.values()}
        for key, attr in _LIMIT_KEYS.items():
            if key in spec:
                x = _spec_number(spec, key)
                cap = getattr(base, attr)
                # Below a thousandth of the configured limit a profile takes
                # forever or underflows to nothing (j_max = 1e-300).
                if not MIN_LIMIT_SHARE * cap <= x <= cap:
                    raise CommandError(f"{key}={x!r} must be in [{MIN_LIMIT_SHARE * cap:g}, "
                                       f"{cap:g}] (a thousandth of the configured limit, "
                                       "up to it)")
                values[attr] = x
        return trajectory.MotionLimits(**values)

    def plan(self, spec: Mapping[str, Any], pose: tuple[float, float, float]) -> TrajectoryPlan:
        """Build the reference grid for ``spec`` from ``pose`` (no side effects)."""
        if not isinstance(spec, Mapping):
            raise CommandError(f"a trajectory spec must be a mapping, got {spec!r}")
        kind = spec.get("type")
        if kind not in _SPEC_KEYS:
            raise CommandError(f"unknown trajectory type {kind!r}; one of "
                               f"{', '.join(_SPEC_KEYS)}")
        known = _SPEC_KEYS[kind] | set(_LIMIT_KEYS) | {"type", "relative"}
        unknown = set(spec) - known
        if unknown:
            raise CommandError(f"unknown key(s) {', '.join(sorted(unknown))} for a {kind}; "
                               f"known: {', '.join(sorted(known))}")
        limits = self._limits(spec)
        relative = spec.get("relative", True)
        if not isinstance(relative, bool):
            raise CommandError(f"relative={relative!r} must be true or false")
        x0, y0, th0 = pose if relative else (0.0, 0.0, 0.0)
        reach = self.cfg.limits.v_max_mps * MAX_TRAJECTORY_S  # no longer path is followable
        try:
            heading = th0 + (_spec_in(spec, "heading_rad", -MAX_HEADING_RAD, MAX_HEADING_RAD)
                             if "heading_rad" in spec else 0.0)
            if kind == "line":
                traj = trajectory.line(_spec_in(spec, "length_m", MIN_SIZE_M, reach), limits,
                                       (x0, y0), heading)
            elif kind == "circle":
                turns = _spec_in(spec, "turns", 0.01, 100.0) if "turns" in spec else 1.0
                traj = trajectory.circle(_spec_in(spec, "radius_m", MIN_SIZE_M, reach), limits,
                                         (x0, y0), heading, turns, _direction(spec))
            elif kind == "figure_eight":
                traj = trajectory.figure_eight(_spec_in(spec, "size_m", MIN_SIZE_M, reach),
                                               limits, (x0, y0), heading, _direction(spec))
            else:
                pts = _points(spec.get("points"), self.cfg.limits.workspace_half_width_m)
                c, s = math.cos(th0), math.sin(th0)
                world = np.column_stack((x0 + c * pts[:, 0] - s * pts[:, 1],
                                         y0 + s * pts[:, 0] + c * pts[:, 1]))
                sh = _spec_in(spec, "start_heading_rad", -MAX_HEADING_RAD, MAX_HEADING_RAD) \
                    if "start_heading_rad" in spec else None
                eh = _spec_in(spec, "end_heading_rad", -MAX_HEADING_RAD, MAX_HEADING_RAD) \
                    if "end_heading_rad" in spec else None
                traj = trajectory.waypoints(world, limits,
                                            None if sh is None else th0 + float(sh),
                                            None if eh is None else th0 + float(eh))
        except CommandError:
            raise
        except (ValueError, TypeError, IndexError, OverflowError, FloatingPointError) as exc:
            raise CommandError(f"invalid {kind} trajectory: {exc}") from None
        dt = 1.0 / self.cfg.loop.rate_hz
        if not (math.isfinite(traj.duration_s) and traj.duration_s >= 2 * dt):
            raise CommandError(f"the {kind} cannot be followed: its profile lasts "
                               f"{traj.duration_s:.3g} s (limits too small for the path?)")
        if traj.duration_s > MAX_TRAJECTORY_S:
            raise CommandError(f"trajectory lasts {traj.duration_s:.0f} s; at most "
                               f"{MAX_TRAJECTORY_S:g} s per command")
        self._check_plan_size(kind, traj.duration_s)
        times = traj.grid_times_s(dt, traj.duration_s)
        with np.errstate(all="ignore"):  # non-finite output is refused just below
            grid = np.ascontiguousarray(traj.sample_array(times))
            s_m = np.asarray(traj.profile.evaluate(times).s_m, dtype=float)
        self._check_followable(kind, grid, s_m, traj.path.length_m, limits)
        self._check_start_pose(kind, grid[0], pose)
        governor = None
        if self.cfg.governor.enabled:  # time-scaled to the grip, online
            # The governor's law (slipd.governor), run in the C++ core.
            from slipd.governor import CoreGovernor

            tmap = self.traction_map
            prior = None
            if tmap is not None and self._frame_consistent():
                now = self._clock()
                carry = self.cfg.governor.grip_hold_m

                def prior(x: np.ndarray, y: np.ndarray) -> np.ndarray:
                    with self._map_lock:
                        return tmap.prior_along(x, y, now, carry)

            governor = CoreGovernor(traj, dt, self.cfg.governor_params(), mu_prior=prior)
        return TrajectoryPlan(grid=grid, s_m=s_m, path=traj.path, decel_mps2=limits.d_max,
                              spec=dict(spec), duration_s=float(traj.duration_s),
                              governor=governor)

    def plan_bytes(self, duration_s: float) -> int:
        """The reference tables of a plan lasting ``duration_s``: the grid and
        the arc length per loop period, and the governor's eight tables."""
        rows = int(math.ceil(duration_s * self.cfg.loop.rate_hz)) + 2
        return rows * (PLAN_ROW_BYTES + (GOVERNED_ROW_BYTES if self.cfg.governor.enabled
                                         else 0))

    def _check_plan_size(self, kind: str, duration_s: float) -> None:
        need = self.plan_bytes(duration_s)
        cap = self.cfg.limits.plan_max_mb * 1e6
        if need > cap:
            per_s = self.plan_bytes(1.0) - self.plan_bytes(0.0)
            raise CommandError(
                f"the {kind} lasts {duration_s:.0f} s: {need / 1e6:.1f} MB of plan, more than "
                f"limits.plan_max_mb = {self.cfg.limits.plan_max_mb:g} MB (at most "
                f"{cap / per_s:.0f} s at {self.cfg.loop.rate_hz:g} Hz); split it into "
                "shorter plans")

    def _check_followable(self, kind: str, grid: np.ndarray, s_m: np.ndarray,
                          length_m: float, limits: trajectory.MotionLimits) -> None:
        """A plan is accepted only if every reference value is finite, it
        stays in the workspace, it reaches the end of its path, and its
        speed and accelerations respect the limits (1 % slack for sampling)."""
        if not (np.all(np.isfinite(grid)) and np.all(np.isfinite(s_m))):
            raise CommandError(f"the {kind} cannot be followed: its reference is not finite")
        ws = self.cfg.limits.workspace_half_width_m
        if np.max(np.abs(grid[:, :2])) > ws:
            raise CommandError(f"the {kind} leaves the workspace |x|, |y| <= {ws:g} m "
                               "(limits.workspace_half_width_m)")
        if abs(s_m[-1] - length_m) > 1e-3 * max(1.0, length_m):
            raise CommandError(f"the {kind} cannot be followed: its profile ends at "
                               f"{s_m[-1]:.4g} m of a {length_m:.4g} m path")
        slack = 1.01
        v, dv = grid[:, 3], grid[:, 5]
        if np.max(np.abs(v)) > slack * limits.v_max or \
                np.max(dv) > slack * limits.a_max or -np.min(dv) > slack * limits.d_max:
            raise CommandError(f"the {kind} cannot be followed within the speed and "
                               "acceleration limits")

    def _check_start_pose(self, kind: str, first: np.ndarray,
                          pose: tuple[float, float, float]) -> None:
        """The plan's first reference pose is one the robot can follow from
        where it stands: within half the tracking and heading error limits
        of its pose (at the limit the loop faults in its first cycle; the
        other half is room for following). A path heading elsewhere needs a
        turn first (or waypoints that start along the robot's heading)."""
        lim = self.cfg.limits
        x, y, th = pose
        off_m = math.hypot(float(first[0]) - x, float(first[1]) - y)
        dth = math.remainder(float(first[2]) - th, math.tau)
        if abs(dth) > 0.5 * lim.heading_error_max_rad:
            raise CommandError(
                f"the {kind} starts heading {dth:+.2f} rad from the robot's heading; at most "
                f"{0.5 * lim.heading_error_max_rad:.2f} rad (half limits.heading_error_max_rad) "
                "can be followed: turn the robot first")
        if off_m > 0.5 * lim.tracking_error_max_m:
            raise CommandError(
                f"the {kind} starts {off_m:.2f} m from the robot; at most "
                f"{0.5 * lim.tracking_error_max_m:.2f} m (half limits.tracking_error_max_m) "
                "can be followed: plan it relative to the robot or from where it stands")

    def stop_plan(self, plan: TrajectoryPlan, start_index: int,
                  decel_mps2: float | None = None) -> StopPlan:
        """Decelerate along ``plan.path`` at ``decel_mps2`` (default: the
        plan's deceleration limit) from the reference speed at
        ``start_index`` to rest (trapezoidal ramp)."""
        n = plan.grid.shape[0]
        k = min(max(start_index, 0), n - 1)
        s0 = float(plan.s_m[k])
        v0 = max(0.0, float(plan.grid[k, 3]))
        d = plan.decel_mps2 if decel_mps2 is None else min(plan.decel_mps2, decel_mps2)
        dt = 1.0 / self.cfg.loop.rate_hz
        t = np.arange(int(math.ceil(v0 / d / dt)) + 1) * dt
        v = np.maximum(v0 - d * t, 0.0)
        t_stop = v0 / d
        tt = np.minimum(t, t_stop)
        s = np.minimum(s0 + v0 * tt - 0.5 * d * tt * tt, plan.path.length_m)
        acc = np.where(v > 0.0, -d, 0.0)
        x, y, th, kappa, dkappa = plan.path.evaluate(s)
        grid = np.column_stack((x, y, th, v, kappa * v, acc, dkappa * v * v + kappa * acc))
        return StopPlan(grid=np.ascontiguousarray(grid), start_index=k)

    # -- commands --------------------------------------------------------------------
    def start(self, spec: Mapping[str, Any],
              commit: Callable[[], bool] | None = None) -> dict[str, Any]:
        """Plan ``spec`` from the current pose and drive it (IDLE only).

        Planning runs outside the command lock, so a stop or estop never
        waits for it; a stop or estop that arrives while it plans wins (the
        plan is dropped). ``commit`` (the control server's deadline) is asked
        last, just before arming: False drops the plan too."""
        with self._cmd_lock:
            loop = self._require_open()
            self._refuse_start(loop)
            est = self.estimator
            pose = (est.x_m, est.y_m, est.theta_rad)
            generation = self._stop_generation
        plan = self.plan(spec, pose)
        with self._cmd_lock:
            if self._stop_generation != generation:
                raise CommandError("a stop arrived while the trajectory was planned; "
                                   "not started")
            self._refuse_start(loop)
            self._check_ready()
            if commit is not None and not commit():
                raise CommandError("planning ran past its deadline; not started")
            loop.post(plan)
            self._arm(loop)
            return {"state": loop.state.value, "duration_s": plan.duration_s,
                    "type": spec["type"], "points": int(plan.grid.shape[0])}

    def excite(self, excitation: Any) -> dict[str, Any]:
        """Drive ``excitation`` (a slipd.excitation.Excitation: slipd
        identify's scripted torque) from IDLE, with every check of a start:
        refused unless IDLE and the drives can arm. The loop records it and
        brakes to rest at its end (or at any stop)."""
        with self._cmd_lock:
            loop = self._require_open()
            self._refuse_start(loop)
            self._check_ready()
            loop.post(excitation)
            self._arm(loop)
            return {"state": loop.state.value, "stage": excitation.stage,
                    "duration_s": excitation.duration_s}

    @staticmethod
    def _refuse_while_moving(loop: ControlLoop, what: str) -> None:
        """``what`` is refused while the at-rest test a stop ends on says the
        robot moves (rolling on after a category 0 stop, pushed, sliding)."""
        moving = loop.moving_s()
        if moving is not None:
            raise CommandError(f"cannot {what}: the robot has been moving for {moving:.1f} s "
                               f"({loop.motion_text()}); wait until it stands")

    @staticmethod
    def _refuse_start(loop: ControlLoop) -> None:
        if loop.state is not State.IDLE:
            raise CommandError(f"cannot start: state is {loop.state.value}"
                               + (" (reset first)" if loop.state in
                                  (State.FAULT, State.ESTOP) else ""))

    def set_velocity(self, v_mps: float, w_radps: float,
                     timeout_s: float | None = None) -> dict[str, Any]:
        """Velocity-command mode: the reference ramps to (v, w) within the
        acceleration limits. Without a new command within ``timeout_s``
        (default ``limits.command_timeout_s``; 0 = none) it ramps to rest and
        holds, still armed."""
        lim = self.cfg.limits
        try:
            v, w = float(v_mps), float(w_radps)
            to = lim.command_timeout_s if timeout_s is None else float(timeout_s)
        except (TypeError, ValueError):
            raise CommandError(f"velocity command needs numbers, got {v_mps!r}, {w_radps!r}") \
                from None
        if not (math.isfinite(v) and abs(v) <= lim.v_max_mps):
            raise CommandError(f"v_mps={v_mps!r} must be within +-{lim.v_max_mps:g} m/s")
        if not (math.isfinite(w) and abs(w) <= lim.w_max_radps):
            raise CommandError(f"w_radps={w_radps!r} must be within +-{lim.w_max_radps:g} rad/s")
        if not (math.isfinite(to) and 0 <= to <= 60):
            raise CommandError(f"timeout_s={timeout_s!r} must be in [0, 60] s (0 = none)")
        with self._cmd_lock:
            loop = self._require_open()
            cmd = VelocityCommand(v, w, to, self._clock())
            st = loop.state
            in_velocity_mode = loop.telemetry.mode == "velocity" or (
                st is State.ARMING and loop.plan is None)
            if st is State.IDLE:
                self._check_ready()
                loop.post(cmd)
                self._arm(loop)
            elif st in (State.ARMING, State.RUNNING, State.STOPPING) and in_velocity_mode:
                loop.post(cmd)
                if st is State.STOPPING:
                    loop.transition(State.RUNNING)
            else:
                raise CommandError(f"cannot take a velocity command: state is {st.value}"
                                   + (" running a trajectory; stop first"
                                      if loop.telemetry.mode == "trajectory" else ""))
            return {"state": loop.state.value, "v_mps": v, "w_radps": w, "timeout_s": to}

    def stop(self) -> dict[str, Any]:
        """RUNNING -> STOPPING (decelerate along the path at d_max or what the
        floor allows, then disarm; with ``[stop] operator = 0`` the loop idles
        the drives at once); ARMING -> IDLE. Anything else is left as it is
        (FAULT_STOP is braking already)."""
        self._stop_generation += 1  # a start being planned now must not arm after this
        with self._cmd_lock:
            loop = self._require_open()
            st = loop.state
            if st is State.ARMING:
                if loop.transition(State.IDLE):
                    loop._zero_and_idle()
            elif st is State.RUNNING:
                plan = loop.plan
                # A governed plan brakes through its own governor in the loop,
                # so only an ungoverned one needs a deceleration grid.
                if plan is not None and plan.governor is None and \
                        loop.telemetry.mode == "trajectory":
                    lead = max(2, int(0.01 * self.cfg.loop.rate_hz))
                    # At the plan's deceleration or what the floor allows.
                    loop.post(self.stop_plan(plan, int(loop.telemetry.index) + lead,
                                             loop.floor_decel_mps2()))
                else:
                    loop.post(StopPlan(grid=None, start_index=0))
                loop.transition(State.STOPPING)
            return {"state": loop.state.value}

    def estop(self) -> dict[str, Any]:
        """Send the drives' Estop now (from this thread, so it works even if
        the loop is stuck) and latch ESTOP until reset()."""
        loop = self._require_open()
        self._stop_generation += 1  # a start being planned now must not arm after this
        errors = []
        for d in self.drivers or ():
            try:
                d.estop()
            except Exception as exc:  # noqa: BLE001 - try every drive
                errors.append(" ".join(str(exc).split()))
        with self._cmd_lock:
            loop.transition(State.ESTOP)
            loop.limiter.reset()
        # Logged by housekeeping, not here: a log record is a handler lock
        # and a write, which under load held the reply to an estop for 10-15 ms.
        if errors:
            self._warnings.append({"code": 0, "message": _clip("estop: " + "; ".join(errors)),
                                   "t_s": self._clock()})
        self._events.append(("log", "ESTOP" + (f" (send errors: {'; '.join(errors)})"
                                               if errors else "")))
        return {"state": loop.state.value, "send_errors": errors}

    def reset(self) -> dict[str, Any]:
        """FAULT / ESTOP -> IDLE: clear drive errors, drives idle, loop restarted
        if it had died. In IDLE: clear the errors the drives latched on their
        own (a watchdog that expired while no daemon fed it; Clear_Errors to
        an idle drive changes nothing else). Elsewhere a no-op. ``cleared``
        names the drives that reported errors when it was sent."""
        with self._cmd_lock:
            loop = self._require_open()
            st = loop.state
            if st not in (State.FAULT, State.ESTOP, State.IDLE):
                return {"state": st.value, "cleared": []}
            self._refuse_while_moving(loop, "reset")
            cleared = [r.name for r in (loop.left, loop.right) if r.errors]
            self._cleared_at = self._clock()
            for d in self.drivers or ():
                try:
                    d.clear_faults()
                    d.disarm()
                except Exception as exc:  # noqa: BLE001
                    raise CommandError(f"reset: cannot reach the drives: {exc}") from None
            est = self.estimator
            if est is not None and not all(math.isfinite(v) for v in
                                           (est.x_m, est.y_m, est.theta_rad)):
                est.reset(0.0, 0.0, None)  # heading from the next IMU yaw
                est.relocalise()  # and the position from the next fix
                self._warn("the pose estimate was not finite: restarted at (0, 0) m until the "
                           "next position fix (or slipctl pose set X Y)")
            if st is not State.IDLE:
                loop.transition(State.IDLE)
            if not loop.alive:
                loop.start()
            return {"state": loop.state.value, "cleared": cleared}

    def clear_errors(self) -> dict[str, Any]:
        """Clear the drives' latched errors (odrivetool's clear_errors): in
        IDLE, where a drive that reports an error refuses arming and reset()
        has nothing to leave; FAULT and ESTOP keep their state (reset()
        leaves them). Refused while driving."""
        with self._cmd_lock:
            loop = self._require_open()
            if loop.state in DRIVING:
                raise CommandError(f"cannot clear drive errors while {loop.state.value}; "
                                   "stop first")
            before = {r.name: r.errors for r in (loop.left, loop.right)}
            self._cleared_at = self._clock()
            for d in self.drivers or ():
                try:
                    d.clear_faults()
                except Exception as exc:  # noqa: BLE001
                    raise CommandError(f"clear errors: cannot reach the drives: {exc}") \
                        from None
            return {"state": loop.state.value,
                    "cleared": {k: v for k, v in before.items() if v}}

    def set_gains(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """Apply some gains (names as slipd.gains); invalid values raise
        CommandError and leave every gain as it was."""
        if not isinstance(values, Mapping) or not values:
            raise CommandError(f"set_gains needs a non-empty mapping of gains, got {values!r}")
        with self._cmd_lock:
            self._require_open()
            c = self.controller
            assert c is not None and self.loop is not None
            try:
                g = gains_from_dict(values, base=c.gains, numbers_only=True,
                                    ranges=self.cfg.gain_ranges())
                self._check_gain_limits(g)
                c.set_gains(g)
            except ValueError as exc:
                raise CommandError(str(exc)) from None
            self.loop.limiter.tau_max_nm = float(g.tau_max)
            return gains_to_dict(c.gains)

    def _check_gain_limits(self, g: Any) -> None:
        """Runtime gains stay within what the configuration allows: the
        configured torque limit is a ceiling (the drives and the mechanics
        were sized for it), and the weight projection stays on and below
        the weight-norm fault limit if it was configured on."""
        base = self.cfg.gains()
        if not g.tau_max <= base.tau_max:
            raise ValueError(f"invalid gain tau_max={g.tau_max:g}: at most the configured "
                             f"controller.gains tau_max = {base.tau_max:g} N m")
        if base.w_max > 0 and not 0 < g.w_max < self.cfg.limits.weight_norm_max:
            raise ValueError(f"invalid gain w_max={g.w_max:g}: must be in (0, "
                             f"{self.cfg.limits.weight_norm_max:g}) (limits.weight_norm_max; "
                             "projection was configured on)")

    def get_gains(self) -> dict[str, Any]:
        c = self.controller
        if c is None:
            raise CommandError("the supervisor is not running")
        return gains_to_dict(c.gains)

    def _weights_file(self, name: str | None) -> Path:
        """The file a client means: a plain name in the state directory
        (default: the checkpoint), never a path."""
        if name is None:
            return self.cfg.weights_path
        try:
            return file_in(self.cfg.state.directory, name, "weights file")
        except ValueError as exc:
            raise CommandError(str(exc)) from None

    def save_weights(self, name: str | None = None) -> dict[str, Any]:
        """Write the weights to ``name`` in the state directory now (default:
        the checkpoint). The file is written outside the command lock: a stop
        never waits for a disk."""
        self._require_open()
        target = self._weights_file(name)
        if self._checkpoint("command", target) is None:
            raise CommandError(self._checkpoint_error or
                               "this controller has no network weights")
        return {"path": str(target), "weight_norm": self._weight_norm()}

    def load_weights(self, name: str | None = None,
                     commit: Callable[[], bool] | None = None) -> dict[str, Any]:
        """Restore weights from ``name`` in the state directory (default: the
        checkpoint); not while driving. The file is read and checked
        outside the command lock; ``commit`` as for start()."""
        loop = self._require_open()
        target = self._weights_file(name)
        c = self.controller
        assert c is not None
        if not _has_network(c):
            raise CommandError("this controller has no network weights")
        try:
            w = read_weights(target, c)
        except WeightsFileError as exc:
            raise CommandError(str(exc)) from None
        wn = float(np.linalg.norm(w))
        bound = self._weight_norm_bound()
        if not wn <= bound:
            raise CommandError(f"{target}: weight norm {wn:.4g} exceeds {bound:.6g} "
                               "(controller.gains.w_max, or limits.weight_norm_max)")
        with self._cmd_lock:
            if loop.state in DRIVING:
                raise CommandError(f"cannot load weights while {loop.state.value}; stop first")
            if commit is not None and not commit():
                raise CommandError("loading ran past its deadline; weights unchanged")
            c.set_weights(w)
        return {"path": str(target), "weight_norm": wn}

    # -- flight recorder ------------------------------------------------------------
    def _recording_path(self, prefix: str, name: str | None = None) -> Path:
        d = self.cfg.recordings_dir
        if name is None:
            stamp = time.strftime("%Y%m%d-%H%M%S") + f"-{int(time.time() * 1000) % 1000:03d}"
            return d / f"{prefix}-{stamp}.mcap"
        # Only a file name: the daemon writes nowhere but its recordings directory.
        try:
            return file_in(d, name, "recording")
        except ValueError as exc:
            raise CommandError(str(exc)) from None

    def _write_recording(self, path: Path, reason: str, seconds: float | None,
                         meta: Mapping[str, Any], done: Callable[[], None]) -> None:
        """Snapshot the ring buffer now (one copy); encode and write the MCAP
        file from the recording worker (by a child process unless in
        lockstep), then call ``done`` there."""
        from slipd.telemetry.dump_writer import write_in_child
        from slipd.telemetry.mcap_writer import write_mcap
        from slipd.telemetry.worker import WorkerBusy

        assert self.recorder is not None
        cols = self.recorder.snapshot(seconds)
        faults = list(self._faults)
        meta = {**meta, "config_source": self.cfg.source, "config": self._config_doc()}
        offset = self._unix_offset_s()
        rate = self.recorder.rate_hz
        compression = self.cfg.telemetry.compression
        write = write_in_child if self.recordings_in_child else write_mcap

        def job() -> None:
            try:
                write(path, cols, rate, reason, meta, compression=compression,
                      faults=faults, time_offset_s=offset)
            except OSError as exc:
                self._recordings["error"] = f"cannot write {path}: {exc.strerror or exc}"
                self._warn(self._recordings["error"])
                return
            self._prune_recordings(protect=path)
            done()

        try:
            self._rec_worker.submit(job)
        except WorkerBusy as exc:
            self._recordings["error"] = f"{path.name} not written: {exc}"
            self._warn(self._recordings["error"])

    def _prune_recordings(self, protect: Path | None = None) -> None:
        """Keep the recordings directory within recorder.keep_files and
        keep_bytes (slipd.retention), the oldest going first, never
        ``protect`` (the file just written)."""
        from slipd.retention import prune

        rc = self.cfg.recorder
        removed, left = prune(self.cfg.recordings_dir, rc.keep_files, rc.keep_bytes, protect)
        for p in removed:
            log.info("recordings over budget: removed %s", p.name)
        self._recordings["removed"] += len(removed)
        self._recordings["directory_files"] = left.files
        self._recordings["directory_bytes"] = left.bytes

    def _config_doc(self) -> Any:
        """The configuration as recordings keep it (JSON-able)."""
        return json.loads(json.dumps(self.cfg.as_dict(), default=str))

    def flush_recordings(self) -> None:
        """Wait until the recordings asked for so far are on disk."""
        self._rec_worker.flush()

    def _dump_fault_recording(self, fault: Fault) -> None:
        if self.recorder is None:
            return
        path = self._recording_path(f"fault-{int(fault.code)}")

        def done() -> None:
            self._recordings["fault_dumps"] += 1
            self._recordings["last_fault_dump"] = str(path)
            log.error("flight recorder dumped to %s", path)

        self._write_recording(path, f"fault {int(fault.code)}: {fault.reason}", None,
                              {"fault": fault.as_dict()}, done)

    def record(self, seconds: float | None = None, name: str | None = None) -> dict[str, Any]:
        """Record the next ``seconds`` of every cycle (at most the recorder's
        length) to a file in the recordings directory; returns its path at
        once, the file appears (atomically) when the time is up."""
        self._require_open()
        cap = self.cfg.telemetry.recorder_s
        sec = cap if seconds is None else float(seconds)
        if not (math.isfinite(sec) and 0 < sec <= cap):
            raise CommandError(f"seconds={seconds!r} must be in (0, {cap:g}] "
                               "(telemetry.recorder_s)")
        path = self._recording_path("record", name)
        with self._record_lock:
            if self._pending_record is not None:
                raise CommandError(f"a recording to {self._pending_record[2]} is under way")
            self._pending_record = (self._clock() + sec, sec, path)
        return {"path": str(path), "seconds": sec}

    def record_stop(self) -> dict[str, Any]:
        """Write the on-demand recording now, with what it has so far."""
        with self._record_lock:
            pending = self._pending_record
            if pending is None:
                raise CommandError("no recording is under way")
            due, sec, path = pending
            self._pending_record = (self._clock(), sec - max(0.0, due - self._clock()),
                                    path)
        self._finish_pending_record(self._clock())
        return {"path": str(path)}

    def _finish_pending_record(self, now: float) -> None:
        with self._record_lock:
            pending = self._pending_record
            if pending is None or now < pending[0] or self.recorder is None:
                return
            self._pending_record = None
        _, sec, path = pending

        def done() -> None:
            self._recordings["last_record"] = str(path)

        self._write_recording(path, "on demand", sec, {}, done)

    def position_fix(self, x_m: float, y_m: float, t_s: float | None = None,
                     sigma_m: float | None = None) -> int:
        """An absolute position fix [m] taken at monotonic time ``t_s`` (default
        now), 1-sigma ``sigma_m`` (default estimation.position_fix_noise_m);
        returns its id (the estimator's fix_outcome)."""
        est = self.estimator
        if est is None:
            raise CommandError("the supervisor is not running")
        ws = self.cfg.limits.workspace_half_width_m
        for name, v in (("x_m", x_m), ("y_m", y_m), ("t_s", t_s), ("sigma_m", sigma_m)):
            if v is None and name in ("t_s", "sigma_m"):
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise CommandError(f"position fix {name}={v!r} must be a finite number")
        for name, v in (("x_m", x_m), ("y_m", y_m)):
            if abs(v) > ws:
                raise CommandError(f"position fix {name}={v!r} is outside the workspace "
                                   f"|x|, |y| <= {ws:g} m (limits.workspace_half_width_m)")
        now = self._clock()
        if t_s is not None:
            age = now - float(t_s)
            max_age = self.cfg.estimation.fix_max_age_s
            if not -FIX_FUTURE_TOLERANCE_S <= age <= max_age:
                raise CommandError(
                    f"position fix t_s={t_s!r} is {abs(age):.3g} s "
                    f"{'in the future' if age < 0 else 'old'}; a fix's time stamp must be "
                    f"within {max_age:g} s (estimation.fix_max_age_s) before now and "
                    f"{FIX_FUTURE_TOLERANCE_S:g} s after it, on the daemon's monotonic clock")
        try:  # the core bounds sigma_m to [0.001, 100] m
            return int(est.add_fix(float(x_m), float(y_m), now if t_s is None else float(t_s),
                                   sigma_m))
        except (TypeError, ValueError) as exc:
            raise CommandError(str(exc)) from None

    def _frame_consistent(self) -> bool:
        """The pose is in the frame the fixes are in: a fix has placed it (or
        an operator has) and localisation is not lost."""
        est, loop = self.estimator, self.loop
        if est is None or loop is None:
            return False
        return not est.relocalise_pending and not loop.localisation_lost()

    def fix(self, x_m: float, y_m: float, sigma_m: float | None = None,
            wait_s: float = 1.0) -> dict[str, Any]:
        """An operator's position fix, true now: queued like any other, then
        its outcome once the loop has applied it (``used``, ``relocalised``,
        ``gated`` with how many sigma off, ``dropped``, or ``pending`` after
        ``wait_s`` seconds) and the pose after it."""
        est = self.estimator
        if est is None:
            raise CommandError("the supervisor is not running")
        fid = self.position_fix(x_m, y_m, None, sigma_m)
        # The wall clock bounds the wait: a lockstep clock stands still
        # unless something steps the rig.
        deadline = time.monotonic() + wait_s
        outcome, d = est.fix_outcome(fid)
        while outcome == "pending" and time.monotonic() < deadline:
            time.sleep(0.002)
            outcome, d = est.fix_outcome(fid)
        out: dict[str, Any] = {"outcome": outcome, "distance_sigma": d,
                               "pose": {"x_m": est.x_m, "y_m": est.y_m,
                                        "sigma_m": est.position_sigma_m},
                               "gated_in_row": est.gated_in_row}
        if outcome == "gated":
            out["reason"] = (f"{d:.1f} sigma from the estimate, beyond estimation.fix_gate_sigma"
                             f" = {self.cfg.estimation.fix_gate_sigma:g}; {est.gated_in_row} "
                             "gated in a row (slipctl pose set or slipctl relocalise to take it)")
        elif outcome == "dropped":
            out["reason"] = "older than estimation.fix_max_age_s or before the estimator's history"
        elif outcome == "pending":
            out["reason"] = f"not applied within {wait_s:g} s (is the loop running?)"
        return out

    def pose_set(self, x_m: float, y_m: float, theta_rad: float | None = None) -> dict[str, Any]:
        """The robot is at (x_m, y_m), heading theta_rad (None: the next IMU
        yaw sets it). IDLE only; the fixes after it go through the gate."""
        with self._cmd_lock:
            loop = self._require_open()
            if loop.state is not State.IDLE:
                raise CommandError(f"cannot set the pose while {loop.state.value}; stop first")
            ws = self.cfg.limits.workspace_half_width_m
            for name, v in (("x_m", x_m), ("y_m", y_m), ("theta_rad", theta_rad)):
                if v is None and name == "theta_rad":
                    continue
                if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                        not math.isfinite(v):
                    raise CommandError(f"pose {name}={v!r} must be a finite number")
            for name, v in (("x_m", x_m), ("y_m", y_m)):
                if abs(v) > ws:
                    raise CommandError(f"pose {name}={v!r} is outside the workspace |x|, |y| <= "
                                       f"{ws:g} m (limits.workspace_half_width_m)")
            if theta_rad is not None and abs(theta_rad) > MAX_HEADING_RAD:
                raise CommandError(f"pose theta_rad={theta_rad!r} is beyond "
                                   f"{MAX_HEADING_RAD:.4g} rad")
            est = self.estimator
            assert est is not None
            old = (est.x_m, est.y_m)
            loop.cycle.reset_estimator(float(x_m), float(y_m),
                                       None if theta_rad is None else float(theta_rad))
            jump = math.hypot(x_m - old[0], y_m - old[1])
            self._on_relocalised({"kind": "pose set", "jump_m": jump, "state": "idle",
                                  "x_m": float(x_m), "y_m": float(y_m)})
            return {"pose": {"x_m": est.x_m, "y_m": est.y_m, "theta_rad": est.theta_rad,
                             "sigma_m": est.position_sigma_m}, "jump_m": jump}

    def relocalise(self) -> dict[str, Any]:
        """The next position fix sets the pose whatever the gate says (fused
        if it agrees with the estimate, jumped to if not; while driving, a
        jump beyond limits.tracking_error_max_m faults)."""
        with self._cmd_lock:
            self._require_open()
            est = self.estimator
            assert est is not None
            est.relocalise()
            return {"relocalise_pending": True, "gated_in_row": est.gated_in_row}

    def wait_for_state(self, states: State | Iterable[State], timeout_s: float) -> State:
        """Block until the state is one of ``states`` (or timeout); returns the state."""
        want = {states} if isinstance(states, State) else set(states)
        loop = self._require_open()
        deadline = time.monotonic() + timeout_s
        while loop.state not in want and time.monotonic() < deadline:
            time.sleep(0.005)
        return loop.state

    # -- status --------------------------------------------------------------------
    @property
    def state(self) -> State:
        return self._require_open().state

    @property
    def fault(self) -> Fault | None:
        return self._require_open().fault

    def _weight_norm(self) -> float:
        c = self.controller
        return float(np.linalg.norm(c.get_weights())) if c is not None else 0.0

    def _localisation_status(self, loop: ControlLoop, est: CoreEstimator) -> dict[str, Any]:
        lost = loop.localisation_lost()
        state = ("lost" if lost else "awaiting the first fix" if est.relocalise_pending and
                 est.fixes_used == 0 else "relocalise pending" if est.relocalise_pending
                 else "consistent")
        return {"state": state,
                "message": f"localisation lost ({lost} fixes gated in a row)" if lost else state,
                "gated_in_row": est.gated_in_row, "relocalisations": est.relocalisations,
                "last_distance_sigma": est.last_distance_sigma,
                "recent": list(self._relocalise_log)}

    def thread_ids(self) -> list[int]:
        """Native ids of the daemon's threads (loop, housekeeping, IMU reader,
        CAN receive) for CPU accounting."""
        ids = []
        for t in (getattr(self.loop, "_thread", None), self._hk_thread,
                  getattr(self.imu, "_thread", None), getattr(self.live, "thread", None),
                  getattr(self.metrics, "thread", None)):
            if isinstance(t, threading.Thread) and t.native_id is not None:
                ids.append(t.native_id)
        for d in self.drivers or ():
            att = getattr(d, "_attachment", None)
            notifier = getattr(att, "notifier", None)
            for r in getattr(notifier, "_readers", []) or []:
                if isinstance(r, threading.Thread) and r.native_id is not None:
                    ids.append(r.native_id)
        return sorted(set(ids))

    def status(self) -> dict[str, Any]:
        loop = self._require_open()
        tel = loop.telemetry
        est = self.estimator
        assert est is not None
        st = loop.state
        fault = loop.fault
        stats = loop.timer_stats()
        plan = loop.plan
        now = self._clock()
        out: dict[str, Any] = {
            "state": st.value,
            # the loop's clock at its last cycle [s]: what position fixes' t_s is on
            "t_s": tel.t_s,
            "mode": tel.mode,
            "fault": _clipped_fault(fault) if fault is not None else None,
            "faults_recent": list(self._faults),
            "warnings": [{**w, "age_s": now - w["t_s"]} for w in self._warnings],
            "warnings_dropped": self._warnings_dropped,
            "trajectory": None if plan is None else {
                "spec": plan.spec, "duration_s": plan.duration_s,
                "progress_s": int(tel.index) / self.cfg.loop.rate_hz,
            },
            "velocity_command_timed_out": bool(tel.command_timed_out),
            "health": loop.health.status(),
            "pose": {"x_m": est.x_m, "y_m": est.y_m, "theta_rad": est.theta_rad,
                     "sigma_m": est.position_sigma_m},
            "velocity": {"v_mps": est.v_mps, "w_radps": est.w_radps,
                         "v_odometry_mps": est.v_odo_mps},
            "wheels": {"nu_mps": [tel.nu_l_mps, tel.nu_r_mps],
                       "slip": [est.slip_l, est.slip_r], "slip_mean": est.slip_mean,
                       "slip_sigma": est.slip_sigma},
            # The reference the loop follows; none while it follows none
            # (IDLE, ARMING, after a fault), whatever the last one was.
            "reference": {"x_m": tel.ref_x_m, "y_m": tel.ref_y_m,
                          "theta_rad": tel.ref_theta_rad, "v_mps": tel.ref_v_mps,
                          "w_radps": tel.ref_w_radps}
            if st in (State.RUNNING, State.STOPPING, State.FAULT_STOP) else None,
            "stop": None if loop.last_stop is None else dict(loop.last_stop),
            "tracking": {"x_e_m": tel.x_e_m, "y_e_m": tel.y_e_m, "th_e_rad": tel.th_e_rad,
                         "max_pose_error_m": tel.max_pose_error_m},
            "torque": {"tau_nm": [tel.tau_l_nm, tel.tau_r_nm],
                       "law_nm": [tel.tau_law_l_nm, tel.tau_law_r_nm],
                       "saturated": bool(tel.saturated), "rate_limited": bool(tel.torque_limited)},
            "network": {"kind": self.cfg.controller.kind, "weight_norm": self._weight_norm(),
                        "g_hat_nm": [tel.g_hat_l_nm, tel.g_hat_r_nm]},
            "traction": self._traction_status(loop),
            "estimation": {"heading_source": est.heading_source, "fixes_used": est.fixes_used,
                           "fixes_dropped": est.fixes_dropped, "fixes_gated": est.fixes_gated,
                           "localisation": self._localisation_status(loop, est),
                           "steady_slip": {"mean": est.steady_slip_mean,
                                           "sigma": est.steady_slip_sigma,
                                           "wheels": [est.steady_slip_l, est.steady_slip_r],
                                           "note": self.steady_slip_note}},
            "drives": [self._drive_status(d, r) for d, r in
                       zip(self.drivers or (), (loop.left, loop.right), strict=False)],
            "arm_check_pending": self.arm_check_pending(),
            "imu": self._imu_status(tel),
            "can": self._can_status(),
            "loop": self._loop_status(loop, stats),
            "weights": {"path": str(self.cfg.weights_path), "restored": self.weights_restored,
                        "note": self.weights_note, "checkpoints": self._checkpoints,
                        "last_checkpoint_age_s": None if self._last_checkpoint_s is None
                        else self._clock() - self._last_checkpoint_s,
                        "error": self._checkpoint_error},
            "config": self.cfg.source,
            "recording": {**self._recordings,
                          "pending": None if self._pending_record is None
                          else str(self._pending_record[2]),
                          "directory": str(self.cfg.recordings_dir), "format": "mcap",
                          "keep_files": self.cfg.recorder.keep_files,
                          "keep_bytes": self.cfg.recorder.keep_bytes},
            "position_udp": None if self.position_udp is None else self.position_udp.status(),
            "telemetry": {"live": None if self.live is None else self.live.url,
                          "metrics": None if self.metrics is None else self.metrics.url},
        }
        return out

    def odometry(self) -> dict[str, Any]:
        """The part of :meth:`status` a base controller publishes at tens of
        hertz (slipd ros2-bridge's odom, tf, joint_states), at a fraction of
        its cost: state, the loop's clock, pose, velocity, rim speeds, the
        drives' wheel angles, torques."""
        loop = self._require_open()
        tel = loop.telemetry
        est = self.estimator
        assert est is not None
        angles = []
        for d in self.drivers or ():
            # a drive's own cheap accessor where it has one (ODrive): the
            # whole snapshot decodes its error words, most of this request's cost
            angle = getattr(d, "wheel_angle_rad", None)
            try:
                angles.append(_finite_or_none(angle() if callable(angle)
                                              else d.snapshot().wheel_angle_rad))
            except Exception:  # noqa: BLE001 - a drive that cannot say has no angle
                angles.append(None)
        return {
            "state": loop.state.value, "t_s": tel.t_s,
            "pose": {"x_m": est.x_m, "y_m": est.y_m, "theta_rad": est.theta_rad,
                     "sigma_m": est.position_sigma_m},
            "velocity": {"v_mps": est.v_mps, "w_radps": est.w_radps},
            "wheels": {"nu_mps": [tel.nu_l_mps, tel.nu_r_mps]},
            "drives": [{"wheel_angle_rad": a} for a in angles],
            "torque": {"tau_nm": [tel.tau_l_nm, tel.tau_r_nm]},
        }

    def _traction_status(self, loop: ControlLoop) -> dict[str, Any]:
        """mu_hat per wheel with its confidence (slipd.traction), and the
        reference governor's time scaling and lead (slipd.governor)."""
        e = loop.traction.estimate
        plan = loop.plan
        gov = plan.governor if plan is not None and loop.telemetry.mode == "trajectory" \
            else None
        out: dict[str, Any] = {
            "mu_hat": [float(e.mu_hat[0]), float(e.mu_hat[1])],
            "confidence": [float(e.confidence[0]), float(e.confidence[1])],
            "sliding": [bool(e.sliding[0]), bool(e.sliding[1])],
            "mu_observed": [float(e.mu_obs[0]), float(e.mu_obs[1])],
            "governor": {"enabled": self.cfg.governor.enabled, "active": gov is not None},
        }
        if gov is not None:
            o = gov.output
            out["governor"].update({
                "time_scale": float(o.time_scale), "lead_m": float(o.lead_m),
                "s_ref_m": float(o.s_ref_m), "s_robot_m": float(o.s_robot_m),
                "path_length_m": float(gov.length_m),
                "virtual_time_s": float(o.virtual_time_s),
                "accel_limit_mps2": _finite_or_none(o.accel_limit_mps2),
                "decel_limit_mps2": _finite_or_none(o.decel_limit_mps2),
                "stopping": bool(gov.stopping), "done": bool(o.done),
                # grip before slip: the bound braking is planned
                # from, the grip the floor has shown, the probes
                "mu_lcb": _finite_or_none(o.mu_lcb), "mu_shown": float(o.mu_shown),
                "probing": bool(o.probing), "probes": int(o.probes),
                "mu_map_ahead": _finite_or_none(o.mu_map_ahead),
            })
        if self.traction_map is not None:
            with self._map_lock:
                out["traction_map"] = self.traction_map.summary(self._clock())
        return out

    def _drive_status(self, d: WheelDriver, r: Any) -> dict[str, Any]:
        try:
            s = d.snapshot()
        except Exception as exc:  # noqa: BLE001
            return {"name": r.name, "error": str(exc)}
        # CiA 402: axis_state is the statusword, named by its 402 state
        named = getattr(d, "state_name", None)
        hb_age = s.ages.get("heartbeat", math.inf)
        # No heartbeat within the timeout: what the last one said is old news.
        silent = not hb_age <= self.cfg.drives.heartbeat_timeout_s
        return {
            "name": r.name, "node_id": r.node,
            "status": "silent" if silent else s.status.value,
            "silent": silent,
            "silent_for_s": _finite_or_none(hb_age) if silent else None,
            "axis_state": s.axis_state,
            "axis_state_name": named() if named is not None else axis_state_name(s.axis_state),
            "errors": s.errors, "error_names": list(s.error_names),
            "heartbeat_age_s": _finite_or_none(s.ages.get("heartbeat", math.inf)),
            "encoder_age_s": _finite_or_none(s.ages.get("encoder", math.inf)),
            "wheel_speed_rad_s": _finite_or_none(s.wheel_speed_rad_s),
            "wheel_angle_rad": _finite_or_none(s.wheel_angle_rad),
            "torque_command_nm": s.torque_command_nm,
            "malformed_frames": s.malformed_frames,
        }

    def _imu_status(self, tel: Any) -> dict[str, Any]:
        if self.imu is None:
            return {"present": False}
        s = self.imu.snapshot()
        return {
            "present": True, "connected": s.connected, "port": s.port_path,
            "age_s": _finite_or_none(tel.imu_age_s), "degraded": bool(tel.imu_degraded),
            "yaw_rad": _finite_or_none(s.yaw_rad), "yaw_rate_rad_s": _finite_or_none(
                s.yaw_rate_rad_s),
            "disconnects": s.disconnects, "reconnects": s.reconnects, "packets": s.packets,
            "bad_checksums": s.bad_checksums, "dropped_bytes": s.dropped_bytes,
            "last_error": s.last_error,
        }

    def _loop_status(self, loop: ControlLoop, stats: Any) -> dict[str, Any]:
        tel = loop.telemetry
        out: dict[str, Any] = {
            "alive": loop.alive, "died": loop.died, "rate_hz": self.cfg.loop.rate_hz,
            "realtime_denied": list(loop.realtime_denied), "cycles": tel.cycles,
            "busy_max_us": tel.busy_max_us,
            "busy_mean_us": tel.busy_sum_s / tel.cycles * 1e6 if tel.cycles else 0.0,
            "send_errors": tel.send_errors,
            "gc": {"collections": tel.gc_collections, "young_max_us": tel.gc_young_max_us,
                   "full_max_us": tel.gc_full_max_us},
        }
        if stats is not None:
            out.update({
                "timer_cycles": int(stats.cycles), "overruns": int(stats.overruns),
                "consecutive_overruns": int(stats.consecutive_overruns),
                "skipped_periods": int(stats.skipped_periods),
                "period_jitter_p50_us": stats.period_jitter_p50_us,
                "period_jitter_p99_us": stats.period_jitter_p99_us,
                "period_jitter_max_us": stats.period_jitter_max_us,
                "latency_p50_us": stats.latency_p50_us, "latency_p99_us": stats.latency_p99_us,
                "latency_max_us": stats.latency_max_us,
            })
        return out


def _has_active_notifier(bus: Any) -> bool:
    import can

    find = getattr(can.Notifier, "find_instances", None)
    return bool(find) and any(not n.stopped for n in find(bus))


def _has_network(c: Controller) -> bool:
    return c.kind in ("nn", "nn-norobust", "nn-residual")


def _spec_in(spec: Mapping[str, Any], key: str, lo: float, hi: float) -> float:
    x = _spec_number(spec, key)
    if not lo <= x <= hi:
        raise CommandError(f"{key}={x!r} must be in [{lo:g}, {hi:g}]")
    return x


def _direction(spec: Mapping[str, Any]) -> int:
    d = spec.get("direction", 1)
    if isinstance(d, bool) or d not in (1, -1):
        raise CommandError(f"direction={d!r} must be 1 or -1")
    return int(d)


def _points(raw: Any, half_width_m: float) -> np.ndarray:
    """Waypoints: 2 to MAX_WAYPOINTS [x, y] pairs of finite numbers within
    the workspace (robot frame, before placing them at the pose)."""
    if not isinstance(raw, (list, tuple)) or not 2 <= len(raw) <= MAX_WAYPOINTS or not all(
            isinstance(p, (list, tuple)) and len(p) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)
            for p in raw):
        raise CommandError(f"points must be a list of 2 to {MAX_WAYPOINTS} [x, y] pairs of "
                           "numbers")
    pts = np.asarray(raw, dtype=float)
    if not np.all(np.isfinite(pts)) or np.max(np.abs(pts)) > half_width_m:
        raise CommandError(f"every waypoint coordinate must be finite and within "
                           f"+-{half_width_m:g} m (limits.workspace_half_width_m)")
    return pts


def _spec_number(spec: Mapping[str, Any], key: str) -> float:
    if key not in spec:
        raise CommandError(f"missing {key}")
    v = spec[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CommandError(f"{key}={v!r} must be a finite number")
    return float(v)


__all__ = ["MAX_TRAJECTORY_S", "CommandError", "Supervisor"]
