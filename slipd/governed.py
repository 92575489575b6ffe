"""Governed runs and the traction helpers around them.

:func:`run` is :func:`slipd.simulation.run_cycle`: the daemon's period
(``slipd_core.Cycle``: state estimator, traction estimator, the reference
governor or the planned rows, controller, torque limiter) between the sensor
models and the plant, all in C++. With ``governor=False`` the planned
reference is replayed unchanged (the estimators still run, so ``mu_hat`` is
reported either way). Also here: a causal replay of the traction estimator
(the core's) over a recorded history, and the floor's minimum time to goal.
"""

from __future__ import annotations

import math

import numpy as np

from slipd.governor import GovernorParams
from slipd.scenarios import Scenario
from slipd.simulation import SimResult, run_cycle
from slipd.traction import CoreTractionEstimator, TractionEstimatorParams

__all__ = ["minimum_time_to_goal_s", "replay_estimator", "run"]


def run(
    scenario: Scenario,
    kind: str = "nn",
    governor: bool = True,
    estimator_params: TractionEstimatorParams | None = None,
    governor_params: GovernorParams | None = None,
    duration_s: float | None = None,
) -> SimResult:
    """``scenario`` through the daemon's whole period in C++
    (:func:`slipd.simulation.run_cycle`: state estimator, traction estimator,
    governor or the planned rows, controller, torque limiter)."""
    return run_cycle(scenario, kind, governor, estimator_params, governor_params, duration_s)


def replay_estimator(
    hist: dict[str, np.ndarray], dt_s: float, params: TractionEstimatorParams
) -> np.ndarray:
    """Run the traction estimator (:class:`~slipd.traction.CoreTractionEstimator`,
    the core's) causally over a recorded C++ history (measured rim speeds,
    position fix and yaw, applied torque; the yaw rate is the recorded yaw
    differenced over 50 ms). Returns (N, 2) mu_hat."""
    update = CoreTractionEstimator(params).core.update_scalars
    r = params.wheel_radius_m
    om = hist["nu_meas"] / r
    pm = hist["pose_meas"]
    # The history has no IMU rate: difference the recorded yaw over a window
    # (the yaw noise differenced per step would swamp the contact speeds).
    yaw = np.unwrap(pm[:, 2])
    lag = max(1, int(round(0.05 / dt_s)))
    rate = np.zeros_like(yaw)
    rate[lag:] = (yaw[lag:] - yaw[:-lag]) / (lag * dt_s)
    tau = hist["tau"]
    out = np.empty((om.shape[0], 2))
    tl = tr = 0.0
    for k in range(om.shape[0]):
        out[k, 0], out[k, 1], _, _, _ = update(
            dt_s, tl, tr, float(om[k, 0]), float(om[k, 1]), float(pm[k, 0]), float(pm[k, 1]),
            float(pm[k, 2]), float(rate[k]))
        tl, tr = float(tau[k, 0]), float(tau[k, 1])
    return out


def minimum_time_to_goal_s(
    mu_peak: float,
    length_m: float,
    v_max_mps: float,
    mass_kg: float = 69.263,
    driven_load_share: float = 0.8,
    gravity_mps2: float = 9.80665,
    body_drag_ns_per_m: float = 2.0,
) -> float:
    """Shortest rest-to-rest time over a straight ``length_m`` the floor allows:
    bang-bang with the full friction force ``mu_peak * load_share * m * g``
    against (accelerating) or with (braking) the body drag, capped at
    ``v_max_mps``. Integrated forward (accelerate/cruise) and backward (brake)
    in arc length; the profile is the pointwise minimum."""
    f_max = mu_peak * driven_load_share * mass_kg * gravity_mps2
    n = int(math.ceil(length_m / 1e-4))
    ds = length_m / n
    # Speed reachable accelerating from 0, and speed from which one can stop.
    fwd = np.empty(n + 1)
    bwd = np.empty(n + 1)
    fwd[0] = bwd[n] = 0.0
    for i in range(n):
        v = fwd[i]
        a = (f_max - body_drag_ns_per_m * v) / mass_kg
        fwd[i + 1] = min(math.sqrt(max(v * v + 2.0 * a * ds, 0.0)), v_max_mps)
    for i in range(n, 0, -1):
        v = bwd[i]
        a = (f_max + body_drag_ns_per_m * v) / mass_kg
        bwd[i - 1] = min(math.sqrt(v * v + 2.0 * a * ds), v_max_mps)
    v = np.minimum(fwd, bwd)
    vm = 0.5 * (v[1:] + v[:-1])
    return float(np.sum(ds / np.maximum(vm, 1e-9)))
