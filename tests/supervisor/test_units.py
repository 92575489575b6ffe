"""Unit tests: state machine, torque limiter, estimator, real-time settings."""

from __future__ import annotations

import math

import pytest
from reference.estimator_ref import Estimator
from reference.limiter_ref import TorqueLimiter

from slipd import config
from slipd.config import StopConfig
from slipd.estimation import CoreEstimator
from slipd.loop import apply_realtime
from slipd.safety import (
    BRAKING,
    DRIVING,
    FAULT_GROUPS,
    FaultCode,
    State,
    StopCategory,
    can_transition,
    stop_category,
)

EST = config.EstimationConfig()
# The Python reference and the C++ core the daemon runs: the same behaviour.
ESTIMATORS = pytest.mark.parametrize("Est", [Estimator, CoreEstimator],
                                     ids=["python", "core"])


def test_transitions():
    assert can_transition(State.IDLE, State.ARMING)
    assert can_transition(State.ARMING, State.RUNNING)
    assert can_transition(State.RUNNING, State.STOPPING)
    assert can_transition(State.STOPPING, State.IDLE)
    assert not can_transition(State.IDLE, State.RUNNING)
    assert not can_transition(State.RUNNING, State.IDLE)
    for s in State:
        assert can_transition(s, State.ESTOP)
    assert not can_transition(State.ESTOP, State.FAULT)  # estop is the stronger latch
    assert not can_transition(State.FAULT, State.RUNNING)  # only reset leaves FAULT
    assert can_transition(State.FAULT, State.IDLE)


def test_fault_stop_transitions():
    """A category 1 fault brakes from RUNNING or STOPPING and ends in FAULT
    (or ESTOP); nothing else leaves FAULT_STOP."""
    assert can_transition(State.RUNNING, State.FAULT_STOP)
    assert can_transition(State.STOPPING, State.FAULT_STOP)
    assert not can_transition(State.IDLE, State.FAULT_STOP)
    assert not can_transition(State.ARMING, State.FAULT_STOP)
    assert can_transition(State.FAULT_STOP, State.FAULT)
    assert can_transition(State.FAULT_STOP, State.ESTOP)
    for dst in (State.IDLE, State.RUNNING, State.STOPPING, State.ARMING):
        assert not can_transition(State.FAULT_STOP, dst)
    assert State.FAULT_STOP in DRIVING and State.FAULT_STOP in BRAKING
    # the flight recorder's state codes of the older states are unchanged
    assert list(State)[:6] == [State.IDLE, State.ARMING, State.RUNNING, State.STOPPING,
                               State.FAULT, State.ESTOP]


def test_stop_categories_by_fault_group():
    cats = StopConfig().categories()
    assert stop_category(FaultCode.IMU_STALE, cats) is StopCategory.CONTROLLED
    assert stop_category(FaultCode.TRACKING_ERROR, cats) is StopCategory.CONTROLLED
    assert stop_category(FaultCode.HEADING_ERROR, cats) is StopCategory.CONTROLLED
    assert stop_category(FaultCode.WEIGHT_NORM, cats) is StopCategory.IMMEDIATE
    assert stop_category(FaultCode.OVERRUN_STREAK, cats) is StopCategory.IMMEDIATE
    everything = {g: 1 for g in cats}
    assert stop_category(FaultCode.OVERRUN_STREAK, everything) is StopCategory.CONTROLLED
    # what cannot brake under control is category 0 whatever the config says
    for code in (FaultCode.DRIVE_HEARTBEAT_STALE, FaultCode.DRIVE_ENCODER_STALE,
                 FaultCode.DRIVE_ERROR, FaultCode.DRIVE_REFUSED_CLOSED_LOOP,
                 FaultCode.DRIVE_LEFT_CLOSED_LOOP, FaultCode.DRIVE_SEND_FAILED,
                 FaultCode.NONFINITE_MEASUREMENT, FaultCode.CONTROLLER_REJECTED_INPUT,
                 FaultCode.LOOP_DIED):
        assert FAULT_GROUPS[code] is None
        assert stop_category(code, everything) is StopCategory.IMMEDIATE
    assert set(FAULT_GROUPS) == set(FaultCode)
    assert {g for g in FAULT_GROUPS.values() if g} == set(cats)


def test_fault_codes_unique_and_grouped():
    codes = [int(c) for c in FaultCode]
    assert len(codes) == len(set(codes))
    groups = {c.name.split("_")[0]: int(c) // 10 for c in FaultCode}
    assert groups["DRIVE"] == 2 and groups["IMU"] == 3 and groups["OVERRUN"] == 5
    assert groups["CIA402"] == 6  # CiA 402 drives' own faults


def test_torque_limiter_clamps_value_and_rate():
    lim = TorqueLimiter(10.0, 1000.0, 0.001)  # 1 N m per cycle
    assert lim.apply(5.0, -5.0) == (1.0, -1.0) and lim.limited
    for _ in range(20):
        out = lim.apply(50.0, -50.0)
    assert out == (10.0, -10.0)
    assert lim.apply(10.0, -10.0) == (10.0, -10.0) and not lim.limited
    lim.reset()
    assert lim.apply(0.5, 0.0) == (0.5, 0.0)
    with pytest.raises(ValueError):
        TorqueLimiter(0.0, 1.0, 0.001)


def _drive(est, seconds, nu, ground_v, w=0.0, fixes=True, dt=0.001, imu=True, t0=0.0):
    """Simulated straight run: wheels at nu, ground at ground_v; a fix every 50 ms."""
    x = y = th = 0.0
    t = t0
    for k in range(int(seconds / dt)):
        t += dt
        th += w * dt
        x += ground_v * math.cos(th) * dt
        y += ground_v * math.sin(th) * dt
        d = est.track_m
        est.update(t, dt, nu - w * d / 2, nu + w * d / 2, th if imu else math.nan,
                   w if imu else math.nan)
        if fixes and k % 50 == 0:
            est.add_fix(x, y, t)
    return x, y, th


@ESTIMATORS
def test_estimator_no_slip_tracks_odometry(Est):
    est = Est(EST, 0.0625, 0.412)
    x, y, th = _drive(est, 2.0, 0.5, 0.5, fixes=False)
    assert abs(est.x_m - x) < 1e-3 and abs(est.y_m - y) < 1e-3
    assert abs(est.slip_l) < 1e-6 and abs(est.slip_r) < 1e-6


@ESTIMATORS
def test_estimator_learns_slip_from_fixes(Est):
    est = Est(EST, 0.0625, 0.412)
    x, y, _ = _drive(est, 4.0, 1.0, 0.8)  # 20 % traction slip
    assert est.slip_mean == pytest.approx(0.2, abs=0.03)
    assert est.slip_l == pytest.approx(0.2, abs=0.03)
    assert est.slip_r == pytest.approx(0.2, abs=0.03)
    assert math.hypot(est.x_m - x, est.y_m - y) < 0.01
    assert est.fixes_used > 70 and est.fixes_dropped == 0
    assert est.v_mps == pytest.approx(0.8, abs=0.03)


@ESTIMATORS
def test_estimator_heading_from_gyro_and_imu_and_degraded(Est):
    est = Est(EST, 0.0625, 0.412)
    _, _, th = _drive(est, 2.0, 0.5, 0.5, w=0.5, fixes=False)
    assert est.theta_rad == pytest.approx(th, abs=1e-3)
    assert est.heading_source == "imu"
    est2 = Est(EST, 0.0625, 0.412)
    est2.reset(0.0, 0.0, 0.0)
    _drive(est2, 1.0, 0.5, 0.5, w=0.5, fixes=False, imu=False)
    assert est2.heading_source == "odometry"
    assert est2.theta_rad == pytest.approx(0.5, abs=1e-3)  # odometry yaw rate integrated


@ESTIMATORS
def test_estimator_lagged_fix_and_bad_fix(Est):
    est = Est(EST, 0.0625, 0.412)
    _drive(est, 1.0, 1.0, 1.0, fixes=False)
    # a fix 100 ms old that says the robot was 5 cm further than estimated then
    est.add_fix(0.9 + 0.05, 0.0, 0.9)
    est.update(1.001, 0.001, 1.0, 1.0, 0.0, 0.0)
    assert est.x_m > 1.001 + 0.01
    with pytest.raises(ValueError):
        est.add_fix(math.nan, 0.0, 1.0)
    with pytest.raises(ValueError):
        est.add_fix(0.0, 0.0, 1.0, sigma_m=0.0)
    est.add_fix(0.0, 0.0, -100.0)  # older than the history: dropped, counted
    est.update(1.002, 0.001, 1.0, 1.0, 0.0, 0.0)
    assert est.fixes_dropped == 1


def test_realtime_denied_is_reported_not_raised():
    assert apply_realtime(0, [], False) == []
    denied = apply_realtime(0, [4095], False)
    assert len(denied) == 1 and "CPU affinity" in denied[0]
