"""RtLoop against the Python ControlLoop (the reference) on one virtual
robot: the same frames, IMU bytes, fixes and commands give the same torques
(bit for bit: compared with ==), states and fault codes in every period
(tests/core/rt_shadow.py). Where the two differ by design (a category 1
stop of an ungoverned plan: RtLoop's path brake runs on the plan's grid,
PathBrake on the analytic path) the bound is tested."""

from __future__ import annotations

import numpy as np
import pytest

import slipd_core as _core
from hil.lockstep import lockstep_rig
from slipd.rt_loop import NOT_IN_RING, recorder_columns
from slipd.safety import FaultCode, State
from slipd.supervisor import RECORDED_FIELDS

from .rt_shadow import Shadow, record_governor_args

LINE = {"type": "line", "length_m": 1.0, "v_max_mps": 0.6, "a_max_mps2": 1.0,
        "d_max_mps2": 1.0}
UNGOVERNED = {"governor": {"enabled": False}}
EV = _core.RT_EVENTS


def _assert_same(sh: Shadow, *, at_least: int = 500) -> None:
    diff = sh.first_difference()
    assert diff is None, f"first difference at period {sh.periods.index(diff)}: {diff}"
    driven = [p for p in sh.periods if p.py_sent is not None and p.py_sent != (0.0, 0.0)]
    assert len(driven) >= at_least


def _assert_ring_is_the_record(ls, sh: Shadow) -> None:
    """Every field the flight recorder keeps is a ring column, equal to
    the ControlLoop's record in every period (NaN as NaN), but those the
    C++ period has no part in (NOT_IN_RING). max_pose_error_m to 1e-15
    relative: CPython's math.hypot and C's hypot differ in the last bit."""
    cols = recorder_columns()
    assert set(RECORDED_FIELDS) == set(cols) | NOT_IN_RING
    rows, _ = sh.rt.rows_since(0, len(sh.periods) + 1)
    rec = ls.sup.recorder.snapshot()
    n = len(rows)
    assert n == len(sh.periods) <= len(rec["t_s"])
    for field, c in cols.items():
        a, b = rec[field][-n:], rows[:, c]
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        if field == "max_pose_error_m":
            same = np.isclose(a, b, rtol=1e-15, atol=0.0)
        assert same.all(), (field, int(np.argmax(~same)))


def _events(sh: Shadow, code: str) -> list[dict]:
    return [e for e in sh.events if e["code"] == EV[code]]


def _idle(ls) -> bool:
    return ls.sup.state is State.IDLE and ls.t_s > 1.0


def test_a_line_plan_gives_the_same_torques_bit_for_bit() -> None:
    with lockstep_rig("floor-a", seed=2, sections=UNGOVERNED) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.sup.start(LINE)
        ls.run_until(lambda: _idle(ls), 15.0, "back to idle")
        ls.step(50)
        _assert_same(sh, at_least=1500)
        _assert_ring_is_the_record(ls, sh)
        assert {p.rt_state for p in sh.periods} >= {0, 1, 2, 3}
        begun, ended = _events(sh, "STOP_BEGUN"), _events(sh, "STOP_ENDED")
        assert _core.RT_STOP_KINDS[begun[-1]["detail"]] == "end of path"
        assert _core.RT_STOP_OUTCOMES[ended[-1]["detail"]] == "at rest"
        ls_stop = ls.sup.loop.last_stop
        assert ls_stop["kind"] == "end of path" and ls_stop["outcome"] == "at rest"
        assert ended[-1]["value"] == ls_stop["duration_s"]
        assert ended[-1]["value2"] == ls_stop["distance_m"]


def test_a_governed_plan_on_ice_gives_the_same_torques(monkeypatch: pytest.MonkeyPatch) -> None:
    record_governor_args(monkeypatch)
    with lockstep_rig("ice-patch", seed=3) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.sup.start(dict(LINE, length_m=3.0, v_max_mps=1.0))
        ls.run_until(lambda: _idle(ls), 20.0, "back to idle")
        _assert_same(sh, at_least=2500)
        _assert_ring_is_the_record(ls, sh)
        rows = sh.rows()
        col = {n: o for n, o, _ in _core.CYCLE_COLUMNS}
        assert (rows[:, col["governed"]] == 1.0).sum() > 2500
        assert rows[:, col["time_scale"]].min() < 0.9  # the ice slowed the reference


def test_a_velocity_command_that_times_out_and_an_operator_stop() -> None:
    with lockstep_rig("floor-a", seed=4) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.sup.set_velocity(0.5, 0.3, timeout_s=1.0)
        ls.run_for(2.5)  # the command timed out at 1 s: braked at the floor's grip, held
        assert ls.sup.state is State.RUNNING
        assert ls.sup.loop.telemetry.command_timed_out
        ls.sup.set_velocity(0.4, -0.2, timeout_s=0.0)
        ls.run_for(1.0)
        ls.sup.stop()
        ls.run_until(lambda: ls.sup.state is State.IDLE, 5.0, "stopped")
        ls.step(20)
        _assert_same(sh, at_least=2000)
        rows = sh.rows()
        x = {n: _core.CYCLE_WIDTH + i for i, n in enumerate(_core.RT_EXTRA_COLUMNS)}
        assert rows[:, x["command_timed_out"]].any()
        begun = _events(sh, "STOP_BEGUN")[-1]
        assert _core.RT_STOP_KINDS[begun["detail"]] == "operator"
        assert _core.RT_STOP_REFERENCES[begun["reference"]] == "velocity generator"
        assert begun["value"] == ls.sup.loop.last_stop["decel_mps2"]


def test_an_operator_stop_of_a_plan_follows_its_stop_grid() -> None:
    with lockstep_rig("floor-a", seed=5, sections=UNGOVERNED) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.sup.start(dict(LINE, length_m=3.0))
        ls.run_for(1.5)
        ls.sup.stop()
        ls.run_until(lambda: ls.sup.state is State.IDLE, 5.0, "stopped")
        _assert_same(sh, at_least=1400)
        begun = _events(sh, "STOP_BEGUN")[-1]
        assert _core.RT_STOP_REFERENCES[begun["reference"]] == "stop plan"
        assert ls.sup.loop.last_stop["reference"] == "stop plan"


def _push_off_the_path(ls) -> None:
    # a burst of fixes 0.3 m to the side (no fix gate): the pose error
    # passes limits.tracking_error_max_m, a category 1 fault
    for _ in range(40):
        ls.sup.position_fix(ls.sup.estimator.x_m, 0.3, ls.clock(), 0.001)
        ls.run_for(0.005)
        if ls.sup.state is not State.RUNNING:
            break


PUSHABLE = {"limits": {"tracking_error_max_m": 0.05}, "estimation": {"fix_gate_sigma": 0.0}}


@pytest.mark.parametrize("mode", ["governed", "velocity"])
def test_a_category_1_fault_stop_gives_the_same_torques(monkeypatch: pytest.MonkeyPatch,
                                                        mode: str) -> None:
    record_governor_args(monkeypatch)
    with lockstep_rig("floor-a", seed=6, sections=PUSHABLE) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        if mode == "governed":
            ls.sup.start(dict(LINE, length_m=10.0))
        else:
            ls.sup.set_velocity(0.6, 0.0, timeout_s=0.0)
        ls.run_for(1.5)
        _push_off_the_path(ls)
        ls.run_until(lambda: ls.sup.state is State.FAULT, 6.0, "the stop's end")
        ls.step(20)
        _assert_same(sh, at_least=1000)
        _assert_ring_is_the_record(ls, sh)
        assert ls.sup.fault.code is FaultCode.TRACKING_ERROR
        assert sh.rt.snapshot()["fault_code"] == int(FaultCode.TRACKING_ERROR)
        fstop = [p for p in sh.periods if p.rt_state == 6]
        assert len(fstop) > 20 and any(p.rt_sent != (0.0, 0.0) for p in fstop)
        begun = _events(sh, "STOP_BEGUN")
        assert _core.RT_STOP_KINDS[begun[0]["detail"]] == "fault"
        assert _core.RT_STOP_REFERENCES[begun[0]["reference"]] == (
            "governor" if mode == "governed" else "velocity generator")
        assert ls.sup.loop.last_stop["reference"] == _core.RT_STOP_REFERENCES[
            begun[0]["reference"]]


@pytest.mark.parametrize("how", ["silent drive", "drive error"])
def test_a_category_0_fault_stops_in_the_same_cycle(how: str) -> None:
    with lockstep_rig("floor-a", seed=7, sections=UNGOVERNED) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.sup.start(dict(LINE, length_m=3.0))
        ls.run_for(1.5)
        if how == "silent drive":
            ls.robot.silence_drive(0)
        else:
            ls.robot.force_drive_error(0, "DRV_FAULT")
        ls.run_until(lambda: ls.sup.state is State.FAULT, 1.0, "the fault")
        ls.run_for(3.0)  # the robot coasts
        _assert_same(sh, at_least=1400)
        _assert_ring_is_the_record(ls, sh)
        code = FaultCode.DRIVE_ENCODER_STALE if how == "silent drive" else FaultCode.DRIVE_ERROR
        assert ls.sup.fault.code is code
        k = next(i for i, p in enumerate(sh.periods) if p.rt_state == 4)
        assert sh.periods[k].rt_sent == (0.0, 0.0) and sh.periods[k - 1].rt_state == 2
        assert all(p.rt_sent is None for p in sh.periods[k + 1:])
        faults = _events(sh, "FAULT")
        assert [(f["fault"], f["category"], f["wheel"]) for f in faults] == [(int(code), 0, 0)]
        coast = _events(sh, "STOP_BEGUN")[-1]
        assert _core.RT_STOP_KINDS[coast["detail"]] == "coast" and coast["category"] == 0
        ls_stop = ls.sup.loop.last_stop
        assert coast["t_s"] == ls_stop["started_s"] and coast["x_m"] == ls_stop["x0_m"]
        ended = _events(sh, "STOP_ENDED")
        if ls_stop["outcome"] is None:  # still rolling in both loops' at-rest test
            assert ended == []
        else:
            assert _core.RT_STOP_OUTCOMES[ended[-1]["detail"]] == ls_stop["outcome"]
            assert ended[-1]["value"] == pytest.approx(ls_stop["duration_s"], abs=1e-9)
            assert ended[-1]["value2"] == pytest.approx(ls_stop["distance_m"], abs=1e-12)


def test_an_ungoverned_fault_stop_brakes_on_the_grid_within_the_path_brakes_bound() -> None:
    """By design RtLoop's path brake interpolates the plan's grid by arc
    length where PathBrake evaluates the analytic path: on a line the two
    references differ by rounding only. Bit-identical up to the stop; over
    the ~890 braking periods the torques differ by at most 1e-9 N m
    (measured: 1.6e-14 N m of up to 9.5 N m), and the stop ends alike."""
    with lockstep_rig("floor-a", seed=8, sections=dict(UNGOVERNED, **PUSHABLE)) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.sup.start(dict(LINE, length_m=10.0))
        ls.run_for(1.5)
        _push_off_the_path(ls)
        ls.run_until(lambda: ls.sup.state is State.FAULT, 6.0, "the stop's end")
        k = next(i for i, p in enumerate(sh.periods) if p.py_state == 6)
        before = Shadow.__new__(Shadow)
        before.periods = sh.periods[:k]
        assert before.first_difference() is None  # bit-identical up to the stop
        tau = np.array([(p.py_sent or (0, 0)) + (p.rt_sent or (0, 0)) for p in sh.periods[k:]
                        if p.py_state == 6 and p.rt_state == 6])
        assert len(tau) > 20
        err = np.abs(tau[:, :2] - tau[:, 2:]).max()
        assert err < 1e-9, err
        assert [(p.py_state, p.py_fault) for p in sh.periods] == \
            [(p.rt_state, p.rt_fault) for p in sh.periods]
        begun = _events(sh, "STOP_BEGUN")[0]
        assert _core.RT_STOP_REFERENCES[begun["reference"]] == "path brake"
        ls_stop = ls.sup.loop.last_stop
        assert ls_stop["reference"] == "path brake" and ls_stop["outcome"] == "at rest"
        end = _events(sh, "STOP_ENDED")[-1]
        assert _core.RT_STOP_OUTCOMES[end["detail"]] == "at rest"
        assert end["value"] == pytest.approx(ls_stop["duration_s"], abs=1e-9)
        assert end["value2"] == pytest.approx(ls_stop["distance_m"], abs=1e-6)


def _ring_of_a_run() -> bytes:
    with lockstep_rig("floor-a", seed=2, sections=UNGOVERNED) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.sup.start(LINE)
        ls.run_until(lambda: _idle(ls), 15.0, "back to idle")
        rows = sh.rows()
        assert rows.shape[0] == len(sh.periods)
        return rows.tobytes()


def test_two_rtloop_lockstep_runs_on_the_virtual_robot_are_bit_identical() -> None:
    assert _ring_of_a_run() == _ring_of_a_run()


# (name, rig sections, what happens after 1.5 s of a 10 m line, fault expected)
FAULT_CASES = [
    ("imu lost, category 1", {}, lambda ls: ls.robot.unplug_imu(), FaultCode.IMU_STALE),
    ("imu lost, category 0", {"stop": {"imu": 0}}, lambda ls: ls.robot.unplug_imu(),
     FaultCode.IMU_STALE),
    ("overrun streak", {}, lambda ls: ls.step(25, late=True), FaultCode.OVERRUN_STREAK),
    ("stall", {}, lambda ls: ls.step(1, late=0.08), FaultCode.LOOP_STALL),
    ("stop bounded by max_duration_s", {"stop": {"decel_max_mps2": 0.2, "max_duration_s": 1.0}},
     lambda ls: ls.robot.unplug_imu(), FaultCode.IMU_STALE),
    ("fixes lost", {"estimation": {"fix_timeout_s": 0.2}},
     lambda ls: setattr(ls.robot, "on_position_fix", None), FaultCode.POSITION_FIXES_LOST),
    ("drive error in a controlled stop", {},
     lambda ls: (ls.robot.unplug_imu(), ls.run_for(0.3),
                 ls.robot.force_drive_error(1, "DRV_FAULT")), FaultCode.IMU_STALE),
]


@pytest.mark.parametrize(("name", "sections", "act", "code"), FAULT_CASES,
                         ids=[c[0] for c in FAULT_CASES])
def test_more_faults_give_the_same_torques(monkeypatch: pytest.MonkeyPatch, name: str,
                                           sections: dict, act, code: FaultCode) -> None:
    record_governor_args(monkeypatch)
    with lockstep_rig("floor-a", seed=9, sections=sections) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.sup.start(dict(LINE, length_m=10.0))
        ls.run_for(1.5)
        act(ls)
        ls.run_until(lambda: ls.sup.state is State.FAULT, 6.0, "the fault's end")
        ls.step(20)
        _assert_same(sh, at_least=1000)
        assert ls.sup.fault.code is code
        assert sh.rt.snapshot()["fault_code"] == int(code)
        ls_stop = ls.sup.loop.last_stop
        begun = _events(sh, "STOP_BEGUN")[-1]
        ended = [_core.RT_STOP_OUTCOMES[e["detail"]] for e in _events(sh, "STOP_ENDED")]
        if ls_stop["category"] == 0:  # coasting: where the stop began, as last_stop says
            assert _core.RT_STOP_KINDS[begun["detail"]] == "coast"
            assert (begun["value"], begun["x_m"], begun["y_m"]) == (
                ls_stop["started_s"], ls_stop["x0_m"], ls_stop["y0_m"])
        if "escalated_from" in ls_stop:
            assert ended[-1] == "escalated"
            assert ls_stop["escalated_from"]["outcome"].startswith("escalated")


def test_a_drive_that_refuses_closed_loop_faults_the_arming(
        monkeypatch: pytest.MonkeyPatch) -> None:
    record_governor_args(monkeypatch)
    with lockstep_rig("floor-a", seed=10, sections={"drives": {"arm_timeout_s": 0.5}}) as ls:
        sh = Shadow(ls)
        ls.robot.drives[1]._calibrated = False  # the firmware stays IDLE: NOT_CALIBRATED
        ls.wait_ready()
        ls.sup.start(LINE)
        ls.run_until(lambda: ls.sup.state is State.FAULT, 2.0, "the fault")
        ls.step(10)
        _assert_same(sh, at_least=0)
        assert ls.sup.fault.code is FaultCode.DRIVE_REFUSED_CLOSED_LOOP
        arming = [p for p in sh.periods if p.rt_state == 1]
        assert len(arming) > 400 and all(p.rt_sent == (0.0, 0.0) for p in arming)
        fault = _events(sh, "FAULT")[-1]
        assert fault["fault"] == int(FaultCode.DRIVE_REFUSED_CLOSED_LOOP) and fault["wheel"] == 1


def test_an_operator_stop_with_stop_operator_0_coasts() -> None:
    with lockstep_rig("floor-a", seed=11, sections={"stop": {"operator": 0}}) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.sup.set_velocity(0.5, 0.0, timeout_s=0.0)
        ls.run_for(1.5)
        ls.sup.stop()
        ls.step(200)
        _assert_same(sh)
        assert ls.sup.state is State.IDLE
        kinds = [_core.RT_STOP_KINDS[e["detail"]] for e in _events(sh, "STOP_BEGUN")]
        assert kinds == ["operator", "coast"]
        ended = _events(sh, "STOP_ENDED")[0]
        assert _core.RT_STOP_OUTCOMES[ended["detail"]] == "stop.operator = 0: drives idled at once"


def test_a_lower_torque_limit_from_set_gains_is_taken_at_the_same_period() -> None:
    """set_gains' tau_max while driving: ControlLoop sets its limiter from
    the command's thread, RtLoop takes the tau_max command at the next
    period boundary; in lockstep both act in the same period."""
    with lockstep_rig("floor-a", seed=5) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.sup.set_velocity(0.6, 0.0, timeout_s=0.0)
        ls.run_for(0.3)
        n0 = len(sh.periods)
        ls.sup.set_gains({"tau_max": 0.4})  # below what the acceleration asks for
        ls.run_for(0.5)
        ls.sup.stop()
        ls.run_until(lambda: ls.sup.state is State.IDLE, 5.0, "stopped")
        _assert_same(sh)
        assert sh.rt.snapshot()["tau_max_nm"] == 0.4 == ls.sup.loop.limiter.tau_max_nm
        rows = sh.rows()
        x = {n: _core.CYCLE_WIDTH + i for i, n in enumerate(_core.RT_EXTRA_COLUMNS)}
        tau = dict((n, o) for n, o, _ in _core.CYCLE_COLUMNS)["tau"]
        k = int(np.argmax(rows[:, x["tau_max_nm"]] == 0.4))
        assert k == n0  # the first period after the command
        assert rows[k - 1, x["tau_max_nm"]] == 20.0
        # down to it at the torque-rate limit, then held to it
        assert np.abs(rows[k + 15:, tau:tau + 2]).max() <= 0.4
        assert np.abs(rows[k, tau:tau + 2]).max() < np.abs(rows[k - 1, tau:tau + 2]).max()
        assert np.abs(rows[k - 100:k, tau:tau + 2]).max() > 0.4  # it did bite


def test_a_robot_pushed_while_idle_moves_in_both_and_stands_again() -> None:
    """The moving verdict outside driving (what reset and start wait for):
    a standing robot shoved at 0.3 m/s leaves its place (_LEAVE_PLACE_M)
    and moves until the at-rest test says it stands; RtLoop's snapshot
    says the same as ControlLoop.moving_s() in every period."""
    with lockstep_rig("floor-a", seed=6) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.run_for(1.0)
        assert ls.sup.loop.moving_s() is None
        robot = ls.robot
        with robot._lock:  # a shove: the plant's speed, the drives idle
            robot._plant.reset(list(robot._plant.state.pose), 0.3)
        ls.run_until(lambda: ls.sup.loop.moving_s() is not None, 1.0, "moving")
        ls.run_until(lambda: ls.sup.loop.moving_s() is None, 10.0, "standing again")
        ls.step(20)
        _assert_same(sh, at_least=0)
        moving = [p for p in sh.periods if p.rt_moving_s is not None]
        assert len(moving) > 50 and sh.rt.snapshot()["moving_since_s"] is None
        snap = sh.rt.snapshot()  # standing: how far it rocked from its place since
        assert snap["place_offset_m"] == ls.sup.loop._place_offset_m
        assert snap["place_turn_rad"] == ls.sup.loop._place_turn_rad


def test_an_estop_while_driving() -> None:
    """Both latch ESTOP in the same period and coast the same way. By
    design RtLoop writes zero torque once in that period (the supervisor's
    drives' Estop frames may be lost; ControlLoop leaves the torque to
    them): the only difference."""
    with lockstep_rig("floor-a", seed=8) as ls:
        sh = Shadow(ls)
        ls.wait_ready()
        ls.sup.set_velocity(0.5, 0.2, timeout_s=0.0)
        ls.run_for(1.5)
        ls.sup.estop()
        ls.run_for(3.0)
        assert ls.sup.state is State.ESTOP
        k = next(i for i, p in enumerate(sh.periods) if p.rt_state == 5)
        assert sh.periods[k].py_state == 5 and sh.periods[k - 1].rt_state == 2
        assert sh.periods[k].rt_sent == (0.0, 0.0) and sh.periods[k].py_sent is None
        sh.periods[k].rt_sent = None  # the zero torque by design
        _assert_same(sh, at_least=1000)
        assert all(p.rt_sent is None and p.py_sent is None for p in sh.periods[k + 1:])
        coast = _events(sh, "STOP_BEGUN")[-1]
        assert _core.RT_STOP_KINDS[coast["detail"]] == "coast"
        assert coast["t_s"] == ls.sup.loop.last_stop["started_s"]
