"""Fixtures for the supervisor tests: a virtual robot on a private python-can
`virtual` channel and a Supervisor configured for it.

Both run in the test process, so the GIL is shared between the daemon and the
robot's physics: the overrun-streak fault is set far out of reach (except
where a test wants it) and every wait is on a condition with a timeout.
"""

from __future__ import annotations

import math
import time
import uuid
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from polling import wait_until as poll_until

from firmware_io.virtual.robot import VirtualRobot
from slipd import config
from slipd.safety import State
from slipd.supervisor import Supervisor


def wait_until(predicate: Callable[[], Any], timeout: float = 5.0, period: float = 0.01,
               what: str = "condition") -> Any:
    return poll_until(predicate, timeout, period, what)


def base_doc(channel: str, imu_path: str, state_dir: str) -> dict[str, Any]:
    return {
        "can": {"interface": "virtual", "channel": channel},
        "imu": {"port": imu_path, "baudrate": 921600},
        "loop": {"realtime_priority": 0, "lock_memory": False, "overrun_streak_limit": 100000},
        "drives": {"heartbeat_timeout_s": 0.5, "encoder_timeout_s": 0.1, "arm_timeout_s": 2.0},
        "imu_extra": {},
        "state": {"directory": state_dir, "checkpoint_period_s": 0.5},
    }


class Rig:
    """A running VirtualRobot with a Supervisor attached; position fixes wired."""

    def __init__(self, robot: VirtualRobot, sup: Supervisor) -> None:
        self.robot = robot
        self.sup = sup
        self.track: list[tuple[float, float]] = []

    def wait_state(self, states: State | set[State], timeout: float = 10.0) -> State:
        want = {states} if isinstance(states, State) else states
        return wait_until(lambda: self.sup.state if self.sup.state in want else None,
                          timeout, what=f"state in {sorted(s.value for s in want)} "
                          f"(now {self.sup.state.value}, fault {self.sup.fault})")

    def drive_and_measure(self, spec: dict[str, Any], timeout: float = 20.0) -> dict[str, float]:
        """Run a trajectory to its end; sample the true tracking error (truth
        against the loop's current reference) every 10 ms."""
        sup = self.sup
        wait_until(lambda: _drives_ready(sup), 5.0, what="drives heard from")
        sup.start(spec)
        self.wait_state({State.RUNNING, State.FAULT}, 5.0)
        errs = []
        deadline = time.monotonic() + timeout
        while sup.state in (State.RUNNING, State.STOPPING, State.ARMING):
            if time.monotonic() > deadline:
                pytest.fail(f"trajectory did not end within {timeout} s")
            tel = sup.loop.telemetry
            tr = self.robot.truth()
            errs.append(math.hypot(tr["x_m"] - tel.ref_x_m, tr["y_m"] - tel.ref_y_m))
            time.sleep(0.01)
        tr = self.robot.truth()
        plan_end = sup.loop.telemetry
        return {
            "max_error_m": max(errs) if errs else math.nan,
            "rms_error_m": math.sqrt(sum(e * e for e in errs) / len(errs)) if errs else math.nan,
            "final_error_m": math.hypot(tr["x_m"] - plan_end.ref_x_m, tr["y_m"] - plan_end.ref_y_m),
            "estimate_error_m": math.hypot(tr["x_m"] - sup.estimator.x_m,
                                           tr["y_m"] - sup.estimator.y_m),
        }


def _drives_ready(sup: Supervisor) -> bool:
    loop = sup.loop
    return all(r.hb_age_s < 0.3 and r.enc_age_s < 0.05 for r in (loop.left, loop.right)) and \
        loop.telemetry.imu_age_s < 0.1


@pytest.fixture
def make_rig(tmp_path) -> Iterator[Callable[..., Rig]]:
    made: list[Rig] = []

    def make(floor: str = "floor-a", *, fixes: bool = True, sections: dict | None = None,
             robot_kwargs: dict | None = None, drivers_wrap: Callable | None = None,
             start: bool = True) -> Rig:
        channel = f"sv-{uuid.uuid4().hex[:12]}"
        robot = VirtualRobot(floor=floor, can_interface="virtual", can_channel=channel,
                             seed=len(made) + 1, **(robot_kwargs or {}))
        robot.start()
        doc = base_doc(channel, robot.imu_path, str(tmp_path / "state"))
        doc.pop("imu_extra")
        for name, values in (sections or {}).items():
            doc.setdefault(name, {}).update(values)
        cfg = config.from_dict(doc)
        drivers = None
        if drivers_wrap is not None:
            drivers = drivers_wrap(cfg)
        sup = Supervisor(cfg, drivers=drivers)
        rig = Rig(robot, sup)
        made.append(rig)
        if start:
            sup.open()
            if fixes:
                robot.on_position_fix = lambda t, x, y: sup.position_fix(x, y, t)
        return rig

    yield make
    for rig in made:
        try:
            rig.sup.close()
        finally:
            rig.robot.stop()


@pytest.fixture(name="wait_until")
def wait_until_fixture() -> Callable[..., Any]:
    return wait_until
