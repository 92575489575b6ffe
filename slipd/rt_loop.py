"""The settings of the core's real-time loop (``slipd._core.RtLoop``) and its
Cycle from a daemon :class:`~slipd.config.Config`, so that the C++ period and
the Python :class:`slipd.loop.ControlLoop` run on one configuration.

``RtLoop`` does for two ODrive axes what ControlLoop's period does: the
drive link's feedback, the input judgements with slipd.safety.FaultCode
numbers, the reference (velocity generator, an ungoverned plan's grid, the
plan's governor), the stop categories, the arming phase and one ring row per
period. It is not yet the daemon's loop: tests/core/test_rt_loop_parity.py
steps both on the same virtual robot's frames and compares their torques.
"""

from __future__ import annotations

import math
from typing import Any

from slipd._core import Controller, RtLoopParams
from slipd._core import CycleParams as _CycleParams
from slipd.config import Config

__all__ = ["cycle_params", "rt_loop_params"]


def cycle_params(cfg: Config, controller: Controller) -> _CycleParams:
    """The Cycle's limits for the loop of ``cfg`` ([limits], [loop],
    [compensation]; the torque limit from the controller's gains)."""
    lim = cfg.limits
    dt_s = 1.0 / cfg.loop.rate_hz
    p = _CycleParams()
    p.tau_max_nm = controller.gains.tau_max
    p.torque_rate_max_nm_per_s = lim.torque_rate_max_nm_per_s
    p.nominal_dt_s = dt_s
    p.traction_every = max(1, int(round(cfg.loop.rate_hz / 500.0)))
    p.tracking_error_max_m = lim.tracking_error_max_m
    p.heading_error_max_rad = lim.heading_error_max_rad
    p.weight_norm_max = lim.weight_norm_max
    p.dt_max_s = 20.0 * dt_s  # the loop bounds a period to 10 nominal ones
    p.compensation = cfg.compensation_params()  # [compensation] (off by default)
    return p


def rt_loop_params(cfg: Config, supervisor_timeout_s: float = 0.5,
                   **overrides: Any) -> RtLoopParams:
    """RtLoopParams for the loop of ``cfg``: its period, real-time settings,
    the [drives], [imu], [estimation] and [loop] judgements, the [limits]
    velocity generator and at-rest test, the [governor] braking share and
    [stop]. ``supervisor_timeout_s`` [s]: no beat for this long brings a
    category 1 stop (0: off). ``overrides``: RtLoopParams fields set last."""
    if not (math.isfinite(supervisor_timeout_s) and supervisor_timeout_s >= 0):
        raise ValueError(f"supervisor_timeout_s={supervisor_timeout_s!r} must be finite and >= 0")
    lp, d, imu, est = cfg.loop, cfg.drives, cfg.imu, cfg.estimation
    lim, gov, st = cfg.limits, cfg.governor, cfg.stop
    p = RtLoopParams()
    p.period_s = 1.0 / lp.rate_hz
    p.spin_s = lp.spin_us * 1e-6
    p.realtime_priority = lp.realtime_priority
    p.cpu_mask = sum(1 << c for c in set(lp.cpu_affinity))
    p.lock_memory = lp.lock_memory
    p.supervisor_timeout_s = float(supervisor_timeout_s)
    p.heartbeat_timeout_s = d.heartbeat_timeout_s
    p.encoder_timeout_s = d.encoder_timeout_s
    p.arm_settle_s = d.arm_settle_s
    p.arm_timeout_s = d.arm_timeout_s
    p.imu_stale_timeout_s = imu.stale_timeout_s
    p.imu_fault_on_stale = imu.on_stale == "fault"
    p.fix_timeout_s = est.fix_timeout_s
    p.fix_max_age_s = est.fix_max_age_s
    p.overrun_streak_limit = lp.overrun_streak_limit
    p.stall_fault_s = lp.stall_fault_s
    p.a_max_mps2 = lim.a_max_mps2
    p.d_max_mps2 = lim.d_max_mps2
    p.dw_max_radps2 = lim.dw_max_radps2
    p.stop_settle_s = lim.stop_settle_s
    p.stop_body_speed_max_mps = lim.stop_body_speed_max_mps
    p.governor_enabled = gov.enabled
    p.brake_margin = gov.brake_margin
    p.driven_load_share = gov.driven_load_share
    p.decel_min_mps2 = st.decel_min_mps2
    p.decel_max_mps2 = st.decel_max_mps2
    p.max_duration_s = st.max_duration_s
    p.divergence_m = st.divergence_m
    p.operator_coasts = st.operator == 0
    cats = st.categories()
    p.category_imu = cats["imu"]
    p.category_fixes = cats["fixes"]
    p.category_tracking = cats["tracking"]
    p.category_weights = cats["weights"]
    p.category_overrun = cats["overrun"]
    for name, value in overrides.items():
        if not hasattr(p, name):
            raise ValueError(f"RtLoopParams has no field {name!r}")
        setattr(p, name, value)
    return p
