"""Differential test: the C++ estimator the daemon runs (slipd.estimation.
CoreEstimator) against the Python reference (tests/reference/estimator_ref.py
Estimator),
step by step on the same inputs: turning, slipping, IMU dropouts, late,
too-old and future position fixes, resets with and without a heading,
slides that widen the covariance, a robot carried off (consistent gated
fixes re-localise), inconsistent bursts (they do not) and requested
re-localisations."""

from __future__ import annotations

import math
import random

import pytest
from reference.estimator_ref import Estimator

import slipd_core as _core
from slipd import config
from slipd.estimation import CoreEstimator

TOL = 1e-12
FIELDS = ("x_m", "y_m", "theta_rad", "v_mps", "w_radps", "v_odo_mps", "nu_l_mps", "nu_r_mps",
          "slip_l", "slip_r", "slip_mean", "heading_initialised", "heading_source",
          "fixes_used", "fixes_dropped", "fixes_gated", "fix_now_x_m", "fix_now_y_m",
          "position_sigma_m", "slip_sigma", "steady_slip_l", "steady_slip_r",
          "steady_slip_mean", "steady_slip_sigma", "gated_in_row", "relocalisations",
          "last_relocalise_kind", "last_relocalise_jump_m", "last_distance_sigma",
          "relocalise_pending", "last_fix_id")


def _assert_same(py: Estimator, core: CoreEstimator, where: str) -> None:
    for f in FIELDS:
        a, b = getattr(py, f), getattr(core, f)
        if isinstance(a, float):
            assert abs(a - b) <= TOL * max(1.0, abs(a)), (where, f, a, b)
        else:
            assert a == b, (where, f, a, b)
    for a, b in zip(py._p, core.covariance, strict=True):
        assert abs(a - b) <= TOL * max(1.0, abs(a)), (where, "covariance", py._p, core.covariance)


def _scenario(seed: int, cfg: config.EstimationConfig) -> None:
    rng = random.Random(seed)
    restores = random.Random(-seed)  # its own draws: the motion and fixes stay as they were
    py = Estimator(cfg, 0.0625, 0.412)
    core = CoreEstimator(cfg, 0.0625, 0.412)
    # true motion: speed and yaw rate change every 0.5 s; traction slip 0-40 %
    x = y = th = 0.0
    t, dt = 100.0, 1e-3
    v, w, slip = 0.5, 0.0, 0.1
    imu_gap_until = -1.0
    burst = 0
    for k in range(6000):
        if k % 500 == 0:
            v, w, slip = rng.uniform(-1.0, 1.5), rng.uniform(-1.0, 1.0), rng.uniform(0.0, 0.4)
        if k % 1700 == 900:
            imu_gap_until = t + rng.uniform(0.05, 0.4)  # IMU stale for a while
        step = dt * rng.uniform(0.6, 1.6)  # the loop's real, jittered interval
        t += step
        th += w * step
        x += (1 - slip) * v * math.cos(th) * step
        y += (1 - slip) * v * math.sin(th) * step
        d = 0.412
        nu_l, nu_r = v - w * d / 2, v + w * d / 2
        imu = t > imu_gap_until
        yaw = math.remainder(th + rng.gauss(0.0, 0.002), 2 * math.pi) if imu else math.nan
        rate = w + rng.gauss(0.0, 0.01) if imu else math.nan
        py.update(t, step, nu_l, nu_r, yaw, rate)
        out = core.update_scalars(t, step, nu_l, nu_r, yaw, rate)
        assert out == (core.x_m, core.y_m, core.theta_rad, core.v_mps, core.w_radps,
                       core.slip_l, core.slip_r, core.slip_mean)
        _assert_same(py, core, f"seed {seed} step {k}")
        if k % 20 == 7:
            lag = rng.choice([0.0, 0.02, 0.05, 0.3, 0.7, -0.01])  # 0.7 s: too old; < 0: future
            sigma = rng.choice([None, 0.002, 0.02])
            fx, fy = x + rng.gauss(0.0, 0.003), y + rng.gauss(0.0, 0.003)
            if rng.random() < 0.1:  # an outlier: the Mahalanobis gate's case
                fx += rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 50.0)
            if burst > 0:  # a faulty localiser: wild and inconsistent
                fx, fy = rng.uniform(-50, 50), rng.uniform(-50, 50)
                burst -= 1
            fid = py.add_fix(fx, fy, t - lag, sigma)
            assert core.add_fix(fx, fy, t - lag, sigma) == fid
            if rng.random() < 0.2:  # an earlier fix's outcome, pending or not
                back = fid - rng.randint(0, 70)
                assert py.fix_outcome(back)[0] == core.fix_outcome(back)[0], back
        if k % 40 == 11:  # the traction estimator's view: sometimes a slide
            body = v * (1 - slip) + rng.choice([0.0, 0.0, rng.uniform(-0.5, 0.5)])
            args = (body, rng.random() < 0.2, 0.12, 0.002)
            py.widen_for_slide(*args)
            core.widen_for_slide(*args)
        if k % 3000 == 1500:  # carried off: the fixes after it all agree, far away
            x += rng.uniform(2.0, 5.0)
            y -= rng.uniform(2.0, 5.0)
        if k % 3000 == 2100:
            burst = 10
        if k % 3000 == 2700:
            py.relocalise()
            core.relocalise()
        if k % 2500 == 1200:  # a learnt steady slip read back (slipd.steady_slip)
            mean, sigma = restores.uniform(-0.1, 0.1), restores.uniform(0.001, 0.2)
            assert py.restore_steady_slip(mean, sigma) and core.restore_steady_slip(mean, sigma)
        if k % 2500 == 2499:
            pose = (rng.uniform(-1, 1), rng.uniform(-1, 1))
            theta = rng.choice([None, 0.3])
            py.reset(*pose, theta)
            core.reset(*pose, theta)
            x, y = pose
            th = 0.3 if theta is not None else th
            _assert_same(py, core, f"seed {seed} reset at {k}")
    assert core.fixes_used > 100 and core.fixes_dropped > 5
    assert cfg.fix_gate_sigma == 0 or core.fixes_gated > 0
    # the carry-offs re-localised (without a gate every fix is fused instead)
    assert cfg.fix_gate_sigma == 0 or core.relocalisations >= 1


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_core_matches_reference_step_by_step(seed):
    _scenario(seed, config.EstimationConfig())


def test_core_matches_reference_with_other_gains():
    _scenario(4, config.EstimationConfig(heading_gain_per_s=0.0, imu_yaw_offset_rad=0.2,
                                         slip_filter_tau_s=0.5, fix_max_age_s=0.1,
                                         odometry_noise_m_per_sqrt_m=0.05))
    _scenario(5, config.EstimationConfig(fix_gate_sigma=0.0))  # no gate: outliers fused


def test_fix_queue_keeps_the_newest_64_as_the_reference():
    cfg = config.EstimationConfig()
    py, core = Estimator(cfg, 0.0625, 0.412), CoreEstimator(cfg, 0.0625, 0.412)
    for est in (py, core):
        for k in range(200):
            est.update(1.0 + k * 1e-3, 1e-3, 1.0, 1.0, 0.0, 0.0)
        for k in range(100):  # more than the queue holds before the next update
            est.add_fix(0.1 + 0.001 * k, 0.0, 1.1 + 0.0005 * k)
        est.update(1.2, 1e-3, 1.0, 1.0, 0.0, 0.0)
    _assert_same(py, core, "after 100 queued fixes")
    assert core.fixes_used + core.fixes_dropped == 64


@pytest.mark.parametrize(("args", "message"), [
    ((math.nan, 0.0, 1.0), "position fix x_m=nan must be finite"),
    ((0.0, math.inf, 1.0), "position fix y_m=inf must be finite"),
    ((0.0, 0.0, -math.inf), "position fix t_s=-inf must be finite"),
    ((0.0, 0.0, 1.0, 0.0), "position fix sigma_m=0.0 must be in [0.001, 100] m"),
    ((0.0, 0.0, 1.0, 1e155), "position fix sigma_m=1e+155 must be in [0.001, 100] m"),
    ((0.0, 0.0, 1.0, 9e-4), "position fix sigma_m=0.0009 must be in [0.001, 100] m"),
    ((2e7, 0.0, 1.0), "position fix x_m=20000000.0 is beyond 1e7 m"),
    ((0.0, 0.0, 1.0, math.nan), "position fix sigma_m=nan must be finite"),
])
def test_bad_fix_same_error_and_nothing_queued(args, message):
    cfg = config.EstimationConfig()
    for est in (Estimator(cfg, 0.0625, 0.412), CoreEstimator(cfg, 0.0625, 0.412)):
        est.update(1.0, 1e-3, 0.0, 0.0, 0.0, 0.0)
        with pytest.raises(ValueError) as info:
            est.add_fix(*args)
        assert str(info.value) == message
        est.update(1.001, 1e-3, 0.0, 0.0, 0.0, 0.0)
        assert est.fixes_used == 0 and est.fixes_dropped == 0


def test_bad_config_is_one_clear_line():
    with pytest.raises(ValueError, match=r"invalid estimator config slip_filter_tau_s=0: must be "
                                         r"finite and > 0"):
        _core.Estimator(
            heading_gain_per_s=5.0, imu_yaw_offset_rad=0.0, position_fix_noise_m=0.005,
            odometry_noise_m_per_sqrt_m=0.01, slip_process_noise_per_sqrt_s=0.5,
            slip_filter_tau_s=0.0, fix_max_age_s=0.5, wheel_radius_m=0.0625, track_m=0.412)


def test_no_finite_input_makes_the_estimate_non_finite():
    """Absurd but finite inputs (up to 1.7e308), fixes at the bounds, far-off
    time stamps: the core and the reference stay finite and agree."""
    rng = random.Random(11)
    extremes = [0.0, 1e-300, 1e-3, 1.0, 10.0, 99.0, 1e3, 1e10, 1e100, 1e300, 1.7e308]
    cfg = config.EstimationConfig()
    for trial in range(20):
        py, core = Estimator(cfg, 0.0625, 0.412), CoreEstimator(cfg, 0.0625, 0.412)
        t = 0.0
        for k in range(500):
            dt = rng.choice([1e-3, 0.0, 2.0, 1e300, -1.0])
            t += 1e-3
            args = [t, dt] + [rng.choice(extremes) * rng.choice([-1, 1]) for _ in range(4)]
            py.update(*args)
            core.update(*args)
            if k % 7 == 3:
                fix = (rng.choice([-1e7, 0.0, 1e7, 3.3]), rng.choice([-1e7, 0.0, 1e7]),
                       t - rng.choice([0.0, 1e-3, 1e300, -1e300]), rng.choice([1e-3, 100.0]))
                py.add_fix(*fix)
                core.add_fix(*fix)
            for f in ("x_m", "y_m", "theta_rad", "v_mps", "w_radps", "slip_mean",
                      "position_sigma_m", "slip_sigma", "steady_slip_mean", "steady_slip_sigma"):
                assert math.isfinite(getattr(core, f)), (trial, k, f, args)
            _assert_same(py, core, f"fuzz {trial} step {k}")


@pytest.mark.parametrize("mean,sigma", [
    (math.nan, 0.01), (0.0, math.inf), (0.6, 0.01), (-0.51, 0.01), (0.0, 0.0), (0.0, -0.1),
    (0.0, 1.5),
])
def test_an_absurd_restored_steady_slip_changes_nothing(mean, sigma):
    cfg = config.EstimationConfig()
    for est in (Estimator(cfg, 0.0625, 0.412), CoreEstimator(cfg, 0.0625, 0.412)):
        before = (est.steady_slip_mean, est.steady_slip_sigma)
        assert est.restore_steady_slip(mean, sigma) is False
        assert (est.steady_slip_mean, est.steady_slip_sigma) == before
