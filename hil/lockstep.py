"""Lockstep hardware-in-the-loop: one simulated clock for the daemon and the
virtual robot, one period at a time.

In production the daemon's loop runs on ``RateTimer`` against real drives.
In lockstep the same :class:`~slipd.supervisor.Supervisor` (same loop, same
safety code, same drive and IMU clients, same socket server if enabled) runs
against an in-process :class:`~hil.robot.VirtualRobot`, and
both read one :class:`~firmware_io.clock.SimClock`. Each period:

1. the clock advances one control period;
2. the robot steps (``VirtualRobot.step``): the frames the daemon sent reach
   the drives, the plant advances under their torque, the drives send their
   cyclic frames, the IMU writes its burst, a due position fix is handed to
   the supervisor;
3. the daemon runs one control cycle (``ControlLoop.step_lockstep``): it
   drains the bus and the IMU's port, estimates, controls and sends torque;
4. every ``HOUSEKEEPING_PERIOD_S`` of simulated time the supervisor's
   housekeeping runs (event log, recordings, weight checkpoints).

Nothing sleeps and no thread of the rig runs between these steps: frames go
through python-can's in-process ``virtual`` bus (delivered into the
receiver's queue by ``send``), IMU bytes through a pty (readable as soon as
they are written), position fixes by a direct call. Two runs of the same
scenario therefore give the same numbers, bit for bit, on an idle or a
loaded machine; a run takes as long as its computation, not its duration
(the demo's two 8 s runs take a few seconds).
"""

from __future__ import annotations

import math
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

from firmware_io.clock import SimClock
from slipd import config
from slipd.plant_overrides import PlantOverrides, parse_plant_overrides
from slipd.safety import State
from slipd.supervisor import HOUSEKEEPING_PERIOD_S, Supervisor

__all__ = ["Lockstep", "LockstepTimeout", "heard_from", "lockstep_config", "lockstep_rig",
           "protocol_sections"]


def heard_from(sup: Supervisor) -> bool:
    """The supervisor's loop has heard both drives (heartbeat within 0.3 s,
    encoder estimate within 50 ms; a driver that judges itself, CiA 402,
    has no arm_problem()), the IMU (within 0.1 s), and the arm check has the
    ODrives' answers it needs: it can arm."""
    loop = sup.loop
    if loop is None or sup.arm_check_pending() is not None:
        return False
    for r in (loop.left, loop.right):
        if not (r.hb_age_s < 0.3 and r.enc_age_s < 0.05):
            return False
        problem = getattr(r.driver, "arm_problem", None)
        if problem is not None and problem() is not None:
            return False
    return loop.telemetry.imu_age_s < 0.1


class LockstepTimeout(AssertionError):
    """A condition did not hold within the simulated time allowed."""


class Lockstep:
    """Steps a lockstep VirtualRobot and a lockstep Supervisor on one SimClock.

    Both must have been built with ``clock=`` this clock and ``lockstep=True``
    (see :func:`lockstep_rig`), the robot at the loop's rate.
    """

    def __init__(self, robot: Any, sup: Supervisor, clock: SimClock) -> None:
        if not getattr(robot, "lockstep", False) or not sup.lockstep:
            raise ValueError("Lockstep needs a VirtualRobot and a Supervisor built with "
                             "lockstep=True")
        rate = sup.cfg.loop.rate_hz
        if abs(robot.rate_hz - rate) > 1e-9 * rate:
            raise ValueError(f"the virtual robot steps at {robot.rate_hz:g} Hz and the loop "
                             f"at {rate:g} Hz; lockstep needs one rate")
        self.robot = robot
        self.sup = sup
        self.clock = clock
        self.period_ns = int(round(1e9 / rate))
        self.dt_s = self.period_ns * 1e-9
        self._hk_every = max(1, int(round(HOUSEKEEPING_PERIOD_S * rate)))
        self.steps = 0
        self._t0_ns = clock.ns
        self._bg: threading.Thread | None = None
        self._bg_stop = threading.Event()
        self._bg_error = ""
        self.daemon_bus: Any = None  # the daemon's bus when lockstep_rig wrapped it

    # -- free-running (a thread of its own) ------------------------------------
    def start_background(self, speed: float = 1.0) -> None:
        """Step the rig from a thread of its own, at most ``speed`` x real
        time, until :meth:`stop_background`: for clients that talk to the
        daemon from outside (slipctl over the socket) and wait on the wall
        clock. Simulated time still advances only when both the robot and the
        daemon stepped, so a loaded machine slows the run down and never makes
        a frame late; what is not reproducible is only at which cycle an
        outside command lands."""
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be finite and > 0, got {speed!r}")
        if self._bg is not None:
            raise RuntimeError("the rig is already stepping in the background")
        self._bg_stop.clear()
        self._bg_error = ""
        self._bg = threading.Thread(target=self._background, args=(speed,),
                                    name="slipd-lockstep", daemon=True)
        self._bg.start()

    def stop_background(self, timeout_s: float = 5.0) -> None:
        """Stop the background thread (after its current step); re-raise what
        killed it, if anything did."""
        t = self._bg
        if t is None:
            return
        self._bg_stop.set()
        t.join(timeout_s)
        self._bg = None
        if self._bg_error:
            raise RuntimeError(f"background lockstep stopped: {self._bg_error}")

    def _background(self, speed: float) -> None:
        wall0 = time.monotonic()
        sim0 = self.clock.ns
        chunk = max(1, self._hk_every // 5)  # 10 ms of simulated time at 1 kHz
        try:
            while not self._bg_stop.is_set():
                self.step(chunk)
                ahead = (self.clock.ns - sim0) * 1e-9 / speed - (time.monotonic() - wall0)
                if ahead > 0:
                    self._bg_stop.wait(ahead)
        except Exception as exc:  # noqa: BLE001 - reported by stop_background
            self._bg_error = f"{type(exc).__name__}: {' '.join(str(exc).split())}"

    @property
    def t_s(self) -> float:
        """Simulated time since this driver was made [s]."""
        return (self.clock.ns - self._t0_ns) * 1e-9

    def step(self, n: int = 1, *, late: bool | float = False) -> None:
        """Advance the rig ``n`` periods. ``late=True`` injects a missed
        deadline in each of them (the loop counts an overrun), on purpose
        rather than by the machine's load; ``late=S`` (seconds) a stall: the
        loop's period comes S late (the clock, and with it the drives'
        watchdogs, moves on by S first)."""
        robot, loop, clock = self.robot, self.sup.loop, self.clock
        assert loop is not None
        hk_every = self._hk_every
        late_s = 0.0 if isinstance(late, bool) else float(late)
        on_time = not late
        for _ in range(n):
            clock.advance_ns(self.period_ns + int(round(late_s * 1e9)))
            robot.step()
            loop.step_lockstep(on_time, late_s)
            self.sup.dispatch_frames()
            self.steps += 1
            if self.steps % hk_every == 0:
                self.sup.housekeeping_once()

    def run_for(self, seconds: float) -> None:
        """Advance the rig by ``seconds`` of simulated time (whole periods)."""
        self.step(max(0, int(round(seconds / self.dt_s))))

    def run_until(self, predicate: Callable[[], Any], timeout_s: float,
                  what: str = "condition", *, every_s: float = 0.0) -> Any:
        """Step until ``predicate()`` is truthy (checked every ``every_s``,
        default each period); returns its value. Raises LockstepTimeout after
        ``timeout_s`` of simulated time."""
        every = max(1, int(round(every_s / self.dt_s))) if every_s > 0 else 1
        limit = int(math.ceil(timeout_s / self.dt_s))
        done = 0
        while True:
            value = predicate()
            if value:
                return value
            if done >= limit:
                raise LockstepTimeout(f"{what} not reached within {timeout_s:g} s of "
                                      f"simulated time (state {self.sup.state.value}, "
                                      f"fault {self.sup.fault})")
            self.step(every)
            done += every

    def wait_state(self, states: State | set[State], timeout_s: float = 10.0) -> State:
        want = {states} if isinstance(states, State) else set(states)
        return self.run_until(lambda: self.sup.state if self.sup.state in want else None,
                              timeout_s, f"state in {sorted(s.value for s in want)}")

    def drives_ready(self) -> bool:
        """The daemon has heard both drives and the IMU recently (it can arm)."""
        return heard_from(self.sup)

    def wait_ready(self, timeout_s: float = 2.0) -> None:
        self.run_until(self.drives_ready, timeout_s, "drives and IMU heard from")


def lockstep_config(channel: str, imu_path: str, state_dir: str,
                    sections: Mapping[str, Mapping[str, Any]] | None = None,
                    source: str = "<lockstep>") -> config.Config:
    """A daemon configuration for the in-process virtual robot: virtual CAN
    channel, the robot's IMU link, no real-time privileges (nothing here is
    timed by the wall clock), then ``sections`` merged over it."""
    doc: dict[str, dict[str, Any]] = {
        "can": {"interface": "virtual", "channel": channel},
        "imu": {"port": imu_path, "baudrate": 921600},
        "loop": {"realtime_priority": 0, "lock_memory": False, "cpu_affinity": []},
        "state": {"directory": state_dir},
    }
    for name, values in (sections or {}).items():
        doc.setdefault(name, {}).update(values)
    return config.from_dict(doc, source=source)


def protocol_sections(robot: Any, sections: Mapping[str, Mapping[str, Any]] | None
                      ) -> dict[str, dict[str, Any]]:
    """``sections`` with [drives] set for the robot's drive protocol: for
    CiA 402 drives the protocol and the robot's (node, axis) per wheel."""
    out = {name: dict(values) for name, values in (sections or {}).items()}
    if getattr(robot, "protocol", "odrive") == "cia402":
        (ln, la), (rn, ra) = robot.cia402_nodes
        d = {"protocol": "cia402", "left_node_id": ln, "left_axis": la,
             "right_node_id": rn, "right_axis": ra}
        d.update(out.get("drives", {}))
        out["drives"] = d
    return out


@contextmanager
def lockstep_rig(floor: str = "floor-a", *, seed: int = 1,
                 sections: Mapping[str, Mapping[str, Any]] | None = None,
                 robot_kwargs: Mapping[str, Any] | None = None,
                 state_dir: str | None = None, fixes: bool = True,
                 drivers: Callable[[config.Config, Any], Any] | None = None,
                 daemon_bus: Callable[[Any], Any] | None = None,
                 protocol: str = "odrive",
                 plant: PlantOverrides | Iterable[str] | None = None,
                 ) -> Iterator[Lockstep]:
    """A lockstep VirtualRobot on ``floor`` and a Supervisor for it, open
    and wired (position fixes to the supervisor unless ``fixes=False``);
    closed on exit. ``drivers(cfg, clock)`` may build the supervisor's wheel
    drivers (tests wrap them); ``daemon_bus(bus)`` may wrap the daemon's bus
    (hil.faulty_bus.FaultyBus: injected send failures), then
    ``Lockstep.daemon_bus`` is the wrapper. ``protocol="cia402"``: the robot's
    drives are virtual CiA 402 nodes (1 and 2) and the daemon speaks CANopen
    to them (:func:`protocol_sections`). ``plant``: overrides of the virtual
    robot's plant (:mod:`slipd.plant_overrides`, e.g. ``["mass=x1.3"]``),
    independent of the daemon's configuration; ``robot_kwargs`` win over it."""
    from hil.robot import VirtualRobot

    over = plant if isinstance(plant, PlantOverrides) else parse_plant_overrides(plant)

    clock = SimClock()
    channel = f"ls-{uuid.uuid4().hex[:12]}"
    with tempfile.TemporaryDirectory(prefix="slipd-lockstep-") as tmp:
        rk = {"drives": protocol, **over.robot_kwargs(floor), **(robot_kwargs or {})}
        robot = VirtualRobot(floor=floor, can_interface="virtual", can_channel=channel,
                             seed=seed, clock=clock, lockstep=True, **rk)
        try:
            robot.start()
            cfg = lockstep_config(channel, robot.imu_path, state_dir or tmp,
                                  protocol_sections(robot, sections))
            given = drivers(cfg, clock) if drivers is not None else None
            bus = None
            if daemon_bus is not None:
                from firmware_io.bus import open_bus

                bus = daemon_bus(open_bus("virtual", channel))
            sup = Supervisor(cfg, drivers=given, bus=bus, clock=clock, lockstep=True,
                             bus_pump=robot.deliver_frames)
            ls: Lockstep | None = None
            try:
                sup.open()
                if fixes:
                    robot.on_position_fix = lambda t, x, y: sup.position_fix(x, y, t)
                ls = Lockstep(robot, sup, clock)
                ls.daemon_bus = bus
                yield ls
            finally:
                try:
                    if ls is not None:
                        ls.stop_background()
                finally:
                    sup.close()
                    if bus is not None:
                        bus.shutdown()
        finally:
            robot.stop()
