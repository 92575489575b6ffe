"""Tests for slipd.trajectory (pure NumPy; no compiled extension needed).

Tolerances used below:
* limits: 1e-9 relative (the profile is piecewise-polynomial, evaluated in closed form);
* jerk from finite differences of dv: j_max * (1 + 1e-6);
* derivative consistency (central differences, dt = 1e-3 s, S-curve profiles so dv is
  continuous): 1e-5 for pose/v, 1e-4 for w/dw on the C-infinity figure eight;
  integrated (trapezoid) consistency for the waypoint spline, whose dkappa/ds jumps at
  waypoints: 1e-5 absolute.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slipd.trajectory import (
    REF_COLUMNS,
    CirclePath,
    FigureEightPath,
    LinePath,
    MotionLimits,
    RefSample,
    SpeedProfile,
    Trajectory,
    WaypointPath,
    circle,
    figure_eight,
    line,
    paper_wheel_reference,
    waypoints,
)

REL = 1e-9
IX = {name: i for i, name in enumerate(REF_COLUMNS)}


def _profile_grid(p: SpeedProfile, n: int = 4001) -> np.ndarray:
    return np.unique(np.concatenate((np.linspace(0.0, p.duration_s, n), p.breakpoints_s)))


def _assert_within_limits(p: SpeedProfile, lim: MotionLimits, n: int = 4001) -> None:
    t = _profile_grid(p, n)
    s, v, a = p.evaluate(t)
    assert np.all(v <= p.speed_cap_mps * (1 + REL) + 1e-15)
    assert np.all(v <= lim.v_max * (1 + REL))
    assert np.all(v >= 0.0)
    assert np.all(a <= lim.a_max * (1 + REL))
    assert np.all(a >= -lim.d_max * (1 + REL))
    assert np.all(np.diff(s) >= -1e-12 * p.length_m)
    assert np.all((s >= 0.0) & (s <= p.length_m))
    if math.isfinite(lim.j_max):
        tg = np.linspace(0.0, p.duration_s, n)  # uniform grid: no near-duplicate times
        jerk = np.diff(p.evaluate(tg).d2s_mps2) / np.diff(tg)
        assert np.all(np.abs(jerk) <= lim.j_max * (1 + 1e-6))
    end = p.evaluate(p.duration_s)
    assert end.s_m == p.length_m and end.ds_mps == 0.0 and end.d2s_mps2 == 0.0
    start = p.evaluate(0.0)
    assert start.s_m == 0.0 and start.ds_mps == 0.0 and start.d2s_mps2 == 0.0


# --------------------------------------------------------------------------- limits


@pytest.mark.parametrize("field", ["v_max", "a_max", "d_max", "j_max", "a_lat_max"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, "fast", True])
def test_motion_limits_rejects_bad_values(field, bad):
    kw = {"v_max": 1.0, "a_max": 1.0, "d_max": 1.0, "j_max": 2.0, "a_lat_max": 3.0}
    kw[field] = bad
    with pytest.raises(ValueError, match=field) as exc:
        MotionLimits(**kw)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("field", ["v_max", "a_max", "d_max"])
def test_motion_limits_inf_only_where_allowed(field):
    kw = {"v_max": 1.0, "a_max": 1.0, "d_max": 1.0}
    kw[field] = math.inf
    with pytest.raises(ValueError, match=rf"{field} must be finite and > 0"):
        MotionLimits(**kw)
    lim = MotionLimits(1, 2, 3, j_max=math.inf, a_lat_max=math.inf)
    assert lim.j_max == math.inf and isinstance(lim.v_max, float)


def test_motion_limits_message_names_value_and_allowed():
    with pytest.raises(
        ValueError, match=r"MotionLimits\.j_max must be > 0 or inf \[m/s\^3\], got -2"
    ):
        MotionLimits(1, 1, 1, j_max=-2)


# --------------------------------------------------------------------------- profiles


@pytest.mark.parametrize(
    ("length", "v", "a", "d", "expected"),
    [
        (5.0, 1.0, 1.0, 1.0, 6.0),  # 1 s accel + 4 s cruise + 1 s decel
        (5.0, 1.0, 1.0, 2.0, 5.75),  # 1 + (5 - 0.5 - 0.25)/1 + 0.5
        (0.5, 1.0, 1.0, 1.0, 2.0 * math.sqrt(0.5)),  # triangle, v_peak = sqrt(0.5)
    ],
)
def test_trapezoid_duration_matches_formula(length, v, a, d, expected):
    p = SpeedProfile(length, MotionLimits(v, a, d))
    assert p.duration_s == pytest.approx(expected, rel=1e-12)
    _assert_within_limits(p, p.limits)


def test_trapezoid_short_path_peak_formula():
    lim = MotionLimits(v_max=2.0, a_max=1.0, d_max=3.0)
    p = SpeedProfile(0.3, lim)
    v_peak = math.sqrt(2 * 0.3 * 1.0 * 3.0 / 4.0)
    assert p.peak_speed_mps == pytest.approx(v_peak, rel=1e-12)
    assert p.duration_s == pytest.approx(v_peak / 1.0 + v_peak / 3.0, rel=1e-12)


def test_scurve_duration_matches_formula():
    # a reached: ramp time v/a + a/j = 1.5 s, ramp distance 0.75 m each, cruise 3.5 s.
    p = SpeedProfile(5.0, MotionLimits(1.0, 1.0, 1.0, j_max=2.0))
    assert p.duration_s == pytest.approx(6.5, rel=1e-12)
    # a not reached (v < a^2/j): ramp time 2 sqrt(v/j) = 2 s, distance 0.5 m each.
    p = SpeedProfile(3.0, MotionLimits(0.5, 2.0, 2.0, j_max=0.5))
    assert p.duration_s == pytest.approx(2.0 + 2.0 + 2.0 / 0.5, rel=1e-12)
    _assert_within_limits(p, p.limits)


def test_line_trajectory_scurve():
    lim = MotionLimits(v_max=0.8, a_max=0.5, d_max=0.7, j_max=1.5)
    heading = 0.7
    tr = line(4.0, lim, start=(1.0, -2.0), heading_rad=heading)
    dt = 1e-3
    g = tr.sample_grid(dt)
    assert g.shape[1] == 7 and g.shape[0] == math.ceil((tr.duration_s + 1.0) / dt - 1e-9) + 1
    end = tr.sample(tr.duration_s)
    assert end.x_m == pytest.approx(1.0 + 4.0 * math.cos(heading), abs=1e-12)
    assert end.y_m == pytest.approx(-2.0 + 4.0 * math.sin(heading), abs=1e-12)
    assert end.s_m == 4.0 and end.v_mps == 0.0 and end.dv_mps2 == 0.0
    v, dv = g[:, IX["v_mps"]], g[:, IX["dv_mps2"]]
    assert v[0] == 0.0 and dv[0] == 0.0 and v[-1] == 0.0 and dv[-1] == 0.0
    assert v.max() == pytest.approx(0.8, rel=1e-12)
    assert np.all(v <= lim.v_max * (1 + REL))
    assert np.all(dv <= lim.a_max * (1 + REL)) and np.all(dv >= -lim.d_max * (1 + REL))
    assert np.max(np.abs(np.diff(dv) / dt)) <= lim.j_max * (1 + 1e-6)
    assert np.max(np.abs(np.diff(dv) / dt)) >= lim.j_max * 0.99  # jerk actually used
    assert np.all(g[:, IX["w_radps"]] == 0.0) and np.all(g[:, IX["theta_rad"]] == heading)
    # Rest hold after the end: the final second is constant.
    tail = g[np.arange(g.shape[0]) * dt > tr.duration_s + 1e-9]
    assert tail.size and np.all(tail == tail[0])


def test_line_trapezoid_limits_and_end():
    lim = MotionLimits(v_max=1.0, a_max=1.0, d_max=1.0)
    tr = line(5.0, lim)
    assert tr.duration_s == pytest.approx(6.0)
    g = tr.sample_grid(0.01)
    assert g[:, IX["v_mps"]].max() == pytest.approx(1.0)
    assert np.all(np.abs(g[:, IX["dv_mps2"]]) <= 1.0 * (1 + REL))
    assert tr.sample(100.0).x_m == 5.0


@pytest.mark.parametrize("j_max", [math.inf, 4.0, 0.3])
def test_short_path_peak_below_vmax(j_max):
    lim = MotionLimits(v_max=2.0, a_max=1.0, d_max=1.5, j_max=j_max)
    p = SpeedProfile(0.4, lim)
    assert p.peak_speed_mps < lim.v_max
    t = _profile_grid(p)
    assert p.evaluate(t).ds_mps.max() == pytest.approx(p.peak_speed_mps, rel=1e-9)
    _assert_within_limits(p, lim)
    assert p.evaluate(p.duration_s).s_m == 0.4
    assert p.evaluate(p.duration_s + 5.0).s_m == 0.4
    # Just before the end it is (continuously) close to L.
    assert p.evaluate(p.duration_s * (1 - 1e-9)).s_m == pytest.approx(0.4, abs=1e-9)


def test_profile_vectorised_matches_scalar_and_clamps_time():
    p = SpeedProfile(2.0, MotionLimits(1.0, 1.0, 2.0, j_max=3.0))
    t = np.linspace(-1.0, p.duration_s + 1.0, 37).reshape(37, 1)
    s, v, a = p.evaluate(t)
    assert s.shape == (37, 1)
    for k in (0, 5, 20, 36):
        sk, vk, ak = p.evaluate(float(t[k, 0]))
        assert isinstance(sk, float)
        assert (sk, vk, ak) == (s[k, 0], v[k, 0], a[k, 0])
    assert p.evaluate(-3.0) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="t_s"):
        p.evaluate(math.nan)


def test_profile_s_is_integral_of_speed():
    p = SpeedProfile(3.0, MotionLimits(1.2, 0.8, 1.1, j_max=2.5))
    t = np.linspace(0.0, p.duration_s, 20001)
    s, v, a = p.evaluate(t)
    ds = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))))
    dv = np.concatenate(([0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * np.diff(t))))
    assert np.max(np.abs(ds - s)) < 1e-6
    assert np.max(np.abs(dv - v)) < 1e-6


@settings(max_examples=150, deadline=None)
@given(
    length=st.floats(1e-3, 200.0),
    v_max=st.floats(0.01, 5.0),
    a_max=st.floats(0.01, 10.0),
    d_max=st.floats(0.01, 10.0),
    j_max=st.one_of(st.just(math.inf), st.floats(0.01, 200.0)),
    kappa=st.one_of(st.just(0.0), st.floats(0.01, 10.0)),
    a_lat=st.one_of(st.just(math.inf), st.floats(0.01, 5.0)),
)
def test_profile_property_within_limits(length, v_max, a_max, d_max, j_max, kappa, a_lat):
    lim = MotionLimits(v_max, a_max, d_max, j_max=j_max, a_lat_max=a_lat)
    p = SpeedProfile(length, lim, max_abs_curvature_1pm=kappa)
    _assert_within_limits(p, lim, n=2001)
    v = p.evaluate(_profile_grid(p, 2001)).ds_mps
    assert np.all(kappa * v**2 <= a_lat * (1 + REL))
    assert p.evaluate(p.duration_s).s_m == length
    # Continuity into the end hold: s just before the end is (numerically) L.
    t_end = p.duration_s * (1 - 1e-12)
    assert p.evaluate(t_end).s_m == pytest.approx(length, rel=1e-9, abs=1e-12)


def test_profile_rejects_bad_inputs():
    lim = MotionLimits(1, 1, 1)
    with pytest.raises(ValueError, match="length_m"):
        SpeedProfile(0.0, lim)
    with pytest.raises(TypeError, match="limits"):
        SpeedProfile(1.0, None)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_abs_curvature_1pm"):
        SpeedProfile(1.0, lim, max_abs_curvature_1pm=-1.0)


# --------------------------------------------------------------------------- paths


def _path_consistency(path, n: int = 40001, tol_dir=1e-6, tol_k=1e-5, tol_dk=1e-4):
    s = np.linspace(0.0, path.length_m, n)
    h = s[1] - s[0]
    x, y, th, k, dk = path.evaluate(s)
    inner = slice(1, -1)
    assert np.max(np.abs(np.gradient(x, h) - np.cos(th))[inner]) < tol_dir
    assert np.max(np.abs(np.gradient(y, h) - np.sin(th))[inner]) < tol_dir
    assert np.max(np.abs(np.gradient(th, h) - k)[inner]) < tol_k
    assert np.max(np.abs(np.gradient(k, h) - dk)[inner]) < tol_dk
    assert np.max(np.abs(np.diff(th))) < 1e-2  # unwrapped heading


def test_circle_path_geometry():
    R, h0 = 1.5, 0.3
    c = CirclePath(R, start=(2.0, 1.0), heading_rad=h0, turns=1.25, direction=-1)
    assert c.length_m == pytest.approx(2 * math.pi * R * 1.25)
    s = np.linspace(0.0, c.length_m, 2001)
    x, y, th, k, dk = c.evaluate(s)
    assert (x[0], y[0], th[0]) == pytest.approx((2.0, 1.0, h0))
    assert np.allclose(np.hypot(x - c.center[0], y - c.center[1]), R, atol=1e-12)
    assert np.all(k == -1.0 / R) and np.all(dk == 0.0)
    assert th[-1] == pytest.approx(h0 - 2 * math.pi * 1.25)
    _path_consistency(c)


def test_circle_trajectory_w_equals_v_over_r_and_lateral_cap():
    R = 0.8
    lim = MotionLimits(v_max=2.0, a_max=1.0, d_max=1.0, j_max=5.0, a_lat_max=0.5)
    tr = circle(R, lim, turns=2.0)
    g = tr.sample_grid(0.005)
    v, w = g[:, IX["v_mps"]], g[:, IX["w_radps"]]
    assert np.allclose(w, v / R, rtol=1e-12, atol=1e-15)
    assert np.allclose(g[:, IX["dw_radps2"]], g[:, IX["dv_mps2"]] / R, atol=1e-15)
    assert v.max() == pytest.approx(math.sqrt(0.5 * R), rel=1e-9)  # lateral cap binds
    assert np.all(v**2 / R <= 0.5 * (1 + REL))
    end = tr.sample(tr.duration_s)
    assert (end.x_m, end.y_m) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert end.theta_rad == pytest.approx(4 * math.pi)


def test_figure_eight_geometry():
    fe = FigureEightPath(1.0, start=(1.0, 2.0), heading_rad=0.4)
    assert fe.length_m == pytest.approx(12.194446940209833, rel=1e-9)
    x0, y0, th0, k0, _ = fe.evaluate(0.0)
    x1, y1, th1, _, _ = fe.evaluate(fe.length_m)
    assert (x0, y0, th0) == pytest.approx((1.0, 2.0, 0.4), abs=1e-12)
    assert (x1, y1, th1) == pytest.approx((1.0, 2.0, 0.4), abs=1e-12)  # net turn 0
    assert k0 == pytest.approx(0.0, abs=1e-12)
    # First lobe turns left for direction=+1, right for -1.
    assert fe.evaluate(0.25 * fe.length_m).curvature_1pm > 0
    assert FigureEightPath(1.0, direction=-1).evaluate(1.0).curvature_1pm < 0
    # Lobe bounding box 2R x 2R (in the local frame): check via the unrotated curve.
    local = FigureEightPath(1.0, heading_rad=-math.pi / 4)  # local axes == world axes
    x, y = local.evaluate(np.linspace(0.0, local.length_m, 20001))[:2]
    assert np.ptp(x) == pytest.approx(4.0, abs=1e-6) and np.ptp(y) == pytest.approx(2.0, abs=1e-6)
    s = np.linspace(0.0, fe.length_m, 20001)
    _, _, _, k, dk = fe.evaluate(s)
    assert np.max(np.abs(k)) == pytest.approx(2.395144, rel=1e-5)
    assert np.max(np.abs(k)) <= fe.max_abs_curvature_1pm
    # Continuous (Lipschitz): no step larger than max|dkappa/ds| * ds allows.
    assert np.max(np.abs(np.diff(k))) <= np.max(np.abs(dk)) * (s[1] - s[0]) * 1.001
    assert np.max(np.abs(dk)) < 10.0
    _path_consistency(fe)


def _check_time_consistency(tr: Trajectory, dt: float, knots_s=()) -> np.ndarray:
    """Pointwise central-difference checks of the 7 reference columns.

    Samples within 2 steps of a profile breakpoint (jerk switch: dv has a corner) or of a
    waypoint (dkappa/ds jumps: dw and d2theta/dt2 jump) are masked for the derivative
    checks that a corner would degrade by O(jump * dt); everywhere else the tolerances
    are 1e-5 (O(dt^2) truncation).
    """
    g = tr.sample_grid(dt)
    x, y, th, v, w, dv, dw = g.T
    t = np.arange(g.shape[0]) * dt
    s = tr.profile.evaluate(t).s_m
    near_break = np.min(np.abs(t[:, None] - tr.profile.breakpoints_s[None, :]), axis=1) <= 2 * dt
    near_knot = np.zeros_like(near_break)
    for sk in knots_s:
        near_knot |= np.abs(s - sk) <= 2 * dt * tr.profile.limits.v_max
    inner = np.zeros_like(near_break)
    inner[1:-1] = True

    def fd(f):
        return np.gradient(f, dt)

    assert np.max(np.abs(fd(x) - v * np.cos(th))[inner]) < 1e-5
    assert np.max(np.abs(fd(y) - v * np.sin(th))[inner]) < 1e-5
    assert np.max(np.abs(fd(th) - w)[inner & ~near_knot]) < 1e-5
    # v is piecewise quadratic in t: central differences are exact away from breakpoints.
    assert np.max(np.abs(fd(v) - dv)[inner & ~near_break]) < 1e-8
    # At a breakpoint the corner in dv costs at most |jerk jump| * dt / 4 <= j_max * dt / 2.
    assert np.max(np.abs(fd(v) - dv)[inner]) <= tr.profile.limits.j_max * dt / 2 + 1e-9
    assert np.max(np.abs(fd(w) - dw)[inner & ~near_break & ~near_knot]) < 1e-5
    return g


def test_figure_eight_trajectory_consistency():
    lim = MotionLimits(v_max=0.6, a_max=0.4, d_max=0.5, j_max=1.0, a_lat_max=0.4)
    tr = figure_eight(1.2, lim, start=(0.5, -0.5), heading_rad=-1.0)
    g = _check_time_consistency(tr, 1e-3)
    x, y, th, v, w, _, _ = g.T
    kappa = tr.path.max_abs_curvature_1pm
    assert np.all(np.abs(w * v) <= lim.a_lat_max * (1 + 1e-6))  # |kappa| v^2
    assert v.max() == pytest.approx(math.sqrt(0.4 / kappa), rel=1e-9)
    assert (x[-1], y[-1], th[-1]) == pytest.approx((0.5, -0.5, -1.0), abs=1e-9)


def test_line_and_circle_trajectory_consistency():
    lim = MotionLimits(v_max=0.7, a_max=0.6, d_max=0.9, j_max=3.0)
    _check_time_consistency(line(2.0, lim, heading_rad=2.0), 1e-3)
    _check_time_consistency(circle(0.5, lim, heading_rad=-0.5, direction=-1), 1e-3)


def test_waypoint_path_interpolates_and_is_c2():
    pts = [(0.0, 0.0), (1.0, 0.0), (2.0, 1.0), (3.0, 1.0), (3.0, 3.0), (1.5, 2.5)]
    wp = WaypointPath(pts)
    x, y, _, _, _ = wp.evaluate(wp.knot_s_m)
    assert np.max(np.hypot(x - np.array(pts)[:, 0], y - np.array(pts)[:, 1])) < 1e-6
    assert wp.knot_s_m[0] == 0.0 and wp.knot_s_m[-1] == wp.length_m
    # Curvature continuous across each interior waypoint (left/right limits agree).
    eps = 1e-7
    for sk in wp.knot_s_m[1:-1]:
        kl = wp.evaluate(sk - eps).curvature_1pm
        kr = wp.evaluate(sk + eps).curvature_1pm
        assert abs(kl - kr) < 1e-4
    s = np.linspace(0.0, wp.length_m, 40001)
    k = wp.evaluate(s).curvature_1pm
    assert np.max(np.abs(np.diff(k))) < 0.01
    assert np.max(np.abs(k)) <= wp.max_abs_curvature_1pm
    # Natural end conditions: zero curvature at both ends.
    assert wp.evaluate(0.0).curvature_1pm == pytest.approx(0.0, abs=1e-9)
    assert wp.evaluate(wp.length_m).curvature_1pm == pytest.approx(0.0, abs=1e-9)
    # Position/heading/curvature consistent (dkappa/ds jumps at knots -> loose dk check).
    _path_consistency(wp, tol_k=2e-3, tol_dk=5.0)


def test_waypoint_path_end_headings_and_straight_line():
    wp = WaypointPath([(0, 0), (2, 1), (4, 0)], start_heading_rad=0.0, end_heading_rad=-0.5)
    assert wp.evaluate(0.0).heading_rad == pytest.approx(0.0, abs=1e-12)
    assert wp.evaluate(wp.length_m).heading_rad == pytest.approx(-0.5, abs=1e-12)
    two = WaypointPath([(1, 1), (4, 5)])
    assert two.length_m == pytest.approx(5.0, rel=1e-12)
    _, _, th, k, _ = two.evaluate(np.linspace(0, 5, 11))
    assert np.allclose(th, math.atan2(4, 3)) and np.allclose(k, 0, atol=1e-12)
    collinear = WaypointPath([(0, 0), (1, 1), (3, 3), (3.5, 3.5)])
    assert collinear.length_m == pytest.approx(3.5 * math.sqrt(2), rel=1e-12)
    assert np.allclose(collinear.evaluate(np.linspace(0, 4, 9)).curvature_1pm, 0.0, atol=1e-9)


def test_waypoint_trajectory_consistency():
    pts = [(0, 0), (1.0, 0.5), (2.0, 0.0), (2.5, 1.5), (1.0, 2.0)]
    lim = MotionLimits(v_max=0.5, a_max=0.5, d_max=0.5, j_max=2.0, a_lat_max=0.3)
    tr = waypoints(pts, lim, start_heading_rad=0.2)
    dt = 1e-3
    g = _check_time_consistency(tr, dt, knots_s=tr.path.knot_s_m)
    x, y, th, v, w, dv, dw = g.T

    def cumtrapz(f):
        return np.concatenate(([0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * dt)))

    # Integrated (trapezoid) consistency over the whole run, knots included: smooth
    # integrands give O(dt^2); each jump of dw at a waypoint adds <= |jump| * dt / 2.
    assert np.max(np.abs(x[0] + cumtrapz(v * np.cos(th)) - x)) < 1e-5
    assert np.max(np.abs(y[0] + cumtrapz(v * np.sin(th)) - y)) < 1e-5
    assert np.max(np.abs(th[0] + cumtrapz(w) - th)) < 1e-5
    assert np.max(np.abs(cumtrapz(dv) - v)) < 1e-6
    dw_jumps = np.sort(np.abs(np.diff(dw)))[-(len(pts) - 2) :]
    assert np.max(np.abs(cumtrapz(dw) - w)) <= dw_jumps.sum() * dt / 2 + 1e-5
    assert (x[-1], y[-1]) == pytest.approx((1.0, 2.0), abs=1e-9)
    assert th[0] == pytest.approx(0.2)
    assert np.all(np.abs(w * v) <= lim.a_lat_max * (1 + 1e-6))


@pytest.mark.parametrize(
    ("points", "match"),
    [
        ([(0, 0)], "at least 2"),
        ([], "at least 2"),
        ([(0, 0), (1, 1), (1, 1)], "repeat consecutively"),
        ([(0, 0), (math.nan, 1)], "finite"),
        ([(0, 0), (math.inf, 1)], "finite"),
        ([(0, 0, 0), (1, 1, 1)], "shape"),
        ("abc", "points"),
    ],
)
def test_waypoint_path_rejects_bad_points(points, match):
    with pytest.raises(ValueError, match=match) as exc:
        WaypointPath(points)
    assert "WaypointPath.points" in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: LinePath(-1.0), "length_m"),
        (lambda: LinePath(1.0, start=(0, math.nan)), "start"),
        (lambda: LinePath(1.0, heading_rad=math.inf), "heading_rad"),
        (lambda: CirclePath(0.0), "radius_m"),
        (lambda: CirclePath(1.0, turns=0.0), "turns"),
        (lambda: CirclePath(1.0, direction=2), "direction"),
        (lambda: FigureEightPath(-2.0), "size_m"),
        (lambda: FigureEightPath(1.0, direction=0), "direction"),
        (lambda: WaypointPath([(0, 0), (1, 0)], end_heading_rad=math.nan), "end_heading_rad"),
    ],
)
def test_path_rejects_bad_inputs(factory, field):
    with pytest.raises(ValueError, match=field):
        factory()


def test_path_evaluate_scalar_vector_and_clipping():
    path = FigureEightPath(0.7)
    s = np.array([[0.0, 1.0], [2.5, 3.0]])
    res = path.evaluate(s)
    assert all(r.shape == (2, 2) for r in res)
    one = path.evaluate(2.5)
    assert all(isinstance(r, float) for r in one)
    assert one == tuple(r[1, 0] for r in res)
    assert path.evaluate(-1.0) == path.evaluate(0.0)
    assert path.evaluate(1e3) == path.evaluate(path.length_m)
    with pytest.raises(ValueError, match="s_m"):
        path.evaluate([0.0, math.nan])


# --------------------------------------------------------------------------- trajectory API


def test_trajectory_sample_matches_grid_and_api():
    tr = figure_eight(1.0, MotionLimits(0.5, 0.5, 0.5, j_max=1.0))
    g = tr.sample_grid(0.1, t_end_s=2.0)
    assert g.shape == (21, 7)
    assert np.allclose(tr.grid_times_s(0.1, 2.0), np.arange(21) * 0.1)
    r = tr.sample(1.3)
    assert isinstance(r, RefSample)
    assert np.array_equal(r.as_array(), g[13])
    assert r.s_m == tr.profile.evaluate(1.3).s_m
    assert REF_COLUMNS == ("x_m", "y_m", "theta_rad", "v_mps", "w_radps", "dv_mps2", "dw_radps2")
    default = tr.sample_grid(0.25)
    assert (default.shape[0] - 1) * 0.25 >= tr.duration_s + 1.0 - 1e-9
    with pytest.raises(ValueError, match="dt_s"):
        tr.sample_grid(0.0)
    with pytest.raises(ValueError, match="t_s"):
        tr.sample(math.nan)
    with pytest.raises(ValueError, match="length_m"):
        Trajectory(LinePath(2.0), SpeedProfile(3.0, MotionLimits(1, 1, 1)))


# --------------------------------------------------------------------------- paper reference


def test_paper_wheel_reference():
    t = np.array([0.0, math.pi / 2, math.pi])
    nu, dnu = paper_wheel_reference(t)
    assert nu.shape == (3, 2) and dnu.shape == (3, 2)
    assert np.allclose(nu, [[0.0, 0.0], [0.1, 0.1], [0.0, 0.0]], atol=1e-15)
    assert np.allclose(dnu, [[0.1, 0.1], [0.0, 0.0], [-0.1, -0.1]], atol=1e-15)
    nu1, dnu1 = paper_wheel_reference(0.5)
    assert nu1.shape == (2,) and nu1[0] == pytest.approx(0.1 * math.sin(0.5))
    assert dnu1[1] == pytest.approx(0.1 * math.cos(0.5))
