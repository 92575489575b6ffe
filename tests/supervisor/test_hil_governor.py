"""Traction-aware references in the daemon (issue 6), against the virtual
robot (in process, python-can `virtual` bus, position fixes at 20 Hz with
5 mm noise, encoder estimates at 500 Hz as in bench/loop.py).

* floor-c (Burckhardt ice, peak mu 0.05): a 3 m line at 1 m/s with 1 m/s^2
  acceleration and deceleration limits is infeasible (the floor gives about
  0.39 m/s^2). Governed, the robot stops within a few cm of the goal; with
  ``[governor] enabled = false`` it overshoots by more than a metre.
* floor-a (dry): a feasible reference is untouched: the time scale stays 1
  and the time to the goal is the planned one (within 1 %), the same as
  with the governor off.
* a stop on ice brakes the *governed* reference from where it is, within the
  estimated grip, and the robot comes to rest at it.
* velocity mode is never governed, but mu_hat is estimated and reported.

The governed rush and the stop on ice run on both drive protocols (the
``protocol`` fixture: virtual ODrives, virtual CiA 402 nodes).

Measured (one run each, 2-core machine): floor-c governed overshoot
+0.008 m (rest at 2.999 m), time to goal 5.53 s against the floor's
bang-bang minimum 5.55 s (to 5 mm of the goal), mu_hat 0.059 / 0.063 (true
peak 0.05); ungoverned overshoot +1.70 m; floor-a time to goal 3.253 s
governed, 3.248 s with the governor off, 3.250 s planned (the loop's cycle
count from RUNNING to the end of the reference).
"""

from __future__ import annotations

import math

import pytest

from slipd.governed import minimum_time_to_goal_s
from slipd.safety import State

RUSH = {"type": "line", "length_m": 3.0, "v_max_mps": 1.0, "a_max_mps2": 1.0,
        "d_max_mps2": 1.0}
FEASIBLE = {"type": "line", "length_m": 2.0, "v_max_mps": 1.0, "a_max_mps2": 1.0,
            "d_max_mps2": 1.0}
ICE_PEAK_MU = 0.05
# A robot left behind by an ungoverned reference on ice is metres off its
# reference: the tracking fault would end the run before the overshoot shows.
LOOSE = {"limits": {"tracking_error_max_m": 5.0, "heading_error_max_rad": 1.5}}
ROBOT = {"encoder_period_s": 0.002}


def _sections(enabled: bool, extra: dict | None = None) -> dict:
    out = {"governor": {"enabled": enabled}, "state": {"restore_weights": False}}
    for k, v in (extra or {}).items():
        out.setdefault(k, {}).update(v)
    return out


def _drive(rig, wait_until, spec, timeout=30.0, stop_after_s=None):
    """Run `spec` to rest. Returns samples (every ~5 ms) and the loop's clock
    [s] at the RUNNING and STOPPING entries (its clock, not a cycle count: a
    cycle skipped on a busy machine still advances the reference)."""
    sup = rig.sup
    wait_until(rig.ready, 5.0, what="drives and IMU heard from")
    x0 = rig.robot.truth()["x_m"]
    sup.start(spec)
    tel = sup.loop.telemetry
    samples = []
    marks: dict[str, float] = {}
    t0 = rig.clock()
    stopped = False
    while True:
        st = sup.state
        if st is State.RUNNING and "running" not in marks:
            marks["running"] = tel.t_s
        if st is State.STOPPING and "stopping" not in marks:
            marks["stopping"] = tel.t_s
        if st not in (State.ARMING, State.RUNNING, State.STOPPING):
            break
        if rig.clock() - t0 > timeout:
            pytest.fail(f"{spec} did not end within {timeout} s (state {st.value})")
        if stop_after_s is not None and not stopped and st is State.RUNNING and \
                rig.clock() - t0 > stop_after_s:
            sup.stop()
            stopped = True
        tr = rig.robot.truth()
        samples.append({"t": rig.clock() - t0, "x": tr["x_m"] - x0, "v": tr["v_mps"],
                        "ref_x": tel.ref_x_m - x0, "ref_v": tel.ref_v_mps,
                        "time_scale": tel.time_scale, "lead": tel.lead_m,
                        "state": st})
        rig.run_for(0.005)
    rig.run_for(0.2)
    final = rig.robot.truth()["x_m"] - x0
    return samples, marks, final


def test_floor_c_rush_is_governed_and_stops_at_the_goal(make_rig, wait_until, record_property,
                                                        protocol):
    rig = make_rig("floor-c", sections=_sections(True), robot_kwargs=ROBOT, protocol=protocol)
    samples, _, final = _drive(rig, wait_until, RUSH)
    sup = rig.sup
    assert sup.fault is None, sup.fault
    assert sup.state is State.IDLE
    goal = RUSH["length_m"]
    overshoot = max(s["x"] for s in samples + [{"x": final}]) - goal
    st = sup.status()
    tr = st["traction"]
    record_property("governed", {"overshoot_m": overshoot, "final_m": final,
                                 "mu_hat": tr["mu_hat"]})
    print(f"{protocol} floor-c rush governed: overshoot {overshoot:+.4f} m, rest at {final:.4f} m, "
          f"mu_hat {tr['mu_hat']}, min time scale "
          f"{min(s['time_scale'] for s in samples):.2f}")
    assert overshoot <= 0.03
    assert abs(final - goal) <= 0.03
    # The governor acted: it slowed the reference, and kept it near the robot.
    assert min(s["time_scale"] for s in samples if s["state"] is State.RUNNING) < 0.8
    assert max(abs(s["ref_x"] - s["x"]) for s in samples) < 0.25
    # ... without giving away much time: the floor's bang-bang minimum (true mu).
    t_goal = next(s["t"] for s in samples if s["x"] >= goal - 0.005) - \
        next(s["t"] for s in samples if s["state"] is State.RUNNING)
    t_min = minimum_time_to_goal_s(ICE_PEAK_MU, goal, RUSH["v_max_mps"])
    print(f"  time to goal {t_goal:.2f} s, floor minimum {t_min:.2f} s")
    assert t_goal < 1.4 * t_min
    # mu_hat learned on ice, with confidence; the status says so.
    assert all(abs(m - ICE_PEAK_MU) <= 0.3 * ICE_PEAK_MU for m in tr["mu_hat"]), tr
    assert tr["governor"]["enabled"] is True
    assert len(tr["confidence"]) == 2 and all(0.0 <= c <= 1.0 for c in tr["confidence"])


def test_floor_c_rush_without_the_governor_overshoots(make_rig, wait_until, record_property):
    rig = make_rig("floor-c", sections=_sections(False, LOOSE), robot_kwargs=ROBOT)
    samples, _, final = _drive(rig, wait_until, RUSH)
    assert rig.sup.fault is None, rig.sup.fault
    overshoot = max(s["x"] for s in samples + [{"x": final}]) - RUSH["length_m"]
    record_property("ungoverned", {"overshoot_m": overshoot})
    print(f"floor-c rush ungoverned: overshoot {overshoot:+.3f} m")
    assert overshoot > 0.5
    assert all(s["time_scale"] == 1.0 for s in samples)
    tr = rig.sup.status()["traction"]
    assert tr["governor"] == {"enabled": False, "active": False}


@pytest.mark.parametrize("enabled", [True, False])
def test_floor_a_feasible_reference_untouched(make_rig, wait_until, enabled, record_property):
    # Probing (issue 13) touches a feasible reference on purpose, by a probe:
    # test_floor_a_probing_costs_little_and_never_slides.
    rig = make_rig("floor-a", sections=_sections(enabled, {"governor": {"probing": False}}),
                   robot_kwargs=ROBOT)
    sup = rig.sup
    samples, marks, final = _drive(rig, wait_until, FEASIBLE)
    assert sup.fault is None, sup.fault
    duration = sup.plan(FEASIBLE, (0.0, 0.0, 0.0)).duration_s
    # loop time from RUNNING to the end of the reference
    t_goal = marks["stopping"] - marks["running"]
    record_property("time_to_goal", {"governor": enabled, "t_s": t_goal, "planned_s": duration})
    print(f"floor-a feasible, governor {'on' if enabled else 'off'}: time to goal "
          f"{t_goal:.3f} s, planned {duration:.3f} s")
    assert t_goal == pytest.approx(duration, rel=0.01)
    running = [s for s in samples if s["state"] is State.RUNNING]
    assert all(s["time_scale"] == 1.0 for s in running)
    assert abs(final - FEASIBLE["length_m"]) < 0.03
    tr = sup.status()["traction"]
    assert tr["mu_hat"] == [pytest.approx(1.2), pytest.approx(1.2)]  # never slid: the prior
    assert tr["governor"]["enabled"] is enabled


def test_floor_a_probing_costs_little_and_never_slides(make_rig, wait_until, record_property):
    rig = make_rig("floor-a", sections=_sections(True), robot_kwargs=ROBOT)
    sup = rig.sup
    samples, marks, final = _drive(rig, wait_until, FEASIBLE)
    assert sup.fault is None, sup.fault
    duration = sup.plan(FEASIBLE, (0.0, 0.0, 0.0)).duration_s
    t_goal = marks["stopping"] - marks["running"]
    record_property("time_to_goal", {"probing": True, "t_s": t_goal, "planned_s": duration})
    print(f"floor-a feasible, probing: time to goal {t_goal:.3f} s, planned {duration:.3f} s, "
          f"min time scale {min(s['time_scale'] for s in samples):.3f}")
    assert t_goal == pytest.approx(duration, rel=0.01)
    assert abs(final - FEASIBLE["length_m"]) < 0.03
    tr = sup.status()["traction"]
    # no slide, not even a false one
    assert tr["mu_hat"] == [pytest.approx(1.2), pytest.approx(1.2)]


def test_stop_on_ice_brakes_the_governed_reference(make_rig, wait_until, protocol):
    rig = make_rig("floor-c", sections=_sections(True), robot_kwargs=ROBOT, protocol=protocol)
    spec = dict(RUSH, length_m=6.0)
    samples, _, final = _drive(rig, wait_until, spec, stop_after_s=3.0)
    sup = rig.sup
    assert sup.fault is None, sup.fault
    assert sup.state is State.IDLE
    stopping = [s for s in samples if s["state"] is State.STOPPING]
    assert stopping, "never saw STOPPING"
    s0 = stopping[0]
    # It braked from the governed position (the robot's), not from where an
    # ungoverned reference would be after 3 s (3 s into a 1 m/s^2 ramp: ~2.5 m).
    assert abs(s0["ref_x"] - s0["x"]) < 0.2
    ref_rest = stopping[-1]["ref_x"]
    # Within the grip: the stop takes at least v^2 / (2 mu g) of path.
    v0 = max(s0["ref_v"], 0.0)
    assert ref_rest - s0["ref_x"] >= 0.8 * v0 * v0 / (2 * 0.8 * ICE_PEAK_MU * 9.81 * 0.8) - 0.02
    assert ref_rest < spec["length_m"] - 0.5
    # The reference never moved back, and the robot rests at it.
    xs = [s["ref_x"] for s in stopping]
    assert all(b >= a - 1e-6 for a, b in zip(xs, xs[1:], strict=False))
    assert abs(final - ref_rest) < 0.05


def test_velocity_mode_is_not_governed_but_mu_hat_is_estimated(make_rig, wait_until):
    rig = make_rig("floor-c", sections=_sections(True, LOOSE), robot_kwargs=ROBOT)
    sup = rig.sup
    wait_until(rig.ready, 5.0)
    t_end = rig.clock() + 3.0
    while rig.clock() < t_end:
        sup.set_velocity(0.6, 0.0, 0.5)
        rig.run_for(0.1)
    st = sup.status()
    tr = st["traction"]
    assert st["mode"] == "velocity" and tr["governor"]["active"] is False
    assert sup.loop.telemetry.time_scale == 1.0
    assert all(m < 3 * ICE_PEAK_MU for m in tr["mu_hat"]), tr
    assert max(tr["confidence"]) > 0.2
    sup.stop()
    assert rig.wait_state(State.IDLE, 15.0) is State.IDLE
    assert math.isfinite(sup.loop.telemetry.mu_hat_l)
