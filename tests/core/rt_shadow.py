"""An RtLoop stepped beside a lockstep rig's ControlLoop on the same inputs.

The shadow has a Cycle, controller, estimator and drive link of its own,
built from the daemon's configuration, and is handed what the ControlLoop
is handed: every frame the bus poller gives the daemon's link, every IMU
byte the daemon's IMU client reads, every position fix the supervisor
is given, each plan, velocity command, stop grid, arm request and operator
stop. The plant is driven by the ControlLoop's torques; with the same
inputs and the same rules RtLoop must compute the same torques. Each period
records what each loop sent (None: nothing), its state and fault code and
how long each says the robot has been moving (None: it stands).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import slipd_core as _core
from slipd import governor as governor_mod
from slipd.estimation import CoreEstimator
from slipd.loop import StopPlan, TrajectoryPlan, VelocityCommand
from slipd.rt_loop import cycle_params, rt_loop_params

_STATE_CODES = {name: i for i, name in enumerate(_core.RT_STATES)}


@dataclass
class Period:
    t_s: float
    py_sent: tuple[float, float] | None
    rt_sent: tuple[float, float] | None
    py_state: int
    rt_state: int
    py_fault: int
    rt_fault: int
    py_moving_s: float | None = None  # ControlLoop.moving_s() after the period
    rt_moving_s: float | None = None  # the same from RtLoop's snapshot
    # ControlLoop cut the torque in this period but begins the coast (and
    # its moving verdict) in the next one, as a transition may come from
    # another thread; RtLoop does both in the period: not compared then.
    py_coast_pending: bool = False


class _TeeLink:
    """The daemon's link for the bus poller: each frame to it and to the shadow's."""

    def __init__(self, real: Any, shadow: Any) -> None:
        self._real, self._shadow = real, shadow

    def consume(self, arb: int, data: bytes, ext: bool, rtr: bool, err: bool,
                now: float) -> bool:
        self._shadow.feed(arb, data, ext, rtr, err, now)
        return bool(self._real.consume(arb, data, ext, rtr, err, now))

    def feed(self, arb: int, data: bytes, ext: bool, rtr: bool, err: bool, now: float) -> None:
        self._shadow.feed(arb, data, ext, rtr, err, now)
        self._real.feed(arb, data, ext, rtr, err, now)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._real, name)


@dataclass
class Shadow:
    ls: Any
    periods: list[Period] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        ls = self.ls
        sup, loop, cfg = ls.sup, ls.sup.loop, ls.sup.cfg
        self.clock = ls.clock
        layout = cfg.rbf_layout()
        self.controller = _core.Controller(cfg.controller.kind, cfg.robot_params(), cfg.gains(),
                                           layout.centres, layout.widths, layout.input_scale)
        self.controller.set_weights(sup.controller.get_weights())
        self.estimator = CoreEstimator(cfg.estimation, cfg.robot.wheel_radius_m,
                                       cfg.robot.track_m)
        self.cycle = _core.Cycle(self.controller, self.estimator, cfg.traction_params(),
                                 cycle_params(cfg, self.controller))
        wl = loop.link
        assert wl is not None, "the shadow needs two ODrive axes on the core's link"
        a, b = wl.left, wl.right
        self.link = _core.OdriveLink(a.node_id, b.node_id,
                                     (a.direction, a.gear_ratio, a.wheel_radius_m),
                                     (b.direction, b.gear_ratio, b.wheel_radius_m))
        self.rt = _core.RtLoop(self.cycle, self.link,
                               params=rt_loop_params(cfg, supervisor_timeout_s=0.0),
                               ring_rows=1 << 15)
        self.cursor = 0
        # frames, IMU bytes, fixes
        poller = sup._poller
        poller._link = _TeeLink(poller._link, self.link)
        imu = sup.imu
        ingest = imu._ingest

        def tee_ingest(data: bytes, now: float) -> None:
            self.rt.feed_imu(bytes(data), now)
            ingest(data, now)

        imu._ingest = tee_ingest
        disconnected = imu._disconnected

        def tee_disconnected(reason: str) -> None:
            self.rt.imu_disconnected()
            disconnected(reason)

        imu._disconnected = tee_disconnected
        fix = sup.position_fix

        def tee_fix(x_m: float, y_m: float, t_s: float | None = None,
                    sigma_m: float | None = None) -> int:
            out = fix(x_m, y_m, t_s, sigma_m)  # the supervisor's checks first: a refusal raises
            self.estimator.add_fix(float(x_m), float(y_m),
                                   self.clock() if t_s is None else float(t_s), sigma_m)
            return out

        sup.position_fix = tee_fix
        # what the ControlLoop sends
        self._py_sent: tuple[float, float] | None = None
        write = wl.write

        def tee_write(tl: float, tr: float) -> Any:
            self._py_sent = (tl, tr)
            return write(tl, tr)

        wl.write = tee_write
        # commands
        post = loop.post

        def tee_post(item: Any) -> None:
            post(item)
            if isinstance(item, TrajectoryPlan):
                if item.governor is not None:
                    twin = governor_mod.CoreGovernor(*item.governor.twin_args)
                    self._twins = [twin]  # alive while its plan may be in use
                    assert self.rt.set_governed_plan(twin.core, item.decel_mps2)
                else:
                    assert self.rt.set_plan(item.grid, item.s_m)
            elif isinstance(item, VelocityCommand):
                assert self.rt.command("velocity", item.v_mps, item.w_radps,
                                       timeout_s=item.timeout_s, t_s=item.t_s)
            elif isinstance(item, StopPlan) and item.grid is not None:
                assert self.rt.stop_plan(item.grid, item.start_index)

        loop.post = tee_post
        arm = loop.begin_arming

        def tee_arm() -> None:
            w = self.controller.get_weights()  # as Supervisor._arm: fresh integral error
            self.controller.reset()
            self.controller.set_weights(w)
            arm()
            assert self.rt.command("arm", t_s=self.clock())

        loop.begin_arming = tee_arm
        stop = sup.stop

        def tee_stop() -> Any:
            out = stop()
            assert self.rt.command("stop")
            return out

        sup.stop = tee_stop
        estop = sup.estop

        def tee_estop() -> Any:
            out = estop()
            assert self.rt.command("estop", t_s=self.clock())
            return out

        sup.estop = tee_estop
        set_gains = sup.set_gains

        def tee_set_gains(values: Any) -> Any:
            out = set_gains(values)  # refused gains raise before the shadow sees them
            self.controller.set_gains(sup.controller.gains)
            assert self.rt.tau_max(sup.controller.gains.tau_max)
            return out

        sup.set_gains = tee_set_gains
        step = loop.step_lockstep

        def tee_step(on_time: bool = True, late_s: float = 0.0) -> None:
            self._py_sent = None
            step(on_time, late_s)
            now = self.clock()
            self.rt.step_once(now, on_time, late_s)
            snap = self.rt.snapshot()
            self.events.extend(self.rt.events())
            f = loop.fault
            since = snap["moving_since_s"]
            self.periods.append(Period(
                now, self._py_sent, self.rt.sent_torques(), _STATE_CODES[loop.state.value],
                snap["state"], 0 if f is None or loop.state.value in ("idle", "running",
                                                                     "stopping", "arming")
                else int(f.code), snap["fault_code"], loop.moving_s(),
                None if since is None else max(0.0, now - since),
                loop._coast_pending is not None))

        loop.step_lockstep = tee_step

    def rows(self) -> Any:
        rows, self.cursor = self.rt.rows_since(self.cursor, 1 << 15)
        return rows

    def first_difference(self, tol: float = 0.0) -> Period | None:
        """The first period whose torques, state or fault code differ."""
        for p in self.periods:
            if (p.py_sent is None) != (p.rt_sent is None) or p.py_state != p.rt_state or \
                    p.py_fault != p.rt_fault or \
                    (p.py_moving_s != p.rt_moving_s and not p.py_coast_pending):
                return p
            if p.py_sent is not None and p.rt_sent is not None and \
                    any(abs(a - b) > tol or math.isnan(a) != math.isnan(b)
                        for a, b in zip(p.py_sent, p.rt_sent, strict=True)):
                return p
        return None


def record_governor_args(monkeypatch: Any) -> None:
    """CoreGovernor keeps its constructor's arguments (twin_args), so that a
    shadow can build the same governor (the same traction-map prior) again."""
    init = governor_mod.CoreGovernor.__init__

    def recording(self: Any, trajectory: Any, dt_s: float, params: Any = None,
                  mu_prior: Any = None) -> None:
        init(self, trajectory, dt_s, params, mu_prior)
        self.twin_args = (trajectory, dt_s, params, mu_prior)

    monkeypatch.setattr(governor_mod.CoreGovernor, "__init__", recording)
