"""Inputs gated (issue 12, item 3), on the lockstep rig: runtime gains
within the configuration's limits, plans validated before acceptance,
position fixes within physical bounds and gated against the estimate."""

import math
import re

import numpy as np
import pytest

from slipd.safety import FaultCode, State
from slipd.supervisor import CommandError


def test_tau_max_never_above_the_configured_and_booleans_are_not_numbers(make_rig):
    rig = make_rig()
    sup = rig.sup
    configured = sup.cfg.gains().tau_max
    before = sup.get_gains()
    for values, msg in (({"tau_max": 1e6}, "must be in"),
                        ({"tau_max": configured * 1.001}, "at most the configured"),
                        ({"kv": True}, "boolean"), ({"w_max": 0}, "projection"),
                        ({"w_max": sup.cfg.limits.weight_norm_max}, "projection")):
        with pytest.raises(CommandError, match=msg):
            sup.set_gains(values)
        assert sup.get_gains() == before  # nothing changed
    assert sup.set_gains({"tau_max": configured / 2})["tau_max"] == configured / 2
    assert sup.loop.limiter.tau_max_nm == configured / 2


@pytest.mark.parametrize("values,msg", [
    ({"kv": "60"}, "must be a number, not a str"), ({"kv": ["60", 60]}, "not a str"),
    ({"e_max": 1e-300}, "e_max=1e-300: must be in [0.001, 100] m"),
    ({"phi": 0}, "phi=0: must be in [0.0001, 10] m/s"),
    ({"kv": 1e6}, "kv=1000000.0: must be in (0, 1000]"),
    ({"lambda": 1e6}, "must be in (0, 100] 1/s"),
    ({"kv": [50, 1e6]}, "must be in (0, 1000]"),
])
def test_runtime_gains_keep_to_their_ranges(make_rig, values, msg):
    rig = make_rig()
    before = rig.sup.get_gains()
    with pytest.raises(CommandError, match=re.escape(msg)) as e:
        rig.sup.set_gains(values)
    assert "\n" not in str(e.value) and rig.sup.get_gains() == before


def test_the_configuration_narrows_the_runtime_ranges(make_rig):
    rig = make_rig(sections={"controller": {"gain_ranges": {"kv": [20, 120]}}})
    before = rig.sup.get_gains()
    with pytest.raises(CommandError, match=re.escape("kv=150: must be in [20, 120] N m s/m "
                                                     "(controller.gain_ranges)")):
        rig.sup.set_gains({"kv": 150})
    assert rig.sup.get_gains() == before
    assert rig.sup.set_gains({"kv": 120})["kv"] == [120.0, 120.0]


@pytest.mark.parametrize("age_s,msg", [(1e308, "old"), (-1e308, "in the future"),
                                       (0.6, "old"), (-0.1, "in the future")])
def test_a_fix_time_stamp_must_be_near_now(make_rig, age_s, msg):
    rig = make_rig(fixes=False)
    est = rig.sup.estimator
    rig.run_for(0.1)
    before = (est.fixes_used, est.fixes_dropped, est.fixes_gated)
    with pytest.raises(CommandError, match=msg):
        rig.sup.position_fix(0.0, 0.0, rig.sup._clock() - age_s)
    rig.run_for(0.1)
    assert (est.fixes_used, est.fixes_dropped, est.fixes_gated) == before
    rig.sup.position_fix(0.0, 0.0, rig.sup._clock() - 0.01)  # recent: taken


@pytest.mark.parametrize("spec,msg", [
    ({"type": "line", "length_m": 1.0, "j_max_mps3": 1e-300}, "j_max_mps3=1e-300 must be in"),
    ({"type": "line", "length_m": 1.0, "heading_rad": 1e308}, "heading_rad=1e+308 must be in"),
    ({"type": "waypoints", "points": [[0, 0], [1e308, 0]]}, "within"),
    ({"type": "waypoints", "points": [[0, 0], [1, float("nan")]]}, "finite"),
    ({"type": "waypoints", "points": [[0, 0], [True, 1]]}, "pairs of numbers"),
    ({"type": "waypoints", "points": [[0, 0], [1, 0]] * 600}, "2 to 1000"),
    ({"type": "line", "length_m": 1e300}, "length_m=1e+300 must be in"),
    ({"type": "line", "length_m": 290.0}, "37.3 MB of plan, more than limits.plan_max_mb"),
    ({"type": "circle", "radius_m": 1e-300}, "radius_m=1e-300 must be in"),
    ({"type": "circle", "radius_m": 1.0, "turns": True}, "turns=True must be a finite"),
    ({"type": "circle", "radius_m": 1.0, "direction": True}, "direction=True must be 1 or -1"),
    ({"type": "line", "length_m": 1.0, "v_max_mps": 1e-300}, "v_max_mps=1e-300 must be in"),
    ({"type": "figure_eight", "size_m": 1e-300}, "size_m=1e-300 must be in"),
])
def test_plans_are_validated_before_acceptance(make_rig, spec, msg):
    rig = make_rig()
    rig.wait_until(rig.ready, 5.0, what="ready")
    with pytest.raises(CommandError, match=re.escape(msg)) as e:
        rig.sup.start(spec)
    assert "\n" not in str(e.value)
    rig.run_for(0.1)
    assert rig.sup.state is State.IDLE and rig.sup.fault is None


def test_a_plan_leaving_the_workspace_is_refused(make_rig):
    rig = make_rig(sections={"limits": {"workspace_half_width_m": 2.0}})
    rig.wait_until(rig.ready, 5.0, what="ready")
    with pytest.raises(CommandError, match="leaves the workspace"):
        rig.sup.start({"type": "line", "length_m": 3.0})
    rig.sup.start({"type": "line", "length_m": 1.0})
    assert rig.wait_state({State.IDLE, State.FAULT}, 10.0) is State.IDLE


@pytest.mark.parametrize("x,y,sigma,msg", [
    (0.0, 0.0, 1e155, "sigma_m"), (0.0, 0.0, 1e-4, "sigma_m"), (0.0, 0.0, 0.0, "sigma_m"),
    (0.0, 0.0, 101.0, "sigma_m"), (1e6, 0.0, None, "workspace"), (0.0, -1e308, None, "workspace"),
    (math.inf, 0.0, None, "finite"), (0.0, 0.0, True, "sigma_m"),
])
def test_fixes_outside_physical_bounds_are_refused(make_rig, x, y, sigma, msg):
    rig = make_rig(fixes=False)
    est = rig.sup.estimator
    rig.run_for(0.1)
    before = (est.fixes_used, est.fixes_dropped, est.fixes_gated)
    with pytest.raises(CommandError, match=msg):
        rig.sup.position_fix(x, y, None, sigma)
    rig.run_for(0.1)
    assert (est.fixes_used, est.fixes_dropped, est.fixes_gated) == before


def test_outlier_fixes_are_gated_counted_and_warned(make_rig):
    rig = make_rig(fixes=False)
    sup, est = rig.sup, rig.sup.estimator
    rig.run_for(0.2)
    sup.position_fix(0.0, 0.0)
    rig.run_for(0.1)
    used = est.fixes_used
    x0, y0 = est.x_m, est.y_m
    sup.position_fix(900.0, 0.0, sigma_m=0.01)  # in the workspace, 90,000 sigma off
    rig.run_for(0.1)
    assert est.fixes_gated == 1 and est.fixes_used == used
    assert abs(est.x_m - x0) < 0.01 and abs(est.y_m - y0) < 0.01  # odometry noise only
    st = sup.status()
    assert st["estimation"]["fixes_gated"] == 1
    assert any("gated" in w["message"] for w in st["warnings"])


def test_no_finite_fix_in_bounds_makes_the_pose_nan(make_rig):
    """Extreme but admissible fixes (sigma at both ends, coordinates at the
    workspace's edge, time stamps at the ends of what is taken: far-off ones
    are refused, test_a_fix_time_stamp_must_be_near_now) never make the
    estimate non-finite; the robot can still start afterwards."""
    rig = make_rig(fixes=False)
    sup, est = rig.sup, rig.sup.estimator
    rig.wait_until(rig.ready, 5.0, what="ready")
    ws = sup.cfg.limits.workspace_half_width_m
    rng = np.random.default_rng(3)
    for _ in range(300):
        x, y = rng.uniform(-ws, ws, 2)
        sigma = float(rng.choice([1e-3, 100.0, rng.uniform(1e-3, 100.0)]))
        t = sup._clock() + float(rng.choice([0.0, -0.49, 0.049, -0.01]))
        sup.position_fix(float(x), float(y), t, sigma)
        rig.run_for(0.002)
    assert all(math.isfinite(v) for v in (est.x_m, est.y_m, est.theta_rad,
                                          est.position_sigma_m, est.slip_mean))
    assert sup.state is State.IDLE and sup.fault is None


def test_a_non_finite_estimate_faults_even_idle_and_reset_recovers(make_rig):
    rig = make_rig(fixes=False)
    sup = rig.sup
    rig.wait_until(rig.ready, 5.0, what="ready")
    sup.estimator.reset(math.nan, 0.0, None)  # injected on purpose: no input can do it
    rig.run_for(0.01)
    assert sup.state is State.FAULT and sup.fault.code is FaultCode.NONFINITE_ESTIMATE
    with pytest.raises(CommandError, match="reset first"):
        sup.start({"type": "line", "length_m": 0.5})
    sup.reset()
    rig.run_for(0.2)
    assert sup.state is State.IDLE and math.isfinite(sup.estimator.x_m)
    assert any("not finite" in w["message"] for w in sup.status()["warnings"])
    rig.wait_until(rig.ready, 5.0, what="ready")
    sup.start({"type": "line", "length_m": 0.5})
    assert rig.wait_state({State.IDLE, State.FAULT}, 10.0) is State.IDLE, sup.fault
