"""Issue 13's model-error scenarios (radius-error, payload, dry-trapezoid) in
`slipd sim` at C++ speed: the figures before (the paper's law and the
baselines as they were), with the kinematic loop's slip compensation, and
with the nn-residual controller; and what the compensation must not break
(the rush scenarios, ice-patch)."""

import json
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

from slipd import SURFACES, governed, scenarios, simulation
from slipd.commands.sim import EXTRA_JSON_METRICS, _run_one

SLIPD = str(Path(sys.executable).parent / "slipd")


@cache
def plain(name: str, kind: str) -> dict[str, float]:
    """`slipd sim` without compensation (what every controller gave before)."""
    sc = scenarios.build(name)
    return _run_one(sc, kind, sc.governor_default).metrics


@cache
def comp(name: str, kind: str, governor: bool | None = None) -> simulation.SimResult:
    """`slipd sim --compensation on`: the daemon's period with the default
    [compensation] at the trajectory's v_max."""
    sc = scenarios.build(name)
    gov = sc.governor_default if governor is None else governor
    return simulation.run_cycle(sc, kind, governor=gov,
                                compensation=simulation.compensation_for(sc))


@pytest.mark.parametrize("kind", ["nn", "pd", "ct"])
def test_radius_error_lags_every_controller_before(kind):
    # 3 % radius error = 3 % steady slip: x_e ~ 0.03 v_r / k1 = 15 mm at 1 m/s
    # (issue 13 measured 10.8 mm RMS, 15.6 mm max on its plant).
    m = plain("radius-error", kind)
    assert 0.010 <= m["rms_position_error"] <= 0.013
    assert 0.015 <= m["max_position_error"] <= 0.017


@pytest.mark.parametrize("kind", ["nn", "nn-residual"])
def test_radius_error_with_compensation_under_2_mm(kind):
    m = comp("radius-error", kind).metrics
    assert m["rms_position_error"] <= 0.002        # measured 0.94 mm (nn), 0.81 (nn-residual)
    assert m["max_position_error"] <= 0.004
    assert m["overshoot"] <= 0.001


def test_payload_nn_residual_beats_the_better_of_ct_and_nn():
    res = plain("payload", "nn-residual")["rms_position_error"]
    best = min(plain("payload", "ct")["rms_position_error"],
               plain("payload", "nn")["rms_position_error"])
    assert res <= 0.8 * best                     # measured 0.30x (0.22 mm vs ct 0.72 mm)


def test_ice_patch_nn_residual_not_worse_than_ct():
    assert plain("ice-patch", "nn-residual")["rms_position_error"] <= \
        plain("ice-patch", "ct")["rms_position_error"]     # measured 0.18 vs 0.41 mm


def test_dry_trapezoid_figures():
    # No jerk limit at 3 m/s^2: the paper's law lags the steps of dv_r
    # (measured 5.3 mm RMS, 13.6 mm overshoot); the nominal model follows them.
    nn, ct, res = (plain("dry-trapezoid", k) for k in ("nn", "ct", "nn-residual"))
    assert nn["rms_position_error"] > 0.004 and nn["overshoot"] > 0.01
    assert ct["rms_position_error"] <= 0.001 and res["rms_position_error"] <= 0.001
    assert res["rms_position_error"] <= ct["rms_position_error"]
    assert res["time_to_goal"] <= 5.35


@pytest.mark.parametrize("kind", ["nn", "nn-residual"])
def test_compensation_keeps_the_rush_targets(kind):
    m = comp("floor-c-rush", kind).metrics
    t_min = governed.minimum_time_to_goal_s(SURFACES["ice"].peak_mu, 5.0, 1.0)
    assert m["overshoot"] <= 0.02 and m["max_path_error"] <= 0.05
    assert m["time_to_goal"] <= 1.15 * t_min
    m = comp("ice-patch-rush", kind).metrics
    assert m["overshoot"] <= 0.02 and m["max_path_error"] <= 0.05


@pytest.mark.parametrize("kind", ["nn", "ct", "nn-residual"])
def test_compensation_on_ice_patch_and_dry_floor(kind):
    for name in ("ice-patch", "floor-a"):
        with_c = comp(name, kind).metrics["rms_position_error"]
        assert with_c <= 1.3 * plain(name, kind)["rms_position_error"] + 1e-4, name


def test_velocity_limit_slows_an_unfollowable_reference():
    # Governor off on ice, a 1 m/s^2 reference: the outer loop chased it to
    # 1.58 m/s; with |v_c| <= 1.1 v_max the robot stays near 1.1 m/s.
    sc = scenarios.build("floor-c-rush")
    off = simulation.run_cycle(sc, "nn", governor=False)
    on = comp("floor-c-rush", "nn", governor=False)
    assert abs(off.history["body"][:, 0]).max() > 1.5
    assert abs(on.history["body"][:, 0]).max() <= 1.17   # 1.160 m/s measured
    assert on.metrics["overshoot"] < off.metrics["overshoot"]


def test_cli_radius_error_with_compensation(tmp_path):
    out = tmp_path / "r.json"
    p = subprocess.run([SLIPD, "sim", "--scenario", "radius-error", "--controller", "nn",
                        "--compensation", "on", "--json", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "[compensation on]" in p.stdout
    doc = json.loads(out.read_text())
    assert doc["compensation"] is True
    m = doc["results"]["nn"]
    assert set(EXTRA_JSON_METRICS) | {"rms_position_error", "max_position_error"} <= set(m)
    assert m["rms_position_error"] <= 0.002


def test_cli_compensation_needs_a_pose_trajectory():
    p = subprocess.run([SLIPD, "sim", "--scenario", "paper", "--compensation", "on"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "pose trajectory" in p.stderr
