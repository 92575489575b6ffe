"""Daemon states and numbered fault codes.

States::

    IDLE --start--> ARMING --both drives closed loop--> RUNNING
    RUNNING --stop / end of path--> STOPPING --at rest--> IDLE
    RUNNING / STOPPING --category 1 fault--> FAULT_STOP --at rest--> FAULT
    any --category 0 fault--> FAULT (latched: torque 0, drives idle)
    any --estop--> ESTOP (latched: drive Estop sent)
    FAULT / ESTOP --reset--> IDLE

Stop categories (IEC 60204-1): a fault of category 0 removes torque at once
(drives idle; the robot coasts, unless the drive brakes by itself: a CiA
402 node's quick stop, its own ramp). A fault of category 1 is latched at once
(FAULT_STOP: status shows it, nothing new is accepted) while the loop keeps
closing the loop on a reference that brakes along the path at what the floor
allows; at rest, after ``[stop] max_duration_s`` at the latest, or as soon as
a category 0 fault or a diverging pose error escalates it, the drives idle
and the state is FAULT. Which faults may stop in category 1 is fixed by what
still works (FAULT_GROUPS): with a drive silent, in error or out of closed
loop, with a NaN wheel speed or a controller that refuses its input, or with
the loop itself dead, nothing can brake under control, so those are always
category 0; the others are configurable per group in ``[stop]``.

Fault codes are grouped by decade the way mjbots moteus groups its fault
numbers (a code says at a glance which subsystem failed):

==== ============================ =============================================
code name                         meaning
==== ============================ =============================================
 20  DRIVE_HEARTBEAT_STALE        no drive heartbeat within its timeout
 21  DRIVE_ENCODER_STALE          no encoder estimate within its timeout
 22  DRIVE_ERROR                  a drive reports an active error
 23  DRIVE_REFUSED_CLOSED_LOOP    a drive did not enter closed loop when armed
 24  DRIVE_LEFT_CLOSED_LOOP       a drive dropped out of closed loop while driving
 25  DRIVE_SEND_FAILED            a streak of frames the CAN interface refused
 26  CAN_BUS_OFF                  the CAN controller went bus-off (error frame or ENETDOWN)
 27  DRIVE_SYNC_RESPONSE_MISSED   a CiA 402 drive did not answer drives.sync_miss_limit SYNCs
 28  DRIVE_OVER_TEMPERATURE       a drive's FET or motor at drives.temperature_fault_c
 29  DRIVE_UNDERVOLTAGE           a drive's bus under drives.undervoltage_fault_v
 30  IMU_STALE                    no IMU packet within its timeout (policy: fault)
 31  NONFINITE_MEASUREMENT        NaN or infinite encoder / IMU / pose value
 32  POSITION_FIXES_LOST          no position fix used within estimation.fix_timeout_s
 33  NONFINITE_ESTIMATE           the pose estimate became NaN or infinite
 40  TRACKING_ERROR               pose error beyond limits.tracking_error_max_m
 41  HEADING_ERROR                heading error beyond limits.heading_error_max_rad
 42  WEIGHT_NORM                  ||W||_F beyond limits.weight_norm_max
 43  CONTROLLER_REJECTED_INPUT    the controller step refused its input
 50  OVERRUN_STREAK               consecutive loop deadline misses
 51  LOOP_DIED                    the loop thread ended with an exception
 52  LOOP_STALL                   one loop period longer than loop.stall_fault_s
 60  CIA402_EMCY_STORM            a CiA 402 node sent drives.emcy_storm_per_s EMCY in 1 s
 61  CIA402_STATUSWORD_INVALID    a CiA 402 statusword whose state coding 402 does not define
 62  CIA402_NMT_NOT_OPERATIONAL   a CiA 402 node's heartbeat says it left NMT operational
 63  CIA402_NOT_FOLLOWING         a CiA 402 drive in CST clears statusword bit 12 (ignores)
==== ============================ =============================================

ESTOP is a state, not a fault: it has no code. Warnings (not latched) have
codes in the 100s: 130 IMU_DEGRADED (stale IMU with on_stale = "degrade").
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass


class State(enum.Enum):
    IDLE = "idle"
    ARMING = "arming"
    RUNNING = "running"
    STOPPING = "stopping"
    FAULT = "fault"
    ESTOP = "estop"
    # Last, so that the flight recorder's state codes (the enum's order) of
    # the states before it keep their numbers.
    FAULT_STOP = "fault_stop"


# Transitions the supervisor and loop may make (FAULT and ESTOP reachable from all).
TRANSITIONS: dict[State, frozenset[State]] = {
    State.IDLE: frozenset({State.ARMING}),
    State.ARMING: frozenset({State.RUNNING, State.IDLE}),
    State.RUNNING: frozenset({State.STOPPING, State.FAULT_STOP}),
    State.STOPPING: frozenset({State.IDLE, State.RUNNING, State.FAULT_STOP}),
    # FAULT_STOP ends in FAULT (or ESTOP), both reachable from every state.
    State.FAULT_STOP: frozenset(),
    State.FAULT: frozenset({State.IDLE}),
    State.ESTOP: frozenset({State.IDLE}),
}
# States in which the drives are powered and the loop sends torque.
DRIVING = frozenset({State.ARMING, State.RUNNING, State.STOPPING, State.FAULT_STOP})
# States in which the reference brakes to rest.
BRAKING = frozenset({State.STOPPING, State.FAULT_STOP})


def can_transition(src: State, dst: State) -> bool:
    if dst in (State.FAULT, State.ESTOP):
        return src is not State.ESTOP or dst is State.ESTOP
    return dst in TRANSITIONS[src]


class FaultCode(enum.IntEnum):
    DRIVE_HEARTBEAT_STALE = 20
    DRIVE_ENCODER_STALE = 21
    DRIVE_ERROR = 22
    DRIVE_REFUSED_CLOSED_LOOP = 23
    DRIVE_LEFT_CLOSED_LOOP = 24
    DRIVE_SEND_FAILED = 25
    CAN_BUS_OFF = 26
    DRIVE_SYNC_RESPONSE_MISSED = 27
    DRIVE_OVER_TEMPERATURE = 28
    DRIVE_UNDERVOLTAGE = 29
    IMU_STALE = 30
    NONFINITE_MEASUREMENT = 31
    POSITION_FIXES_LOST = 32
    NONFINITE_ESTIMATE = 33
    TRACKING_ERROR = 40
    HEADING_ERROR = 41
    WEIGHT_NORM = 42
    CONTROLLER_REJECTED_INPUT = 43
    OVERRUN_STREAK = 50
    LOOP_DIED = 51
    LOOP_STALL = 52
    # CiA 402 drives (firmware_io.cia402.client judges them)
    CIA402_EMCY_STORM = 60
    CIA402_STATUSWORD_INVALID = 61
    CIA402_NMT_NOT_OPERATIONAL = 62
    CIA402_NOT_FOLLOWING = 63


class StopCategory(enum.IntEnum):
    """IEC 60204-1 stop categories slipd implements (2, a controlled stop
    that keeps power, is not one: a stopped slipd robot idles its drives)."""

    IMMEDIATE = 0   # torque removed at once
    CONTROLLED = 1  # brake along the path under control, then torque removed


# Fault groups: the [stop] key that sets a group's category, or None when
# the group can only stop in category 0 (nothing left to brake with).
FAULT_GROUPS: dict[FaultCode, str | None] = {
    FaultCode.DRIVE_HEARTBEAT_STALE: None,
    FaultCode.DRIVE_ENCODER_STALE: None,
    FaultCode.DRIVE_ERROR: None,
    FaultCode.DRIVE_REFUSED_CLOSED_LOOP: None,
    FaultCode.DRIVE_LEFT_CLOSED_LOOP: None,
    FaultCode.DRIVE_SEND_FAILED: None,
    # CiA 402: a drive that stopped answering, babbles, or is in a state it
    # should not be in is not one to brake with
    FaultCode.DRIVE_SYNC_RESPONSE_MISSED: None,
    FaultCode.CIA402_EMCY_STORM: None,
    FaultCode.CIA402_STATUSWORD_INVALID: None,
    FaultCode.CIA402_NMT_NOT_OPERATIONAL: None,
    FaultCode.CIA402_NOT_FOLLOWING: None,
    FaultCode.CAN_BUS_OFF: None,  # nothing reaches the drives: their watchdogs idle them
    # At temperature_fault_c the derate has taken the torque limit to 0, and
    # a sagging bus may brown the power stage out: nothing to brake with.
    FaultCode.DRIVE_OVER_TEMPERATURE: None,
    FaultCode.DRIVE_UNDERVOLTAGE: None,
    FaultCode.IMU_STALE: "imu",
    FaultCode.NONFINITE_MEASUREMENT: None,
    FaultCode.POSITION_FIXES_LOST: "fixes",
    FaultCode.TRACKING_ERROR: "tracking",
    FaultCode.HEADING_ERROR: "tracking",
    FaultCode.WEIGHT_NORM: "weights",
    FaultCode.CONTROLLER_REJECTED_INPUT: None,
    FaultCode.OVERRUN_STREAK: "overrun",
    FaultCode.LOOP_DIED: None,
    # A NaN pose leaves nothing to steer by; a stall is the overrun group's.
    FaultCode.NONFINITE_ESTIMATE: None,
    FaultCode.LOOP_STALL: "overrun",
}


def stop_category(code: FaultCode, categories: dict[str, int]) -> StopCategory:
    """The category ``code`` stops in, given the per-group ``categories``
    of ``[stop]`` (a group missing from it stops in category 0)."""
    group = FAULT_GROUPS.get(code)
    if group is None:
        return StopCategory.IMMEDIATE
    return StopCategory(categories.get(group, 0))


class WarningCode(enum.IntEnum):
    IMU_DEGRADED = 130


@dataclass(frozen=True)
class Fault:
    """A latched fault: code, one-line reason, monotonic time it was raised."""

    code: FaultCode
    reason: str
    t_s: float

    def as_dict(self) -> dict[str, object]:
        return {"code": int(self.code), "name": self.code.name, "reason": self.reason,
                "t_s": self.t_s}

    def __str__(self) -> str:
        return f"fault {int(self.code)} {self.code.name}: {self.reason}"


def make_fault(code: FaultCode, reason: str, t_s: float | None = None) -> Fault:
    """A fault raised at ``t_s`` [s, the loop's clock; now on CLOCK_MONOTONIC
    if not given], its reason folded onto one line."""
    return Fault(code, " ".join(reason.split()), time.monotonic() if t_s is None else t_s)


WHEELS = ("left", "right")


__all__ = [
    "BRAKING",
    "DRIVING",
    "FAULT_GROUPS",
    "TRANSITIONS",
    "WHEELS",
    "Fault",
    "FaultCode",
    "State",
    "StopCategory",
    "WarningCode",
    "can_transition",
    "make_fault",
    "stop_category",
]
