"""Run a scenario through the C++ closed-loop simulator and score it:
:func:`run` (controller, plant and sensors: ``simulate``) and
:func:`run_cycle` (the daemon's whole period, ``slipd_core.Cycle``: state
estimator, traction estimator, governor or the planned rows, controller,
torque limiter; ``simulate_cycle``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

import slipd_core as _core
from slipd.metrics import tracking_metrics
from slipd.scenarios import Scenario
from slipd.traction import TractionEstimatorParams
from slipd_core import HISTORY_COLUMNS, Controller, SensorModel, simulate

if TYPE_CHECKING:
    from slipd.governor import GovernorParams


@dataclass
class SimResult:
    scenario: str
    controller: str
    history: dict[str, np.ndarray]
    metrics: dict[str, float]


def make_controller(kind: str, scenario: Scenario) -> Controller:
    lay = scenario.layout
    return Controller(kind, scenario.robot, scenario.gains, lay.centres, lay.widths,
                      lay.input_scale)


def split_history(raw: np.ndarray) -> dict[str, np.ndarray]:
    """(N, HISTORY_WIDTH) -> {name: (N,) or (N, width)} views."""
    out: dict[str, np.ndarray] = {}
    for name, offset, width in HISTORY_COLUMNS:
        out[name] = raw[:, offset] if width == 1 else raw[:, offset:offset + width]
    return out


def run(scenario: Scenario, kind: str, controller: Controller | None = None) -> SimResult:
    ctrl = controller if controller is not None else make_controller(kind, scenario)
    plant = scenario.make_plant()
    sensors = SensorModel(scenario.sensors)
    raw = simulate(ctrl, plant, sensors, scenario.mode, scenario.reference, scenario.dt_s)
    hist = split_history(raw)
    if scenario.mode == "wheel":
        hist["ref_pose"] = integrate_wheel_reference(
            hist["nu_c"], scenario.robot.track_m, scenario.dt_s)
    return SimResult(scenario.name, kind, hist,
                     tracking_metrics(hist, scenario.dt_s, scenario.goal_xy_m))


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


def integrate_wheel_reference(nu_c: np.ndarray, track_m: float, dt_s: float) -> np.ndarray:
    """Pose of an ideal (non-slipping) robot driven at the wheel reference:
    the position reference implied by a wheel-speed reference."""
    v = 0.5 * (nu_c[:, 0] + nu_c[:, 1])
    w = (nu_c[:, 1] - nu_c[:, 0]) / track_m
    th = np.concatenate([[0.0], np.cumsum(w[:-1]) * dt_s])
    x = np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(th[:-1])) * dt_s])
    y = np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(th[:-1])) * dt_s])
    return np.stack([x, y, th], axis=1)


# The daemon's torque-rate limit ([limits] torque_rate_max_nm_per_s default).
SIM_TORQUE_RATE_MAX_NM_PER_S = 400.0


def split_rows(raw: np.ndarray, columns: list[tuple[str, int, int]]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for name, offset, width in columns:
        out[name] = raw[:, offset] if width == 1 else raw[:, offset:offset + width]
    return out


def compensation_for(scenario: Scenario, enabled: bool = True) -> _core.CompensationParams:
    """The daemon's default [compensation] (integral action, velocity limit,
    slip correction; csrc/include/core/slipd/compensation.hpp) for ``scenario``:
    the velocity limit at its trajectory's v_max."""
    from slipd import config

    traj = scenario.trajectory
    v_max = traj.profile.limits.v_max if traj is not None else 1.0
    cfg = config.from_dict({"compensation": {"enabled": enabled},
                            "limits": {"v_max_mps": v_max}}, source="<defaults>")
    return cfg.compensation_params()


def make_cycle(scenario: Scenario, controller: Controller,
               estimator_params: TractionEstimatorParams | _core.TractionEstimatorParams,
               compensation: _core.CompensationParams | None = None,
               ) -> _core.Cycle:
    """A Cycle as the daemon builds it, for a simulated run: the scenario's
    torque limit, the default torque-rate limit, traction every 2 ms, the
    state estimator at its defaults started at the plant's pose, the
    kinematic compensation ``compensation`` (default: off). The loop's
    fault checks are set out of reach (a simulation records, it does not
    fault)."""
    from slipd.config import EstimationConfig
    from slipd.estimation import CoreEstimator
    from slipd.traction import core_params

    r = scenario.robot
    dt = scenario.dt_s
    est = CoreEstimator(EstimationConfig(), r.wheel_radius_m, r.track_m)
    plant = scenario.make_plant()
    x, y, th = (float(v) for v in plant.state.pose)
    est.reset(x, y, th)
    p = _core.CycleParams()
    p.tau_max_nm = controller.gains.tau_max
    p.torque_rate_max_nm_per_s = SIM_TORQUE_RATE_MAX_NM_PER_S
    p.nominal_dt_s = dt
    p.traction_every = max(1, int(round(1.0 / (500.0 * dt))))
    p.tracking_error_max_m = 1e6
    p.heading_error_max_rad = 10.0
    p.weight_norm_max = math.inf
    p.dt_max_s = 10.0 * dt
    if compensation is not None:
        p.compensation = compensation
    return _core.Cycle(controller, est, core_params(estimator_params), p)


def run_cycle(
    scenario: Scenario,
    kind: str = "nn",
    governor: bool = True,
    estimator_params: TractionEstimatorParams | _core.TractionEstimatorParams | None = None,
    governor_params: GovernorParams | None = None,
    duration_s: float | None = None,
    cycle: _core.Cycle | None = None,
    compensation: _core.CompensationParams | None = None,
) -> SimResult:
    """``scenario`` (pose mode, with a trajectory) through the daemon's period
    in C++ (``simulate_cycle``): governed by ``slipd.governor.CoreGovernor``
    or replaying the planned rows (the last one held past the end). Lasts
    ``duration_s`` (default: the planned reference's length). ``compensation``:
    the kinematic loop's slip compensation (default off; see
    :func:`compensation_for`).

    History keys: the plant's (``PLANT_COLUMNS``: t, pose, pose_meas, body,
    nu, slip, mu_available, contact_force), the Cycle's (``CYCLE_COLUMNS``:
    pose_est, nu_meas, ref, nu_c, tau, g_hat, mu_hat, mu_confidence, mu_obs,
    sliding, time_scale, lead, s_ref, s_robot, status, ...) and ref_pose,
    ref_v. Metrics: tracking and path figures, mu_hat_final."""
    from slipd.governor import CoreGovernor

    if scenario.mode != "pose" or scenario.trajectory is None:
        raise ValueError(f"scenario {scenario.name!r} has no pose trajectory to govern")
    dt = scenario.dt_s
    planned = scenario.reference
    n = planned.shape[0] if duration_s is None else int(round(duration_s / dt))
    ctrl = make_controller(kind, scenario)
    cyc = cycle if cycle is not None else make_cycle(
        scenario, ctrl, estimator_params or estimator_params_for(scenario), compensation)
    plant = scenario.make_plant()
    sensors = SensorModel(scenario.sensors)
    ref = None
    if governor:
        gov = CoreGovernor(scenario.trajectory, dt, governor_params)
        cyc.set_governor(gov.core)
    else:
        ref = planned[np.minimum(np.arange(n), planned.shape[0] - 1)]
    fix_sigma = max(scenario.sensors.position_noise_m, 1e-3)
    prow, crow, steps = _core.simulate_cycle(cyc, plant, sensors, ref, n, dt, fix_sigma)
    hist = split_rows(prow[:steps], _core.PLANT_COLUMNS)
    for name, values in split_rows(crow[:steps], _core.CYCLE_COLUMNS).items():
        if name != "t":
            hist[name] = values
    hist["ref_pose"] = hist["ref"][:, :3]
    hist["ref_v"] = hist["ref"][:, 3]
    metrics = tracking_metrics(hist, dt, scenario.goal_xy_m, path_polyline(scenario))
    metrics["mu_hat_final"] = float(np.min(hist["mu_hat"][-1]))
    label = f"{kind}+governor" if governor else kind
    if compensation is not None and compensation.enabled:
        label += "+comp"
    return SimResult(scenario.name, label, hist, metrics)
