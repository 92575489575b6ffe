"""CoreGovernor (the law in C++, csrc/src/core/governor.cpp) against the reference
implementation ReferenceGovernor (tests/reference/governor_ref.py), step by
step on the same inputs: every output field agrees to 1e-9 (the port keeps
Python's operation order, so in practice they agree bit for bit)."""

import dataclasses
import math
import random

import numpy as np
import pytest
from reference.governor_ref import ReferenceGovernor

import slipd_core as _core
from slipd import trajectory
from slipd.governor import (
    CoreGovernor,
    GovernorOutput,
    GovernorParams,
    _governor_tables,
)

DT = 1e-3
TOL = 1e-9
FIELDS = [f.name for f in dataclasses.fields(GovernorOutput)]

TRAJECTORIES = {
    "line": lambda: trajectory.line(3.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0)),
    "line-no-jerk-limit": lambda: trajectory.line(
        2.0, trajectory.MotionLimits(1.0, 1.0, 1.0, math.inf), start=(1.0, -2.0),
        heading_rad=0.7),
    "circle": lambda: trajectory.circle(1.0, trajectory.MotionLimits(0.5, 0.5, 0.5, 2.0)),
    "half-circle-cw": lambda: trajectory.circle(
        0.8, trajectory.MotionLimits(0.6, 0.8, 0.6, 3.0), turns=0.5, direction=-1),
    "figure-eight": lambda: trajectory.figure_eight(
        1.0, trajectory.MotionLimits(0.4, 0.5, 0.5, 2.0)),
    "waypoints": lambda: trajectory.waypoints(
        [(0.0, 0.0), (1.0, 0.5), (2.0, 0.0), (3.0, 1.0)],
        trajectory.MotionLimits(0.8, 1.0, 1.0, 3.0)),
}


def _values(o):
    return [*o.ref, *(getattr(o, name) for name in FIELDS if name != "ref")]


def _diff(a, b):
    """Largest |a - b| over every output field (equal infinities count 0)."""
    worst = 0.0
    for name, x, y in zip(["ref"] * 7 + FIELDS[1:], _values(a), _values(b), strict=True):
        if x == y:
            continue
        assert math.isfinite(x) and math.isfinite(y), (name, x, y)
        worst = max(worst, abs(x - y))
    return worst


class Pair:
    """Both governors on the same trajectory, driven with the same calls."""

    def __init__(self, traj, dt_s=DT, params=None):
        self.py = ReferenceGovernor(traj, dt_s, params)
        self.core = CoreGovernor(traj, dt_s, params)
        self.worst = 0.0
        self.steps = 0

    def check(self):
        d = _diff(self.py.output, self.core.output)
        assert d <= TOL, (self.steps, d, self.py.output, self.core.output)
        assert self.py.output.done == self.core.output.done
        assert self.py.output.rejected == self.core.output.rejected
        assert self.py.stopping == self.core.stopping
        self.worst = max(self.worst, d)

    def update(self, *args):
        a = self.py.update(*args)
        b = self.core.update(*args)
        assert a is self.py.output and b is self.core.output
        self.steps += 1
        self.check()
        return a

    def stop(self, decel):
        self.py.stop(decel)
        self.core.stop(decel)
        self.check()

    def reset(self):
        self.py.reset()
        self.core.reset()
        self.check()


def _mu_schedule(k):
    """Dry, then grip dropping to 0.05 (ice), then back, then a wet patch."""
    phase = (k // 1200) % 4
    return (1.0, 0.05, 1.2, 0.3)[phase]


@pytest.fixture(scope="module")
def worst():
    """Largest difference seen over the module, printed at its end."""
    seen = [0.0]
    yield seen
    print(f"\nCoreGovernor vs ReferenceGovernor: max |difference| {seen[0]:.3g}")


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_follow_with_grip_steps_and_confidence(name, worst):
    traj = TRAJECTORIES[name]()
    pair = Pair(traj)
    rng = random.Random(1)
    n = int(traj.duration_s / DT) * 3 + 500
    for k in range(n):
        o = pair.py.output
        conf = (0.0, 1.0, rng.random(), 0.2)[(k // 700) % 4]
        # the robot a little off the reference, a little slow
        pair.update(DT, o.ref[0] + 0.01 * math.sin(k * 1e-3), o.ref[1] - 0.005,
                    0.97 * o.ref[3], _mu_schedule(k), conf)
    assert pair.py.output.done and pair.core.output.done
    worst[0] = max(worst[0], pair.worst)


@pytest.mark.parametrize("name", ["line", "circle", "waypoints"])
def test_lagging_robot_holds_the_reference_at_lead_max(name, worst):
    traj = TRAJECTORIES[name]()
    pair = Pair(traj)
    p = pair.py.params
    held = False
    for k in range(6000):
        o = pair.py.output
        if 500 <= k < 2500:  # stuck where it was at k = 500, wheels spinning
            if k == 500:
                stuck = (o.ref[0], o.ref[1])
            x, y, v = stuck[0], stuck[1], 1.0
        else:  # on the reference (catching up at once)
            x, y, v = o.ref[0], o.ref[1], o.ref[3]
        pair.update(DT, x, y, v, 1.0, 1.0)
        held |= pair.py.output.lead_m >= p.lead_max_m - 1e-3 and pair.py.output.ref[3] == 0.0
    assert held
    worst[0] = max(worst[0], pair.worst)


@pytest.mark.parametrize("name", ["line", "figure-eight"])
@pytest.mark.parametrize(("mu", "decel"), [(1.2, 1.0), (0.05, 1.0), (1.2, math.nan),
                                           (1.2, -1.0), (0.3, 0.0), (1.2, math.inf)])
def test_stop_midway(name, mu, decel, worst):
    traj = TRAJECTORIES[name]()
    pair = Pair(traj)
    n_move = int(traj.duration_s / DT)
    for k in range(n_move + 3000):
        if k == n_move // 2:
            pair.stop(decel)
        o = pair.py.output
        pair.update(DT, o.ref[0], o.ref[1], o.ref[3], mu, 1.0)
    assert pair.py.output.done and pair.py.stopping
    # a second stop() while held changes nothing but is mirrored too
    pair.stop(2.0)
    pair.update(DT, 0.0, 0.0, 0.0, mu, 1.0)
    worst[0] = max(worst[0], pair.worst)


def test_stop_after_reset_and_reset_midway(worst):
    # reset() keeps the last accel/decel limits (as in Python); stop() uses them
    pair = Pair(TRAJECTORIES["line"]())
    for _ in range(1500):
        o = pair.py.output
        pair.update(DT, o.ref[0], o.ref[1], o.ref[3], 0.05, 0.5)
    pair.reset()
    pair.stop(3.0)
    for _ in range(200):
        o = pair.py.output
        pair.update(DT, o.ref[0], o.ref[1], o.ref[3], 1.0, 1.0)
    pair.reset()
    assert not pair.core.stopping and not pair.core.output.done
    for _ in range(4000):
        o = pair.py.output
        pair.update(DT, o.ref[0], o.ref[1], o.ref[3], 1.0, 1.0)
    worst[0] = max(worst[0], pair.worst)


@pytest.mark.parametrize("name", ["circle", "waypoints", "line"])
def test_bad_inputs_and_bad_periods(name, worst):
    """NaN/inf/negative/huge inputs, dt <= 0 or NaN (rejected), periods off
    the table grid (fractional rows), a robot past the goal."""
    traj = TRAJECTORIES[name]()
    pair = Pair(traj)
    rng = random.Random(7)
    bad = [math.nan, math.inf, -math.inf, -1.0, 0.0, -1e9, 1e9]
    n_bad_dt = 0
    for _ in range(int(traj.duration_s / DT) * 2 + 2000):
        def pick(good):
            return rng.choice(bad) if rng.random() < 0.2 else good
        o = pair.py.output
        r = rng.random()
        if r < 0.05:
            dt = rng.choice([0.0, -1e-3, math.nan, math.inf, -math.inf])
            n_bad_dt += 1
        elif r < 0.3:
            dt = DT * rng.uniform(0.5, 2.5)  # jitter: tau leaves the grid
        else:
            dt = DT
        pair.update(dt, pick(o.ref[0]), pick(o.ref[1]), pick(o.ref[3]),
                    pick(rng.uniform(0.0, 1.2)), pick(rng.random()))
        assert all(math.isfinite(v) for v in pair.core.output.ref)
    assert pair.core.output.rejected == n_bad_dt > 0
    # from the start again, a robot running along the path, 2 cm to its
    # side, and on past the goal (the projection extrapolates)
    pair.reset()
    length = traj.path.length_m
    end = traj.path.evaluate(length)
    for j in range(int(length / 0.005) + 60):
        s = 0.005 * j
        if s <= length:
            x, y, th = (float(c) for c in traj.path.evaluate(s)[:3])
        else:
            th = float(end[2])
            x, y = float(end[0]) + (s - length) * math.cos(th), float(end[1]) + (
                s - length) * math.sin(th)
        pair.update(DT, x - 0.02 * math.sin(th), y + 0.02 * math.cos(th), 2.0, 1.0, 1.0)
    assert pair.py.output.s_robot_m > length + 0.2
    worst[0] = max(worst[0], pair.worst)


@pytest.mark.parametrize("dt_s", [2e-3, 1.0 / 3000.0, 4e-3])
def test_other_table_steps_and_params(dt_s, worst):
    params = GovernorParams(margin=0.6, brake_margin=0.5, probe_gain=0.0, lead_target_m=0.02,
                            lead_gain_1ps=8.0, lead_max_m=0.3, wait_decel_mps2=1.0,
                            mu_floor=0.01, mu_cap=1.5, drag_per_mass_1ps=0.0)
    traj = TRAJECTORIES["figure-eight"]()
    pair = Pair(traj, dt_s, params)
    for k in range(int(traj.duration_s / dt_s) * 2):
        o = pair.py.output
        pair.update(dt_s * (1.0 + 0.3 * math.sin(k)), o.ref[0], o.ref[1], 0.9 * o.ref[3],
                    0.2 + 0.8 * (k % 900 < 450), 0.5)
    worst[0] = max(worst[0], pair.worst)


def test_update_scalars_matches_update():
    traj = TRAJECTORIES["circle"]()
    ref, core = ReferenceGovernor(traj, DT), CoreGovernor(traj, DT)
    for k in range(int(traj.duration_s / DT) + 1500):
        if k == 3000:
            ref.stop(1.0)
            core.stop(1.0)
        o = ref.output
        args = (DT if k % 500 else 0.0, o.ref[0], o.ref[1], o.ref[3], _mu_schedule(k), 0.5)
        o = ref.update(*args)
        t = core.update_scalars(*args)
        assert len(t) == 11 and isinstance(t[10], bool)
        want = (*o.ref, o.time_scale, o.lead_m, o.virtual_time_s, o.done)
        assert all(abs(a - b) <= TOL for a, b in zip(t, want, strict=True)), (k, t, want)
        # output is current after update_scalars too
        assert _diff(core.output, o) <= TOL


def test_same_public_api():
    traj = TRAJECTORIES["line"]()
    params = GovernorParams(lead_max_m=0.2)
    ref, core = ReferenceGovernor(traj, DT, params), CoreGovernor(traj, DT, params)
    for name in ("trajectory", "dt_s", "length_m", "duration_s", "params", "stopping"):
        assert getattr(core, name) == getattr(ref, name), name
    assert core.params is params
    assert isinstance(core.output, GovernorOutput) and core.output is core.output
    assert _diff(core.output, ref.output) == 0.0  # before any update
    assert CoreGovernor(traj, DT).params == GovernorParams()
    with pytest.raises(ValueError, match="CoreGovernor.dt_s"):
        CoreGovernor(traj, math.nan)
    with pytest.raises(ValueError, match="CoreGovernor.dt_s"):
        CoreGovernor(traj, 0.0)


def test_core_params_defaults_match_python():
    cp, pp = _core.GovernorParams(), GovernorParams()
    for f in dataclasses.fields(GovernorParams):
        assert getattr(cp, f.name) == getattr(pp, f.name), f.name


@pytest.mark.parametrize("bad", [
    {"margin": -0.1}, {"margin": math.nan}, {"brake_margin": 0.0},
    {"driven_load_share": math.inf}, {"gravity_mps2": -9.8}, {"lead_target_m": 0.0},
    {"lead_gain_1ps": -1.0}, {"lead_max_m": math.nan}, {"wait_decel_mps2": 0.0},
    {"mu_floor": -0.01}, {"mu_cap": 0.0}, {"drag_per_mass_1ps": -1e-3},
    {"probe_gain": math.inf}, {"lead_target_m": 0.2, "lead_max_m": 0.1},
    {"lead_target_m": 0.1, "lead_max_m": 0.1}, {"mu_floor": 2.0, "mu_cap": 1.0},
    {"margin": 0.123456789012345},
])
def test_params_validation_matches(bad):
    cp = _core.GovernorParams()
    for k, v in bad.items():
        setattr(cp, k, v)
    if bad == {"margin": 0.123456789012345}:  # valid: both accept
        GovernorParams(**bad)
        _core.validate_governor_params(cp)
        return
    with pytest.raises(ValueError) as py_exc:
        GovernorParams(**bad)
    with pytest.raises(ValueError) as core_exc:
        _core.validate_governor_params(cp)
    # The same field and wording; the core also names the value where the
    # Python message does not (cross-field checks).
    py_msg, core_msg = str(py_exc.value), str(core_exc.value)
    assert "\n" not in core_msg
    assert core_msg.startswith(py_msg), (core_msg, py_msg)
    # and the core's constructor refuses the same parameters
    gov = CoreGovernor(TRAJECTORIES["line"](), DT)
    with pytest.raises(ValueError, match=r"^GovernorParams\."):
        _core.Governor(*_tables_args(gov), cp)


def _tables_args(gov):
    tb = _governor_tables(gov.trajectory, gov.dt_s)
    return (tb.s_m, tb.v_mps, tb.a_mps2, tb.x_m, tb.y_m, tb.theta_rad, tb.kappa_1pm,
            tb.dkappa_1pm2, tb.grid_x_m, tb.grid_y_m, tb.grid_cos, tb.grid_sin,
            tb.grid_spacing_m, tb.length_m, tb.duration_s, gov.dt_s)


def test_core_rejects_bad_tables():
    gov = CoreGovernor(TRAJECTORIES["line"](), DT)
    args = list(_tables_args(gov))
    p = _core.GovernorParams()
    _core.Governor(*args, p)  # as built: fine
    short = list(args)
    short[3] = args[3][:-1]
    with pytest.raises(ValueError, match="x_m has"):
        _core.Governor(*short, p)
    nan = list(args)
    nan[1] = args[1].copy()
    nan[1][5] = math.nan
    with pytest.raises(ValueError, match="v_mps"):
        _core.Governor(*nan, p)
    for i, value in ((12, 0.0), (15, -1e-3), (14, math.inf)):
        bad = list(args)
        bad[i] = value
        with pytest.raises(ValueError, match="governor table"):
            _core.Governor(*bad, p)
    # params are a copy: changing them afterwards does not reach the core
    g = _core.Governor(*args, p)
    g.params.margin = -1.0
    assert g.params.margin == 0.85


# ------------------------------------------------------------- probing (issue 13)
@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_probing_with_shown_grip_and_slides(name, worst):
    """The grip-before-slip branches: grip shown and fading, slides capping
    it, probes starting, ending on a slide or on shown grip, restoring."""
    traj = TRAJECTORIES[name]()
    params = GovernorParams(grip_hold_m=0.3, grip_fade_m=0.2, mu_assured=0.03,
                            probe_confidence_max=0.6)
    pair = Pair(traj, params=params)
    rng = random.Random(7)
    n = int(traj.duration_s / DT) * 2
    for k in range(n):
        o = pair.py.output
        phase = (k // 700) % 5
        sliding = phase == 3 and rng.random() < 0.7
        mu_used = (math.nan if phase == 4 else
                   abs(o.ref[5]) / (9.80665 * 0.8) * (1.0 + 0.05 * math.sin(0.01 * k)))
        pair.update(DT, o.ref[0] + 0.003 * math.sin(k * 1e-2), o.ref[1], 0.95 * o.ref[3],
                    (1.2, 0.6, 1.2, 0.08, 0.3)[phase], 0.5 * (phase == 3), mu_used, sliding)
    assert pair.py.output.probes == pair.core.output.probes >= 1, name
    worst[0] = max(worst[0], pair.worst)


def test_probing_happens_and_slide_ends_it():
    traj = TRAJECTORIES["line"]()
    pair = Pair(traj)
    probing_seen = slide_ended = False
    for k in range(int(traj.duration_s / DT) + 2000):
        o = pair.py.output
        was = o.probing
        pair.update(DT, o.ref[0], o.ref[1], o.ref[3], 1.2, 0.0, 0.002,
                    was and k % 3 == 0)
        probing_seen |= pair.py.output.probing
        slide_ended |= was and not pair.py.output.probing
    assert pair.py.output.probes >= 1 and probing_seen and slide_ended


def test_probing_off_is_the_old_law():
    """probing=False: mu_used and sliding change nothing."""
    traj = TRAJECTORIES["circle"]()
    a = CoreGovernor(traj, DT, GovernorParams(probing=False))
    b = CoreGovernor(traj, DT, GovernorParams(probing=False))
    for k in range(int(traj.duration_s / DT) + 500):
        o = a.output
        args = (DT, o.ref[0], o.ref[1], o.ref[3], _mu_schedule(k), 0.5)
        a.update(*args)
        b.update(*args, 0.3 * (k % 7), k % 5 == 0)
        assert _diff(a.output, b.output) == 0.0
    assert a.output.probes == 0


@pytest.mark.parametrize("bad", [
    {"mu_assured": 0.0}, {"grip_hold_m": -1.0}, {"grip_fade_m": 0.0}, {"probe_accept": 1.5},
    {"probe_accept": 0.0}, {"probe_lead_s": math.nan}, {"probe_duration_s": 0.0},
    {"probe_jerk_mps3": -1.0}, {"probe_min_speed_mps": math.inf},
    {"probe_confidence_max": 1.2},
])
def test_probe_params_validation_matches(bad):
    cp = _core.GovernorParams()
    for k, v in bad.items():
        setattr(cp, k, v)
    with pytest.raises(ValueError, match=next(iter(bad))):
        GovernorParams(**bad)
    with pytest.raises(ValueError, match=next(iter(bad))):
        _core.validate_governor_params(cp)


# ------------------------------------------------------------ traction map prior
def _ice_beyond(x0):
    return lambda x, y: np.where(np.asarray(x) >= x0, 0.05, np.inf)


@pytest.mark.parametrize("name", ["line", "waypoints", "half-circle-cw"])
def test_map_prior_agrees_and_brakes_on_the_remembered_ice(name, worst):
    traj = TRAJECTORIES[name]()
    x_end = float(traj.path.evaluate(traj.path.length_m)[0])
    prior = _ice_beyond(0.5 * x_end)
    pair = Pair(traj)
    pair.py = ReferenceGovernor(traj, DT, None, prior)
    pair.core = CoreGovernor(traj, DT, None, prior)
    pair.check()
    assert pair.py.output.mu_map_ahead == 0.05
    for _ in range(int(traj.duration_s / DT) * 3):
        o = pair.py.output
        pair.update(DT, o.ref[0], o.ref[1], o.ref[3], 1.2, 0.0, 0.05, False)
    # Braking planned on the remembered ice, never on the prior 1.2; no probe.
    assert pair.core.output.probes == 0
    assert pair.core.output.done
    worst[0] = max(worst[0], pair.worst)


def test_map_prior_bad_values_refused():
    traj = TRAJECTORIES["line"]()
    with pytest.raises(ValueError, match="grid_mu_prior"):
        CoreGovernor(traj, DT, None, lambda x, y: np.full(np.shape(x), np.nan))


def _trapezoid_with_one_slide(slide_at_ms: int | None) -> tuple[Pair, list, float | None]:
    """Both governors on a 5 m line at 1 m/s planned at 3 m/s^2 without a jerk
    limit, fed an ideal robot (on the reference) on a floor that shows at
    most 0.3 of grip (the 3 m/s^2 stop needs 0.38): the probe never sees the
    grip it needs. With ``slide_at_ms`` one slide flag arrives at that
    millisecond of the first probe. Returns the pair, per step (t, v_ref,
    v allowed) and the slide's time; v allowed is what the bound's braking
    curve and the plan allow: min(planned speed, sqrt(2 decel_limit
    remaining))."""
    traj = trajectory.line(5.0, trajectory.MotionLimits(1.0, 3.0, 3.0))
    pair = Pair(traj)
    plan_v = traj.sample_grid(DT, traj.duration_s + 1.0)[:, 3]
    probe_ms, t_slide = 0, None
    rows = []
    for k in range(int(12.0 / DT)):
        o = pair.py.output
        slide = False
        if o.probing and t_slide is None:
            probe_ms += 1
            slide = probe_ms == slide_at_ms
            if slide:
                t_slide = k * DT
        mu_used = min(abs(o.ref[5]) / G_SHARE, 0.3)
        o = pair.update(DT, o.ref[0], o.ref[1], o.ref[3], 1.2, 0.0, mu_used, slide)
        remaining = traj.path.length_m - o.s_ref_m
        planned = float(plan_v[min(int(round(o.virtual_time_s / DT)) + 1, len(plan_v) - 1)])
        allowed = min(planned, math.sqrt(2.0 * o.decel_limit_mps2 * max(remaining, 0.0)))
        rows.append((k * DT, o.ref[3], allowed))
        if o.done and o.ref[3] <= 1e-9:
            break
    return pair, rows, t_slide


G_SHARE = 9.80665 * 0.8


def test_a_slide_during_a_probe_does_not_hold_the_speed(worst):
    """A slide ends the probe; the reference then comes back, within the
    probe's duration, to what the bound (capped by the slide) allows. It
    used to stay at the probe's speed (0.37 m/s from 3.6 s to 7.5 s, the
    plan ending at 8.58 s against 6.35 s without the flag)."""
    _, rows_clean, _ = _trapezoid_with_one_slide(None)
    pair, rows, t_slide = _trapezoid_with_one_slide(200)
    assert t_slide is not None
    p = GovernorParams()
    k = int(round((t_slide + p.probe_duration_s) / DT))
    t, v, allowed = rows[k]
    assert v >= 0.95 * allowed, (t, v, allowed)
    # ... and stays there (but for later probes and the final stop, which
    # brake on purpose): the plan ends no later than without the flag.
    assert rows[-1][0] <= rows_clean[-1][0] + 0.05, (rows[-1][0], rows_clean[-1][0])
    assert pair.py.output.done
    worst[0] = max(worst[0], pair.worst)


def _cruise(pair, steps, mu_used, sliding):
    o = pair.py.output
    for _ in range(steps):
        o = pair.update(DT, o.ref[0], o.ref[1], o.ref[3], 1.2, 0.0, mu_used, sliding)
    return o


def test_a_slide_lowers_the_ceiling_and_never_raises_it(worst):
    """The ceiling a slide puts on the grip shown is its lowest reading while
    it holds: with the wheel inertia 0.4x the configured one the force a
    sliding wheel read grew from 0.052 to 0.077 through the slide, and the
    last reading set the ceiling (0.061 on a 0.05 floor, 29 mm past the
    goal on ice-tail)."""
    traj = trajectory.line(6.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0))
    params = GovernorParams(mu_assured=0.01)
    pair = Pair(traj, params=params)
    _cruise(pair, 1500, 0.04, False)
    _cruise(pair, 30, 0.05, True)  # the slide reads 0.05, then 0.08
    _cruise(pair, 30, 0.08, True)
    o = _cruise(pair, 100, 0.08, False)  # the force reads high after it
    assert o.mu_lcb == pytest.approx(params.brake_margin * 0.05)
    worst[0] = max(worst[0], pair.worst)
