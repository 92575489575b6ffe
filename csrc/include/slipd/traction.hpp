// Online estimate of the peak friction the floor delivers under each driven
// wheel: the C++ port of TractionEstimator in tests/reference/traction_ref.py,
// which stays the reference implementation (slipd/traction.py documents it). The arithmetic follows the Python line by line, in
// the same order, so the two agree to rounding (tests/governor/
// test_traction_core.py); change both together.
//
// Not the plant: traction_plant.cpp simulates the contact, this estimates it
// from what the controller measures. Real-time path: update() and reset()
// neither allocate nor throw; bad input is counted in TractionEstimate::rejected.
#pragma once

#include <array>
#include <cstdint>
#include <optional>

#include "slipd/config.hpp"  // Check

namespace slipd {

// Model and tuning (SI units); defaults are those of the Python dataclass
// TractionEstimatorParams: the traction plant's model (paper Table 1 plus a
// 0.05 kg m^2 reflected wheel inertia, 80 % of the weight on the driven wheels).
struct TractionEstimatorParams {
  double wheel_radius_m = 0.0625;
  double track_m = 0.412;
  double mass_kg = 69.263;
  double yaw_inertia_kg_m2 = 4.729;
  double wheel_inertia_kg_m2 = 0.05;
  double driven_load_share = 0.8;
  double gravity_mps2 = 9.80665;
  // Nominal resistances (the body side subtracts them).
  double body_drag_ns_per_m = 2.0;
  double yaw_drag_nms = 0.5;
  double wheel_viscous_nms = 0.01;
  double wheel_coulomb_nm = 0.05;
  double coulomb_smoothing_radps = 0.05;
  // Prior / upper bound of the peak and a floor.
  double mu_prior = 1.2;
  double mu_floor = 0.005;
  // Force observation.
  double body_force_weight = 1.0;          // 0: wheel side only, 1: complementary blend
  double position_bandwidth_radps = 5.0;   // triple pole of the position observer
  double yaw_rate_bandwidth_radps = 20.0;  // double pole of the yaw-rate observer
  double wheel_bandwidth_radps = 40.0;     // double pole of the wheel-speed observer
  double bias_tau_s = 0.25;                // complementary crossover
  double force_filter_tau_s = 0.07;        // low-pass on mu_obs
  // Sliding detection.
  double slip_threshold = 0.1;
  double slip_speed_threshold_mps = 0.12;
  double slip_speed_floor_mps = 0.05;      // eps in the slip denominator
  // A slide must push (force and slip speed of one sign), transmit at least
  // slide_min_mu and last slide_confirm_s: what the fixes' speed noise and a
  // torque step's spin-up transient never do together.
  double slide_min_mu = 0.02;
  double slide_confirm_s = 0.04;
  // ... and its slip speed must clear this many standard deviations of the
  // along-track speed estimate's noise, learnt from the fixes' innovations
  // (RMS over fix_noise_tau_s): one threshold for 10-50 Hz fixes of any noise.
  double slide_noise_sigmas = 4.0;
  // ... and the body speed error a model off by these shares can make: the
  // real (reflected) wheel inertia as low as (1 - slide_inertia_error), the
  // real mass as low as (1 - slide_mass_error) of the configured ones. Both
  // errors are linear in the force, so the along-track observer's response
  // to each alone, times its share, bounds what it makes of the speed (a
  // heavier real robot moves the estimate the other way: never a pushing slip).
  double slide_inertia_error = 0.6;
  double slide_mass_error = 0.3;
  // The body observers are driven by the torque balance with a measured
  // wheel acceleration (low-passed with this time constant), not by the load
  // observer, whose lag after a torque step made the speed estimate trail a
  // trapezoid's acceleration by 0.1-0.2 m/s (false slides on a dry floor).
  double wheel_accel_filter_tau_s = 0.01;
  double grip_filter_tau_s = 0.04;  // low-pass of mu_shown
  // The force balance's gain error learnt from the fixes while grip holds,
  // applied to mu_shown only (forgetting time, ridge noise, bound).
  double grip_gain_tau_s = 30.0;
  double grip_gain_noise_m = 0.01;
  double grip_gain_max = 0.5;
  double fix_noise_tau_s = 2.0;
  // Peak tracking.
  double sliding_tau_s = 0.03;             // mu_hat -> held peak while sliding
  double peak_hold_tau_s = 0.15;           // decay of the held peak of mu_obs
  double raise_tau_s = 0.3;                // mu_hat -> larger mu_obs while rolling
  double raise_ratio = 1.1;                // ... once mu_obs exceeds this share of mu_hat
  double recover_ratio = 0.95;             // rolling at >= this share of mu_hat = grip back
  double recover_slip = 0.01;              // ... with |slip| below this
  double recover_tau_s = 3.0;              // mu_hat -> mu_prior while grip is back
  double confidence_tau_s = 3.0;           // confidence decay while rolling
  double confidence_rise_tau_s = 0.05;

  // Normal load on each driven wheel [N].
  double normal_force_n() const { return 0.5 * driven_load_share * mass_kg * gravity_mps2; }
};

// The same rules, in the same order, as TractionEstimatorParams.__post_init__
// (so the first offending field is the one Python names).
Check validate_traction_params(const TractionEstimatorParams& p);

// Output of one update; the estimator's copy is overwritten in place.
struct TractionEstimate {
  std::array<double, 2> mu_hat{{0.0, 0.0}};      // per wheel (l, r)
  std::array<double, 2> confidence{{0.0, 0.0}};  // [0, 1]
  std::array<double, 2> mu_obs{{0.0, 0.0}};      // filtered |F| / N
  // The same |F| / N filtered with grip_filter_tau_s: the grip shown to the
  // governor's probing (a probe ends as soon as the floor shows the need).
  std::array<double, 2> mu_shown{{0.0, 0.0}};
  std::array<double, 2> slip{{0.0, 0.0}};        // estimated slip
  std::array<bool, 2> sliding{{false, false}};
  std::array<double, 2> force_n{{0.0, 0.0}};     // fused F_i [N]
  double body_speed_mps = 0.0;
  double body_accel_mps2 = 0.0;
  double speed_noise_mps = 0.0;                  // 1-sigma of body_speed_mps from fix noise
  double model_speed_error_mps = 0.0;            // body speed error the model's tolerance allows
  double grip_gain = 0.0;                        // learnt force-balance gain error (mu_shown)
  std::int64_t rejected = 0;                     // updates refused for bad input
};

class TractionEstimator {
 public:
  // p must have passed validate_traction_params().
  explicit TractionEstimator(const TractionEstimatorParams& p);

  // Back to the prior (confidence 0). The observers start at rest at the given
  // pose when all of x, y and yaw are given, else at the first measurement.
  void reset(std::optional<double> x_m = std::nullopt, std::optional<double> y_m = std::nullopt,
             std::optional<double> yaw_rad = std::nullopt);

  // One control period: torques applied over it [N m], wheel speeds at its end
  // [rad/s], position fix [m], IMU yaw [rad] and yaw rate [rad/s]; fix_fresh
  // false for a held fix (the along-track observer then only predicts).
  // Returns false, counts the call in rejected and changes nothing else when
  // any input is NaN/inf or dt_s <= 0.
  bool update(double dt_s, double tau_l_nm, double tau_r_nm, double omega_l_radps,
              double omega_r_radps, double x_m, double y_m, double yaw_rad,
              double yaw_rate_radps, bool fix_fresh = true);

  const TractionEstimate& estimate() const { return est_; }
  const TractionEstimatorParams& params() const { return p_; }

 private:
  TractionEstimatorParams p_;
  double normal_n_;
  TractionEstimate est_{};

  bool init_ = false;        // pose of the along-track integration known
  double x_last_ = 0.0, y_last_ = 0.0;
  // Along-track observer: distance from the fixes, its estimate, speed, and
  // the force bias (sum of both wheels).
  double track_ = 0.0, sig_ = 0.0, v_ = 0.0, bias_sum_ = 0.0;
  double fix_gap_ = 0.0;     // time since the last fresh fix [s]
  // The along-track observer's error per unit of model error (0: wheel
  // inertia, 1: mass): distance, speed, force bias.
  std::array<double, 2> sens_s_{{0.0, 0.0}};
  std::array<double, 2> sens_v_{{0.0, 0.0}};
  std::array<double, 2> sens_b_{{0.0, 0.0}};
  double model_err_ = 0.0;   // body speed error the model's tolerance allows [m/s]
  double gain_p_ = 0.0, gain_q_ = 0.0, gain_ = 0.0;  // learnt gain: its sums, the estimate
  double gsens_s_ = 0.0, gsens_v_ = 0.0, gsens_b_ = 0.0;  // its regressor (per unit gain)
  double quiet_s_ = 0.0;     // time since either wheel last met the slide condition [s]
  // Filter coefficients cached for the period k_dt_ (usually constant).
  double k_dt_ = -1.0;
  double k_f_ = 0.0, k_sl_ = 0.0, k_pk_ = 0.0, k_up_ = 0.0, k_rec_ = 0.0, k_cd_ = 0.0,
         k_cr_ = 0.0;
  // Yaw-rate observer: rate and force-difference bias.
  double w_ = 0.0, bias_diff_ = 0.0;
  // Wheel load observers: speed and load torque.
  std::array<double, 2> om_{{0.0, 0.0}};
  std::array<double, 2> load_{{0.0, 0.0}};
  bool wheel_init_ = false;
  std::array<double, 2> slide_t_{{0.0, 0.0}};  // time the slide condition has held [s]
  double innov_var_ = 0.0;   // mean square fix innovation [m^2]
  std::array<double, 2> meas_prev_{{0.0, 0.0}};  // last wheel speed [rad/s]
  std::array<double, 2> alpha_{{0.0, 0.0}};      // filtered wheel acceleration [rad/s^2]
  double speed_noise_ = 0.0; // 1-sigma of v_ from fix noise [m/s]
  std::array<double, 2> mu_obs_{{0.0, 0.0}};
  std::array<double, 2> peak_{{0.0, 0.0}};
  std::array<double, 2> mu_{{0.0, 0.0}};
  std::array<double, 2> conf_{{0.0, 0.0}};
};

}  // namespace slipd
