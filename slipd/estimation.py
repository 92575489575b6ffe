"""State estimation for the control loop: pose, body velocity and wheel slip.

Sensors and what each is trusted for:

* encoders (wheel rim speeds nu = r * Omega, paper Eq. 1): what the inner loop
  controls, and the odometry speed v_odo = (nu_l + nu_r) / 2. Under traction
  slip the ground moves slower than the rim (brief section 3:
  u_i = (1 - s_i) nu_i), so odometry alone over-estimates travel.
* gyro z rate: yaw rate. Unlike (nu_r - nu_l) / d it does not see slip.
* IMU yaw: absolute heading, fused with the integrated yaw rate by a
  complementary filter with crossover ``heading_gain_per_s``:
  ``theta += w dt + k dt wrap(yaw_imu + offset - theta)``; the integrated rate
  carries the fast part, the IMU yaw removes the drift.
* absolute position fixes (a localisation system, or the virtual robot's
  position sensor), fused by an extended Kalman filter on
  ``X = (x, y, s_bar)``: the position is dead-reckoned with the ground speed
  ``(1 - s_bar) v_odo`` along the fused heading, and ``s_bar`` (the mean slip
  ratio, a random walk) is what the fixes teach it. Fixes arrive late; each
  is compared with the estimate at its own time stamp from a ring buffer (the
  buffer is kept in "uncorrected" coordinates so that every correction
  applied since shifts the old estimate by the same amount).

Per-wheel slip ratio, online, with the plant's convention
``s_i = (nu_i - u_i) / max(|nu_i|, |u_i|)``: contact speeds
``u_{l,r} = v_g -+ w d / 2`` from the estimated ground speed ``v_g`` and the
gyro rate, low-passed with ``slip_filter_tau_s``. Below 5 cm/s slip is
undefined (0/0) and reported as 0.

The daemon runs :class:`CoreEstimator`: these equations in the C++ core
(csrc/src/core/estimator.cpp). Their readable Python form, the reference the core
is tested against and benchmarked by, is ``tests/reference/estimator_ref.py``
(``Estimator``, not part of the package), at ten times the cost per cycle.
"""

from __future__ import annotations

import slipd_core as _core
from slipd.config import EstimationConfig


class CoreEstimator(_core.Estimator):  # type: ignore[misc]
    """The same estimator in the C++ core (``slipd_core.Estimator``), for the
    control loop: ``Estimator`` in tests/reference/estimator_ref.py is its
    reference, and the two agree to rounding
    (tests/supervisor/test_estimator_core.py). Same constructor,
    attributes and methods, plus ``update_scalars(t_s, dt_s, nu_l_mps,
    nu_r_mps, imu_yaw_rad, imu_rate_radps) -> (x_m, y_m, theta_rad, v_mps,
    w_radps, slip_l, slip_r, slip_mean)``, the one call per cycle the loop
    makes. ``add_fix`` may be called from any thread (the GIL serialises it
    with ``update``)."""

    def __init__(self, cfg: EstimationConfig, wheel_radius_m: float, track_m: float) -> None:
        super().__init__(
            heading_gain_per_s=cfg.heading_gain_per_s,
            imu_yaw_offset_rad=cfg.imu_yaw_offset_rad,
            position_fix_noise_m=cfg.position_fix_noise_m,
            odometry_noise_m_per_sqrt_m=cfg.odometry_noise_m_per_sqrt_m,
            slip_process_noise_per_sqrt_s=cfg.slip_process_noise_per_sqrt_s,
            slip_filter_tau_s=cfg.slip_filter_tau_s,
            fix_max_age_s=cfg.fix_max_age_s,
            wheel_radius_m=float(wheel_radius_m),
            track_m=float(track_m),
            fix_gate_sigma=cfg.fix_gate_sigma,
            steady_slip_process_noise_per_sqrt_s=cfg.steady_slip_process_noise_per_sqrt_s,
            relocalise_fixes=cfg.relocalise_fixes,
        )
        self.cfg = cfg


__all__ = ["CoreEstimator"]
