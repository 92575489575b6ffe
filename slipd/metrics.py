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
    "overshoot": "m",
    "max_path_error": "m",
    "time_to_goal": "s",
    "mu_hat_final": "-",
}
# Goal metrics (need the path): see path_metrics.
GOAL_METRIC_NAMES = ("overshoot", "max_path_error", "time_to_goal")
GOAL_TOLERANCE_M = 0.05
GOAL_SPEED_MPS = 0.05
# Below this, in both the rim and the contact speed, a slip ratio is 0/0: the
# plant's denominator floor, not the floor's grip.
SLIP_SPEED_FLOOR_MPS = 0.05


def max_slip(slip: np.ndarray, nu_mps: np.ndarray, u_mps: np.ndarray,
             floor_mps: float = SLIP_SPEED_FLOOR_MPS) -> float:
    """Largest |slip ratio| over the samples where the wheel's rim speed nu or
    its contact speed u exceeds ``floor_mps`` (max(|nu|, |u|) > floor); 0 if
    there are none. Arrays of one shape (samples, or samples x wheels)."""
    s = np.abs(np.asarray(slip, dtype=float))
    m = np.maximum(np.abs(np.asarray(nu_mps, dtype=float)), np.abs(np.asarray(u_mps, dtype=float)))
    moving = m > floor_mps
    return float(np.max(s[moving])) if np.any(moving) else 0.0


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def path_metrics(
    t_s: np.ndarray,
    xy_m: np.ndarray,
    speed_mps: np.ndarray,
    path_xy_m: np.ndarray,
    goal_tolerance_m: float = GOAL_TOLERANCE_M,
    goal_speed_mps: float = GOAL_SPEED_MPS,
) -> dict[str, float]:
    """Goal figures of a run along a path given as an (M, 2) polyline whose
    last point is the goal.

    * ``overshoot`` [m]: how far the robot got past the goal along the path's
      end tangent (0 if it never passed it).
    * ``max_path_error`` [m]: largest distance of the robot from the path (the
      geometric curve extended along its end tangents, so running past the
      goal counts as overshoot, not path error) -- not from the time-indexed
      reference.
    * ``time_to_goal`` [s]: first time the robot is within
      ``goal_tolerance_m`` of the goal while slower than ``goal_speed_mps``
      (NaN if it never is).
    """
    pts = np.asarray(path_xy_m, dtype=float)
    t0 = pts[1] - pts[0]
    t1 = pts[-1] - pts[-2]
    t0 /= np.hypot(*t0)
    t1 /= np.hypot(*t1)
    far = 1e3
    ext = np.vstack([pts[0] - far * t0, pts, pts[-1] + far * t1])
    a, b = ext[:-1], ext[1:]
    ab = b - a
    ab2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    xy = np.asarray(xy_m, dtype=float)
    dist = np.empty(xy.shape[0])
    seg = np.empty(xy.shape[0], dtype=int)
    chunk = max(1, 2_000_000 // ab.shape[0])
    for k in range(0, xy.shape[0], chunk):
        q = xy[k:k + chunk, None, :]
        u = np.clip(np.sum((q - a) * ab, axis=2) / ab2, 0.0, 1.0)
        d2 = np.sum((a + u[..., None] * ab - q) ** 2, axis=2)
        j = np.argmin(d2, axis=1)
        seg[k:k + chunk] = j
        dist[k:k + chunk] = np.sqrt(d2[np.arange(j.size), j])
    goal = pts[-1]
    past = seg == ab.shape[0] - 1
    along = (xy - goal) @ t1
    overshoot = float(max(0.0, np.max(along[past]))) if np.any(past) else 0.0
    at_goal = (np.hypot(xy[:, 0] - goal[0], xy[:, 1] - goal[1]) <= goal_tolerance_m) & (
        np.abs(speed_mps) < goal_speed_mps)
    idx = np.flatnonzero(at_goal)
    ttg = float(t_s[idx[0]]) if idx.size else float("nan")
    return {"overshoot": overshoot, "max_path_error": float(np.max(dist)), "time_to_goal": ttg}


def tracking_metrics(
    h: dict[str, np.ndarray],
    dt_s: float,
    goal_xy_m: tuple[float, float] | None = None,
    path_xy_m: np.ndarray | None = None,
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
    if path_xy_m is not None:
        out.update(path_metrics(h["t"], h["pose"][:, :2], h["body"][:, 0], path_xy_m))
    return out
