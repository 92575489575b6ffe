"""Tracking figures of a simulated or recorded run (SI units)."""

from __future__ import annotations

import numpy as np

METRIC_NAMES = (
    "rms_wheel_speed_error",
    "max_wheel_speed_error",
    "rms_position_error",
    "max_position_error",
    "rms_heading_error",
    "rms_torque",
    "torque_total_variation",
    "final_weight_norm",
)
METRIC_UNITS = {
    "rms_wheel_speed_error": "m/s",
    "max_wheel_speed_error": "m/s",
    "rms_position_error": "m",
    "max_position_error": "m",
    "rms_heading_error": "rad",
    "rms_torque": "N m",
    "torque_total_variation": "N m",
    "final_weight_norm": "-",
    "final_position_error": "m",
}


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def tracking_metrics(
    h: dict[str, np.ndarray], dt_s: float, goal_xy_m: tuple[float, float] | None = None
) -> dict[str, float]:
    """Wheel-speed error uses the true rim speeds; position and heading errors
    compare the true pose with the reference pose."""
    speed_err = h["nu_c"] - h["nu"]
    pos_err = np.hypot(h["pose"][:, 0] - h["ref_pose"][:, 0], h["pose"][:, 1] - h["ref_pose"][:, 1])
    head_err = _wrap(h["ref_pose"][:, 2] - h["pose"][:, 2])
    tau = h["tau"]
    out = {
        "rms_wheel_speed_error": float(np.sqrt(np.mean(speed_err**2))),
        "max_wheel_speed_error": float(np.max(np.abs(speed_err))),
        "rms_position_error": float(np.sqrt(np.mean(pos_err**2))),
        "max_position_error": float(np.max(pos_err)),
        "rms_heading_error": float(np.sqrt(np.mean(head_err**2))),
        "rms_torque": float(np.sqrt(np.mean(tau**2))),
        "torque_total_variation": float(np.sum(np.abs(np.diff(tau, axis=0)))),
        "final_weight_norm": float(h["weight_norm"][-1]),
    }
    if goal_xy_m is not None:
        out["final_position_error"] = float(
            np.hypot(h["pose"][-1, 0] - goal_xy_m[0], h["pose"][-1, 1] - goal_xy_m[1]))
    return out
