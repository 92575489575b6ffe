"""ReferenceGovernor: feasible references untouched, waits for the robot,
friction-limited braking, never NaN or backwards."""

import math
import random

import numpy as np
import pytest
from reference.governor_ref import ReferenceGovernor

from slipd import trajectory
from slipd.governor import GovernorParams

DT = 1e-3


def _follow(traj, mu, conf=1.0, robot=None, n=None, params=None):
    """Run the governor with a robot that sits exactly on the reference
    (or at `robot(k, out)`); returns the (n, 7) reference and time scales.
    Probing is off unless `params` turn it on: this robot shows no grip."""
    gov = ReferenceGovernor(traj, DT, params or GovernorParams(probing=False))
    n = n if n is not None else int(traj.duration_s / DT) + 500
    refs, lams = [], []
    x, y, v = 0.0, 0.0, 0.0
    for k in range(n):
        if robot is not None:
            x, y, v = robot(k, gov.output)
        o = gov.update(DT, x, y, v, mu, conf)
        refs.append(list(o.ref))
        lams.append(o.time_scale)
        if robot is None:
            x, y, v = o.ref[0], o.ref[1], o.ref[3]
    return np.array(refs), np.array(lams), gov


@pytest.mark.parametrize("make", [
    lambda: trajectory.line(5.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0)),
    lambda: trajectory.line(6.0, trajectory.MotionLimits(1.0, 1.0, 1.0, math.inf)),
    lambda: trajectory.circle(1.0, trajectory.MotionLimits(0.5, 0.5, 0.5, 2.0)),
    lambda: trajectory.figure_eight(1.0, trajectory.MotionLimits(0.4, 0.5, 0.5, 2.0)),
])
@pytest.mark.parametrize("conf", [0.0, 1.0])
def test_feasible_reference_is_untouched(make, conf):
    traj = make()
    refs, lams, _ = _follow(traj, mu=1.2, conf=conf)
    # Update k returns the planned sample k (t = k dt).
    planned = traj.sample_grid(DT, (refs.shape[0] - 1) * DT)[:refs.shape[0]]
    n_move = int(traj.duration_s / DT) - 1
    assert np.all(lams[:n_move] == 1.0)
    np.testing.assert_allclose(refs[:n_move], planned[:n_move], atol=1e-9)


def test_icy_floor_limits_acceleration_and_braking():
    traj = trajectory.line(5.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0))
    p = GovernorParams()
    mu = 0.05
    refs, lams, gov = _follow(traj, mu=mu, conf=1.0, n=15000)
    a_mu = mu * p.gravity_mps2 * p.driven_load_share
    dv = refs[:, 5]
    assert dv.max() <= p.margin * a_mu + 4.0 * DT  # one step of the 4 m/s^3 jerk
    # (In the last millimetres, below 5 cm/s, the plan's own jerk-limited tail
    # may take over again.)
    moving = refs[:, 3] > 0.05
    assert dv[moving].min() >= -p.brake_margin * a_mu - 3e-3  # curve sampled per step
    assert refs[-1, 0] == pytest.approx(5.0)
    assert refs[-1, 3] == 0.0
    assert gov.output.done


def test_reference_waits_for_a_stuck_robot():
    traj = trajectory.line(5.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0))
    p = GovernorParams()
    refs, lams, gov = _follow(traj, mu=1.2, robot=lambda k, o: (0.0, 0.0, 0.0), n=5000)
    assert refs[:, 0].max() <= p.lead_max_m + 0.02
    assert refs[-1, 3] == pytest.approx(0.0, abs=1e-9)
    # ... and moves on once the robot does.
    x = [0.0]

    def robot(k, o):
        x[0] = o.ref[0]
        return x[0], 0.0, o.ref[3]

    gov2 = gov
    for _ in range(12000):
        x_m, y_m, v = robot(0, gov2.output)
        gov2.update(DT, x_m, y_m, v, 1.2, 1.0)
    assert gov2.output.done and gov2.output.ref[0] == pytest.approx(5.0)


def test_bad_inputs_never_nan_or_backwards():
    rng = random.Random(3)
    traj = trajectory.circle(1.0, trajectory.MotionLimits(0.5, 0.5, 0.5, 2.0))
    gov = ReferenceGovernor(traj, DT)
    bad = [math.nan, math.inf, -math.inf, -1.0, 0.0, -1e9, 1e9]
    s_last = 0.0
    tau_last = 0.0
    for k in range(20000):
        def pick(good):
            return rng.choice(bad) if rng.random() < 0.3 else good
        o = gov.output
        args = (pick(DT) if rng.random() < 0.1 else DT, pick(o.ref[0]), pick(o.ref[1]),
                pick(o.ref[3]), pick(rng.uniform(0.0, 1.2)), pick(rng.random()))
        o = gov.update(*args)
        assert all(math.isfinite(v) for v in o.ref), (k, args, o.ref)
        assert o.s_ref_m >= s_last - 1e-12
        assert o.virtual_time_s >= tau_last
        assert 0.0 <= o.time_scale <= 1.0
        assert o.ref[3] >= 0.0
        s_last, tau_last = o.s_ref_m, o.virtual_time_s


def test_zero_or_negative_mu_stops_without_going_backwards():
    traj = trajectory.line(5.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0))
    for mu in (0.0, -0.3, math.nan):
        refs, lams, _ = _follow(traj, mu=mu, n=3000)
        assert np.all(np.isfinite(refs))
        assert np.all(np.diff(refs[:, 0]) >= -1e-12)
        assert np.all(refs[:, 3] >= 0.0)


def test_params_validation():
    with pytest.raises(ValueError):
        GovernorParams(margin=-0.1)
    with pytest.raises(ValueError):
        GovernorParams(lead_target_m=0.2, lead_max_m=0.1)
    with pytest.raises(ValueError):
        ReferenceGovernor(trajectory.line(1.0, trajectory.MotionLimits(1, 1, 1)), math.nan)


# --------------------------------------------------------------- probing (issue 13)
G_SHARE = 9.80665 * 0.8


def _point_mass(traj, mu_at, params, n=14000):
    """The governor driving a point mass along a line on a floor whose peak
    friction is ``mu_at(x)``: the mass follows the reference's acceleration
    plus a PD on the reference, clipped at the floor's grip (then it slides,
    and mu_hat learns the floor there, as the traction estimator does).
    Returns (positions, probes, slid, final output)."""
    gov = ReferenceGovernor(traj, DT, params)
    x = v = 0.0
    mu_hat, slid = 1.2, False
    xs = []
    a = 0.0
    sliding = False
    for _ in range(n):
        o = gov.update(DT, x, 0.0, v, mu_hat, 1.0 if slid else 0.0,
                       abs(a) / G_SHARE, sliding)
        a_want = o.ref[5] + 8.0 * (o.ref[3] - v) + 16.0 * (o.ref[0] - x)
        a_max = mu_at(x) * G_SHARE
        sliding = abs(a_want) > a_max
        a = max(-a_max, min(a_max, a_want))
        if sliding:
            slid, mu_hat = True, mu_at(x)
        v += a * DT
        x += v * DT
        xs.append(x)
    return np.array(xs), gov.output.probes, slid, gov.output


LINE5 = trajectory.line(5.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0))


def _ice_tail(x):
    return 1.2 if x < 3.0 else 0.05


def test_probe_on_ice_tail_stops_at_the_goal():
    xs, probes, slid, out = _point_mass(LINE5, _ice_tail, GovernorParams())
    assert probes >= 1 and slid
    assert xs.max() - 5.0 <= 0.02
    assert out.done


def test_ice_tail_without_probing_overshoots():
    xs, probes, slid, _ = _point_mass(LINE5, _ice_tail, GovernorParams(probing=False))
    assert probes == 0
    assert xs.max() - 5.0 > 0.2


def test_probe_on_dry_floor_costs_little_and_never_slides():
    dry = lambda x: 1.2  # noqa: E731
    xs_on, probes, slid, _ = _point_mass(LINE5, dry, GovernorParams())
    xs_off, _, _, _ = _point_mass(LINE5, dry, GovernorParams(probing=False))
    assert probes >= 1 and not slid
    t_on = np.argmax(xs_on >= 5.0 - 1e-3) * DT
    t_off = np.argmax(xs_off >= 5.0 - 1e-3) * DT
    assert t_on <= 1.03 * t_off
    assert xs_on.max() - 5.0 <= 0.005
