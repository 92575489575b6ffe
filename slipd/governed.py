"""Closed loop stepped from Python with the traction estimator and, optionally,
the reference governor in it: sensors.measure -> estimator -> governor ->
controller.step -> plant.step, once per control period.

The governor changes the reference online from feedback, so the whole-run C++
:func:`slipd.simulate` cannot be used; a 10 s run takes well under a second.
With ``governor=False`` the planned reference is replayed unchanged (the
estimator still runs, so ``mu_hat`` is reported either way).
"""

from __future__ import annotations

import math

import numpy as np

from slipd._core import SensorModel
from slipd.governor import CoreGovernor, GovernorParams
from slipd.metrics import tracking_metrics
from slipd.scenarios import Scenario
from slipd.simulation import SimResult, make_controller
from slipd.traction import TractionEstimate, TractionEstimator, TractionEstimatorParams

__all__ = ["estimator_params_for", "minimum_time_to_goal_s", "path_polyline", "replay_estimator",
           "run"]

# Recorded columns: name -> width.
_COLUMNS = (
    ("t", 1), ("pose", 3), ("pose_meas", 3), ("ref_pose", 3), ("body", 2), ("nu", 2),
    ("nu_meas", 2), ("nu_c", 2), ("dnu_c", 2), ("tau", 2), ("weight_norm", 1), ("slip", 2),
    ("saturated", 2), ("mu_available", 2), ("contact_force", 2), ("mu_hat", 2),
    ("mu_confidence", 2), ("mu_obs", 2), ("sliding", 2), ("ref_v", 1), ("time_scale", 1),
    ("lead", 1), ("s_ref", 1), ("s_robot", 1),
)


def estimator_params_for(scenario: Scenario, **overrides: float) -> TractionEstimatorParams:
    """Estimator model from what the controller is told about the robot."""
    r = scenario.robot
    kw: dict[str, float] = {
        "wheel_radius_m": r.wheel_radius_m,
        "track_m": r.track_m,
        "mass_kg": r.mass_kg,
        "yaw_inertia_kg_m2": r.yaw_inertia_kg_m2,
        "wheel_inertia_kg_m2": r.wheel_inertia_kg_m2,
    }
    kw.update(overrides)
    return TractionEstimatorParams(**kw)


def path_polyline(scenario: Scenario, spacing_m: float = 0.01) -> np.ndarray | None:
    """(M, 2) points of the scenario's path, or None without a trajectory."""
    traj = scenario.trajectory
    if traj is None:
        return None
    n = max(2, int(math.ceil(traj.path.length_m / spacing_m)) + 1)
    x, y, _, _, _ = traj.path.evaluate(np.linspace(0.0, traj.path.length_m, n))
    return np.stack([np.asarray(x), np.asarray(y)], axis=1)


def run(
    scenario: Scenario,
    kind: str = "nn",
    governor: bool = True,
    estimator_params: TractionEstimatorParams | None = None,
    governor_params: GovernorParams | None = None,
    duration_s: float | None = None,
) -> SimResult:
    """Run ``scenario`` (pose mode, with a trajectory) through the Python loop.

    The run lasts ``duration_s`` (default: the scenario's reference length).
    History keys are those of :func:`slipd.simulation.run` that the metrics
    use plus ``mu_hat``, ``mu_confidence``, ``mu_obs``, ``sliding``,
    ``time_scale``, ``lead``, ``s_ref``, ``s_robot``.
    """
    if scenario.mode != "pose" or scenario.trajectory is None:
        raise ValueError(f"scenario {scenario.name!r} has no pose trajectory to govern")
    dt = scenario.dt_s
    n = scenario.reference.shape[0] if duration_s is None else int(round(duration_s / dt))
    ctrl = make_controller(kind, scenario)
    plant = scenario.make_plant()
    sensors = SensorModel(scenario.sensors)
    sensors.reset(plant.state)
    est = TractionEstimator(estimator_params or estimator_params_for(scenario))
    # The daemon's governor (ReferenceGovernor's law in C++; the two agree to
    # rounding, tests/governor/test_governor_core.py).
    gov = CoreGovernor(scenario.trajectory, dt, governor_params) if governor else None
    radius = scenario.robot.wheel_radius_m
    planned = scenario.reference
    last_row = planned.shape[0] - 1
    tau_l = tau_r = 0.0
    rows: list[tuple[float, ...]] = []
    append = rows.append
    lam = 1.0
    lead = s_ref = s_rob = 0.0
    for k in range(n):
        st = plant.state
        m = sensors.measure(st, dt)
        om = m.wheel_speed_radps
        pos = m.position_m
        x_m, y_m, yaw = float(pos[0]), float(pos[1]), m.yaw_rad
        e: TractionEstimate = est.update(dt, tau_l, tau_r, float(om[0]), float(om[1]), x_m, y_m,
                                         yaw, m.yaw_rate_radps)
        if gov is not None:
            g = gov.update(dt, x_m, y_m, e.body_speed_mps, e.mu_hat_min, e.confidence_min)
            ref = g.ref
            lam, lead, s_ref, s_rob = g.time_scale, g.lead_m, g.s_ref_m, g.s_robot_m
        else:
            ref = planned[min(k, last_row)]
        nu_meas = (radius * float(om[0]), radius * float(om[1]))
        res = ctrl.step((x_m, y_m, yaw), nu_meas, ref, dt)
        tau = res.tau
        tau_l, tau_r = float(tau[0]), float(tau[1])
        pose, body, wo = st.pose, st.body, st.wheel_omega
        sl, mu_av, cf, nc, dnc = st.slip, st.mu_available, st.contact_force, res.nu_c, res.dnu_c
        sat = res.saturated
        append((
            st.t_s, pose[0], pose[1], pose[2], x_m, y_m, yaw, ref[0], ref[1], ref[2],
            body[0], body[1], radius * wo[0], radius * wo[1], nu_meas[0], nu_meas[1],
            nc[0], nc[1], dnc[0], dnc[1], tau_l, tau_r, res.weight_norm, sl[0], sl[1],
            float(sat[0]), float(sat[1]), mu_av[0], mu_av[1], cf[0], cf[1],
            e.mu_hat[0], e.mu_hat[1], e.confidence[0], e.confidence[1], e.mu_obs[0],
            e.mu_obs[1], float(e.sliding[0]), float(e.sliding[1]), ref[3], lam, lead, s_ref,
            s_rob,
        ))
        plant.step(tau, dt)
    raw = np.asarray(rows, dtype=float)
    hist: dict[str, np.ndarray] = {}
    off = 0
    for name, width in _COLUMNS:
        hist[name] = raw[:, off] if width == 1 else raw[:, off:off + width]
        off += width
    metrics = tracking_metrics(hist, dt, scenario.goal_xy_m, path_polyline(scenario))
    metrics["mu_hat_final"] = float(np.min(hist["mu_hat"][-1]))
    label = f"{kind}+governor" if governor else kind
    return SimResult(scenario.name, label, hist, metrics)


def replay_estimator(
    hist: dict[str, np.ndarray], dt_s: float, params: TractionEstimatorParams
) -> np.ndarray:
    """Run the estimator causally over a recorded C++ history (measured rim
    speeds, position fix and yaw, applied torque; the yaw rate is the
    recorded yaw differenced over 50 ms). Returns (N, 2) mu_hat."""
    est = TractionEstimator(params)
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
        e = est.update(dt_s, tl, tr, float(om[k, 0]), float(om[k, 1]), float(pm[k, 0]),
                       float(pm[k, 1]), float(pm[k, 2]), float(rate[k]))
        out[k, 0], out[k, 1] = e.mu_hat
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
