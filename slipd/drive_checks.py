"""What a drive's configuration must be for slipd's loop, and why.

One table of checks, used by ``slipd drives`` (which reads the values over
SDO, prints what is wrong and, with ``--apply``, writes the fixes) and by
the daemon when it arms (which refuses a drive that would not protect
itself: no watchdog). :func:`check_values` takes the endpoint values read
from one drive and the daemon's configuration and returns one
:class:`Finding` per check; nothing here touches a bus.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from slipd.config import Config

WATCHDOG_ENABLE = "axis0.config.enable_watchdog"
WATCHDOG_TIMEOUT = "axis0.config.watchdog_timeout"
CONTROL_MODE = "axis0.controller.config.control_mode"
INPUT_MODE = "axis0.controller.config.input_mode"
TORQUE_CONSTANT = "axis0.config.motor.torque_constant"
VEL_LIMIT = "axis0.controller.config.vel_limit"
CURRENT_LIMIT = "axis0.config.motor.current_soft_max"
ENCODER_RATE = "axis0.config.can.encoder_msg_rate_ms"
HEARTBEAT_RATE = "axis0.config.can.heartbeat_msg_rate_ms"
CAN_BITRATE = "can.config.baud_rate"

# Read from every drive, in table order.
CHECKED_PATHS: tuple[str, ...] = (
    WATCHDOG_ENABLE, WATCHDOG_TIMEOUT, CONTROL_MODE, INPUT_MODE, TORQUE_CONSTANT, VEL_LIMIT,
    CURRENT_LIMIT, ENCODER_RATE, HEARTBEAT_RATE, CAN_BITRATE,
)
# What the daemon must have read before it arms: the watchdog. Disabled, it
# refuses to arm (the drive would not stop by itself); every other check is
# a warning there.
ARM_PATHS: tuple[str, ...] = (WATCHDOG_ENABLE, WATCHDOG_TIMEOUT)

TORQUE_CONTROL = 1  # ODrive ControlMode.TORQUE_CONTROL
PASSTHROUGH = 1  # ODrive InputMode.PASSTHROUGH
MATCH_REL = 0.01  # a configured value matches within 1 %
VEL_LIMIT_MARGIN = 1.2  # vel_limit at least 20 % above the fastest motor speed slipd asks
WATCHDOG_MIN_PERIODS = 5  # the config's own floor (config.py): jitter must not trip it


@dataclass(frozen=True)
class Finding:
    """One check on one drive. ``ok`` False with ``fix`` None: wrong, but
    ``--apply`` does not change it (``why`` says what to do)."""

    path: str
    value: Any
    ok: bool
    want: str
    why: str
    fix: Any = None

    @property
    def fixable(self) -> bool:
        return not self.ok and self.fix is not None


def _close(a: float, b: float) -> bool:
    return math.isfinite(a) and abs(a - b) <= MATCH_REL * abs(b)


def fastest_motor_speed_rev_s(cfg: Config) -> float:
    """The fastest a motor turns at slipd's limits: a wheel at v_max plus
    the yaw rate's share, through the gear [motor rev/s]."""
    lim, r = cfg.limits, cfg.robot
    rim = lim.v_max_mps + lim.w_max_radps * r.track_m / 2.0
    return rim / (2.0 * math.pi * r.wheel_radius_m) * r.gear_ratio


def check_values(values: Mapping[str, Any], cfg: Config) -> list[Finding]:
    """One Finding per path of CHECKED_PATHS present in ``values``."""
    d, period_s = cfg.drives, 1.0 / cfg.loop.rate_hz
    out: list[Finding] = []

    def add(path: str, ok: bool, want: str, why: str, fix: Any = None) -> None:
        if path in values:
            out.append(Finding(path, values[path], bool(ok), want, why, fix))

    add(WATCHDOG_ENABLE, values.get(WATCHDOG_ENABLE) is True, "True",
        "without it a drive keeps its last torque when slipd or the bus stops", True)
    t = values.get(WATCHDOG_TIMEOUT)
    lo, hi = WATCHDOG_MIN_PERIODS * period_s, d.watchdog_timeout_s
    # (float32 on the drive: 0.1 reads back as 0.10000000149)
    add(WATCHDOG_TIMEOUT, isinstance(t, float) and lo * (1 - 1e-6) <= t <= hi * (1 + 1e-6),
        f"{lo:g}..{hi:g} s",
        f"at least {WATCHDOG_MIN_PERIODS} loop periods (jitter), at most "
        "drives.watchdog_timeout_s (how long the robot may run unattended)", hi)
    add(CONTROL_MODE, values.get(CONTROL_MODE) == TORQUE_CONTROL, "1 (TORQUE_CONTROL)",
        "slipd commands torque; it selects torque mode when it arms, saved the drive also "
        "boots in it (armed by another tool it chases no setpoint)", TORQUE_CONTROL)
    add(INPUT_MODE, values.get(INPUT_MODE) == PASSTHROUGH, "1 (PASSTHROUGH)",
        "a ramp or filter would delay the loop's torque", PASSTHROUGH)
    kt = values.get(TORQUE_CONSTANT)
    if d.torque_constant_nm_a > 0:
        add(TORQUE_CONSTANT, isinstance(kt, float) and _close(kt, d.torque_constant_nm_a),
            f"{d.torque_constant_nm_a:g} N m/A (drives.torque_constant_nm_a)",
            "the drive turns slipd's torque into current with it: a wrong one scales "
            "every torque", d.torque_constant_nm_a)
    else:
        add(TORQUE_CONSTANT, True, "any (drives.torque_constant_nm_a = 0: not checked)",
            "set drives.torque_constant_nm_a (8.27 / motor KV) to check it")
    vel = values.get(VEL_LIMIT)
    need = fastest_motor_speed_rev_s(cfg) * VEL_LIMIT_MARGIN
    if d.velocity_limit_motor_rev_s > 0:
        want_vel = d.velocity_limit_motor_rev_s
        add(VEL_LIMIT, isinstance(vel, float) and _close(vel, want_vel),
            f"{want_vel:g} rev/s (drives.velocity_limit_motor_rev_s)",
            "slipd sends it at arming; the saved value protects before that", want_vel)
    else:
        add(VEL_LIMIT, isinstance(vel, float) and vel >= need, f">= {need:.3g} rev/s",
            "in torque mode the drive cuts torque above vel_limit: below the fastest "
            f"motor speed at limits.v_max_mps (+{VEL_LIMIT_MARGIN - 1:.0%}) the robot "
            "cannot reach it", round(need, 3))
    cur = values.get(CURRENT_LIMIT)
    if d.current_limit_a > 0:
        add(CURRENT_LIMIT, isinstance(cur, float) and _close(cur, d.current_limit_a),
            f"{d.current_limit_a:g} A (drives.current_limit_a)",
            "slipd sends it at arming; the saved value protects before that", d.current_limit_a)
    else:
        tau_max = float(cfg.gains().tau_max)
        k = d.torque_constant_nm_a if d.torque_constant_nm_a > 0 else kt
        if isinstance(k, float) and k > 0:
            need_a = tau_max / cfg.robot.gear_ratio / k
            add(CURRENT_LIMIT, isinstance(cur, float) and cur >= need_a, f">= {need_a:.3g} A",
                f"the controller may ask {tau_max:g} N m per wheel (gains tau_max); a lower "
                "limit clips it silently (raise it with odrivetool within the motor's rating)")
        else:
            add(CURRENT_LIMIT, True, "any", "no torque constant to check it against")
    enc_want = max(1, int(round(1000.0 * period_s)))
    enc_max = max(1.0, 2000.0 * period_s)
    enc = values.get(ENCODER_RATE)
    add(ENCODER_RATE, isinstance(enc, int) and 0 < enc <= enc_max, f"1..{enc_max:g} ms",
        "the loop uses the newest estimate each cycle: older than 2 periods adds delay, "
        "0 sends none", enc_want)
    hb_max = 1000.0 * d.heartbeat_timeout_s / 3.0
    hb = values.get(HEARTBEAT_RATE)
    add(HEARTBEAT_RATE, isinstance(hb, int) and 0 < hb <= hb_max, f"1..{hb_max:.0f} ms",
        "three heartbeats per drives.heartbeat_timeout_s: one lost frame is no fault",
        int(min(100.0, hb_max)))
    bitrate = cfg.can.bitrate
    rate = values.get(CAN_BITRATE)
    if bitrate:
        add(CAN_BITRATE, rate == bitrate, f"{bitrate} bit/s (can.bitrate)",
            "the saved bitrate applies at the next boot: a drive at another bitrate is not "
            "heard (set it with odrivetool; slipd drives does not change it)")
    else:
        add(CAN_BITRATE, True, "any (can.bitrate not set)", "the bus's bitrate is the "
            "interface's")
    return out


def arm_findings(values: Mapping[str, Any], cfg: Config) -> tuple[list[Finding], list[Finding]]:
    """``(blockers, warnings)``: a disabled watchdog stops the daemon from
    arming; every other wrong finding is warned about."""
    wrong = [f for f in check_values(values, cfg) if not f.ok]
    return ([f for f in wrong if f.path == WATCHDOG_ENABLE],
            [f for f in wrong if f.path != WATCHDOG_ENABLE])


def format_value(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


__all__ = ["ARM_PATHS", "CHECKED_PATHS", "Finding", "arm_findings", "check_values",
           "fastest_motor_speed_rev_s", "format_value"]
