"""The daemon's status as ROS 2 diagnostics (diagnostic_msgs/msg/DiagnosticArray).

One DiagnosticStatus per concern, named ``slipd: <concern>`` (what
rqt_robot_monitor and diagnostic_aggregator group by): state (with the fault
and its help line), drives, IMU, loop timing, traction (mu_hat and its
confidence per wheel, slip), and the bridge's own link to the daemon.
"""

from __future__ import annotations

import math
from typing import Any

OK, WARN, ERROR, STALE = 0, 1, 2, 3
_MOVING_FAULTY = {"fault", "estop", "fault_stop"}


def _kv(types: Any, values: dict[str, Any]) -> list[Any]:
    return [types.msg("diagnostic_msgs/msg/KeyValue", key=k, value=_text(v))
            for k, v in values.items()]


def _text(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return ", ".join(_text(x) for x in v)
    return "" if v is None else str(v)


def _bridge_status(types: Any, stats: Any, socket_path: str) -> Any:
    bridge = {"daemon_socket": socket_path, "connected": stats.connected,
              "reconnects": stats.reconnects, "disconnects": stats.disconnects,
              "last_error": stats.last_error, "cmd_vel_received": stats.cmd_vel_received,
              "cmd_vel_sent": stats.cmd_vel_sent, "cmd_vel_stale": stats.cmd_vel_stale,
              "cmd_vel_rejected": stats.cmd_vel_rejected,
              "last_rejection": stats.last_rejection, "fixes_sent": stats.fixes_sent,
              **{f"{k}_served": v for k, v in stats.services_served.items()},
              "cmd_vel_age_ms_p50": _pct(stats.cmd_vel_age_ms, 0.5),
              "cmd_vel_age_ms_p99": _pct(stats.cmd_vel_age_ms, 0.99),
              "cmd_vel_call_ms_p50": _pct(stats.cmd_vel_call_ms, 0.5),
              "cmd_vel_call_ms_p99": _pct(stats.cmd_vel_call_ms, 0.99)}
    if stats.connected:
        link = (f"connected to the daemon (reconnected {stats.reconnects} times)"
                if stats.reconnects else "connected to the daemon")
    else:
        link = f"no daemon at {socket_path}: {stats.last_error or 'not reached yet'}"
    return _status(types, OK if stats.connected else ERROR, "bridge", link, bridge)


def _pct(xs: Any, q: float) -> float | None:
    """The ``q`` quantile of ``xs`` (None when empty)."""
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, math.ceil(q * len(s)) - 1))] if s else None


def _status(types: Any, level: int, name: str, message: str, values: dict[str, Any]) -> Any:
    return types.msg("diagnostic_msgs/msg/DiagnosticStatus", level=level, name=f"slipd: {name}",
                     message=message, hardware_id="slipd", values=_kv(types, values))


def fault_help_line(fault: dict[str, Any] | None) -> str:
    """What to do about ``fault`` (slipd.fault_help), one line."""
    if not fault:
        return ""
    from slipd.fault_help import FAULT_HELP

    h = FAULT_HELP.get(str(fault.get("name", "")))
    return h.action if h is not None else ""


def diagnostic_array(types: Any, s: dict[str, Any] | None, stats: Any | None, header: Any,
                     socket_path: str = "") -> Any:
    """``s`` a daemon status (None: unreachable); ``stats`` the bridge's
    (slipd.ros2.bridge.BridgeStats), None where there is no bridge (a recording)."""
    out = []
    if stats is not None:
        out.append(_bridge_status(types, stats, socket_path))
    if s is None:
        out.append(_status(types, STALE, "state", "daemon unreachable", {}))
        return types.msg("diagnostic_msgs/msg/DiagnosticArray", header=header, status=out)
    state = str(s.get("state"))
    fault = s.get("fault")
    msg = state
    if fault:
        msg = f"{state}: fault {fault.get('code')} {fault.get('name')}: {fault.get('reason')}"
    level = ERROR if state in _MOVING_FAULTY else WARN if state == "stopping" else OK
    out.append(_status(types, level, "state", msg, {
        "state": state, "mode": s.get("mode"),
        "velocity_command_timed_out": s.get("velocity_command_timed_out"),
        "fault_code": None if not fault else fault.get("code"),
        "fault_help": fault_help_line(fault),
        "last_stop": None if not s.get("stop") else s["stop"].get("outcome"),
    }))
    drives = s.get("drives") or []
    bad = [d for d in drives if d.get("error") or d.get("errors")]
    dv: dict[str, Any] = {}
    for d in drives:
        n = d.get("name", "?")
        dv[f"{n}.status"] = d.get("status")
        dv[f"{n}.axis_state"] = d.get("axis_state_name")
        dv[f"{n}.errors"] = ", ".join(d.get("error_names") or []) or d.get("error") or "none"
        dv[f"{n}.heartbeat_age_s"] = d.get("heartbeat_age_s")
    health = s.get("health") or {}
    for k, v in health.items():
        if isinstance(v, (int, float, str, bool)) or v is None:
            dv[f"health.{k}"] = v
    out.append(_status(types, ERROR if bad else OK, "drives",
                       f"{len(bad)} of {len(drives)} drives report errors" if bad
                       else f"{len(drives)} drives without error", dv))
    imu = s.get("imu") or {}
    degraded = bool(imu.get("degraded"))
    out.append(_status(types, WARN if degraded or not imu.get("present") else OK, "imu",
                       "degraded: heading from odometry" if degraded else
                       ("IMU fresh" if imu.get("present") else "no IMU"),
                       {k: v for k, v in imu.items() if not isinstance(v, dict)}))
    lp = s.get("loop") or {}
    out.append(_status(types, OK if lp.get("alive", True) else ERROR, "loop",
                       f"{lp.get('rate_hz')} Hz, {lp.get('overruns', 0)} overruns",
                       {k: v for k, v in lp.items() if not isinstance(v, dict)}))
    tr = s.get("traction") or {}
    wh = s.get("wheels") or {}
    sliding = any(tr.get("sliding") or [])
    out.append(_status(types, WARN if sliding else OK, "traction",
                       "a wheel slides" if sliding else "grip", {
                           "mu_hat_left": (tr.get("mu_hat") or [None, None])[0],
                           "mu_hat_right": (tr.get("mu_hat") or [None, None])[1],
                           "confidence_left": (tr.get("confidence") or [None, None])[0],
                           "confidence_right": (tr.get("confidence") or [None, None])[1],
                           "sliding": tr.get("sliding"),
                           "slip_left": (wh.get("slip") or [None, None])[0],
                           "slip_right": (wh.get("slip") or [None, None])[1],
                           "slip_mean": wh.get("slip_mean"),
                       }))
    return types.msg("diagnostic_msgs/msg/DiagnosticArray", header=header, status=out)


__all__ = ["ERROR", "OK", "STALE", "WARN", "diagnostic_array", "fault_help_line"]
