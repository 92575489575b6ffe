"""The settings of the core's real-time loop (``slipd_core.RtLoop``) and its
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

from slipd.config import Config
from slipd_core import Controller, RtLoopParams
from slipd_core import CycleParams as _CycleParams

__all__ = ["NOT_IN_RING", "cycle_params", "recorder_columns", "rt_loop_params"]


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
    from slipd.loop import _LEAVE_PLACE_M, _LEAVE_PLACE_RAD  # slipd.loop imports this module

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
    p.send_error_streak_limit = d.send_error_streak_limit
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
    p.leave_place_m = _LEAVE_PLACE_M
    p.leave_place_rad = _LEAVE_PLACE_RAD
    p.track_m = cfg.robot.track_m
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


# The flight recorder's fields (slipd.supervisor.RECORDED_FIELDS) by the
# ring column that carries them: a Cycle column (slipd_core.CYCLE_COLUMNS,
# name and offset within it) or one of the loop's own (RT_EXTRA_COLUMNS).
_FROM_CYCLE: dict[str, tuple[str, int]] = {
    "t_s": ("t", 0), "x_m": ("pose_est", 0), "y_m": ("pose_est", 1),
    "theta_rad": ("pose_est", 2), "v_mps": ("body_est", 0), "w_radps": ("body_est", 1),
    "nu_l_mps": ("nu_meas", 0), "nu_r_mps": ("nu_meas", 1), "ref_x_m": ("ref", 0),
    "ref_y_m": ("ref", 1), "ref_theta_rad": ("ref", 2), "ref_v_mps": ("ref", 3),
    "ref_w_radps": ("ref", 4), "x_e_m": ("pose_error", 0), "y_e_m": ("pose_error", 1),
    "th_e_rad": ("pose_error", 2), "tau_l_nm": ("tau", 0), "tau_r_nm": ("tau", 1),
    "tau_law_l_nm": ("tau_law", 0), "tau_law_r_nm": ("tau_law", 1),
    "g_hat_l_nm": ("g_hat", 0), "g_hat_r_nm": ("g_hat", 1), "weight_norm": ("weight_norm", 0),
    "saturated": ("saturated", 0), "torque_limited": ("torque_limited", 0),
    "slip_l": ("slip_est", 0), "slip_r": ("slip_est", 1), "slip_mean": ("slip_est", 2),
    "nu_c_l_mps": ("nu_c", 0), "nu_c_r_mps": ("nu_c", 1), "mu_hat_l": ("mu_hat", 0),
    "mu_hat_r": ("mu_hat", 1), "mu_conf_l": ("mu_confidence", 0),
    "mu_conf_r": ("mu_confidence", 1), "time_scale": ("time_scale", 0), "lead_m": ("lead", 0),
    "mu_obs_l": ("mu_obs", 0), "mu_obs_r": ("mu_obs", 1),
}
_FROM_LOOP = {
    "cycles": "cycles", "index": "index", "imu_age_s": "imu_age_s",
    "imu_degraded": "imu_degraded", "hb_age_l_s": "hb_age_l_s", "hb_age_r_s": "hb_age_r_s",
    "enc_age_l_s": "enc_age_l_s", "enc_age_r_s": "enc_age_r_s",
    "overrun_streak": "overrun_streak", "overruns": "overruns", "send_errors": "send_errors",
    "command_timed_out": "command_timed_out", "max_pose_error_m": "max_pose_error_m",
    "state_code": "state_code", "slide_cycles": "slide_cycles",
    "fixes_gated_in_row": "fixes_gated_in_row", "relocalisations": "relocalisations",
    "busy_max_us": "busy_us",
}
# Recorded fields the ring does not carry, and why: the Python loop's
# garbage collector (the C++ period has none), the drives' health as the
# supervisor polls it, and a running sum the reader forms from busy_us.
NOT_IN_RING = frozenset({"gc_young_max_us", "gc_full_max_us", "gc_collections",
                         "bus_voltage_l_v", "bus_voltage_r_v", "drive_temp_l_c",
                         "drive_temp_r_c", "busy_sum_s"})


def recorder_columns() -> dict[str, int]:
    """The flight recorder's fields by their column in RtLoop's ring rows
    (slipd_core.RT_ROW_WIDTH wide); busy_max_us is the period's own busy
    time [us] (the recorder's maximum is taken over the rows)."""
    from slipd_core import CYCLE_COLUMNS, CYCLE_WIDTH, RT_EXTRA_COLUMNS

    offsets = {name: off for name, off, _ in CYCLE_COLUMNS}
    cols = {f: offsets[name] + k for f, (name, k) in _FROM_CYCLE.items()}
    extra = {name: CYCLE_WIDTH + i for i, name in enumerate(RT_EXTRA_COLUMNS)}
    cols.update({f: extra[name] for f, name in _FROM_LOOP.items()})
    return cols
