"""The lockstep clock: same scenario, same numbers, bit for bit, on an idle
or a loaded machine; and the rig refuses parts that are not in lockstep."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from firmware_io.clock import SimClock
from hil.lockstep import Lockstep, LockstepTimeout, lockstep_rig
from hil.robot import VirtualRobot
from slipd.safety import State

SPEC = {"type": "line", "length_m": 1.5, "v_max_mps": 1.0, "a_max_mps2": 1.0,
        "d_max_mps2": 1.0}
# What status reports about the machine rather than the run, and each run's
# own temporary paths (IMU link, state directory).
MACHINE_KEYS = {"cpu_share", "busy_max_us", "busy_mean_us", "timer", "gc",
                "port", "directory", "note", "path"}


def _scrub(doc):
    if isinstance(doc, dict):
        return {k: _scrub(v) for k, v in doc.items() if k not in MACHINE_KEYS}
    if isinstance(doc, list):
        return [_scrub(v) for v in doc]
    return doc


def _run(floor: str = "ice-patch") -> tuple[str, str, float]:
    with lockstep_rig(floor, seed=3) as ls:
        ls.wait_ready()
        ls.sup.start(dict(SPEC, length_m=3.0))
        ls.run_until(lambda: ls.sup.state is State.IDLE and ls.t_s > 1.0, 20.0, "back to idle")
        rec = ls.sup.recorder.snapshot(30.0)
        h = hashlib.sha256()
        for name in sorted(rec):
            h.update(name.encode())
            h.update(np.ascontiguousarray(rec[name]).tobytes())
        status = json.dumps(_scrub(ls.sup.status()), sort_keys=True, default=str)
        return h.hexdigest(), status, ls.robot.truth()["x_m"]


def test_two_runs_are_bit_identical_even_under_load():
    first = _run()
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
               for _ in range(os.cpu_count() or 2)]
    try:
        second = _run()
    finally:
        for b in burners:
            b.kill()
            b.wait()
    assert first[0] == second[0], "flight records differ"
    assert first[1] == second[1], "status differs"
    assert first[2] == second[2]
    assert abs(first[2] - 3.0) < 0.03


def test_simulated_time_is_what_the_components_see():
    # (health polling off: its requests and answers are counted in test_health)
    with lockstep_rig("floor-a", sections={"drives": {"health_poll_period_s": 0.0,
                                                      "undervoltage_check": False}}) as ls:
        t0 = ls.clock()
        ls.step(250)
        assert ls.t_s == pytest.approx(0.25, abs=1e-12)
        assert ls.clock() - t0 == pytest.approx(0.25, abs=1e-9)
        assert ls.robot.truth()["t_monotonic_s"] == ls.clock()
        assert ls.sup.loop.telemetry.t_s == ls.clock()
        # cyclic frames and IMU bursts are due on the simulated clock
        st = ls.robot.stats()
        assert st["steps"] == 250
        assert st["imu_packets_sent"] == 3 * 50  # 200 Hz bursts of three packets
        # heartbeats at 10 Hz, encoder estimates at 1 kHz, per drive, and the
        # answers to the arm check's Get_Version and its 10 reads (slipd.arm_check)
        assert st["frames_sent_per_drive"] == (3 + 250 + 11, 3 + 250 + 11)


def test_run_until_counts_simulated_time():
    with lockstep_rig("floor-a") as ls:
        with pytest.raises(LockstepTimeout, match="0.5 s of simulated time"):
            ls.run_until(lambda: False, 0.5, "never")
        assert ls.t_s == pytest.approx(0.5, abs=1e-9)


def test_lockstep_refuses_parts_not_in_lockstep():
    clock = SimClock()
    robot = VirtualRobot("floor-a", can_channel="ls-refuse", seed=1)
    try:
        with lockstep_rig("floor-a") as ls:
            with pytest.raises(ValueError, match="lockstep=True"):
                Lockstep(robot, ls.sup, clock)
            with pytest.raises(RuntimeError, match="lockstep"):
                robot.step()
    finally:
        robot.stop()


def test_lockstep_robot_and_loop_rates_must_match():
    with pytest.raises(ValueError, match="one rate"):
        with lockstep_rig("floor-a", robot_kwargs={"rate_hz": 500.0}):
            pass


def test_sim_clock_advances_by_whole_positive_nanoseconds():
    c = SimClock(5.0)
    assert c() == 5.0
    c.advance_ns(1_000_000)
    assert c.ns == 5_001_000_000
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="positive whole number"):
            c.advance_ns(bad)
    with pytest.raises(ValueError, match="finite"):
        SimClock(float("nan"))
