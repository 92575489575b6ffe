"""What each fault and warning code means and what to do about it.

One entry per :class:`slipd.safety.FaultCode` and
:class:`slipd.safety.WarningCode` (a test fails when a code has none), so
that ``slipd fault-codes`` and the fault table of ``docs/real-robot.md``
(generated from here by ``slipd fault-codes --markdown``, and compared with
it by a test) cannot drift from the code.
"""

from __future__ import annotations

from dataclasses import dataclass

from slipd.safety import FaultCode, WarningCode


@dataclass(frozen=True)
class CodeHelp:
    meaning: str
    action: str


FAULT_HELP: dict[str, CodeHelp] = {
    "DRIVE_HEARTBEAT_STALE": CodeHelp(
        "no heartbeat from a drive within drives.heartbeat_timeout_s",
        "check the drive's power, CAN wiring and termination (60 ohm between CANH and CANL "
        "with power off), its node id, and that heartbeat_msg_rate_ms is well under the "
        "timeout"),
    "DRIVE_ENCODER_STALE": CodeHelp(
        "no encoder estimate from a drive within drives.encoder_timeout_s",
        "set the drive's encoder_msg_rate_ms (1-2 ms: at most two loop periods); check the "
        "bus load in slipctl status (a saturated bus delays frames)"),
    "DRIVE_ERROR": CodeHelp(
        "a drive reports an active error (named in the reason)",
        "read the named error (odrivetool: dump_errors(odrv0)); fix its cause; slipctl reset "
        "clears it on the drive"),
    "DRIVE_REFUSED_CLOSED_LOOP": CodeHelp(
        "a drive did not enter closed loop within drives.arm_timeout_s",
        "the drive is not calibrated or its configuration was not saved; run the motor and "
        "encoder calibration in odrivetool, save_configuration(), and check the procedure "
        "result in the reason"),
    "DRIVE_LEFT_CLOSED_LOOP": CodeHelp(
        "a drive dropped out of closed loop while driving (the state it went to is named)",
        "a disconnected motor, an undervoltage or a drive-side fault; read the drive's "
        "disarm reason and errors, check the motor phases and the bus voltage"),
    "DRIVE_SEND_FAILED": CodeHelp(
        "a streak of frames the CAN interface refused (drives.send_error_streak_limit)",
        "the bus is off or unplugged: check ip -details link show can0 (state BUS-OFF?), "
        "termination and bitrate; with restart-ms set the kernel restarts the bus"),
    "DRIVE_OVER_TEMPERATURE": CodeHelp(
        "a drive's FET or motor temperature reached drives.temperature_fault_c (the torque "
        "limit was derated from drives.temperature_derate_c on)",
        "let it cool (slipctl status shows the temperatures); check the motor current "
        "against its rating, the cooling, and a dragging brake or gearbox; lower the load "
        "or limits.a_max_mps2"),
    "DRIVE_UNDERVOLTAGE": CodeHelp(
        "a drive's bus voltage (CiA 402: its DC link circuit voltage 0x6079) fell under "
        "drives.undervoltage_fault_v (0: 80 % of the first voltage the drives reported)",
        "charge or replace the battery; check the supply wiring and connectors for voltage "
        "drop under load (slipctl status shows the bus voltage and current)"),
    "CAN_BUS_OFF": CodeHelp(
        "the CAN controller went bus-off (an error frame said so, or a send failed with "
        "ENETDOWN): nothing reaches the drives, whose watchdogs idle the wheels",
        "check the wiring, the two terminators (60 ohm between CANH and CANL, power off) and "
        "that every node runs at the same bitrate; with RestartSec= (restart-ms) the kernel "
        "restarts the controller, slipctl status shows the bus error-active again, then "
        "slipctl reset"),
    "DRIVE_SYNC_RESPONSE_MISSED": CodeHelp(
        "a CiA 402 drive did not answer drives.sync_miss_limit SYNCs in a row with its TPDO "
        "(statusword, velocity, torque)",
        "check the node's power and wiring; that its TPDO transmission type is 1 (slipd drives "
        "shows the mapping); the bus load at this loop rate (bench/io.py --cia402)"),
    "CIA402_EMCY_STORM": CodeHelp(
        "a CiA 402 node sent drives.emcy_storm_per_s EMCY frames or more within one second",
        "read the EMCY code in the reason and the drive's error history (0x1003); a drive "
        "babbling EMCY often has a loose encoder or a failing supply"),
    "CIA402_STATUSWORD_INVALID": CodeHelp(
        "a CiA 402 statusword's bits 0-3, 5, 6 code no state of the CiA 402 state machine",
        "check the TPDO mapping (slipd drives: 0x6041 must be the first 16 bits) and the EDS; "
        "a drive that sends it in a correct mapping has a firmware fault"),
    "CIA402_NMT_NOT_OPERATIONAL": CodeHelp(
        "a CiA 402 node's heartbeat reports boot-up, pre-operational or stopped while "
        "driving: it reset or another master stopped it, and its PDOs stopped",
        "look for a supply dip (the drive rebooted) or a second NMT master on the bus; slipd "
        "configures the node again at the next start"),
    "CIA402_NOT_FOLLOWING": CodeHelp(
        "a CiA 402 drive in cyclic synchronous torque left statusword bit 12 clear: it "
        "ignores the target torque",
        "check the drive's SYNC settings (0x1006, 0x60C2 as slipd wrote them) and that no "
        "local or limit function holds the drive"),
    "IMU_STALE": CodeHelp(
        "no IMU packet within imu.stale_timeout_s (imu.on_stale = fault)",
        "check the IMU's USB cable and its serial path (/dev/serial/by-id/...), baud rate "
        "and output rate (>= 100 Hz)"),
    "NONFINITE_MEASUREMENT": CodeHelp(
        "a NaN or infinite wheel speed, IMU value or pose",
        "a sensor or its link is broken (the reason names which); inspect the flight "
        "record (slipd plot) around the fault"),
    "POSITION_FIXES_LOST": CodeHelp(
        "no position fix used within estimation.fix_timeout_s (only when that is > 0), or "
        "localisation lost at the end of a stop (fixes gated in a row)",
        "check the localisation system that sends fixes and its link; a controlled stop "
        "(stop category 1) has brought the robot to rest; if the robot was moved, slipctl "
        "pose set X Y or slipctl relocalise"),
    "NONFINITE_ESTIMATE": CodeHelp(
        "the pose estimate became NaN or infinite (checked in every state)",
        "keep the flight record and report it; slipctl reset restarts the estimator at "
        "(0, 0): send a position fix before driving"),
    "TRACKING_ERROR": CodeHelp(
        "the pose error exceeded limits.tracking_error_max_m",
        "the robot could not follow the plan: slip beyond what the controller and governor "
        "handle, an obstacle, wrong wheel radius or track, or a wheel direction reversed; "
        "check calibration and direction (docs/real-robot.md), then the record"),
    "HEADING_ERROR": CodeHelp(
        "the heading error exceeded limits.heading_error_max_rad",
        "one wheel slipping or blocked, a reversed motor direction or IMU yaw offset; check "
        "drives.*_direction and the IMU mounting"),
    "WEIGHT_NORM": CodeHelp(
        "the network's weight norm ||W||_F exceeded limits.weight_norm_max",
        "adaptation ran away: lower the learning rate (gains adapt_gain), check the robot "
        "parameters (mass, inertia) in the configuration, then slipctl reset (weights kept) "
        "or load a known-good weights file"),
    "CONTROLLER_REJECTED_INPUT": CodeHelp(
        "the controller step refused its input (non-finite or out of range)",
        "a bug or a corrupted estimate: keep the flight record and the log and report it"),
    "OVERRUN_STREAK": CodeHelp(
        "loop.overrun_streak_limit consecutive control deadlines missed",
        "the machine cannot keep the rate: give the loop SCHED_FIFO and a core of its own "
        "(loop.cpu_affinity, isolcpus), check slipctl status for denied real-time settings, "
        "or lower loop.rate_hz"),
    "LOOP_STALL": CodeHelp(
        "one control period took longer than loop.stall_fault_s while driving",
        "something stopped the loop thread (swap, a page fault storm, a higher-priority "
        "task, a VM pause): check lock_memory and realtime settings in slipctl status and "
        "the machine's load"),
    "LOOP_DIED": CodeHelp(
        "the control loop thread ended with an exception",
        "a bug: keep the journal (journalctl -u slipd) and the flight record and report it; "
        "systemd restarts the service"),
}

WARNING_HELP: dict[str, CodeHelp] = {
    "IMU_DEGRADED": CodeHelp(
        "the IMU is stale and imu.on_stale = degrade: heading from odometry",
        "as IMU_STALE; the robot keeps driving with a heading that drifts with slip"),
}


def _codes() -> list[tuple[int, str, CodeHelp]]:
    rows = []
    for table, enum_ in ((FAULT_HELP, FaultCode), (WARNING_HELP, WarningCode)):
        for code in enum_:
            rows.append((int(code), code.name, table[code.name]))
    return rows


def missing_help() -> list[str]:
    """Codes without an entry here (empty when complete)."""
    names = [c.name for c in FaultCode if c.name not in FAULT_HELP]
    return names + [c.name for c in WarningCode if c.name not in WARNING_HELP]


def text_table() -> str:
    """Every code, its meaning and what to do, for a terminal."""
    out = []
    for code, name, h in _codes():
        kind = "warning" if code >= 100 else "fault"
        out.append(f"{code:3d}  {name} ({kind})\n     {h.meaning}\n     what to do: {h.action}")
    return "\n".join(out)


def markdown_table() -> str:
    """Every code as a Markdown table (docs/real-robot.md embeds it)."""
    lines = ["| code | name | meaning | what to do |", "|---:|---|---|---|"]
    for code, name, h in _codes():
        lines.append(f"| {code} | `{name}` | {h.meaning} | {h.action} |")
    return "\n".join(lines)


__all__ = ["FAULT_HELP", "WARNING_HELP", "CodeHelp", "markdown_table", "missing_help",
           "text_table"]
