"""Run a scenario through the C++ closed-loop simulator and score it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slipd._core import HISTORY_COLUMNS, Controller, SensorModel, simulate
from slipd.metrics import tracking_metrics
from slipd.scenarios import Scenario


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


def integrate_wheel_reference(nu_c: np.ndarray, track_m: float, dt_s: float) -> np.ndarray:
    """Pose of an ideal (non-slipping) robot driven at the wheel reference:
    the position reference implied by a wheel-speed reference."""
    v = 0.5 * (nu_c[:, 0] + nu_c[:, 1])
    w = (nu_c[:, 1] - nu_c[:, 0]) / track_m
    th = np.concatenate([[0.0], np.cumsum(w[:-1]) * dt_s])
    x = np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(th[:-1])) * dt_s])
    y = np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(th[:-1])) * dt_s])
    return np.stack([x, y, th], axis=1)
