"""slipd_core.Cycle against the Python composition the daemon's loop runs
(slipd/loop.py _cycle, _traction, _governed, _drive: CoreEstimator, the
traction core's update_scalars every second cycle on the time-weighted mean
torque sent, CoreGovernor.update_scalars, Controller.step_scalars,
the reference torque limiter (tests/reference/limiter_ref.py) and the
numeric checks), fed identical inputs:
jittered periods, IMU gaps, late position fixes, ARMING -> RUNNING ->
STOPPING, a governed plan and an external-reference plan. Then bad input:
a status code and no change of state. Last, slipd.loop.ControlLoop._cycle
itself (which now calls the Cycle) against the same composition."""

from __future__ import annotations

import math
import random
import time

import numpy as np
import pytest
from reference.limiter_ref import TorqueLimiter

import slipd_core as _core
from slipd import scenarios
from slipd.config import EstimationConfig
from slipd.estimation import CoreEstimator
from slipd.governor import CoreGovernor
from slipd.simulation import make_controller
from slipd.traction import TractionEstimatorParams, core_params

ST = _core.CYCLE_STATUS
COL = {name: (off, width) for name, off, width in _core.CYCLE_COLUMNS}
DT = 1e-3
TAU_MAX = 20.0
RATE_MAX = 400.0   # N m/s: 0.4 N m per period, so the rate limit acts
TRACK_MAX, HEAD_MAX, WN_MAX = 0.5, 1.0, 1000.0
_AT_REST = object()


def col(row: np.ndarray, name: str) -> np.ndarray:
    off, width = COL[name]
    return row[off:off + width]


class LoopComposition:
    """The numeric part of slipd.loop.ControlLoop, line by line."""

    def __init__(self, ctrl, est: CoreEstimator, tp: _core.TractionEstimatorParams, gov=None,
                 decel: float = 1.0) -> None:
        self.est = est
        self._step = ctrl.step_scalars
        self.traction = _core.TractionEstimator(tp)
        self._tr_update = self.traction.update_scalars
        self._inv_radius = 1.0 / tp.wheel_radius_m
        self._slip_speed_threshold_mps = tp.slip_speed_threshold_mps
        self.limiter = TorqueLimiter(TAU_MAX, RATE_MAX, DT)
        self.gov, self.decel = gov, decel
        self.arm()
        self.ref = [0.0] * 7
        self.tel: dict[str, float] = {}

    def _reset_out(self):
        e = self.traction.estimate
        return (e.mu_hat[0], e.mu_hat[1], e.confidence[0], e.confidence[1], e.body_speed_mps)

    def _shown(self):
        # What the governor is told the floor shows (issue 13): the smaller
        # wheel's mu_shown, and whether a wheel slides.
        e = self.traction.estimate
        return (e.mu_shown[0] if e.mu_shown[0] < e.mu_shown[1] else e.mu_shown[1],
                e.sliding[0] or e.sliding[1])

    def arm(self) -> None:   # ControlLoop.begin_arming
        self.limiter.reset()
        self.traction.reset()
        self._tr_out = self._reset_out()
        self._tr_shown = self._shown()
        self._tau_sent_l = self._tau_sent_r = 0.0
        self._fixes_seen = self.est.fixes_used
        self._tr_n = 0
        self._tr_dt = self._tr_tl = self._tr_tr = 0.0

    def _traction(self, dt, nu_l, nu_r):   # ControlLoop._traction
        self._tr_dt += dt
        self._tr_tl += self._tau_sent_l * dt
        self._tr_tr += self._tau_sent_r * dt
        self._tr_n += 1
        if self._tr_n < 2:
            return
        span = self._tr_dt
        tl, tr = self._tr_tl / span, self._tr_tr / span
        self._tr_n = 0
        self._tr_dt = self._tr_tl = self._tr_tr = 0.0
        est = self.est
        n = est.fixes_used
        fresh = n != self._fixes_seen
        self._fixes_seen = n
        k = self._inv_radius
        self._tr_out = self._tr_update(span, tl, tr, nu_l * k, nu_r * k, est.fix_now_x_m,
                                       est.fix_now_y_m, est.theta_rad, est.w_radps, fresh)
        self._tr_shown = self._shown()
        e = self.traction.estimate
        est.widen_for_slide(e.body_speed_mps, e.sliding[0] or e.sliding[1],
                            self._slip_speed_threshold_mps, span)

    def cycle(self, now, dt, raw_l, raw_r, yaw, rate, state, row=None, final_in=False):
        """state: 'idle', 'arming', 'running', 'stopping'. Returns (tl, tr, status, final)."""
        driving = state != "idle"
        if driving and not (math.isfinite(raw_l) and math.isfinite(raw_r)):
            return 0.0, 0.0, ST["BAD_WHEEL_SPEED"], False
        nu_l = raw_l if raw_l == raw_l else 0.0
        nu_r = raw_r if raw_r == raw_r else 0.0
        est = self.est
        self.tel["est"] = est.update_scalars(now, dt, nu_l, nu_r, yaw, rate)
        if driving:
            self._traction(dt, nu_l, nu_r)
        if state == "arming":
            self._tau_sent_l = self._tau_sent_r = 0.0
            return 0.0, 0.0, ST["OK"], False
        if state == "idle":
            return 0.0, 0.0, ST["OK"], False
        ref = self.ref
        if self.gov is not None:   # ControlLoop._governed
            gov = self.gov
            if state == "stopping" and not gov.stopping:
                gov.stop(self.decel)
            mu_l, mu_r, c_l, c_r, v_body = self._tr_out
            (ref[0], ref[1], ref[2], ref[3], ref[4], ref[5], ref[6], lam, lead, tau,
             done) = gov.update_scalars(dt, est.x_m, est.y_m, v_body,
                                        mu_l if mu_l < mu_r else mu_r,
                                        c_l if c_l < c_r else c_r, *self._tr_shown)
            self.tel["gov"] = (lam, lead, tau)
            final = done
        else:
            ref[:] = row
            final = final_in
        try:
            (law_l, law_r, xe, ye, the, ncl, ncr, gl, gr, wn,
             sat) = self._step(est.x_m, est.y_m, est.theta_rad, nu_l, nu_r, ref, dt)
        except ValueError:
            self._tau_sent_l = self._tau_sent_r = 0.0
            return 0.0, 0.0, ST["CONTROLLER_REJECTED_INPUT"], final
        tl, tr = self.limiter.apply(law_l, law_r)
        self._tau_sent_l, self._tau_sent_r = tl, tr
        self.tel["drive"] = (law_l, law_r, xe, ye, the, ncl, ncr, gl, gr, wn, sat,
                             self.limiter.limited)
        err = math.hypot(xe, ye)
        status = ST["OK"]
        if err > TRACK_MAX:
            status = ST["TRACKING_ERROR"]
        elif abs(the) > HEAD_MAX:
            status = ST["HEADING_ERROR"]
        elif not wn <= WN_MAX:
            status = ST["WEIGHT_NORM"]
        return tl, tr, status, final


def cycle_params() -> _core.CycleParams:
    p = _core.CycleParams()
    p.tau_max_nm = TAU_MAX
    p.torque_rate_max_nm_per_s = RATE_MAX
    p.nominal_dt_s = DT
    p.traction_every = 2
    p.tracking_error_max_m = TRACK_MAX
    p.heading_error_max_rad = HEAD_MAX
    p.weight_norm_max = WN_MAX
    p.dt_max_s = 10 * DT
    return p


def make_pair(sc, governed: bool):
    r = sc.robot
    tp = core_params(TractionEstimatorParams(
        wheel_radius_m=r.wheel_radius_m, track_m=r.track_m, mass_kg=r.mass_kg,
        yaw_inertia_kg_m2=r.yaw_inertia_kg_m2, wheel_inertia_kg_m2=r.wheel_inertia_kg_m2))
    est_py = CoreEstimator(EstimationConfig(), r.wheel_radius_m, r.track_m)
    est_template = CoreEstimator(EstimationConfig(), r.wheel_radius_m, r.track_m)
    gov_py = CoreGovernor(sc.trajectory, DT) if governed else None
    gov_c = CoreGovernor(sc.trajectory, DT) if governed else None
    py = LoopComposition(make_controller("nn", sc), est_py, tp, gov_py, decel=0.3)
    cyc = _core.Cycle(make_controller("nn", sc), est_template, tp, cycle_params())
    if governed:
        cyc.set_governor(gov_c.core, 0.3)
    return py, cyc, gov_py, gov_c


def _err(a, b) -> float:
    a, b = float(a), float(b)
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    return abs(a - b)


def _diff(vals, row: np.ndarray, name: str) -> float:
    """Largest difference between the Python values and the row's column."""
    return max(_err(p, c) for p, c in zip(vals, col(row, name), strict=True))


@pytest.mark.parametrize("governed", [True, False], ids=["governed", "external-ref"])
def test_cycle_agrees_with_the_loop_composition(governed):
    sc = scenarios.build("ice-patch-rush")
    py, cyc, gov_py, gov_c = make_pair(sc, governed)
    plant = sc.make_plant()
    sensors = _core.SensorModel(sc.sensors)
    sensors.reset(plant.state)
    rng = random.Random(7)
    grid = sc.reference
    row = np.empty(_core.CYCLE_WIDTH)
    n_arm, n_run, n_stop = 40, 3500, 1500
    now, t_ref0 = 100.0, None
    worst = 0.0
    counts = {"fix": 0, "imu_gap": 0, "controlled": 0, "traction": 0, "limited": 0}
    for k in range(n_arm + n_run + n_stop):
        state = "arming" if k < n_arm else ("running" if k < n_arm + n_run else "stopping")
        dt = DT * (1.0 + 0.3 * (rng.random() - 0.5))          # jittered period
        now += dt
        m = sensors.measure(plant.state, dt)
        om = m.wheel_speed_radps
        nu_l, nu_r = sc.robot.wheel_radius_m * om[0], sc.robot.wheel_radius_m * om[1]
        yaw, rate = m.yaw_rad, m.yaw_rate_radps
        if 1500 <= k % 2000 < 1700:                             # IMU stale
            yaw = rate = math.nan
            counts["imu_gap"] += 1
        if k % 10 == 3:                                          # a fix, 4 ms late
            pos = m.position_m
            py.est.add_fix(float(pos[0]), float(pos[1]), now - 0.004, 0.002)
            cyc.add_fix(float(pos[0]), float(pos[1]), now - 0.004, 0.002)
            counts["fix"] += 1
        ref_row, final_in = None, False
        if not governed and state != "arming":
            if t_ref0 is None:
                t_ref0 = now
            j = int((now - t_ref0) * 1000.0 + 0.5)
            last = grid.shape[0] - 1
            ref_row = grid[min(j, last)]
            final_in = j >= last
        a = py.cycle(now, dt, nu_l, nu_r, yaw, rate, state, ref_row, final_in)
        b = cyc.step(now, dt, nu_l, nu_r, yaw, rate,
                     None if ref_row is None else ref_row.tolist(), row,
                     ref_final=final_in, governed=governed, powered=True,
                     control=state != "arming", stopping=state == "stopping")
        assert a[2] == b[2] == ST["OK"], (k, a, b)
        assert a[3] == b[3]
        worst = max(worst, _err(a[0], b[0]), _err(a[1], b[1]))
        x, y, th, v, w, sl, sr, sm = py.tel["est"]
        for name, vals in (("pose_est", (x, y, th)), ("body_est", (v, w)),
                           ("slip_est", (sl, sr, sm))):
            worst = max(worst, _diff(vals, row, name))
        e = py.traction.estimate
        for name, vals in (("mu_hat", e.mu_hat), ("mu_confidence", e.confidence),
                           ("mu_obs", e.mu_obs)):
            worst = max(worst, _diff(vals, row, name))
        if state != "arming":
            (law_l, law_r, xe, ye, the, ncl, ncr, gl, gr, wn, sat, lim) = py.tel["drive"]
            for name, vals in (("tau_law", (law_l, law_r)), ("pose_error", (xe, ye, the)),
                               ("nu_c", (ncl, ncr)), ("g_hat", (gl, gr)),
                               ("weight_norm", (wn,)), ("ref", py.ref),
                               ("tau", (a[0], a[1]))):
                worst = max(worst, _diff(vals, row, name))
            assert col(row, "saturated")[0] == float(sat)
            assert col(row, "torque_limited")[0] == float(lim)
            counts["controlled"] += 1
            counts["limited"] += lim
            if governed:
                lam, lead, tau = py.tel["gov"]
                worst = max(worst, _err(lam, col(row, "time_scale")[0]),
                            _err(lead, col(row, "lead")[0]),
                            _err(tau, col(row, "virtual_time")[0]))
        counts["traction"] += int(col(row, "traction_updated")[0])
        assert col(row, "status")[0] == b[2]
        plant.step((a[0], a[1]), dt)
    assert worst <= 1e-12, worst
    print(f"\ndifferential max error ({'governed' if governed else 'external'}): {worst:g}")
    # Every branch exercised: fixes used, IMU gaps, traction every 2nd cycle,
    # the rate limiter acting, and the plan under way.
    assert cyc.estimator.fixes_used > 100
    assert counts["imu_gap"] >= 400 and counts["limited"] > 0
    assert counts["traction"] == (n_arm + n_run + n_stop) // 2
    assert cyc.steps == n_arm + n_run + n_stop
    assert plant.state.pose[0] > 1.0
    if governed:
        assert gov_c.stopping and gov_py.stopping
        assert col(row, "time_scale")[0] == gov_py.output.time_scale


# -- bad input --------------------------------------------------------------------

def _twins():
    sc = scenarios.build("floor-a")
    _, a, _, _ = make_pair(sc, False)
    _, b, _, _ = make_pair(sc, False)
    return sc, a, b


def _good(k: int) -> tuple[float, ...]:
    t = 10.0 + k * DT
    v = 0.3 * min(1.0, k / 300.0)
    return (t, DT, v, v * 1.01, 0.001 * math.sin(k * 0.01), 0.0)


def _state(c) -> tuple:
    e = c.estimator
    ctrl = c.controller
    return (e.x_m, e.y_m, e.theta_rad, e.v_mps, e.covariance, e.fixes_used, e.slip_mean,
            c.traction_estimate.mu_hat, c.traction_estimate.rejected,
            ctrl.get_weights().tobytes(), tuple(ctrl.integral_error), c.steps)


BAD = [
    ("nan t", dict(t=math.nan), "BAD_TIME"),
    ("inf t", dict(t=math.inf), "BAD_TIME"),
    ("zero dt", dict(dt=0.0), "BAD_TIME"),
    ("negative dt", dict(dt=-1e-3), "BAD_TIME"),
    ("nan dt", dict(dt=math.nan), "BAD_TIME"),
    ("absurd dt", dict(dt=5.0), "BAD_TIME"),
    ("nan wheel", dict(nu_l=math.nan), "BAD_WHEEL_SPEED"),
    ("inf wheel", dict(nu_r=-math.inf), "BAD_WHEEL_SPEED"),
    ("absurd wheel", dict(nu_l=1e6), "BAD_WHEEL_SPEED"),
    ("inf yaw", dict(yaw=math.inf), "BAD_IMU"),
    ("half nan imu", dict(rate=math.nan), "BAD_IMU"),
]


@pytest.mark.parametrize("what,change,code", BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_a_status_and_changes_nothing(what, change, code):
    sc, a, b = _twins()
    row_a, row_b = np.zeros(_core.CYCLE_WIDTH), np.zeros(_core.CYCLE_WIDTH)
    ref = sc.reference
    for k in range(600):
        t, dt, nl, nr, yaw, rate = _good(k)
        if k % 50 == 0:
            a.add_fix(0.0, 0.0, t, 0.01)
            b.add_fix(0.0, 0.0, t, 0.01)
        if k in (200, 201, 450):
            before = _state(a)
            args = dict(t=t, dt=dt, nu_l=nl, nu_r=nr, yaw=yaw, rate=rate)
            args.update(change)
            out = a.step(args["t"], args["dt"], args["nu_l"], args["nu_r"], args["yaw"],
                         args["rate"], ref[k].tolist(), row_a)
            assert out == (0.0, 0.0, ST[code], False)
            assert row_a[COL["status"][0]] == ST[code]
            assert _state(a) == before
        oa = a.step(t, dt, nl, nr, yaw, rate, ref[k].tolist(), row_a)
        ob = b.step(t, dt, nl, nr, yaw, rate, ref[k].tolist(), row_b)
        assert oa == ob and oa[2] == ST["OK"]
        np.testing.assert_array_equal(row_a, row_b)


def test_unpowered_bad_measurements_are_ignored_as_the_loop_does():
    sc, a, _ = _twins()
    row = np.zeros(_core.CYCLE_WIDTH)
    # IDLE: a missing wheel speed is zero, a bad IMU value is stale.
    out = a.step(1.0, DT, math.nan, 0.2, math.inf, 0.0, None, row, powered=False, control=False)
    assert out[2] == ST["OK"] and col(row, "nu_meas")[0] == 0.0
    assert col(row, "heading_imu")[0] == 0.0
    assert col(row, "traction_updated")[0] == 0.0


def test_rejected_reference_sends_zero_and_keeps_the_controller():
    sc, a, _ = _twins()
    row = np.zeros(_core.CYCLE_WIDTH)
    for k in range(50):
        assert a.step(*_good(k), sc.reference[k].tolist(), row)[2] == ST["OK"]
    w = a.controller.get_weights().copy()
    e = tuple(a.controller.integral_error)
    bad = sc.reference[50].tolist()
    bad[3] = math.nan
    assert a.step(*_good(50), bad, row) == (0.0, 0.0, ST["CONTROLLER_REJECTED_INPUT"], False)
    np.testing.assert_array_equal(a.controller.get_weights(), w)
    assert tuple(a.controller.integral_error) == e
    assert col(row, "tau").tolist() == [0.0, 0.0]
    assert a.step(*_good(51), None, row)[2] == ST["CONTROLLER_REJECTED_INPUT"]


def test_checks_after_the_step_mirror_the_loop():
    sc, a, _ = _twins()
    row = np.zeros(_core.CYCLE_WIDTH)
    far = sc.reference[0].tolist()
    far[0] += 0.8
    out = a.step(*_good(0), far, row)
    assert out[2] == ST["TRACKING_ERROR"] and out[0] != 0.0   # step taken, torque to send
    turned = sc.reference[1].tolist()
    turned[2] += 1.5
    assert a.step(*_good(1), turned, row)[2] == ST["HEADING_ERROR"]


def test_governed_without_governor_and_edge_errors():
    sc, a, _ = _twins()
    row = np.zeros(_core.CYCLE_WIDTH)
    assert a.step(*_good(0), None, row, governed=True)[2] == ST["NO_GOVERNOR"]
    assert a.steps == 0
    with pytest.raises(ValueError, match=r"row must have shape \(54,\), got \(52,\)"):
        a.step(*_good(0), sc.reference[0].tolist(), np.zeros(52))
    with pytest.raises(TypeError, match="float64"):
        a.step(*_good(0), sc.reference[0].tolist(), np.zeros(_core.CYCLE_WIDTH, np.float32))
    with pytest.raises(ValueError, match="C-contiguous"):
        a.step(*_good(0), sc.reference[0].tolist(), np.zeros((2, _core.CYCLE_WIDTH))[:, 0])
    with pytest.raises(ValueError, match="ref must be 7 numbers"):
        a.step(*_good(0), [1.0, 2.0, "x", 0, 0, 0, 0], row)
    with pytest.raises(ValueError, match="position fix"):
        a.add_fix(math.nan, 0.0, 1.0)
    p = cycle_params()
    p.tau_max_nm = -1.0
    tp = core_params(TractionEstimatorParams())
    est = CoreEstimator(EstimationConfig(), 0.0625, 0.412)
    with pytest.raises(ValueError, match="invalid cycle parameter tau_max_nm"):
        _core.Cycle(make_controller("nn", sc), est, tp, p)
    assert [c[0] for c in _core.Cycle.columns][:3] == ["t", "pose_est", "body_est"]
    off, width = _core.CYCLE_COLUMNS[-1][1:]
    assert off + width == _core.CYCLE_WIDTH


def test_cycle_updates_the_callers_estimator_and_takes_a_new_torque_limit():
    sc = scenarios.build("floor-a")
    r = sc.robot
    est = CoreEstimator(EstimationConfig(), r.wheel_radius_m, r.track_m)
    ctrl = make_controller("nn", sc)
    cyc = _core.Cycle(ctrl, est, core_params(TractionEstimatorParams()), cycle_params())
    assert cyc.estimator is est and cyc.controller is ctrl
    est.add_fix(0.01, 0.0, 10.0, 0.01)      # on the estimator, from any thread
    row = np.zeros(_core.CYCLE_WIDTH)
    cyc.step(*_good(0), sc.reference[0].tolist(), row)
    assert est.fixes_used == 1 and col(row, "fixes_used")[0] == 1.0
    assert est.x_m == col(row, "pose_est")[0]
    far = sc.reference[1].tolist()
    far[3] = 1.0                              # asks for a large torque
    cyc.tau_max_nm = 0.1
    for k in range(1, 30):
        tl, tr, _, _ = cyc.step(*_good(k), far, row)
        assert abs(tl) <= 0.1 and abs(tr) <= 0.1
    assert cyc.torque_limited and cyc.tau_max_nm == 0.1
    cyc.release_gil = False                   # the same step with the GIL held
    assert cyc.step(*_good(30), far, row)[2] == ST["OK"] and not cyc.release_gil
    with pytest.raises(ValueError, match="tau_max_nm must be finite and > 0"):
        cyc.tau_max_nm = math.nan


# -- the daemon's loop itself against the composition it ran before ----------------

class _FakeDrive:
    """A WheelDriver as DriveReader's generic path reads it: always armed and
    fresh; records the torques sent."""

    def __init__(self) -> None:
        self.rim_mps = 0.0
        self.sent: list[float] = []

    def snapshot(self):
        from firmware_io.drivers import DriverState, DriveStatus
        return DriverState(stamp=self.now, status=DriveStatus.ARMED, wheel_angle_rad=0.0,
                           wheel_speed_rad_s=0.0, rim_speed_m_s=self.rim_mps, axis_state=8,
                           errors=0, error_names=(),
                           ages={"heartbeat": 0.001, "encoder": 0.001})

    now = 0.0

    def clear_faults(self) -> None:
        pass

    def arm(self) -> None:
        pass

    def disarm(self) -> None:
        pass

    def set_wheel_torque(self, tau_nm: float) -> None:
        self.sent.append(tau_nm)


class _FakeImu:
    def __init__(self) -> None:
        self.value = (0.0, 0.0, 0.0)

    def latest_yaw(self):
        return self.value


@pytest.mark.parametrize("governed", [True, False], ids=["governed", "grid"])
def test_control_loop_sends_what_the_loop_composition_did(governed):
    from slipd import config
    from slipd.loop import ControlLoop, TrajectoryPlan
    from slipd.safety import State

    cfg = config.from_dict({"imu": {"on_stale": "degrade"}})
    assert (cfg.gains().tau_max, cfg.limits.torque_rate_max_nm_per_s) == (TAU_MAX, RATE_MAX)
    assert (cfg.limits.tracking_error_max_m, cfg.limits.heading_error_max_rad,
            cfg.limits.weight_norm_max) == (TRACK_MAX, HEAD_MAX, WN_MAX)
    sc = scenarios.build("ice-patch-rush")
    lay = cfg.rbf_layout()

    def ctrl():
        return _core.Controller(cfg.controller.kind, cfg.robot_params(), cfg.gains(),
                                lay.centres, lay.widths, lay.input_scale)

    def est():
        return CoreEstimator(cfg.estimation, cfg.robot.wheel_radius_m, cfg.robot.track_m)

    left, right, imu = _FakeDrive(), _FakeDrive(), _FakeImu()
    lp = ControlLoop(cfg, ctrl(), left, right, imu, est())
    gov_py = CoreGovernor(sc.trajectory, DT) if governed else None
    py = LoopComposition(ctrl(), est(), cfg.traction_params(), gov_py, decel=0.3)
    grid = sc.reference
    lp._plan = TrajectoryPlan(grid=grid, s_m=None, path=None, decel_mps2=0.3, spec={},
                              duration_s=sc.duration_s,
                              governor=CoreGovernor(sc.trajectory, DT) if governed else None)
    lp._t0 = -1.0
    lp._state = State.ARMING
    lp.begin_arming()
    py.arm()
    plant = sc.make_plant()
    sensors = _core.SensorModel(sc.sensors)
    sensors.reset(plant.state)
    rng = random.Random(3)
    now, t0 = time.monotonic() + 1.0, None   # heartbeats newer than the arming request
    n_sent = 0
    seen = set()
    for k in range(4000):
        if k == 3000:
            lp.transition(State.STOPPING)
        state = lp.state
        seen.add(state)
        name = {State.ARMING: "arming", State.RUNNING: "running",
                State.STOPPING: "stopping"}[state]
        dt = DT * (1.0 + 0.2 * (rng.random() - 0.5))
        now += dt
        m = sensors.measure(plant.state, dt)
        r = cfg.robot.wheel_radius_m
        left.rim_mps, right.rim_mps = r * m.wheel_speed_radps[0], r * m.wheel_speed_radps[1]
        _FakeDrive.now = now
        stale = 1200 <= k < 1400
        imu.value = (math.nan, math.nan, math.inf) if stale else (m.yaw_rad, m.yaw_rate_radps,
                                                                    0.0)
        yaw, rate = (math.nan, math.nan) if stale else (m.yaw_rad, m.yaw_rate_radps)
        if k % 10 == 3:
            pos = m.position_m
            lp.estimator.add_fix(float(pos[0]), float(pos[1]), now - 0.003, 0.002)
            py.est.add_fix(float(pos[0]), float(pos[1]), now - 0.003, 0.002)
        row, final_in = None, False
        if not governed and name != "arming":
            if t0 is None:
                t0 = now
            j = int((now - t0) * 1000.0 + 0.5)
            last = grid.shape[0] - 1
            row, final_in = grid[min(j, last)], j >= last
        lp._cycle(now, dt)
        tl, tr, status, _ = py.cycle(now, dt, left.rim_mps, right.rim_mps, yaw, rate, name, row,
                                     final_in)
        assert status == ST["OK"] and lp.state is not State.FAULT, (k, lp.fault)
        assert (left.sent[-1], right.sent[-1]) == (tl, tr), k
        n_sent += 1
        tel = lp.telemetry
        assert (tel.x_m, tel.y_m, tel.theta_rad) == tuple(py.tel["est"][:3])
        e = py.traction.estimate
        assert (tel.mu_hat_l, tel.mu_hat_r) == tuple(e.mu_hat)
        if name != "arming":
            assert (tel.tau_law_l_nm, tel.g_hat_l_nm, tel.weight_norm) == (
                py.tel["drive"][0], py.tel["drive"][7], py.tel["drive"][9])
            if governed:
                assert tel.time_scale == py.tel["gov"][0]
        plant.step((tl, tr), dt)
    assert seen == {State.ARMING, State.RUNNING, State.STOPPING}
    assert n_sent == 4000 and plant.state.pose[0] > 1.0
    assert tel.imu_degraded is False and lp.state is State.STOPPING
