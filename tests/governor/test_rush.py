"""Closed-loop targets of issue 6 on the rush scenarios and the dry floor."""

import math

import pytest

from slipd import SURFACES, governed, scenarios


@pytest.fixture(scope="module")
def floor_c_rush():
    return {gv: governed.run(scenarios.build("floor-c-rush"), "nn", governor=gv)
            for gv in (True, False)}


def test_floor_c_rush_governed_meets_targets(floor_c_rush):
    m = floor_c_rush[True].metrics
    t_min = governed.minimum_time_to_goal_s(SURFACES["ice"].peak_mu, 5.0, 1.0)
    assert m["overshoot"] <= 0.02
    assert m["max_path_error"] <= 0.05
    assert m["time_to_goal"] <= 1.15 * t_min
    assert all(math.isfinite(v) for v in m.values())


def test_floor_c_rush_mu_hat_after_one_second(floor_c_rush):
    h = floor_c_rush[True].history
    k = int(round(1.0 / 1e-3))
    mu = h["mu_hat"][k].min()
    assert abs(mu / SURFACES["ice"].peak_mu - 1.0) < 0.2


def test_floor_c_rush_without_governor_overshoots(floor_c_rush):
    m = floor_c_rush[False].metrics
    assert m["overshoot"] > 0.5


def test_ice_patch_rush_governed_meets_bounds():
    m = governed.run(scenarios.build("ice-patch-rush"), "nn", governor=True).metrics
    assert m["overshoot"] <= 0.02
    assert m["max_path_error"] <= 0.05


def test_dry_floor_time_to_goal_unchanged():
    sc = scenarios.build("floor-a")
    on = governed.run(sc, "nn", governor=True).metrics["time_to_goal"]
    off = governed.run(sc, "nn", governor=False).metrics["time_to_goal"]
    assert abs(on / off - 1.0) < 0.01


def test_minimum_time_matches_bang_bang_without_drag():
    # No drag: 1 m/s at a = mu g share, 5 m: t = v/a + L/v.
    a = 0.05 * 9.80665 * 0.8
    t = governed.minimum_time_to_goal_s(0.05, 5.0, 1.0, body_drag_ns_per_m=0.0)
    assert t == pytest.approx(1.0 / a + 5.0, rel=1e-3)
