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
``set_gains(values)``               change gains at a step boundary
``get_gains()``                     all gains by name (slipd.gains)
``status()``                        everything a dashboard shows
``save_weights(path)``              atomic checkpoint now
``load_weights(path)``              restore (not while driving)
``position_fix(x, y, t_s, sigma)``  an absolute position fix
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
import logging
import math
import os
import threading
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from firmware_io.clock import Clock
from firmware_io.drivers import WheelDriver
from slipd import trajectory
from slipd._core import Controller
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
from slipd.recorder import FlightRecorder
from slipd.safety import DRIVING, Fault, State, WarningCode
from slipd.traction_map import TractionMap, TractionMapError
from slipd.weights import WeightsFileError, load_weights, save_weights

log = logging.getLogger("slipd.supervisor")

MAX_TRAJECTORY_S = 600.0
HOUSEKEEPING_PERIOD_S = 0.05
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
    ) -> None:
        self.cfg = cfg
        # One clock for the loop, the drive and IMU clients and every stamp
        # here; lockstep (slipd.lockstep) gives a SimClock and runs no thread
        # of its own: the lockstep driver calls loop.step_lockstep() and
        # housekeeping_once().
        self._clock = clock
        self.lockstep = bool(lockstep)
        self._given_drivers = drivers
        self._given_imu = imu
        self._bus = bus
        self._own_bus = False
        self._poller: Any | None = None  # firmware_io.poller.BusPoller (can.receive = loop)
        self._can_errors_logged_at = -math.inf
        self._can_errors_unlogged = 0
        self._cmd_lock = threading.RLock()
        self._events: collections.deque[tuple[str, Any]] = collections.deque(maxlen=1024)
        self._faults: collections.deque[dict[str, Any]] = collections.deque(maxlen=20)
        # A category 1 fault's recording is written when its stop has ended.
        self._dump_after_stop = False
        self._warnings: collections.deque[dict[str, Any]] = collections.deque(maxlen=20)
        self._hk_stop = threading.Event()
        self._hk_thread: threading.Thread | None = None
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
        # The traction map (issue 13): measured grip by floor position; the
        # housekeeping records it, plans brake on it, checkpoints keep it.
        gcfg = cfg.governor
        self.traction_map = (TractionMap(gcfg.map_cell_m, gcfg.map_memory_s)
                             if gcfg.traction_map else None)
        self._map_lock = threading.Lock()
        self.traction_map_note = ""
        self._checkpoint_error = ""
        self._cpu_prev: tuple[float, float] | None = None
        self._cpu_share = 0.0
        self._opened_at = self._clock()
        self.recorder: FlightRecorder | None = None
        self._record_lock = threading.Lock()
        self._pending_record: tuple[float, float, Path] | None = None  # (due, seconds, path)
        self._recordings: dict[str, Any] = {"fault_dumps": 0, "last_fault_dump": None,
                                            "last_record": None, "error": ""}

    # -- lifecycle -------------------------------------------------------------
    def open(self) -> Supervisor:
        if self._opened:
            return self
        cfg = self.cfg
        layout = cfg.rbf_layout()
        self.controller = Controller(cfg.controller.kind, cfg.robot_params(), cfg.gains(),
                                     layout.centres, layout.widths, layout.input_scale)
        self._restore_weights()
        self._restore_traction_map()
        self.estimator = CoreEstimator(cfg.estimation, cfg.robot.wheel_radius_m,
                                       cfg.robot.track_m)
        try:
            self.drivers = self._given_drivers or self._open_drivers()
            self.imu = self._given_imu if self._given_imu is not None else self._open_imu()
        except BaseException:
            self._close_devices()
            raise
        polls = [self._poller.poll] if self._poller is not None else []
        if getattr(self.imu, "polled", False):
            polls.append(self.imu.poll)
        self.loop = ControlLoop(cfg, self.controller, self.drivers[0], self.drivers[1], self.imu,
                                self.estimator, on_event=self._on_loop_event, polls=polls,
                                clock=self._clock, lockstep=self.lockstep)
        self.recorder = FlightRecorder(RECORDED_FIELDS, cfg.loop.rate_hz, cfg.telemetry.recorder_s)
        self.loop.recorder = self.recorder
        self.loop.start()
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
        notifier = None
        # Polled by the loop unless a Notifier already receives on this bus
        # (two receivers would split its frames between them).
        if cfg.can.receive == "loop" and not _has_active_notifier(self._bus):
            from firmware_io.poller import BusPoller

            notifier = self._poller = BusPoller(self._bus, on_error=self._on_can_error,
                                                use_batch=cfg.can.batch_io)
        left = ODriveAxis(self._bus, d.left_node_id, r.gear_ratio, r.wheel_radius_m,
                          direction=d.left_direction, notifier=notifier, clock=self._clock)
        right = ODriveAxis(self._bus, d.right_node_id, r.gear_ratio, r.wheel_radius_m,
                           direction=d.right_direction, notifier=notifier, clock=self._clock)
        return left, right

    def _can_status(self) -> dict[str, Any]:
        p = self._poller
        if p is None:
            return {"receive": "thread"}
        return {"receive": "loop", "batch_io": p.batched, "frames": p.frames,
                "errors": p.errors, "last_error": p.last_error,
                "backlog_polls": p.backlog_polls}

    def _on_can_error(self, exc: Exception) -> None:
        # Called in the loop thread: queue only (housekeeping logs it).
        self._events.append(("can", f"CAN receive error: {' '.join(str(exc).split())}"))

    def _open_imu(self) -> Any:
        from firmware_io.imu.client import WitImuClient

        i = self.cfg.imu
        client = WitImuClient(
            i.port, i.baudrate, reconnect=True, polled=i.receive == "loop",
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
        self._checkpoint("shutdown")
        self._close_devices()
        self._opened = False

    def _close_devices(self) -> None:
        if self.loop is not None:
            self.loop.release_io()
        if self._given_imu is None and self.imu is not None:
            self.imu.close()
        if self._given_drivers is None and self.drivers is not None:
            for d in self.drivers:
                d.close()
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
    def _restore_weights(self) -> None:
        path = self.cfg.weights_path
        if not self.cfg.state.restore_weights or not _has_network(self.controller):
            return
        if not path.exists():
            self.weights_note = f"no weights at {path}; starting from zero"
            return
        try:
            load_weights(path, self.controller)
        except WeightsFileError as exc:
            self.weights_note = f"weights not restored: {exc}"
            self._warn(str(self.weights_note))
            return
        wn = float(np.linalg.norm(self.controller.get_weights()))
        if not wn <= self.cfg.limits.weight_norm_max:
            self.controller.set_weights(np.zeros_like(self.controller.get_weights()))
            self.weights_note = (f"weights at {path} refused: norm {wn:.4g} exceeds "
                                 f"limits.weight_norm_max {self.cfg.limits.weight_norm_max:g}")
            self._warn(self.weights_note)
            return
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

    def _record_traction(self, now: float) -> None:
        """Remember mu_hat where the robot is while a slide has measured it
        (confidence >= the map's min_confidence: not the prior)."""
        m, loop = self.traction_map, self.loop
        if m is None or loop is None or loop.state not in DRIVING:
            return
        tel = loop.telemetry
        conf = min(tel.mu_conf_l, tel.mu_conf_r)
        if conf >= m.min_confidence:
            with self._map_lock:
                m.observe(tel.x_m, tel.y_m, min(tel.mu_hat_l, tel.mu_hat_r), now)

    def _checkpoint(self, why: str, path: Path | None = None) -> Path | None:
        if path is None:
            self._save_traction_map()
        c = self.controller
        if c is None or not _has_network(c):
            return None
        w = np.asarray(c.get_weights())
        wn = float(np.linalg.norm(w))
        if not wn <= self.cfg.limits.weight_norm_max:
            self._checkpoint_error = f"checkpoint skipped: weight norm {wn:.4g} beyond limit"
            return None
        target = path or self.cfg.weights_path
        try:
            save_weights(target, c)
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
        self._warnings.append({"code": code, "message": message, "t_s": self._clock()})
        log.warning("%s", message)

    def _drain_events(self) -> None:
        while self._events:
            kind, payload = self._events.popleft()
            if kind == "fault":
                f: Fault = payload
                self._faults.append(f.as_dict())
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
            elif kind == "imu":
                log.info("%s", payload)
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
            self._record_traction(now)
            if now >= self._next_checkpoint_s:
                self._next_checkpoint_s = now + self.cfg.state.checkpoint_period_s
                if loop is not None and loop.state in (State.RUNNING, State.STOPPING):
                    self._checkpoint("periodic")
        except Exception:  # noqa: BLE001 - housekeeping must survive a bug
            log.exception("housekeeping failed")

    # -- helpers ---------------------------------------------------------------
    def _require_open(self) -> ControlLoop:
        if not self._opened or self.loop is None:
            raise CommandError("the supervisor is not running")
        return self.loop

    def _check_ready(self) -> None:
        """Preconditions for arming: drives heard from without errors, IMU
        present (when its staleness is a fault), loop alive."""
        loop = self._require_open()
        if not loop.alive:
            raise CommandError(f"the control loop is not running ({loop.died or 'stopped'}); "
                               "reset first")
        d = self.cfg.drives
        for reader in (loop.left, loop.right):
            if reader.hb_age_s > d.heartbeat_timeout_s:
                raise CommandError(f"cannot arm: {reader.describe()} is silent "
                                   f"(no heartbeat within {d.heartbeat_timeout_s:g} s)")
            if reader.enc_age_s > d.encoder_timeout_s:
                raise CommandError(f"cannot arm: {reader.describe()} sends no encoder estimates")
            if reader.errors:
                from firmware_io.odrive.codec import error_names

                names = "|".join(error_names(reader.errors)) or hex(reader.errors)
                raise CommandError(f"cannot arm: {reader.describe()} reports {names}; reset")
        if self.cfg.imu.on_stale == "fault" and loop.telemetry.imu_age_s > \
                self.cfg.imu.stale_timeout_s:
            raise CommandError("cannot arm: no fresh IMU data (imu.on_stale = fault)")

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
                if not 0 < x <= cap:
                    raise CommandError(f"{key}={x!r} must be in (0, {cap:g}] "
                                       "(the configured limit)")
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
        try:
            heading = th0 + (_spec_number(spec, "heading_rad") if "heading_rad" in spec else 0.0)
            if kind == "line":
                traj = trajectory.line(_spec_number(spec, "length_m"), limits, (x0, y0), heading)
            elif kind == "circle":
                traj = trajectory.circle(_spec_number(spec, "radius_m"), limits, (x0, y0),
                                         heading, float(spec.get("turns", 1.0)),
                                         int(spec.get("direction", 1)))
            elif kind == "figure_eight":
                traj = trajectory.figure_eight(_spec_number(spec, "size_m"), limits, (x0, y0),
                                               heading, int(spec.get("direction", 1)))
            else:
                pts = np.asarray(spec.get("points"), dtype=float)
                if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
                    raise CommandError("points must be a list of at least two [x, y] pairs")
                c, s = math.cos(th0), math.sin(th0)
                world = np.column_stack((x0 + c * pts[:, 0] - s * pts[:, 1],
                                         y0 + s * pts[:, 0] + c * pts[:, 1]))
                sh = spec.get("start_heading_rad")
                eh = spec.get("end_heading_rad")
                traj = trajectory.waypoints(world, limits,
                                            None if sh is None else th0 + float(sh),
                                            None if eh is None else th0 + float(eh))
        except CommandError:
            raise
        except (ValueError, TypeError) as exc:
            raise CommandError(f"invalid {kind} trajectory: {exc}") from None
        if traj.duration_s > MAX_TRAJECTORY_S:
            raise CommandError(f"trajectory lasts {traj.duration_s:.0f} s; at most "
                               f"{MAX_TRAJECTORY_S:g} s per command")
        dt = 1.0 / self.cfg.loop.rate_hz
        times = traj.grid_times_s(dt, traj.duration_s)
        grid = np.ascontiguousarray(traj.sample_array(times))
        s_m = np.asarray(traj.profile.evaluate(times).s_m, dtype=float)
        governor = None
        if self.cfg.governor.enabled:  # issue 6: time-scaled to the grip, online
            # The governor's law (slipd.governor), run in the C++ core.
            from slipd.governor import CoreGovernor

            tmap = self.traction_map
            prior = None
            if tmap is not None:
                now = self._clock()

                def prior(x: np.ndarray, y: np.ndarray) -> np.ndarray:
                    with self._map_lock:
                        return tmap.prior_along(x, y, now)

            governor = CoreGovernor(traj, dt, self.cfg.governor_params(), mu_prior=prior)
        return TrajectoryPlan(grid=grid, s_m=s_m, path=traj.path, decel_mps2=limits.d_max,
                              spec=dict(spec), duration_s=float(traj.duration_s),
                              governor=governor)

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
    def start(self, spec: Mapping[str, Any]) -> dict[str, Any]:
        """Plan ``spec`` from the current pose and drive it (IDLE only)."""
        with self._cmd_lock:
            loop = self._require_open()
            if loop.state is not State.IDLE:
                raise CommandError(f"cannot start: state is {loop.state.value}"
                                   + (" (reset first)" if loop.state in
                                      (State.FAULT, State.ESTOP) else ""))
            est = self.estimator
            plan = self.plan(spec, (est.x_m, est.y_m, est.theta_rad))
            self._check_ready()
            loop.post(plan)
            self._arm(loop)
            return {"state": loop.state.value, "duration_s": plan.duration_s,
                    "type": spec["type"], "points": int(plan.grid.shape[0])}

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
        errors = []
        for d in self.drivers or ():
            try:
                d.estop()
            except Exception as exc:  # noqa: BLE001 - try every drive
                errors.append(" ".join(str(exc).split()))
        with self._cmd_lock:
            loop.transition(State.ESTOP)
            loop.limiter.reset()
        if errors:
            self._warn("estop: " + "; ".join(errors))
        log.warning("ESTOP")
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
            cleared = [r.name for r in (loop.left, loop.right) if r.errors]
            for d in self.drivers or ():
                try:
                    d.clear_faults()
                    d.disarm()
                except Exception as exc:  # noqa: BLE001
                    raise CommandError(f"reset: cannot reach the drives: {exc}") from None
            if st is not State.IDLE:
                loop.transition(State.IDLE)
            if not loop.alive:
                loop.start()
            return {"state": loop.state.value, "cleared": cleared}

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
                g = gains_from_dict(values, base=c.gains)
                c.set_gains(g)
            except ValueError as exc:
                raise CommandError(str(exc)) from None
            self.loop.limiter.tau_max_nm = float(g.tau_max)
            return gains_to_dict(c.gains)

    def get_gains(self) -> dict[str, Any]:
        c = self.controller
        if c is None:
            raise CommandError("the supervisor is not running")
        return gains_to_dict(c.gains)

    def save_weights(self, path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
        with self._cmd_lock:
            self._require_open()
            target = Path(path) if path is not None else self.cfg.weights_path
            if self._checkpoint("command", target) is None:
                raise CommandError(self._checkpoint_error or
                                   "this controller has no network weights")
            return {"path": str(target), "weight_norm": self._weight_norm()}

    def load_weights(self, path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
        with self._cmd_lock:
            loop = self._require_open()
            if loop.state in DRIVING:
                raise CommandError(f"cannot load weights while {loop.state.value}; stop first")
            target = Path(path) if path is not None else self.cfg.weights_path
            c = self.controller
            assert c is not None
            old = c.get_weights()
            try:
                load_weights(target, c)
            except WeightsFileError as exc:
                raise CommandError(str(exc)) from None
            wn = self._weight_norm()
            if not wn <= self.cfg.limits.weight_norm_max:
                c.set_weights(old)
                raise CommandError(f"{target}: weight norm {wn:.4g} exceeds "
                                   f"limits.weight_norm_max {self.cfg.limits.weight_norm_max:g}")
            return {"path": str(target), "weight_norm": wn}

    # -- flight recorder ------------------------------------------------------------
    def _recording_path(self, prefix: str, name: str | None = None) -> Path:
        d = self.cfg.recordings_dir
        if name is None:
            stamp = time.strftime("%Y%m%d-%H%M%S") + f"-{int(time.time() * 1000) % 1000:03d}"
            return d / f"{prefix}-{stamp}.msgpack"
        # Only a file name: the daemon writes nowhere but its recordings directory.
        if not name or Path(name).name != name or name.startswith("."):
            raise CommandError(f"recording name {name!r} must be a plain file name; it is "
                               f"written to {d}")
        return d / name

    def _dump_fault_recording(self, fault: Fault) -> None:
        if self.recorder is None:
            return
        path = self._recording_path(f"fault-{int(fault.code)}")
        try:
            self.recorder.dump(path, f"fault {int(fault.code)}: {fault.reason}",
                               meta={"fault": fault.as_dict(), "config": self.cfg.source})
        except OSError as exc:
            self._recordings["error"] = f"cannot write {path}: {exc.strerror or exc}"
            self._warn(self._recordings["error"])
            return
        self._recordings["fault_dumps"] += 1
        self._recordings["last_fault_dump"] = str(path)
        log.error("flight recorder dumped to %s", path)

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
        try:
            self.recorder.dump(path, "on demand", seconds=sec, meta={"config": self.cfg.source})
            self._recordings["last_record"] = str(path)
        except OSError as exc:
            self._recordings["error"] = f"cannot write {path}: {exc.strerror or exc}"
            self._warn(self._recordings["error"])

    def position_fix(self, x_m: float, y_m: float, t_s: float | None = None,
                     sigma_m: float | None = None) -> None:
        """An absolute position fix [m] taken at monotonic time ``t_s`` (default
        now), 1-sigma ``sigma_m`` (default estimation.position_fix_noise_m)."""
        est = self.estimator
        if est is None:
            raise CommandError("the supervisor is not running")
        try:
            est.add_fix(float(x_m), float(y_m), self._clock() if t_s is None else float(t_s),
                        sigma_m)
        except (TypeError, ValueError) as exc:
            raise CommandError(str(exc)) from None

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

    def thread_ids(self) -> list[int]:
        """Native ids of the daemon's threads (loop, housekeeping, IMU reader,
        CAN receive) for CPU accounting."""
        ids = []
        for t in (getattr(self.loop, "_thread", None), self._hk_thread,
                  getattr(self.imu, "_thread", None)):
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
        out: dict[str, Any] = {
            "state": st.value,
            "mode": tel.mode,
            "fault": fault.as_dict() if fault is not None else None,
            "faults_recent": list(self._faults),
            "warnings": list(self._warnings),
            "trajectory": None if plan is None else {
                "spec": plan.spec, "duration_s": plan.duration_s,
                "progress_s": int(tel.index) / self.cfg.loop.rate_hz,
            },
            "velocity_command_timed_out": bool(tel.command_timed_out),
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
                           "fixes_dropped": est.fixes_dropped},
            "drives": [self._drive_status(d, r) for d, r in
                       zip(self.drivers or (), (loop.left, loop.right), strict=False)],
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
                          "directory": str(self.cfg.recordings_dir)},
        }
        return out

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
                # grip before slip (issue 13): the bound braking is planned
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
        return {
            "name": r.name, "node_id": r.node, "status": s.status.value,
            "axis_state": s.axis_state, "axis_state_name": axis_state_name(s.axis_state),
            "errors": s.errors, "error_names": list(s.error_names),
            "heartbeat_age_s": _finite_or_none(s.ages.get("heartbeat", math.inf)),
            "encoder_age_s": _finite_or_none(s.ages.get("encoder", math.inf)),
            "wheel_speed_rad_s": _finite_or_none(s.wheel_speed_rad_s),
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
    return c.kind in ("nn", "nn-norobust")


def _spec_number(spec: Mapping[str, Any], key: str) -> float:
    if key not in spec:
        raise CommandError(f"missing {key}")
    v = spec[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CommandError(f"{key}={v!r} must be a finite number")
    return float(v)


__all__ = ["MAX_TRAJECTORY_S", "CommandError", "Supervisor"]
