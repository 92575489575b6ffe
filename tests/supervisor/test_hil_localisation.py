"""Localisation integrity, in lockstep against the virtual robot: the pose
follows the robot through a slide (the slide widens the covariance, so the
fixes after it are fused), a robot that is somewhere else than the estimate
says is found again (the first fix, or fixes that agree with each other),
a localiser that jumps about is not believed, and no stop ends "at rest"
while the truth moves or while localisation is lost. Every figure is
simulated time."""

from __future__ import annotations

import math
import random

import pytest

from hil.lockstep import lockstep_rig
from slipd.demo import _ROBOT as DEMO_ROBOT
from slipd.demo import ICE_RUSH_FLOOR, ICE_RUSH_LINE, experiments
from slipd.safety import FaultCode, State
from slipd.supervisor import CommandError

REST_MPS = 0.03


def _est_error(ls) -> float:
    tr, e = ls.robot.truth(), ls.sup.estimator
    return math.hypot(tr["x_m"] - e.x_m, tr["y_m"] - e.y_m)


def _ice_rush_governor_off() -> tuple[dict, dict]:
    rush = next(e for e in experiments() if e.name == "ice-rush")
    return rush.spec, next(sec for label, sec in rush.runs if label == "governor off")


@pytest.mark.parametrize("protocol", ["odrive", "cia402"])
@pytest.mark.parametrize("seed", range(1, 9))
def test_demo_ice_rush_governor_off_ends_at_true_rest_on_the_estimate(seed, protocol):
    """The demo's governor-off ice rush (its plan and configuration): the
    daemon's stop never says "at rest" while the truth moves faster than
    3 cm/s, and once the robot has come to rest the estimate is within 5 cm
    of it. (The pose used to be 0.8 m behind the sliding robot, and the stop
    declared rest with the truth at 0.24 m/s.) Each run ends as soon as the
    truth is at rest."""
    spec, sections = _ice_rush_governor_off()
    with lockstep_rig(ICE_RUSH_FLOOR, seed=seed, sections=sections, protocol=protocol,
                      robot_kwargs=DEMO_ROBOT) as ls:
        sup = ls.sup
        ls.wait_ready(5.0)
        sup.start(dict(spec))
        t0 = ls.t_s
        while not (sup.state in (State.IDLE, State.FAULT) and ls.t_s - t0 > 0.5):
            assert ls.t_s - t0 < 20.0, sup.state
            ls.step(2)
        # None: a category 0 stop still measured while the robot rolls on
        outcome = sup.status()["stop"]["outcome"] or ""
        if outcome.startswith("at rest"):
            assert abs(ls.robot.truth()["v_mps"]) <= REST_MPS, outcome
        # On a CiA 402 node a category 0 stop is its quick stop: on ice it
        # stops the wheels, not the robot, which then slides for seconds.
        ls.run_until(lambda: abs(ls.robot.truth()["v_mps"]) < REST_MPS, 15.0, "true rest",
                     every_s=0.01)
        assert _est_error(ls) <= 0.05, (outcome, ls.robot.truth())


def test_the_pose_follows_a_slide_with_loosened_limits():
    """The issue's run: floor-c, 3 m at 1 m/s^2 ungoverned, the tracking
    limits loosened so that nothing faults. At 5.0 s and 5.5 s (braking on
    ice, the truth at 0.86 and 0.65 m/s) the estimate is within 5 cm of
    the truth (it was 0.82 and 0.91 m behind), the fixes after the slide
    were fused, and the stop does not end "at rest" while the truth
    moves."""
    sections = {"governor": {"enabled": False},
                "limits": {"tracking_error_max_m": 5.0, "heading_error_max_rad": 1.5}}
    with lockstep_rig(ICE_RUSH_FLOOR, seed=1, sections=sections,
                      robot_kwargs={"encoder_period_s": 0.002}) as ls:
        ls.wait_ready(5.0)
        ls.sup.start(dict(ICE_RUSH_LINE))
        t0 = ls.t_s
        errs = {}
        while ls.t_s - t0 < 12.0:
            ls.step(10)
            t = round(ls.t_s - t0, 3)
            if t in (5.0, 5.5):
                errs[t] = (_est_error(ls), ls.robot.truth()["v_mps"])
            if ls.sup.state in (State.IDLE, State.FAULT) and t > 0.5:
                break
        assert set(errs) == {5.0, 5.5}, errs
        for t, (err, v) in errs.items():
            assert v > 0.3 and err < 0.05, (t, err, v)
        stop = ls.sup.status()["stop"]
        if stop["outcome"] == "at rest":
            assert abs(ls.robot.truth()["v_mps"]) <= REST_MPS


@pytest.mark.parametrize("protocol", ["odrive", "cia402"])
def test_restart_50_m_from_the_origin_takes_the_first_fix(protocol):
    """A daemon started with the robot standing at (30, 40) m, 50 m from the
    origin its pose starts at: 1 s after the first fix the pose is within
    5 cm of the truth, and a 1 m line is driven in the robot's frame."""
    with lockstep_rig("floor-a", seed=2, protocol=protocol) as ls:
        ls.robot.reset(30.0, 40.0, 0.0)
        est = ls.sup.estimator
        ls.run_until(lambda: est.fixes_used > 0, 2.0, "the first fix")
        ls.run_for(1.0)
        assert _est_error(ls) < 0.05, (est.x_m, est.y_m)
        loc = ls.sup.status()["estimation"]["localisation"]
        assert loc["state"] == "consistent" and loc["relocalisations"] == 1
        assert loc["recent"][-1]["kind"] == "first fix"
        ls.wait_ready(2.0)
        ls.sup.start({"type": "line", "length_m": 1.0, "v_max_mps": 0.5})
        ls.wait_state(State.IDLE, 10.0)
        tr = ls.robot.truth()
        assert math.hypot(tr["x_m"] - 31.0, tr["y_m"] - 40.0) < 0.05, tr


def test_a_robot_carried_off_is_found_again_by_fixes_that_agree():
    """The robot carried 50 m while the daemon idles: its fixes are all
    gated at first, then five in a row agreeing with each other move the
    pose to them (warned, counted, in status); within 1 s of the first such
    fix the pose is within 5 cm of the truth."""
    with lockstep_rig("floor-a", seed=3) as ls:
        est = ls.sup.estimator
        ls.run_until(lambda: est.fixes_used > 5, 2.0, "fixes")
        ls.robot.reset(30.0, -40.0, 0.0)
        gated0 = est.fixes_gated
        ls.run_until(lambda: est.fixes_gated > gated0, 1.0, "a gated fix")
        ls.run_for(1.0)
        assert _est_error(ls) < 0.05, (est.x_m, est.y_m)
        ls.run_for(0.1)  # the housekeeping's warning
        st = ls.sup.status()
        loc = st["estimation"]["localisation"]
        assert loc["relocalisations"] == 1 and loc["recent"][-1]["kind"] == "consistent fixes"
        assert loc["recent"][-1]["jump_m"] == pytest.approx(50.0, abs=0.05)
        assert any("re-localised (consistent fixes)" in w["message"] for w in st["warnings"])
        assert ls.sup.loop.telemetry.relocalisations == 1


def test_ten_wild_inconsistent_fixes_in_a_row_are_all_rejected():
    """A localiser gone wrong: ten fixes in a row, each metres off and none
    agreeing with another. All ten are gated, the pose does not move, the
    status says localisation is lost; the next good fix is fused again."""
    rng = random.Random(5)
    with lockstep_rig("floor-a", seed=4, fixes=False) as ls:
        sup, est = ls.sup, ls.sup.estimator
        ls.run_for(0.05)
        sup.position_fix(0.0, 0.0)
        ls.run_for(0.1)
        assert est.fixes_used == 1  # the first fix, near the start pose: fused
        pose = (est.x_m, est.y_m)
        gated0, relocs0 = est.fixes_gated, est.relocalisations
        for _ in range(10):
            ang = rng.uniform(0, 2 * math.pi)
            r = rng.uniform(1.0, 40.0)
            sup.position_fix(r * math.cos(ang), r * math.sin(ang))
            ls.run_for(0.05)
        assert est.fixes_gated - gated0 == 10
        assert est.relocalisations == relocs0
        assert math.hypot(est.x_m - pose[0], est.y_m - pose[1]) < 0.01  # odometry drift only
        loc = sup.status()["estimation"]["localisation"]
        assert loc["state"] == "lost" and loc["message"] == \
            "localisation lost (10 fixes gated in a row)"
        fid = sup.position_fix(0.001, 0.0)
        ls.run_for(0.01)
        assert est.fix_outcome(fid)[0] == "used" and est.gated_in_row == 0
        assert sup.status()["estimation"]["localisation"]["state"] == "consistent"


def test_fix_pose_set_and_relocalise_say_what_they_did():
    """``fix`` answers with its outcome (gated: how many sigma off and what
    to do), ``pose_set`` is refused unless IDLE, ``relocalise`` takes the
    next fix whatever the gate says."""
    with lockstep_rig("floor-a", seed=5, fixes=False) as ls:
        sup, est = ls.sup, ls.sup.estimator
        ls.start_background(speed=50.0)
        try:
            first = sup.fix(0.002, 0.0)
            assert first["outcome"] == "used"  # near the start pose: fused
            far = sup.fix(5.0, 5.0)
            assert far["outcome"] == "gated" and far["distance_sigma"] > 6.0
            assert "slipctl pose set" in far["reason"]
            assert abs(est.x_m) < 0.01
            sup.relocalise()
            took = sup.fix(5.0, 5.0)
            assert took["outcome"] == "relocalised"
            # (the background clock runs on: the robot rocks in place meanwhile)
            assert took["pose"]["x_m"] == pytest.approx(5.0, abs=1e-3)
            out = sup.pose_set(1.0, 2.0, 0.5)
            assert out["pose"]["x_m"] == 1.0 and out["pose"]["theta_rad"] == 0.5
            with pytest.raises(CommandError, match="pose x_m=nan must be a finite number"):
                sup.pose_set(math.nan, 0.0)
            assert est.x_m == 1.0  # a bad pose changed nothing
        finally:
            ls.stop_background()
        ls.wait_ready(2.0)
        sup.start({"type": "line", "length_m": 2.0, "v_max_mps": 0.5})
        ls.wait_state(State.RUNNING, 2.0)
        with pytest.raises(CommandError, match="cannot set the pose while running"):
            sup.pose_set(0.0, 0.0)


def test_a_jump_beyond_the_tracking_limit_while_running_faults():
    """Fixes that agree with each other 1 m to the side of the estimate while
    a line is driven: the re-localisation moves the pose 1 m, beyond
    limits.tracking_error_max_m (0.5 m): a category 1 fault saying so."""
    with lockstep_rig("floor-a", seed=6) as ls:
        sup = ls.sup
        ls.wait_ready(2.0)
        sup.start({"type": "line", "length_m": 5.0, "v_max_mps": 0.5})
        ls.run_until(lambda: ls.robot.truth()["v_mps"] > 0.4, 5.0, "cruise")
        ls.robot.on_position_fix = lambda t, x, y: sup.position_fix(x, y + 1.0, t)
        ls.run_until(lambda: sup.fault is not None, 1.0, "a fault")
        f = sup.fault
        assert f.code is FaultCode.TRACKING_ERROR and "re-localised" in f.reason, f
        assert sup.state is State.FAULT_STOP


def test_a_stop_does_not_end_at_rest_while_localisation_is_lost():
    """Every fix gated (a localiser gone wrong) at the end of a line: the
    wheels stand but the stop does not end "at rest"; it ends in fault 32
    saying localisation is lost."""
    rng = random.Random(7)
    with lockstep_rig("floor-a", seed=7) as ls:
        sup = ls.sup
        ls.wait_ready(2.0)
        sup.start({"type": "line", "length_m": 0.5, "v_max_mps": 0.5})
        ls.wait_state(State.STOPPING, 10.0)
        ls.robot.on_position_fix = lambda t, x, y: sup.position_fix(
            x + rng.uniform(2, 20), y - rng.uniform(2, 20), t)
        ls.run_until(lambda: sup.state is not State.STOPPING, 10.0, "the stop's end")
        f = sup.fault
        assert f is not None and f.code is FaultCode.POSITION_FIXES_LOST, (sup.state, f)
        assert "localisation lost" in f.reason and "fixes gated in a row" in f.reason
        ls.wait_state(State.FAULT, 10.0)
        assert not (sup.status()["stop"]["outcome"] or "").startswith("at rest")


def test_the_traction_map_is_dropped_after_a_jump_beyond_its_cell():
    """A re-localisation of 3 m (more than the map's 0.25 m cell) drops the
    traction map, with a warning; the map is not written while lost."""
    with lockstep_rig("floor-a", seed=8) as ls:
        sup, est = ls.sup, ls.sup.estimator
        ls.run_until(lambda: est.fixes_used > 3, 2.0, "fixes")
        m = sup.traction_map
        assert m is not None
        m.observe(0.1, 0.0, 0.3, ls.clock())
        assert len(sup.traction_map) == 1
        ls.robot.reset(3.0, 0.0, 0.0)
        ls.run_until(lambda: est.relocalisations == 1, 2.0, "a re-localisation")
        ls.run_for(0.1)
        assert len(sup.traction_map) == 0
        assert any("traction map dropped (1 cells)" in w["message"]
                   for w in sup.status()["warnings"])
