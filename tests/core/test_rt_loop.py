"""slipd_core.RtLoop, the control period in a C++ thread of its own, on its
own (it is not yet the daemon's loop): stepped in lockstep against a small
wheel model it is deterministic to the bit, a failed input check is a
category 0 stop in the cycle that sees it, a silent supervisor brings a
category 1 stop that brakes to rest, and the thread runs and stops. Its
parity with the Python ControlLoop: test_rt_loop_parity.py."""

from __future__ import annotations

import math
import socket
import struct
import time

import numpy as np
import pytest

import slipd_core as _core
from slipd import scenarios
from slipd.config import EstimationConfig
from slipd.estimation import CoreEstimator
from slipd.safety import FaultCode
from slipd.simulation import make_controller
from slipd.traction import TractionEstimatorParams, core_params

DT = 1e-3
ENC = struct.Struct("<ff")
HB = struct.Struct("<IBBBx")
EV = _core.RT_EVENTS
STATE_COL = _core.CYCLE_WIDTH  # the ring row's first extra column
TAU = dict((n, o) for n, o, _ in _core.CYCLE_COLUMNS)["tau"]
IDLE, ARMING, RUNNING, STOPPING, FAULT, ESTOP, FAULT_STOP = range(7)


def _params(**kw: float) -> _core.RtLoopParams:
    p = _core.RtLoopParams()
    p.period_s = DT
    p.supervisor_timeout_s = 0.1
    p.encoder_timeout_s = 0.02
    p.heartbeat_timeout_s = 0.1
    p.d_max_mps2 = 1.0
    for k, v in kw.items():
        setattr(p, k, v)
    return p


class Rig:
    """An RtLoop, its link and two wheels that answer the torque (rim speed
    v: m_eq dv/dt = tau / r - c v), stepped one period at a time."""

    def __init__(self, imu_fd: int = -1, **kw: float) -> None:
        sc = scenarios.build("floor-a")
        r = sc.robot
        self.radius = r.wheel_radius_m
        self.m_eq = 0.5 * r.mass_kg + r.wheel_inertia_kg_m2 / r.wheel_radius_m ** 2
        cp = _core.CycleParams()
        cp.nominal_dt_s = DT
        cp.dt_max_s = 10 * DT
        cp.tau_max_nm = 5.0
        cp.torque_rate_max_nm_per_s = 500.0
        cp.tracking_error_max_m = 0.5
        est = CoreEstimator(EstimationConfig(), r.wheel_radius_m, r.track_m)
        tp = core_params(TractionEstimatorParams(
            wheel_radius_m=r.wheel_radius_m, track_m=r.track_m, mass_kg=r.mass_kg,
            yaw_inertia_kg_m2=r.yaw_inertia_kg_m2, wheel_inertia_kg_m2=r.wheel_inertia_kg_m2))
        self.cycle = _core.Cycle(make_controller("nn", sc), est, tp, cp)
        self.link = _core.OdriveLink(1, 2, (1, 1.0, self.radius), (1, 1.0, self.radius))
        self.rt = _core.RtLoop(self.cycle, self.link, imu_fd=imu_fd, params=_params(**kw),
                               ring_rows=8192)
        self.v = [0.0, 0.0]
        self.t = 10.0
        self.k = 0
        self.encoders = [True, True]
        self.beat = True
        self.cursor = 0

    def step(self) -> None:
        t = self.t
        for w, node in ((0, 1), (1, 2)):
            if self.k % 10 == 0:
                self.link.feed(node << 5 | 0x01, HB.pack(0, 8, 0, 0), False, False, False, t)
            if self.encoders[w]:
                rev_s = self.v[w] / (2 * math.pi * self.radius)
                self.link.feed(node << 5 | 0x09, ENC.pack(0.0, rev_s), False, False, False, t)
        if self.beat:
            self.rt.beat(t)
        self.rt.step_once(t)
        tau = [0.0, 0.0]
        for arb, data in self.rt.sent_frames():
            tau[(arb >> 5) - 1] = ENC.unpack(data)[0]  # motor = wheel torque (gear 1)
        for w in range(2):
            a = (tau[w] / self.radius - 2.0 * self.v[w]) / self.m_eq
            self.v[w] += a * DT
        self.t = round(t + DT, 9)
        self.k += 1

    def run(self, n: int) -> None:
        for _ in range(n):
            self.step()

    def rows(self) -> np.ndarray:
        rows, self.cursor = self.rt.rows_since(self.cursor, 8192)
        return rows


def _drive(rig: Rig) -> None:
    rig.run(5)
    assert rig.rt.command("arm")
    rig.run(80)  # armed: closed loop heard since the request, arm_settle_s passed
    assert rig.rt.command("velocity", 0.3, 0.0)
    rig.run(600)


def test_lockstep_runs_are_bit_identical() -> None:
    runs = []
    for _ in range(2):
        rig = Rig()
        _drive(rig)
        runs.append(rig.rows())
    a, b = runs
    assert a.shape == (685, _core.RT_ROW_WIDTH)
    assert a.tobytes() == b.tobytes()
    assert set(a[:, STATE_COL]) == {IDLE, ARMING, RUNNING}
    assert abs(a[-1, TAU]) > 0.0  # it drives


def test_a_stale_encoder_is_a_category_0_stop_in_that_cycle() -> None:
    rig = Rig()
    _drive(rig)
    before = rig.rows()
    assert before[-1, STATE_COL] == RUNNING and rig.v[0] > 0.1
    rig.encoders[0] = False
    rig.run(40)
    rows = rig.rows()
    k = int(np.argmax(rows[:, STATE_COL] == FAULT))
    assert k > 0 and (rows[:k, STATE_COL] == RUNNING).all()
    # the cycle that sees the age past 20 ms sends zero torque itself
    assert rows[k, TAU] == 0.0 and rows[k, TAU + 1] == 0.0 and rows[k - 1, TAU] != 0.0
    assert 18 <= k <= 22
    events = [e for e in rig.rt.events() if e["code"] == EV["FAULT"]]
    assert len(events) == 1
    assert events[0]["fault"] == int(FaultCode.DRIVE_ENCODER_STALE) and events[0]["wheel"] == 0
    assert events[0]["category"] == 0 and events[0]["value"] > 0.02
    assert rig.rt.snapshot()["state"] == FAULT
    assert rig.rt.snapshot()["fault_code"] == int(FaultCode.DRIVE_ENCODER_STALE)
    # FAULT holds until reset; reset idles, and run needs a new command
    assert rig.rt.command("reset")
    rig.run(1)
    assert rig.rt.snapshot()["state"] == IDLE


def test_a_silent_supervisor_brings_a_category_1_stop_to_rest() -> None:
    rig = Rig()
    _drive(rig)
    rig.rows()
    v0 = rig.v[0]
    assert v0 > 0.25
    rig.beat = False
    rig.run(1500)
    rows = rig.rows()
    states = rows[:, STATE_COL]
    k = int(np.argmax(states == FAULT_STOP))
    assert 99 <= k <= 101  # supervisor_timeout_s = 0.1 s
    end = int(np.argmax(states[k:] == FAULT)) + k
    assert end > k and (states[k:end] == FAULT_STOP).all()
    # braked through the controller at what the floor allows, then settled
    # for stop_settle_s (0.2 s) at rest
    assert 0.2 <= (end - k) * DT <= 1.0
    assert (rows[k:end, TAU] < 0).any()
    assert abs(rig.v[0]) < 0.02 and abs(rig.v[1]) < 0.02
    ev = rig.rt.events()
    assert [e["code"] for e in ev[-3:]] == [EV["FAULT"], EV["STOP_BEGUN"], EV["STOP_ENDED"]]
    assert ev[-3]["category"] == 1 and ev[-3]["fault"] == 0
    assert _core.RT_STOP_KINDS[ev[-2]["detail"]] == "supervisor lost"
    assert _core.RT_STOP_REFERENCES[ev[-2]["reference"]] == "velocity generator"
    assert _core.RT_STOP_OUTCOMES[ev[-1]["detail"]] == "at rest"
    assert ev[-1]["value"] == pytest.approx((end - k) * DT, abs=2 * DT)
    assert 0.0 < ev[-1]["value2"] < 0.2  # distance braked [m]


def test_the_thread_runs_its_own_period_and_faults_without_drives() -> None:
    rig = Rig(supervisor_timeout_s=0.0)
    rt = rig.rt
    rt.start()
    try:
        assert rt.running
        deadline = time.monotonic() + 10.0
        while rt.snapshot()["cycles"] < 50 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rt.snapshot()["cycles"] >= 50
        with pytest.raises(ValueError, match="while the thread runs"):
            rt.step_once(0.0)
        rt.command("arm")  # no drive ever heard: category 0 at once
        while rt.snapshot()["state"] != FAULT and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rt.snapshot()["state"] == FAULT
        faults = [e["fault"] for e in rt.events() if e["code"] == EV["FAULT"]]
        assert faults == [int(FaultCode.DRIVE_ENCODER_STALE)]
    finally:
        rt.stop()
    assert not rt.running


def test_bad_settings_are_refused_in_one_line() -> None:
    rig = Rig()
    with pytest.raises(ValueError, match="period_s") as exc:
        _core.RtLoop(rig.cycle, rig.link, params=_params(period_s=0.0))
    assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="nominal_dt_s"):
        _core.RtLoop(rig.cycle, rig.link, params=_params(period_s=2e-3))
    with pytest.raises(ValueError, match="command is"):
        rig.rt.command("fly")
    with pytest.raises(ValueError, match="finite"):
        rig.rt.command("velocity", math.nan, 0.0)


def test_the_health_derate_scales_the_torque_limit() -> None:
    rig = Rig()
    _drive(rig)
    assert rig.rt.snapshot()["tau_max_nm"] == 5.0
    assert rig.rt.tau_scale(0.25)
    rig.run(200)
    rows = rig.rows()
    assert rig.rt.snapshot()["tau_max_nm"] == 1.25
    assert np.abs(rows[-150:, TAU:TAU + 2]).max() <= 1.25
    x = {n: _core.CYCLE_WIDTH + i for i, n in enumerate(_core.RT_EXTRA_COLUMNS)}
    assert rows[-1, x["tau_max_nm"]] == 1.25
    assert rig.rt.tau_scale(0.0)  # never 0: at temperature_fault_c the supervisor faults
    rig.run(1)
    assert rig.rt.snapshot()["tau_max_nm"] == pytest.approx(5e-3)
    with pytest.raises(ValueError, match=r"factor must be in \[0, 1\]"):
        rig.rt.tau_scale(1.5)


def test_a_fault_the_supervisor_judged_stops_by_its_category() -> None:
    rig = Rig()
    _drive(rig)
    rig.rows()
    assert rig.rt.fault(int(FaultCode.DRIVE_OVER_TEMPERATURE), 91.0)  # category 0
    rig.run(1)
    rows = rig.rows()
    assert rows[-1, STATE_COL] == FAULT and rows[-1, TAU] == 0.0
    assert rig.rt.snapshot()["fault_code"] == int(FaultCode.DRIVE_OVER_TEMPERATURE)
    rig.rt.command("reset")
    rig.run(100)  # at rest again before the next start
    rig.rt.command("arm")
    rig.run(80)
    rig.rt.command("velocity", 0.3, 0.0)
    rig.run(300)
    assert rig.rt.fault(int(FaultCode.TRACKING_ERROR))  # [stop] tracking: category 1
    rig.run(1)
    assert rig.rt.snapshot()["state"] == FAULT_STOP
    with pytest.raises(ValueError, match="FaultCode"):
        rig.rt.fault(0)


def test_bad_plans_are_refused_in_one_line_and_change_nothing() -> None:
    rig = Rig()
    _drive(rig)
    before = rig.rt.snapshot()
    grid = np.zeros((10, 7))
    s = np.linspace(0.0, 1.0, 10)
    for args, match in [((np.zeros((10, 6)), s), r"shape \(N, 7\)"),
                        ((grid, s[:5]), "one arc length per grid row"),
                        ((grid, s[::-1]), "must not decrease"),
                        ((np.full((10, 7), np.nan), s), "finite"),
                        ((grid[:1], s[:1]), "at least 2 rows")]:
        with pytest.raises(ValueError, match=match) as exc:
            rig.rt.set_plan(*args)
        assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="start_index"):
        rig.rt.stop_plan(grid, -1)
    rig.run(1)
    after = rig.rt.snapshot()
    assert after["plan_seq"] == before["plan_seq"] == 0 and after["state"] == RUNNING


def test_a_plan_handed_over_is_followed_and_its_arrays_held_until_replaced() -> None:
    rig = Rig()
    rig.run(5)
    n = 1500
    t = np.arange(n) * DT
    v = np.minimum(t, 0.3)  # to 0.3 m/s at 1 m/s^2, then on
    x = np.cumsum(v) * DT
    grid = np.column_stack([x, np.zeros(n), np.zeros(n), v, np.zeros(n),
                            np.where(t < 0.3, 1.0, 0.0), np.zeros(n)])
    assert rig.rt.set_plan(grid, x.copy())
    del grid  # the loop's binding holds the arrays
    rig.rt.command("arm")
    rig.run(1)
    assert rig.rt.snapshot()["plan_seq"] == rig.rt.plan_seq_in_use == 1
    rig.run(900)
    rows = rig.rows()
    ref = dict((nm, o) for nm, o, _ in _core.CYCLE_COLUMNS)["ref"]
    x_col = {nm: _core.CYCLE_WIDTH + i for i, nm in enumerate(_core.RT_EXTRA_COLUMNS)}
    run = rows[rows[:, STATE_COL] == RUNNING][1:]  # (the first: the arming period's end)
    k = run[:, x_col["index"]].astype(int)
    assert (np.diff(k) == 1).all() and k[0] == 0
    assert np.array_equal(run[:, ref], x[k])  # the grid's row k, as handed over
    assert abs(rig.v[0] - 0.3) < 0.05


def test_failed_sends_fault_after_the_streak_limit() -> None:
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    b.setblocking(False)
    try:
        rig = Rig()
        io = _core.FrameIo("python-can-udp", a.fileno(), a.fileno(), None)
        rt = _core.RtLoop(rig.cycle, rig.link, io=io,
                          params=_params(send_error_streak_limit=3), ring_rows=4096)
        rig.rt = rt

        def step(n: int) -> None:
            for _ in range(n):
                rig.step()
                while b.fileno() >= 0:
                    try:
                        b.recv(4096)
                    except BlockingIOError:
                        break

        step(5)
        rt.command("arm")
        step(80)
        rt.command("velocity", 0.2, 0.0)
        step(100)
        assert rt.snapshot()["state"] == RUNNING
        b.close()  # nobody to send to: every send from here fails
        step(2)
        assert rt.snapshot()["state"] == RUNNING
        step(1)
        snap = rt.snapshot()
        assert snap["state"] == FAULT and snap["fault_code"] == int(FaultCode.DRIVE_SEND_FAILED)
        x = {n: _core.CYCLE_WIDTH + i for i, n in enumerate(_core.RT_EXTRA_COLUMNS)}
        rows, _ = rt.rows_since(0, 4096)
        assert rows[-1, x["send_errors"]] >= 3
    finally:
        a.close()
        b.close()


def test_a_new_base_torque_limit_is_taken_at_a_period_boundary_under_the_derate() -> None:
    rig = Rig()
    _drive(rig)
    assert rig.rt.tau_max(2.0)
    assert rig.rt.snapshot()["tau_max_nm"] == 5.0  # queued: the next period takes it
    rig.run(1)
    assert rig.rt.snapshot()["tau_max_nm"] == 2.0
    assert rig.rt.tau_scale(0.5)
    assert rig.rt.tau_max(4.0)  # the derate applies to the new base as to the old
    rig.run(1)
    assert rig.rt.snapshot()["tau_max_nm"] == 2.0
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="tau_max_nm must be finite and > 0"):
            rig.rt.tau_max(bad)
    rig.run(1)
    assert rig.rt.snapshot()["tau_max_nm"] == 2.0


def _imu_burst(yaw_rad: float) -> bytes:
    from firmware_io.imu.wit import WitAngle, WitGyro

    return WitGyro.from_si((0.0, 0.0, 0.0)).encode() + WitAngle.from_si(0.0, 0.0, yaw_rad).encode()


def test_the_imu_descriptor_handed_over_after_a_reconnect_and_the_old_never_read() -> None:
    """The supervisor reopens the IMU and hands the new descriptor over (a
    command): from the period that takes it the old one is never read
    again, and nothing of the new stream is used until its bytes come."""
    import fcntl
    import os

    old_r, old_w = os.pipe()
    new_r, new_w = os.pipe()
    blocking_r, blocking_w = os.pipe()
    for fd in (old_r, new_r):
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) | os.O_NONBLOCK)
    try:
        rig = Rig(imu_fd=old_r)
        age = _core.CYCLE_WIDTH + _core.RT_EXTRA_COLUMNS.index("imu_age_s")
        os.write(old_w, _imu_burst(0.1))
        rig.run(2)
        assert rig.rows()[-1, age] < 0.01 and rig.rt.snapshot()["imu_fd"] == old_r
        for bad, match in ((-2, "descriptor or -1"), (blocking_r, "non-blocking"),
                           (9999, "is not open")):
            with pytest.raises(ValueError, match=match):
                rig.rt.imu_fd(bad)
        rig.run(1)
        assert rig.rt.snapshot()["imu_fd"] == old_r  # refused: nothing changed
        assert rig.rt.imu_fd(new_r)
        rig.run(1)
        assert rig.rt.snapshot()["imu_fd"] == new_r
        stale = _imu_burst(0.2)
        os.write(old_w, stale)
        rig.run(20)
        assert os.read(old_r, 4096) == stale  # the old descriptor was not read
        assert not np.isfinite(rig.rows()[-1, age])  # a new connection: no data yet
        os.write(new_w, _imu_burst(0.3))
        rig.run(2)
        assert rig.rows()[-1, age] < 0.01
        assert rig.rt.imu_fd(-1)  # unplugged for good: no IMU
        rig.run(1)
        assert rig.rt.snapshot()["imu_fd"] == -1
    finally:
        for fd in (old_r, old_w, new_r, new_w, blocking_r, blocking_w):
            os.close(fd)
