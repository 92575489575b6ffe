"""Grip before slip in the daemon (issue 13), lockstep HIL: the `ice-tail`
floor (dry, then Burckhardt ice from x = 3 m) under a 5 m line at 1 m/s,
1 m/s^2 -- the daemon's configuration, the virtual robot's sensors (fixes at
20 Hz with 5 mm noise), simulated time, so the figures do not depend on the
machine's load.

Measured: probing on (the default), overshoot +0.0054 m, one probe, mu_hat
0.056 / 0.060 on the ice (true peak 0.05); probing off, the stop is planned
from the prior (1.2) and the robot overshoots by 0.741 m. A second pass on
the remembered map: no probe, overshoot +0.0051 m.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from slipd.safety import State

LINE = {"type": "line", "length_m": 5.0, "v_max_mps": 1.0, "a_max_mps2": 1.0,
        "d_max_mps2": 1.0}
ROBOT = {"encoder_period_s": 0.002}
# Ungoverned on ice the robot runs far past its reference: keep the tracking
# fault out of the way so the overshoot shows.
LOOSE = {"limits": {"tracking_error_max_m": 5.0, "heading_error_max_rad": 1.5}}


def _sections(probing: bool) -> dict:
    return {"governor": {"enabled": True, "probing": probing},
            "state": {"restore_weights": False}, **LOOSE}


def _drive(rig, wait_until, timeout=40.0):
    """Run LINE to rest; returns (max x, final x, probes, status traction)."""
    sup = rig.sup
    wait_until(rig.ready, 5.0, what="drives and IMU heard from")
    x0 = rig.robot.truth()["x_m"]
    sup.start(LINE)
    t0 = rig.clock()
    x_max = 0.0
    probes = 0
    while sup.state in (State.ARMING, State.RUNNING, State.STOPPING):
        if rig.clock() - t0 > timeout:
            pytest.fail(f"did not end within {timeout} s (state {sup.state.value})")
        x_max = max(x_max, rig.robot.truth()["x_m"] - x0)
        plan = sup.loop.plan
        if plan is not None and plan.governor is not None:
            probes = max(probes, plan.governor.output.probes)
        rig.run_for(0.005)
    rig.run_for(0.5)
    final = rig.robot.truth()["x_m"] - x0
    return max(x_max, final), final, probes, sup.status()["traction"]


def test_ice_tail_probe_finds_the_ice_before_the_stop(make_rig, wait_until, record_property):
    rig = make_rig("ice-tail", sections=_sections(True), robot_kwargs=ROBOT)
    x_max, final, probes, tr = _drive(rig, wait_until)
    assert rig.sup.fault is None, rig.sup.fault
    overshoot = x_max - LINE["length_m"]
    record_property("ice_tail", {"overshoot_m": overshoot, "final_m": final, "probes": probes,
                                 "mu_hat": tr["mu_hat"]})
    print(f"ice-tail lockstep, probing: overshoot {overshoot:+.4f} m, rest at {final:.4f} m, "
          f"{probes} probe(s), mu_hat {tr['mu_hat']}")
    assert overshoot <= 0.02
    assert abs(final - LINE["length_m"]) <= 0.03
    assert probes >= 1
    assert max(tr["mu_hat"]) < 0.15  # the ice was learned


def test_ice_tail_without_probing_overshoots(make_rig, wait_until, record_property):
    rig = make_rig("ice-tail", sections=_sections(False), robot_kwargs=ROBOT)
    x_max, final, probes, _ = _drive(rig, wait_until)
    overshoot = x_max - LINE["length_m"]
    record_property("ice_tail_no_probe", {"overshoot_m": overshoot})
    print(f"ice-tail lockstep, no probing: overshoot {overshoot:+.3f} m")
    assert probes == 0
    assert overshoot > 0.3


def test_second_pass_brakes_on_the_remembered_ice(make_rig, wait_until, record_property):
    """The traction map: the first pass measures the ice (the probe's slide:
    the map keeps only the cells where a wheel slid) and the supervisor keeps
    it in the state directory; a second daemon on the same state directory
    plans its stop from it (a remembered cell holds grip_hold_m further along
    the path), so it needs no probe and still stops at the goal."""
    first = make_rig("ice-tail", sections=_sections(True), robot_kwargs=ROBOT)
    _, _, probes_1, tr_1 = _drive(first, wait_until)
    first.sup.close()  # checkpoint: the map goes to <state.directory>
    assert first.sup.cfg.traction_map_path.exists()
    assert tr_1["traction_map"]["trusted_cells"] >= 2
    second = make_rig("ice-tail", sections=_sections(True), robot_kwargs=ROBOT)
    assert "restored traction map" in second.sup.traction_map_note
    x_max, final, probes_2, tr_2 = _drive(second, wait_until)
    assert second.sup.fault is None, second.sup.fault
    overshoot = x_max - LINE["length_m"]
    record_property("ice_tail_second_pass", {"overshoot_m": overshoot, "probes": probes_2,
                                             "map": tr_2["traction_map"]})
    print(f"ice-tail second pass: overshoot {overshoot:+.4f} m, probes {probes_1} -> "
          f"{probes_2}, map {tr_2['traction_map']}")
    assert probes_1 >= 1 and probes_2 == 0
    assert overshoot <= 0.02
    assert abs(final - LINE["length_m"]) <= 0.03


TRAPEZOID = {"type": "line", "length_m": 5.0, "v_max_mps": 1.0, "a_max_mps2": 3.0,
             "d_max_mps2": 3.0}
TRAPEZOID_LIMITS = {"a_max_mps2": 3.0, "d_max_mps2": 3.0, "j_max_mps3": 0.0}  # 0: trapezoid


def _time_to_goal(probing: bool) -> float:
    """dry-trapezoid in lockstep: slipd.metrics.path_metrics' time to goal
    [s] from RUNNING, on the true pose and speed sampled every 10 ms."""
    from hil.lockstep import lockstep_rig
    from slipd.metrics import path_metrics

    sections = {"limits": TRAPEZOID_LIMITS, "governor": {"probing": probing}}
    with lockstep_rig("floor-a", seed=1, sections=sections) as ls:
        sup = ls.sup
        ls.wait_ready()
        sup.start(TRAPEZOID)
        ls.run_until(lambda: sup.state is State.RUNNING, 5.0, "running")
        t0, rows = ls.clock(), []
        while sup.state in (State.RUNNING, State.STOPPING, State.ARMING):
            tr = ls.robot.truth()
            rows.append((ls.clock() - t0, tr["x_m"], tr["y_m"], tr["v_mps"]))
            ls.run_for(0.01)
        assert sup.fault is None, sup.fault
    a = np.array(rows)
    path = np.array([[0.0, 0.0], [TRAPEZOID["length_m"], 0.0]])
    ttg = path_metrics(a[:, 0], a[:, 1:3], a[:, 3], path)["time_to_goal"]
    assert math.isfinite(ttg), "the goal was never reached at rest"
    return ttg


def test_probing_costs_under_3_percent_on_a_dry_trapezoid_in_lockstep(record_property):
    """Issue 13: probing's cost on a dry floor, 3 m/s^2 without a jerk
    limit, in the daemon. Measured 5.32 s without probing, 5.45 s with
    (+2.4 %; slipd sim +2.1 %, slipd sim --daemon-config +2.1 %)."""
    off, on = _time_to_goal(False), _time_to_goal(True)
    cost = on / off - 1.0
    record_property("dry_trapezoid_s", {"off": off, "on": on})
    print(f"dry-trapezoid lockstep: {off:.3f} s without probing, {on:.3f} s with "
          f"({100 * cost:+.2f} %)")
    assert 0.0 <= cost <= 0.03
