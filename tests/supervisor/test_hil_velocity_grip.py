"""Velocity commands and the floor (lockstep): with the governor on, the
velocity generator accelerates no faster than the floor carries; a command
that timed out brakes to rest at the floor's grip (not latched: the robot
stays armed, no fault). What `slipd ros2-bridge`'s cmd_vel relies on."""

from __future__ import annotations

import pytest

from slipd.safety import State

ICE = {"limits": {"tracking_error_max_m": 5.0, "heading_error_max_rad": 1.5},
       "state": {"restore_weights": False}}
ROBOT = {"encoder_period_s": 0.002}


def _sections(governor: bool) -> dict:
    return {**ICE, "governor": {"enabled": governor}}


def _ramp(rig, seconds: float, v: float = 1.0):
    """Command v [m/s] every 0.1 s for ``seconds``: (t, v_ref, v_truth, max |slip|)."""
    sup, tel = rig.sup, rig.sup.loop.telemetry
    out = []
    t_end = rig.clock() + seconds
    while rig.clock() < t_end:
        sup.set_velocity(v, 0.0, 0.5)
        for _ in range(10):
            rig.run_for(0.01)
            tr = rig.robot.truth()
            out.append((rig.clock(), tel.ref_v_mps, tr["v_mps"],
                        max(abs(s) for s in tr["slip"])))
    return out


def test_a_step_to_1_mps_on_ice_accelerates_at_what_the_floor_carries(make_rig, wait_until):
    """floor-c (ice, peak mu 0.05): 0 -> 1 m/s. Ungoverned the reference
    ramps at a_max (1 m/s^2: at 1 m/s within 1.1 s); governed, once a slide
    has measured the floor, at brake_margin * mu_hat * g * driven_load_share
    (measured: 0.21 m/s^2 over 1.5-3 s, floor figure 0.33), and the wheels
    slip less (peak |slip| over 1.5-3 s: 0.53 against 0.73)."""
    figures = {}
    for governor in (False, True):
        rig = make_rig("floor-c", sections=_sections(governor), robot_kwargs=ROBOT)
        wait_until(rig.ready, 5.0)
        rows = _ramp(rig, 3.0)
        t0 = rows[0][0]
        late = [r for r in rows if r[0] > t0 + 1.5]
        figures[governor] = {
            "a_ref": (late[-1][1] - late[0][1]) / (late[-1][0] - late[0][0]),
            "t_at_1": next(r[0] for r in rows if r[1] >= 1.0) - t0,
            "slip_late": max(r[3] for r in late),
            "a_floor": rig.sup.loop.floor_decel_mps2(),
        }
        assert rig.sup.state is State.RUNNING
        rig.sup.stop()
    free, governed = figures[False], figures[True]
    assert free["t_at_1"] < 1.2, figures
    assert governed["a_floor"] < 0.6, figures
    assert 0.0 < governed["a_ref"] <= governed["a_floor"] + 0.02, figures
    assert governed["t_at_1"] > 2.0, figures
    assert governed["slip_late"] < 0.85 * free["slip_late"], figures


def test_a_silent_command_brakes_at_the_floors_grip_unlatched(make_rig, wait_until):
    """floor-c, governor off: a command left to time out brakes the reference
    at the floor's grip (below limits.d_max_mps2 = 1 on ice), ends at rest,
    and leaves the loop RUNNING in velocity mode with no fault."""
    rig = make_rig("floor-c", sections=_sections(False), robot_kwargs=ROBOT)
    sup, tel = rig.sup, rig.sup.loop.telemetry
    wait_until(rig.ready, 5.0)
    _ramp(rig, 2.0, v=0.5)
    v_ref = []
    while not (tel.command_timed_out and tel.ref_v_mps == 0.0):
        rig.run_for(0.01)
        v_ref.append((rig.clock(), tel.ref_v_mps, tel.command_timed_out))
        assert rig.clock() < 1e9
    braking = [r for r in v_ref if r[2] and 0.05 < r[1] < 0.45]
    decel = (braking[0][1] - braking[-1][1]) / (braking[-1][0] - braking[0][0])
    a_floor = sup.loop.floor_decel_mps2()
    assert decel == pytest.approx(a_floor, rel=0.2) and decel < 0.9, (decel, a_floor)
    wait_until(lambda: abs(rig.robot.truth()["v_mps"]) < 0.01, 5.0, what="at rest")
    assert sup.state is State.RUNNING and sup.fault is None
    assert sup.status()["velocity_command_timed_out"] is True
    sup.set_velocity(0.2, 0.0, 0.5)  # not latched: a new command moves it again
    rig.run_for(0.4)
    assert rig.robot.truth()["v_mps"] > 0.1


def test_a_velocity_run_after_an_estop_starts_where_the_robot_rolled_to(make_rig, wait_until):
    """Estop at 0.4 m/s (category 0: the robot coasts on), reset once it
    stands, command again: the generator starts at the robot's pose, not at
    the reference the estop left behind (it dragged the robot back at
    -1.8 m/s into TRACKING_ERROR)."""
    rig = make_rig("floor-a", sections={"state": {"restore_weights": False}},
                   robot_kwargs=ROBOT)
    wait_until(rig.ready, 5.0)
    sup = rig.sup
    _ramp(rig, 2.0, v=0.4)
    sup.estop()
    ref_x_at_estop = sup.loop.telemetry.ref_x_m
    rig.wait_until(lambda: sup.loop.moving_s() is None, 30.0, "at rest after the estop")
    rolled_m = rig.robot.truth()["x_m"] - ref_x_at_estop
    assert rolled_m > 0.2  # far enough that a stale reference would show
    sup.reset()
    rows = _ramp(rig, 1.5, v=0.3)
    assert sup.state is State.RUNNING and sup.fault is None
    assert max(abs(r[2]) for r in rows[100:]) <= 0.35  # the truth, once armed
    assert abs(sup.loop.telemetry.x_e_m) < 0.05
