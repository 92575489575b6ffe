"""The core's TractionEstimator against the Python reference
(tests/reference/traction_ref.py), step by step: closed-loop simulated runs,
synthetic rolling / sliding / grip loss and recovery with held fixes, bad
inputs and resets; parameter validation; the CoreTractionEstimator wrapper's
API."""

import dataclasses
import math
import random

import numpy as np
import pytest
from reference.estimator_ref import Estimator
from reference.traction_ref import TractionEstimator

import slipd_core as _core
from slipd import Controller, config, governed, scenarios, simulation
from slipd.estimation import CoreEstimator
from slipd.loop import ControlLoop
from slipd.traction import (
    CoreTractionEstimator,
    TractionEstimate,
    TractionEstimatorParams,
    core_params,
)

# Same arithmetic in the same order (and no FMA): the port is expected to be
# bit-exact; this is the promise made to callers.
TOL = 1e-9
_PAIRS = ("mu_hat", "confidence", "mu_obs", "mu_shown", "slip", "force_n")
_SCALARS = ("body_speed_mps", "body_accel_mps2", "speed_noise_mps", "model_speed_error_mps",
            "grip_gain")


def _err(a: float, b: float) -> float:
    """|a - b| relative to max(1, |a|); NaN only matches NaN."""
    if math.isnan(a) or math.isnan(b):
        return 0.0 if math.isnan(a) and math.isnan(b) else math.inf
    if a == b:
        return 0.0
    return abs(a - b) / max(1.0, abs(a))


def _diff(ref: TractionEstimate, other) -> float:
    """Largest difference between the reference estimate and another
    (TractionEstimate or _core.TractionEstimate); flags must match exactly."""
    worst = 0.0
    for name in _PAIRS:
        a, b = getattr(ref, name), getattr(other, name)
        worst = max(worst, _err(a[0], b[0]), _err(a[1], b[1]))
    for name in _SCALARS:
        worst = max(worst, _err(getattr(ref, name), getattr(other, name)))
    if tuple(ref.sliding) != tuple(other.sliding) or ref.rejected != other.rejected:
        return math.inf
    return worst


def _diff_scalars(ref: TractionEstimate, out: tuple) -> float:
    want = (ref.mu_hat[0], ref.mu_hat[1], ref.confidence[0], ref.confidence[1],
            ref.body_speed_mps)
    assert len(out) == 5
    return max(_err(a, b) for a, b in zip(want, out, strict=True))


class Trio:
    """The Python reference, CoreTractionEstimator.update and the bare core's
    update_scalars fed the same inputs; every step compared (``wrapper`` is
    the CoreTractionEstimator)."""

    worst = 0.0  # largest difference seen by any instance

    def __init__(self, params: TractionEstimatorParams | None = None) -> None:
        self.py = TractionEstimator(params)
        self.wrapper = CoreTractionEstimator(params)
        self.scalars = _core.TractionEstimator(core_params(self.py.params))
        self.steps = 0
        self.max_err = 0.0

    def update(self, *args, **kw) -> TractionEstimate:
        return self._step(*args, **kw)[0]

    def _step(self, *args, **kw) -> tuple[TractionEstimate, tuple]:
        """One update of the three, compared; the reference's estimate and
        the bare core's scalars."""
        e = self.py.update(*args, **kw)
        c = self.wrapper.update(*args, **kw)
        s = self.scalars.update_scalars(*args, **kw)
        d = max(_diff(e, c), _diff_scalars(e, s), _diff(e, self.scalars.estimate))
        assert d <= TOL, (self.steps, args, e, c, s)
        self.max_err = max(self.max_err, d)
        Trio.worst = max(Trio.worst, d)
        self.steps += 1
        return e, s

    def reset(self, *args, **kw) -> None:
        self.py.reset(*args, **kw)
        self.wrapper.reset(*args, **kw)
        self.scalars.reset(*args, **kw)
        e = self.py.estimate
        assert _diff(e, self.wrapper.estimate) == 0.0
        assert _diff(e, self.scalars.estimate) == 0.0


# -- simulated runs ---------------------------------------------------------------

class _GovernedTrio(Trio):
    """Stands in for CoreTractionEstimator inside
    slipd.governed.replay_estimator: each ``core.update_scalars`` runs the
    three, compared, and hands the replay the bare core's scalars (so it is
    the core's run, as without the stand-in)."""

    runs: list["_GovernedTrio"] = []

    def __init__(self, params: TractionEstimatorParams | None = None) -> None:
        super().__init__(params)
        _GovernedTrio.runs.append(self)

    @property
    def core(self) -> "_GovernedTrio":
        return self

    def update_scalars(self, *args, **kw) -> tuple:
        return self._step(*args, **kw)[1]


@pytest.mark.parametrize("name,governor", [("floor-c-rush", True), ("ice-patch-rush", False)])
def test_closed_loop_run_agrees_step_by_step(monkeypatch, name, governor):
    # slipd.governed.run (the core's Cycle: estimators, governor, controller)
    # records a closed-loop run; the three estimators replay its measurements
    # step by step. The rush on ice slides both wheels until the governor has
    # learnt the grip; the other run rolls across an icy strip.
    _GovernedTrio.runs.clear()
    monkeypatch.setattr(governed, "CoreTractionEstimator", _GovernedTrio)
    sc = scenarios.build(name)
    res = governed.run(sc, governor=governor, duration_s=8.0)
    assert res.history["t"].shape[0] == 8000
    mu = governed.replay_estimator(res.history, sc.dt_s, simulation.estimator_params_for(sc))
    (trio,) = _GovernedTrio.runs
    assert trio.steps == 8000
    assert trio.py.estimate.rejected == 0
    if name == "floor-c-rush":
        assert res.history["sliding"].any() and res.history["mu_hat"].min() < 0.2
        assert mu.min() < 0.2


@pytest.mark.parametrize("mass_factor,gain_range", [(0.7, (0.3, 0.5)), (1.3, (-0.3, -0.15))])
def test_a_mismatched_plant_learns_its_gain_alike(monkeypatch, mass_factor, gain_range):
    # The plant's mass (and yaw inertia) off the configured one: the force
    # balance's gain error is learnt from the fixes (1/0.7 - 1 = 0.43,
    # 1/1.3 - 1 = -0.23) and shifts mu_shown, in the reference and the core.
    from slipd import TractionPlant

    robot = scenarios.paper_robot(scenarios.WHEEL_INERTIA_KG_M2)
    robot.mass_kg *= mass_factor
    robot.yaw_inertia_kg_m2 *= mass_factor

    def make_plant():
        p = scenarios.traction_plant_params(scenarios.floor_by_name("floor-a"))
        p.robot = robot
        return TractionPlant(p)

    _GovernedTrio.runs.clear()
    monkeypatch.setattr(governed, "CoreTractionEstimator", _GovernedTrio)
    sc = dataclasses.replace(scenarios.build("dry-trapezoid"), make_plant=make_plant)
    res = governed.run(sc, governor=True, duration_s=4.0)
    governed.replay_estimator(res.history, sc.dt_s, simulation.estimator_params_for(sc))
    (trio,) = _GovernedTrio.runs
    assert trio.steps == 4000
    lo, hi = gain_range
    assert lo <= trio.py.estimate.grip_gain <= hi


def test_replay_of_a_core_simulation_agrees(monkeypatch):
    # slipd.governed.replay_estimator over a C++ simulate() history.
    _GovernedTrio.runs.clear()
    monkeypatch.setattr(governed, "CoreTractionEstimator", _GovernedTrio)
    # The ungoverned rush on ice: the wheels slide, so the replay's peak logic
    # runs (cruising across ice-patch's strip no longer reads as a slide).
    sc = scenarios.build("floor-c-rush")
    res = simulation.run(sc, "nn")
    params = simulation.estimator_params_for(sc)
    governed.replay_estimator(res.history, sc.dt_s, params)
    (trio,) = _GovernedTrio.runs
    assert trio.steps == res.history["t"].shape[0]
    assert any(trio.py.estimate.sliding) or trio.py.estimate.mu_hat[0] < 1.2


# -- synthetic sequences ------------------------------------------------------------

def _synthetic(trio: Trio, seed: int, n: int = 6000, bad_rate: float = 0.0,
               hold_rate: float = 0.0, dt_jitter: bool = False, resets: bool = False) -> None:
    """A robot scripted in phases: rolling acceleration, left wheel spinning
    (sliding, positive slip), grip back with more torque, braking slide
    (negative slip), standstill; noisy fixes, optionally held for gaps,
    corrupted inputs, changing periods and resets."""
    rng = random.Random(seed)
    r, half = trio.py.params.wheel_radius_m, 0.5 * trio.py.params.track_m
    x = y = yaw = v = w = 0.0
    hold = 0
    fx, fy = x, y
    for k in range(n):
        phase = (k * 5) // n
        dt = 1e-3
        if dt_jitter and rng.random() < 0.1:
            dt = rng.choice((2e-3, 5e-4, 1.5e-3, 3e-3))
        if phase == 0:      # rolling, accelerating at 0.5 m/s^2
            a, tau, slip = 0.5, (3.0, 3.1), (0.01, 0.012)
        elif phase == 1:    # left wheel spins on a slippery strip
            a, tau, slip = 0.1, (9.0, 3.0), (0.6, 0.02)
        elif phase == 2:    # grip back: more torque, little slip
            a, tau, slip = 0.8, (6.0, 6.0), (0.005, 0.005)
        elif phase == 3:    # braking, both wheels locked up on ice
            a, tau, slip = -0.6, (-8.0, -8.0), (-0.4, -0.5)
        else:               # stopped
            a, tau, slip = 0.0, (0.0, 0.0), (0.0, 0.0)
        v = max(0.0, v + a * dt) if phase < 4 else 0.0
        w = 0.2 * math.sin(1e-3 * k) if phase < 4 else 0.0
        yaw += w * dt
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        u = (v - w * half, v + w * half)
        om = [u[i] / (1.0 - slip[i]) / r + rng.gauss(0.0, 0.05) for i in (0, 1)]
        fresh = True
        if hold > 0:
            hold -= 1
            fresh = False
        elif hold_rate and rng.random() < hold_rate:
            hold = rng.randint(1, 40)
        if fresh:
            fx, fy = x + rng.gauss(0.0, 1e-3), y + rng.gauss(0.0, 1e-3)
        args = [dt, tau[0] + rng.gauss(0.0, 0.1), tau[1] + rng.gauss(0.0, 0.1), om[0], om[1],
                fx, fy, yaw + rng.gauss(0.0, 1e-3), w + rng.gauss(0.0, 5e-3)]
        if bad_rate and rng.random() < bad_rate:
            i = rng.randrange(len(args))
            args[i] = rng.choice((math.nan, math.inf, -math.inf))
            if rng.random() < 0.3:
                args[0] = rng.choice((0.0, -1e-3, -0.0, -math.inf))
        if resets and k in (n // 4, n // 2, 3 * n // 4):
            if k == n // 4:
                trio.reset()
            elif k == n // 2:
                trio.reset(fx, fy, yaw)
            else:
                trio.reset(x_m=fx)  # partial pose: taken from the first update
        trio.update(*args, fix_fresh=fresh)


_PARAM_SETS = {
    "default": TractionEstimatorParams(),
    "massless-wheel": TractionEstimatorParams(wheel_inertia_kg_m2=0.0),
    "wheel-side-only": TractionEstimatorParams(body_force_weight=0.0),
    "daemon-like": TractionEstimatorParams(mu_prior=1.0, slip_threshold=0.08,
                                           slip_speed_threshold_mps=0.05,
                                           driven_load_share=1.0),
    "no-model-tolerance": TractionEstimatorParams(slide_inertia_error=0.0, slide_mass_error=0.0),
    "wide-model-tolerance": TractionEstimatorParams(slide_inertia_error=1.0, slide_mass_error=0.8),
    "half-blend-no-drag": TractionEstimatorParams(body_force_weight=0.5, body_drag_ns_per_m=0.0,
                                                  yaw_drag_nms=0.0, wheel_coulomb_nm=0.0,
                                                  wheel_viscous_nms=0.0),
}


@pytest.mark.parametrize("pname", list(_PARAM_SETS))
def test_rolling_sliding_grip_loss_and_recovery(pname):
    trio = Trio(_PARAM_SETS[pname])
    _synthetic(trio, seed=1)
    e = trio.py.estimate
    assert trio.steps == 6000 and e.rejected == 0


def test_the_synthetic_phases_cover_every_branch():
    # (So the differential tests above exercise sliding, raising, recovering
    # and decaying, not only one branch.)
    trio = Trio()
    seen = {"slide+": False, "slide-": False, "recover": False, "raise": False}
    orig = trio.update

    def spy(*args, **kw):
        mu_before = list(trio.py.estimate.mu_hat)
        e = orig(*args, **kw)
        for i in (0, 1):
            if e.sliding[i]:
                seen["slide+" if e.slip[i] > 0 else "slide-"] = True
            elif e.mu_hat[i] > mu_before[i]:
                seen["raise" if e.mu_obs[i] > 1.1 * mu_before[i] else "recover"] = True
        return e

    trio.update = spy
    _synthetic(trio, seed=2)
    assert all(seen.values()), seen


@pytest.mark.parametrize("seed", [3, 4])
def test_held_fixes_for_gaps(seed):
    trio = Trio()
    _synthetic(trio, seed=seed, hold_rate=0.05)
    assert trio.steps == 6000


def test_changing_period_recomputes_the_cached_coefficients():
    trio = Trio()
    _synthetic(trio, seed=5, dt_jitter=True, hold_rate=0.02)


@pytest.mark.parametrize("seed", [6, 7])
def test_nan_inf_and_bad_dt_are_rejected_alike(seed):
    trio = Trio()
    _synthetic(trio, seed=seed, bad_rate=0.03, hold_rate=0.02, dt_jitter=True)
    e = trio.py.estimate
    assert e.rejected > 50
    assert all(math.isfinite(v) for v in (*e.mu_hat, *e.confidence, e.body_speed_mps))


def test_every_argument_rejects_nan_and_inf_and_dt_must_be_positive():
    trio = Trio()
    good = [1e-3, 2.0, 2.0, 8.0, 8.0, 0.0, 0.0, 0.0, 0.0]
    trio.update(*good)
    n = 0
    for i in range(len(good)):
        for bad in (math.nan, math.inf, -math.inf):
            args = list(good)
            args[i] = bad
            trio.update(*args)
            n += 1
    for dt in (0.0, -0.0, -1e-3, -math.inf, 5e-324 * -1):
        trio.update(dt, *good[1:])
        n += 1
    assert trio.py.estimate.rejected == n
    trio.update(5e-324, *good[1:])  # the smallest positive period is a period
    assert trio.py.estimate.rejected == n


def test_resets_with_and_without_pose():
    trio = Trio()
    _synthetic(trio, seed=8, resets=True, hold_rate=0.02, bad_rate=0.01)
    trio.reset(1.0, 2.0, 0.5)
    trio.update(1e-3, 1.0, 1.0, 3.0, 3.0, 1.001, 2.0, 0.5, 0.0)
    trio.reset(y_m=2.0, yaw_rad=0.5)
    trio.update(1e-3, 1.0, 1.0, 3.0, 3.0, 1.001, 2.0, 0.5, 0.0, fix_fresh=False)
    trio.update(1e-3, 1.0, 1.0, 3.0, 3.0, 1.002, 2.0, 0.5, 0.0)


def test_overflowing_inputs_propagate_alike():
    # Finite but absurd torques overflow the observers to inf/NaN in both
    # (the port keeps the reference's behaviour, including this).
    trio = Trio()
    for k in range(50):
        trio.update(1e-3, 1e300, -1e300, 1e150, 1e150, 1e100 * k, 0.0, 0.0, 1e200)


# -- parameters ---------------------------------------------------------------------

def test_core_params_have_the_python_fields_and_defaults():
    py_fields = {f.name: f.default for f in dataclasses.fields(TractionEstimatorParams)}
    cp = _core.TractionEstimatorParams()
    core_fields = {n for n in dir(cp) if not n.startswith("_") and n != "normal_force_n"}
    assert core_fields == set(py_fields)
    for name, default in py_fields.items():
        assert getattr(cp, name) == default, name
    p = TractionEstimatorParams(mass_kg=80.0, mu_prior=1.0)
    assert core_params(p).normal_force_n == p.normal_force_n
    assert _core.TractionEstimator(core_params(p)).params.mass_kg == 80.0


def _variants():
    pos = ["wheel_radius_m", "track_m", "mass_kg", "yaw_inertia_kg_m2", "driven_load_share",
           "gravity_mps2", "mu_prior", "mu_floor", "position_bandwidth_radps",
           "yaw_rate_bandwidth_radps", "wheel_bandwidth_radps", "bias_tau_s",
           "force_filter_tau_s", "slip_threshold", "slip_speed_threshold_mps",
           "slip_speed_floor_mps", "sliding_tau_s", "raise_tau_s", "recover_tau_s",
           "confidence_tau_s", "confidence_rise_tau_s", "coulomb_smoothing_radps",
           "recover_slip", "peak_hold_tau_s"]
    out = []
    for name in pos:
        for v in (0.0, -1.0, math.nan, math.inf, 1e-3, 2.0):
            out.append({name: v})
    for name in ("wheel_inertia_kg_m2", "body_drag_ns_per_m", "yaw_drag_nms",
                 "wheel_viscous_nms", "wheel_coulomb_nm"):
        for v in (0.0, -1e-9, math.nan, math.inf, -math.inf, 3.0):
            out.append({name: v})
    for name in ("slide_inertia_error", "slide_mass_error"):
        for v in (-0.1, 0.0, 0.5, 0.999, 1.0, 1.5, math.nan, math.inf):
            out.append({name: v})
    for v in (-0.1, 0.0, 0.5, 1.0, 1.1, math.nan):
        out.append({"body_force_weight": v})
    for v in (0.99, 1.0, math.nan, math.inf, 5.0):
        out.append({"raise_ratio": v})
    for v in (0.0, 1e-3, 1.0, 1.01, math.nan, -0.5):
        out.append({"recover_ratio": v})
    out += [{"mu_floor": 1.2}, {"mu_floor": 1.3}, {"mu_prior": 0.004},
            {"mu_floor": 0.5, "mu_prior": 0.5}, {"driven_load_share": 1.0000001}]
    return out


@pytest.mark.parametrize("kw", _variants(), ids=lambda kw: ",".join(f"{k}={v}" for k, v in
                                                                   kw.items()))
def test_core_validation_is_the_python_validation(kw):
    py_err = None
    try:
        TractionEstimatorParams(**kw)
    except ValueError as exc:
        py_err = str(exc)
    cp = _core.TractionEstimatorParams()
    for k, v in kw.items():
        setattr(cp, k, v)
    if py_err is None:
        _core.TractionEstimator(cp)
        _core.validate_traction_params(cp)
        return
    with pytest.raises(ValueError) as info:
        _core.TractionEstimator(cp)
    msg = str(info.value)
    assert "\n" not in msg and "\n" not in py_err
    # The same field named first: "TractionEstimatorParams.<name> must ..." in
    # Python, "invalid traction estimator parameter <name>=<value>: ..." in C++.
    py_name = py_err.split("TractionEstimatorParams.", 1)[1].split(" ", 1)[0]
    assert msg.startswith(f"invalid traction estimator parameter {py_name}="), (msg, py_err)
    with pytest.raises(ValueError):
        _core.validate_traction_params(cp)


def test_validation_messages_are_clear():
    cp = _core.TractionEstimatorParams()
    cp.mu_floor = 1.5
    with pytest.raises(ValueError, match=r"^invalid traction estimator parameter "
                                         r"mu_floor=1.5: must be < mu_prior$"):
        _core.TractionEstimator(cp)
    cp = _core.TractionEstimatorParams()
    cp.mass_kg = math.nan
    with pytest.raises(ValueError, match=r"mass_kg=nan: must be finite and > 0$"):
        _core.TractionEstimator(cp)
    with pytest.raises(ValueError, match=r"TractionEstimatorParams.bias_tau_s must be finite"):
        CoreTractionEstimator(TractionEstimatorParams(bias_tau_s=-1.0))


# -- the wrapper ----------------------------------------------------------------------

def test_wrapper_api_matches_the_reference():
    p = TractionEstimatorParams(mu_prior=1.0)
    ref, core = TractionEstimator(p), CoreTractionEstimator(p)
    assert core.params is p
    with pytest.raises(AttributeError):
        core.params = TractionEstimatorParams()  # type: ignore[misc]
    held = core.estimate
    assert isinstance(held, TractionEstimate) and held == ref.estimate
    args = (1e-3, 2.0, 2.5, 8.0, 9.0, 0.01, 0.0, 0.0, 0.1)
    e = core.update(*args)
    assert e is held is core.estimate
    assert e == ref.update(*args)
    # The bare core's update_scalars returns the tuple; reading .estimate
    # brings the wrapper's estimate up to date.
    out = core.core.update_scalars(*args, fix_fresh=False)
    ref.update(*args, fix_fresh=False)
    assert out == (ref.estimate.mu_hat[0], ref.estimate.mu_hat[1], ref.estimate.confidence[0],
                   ref.estimate.confidence[1], ref.estimate.body_speed_mps)
    assert core.estimate == ref.estimate
    core.update(math.nan, *args[1:])
    ref.update(math.nan, *args[1:])
    assert core.estimate.rejected == 1 and core.estimate == ref.estimate
    core.reset(0.0, 0.0, 0.0)
    ref.reset(0.0, 0.0, 0.0)
    assert held == ref.estimate and held.rejected == 0 and held.mu_hat == [1.0, 1.0]
    # A bare core estimate is a snapshot, not a view.
    snap = core.core.estimate
    core.update(*args)
    assert snap.body_speed_mps == 0.0 and core.core.estimate.body_speed_mps != 0.0


class _Drive:
    """The little of a WheelDriver that arming and sending use."""

    def clear_faults(self) -> None:
        pass

    def arm(self) -> None:
        pass

    def set_wheel_torque(self, tau_nm: float) -> None:
        pass


def test_loop_runs_its_period_through_one_core_cycle():
    # The loop's traction step, governor inputs, limiter and checks are the
    # core's Cycle (tests/core/test_cycle.py holds it bit for bit against the
    # Python composition the loop ran before); here: the loop builds it from
    # the configuration, on the supervisor's core estimator, and arming resets
    # the traction estimator to the prior.
    cfg = config.from_dict({})
    lay = cfg.rbf_layout()
    ctrl = Controller(cfg.controller.kind, cfg.robot_params(), cfg.gains(), lay.centres,
                      lay.widths, lay.input_scale)
    est = CoreEstimator(cfg.estimation, cfg.robot.wheel_radius_m, cfg.robot.track_m)
    lp = ControlLoop(cfg, ctrl, _Drive(), _Drive(), None, est)
    p = lp.cycle.params
    lim = cfg.limits
    assert (p.tau_max_nm, p.torque_rate_max_nm_per_s, p.tracking_error_max_m,
            p.heading_error_max_rad, p.weight_norm_max) == (
        ctrl.gains.tau_max, lim.torque_rate_max_nm_per_s, lim.tracking_error_max_m,
        lim.heading_error_max_rad, lim.weight_norm_max)
    assert p.traction_every == max(1, round(cfg.loop.rate_hz / 500.0))
    assert lp.cycle.estimator is est and lp.cycle.controller is ctrl
    prior = TractionEstimator(cfg.traction_params()).estimate
    row = np.zeros(_core.CYCLE_WIDTH)
    for k in range(200):   # ARMING with the left wheel spinning: the grip is learnt
        lp.cycle.step(1.0 + k * 1e-3, 1e-3, 0.5 + 0.002 * k, 0.0, 0.0, 0.0, None, row,
                      powered=True, control=False)
    # (No torque: a slide needs a force, so mu_hat stays; the observers moved.)
    assert lp.traction.estimate.slip != tuple(prior.slip) or \
        lp.traction.estimate.mu_obs != tuple(prior.mu_obs)
    lp.begin_arming()
    e = lp.traction.estimate
    assert tuple(e.mu_hat) == tuple(prior.mu_hat) and tuple(e.confidence) == (0.0, 0.0)
    lp.limiter.tau_max_nm = 3.0
    assert lp.cycle.tau_max_nm == 3.0 and not lp.limiter.limited
    with pytest.raises(TypeError, match="core estimator"):
        ControlLoop(cfg, ctrl, _Drive(), _Drive(), None,
                    Estimator(cfg.estimation, cfg.robot.wheel_radius_m, cfg.robot.track_m))


def test_config_builds_the_core_params_directly():
    # [robot] and [governor] into the core's struct, as the Python
    # parameters converted field by field would give.
    cfg = config.from_dict({"governor": {"mu_prior": 1.0, "slip_threshold": 0.08,
                                         "driven_load_share": 0.7}})
    r, g = cfg.robot, cfg.governor
    want = core_params(TractionEstimatorParams(
        wheel_radius_m=r.wheel_radius_m, track_m=r.track_m, mass_kg=r.mass_kg,
        yaw_inertia_kg_m2=r.yaw_inertia_kg_m2, wheel_inertia_kg_m2=r.wheel_inertia_kg_m2,
        driven_load_share=g.driven_load_share, mu_prior=g.mu_prior,
        slip_threshold=g.slip_threshold, slip_speed_threshold_mps=g.slip_speed_threshold_mps))
    got = cfg.traction_params()
    assert isinstance(got, _core.TractionEstimatorParams)
    for f in dataclasses.fields(TractionEstimatorParams):
        assert getattr(got, f.name) == getattr(want, f.name), f.name
    assert (got.mu_prior, got.slip_threshold, got.driven_load_share) == (1.0, 0.08, 0.7)
    # what simulations take as well (core_params passes a core struct through)
    assert core_params(got) is got
    sc = scenarios.build("floor-c-rush")
    cyc = simulation.make_cycle(sc, simulation.make_controller("nn", sc), got)
    assert tuple(cyc.traction_estimate.mu_hat) == (1.0, 1.0)   # the prior: mu_prior
