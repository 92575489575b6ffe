"""TractionEstimator: convergence on each surface, dry-to-ice, bad inputs."""

import math

import pytest
from reference.traction_ref import TractionEstimator

from slipd import SURFACES, Floor, SensorModel, TractionPlant, scenarios
from slipd.traction import TractionEstimatorParams


def _drive(floor, torque, duration_s, seed=5):
    """Open-loop torque on both wheels of the traction plant; returns a list of
    (t, x, mu_hat_min, confidence_min, mu_true_min)."""
    plant = TractionPlant(scenarios.traction_plant_params(floor))
    sensors = SensorModel(scenarios._traction_sensors(seed))
    sensors.reset(plant.state)
    est = TractionEstimator(TractionEstimatorParams())
    dt = 1e-3
    tau = 0.0
    out = []
    for k in range(int(round(duration_s / dt))):
        st = plant.state
        m = sensors.measure(st, dt)
        e = est.update(dt, tau, tau, m.wheel_speed_radps[0], m.wheel_speed_radps[1],
                       m.position_m[0], m.position_m[1], m.yaw_rad, m.yaw_rate_radps)
        out.append((k * dt, st.pose[0], e.mu_hat_min, e.confidence_min,
                    min(st.mu_available)))
        tau = torque(k * dt)
        plant.step((tau, tau), dt)
    return out


@pytest.mark.parametrize("surface", ["wet", "snow", "ice"])
def test_converges_to_peak_after_sliding(surface):
    # A torque ramp to 30 N m takes every surface but dry past its peak (20 N m
    # leaves a wet wheel at 7 % slip, 94 % of its peak: not a slide).
    out = _drive(Floor(SURFACES[surface]), lambda t: min(6.0 * t, 30.0), 6.0)
    first = next(k for k, row in enumerate(out) if row[3] > 0.9)
    assert first < len(out) - 500, "never slid"
    for _, _, mu, _, _ in out[first + 300:first + 500]:  # 0.3-0.5 s into the slide
        true = SURFACES[surface].peak_mu
        assert abs(mu / true - 1.0) < 0.2, (surface, mu, true)


def test_dry_stays_at_the_prior_when_it_cannot_slide():
    # 20 N m is short of dry asphalt's peak (~25 N m): no slide, so mu_hat is
    # the prior upper bound (1.2), within 20 % of the true 1.17, never below
    # what the wheels delivered.
    out = _drive(Floor(SURFACES["dry"]), lambda t: min(6.0 * t, 20.0), 2.0)
    for _, _, mu, _, _ in out:
        assert mu == pytest.approx(1.2)
    assert abs(out[-1][2] / SURFACES["dry"].peak_mu - 1.0) < 0.2


def test_dry_to_ice_transition():
    floor = Floor(SURFACES["dry"])
    floor.add_patch(1.0, 1e3, -1e3, 1e3, SURFACES["ice"])
    out = _drive(floor, lambda t: 3.0, 4.0)
    on_ice = [row for row in out if row[1] > 1.0]
    assert on_ice, "never reached the ice"
    t_ice = on_ice[0][0]
    before = [row for row in out if row[0] < t_ice]
    assert min(row[2] for row in before) > 0.5          # dry: no false slide
    later = [row for row in on_ice if row[0] > t_ice + 1.0]
    assert later
    # The plant's +-0.2 N m disturbance torque is +-3.2 N at the rim, +-0.012
    # in mu on ice (+-24 % of its 0.05): the held peak rides on it.
    for _, _, mu, _, _ in later:
        assert abs(mu / 0.05 - 1.0) < 0.25


def test_recovers_when_grip_returns():
    # Ice for x < 0.3 m, dry beyond, 3 N m throughout: slides on the ice, then
    # grips; mu_hat rises back toward the prior once the wheels deliver more
    # than the ice allowed without slipping.
    floor = Floor(SURFACES["ice"])
    floor.add_patch(0.3, 1e3, -1e3, 1e3, SURFACES["dry"])
    out = _drive(floor, lambda t: 3.0, 5.0)
    t_dry = next(row[0] for row in out if row[1] > 0.3)
    on_ice = [row for row in out if t_dry - 0.3 < row[0] < t_dry]
    assert max(row[2] for row in on_ice) < 0.06
    final = out[-1]
    assert final[0] > t_dry + 3.0
    # The spinning wheels' grab on the dry floor shows ~0.4 (mu_hat 0.375);
    # at 3 N m they then roll at 0.11, short of the 0.95 mu_hat the return to
    # the prior asks, so mu_hat stays at what the floor has shown.
    assert final[2] > 0.3


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_bad_inputs_never_produce_nan(bad):
    est = TractionEstimator()
    good = (1e-3, 1.0, 1.0, 5.0, 5.0, 0.1, 0.0, 0.0, 0.0)
    for k in range(200):
        args = list(good)
        args[k % len(args)] = bad
        e = est.update(*args)
        e = est.update(*good)
        for x in (*e.mu_hat, *e.confidence, *e.mu_obs, *e.slip, *e.force_n,
                  e.body_speed_mps, e.body_accel_mps2):
            assert math.isfinite(x)
        assert all(est.params.mu_floor <= m <= est.params.mu_prior for m in e.mu_hat)
    assert e.rejected == 200


def test_zero_and_negative_inputs():
    est = TractionEstimator()
    for args in [(1e-3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                 (1e-3, -20.0, -20.0, -3.0, -3.0, -1.0, -1.0, -3.0, -1.0),
                 (0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
                 (-1e-3, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)]:
        for _ in range(100):
            e = est.update(*args)
        assert all(math.isfinite(x) for x in (*e.mu_hat, *e.confidence, *e.slip))
        assert all(m >= est.params.mu_floor for m in e.mu_hat)


def test_params_validation():
    with pytest.raises(ValueError):
        TractionEstimatorParams(mu_prior=-0.1)
    with pytest.raises(ValueError):
        TractionEstimatorParams(body_force_weight=2.0)
