"""Fixtures for the supervisor tests: a virtual robot and a Supervisor for it.

``make_rig(...)`` builds a **lockstep** rig by default (hil.lockstep): one
simulated clock for the daemon and the robot, one period at a time, nothing
sleeping. Every figure a test asserts (tracking errors, fault codes, stop
distances, governor figures) is then the same on an idle or a loaded machine,
and ``wait_until`` / ``rig.run_for`` count simulated seconds.

``make_rig(..., protocol="cia402")`` puts virtual CiA 402 nodes on the bus
instead of the ODrives and configures the daemon for them; a test that takes
the ``protocol`` fixture runs once per drive protocol (odrive, cia402) with
the same bounds.

``make_rig(..., realtime=True)`` builds the wall-clock rig instead (the
robot's physics thread and the daemon's RateTimer loop sharing this
process's GIL) for the few tests of real-time behaviour; their assertions
must hold on a loaded machine.
"""

from __future__ import annotations

import math
import time
import uuid
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from polling import wait_until as poll_until

from firmware_io.clock import SimClock
from hil.lockstep import Lockstep, heard_from, lockstep_config, protocol_sections
from hil.robot import VirtualRobot
from slipd import config
from slipd.safety import State
from slipd.supervisor import Supervisor

SAMPLE_PERIOD_S = 0.01  # tracking error sampled every 10 ms
PROTOCOLS = ("odrive", "cia402")


@pytest.fixture(params=PROTOCOLS)
def protocol(request) -> str:
    """The drive protocol of the rig: the test runs once with each."""
    return request.param


# Wall-clock rigs on a loaded machine: the daemon and the robot share one
# GIL and the CPU with whatever else runs, so a frame or an IMU burst can be
# hundreds of milliseconds late. These tests assert behaviour (modes,
# threads, the socket), never timing figures: every staleness limit and the
# drives' watchdog leave a second of room.
REALTIME_ROBOT = {"watchdog_timeout_s": 1.0}


def realtime_doc(channel: str, imu_path: str, state_dir: str) -> dict[str, Any]:
    return {
        "can": {"interface": "virtual", "channel": channel},
        "imu": {"port": imu_path, "baudrate": 921600, "stale_timeout_s": 1.0},
        "loop": {"realtime_priority": 0, "lock_memory": False, "overrun_streak_limit": 100000,
                 "stall_fault_s": 0.9},  # below the robot's 1 s watchdog
        "drives": {"heartbeat_timeout_s": 1.5, "encoder_timeout_s": 1.0, "arm_timeout_s": 5.0},
        "state": {"directory": state_dir, "checkpoint_period_s": 0.5},
    }


class Rig:
    """A VirtualRobot with a Supervisor attached; position fixes wired.

    Lockstep rigs have ``ls`` (the driver) and count simulated time; the
    realtime rig waits on the wall clock.
    """

    newest: Rig | None = None  # the rig wait_until steps (the test's last made)

    def __init__(self, robot: VirtualRobot, sup: Supervisor, ls: Lockstep | None) -> None:
        self.robot = robot
        self.sup = sup
        self.ls = ls

    @property
    def lockstep(self) -> bool:
        return self.ls is not None

    def clock(self) -> float:
        """The rig's clock [s]: simulated in lockstep, CLOCK_MONOTONIC otherwise."""
        return self.ls.clock() if self.ls is not None else time.monotonic()

    def run_for(self, seconds: float) -> None:
        if self.ls is not None:
            self.ls.run_for(seconds)
        else:
            time.sleep(seconds)

    def wait_until(self, predicate: Callable[[], Any], timeout: float = 5.0,
                   what: str = "condition") -> Any:
        if self.ls is not None:
            return self.ls.run_until(predicate, timeout, what)
        return poll_until(predicate, timeout, 0.01, what)

    def wait_state(self, states: State | set[State], timeout: float = 10.0) -> State:
        want = {states} if isinstance(states, State) else states
        return self.wait_until(lambda: self.sup.state if self.sup.state in want else None,
                               timeout, what=f"state in {sorted(s.value for s in want)} "
                               f"(now {self.sup.state.value}, fault {self.sup.fault})")

    def ready(self) -> bool:
        return heard_from(self.sup)

    def drive_and_measure(self, spec: dict[str, Any], timeout: float = 20.0) -> dict[str, float]:
        """Run a trajectory to its end; sample the true tracking error (truth
        against the loop's current reference) every 10 ms."""
        sup = self.sup
        self.wait_until(self.ready, 5.0, what="drives heard from")
        sup.start(spec)
        self.wait_state({State.RUNNING, State.FAULT}, 5.0)
        errs: list[float] = []
        t_end = self.clock() + timeout
        while sup.state in (State.RUNNING, State.STOPPING, State.ARMING):
            if self.clock() > t_end:
                pytest.fail(f"trajectory did not end within {timeout} s")
            tel = sup.loop.telemetry
            tr = self.robot.truth()
            errs.append(math.hypot(tr["x_m"] - tel.ref_x_m, tr["y_m"] - tel.ref_y_m))
            self.run_for(SAMPLE_PERIOD_S)
        tr = self.robot.truth()
        plan_end = sup.loop.telemetry
        return {
            "max_error_m": max(errs) if errs else math.nan,
            "rms_error_m": math.sqrt(sum(e * e for e in errs) / len(errs)) if errs else math.nan,
            "final_error_m": math.hypot(tr["x_m"] - plan_end.ref_x_m, tr["y_m"] - plan_end.ref_y_m),
            "estimate_error_m": math.hypot(tr["x_m"] - sup.estimator.x_m,
                                           tr["y_m"] - sup.estimator.y_m),
        }


@pytest.fixture
def make_rig(tmp_path) -> Iterator[Callable[..., Rig]]:
    made: list[Rig] = []

    def make(floor: str = "floor-a", *, fixes: bool = True, sections: dict | None = None,
             robot_kwargs: dict | None = None, start: bool = True,
             realtime: bool = False, protocol: str = "odrive") -> Rig:
        channel = f"sv-{uuid.uuid4().hex[:12]}"
        state_dir = str(tmp_path / "state")
        clock = None if realtime else SimClock()
        kwargs = {"drives": protocol, **(robot_kwargs or {})}
        if clock is not None:
            kwargs.update(clock=clock, lockstep=True)
        else:
            kwargs = {**REALTIME_ROBOT, **kwargs}
        robot = VirtualRobot(floor=floor, can_interface="virtual", can_channel=channel,
                             seed=len(made) + 1, **kwargs)
        robot.start()
        sections = protocol_sections(robot, sections)
        if clock is None:
            doc = realtime_doc(channel, robot.imu_path, state_dir)
            for name, values in sections.items():
                doc.setdefault(name, {}).update(values)
            cfg = config.from_dict(doc)
            sup = Supervisor(cfg)
        else:
            cfg = lockstep_config(channel, robot.imu_path, state_dir,
                                  {"state": {"checkpoint_period_s": 0.5}, **sections})
            sup = Supervisor(cfg, clock=clock, lockstep=True, bus_pump=robot.deliver_frames)
        rig = Rig(robot, sup, None)
        made.append(rig)
        Rig.newest = rig
        if start:
            sup.open()
            if clock is not None:
                rig.ls = Lockstep(robot, sup, clock)
            if fixes:
                robot.on_position_fix = lambda t, x, y: sup.position_fix(x, y, t)
        return rig

    yield make
    for rig in made:
        try:
            rig.sup.close()
        finally:
            rig.robot.stop()
    made.clear()
    Rig.newest = None


@pytest.fixture(name="wait_until")
def wait_until_fixture(make_rig) -> Callable[..., Any]:
    """wait_until(predicate, timeout, what=...): on the newest rig's clock
    (stepping it in lockstep), or on the wall clock before any rig.
    Depends on make_rig so that it is torn down first."""
    del make_rig

    def wait(predicate: Callable[[], Any], timeout: float = 5.0, period: float = 0.01,
             what: str = "condition") -> Any:
        rig = Rig.newest
        if rig is not None:
            return rig.wait_until(predicate, timeout, what)
        return poll_until(predicate, timeout, period, what)

    return wait
