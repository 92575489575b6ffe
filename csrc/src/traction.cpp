// TractionEstimator: port of tests/reference/traction_ref.py (the reference
// implementation; slipd/traction.py's module docstring derives the observers
// and the peak logic). Every
// expression keeps the Python's operand order, and this file is compiled with
// -ffp-contract=off (CMakeLists.txt), so each operation rounds as in CPython
// and the differential test can ask for agreement to 1e-9 and better.
#include "slipd/traction.hpp"

#include <cmath>
#include <utility>

namespace slipd {
namespace {

// Largest bandwidth * fix interval of the along-track correction (its gains
// are 3 w h, 3 w^2 h, w^3 h: at w h = 0.25 the first is 0.75, still < 1).
constexpr double kFixGapBandwidth = 0.25;
// Standard deviation of the along-track speed from white fix noise, per
// (RMS innovation x w sqrt(w h)) of that observer (bandwidth w, fix interval
// h): 1.15-1.36 for w h in [0.002, 0.25] (simulated; bench/estimator.py's
// docstring), the upper end taken.
constexpr double kSpeedNoisePerInnovation = 1.36;
// An innovation counts at most this much into the noise estimate [m]: a
// slide's own innovations must not raise the bar for detecting it.
constexpr double kInnovationClipM = 0.05;
// The gain is learnt only this long after either wheel last met the slide
// condition [s]: the observer's catching up after a slide is not model error.
constexpr double kGainQuietS = 0.5;

double smooth_sign(double x) { return x / std::sqrt(1.0 + x * x); }

Check fail(const char* name, const char* reason, double value) {
  return Check{false, name, reason, value};
}

}  // namespace

Check validate_traction_params(const TractionEstimatorParams& p) {
  for (auto [name, v] : {std::pair{"wheel_radius_m", p.wheel_radius_m},
                         {"track_m", p.track_m},
                         {"mass_kg", p.mass_kg},
                         {"yaw_inertia_kg_m2", p.yaw_inertia_kg_m2},
                         {"driven_load_share", p.driven_load_share},
                         {"gravity_mps2", p.gravity_mps2},
                         {"mu_prior", p.mu_prior},
                         {"mu_floor", p.mu_floor},
                         {"position_bandwidth_radps", p.position_bandwidth_radps},
                         {"yaw_rate_bandwidth_radps", p.yaw_rate_bandwidth_radps},
                         {"wheel_bandwidth_radps", p.wheel_bandwidth_radps},
                         {"bias_tau_s", p.bias_tau_s},
                         {"force_filter_tau_s", p.force_filter_tau_s},
                         {"slip_threshold", p.slip_threshold},
                         {"slip_speed_threshold_mps", p.slip_speed_threshold_mps},
                         {"slip_speed_floor_mps", p.slip_speed_floor_mps},
                         {"sliding_tau_s", p.sliding_tau_s},
                         {"raise_tau_s", p.raise_tau_s},
                         {"recover_tau_s", p.recover_tau_s},
                         {"confidence_tau_s", p.confidence_tau_s},
                         {"confidence_rise_tau_s", p.confidence_rise_tau_s},
                         {"coulomb_smoothing_radps", p.coulomb_smoothing_radps},
                         {"recover_slip", p.recover_slip},
                         {"peak_hold_tau_s", p.peak_hold_tau_s},
                         {"fix_noise_tau_s", p.fix_noise_tau_s},
                         {"wheel_accel_filter_tau_s", p.wheel_accel_filter_tau_s},
                         {"grip_filter_tau_s", p.grip_filter_tau_s},
                         {"grip_gain_tau_s", p.grip_gain_tau_s},
                         {"grip_gain_noise_m", p.grip_gain_noise_m}}) {
    if (!(std::isfinite(v) && v > 0.0)) return fail(name, "must be finite and > 0", v);
  }
  for (auto [name, v] : {std::pair{"wheel_inertia_kg_m2", p.wheel_inertia_kg_m2},
                         {"body_drag_ns_per_m", p.body_drag_ns_per_m},
                         {"yaw_drag_nms", p.yaw_drag_nms},
                         {"wheel_viscous_nms", p.wheel_viscous_nms},
                         {"wheel_coulomb_nm", p.wheel_coulomb_nm}}) {
    if (!(std::isfinite(v) && v >= 0.0)) return fail(name, "must be finite and >= 0", v);
  }
  for (auto [name, v] : {std::pair{"slide_min_mu", p.slide_min_mu},
                         {"slide_confirm_s", p.slide_confirm_s},
                         {"slide_noise_sigmas", p.slide_noise_sigmas},
                         {"slide_inertia_error", p.slide_inertia_error},
                         {"slide_mass_error", p.slide_mass_error},
                         {"grip_gain_max", p.grip_gain_max}}) {
    if (!(std::isfinite(v) && v >= 0.0)) return fail(name, "must be finite and >= 0", v);
  }
  if (!(p.slide_inertia_error <= 1.0))
    return fail("slide_inertia_error", "must be <= 1", p.slide_inertia_error);
  if (!(p.slide_mass_error < 1.0))
    return fail("slide_mass_error", "must be < 1", p.slide_mass_error);
  // Written as in Python so that NaN fails each of these.
  if (!(0.0 <= p.body_force_weight && p.body_force_weight <= 1.0))
    return fail("body_force_weight", "must be in [0, 1]", p.body_force_weight);
  if (!(p.driven_load_share <= 1.0))
    return fail("driven_load_share", "must be <= 1", p.driven_load_share);
  if (!(p.mu_floor < p.mu_prior)) return fail("mu_floor", "must be < mu_prior", p.mu_floor);
  if (!(p.raise_ratio >= 1.0)) return fail("raise_ratio", "must be >= 1", p.raise_ratio);
  if (!(0.0 < p.recover_ratio && p.recover_ratio <= 1.0))
    return fail("recover_ratio", "must be in (0, 1]", p.recover_ratio);
  return {};
}

TractionEstimator::TractionEstimator(const TractionEstimatorParams& p)
    : p_(p), normal_n_(p.normal_force_n()) {
  reset();
}

void TractionEstimator::reset(std::optional<double> x_m, std::optional<double> y_m,
                              std::optional<double> yaw_rad) {
  init_ = x_m.has_value() && y_m.has_value() && yaw_rad.has_value();
  x_last_ = x_m.value_or(0.0);
  y_last_ = y_m.value_or(0.0);
  track_ = sig_ = v_ = bias_sum_ = 0.0;
  fix_gap_ = 0.0;
  sens_s_ = {{0.0, 0.0}};
  sens_v_ = {{0.0, 0.0}};
  sens_b_ = {{0.0, 0.0}};
  model_err_ = 0.0;
  gain_p_ = gain_q_ = gain_ = 0.0;
  gsens_s_ = gsens_v_ = gsens_b_ = 0.0;
  quiet_s_ = kGainQuietS;  // no slide yet: learning may start with the first motion
  k_dt_ = -1.0;
  k_f_ = k_sl_ = k_pk_ = k_up_ = k_rec_ = k_cd_ = k_cr_ = 0.0;
  w_ = bias_diff_ = 0.0;
  om_ = {{0.0, 0.0}};
  load_ = {{0.0, 0.0}};
  wheel_init_ = false;
  slide_t_ = {{0.0, 0.0}};
  innov_var_ = speed_noise_ = 0.0;
  meas_prev_ = {{0.0, 0.0}};
  alpha_ = {{0.0, 0.0}};
  mu_obs_ = {{0.0, 0.0}};
  peak_ = {{0.0, 0.0}};
  mu_ = {{p_.mu_prior, p_.mu_prior}};
  conf_ = {{0.0, 0.0}};
  TractionEstimate& e = est_;
  e.mu_hat = mu_;
  e.confidence = conf_;
  e.mu_obs = {{0.0, 0.0}};
  e.mu_shown = {{0.0, 0.0}};
  e.slip = {{0.0, 0.0}};
  e.sliding = {{false, false}};
  e.force_n = {{0.0, 0.0}};
  e.body_speed_mps = 0.0;
  e.body_accel_mps2 = 0.0;
  e.speed_noise_mps = 0.0;
  e.model_speed_error_mps = 0.0;
  e.grip_gain = 0.0;
  e.rejected = 0;
}

bool TractionEstimator::update(double dt_s, double tau_l_nm, double tau_r_nm,
                               double omega_l_radps, double omega_r_radps, double x_m,
                               double y_m, double yaw_rad, double yaw_rate_radps,
                               bool fix_fresh) {
  TractionEstimate& e = est_;
  const TractionEstimatorParams& p = p_;
  // One finiteness test for all, summed in the Python's order: a NaN or
  // infinity anywhere makes the sum non-finite.
  if (!(std::isfinite(dt_s + tau_l_nm + tau_r_nm + omega_l_radps + omega_r_radps + x_m + y_m +
                      yaw_rad + yaw_rate_radps) &&
        dt_s > 0.0)) {
    ++e.rejected;
    return false;
  }
  const double dt = dt_s;
  if (!init_) {
    x_last_ = x_m;
    y_last_ = y_m;
    init_ = true;
  }
  if (!wheel_init_) {
    om_[0] = omega_l_radps;
    om_[1] = omega_r_radps;
    w_ = yaw_rate_radps;
    meas_prev_[0] = omega_l_radps;
    meas_prev_[1] = omega_r_radps;
    wheel_init_ = true;
  }

  // --- wheel load observers: I_w dOmega = tau - losses - d, d = r F + unmodelled
  const double r = p.wheel_radius_m;
  const double ww = p.wheel_bandwidth_radps;
  const double k1w = 2.0 * ww * dt;
  const double k2w = ww * ww * dt * p.wheel_inertia_kg_m2;
  const double inertia = p.wheel_inertia_kg_m2;
  const double taus[2] = {tau_l_nm, tau_r_nm};
  const double meas[2] = {omega_l_radps, omega_r_radps};
  double f_wheel[2] = {0.0, 0.0};
  double f_body[2] = {0.0, 0.0};
  const double k_a = dt / (p.wheel_accel_filter_tau_s + dt);
  for (int i = 0; i < 2; ++i) {
    double om = om_[i];
    const double loss = p.wheel_viscous_nms * om +
                        p.wheel_coulomb_nm * smooth_sign(om / p.coulomb_smoothing_radps);
    if (inertia > 0.0) {
      om += (taus[i] - loss - load_[i]) / inertia * dt;
      const double r_om = meas[i] - om;
      om_[i] = om + k1w * r_om;
      load_[i] -= k2w * r_om;
    } else {  // massless wheel: the torque balance is static
      om_[i] = meas[i];
      load_[i] = taus[i] - loss;
    }
    f_wheel[i] = load_[i] / r;
    // Torque balance with the measured acceleration: no observer lag.
    const double acc_raw = (meas[i] - meas_prev_[i]) / dt;
    meas_prev_[i] = meas[i];
    alpha_[i] += k_a * (acc_raw - alpha_[i]);
    f_body[i] = inertia > 0.0 ? (taus[i] - loss - inertia * alpha_[i]) / r : f_wheel[i];
  }

  // --- along-track observer from the position fixes, driven by the wheel
  // forces; its bias state absorbs what the wheel side gets wrong.
  const double wb = p.body_force_weight;
  const double m = p.mass_kg;
  const double a_in = (f_body[0] + f_body[1] + bias_sum_ - p.body_drag_ns_per_m * v_) / m;
  double sig = sig_ + v_ * dt + 0.5 * a_in * dt * dt;
  double v = v_ + a_in * dt;
  double gap = fix_gap_ + dt;
  // The same observer's error when the model is off, per unit of relative
  // error (traction_ref.py: force into the body side that is not there).
  const double sens_in[2] = {inertia * (alpha_[0] + alpha_[1]) / r, m * a_in};
  for (int j = 0; j < 2; ++j) {
    const double a_j = (sens_in[j] + sens_b_[j] - p.body_drag_ns_per_m * sens_v_[j]) / m;
    sens_s_[j] = sens_s_[j] + sens_v_[j] * dt + 0.5 * a_j * dt * dt;
    sens_v_[j] = sens_v_[j] + a_j * dt;
  }
  // ... and per unit gain error of the torque balance's force (1 + k times
  // f_body is the floor's force, relative to the configured mass): the learnt
  // gain's regressor.
  const double g_in = f_body[0] + f_body[1];
  const double a_g = (g_in + gsens_b_ - p.body_drag_ns_per_m * gsens_v_) / m;
  gsens_s_ = gsens_s_ + gsens_v_ * dt + 0.5 * a_g * dt * dt;
  gsens_v_ = gsens_v_ + a_g * dt;
  if (fix_fresh) {
    const double c = std::cos(yaw_rad), s = std::sin(yaw_rad);
    track_ += (x_m - x_last_) * c + (y_m - y_last_) * s;
    x_last_ = x_m;
    y_last_ = y_m;
    // Correct over the time since the last fix (one period when every update
    // brings a fix: then exactly the per-step observer).
    double wp = kFixGapBandwidth / gap;
    if (p.position_bandwidth_radps < wp) wp = p.position_bandwidth_radps;
    const double r_s = track_ - sig;
    const double r_c = r_s > kInnovationClipM ? kInnovationClipM
                                              : (r_s < -kInnovationClipM ? -kInnovationClipM : r_s);
    innov_var_ += gap / (p.fix_noise_tau_s + gap) * (r_c * r_c - innov_var_);
    speed_noise_ = kSpeedNoisePerInnovation * std::sqrt(innov_var_) * wp * std::sqrt(wp * gap);
    if (quiet_s_ >= kGainQuietS) {
      // The innovation is what the model missed: r_s = k gsens_s + noise for a
      // force balance off by a gain (1 + k), whatever mix of wheel inertia,
      // mass or radius error makes it (on a line all scale with the
      // acceleration).
      const double s_m = gsens_s_;
      const double k_gain = gap / (p.grip_gain_tau_s + gap);
      gain_p_ += s_m * s_m - k_gain * gain_p_;
      gain_q_ += s_m * r_s - k_gain * gain_q_;
      const double noise = p.grip_gain_noise_m;
      const double g = gain_q_ / (gain_p_ + noise * noise);
      const double lim = p.grip_gain_max;
      gain_ = g > lim ? lim : (g < -lim ? -lim : g);
    }
    sig += 3.0 * wp * gap * r_s;
    v += 3.0 * wp * wp * gap * r_s;
    bias_sum_ += wb * m * wp * wp * wp * gap * r_s;
    for (int j = 0; j < 2; ++j) {  // a fix sees the sensitivity's distance as error
      const double r_j = -sens_s_[j];
      sens_s_[j] += 3.0 * wp * gap * r_j;
      sens_v_[j] += 3.0 * wp * wp * gap * r_j;
      sens_b_[j] += wb * m * wp * wp * wp * gap * r_j;
    }
    const double r_g = -gsens_s_;
    gsens_s_ += 3.0 * wp * gap * r_g;
    gsens_v_ += 3.0 * wp * wp * gap * r_g;
    gsens_b_ += wb * m * wp * wp * wp * gap * r_g;
    gap = 0.0;
  }
  fix_gap_ = gap;
  sig_ = sig;
  v_ = v;

  // --- yaw-rate observer, driven by the wheel force difference
  const double half = 0.5 * p.track_m;
  const double wy = p.yaw_rate_bandwidth_radps;
  const double ic = p.yaw_inertia_kg_m2;
  const double dw_in = (half * (f_body[1] - f_body[0] + bias_diff_) - p.yaw_drag_nms * w_) / ic;
  const double w_pred = w_ + dw_in * dt;
  const double r_w = yaw_rate_radps - w_pred;
  w_ = w_pred + 2.0 * wy * dt * r_w;
  bias_diff_ += wb * (ic / half) * wy * wy * dt * r_w;
  const double w = w_;

  const double bias[2] = {0.5 * (bias_sum_ - bias_diff_), 0.5 * (bias_sum_ + bias_diff_)};
  const double u[2] = {v - w * half, v + w * half};
  if (dt != k_dt_) {  // filter coefficients for this period (usually constant)
    k_dt_ = dt;
    k_f_ = dt / (p.force_filter_tau_s + dt);
    k_sl_ = dt / (p.sliding_tau_s + dt);
    k_pk_ = dt / (p.peak_hold_tau_s + dt);
    k_up_ = dt / (p.raise_tau_s + dt);
    k_rec_ = dt / (p.recover_tau_s + dt);
    k_cd_ = dt / p.confidence_tau_s;
    k_cr_ = dt / (p.confidence_rise_tau_s + dt);
  }
  const double k_g = dt / (p.grip_filter_tau_s + dt);
  double speed_th = p.slide_noise_sigmas * speed_noise_;
  if (p.slip_speed_threshold_mps > speed_th) speed_th = p.slip_speed_threshold_mps;
  // ... and what the model's tolerated error can make of the body speed.
  // The two errors, and this bound with the thresholds above, combine as
  // independent errors (root sum of squares; traction_ref.py says why).
  const double err_i = p.slide_inertia_error * sens_v_[0];
  const double err_m = p.slide_mass_error / (1.0 - p.slide_mass_error) * sens_v_[1];
  model_err_ = std::sqrt(err_i * err_i + err_m * err_m);
  speed_th = std::sqrt(speed_th * speed_th + model_err_ * model_err_);
  // The grip shown: the learnt gain on the part of the model's force the bias
  // has not absorbed yet (sens_b is minus the absorbed share), read from the
  // body's acceleration (a locked wheel on ice decelerates its rim, not the
  // body, so ice stays ice).
  const double shown_corr = 0.5 * gain_ * (g_in + gsens_b_);
  bool quiet = true;
  for (int i = 0; i < 2; ++i) {
    const double f = f_wheel[i] + bias[i];
    const double mu_raw = std::abs(f) / normal_n_;
    const double mu_obs = mu_obs_[i] + k_f_ * (mu_raw - mu_obs_[i]);
    mu_obs_[i] = mu_obs;
    // Held peak: a wheel that slides has just passed the top of its curve.
    double peak = peak_[i];
    peak = mu_obs > peak ? mu_obs : peak - k_pk_ * (peak - mu_obs);
    peak_[i] = peak;
    const double rim = r * om_[i];
    const double ui = u[i];
    const double slip_speed = rim - ui;
    double denom = std::abs(rim);
    const double au = std::abs(ui);
    if (au > denom) denom = au;
    if (p.slip_speed_floor_mps > denom) denom = p.slip_speed_floor_mps;
    const double slip = slip_speed / denom;
    const bool slide_now = std::abs(slip) > p.slip_threshold &&
                           std::abs(slip_speed) > speed_th &&
                           slip_speed * f > 0.0 && mu_obs >= p.slide_min_mu;
    const double held = slide_now ? slide_t_[i] + dt : 0.0;
    slide_t_[i] = held;
    // A wheel whose slip the model does not explain shows its force as it
    // reads it.
    const double f_shown = slide_now ? f : f_body[i] + bias[i] + shown_corr;
    e.mu_shown[i] += k_g * (std::abs(f_shown) / normal_n_ - e.mu_shown[i]);
    if (slide_now) quiet = false;
    const bool sliding = slide_now && held >= p.slide_confirm_s;
    double mu = mu_[i];
    double conf = conf_[i];
    if (sliding) {
      mu += k_sl_ * (peak - mu);
      conf += k_cr_ * (1.0 - conf);
    } else {
      if (mu_obs > p.raise_ratio * mu) {
        mu += k_up_ * (mu_obs / p.raise_ratio - mu);
      } else if (mu_obs >= p.recover_ratio * mu && std::abs(slip) < p.recover_slip) {
        mu += k_rec_ * (p.mu_prior - mu);
      }
      conf -= k_cd_ * conf;
    }
    mu = mu < p.mu_floor ? p.mu_floor : (mu > p.mu_prior ? p.mu_prior : mu);
    conf = conf < 0.0 ? 0.0 : (conf > 1.0 ? 1.0 : conf);
    mu_[i] = mu;
    conf_[i] = conf;
    e.mu_hat[i] = mu;
    e.confidence[i] = conf;
    e.mu_obs[i] = mu_obs;
    e.slip[i] = slip;
    e.sliding[i] = sliding;
    e.force_n[i] = f;
  }
  quiet_s_ = quiet ? quiet_s_ + dt : 0.0;
  e.grip_gain = gain_;
  e.body_accel_mps2 = a_in;
  e.body_speed_mps = v;
  e.speed_noise_mps = speed_noise_;
  e.model_speed_error_mps = model_err_;
  return true;
}

}  // namespace slipd
