"""The simulated twin of a lockstep hardware-in-the-loop run.

``slipd sim`` runs a named scenario with the scenario's own gains, network,
estimator parameters and ideal sensors (1 mm fixes every period). The
daemon in lockstep against the virtual robot (hil.lockstep) runs the same
floor and path with the daemon's configuration and the virtual robot's
sensors. :func:`daemon_scenario` gives the scenario the daemon's view, so
that ``slipd sim --daemon-config`` and a lockstep run of the same path give
the same figures (tests/supervisor/test_twin.py: time to goal within 1 %):

* gains, RBF layout and robot model from the configuration;
* the virtual robot's sensors (slipd.scenarios.virtual_robot_sensor_params:
  8192 CPR behind 20:1, IMU noise) and its position fixes (5 mm at 20 Hz);
* one period of measurement delay: in lockstep the torque a cycle computes
  acts from the robot's next step, where ``simulate_cycle`` applies it in
  the same step;
* the traction estimator's and the governor's parameters from the
  configuration (:func:`run_daemon_scenario`).
"""

from __future__ import annotations

import dataclasses

from slipd.config import Config
from slipd.scenarios import Scenario, build
from slipd.simulation import SimResult, run_cycle

__all__ = ["VIRTUAL_ROBOT_FIX_NOISE_M", "VIRTUAL_ROBOT_FIX_RATE_HZ", "daemon_scenario",
           "run_daemon_scenario"]

# hil.robot.VirtualRobot's defaults.
VIRTUAL_ROBOT_FIX_NOISE_M = 0.005
VIRTUAL_ROBOT_FIX_RATE_HZ = 20.0
_LOCKSTEP_DELAY_STEPS = 1


def daemon_scenario(scenario: Scenario | str, cfg: Config) -> Scenario:
    """``scenario`` as the daemon in lockstep against the virtual robot sees
    it (see the module docstring)."""
    from slipd.scenarios import virtual_robot_sensor_params

    sc = build(scenario) if isinstance(scenario, str) else scenario
    if abs(sc.dt_s * cfg.loop.rate_hz - 1.0) > 1e-9:
        raise ValueError(f"scenario {sc.name!r} runs at {1.0 / sc.dt_s:g} Hz and the daemon's "
                         f"loop at {cfg.loop.rate_hz:g} Hz")
    s = virtual_robot_sensor_params()
    s.position_noise_m = VIRTUAL_ROBOT_FIX_NOISE_M
    s.position_period_steps = max(1, round(cfg.loop.rate_hz / VIRTUAL_ROBOT_FIX_RATE_HZ))
    s.delay_steps = _LOCKSTEP_DELAY_STEPS
    s.seed = sc.sensors.seed
    return dataclasses.replace(sc, gains=cfg.gains(), layout=cfg.rbf_layout(),
                               robot=cfg.robot_params(), sensors=s)


def run_daemon_scenario(scenario: Scenario | str, cfg: Config,
                        governor: bool | None = None) -> SimResult:
    """Simulate ``scenario`` with the daemon's configuration: its controller
    kind, traction estimator and governor parameters, ``[governor] enabled``
    unless ``governor`` says otherwise."""
    sc = daemon_scenario(scenario, cfg)
    on = cfg.governor.enabled if governor is None else governor
    return run_cycle(sc, cfg.controller.kind, on, estimator_params=cfg.traction_params(),
                     governor_params=cfg.governor_params(),
                     compensation=cfg.compensation_params())
