"""Vendor-neutral wheel-drive interface used by the supervisor.

A :class:`WheelDriver` is one driven wheel: it arms/disarms the power stage,
takes a *wheel-side* torque command, and reports wheel-side feedback in a
plain :class:`DriverState` snapshot. The ODrive CAN Simple client
(:class:`firmware_io.odrive.client.ODriveAxis`) and the CiA 402 client
(:class:`firmware_io.cia402.client.Cia402Axis`) implement it.

Contract for implementations:

* No method blocks on the device: commands are fire-and-forget frames, state
  comes from a background receiver. ``snapshot()`` is thread-safe and cheap.
* ``set_wheel_torque`` takes N m at the wheel; the implementation divides by
  its gear ratio and applies its direction sign.
* ``estop()`` must latch in the drive (not just zero the torque).
* Timestamps and ages are ``time.monotonic()`` seconds; ``inf`` = never received.

Optional methods the loop and the supervisor use when a driver has them
(the CiA 402 client does; the ODrive's faults are judged by the loop from
its heartbeat and error words):

* ``fault() -> (slipd fault code, one line) | None``: the drive's own
  judgement of what it sent (EMCY, statusword, NMT heartbeat, SYNC answers),
  asked every cycle while the drives are powered, before the loop's checks.
* ``arm_problem() -> str | None``: why a start must be refused now.
* ``describe_state() -> str`` and ``state_name() -> str``: the drive's state
  in a fault message and in status.
* ``fault_stop()``: a category 0 stop where the drive can brake by itself
  (CiA 402: its quick stop, 0x605A's ramp, then disabled); a driver
  without it is disarmed and its wheel coasts (the ODrive).
"""

from __future__ import annotations

import abc
import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field


class DriveStatus(enum.Enum):
    """Coarse, vendor-neutral drive status."""

    UNKNOWN = "unknown"  # nothing heard from the drive yet
    DISARMED = "disarmed"  # power stage off, no fault
    ARMING = "arming"  # arm requested, drive not yet confirmed closed loop
    ARMED = "armed"  # closed loop, accepting torque
    FAULT = "fault"  # power stage off with active errors


@dataclass(frozen=True)
class DriverState:
    """Plain snapshot of one wheel drive (wheel side unless named motor_*)."""

    stamp: float  # monotonic time of the snapshot
    status: DriveStatus
    wheel_angle_rad: float  # nan until the first encoder estimate
    wheel_speed_rad_s: float
    rim_speed_m_s: float
    axis_state: int  # vendor state code (ODrive AxisState value)
    errors: int  # vendor active-error bit word (0 = none)
    error_names: tuple[str, ...]
    motor_pos_rev: float = math.nan
    motor_vel_rev_s: float = math.nan
    torque_command_nm: float = 0.0  # last wheel torque commanded by this host
    torque_estimate_nm: float = math.nan  # wheel side, from the drive, if reported
    bus_voltage_v: float = math.nan
    bus_current_a: float = math.nan
    ages: Mapping[str, float] = field(default_factory=dict)  # kind -> seconds
    last_command_age_s: float = math.inf
    malformed_frames: int = 0

    @property
    def feedback_age_s(self) -> float:
        return self.ages.get("encoder", math.inf)

    @property
    def ok(self) -> bool:
        return self.status is DriveStatus.ARMED and self.errors == 0


class WheelDriver(abc.ABC):
    """One driven wheel. See the module docstring for the contract."""

    @abc.abstractmethod
    def arm(self) -> None:
        """Select torque control and request the closed-loop state."""

    def enable(self) -> None:
        """Alias of :meth:`arm`."""
        self.arm()

    @abc.abstractmethod
    def disarm(self) -> None:
        """Zero the torque and put the power stage in idle."""

    @abc.abstractmethod
    def set_wheel_torque(self, torque_nm: float) -> None:
        """Command wheel-side torque [N m]; also feeds the drive watchdog."""

    @abc.abstractmethod
    def estop(self) -> None:
        """Latching emergency stop in the drive."""

    @abc.abstractmethod
    def clear_faults(self) -> None:
        """Clear latched errors (does not re-arm)."""

    @abc.abstractmethod
    def snapshot(self) -> DriverState:
        """Thread-safe copy of the latest state."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop background reception; does not touch the drive state."""

    def __enter__(self) -> WheelDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["DriveStatus", "DriverState", "WheelDriver"]
