"""Fixtures for firmware_io tests: unique python-can virtual channels, rigs."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable, Iterator

import can
import pytest
from polling import wait_until

from firmware_io.clock import SimClock
from firmware_io.odrive.client import ODriveAxis
from firmware_io.poller import BusPoller
from hil.odrive import VirtualODrive

# Faster cyclic messages than a VirtualODrive's defaults, for short tests.
DRIVE_DEFAULTS = {"heartbeat_period_s": 0.02, "encoder_period_s": 0.005}


@pytest.fixture(name="wait_until")
def wait_until_fixture():
    return wait_until


@pytest.fixture
def channel() -> str:
    return f"fwio-{uuid.uuid4().hex}"


@pytest.fixture
def make_bus(channel) -> Iterator[Callable[[], can.BusABC]]:
    buses: list[can.BusABC] = []

    def make(ch: str | None = None) -> can.BusABC:
        bus = can.Bus(interface="virtual", channel=ch or channel)
        buses.append(bus)
        return bus

    yield make
    for bus in buses:
        bus.shutdown()


class Rig:
    def __init__(self, drive: VirtualODrive, axis: ODriveAxis, host_bus: can.BusABC) -> None:
        self.drive = drive
        self.axis = axis
        self.host_bus = host_bus

    def heartbeat_after(self, t: float, timeout: float = 1.0):
        assert self.axis.wait_for("heartbeat", timeout, newer_than=t)
        return self.axis.raw_snapshot().heartbeat

    def settle(self):
        """Return the second heartbeat received after now. The first may have
        been composed by the drive before it processed the commands still in
        flight on the bus (seen on a loaded machine); the second reflects them."""
        self.heartbeat_after(time.monotonic())
        return self.heartbeat_after(time.monotonic())


@pytest.fixture
def make_rig(make_bus) -> Iterator[Callable[..., Rig]]:
    made: list[Rig] = []

    def make(
        node_id: int = 1,
        gear_ratio: float = 10.0,
        wheel_radius_m: float = 0.0625,
        direction: int = 1,
        **drive_kwargs,
    ) -> Rig:
        drive = VirtualODrive(make_bus(), node_id, **{**DRIVE_DEFAULTS, **drive_kwargs}).start()
        host_bus = make_bus()
        axis = ODriveAxis(host_bus, node_id, gear_ratio, wheel_radius_m, direction=direction)
        rig = Rig(drive, axis, host_bus)
        made.append(rig)
        return rig

    yield make
    for rig in made:
        rig.axis.close()
        rig.drive.stop()


class SimRig:
    """A VirtualODrive and an ODriveAxis on one SimClock, no thread: step()
    advances 1 ms, delivers the host's frames to the drive, runs the drive's
    timing duties and delivers its frames to the host. Watchdog timing is
    then exact, on any machine."""

    PERIOD_NS = 1_000_000

    def __init__(self, drive: VirtualODrive, axis: ODriveAxis, clock: SimClock,
                 drive_poller: BusPoller, host_poller: BusPoller) -> None:
        self.drive, self.axis, self.clock = drive, axis, clock
        self._drive_poller, self._host_poller = drive_poller, host_poller

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.clock.advance_ns(self.PERIOD_NS)
            self._drive_poller.poll()
            self.drive.tick(self.clock())
            self._host_poller.poll()

    def step_until(self, predicate: Callable[[], object], limit_s: float) -> float:
        """Step until predicate() holds; returns the clock then."""
        for _ in range(int(round(limit_s * 1e9 / self.PERIOD_NS))):
            if predicate():
                return self.clock()
            self.step()
        raise AssertionError(f"not within {limit_s} s of simulated time")


@pytest.fixture
def make_sim_rig(make_bus) -> Iterator[Callable[..., SimRig]]:
    made: list[SimRig] = []

    def make(node_id: int = 1, gear_ratio: float = 10.0, **drive_kwargs) -> SimRig:
        clock = SimClock()
        drive_bus, host_bus = make_bus(), make_bus()
        drive_poller, host_poller = BusPoller(drive_bus), BusPoller(host_bus)
        drive = VirtualODrive(drive_bus, node_id, notifier=drive_poller, clock=clock,
                              **{**DRIVE_DEFAULTS, **drive_kwargs}).start(threaded=False)
        axis = ODriveAxis(host_bus, node_id, gear_ratio, notifier=host_poller, clock=clock)
        rig = SimRig(drive, axis, clock, drive_poller, host_poller)
        made.append(rig)
        return rig

    yield make
    for rig in made:
        rig.axis.close()
        rig.drive.stop()
