// Pose / velocity / slip estimator; see estimator.hpp and the reference,
// tests/reference/estimator_ref.py (the operations below are in its order so
// that the two agree to rounding).
#include "slipd/estimator.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace slipd {

namespace {

constexpr double kTwoPi = 6.283185307179586;
constexpr double kPSlipMax = 1.0;

double slip_ratio(double nu, double u) {
  const double m = std::max(std::fabs(nu), std::fabs(u));
  if (m < Estimator::kSlipSpeedFloorMps) return 0.0;
  return (nu - u) / m;
}

Check bad(const char* name, double value, const char* reason) {
  return Check{false, name, reason, value};
}

// Dead reckoning of (x, y) at ground speed v_g along (c, sn) over dt, and
// the covariance prediction with F = [[1,0,a],[0,1,b],[0,0,1]].
void ekf_predict(double& x, double& y, std::array<double, 6>& p_, double v_g, double v_odo,
                 double c, double sn, double dt_s, double q_xy, double q_s) {
  x += v_g * c * dt_s;
  y += v_g * sn * dt_s;
  const double a = -v_odo * c * dt_s;
  const double b = -v_odo * sn * dt_s;
  const double p00 = p_[0], p01 = p_[1], p02 = p_[2], p11 = p_[3], p12 = p_[4], p22 = p_[5];
  const double n02 = p02 + a * p22;
  const double n12 = p12 + b * p22;
  p_ = {p00 + 2.0 * a * p02 + a * a * p22 + q_xy, p01 + a * p12 + b * n02, n02,
        p11 + 2.0 * b * p12 + b * b * p22 + q_xy, n12, std::min(p22 + q_s, kPSlipMax)};
}

// The Kalman update of X = (x, y, s_bar) by a position innovation (ix, iy)
// of variance r per axis; (cx, cy) accumulate the position corrections.
void ekf_correct(double& x, double& y, double& slip, double& cx, double& cy,
                 std::array<double, 6>& p_, double ix, double iy, double r) {
  const double p00 = p_[0], p01 = p_[1], p02 = p_[2], p11 = p_[3], p12 = p_[4], p22 = p_[5];
  const double s00 = p00 + r, s01 = p01, s11 = p11 + r;
  const double det = s00 * s11 - s01 * s01;
  const double i00 = s11 / det, i01 = -s01 / det, i11 = s00 / det;
  // K = P[:, :2] S^-1 (3 x 2)
  const double k00 = p00 * i00 + p01 * i01;
  const double k01 = p00 * i01 + p01 * i11;
  const double k10 = p01 * i00 + p11 * i01;
  const double k11 = p01 * i01 + p11 * i11;
  const double k20 = p02 * i00 + p12 * i01;
  const double k21 = p02 * i01 + p12 * i11;
  const double dx = k00 * ix + k01 * iy;
  const double dy = k10 * ix + k11 * iy;
  x += dx;
  y += dy;
  cx += dx;
  cy += dy;
  const double s = slip + k20 * ix + k21 * iy;
  slip = std::min(std::max(s, -1.0), 1.0);
  // P -= K P[:2, :]
  p_ = {p00 - (k00 * p00 + k01 * p01), p01 - (k00 * p01 + k01 * p11),
        p02 - (k00 * p02 + k01 * p12), p11 - (k10 * p01 + k11 * p11),
        p12 - (k10 * p02 + k11 * p12), p22 - (k20 * p02 + k21 * p12)};
}

}  // namespace

Check validate_estimator_config(const EstimatorConfig& c) {
  struct Positive {
    const char* name;
    double value;
  };
  const Positive positive[] = {
      {"position_fix_noise_m", c.position_fix_noise_m},
      {"odometry_noise_m_per_sqrt_m", c.odometry_noise_m_per_sqrt_m},
      {"slip_process_noise_per_sqrt_s", c.slip_process_noise_per_sqrt_s},
      {"slip_filter_tau_s", c.slip_filter_tau_s},
      {"steady_slip_process_noise_per_sqrt_s", c.steady_slip_process_noise_per_sqrt_s},
      {"fix_max_age_s", c.fix_max_age_s},
      {"wheel_radius_m", c.wheel_radius_m},
      {"track_m", c.track_m},
  };
  for (const auto& p : positive) {
    if (!(std::isfinite(p.value) && p.value > 0.0)) return bad(p.name, p.value, "must be finite and > 0");
  }
  if (!(std::isfinite(c.heading_gain_per_s) && c.heading_gain_per_s >= 0.0)) {
    return bad("heading_gain_per_s", c.heading_gain_per_s, "must be finite and >= 0");
  }
  if (!std::isfinite(c.imu_yaw_offset_rad)) {
    return bad("imu_yaw_offset_rad", c.imu_yaw_offset_rad, "must be finite");
  }
  if (!(std::isfinite(c.fix_gate_sigma) && c.fix_gate_sigma >= 0.0)) {
    return bad("fix_gate_sigma", c.fix_gate_sigma, "must be finite and >= 0 (0 = no gate)");
  }
  if (!(c.relocalise_fixes >= 0 && c.relocalise_fixes <= Estimator::kRelocaliseFixesMax)) {
    return bad("relocalise_fixes", c.relocalise_fixes, "must be in [0, 1000]");
  }
  if (!(c.position_fix_noise_m >= Estimator::kFixSigmaMinM &&
        c.position_fix_noise_m <= Estimator::kFixSigmaMaxM)) {
    return bad("position_fix_noise_m", c.position_fix_noise_m, "must be in [0.001, 100] m");
  }
  return Check{};
}

Estimator::Estimator(const EstimatorConfig& cfg) : cfg_(cfg) {
  reset(0.0, 0.0, 0.0, false);
  take_next_fix_ = true;  // nobody said where the robot is: the first fix does
}

void Estimator::reset(double x_m, double y_m, double theta_rad, bool theta_known) {
  x_ = x_m;
  y_ = y_m;
  theta_ = theta_known ? theta_rad : 0.0;
  heading_initialised_ = theta_known;
  slip_mean_ = 0.0;
  // Without any fix the start pose is as good as the caller's word: start
  // with the variance of one fix.
  const double s = cfg_.position_fix_noise_m;
  p_ = {s * s, 0.0, 0.0, s * s, 0.0, 0.01};
  // The steady channel starts from the same prior (a tighter slip prior,
  // 0.03 or 0.06, learnt a 3 % radius error more slowly in lockstep: 2.9 /
  // 2.6 mm RMS on the first line against 2.5 mm).
  steady_ = SlipEkf{x_m, y_m, 0.0, p_, 0.0, 0.0};
  steady_slip_l_ = steady_slip_r_ = 0.0;
  v_ = w_ = v_odo_ = nu_l_ = nu_r_ = 0.0;
  slip_l_ = slip_r_ = 0.0;
  heading_from_imu_ = true;
  cx_ = cy_ = 0.0;
  hi_ = hn_ = 0;
  t_ = -std::numeric_limits<double>::infinity();
  take_next_fix_ = false;
  gated_in_row_ = agree_run_ = 0;
  agree_spread_m_ = 0.0;
}

bool Estimator::add_fix(double x_m, double y_m, double t_s, double sigma_m) {
  if (!(std::isfinite(x_m) && std::isfinite(y_m) && std::isfinite(t_s) &&
        sigma_m >= kFixSigmaMinM && sigma_m <= kFixSigmaMaxM &&
        std::fabs(x_m) <= kFixCoordinateMaxM && std::fabs(y_m) <= kFixCoordinateMaxM)) {
    return false;
  }
  const double sigma = sigma_m;
  if (fix_count_ == kFixQueue) {  // full: the oldest goes (a bounded deque)
    fix_head_ = (fix_head_ + 1) % kFixQueue;
    --fix_count_;
  }
  fixes_[(fix_head_ + fix_count_) % kFixQueue] = Fix{x_m, y_m, t_s, sigma, ++fix_ids_};
  ++fix_count_;
  return true;
}

int Estimator::fix_outcome(long id, double* distance_sigma) const {
  if (id <= 0 || id > fix_ids_) return kFixUnknown;
  const Outcome& o = outcomes_[id % kFixQueue];
  if (o.id == id) {
    if (distance_sigma != nullptr) *distance_sigma = o.d_sigma;
    return o.code;
  }
  // Not applied yet (still queued) or overwritten by a newer one.
  for (int k = 0; k < fix_count_; ++k) {
    if (fixes_[(fix_head_ + k) % kFixQueue].id == id) return kFixPending;
  }
  return kFixUnknown;
}

void Estimator::record(const Fix& f, int code, double d_sigma) {
  Outcome& o = outcomes_[f.id % kFixQueue];
  o.id = f.id;
  o.code = code;
  o.d_sigma = d_sigma;
}

void Estimator::jump_to(const Fix& f, int j, double ix, double iy, double spread_m, int kind) {
  const double r = f.sigma_m * f.sigma_m;
  const double v = r + spread_m * spread_m;
  x_ += ix;
  y_ += iy;
  cx_ += ix;
  cy_ += iy;
  p_ = {v, 0.0, 0.0, v, 0.0, p_[5]};
  SlipEkf& st = steady_;
  const double sx = f.x_m - (hist_sx_[j] + st.cx), sy = f.y_m - (hist_sy_[j] + st.cy);
  st.x += sx;
  st.y += sy;
  st.cx += sx;
  st.cy += sy;
  st.p = {v, 0.0, 0.0, v, 0.0, st.p[5]};
  fix_now_x_ = x_;
  fix_now_y_ = y_;
  ++relocalisations_;
  last_reloc_kind_ = kind;
  last_reloc_jump_m_ = std::sqrt(ix * ix + iy * iy);
  take_next_fix_ = false;
  gated_in_row_ = agree_run_ = 0;
  agree_spread_m_ = 0.0;
}

void Estimator::widen_for_slide(double body_speed_mps, bool sliding, double threshold_mps,
                                double dt_s) {
  if (!(std::isfinite(body_speed_mps) && std::fabs(body_speed_mps) <= kWheelSpeedMaxMps &&
        threshold_mps >= 0.0 && dt_s > 0.0 && dt_s <= kDtMaxS)) {
    return;
  }
  const double dv = std::fabs(v_odo_ - body_speed_mps);
  if (!(sliding || dv > threshold_mps)) return;
  const double d = dv * dt_s;
  const auto grow = [d](std::array<double, 6>& p) {
    const double a = std::sqrt(std::max(0.0, p[0])) + d;
    const double b = std::sqrt(std::max(0.0, p[3])) + d;
    p[0] = a * a;
    p[3] = b * b;
  };
  grow(p_);
  grow(steady_.p);
}

int Estimator::history_index(double t_s) const {
  if (hn_ == 0) return -1;
  int i = (hi_ - 1 + kHistory) % kHistory;
  if (t_s >= hist_t_[i]) return i;
  // Walk back: fixes are a few tens of ms old, so this is a short walk.
  for (int k = 0; k < hn_ - 1; ++k) {
    const int j = (i - 1 + kHistory) % kHistory;
    if (hist_t_[j] <= t_s) return j;
    i = j;
  }
  return -1;
}

void Estimator::apply_fix(const Fix& f) {
  const int j = history_index(f.t_s);
  if (j < 0 || t_ - f.t_s > cfg_.fix_max_age_s) {
    ++fixes_dropped_;
    record(f, kFixDropped, 0.0);
    return;
  }
  const double ix = f.x_m - (hist_x_[j] + cx_), iy = f.y_m - (hist_y_[j] + cy_);
  const double p00 = p_[0], p01 = p_[1], p11 = p_[3];
  const double r = f.sigma_m * f.sigma_m;
  const double s00 = p00 + r, s01 = p01, s11 = p11 + r;
  const double det = s00 * s11 - s01 * s01;
  const double i00 = s11 / det, i01 = -s01 / det, i11 = s00 / det;
  // Mahalanobis distance^2 of the innovation; an outlier changes nothing
  // (in either channel).
  const double d2 = ix * (i00 * ix + i01 * iy) + iy * (i01 * ix + i11 * iy);
  const double d_sigma = std::sqrt(std::max(0.0, d2));
  last_d_sigma_ = d_sigma;
  const double gate = cfg_.fix_gate_sigma;
  const bool passes = !(gate > 0.0) || d2 <= gate * gate;
  if (take_next_fix_ && !passes) {  // the first fix, or one asked for: the pose is there
    jump_to(f, j, ix, iy, 0.0, relocalisations_ == 0 && fixes_used_ == 0
                                   ? kRelocaliseFirstFix : kRelocaliseRequested);
    ++fixes_used_;
    record(f, kFixRelocalised, d_sigma);
    return;
  }
  if (!passes) {
    ++fixes_gated_;
    ++gated_in_row_;
    // Does it agree with the gated fix before it (both off the estimate by
    // the same innovation)? A run of cfg_.relocalise_fixes such fixes says
    // the robot is there; one that disagrees starts a new run.
    const double dx = ix - agree_ix_, dy = iy - agree_iy_;
    const double dist = std::sqrt(dx * dx + dy * dy);
    const double tol = kAgreeSigmas * std::sqrt(r + agree_sigma_ * agree_sigma_) + kAgreeMarginM;
    if (agree_run_ > 0 && dist <= tol) {
      ++agree_run_;
      agree_spread_m_ = std::max(agree_spread_m_, dist);
    } else {
      agree_run_ = 1;
      agree_spread_m_ = 0.0;
    }
    agree_ix_ = ix;
    agree_iy_ = iy;
    agree_sigma_ = f.sigma_m;
    if (cfg_.relocalise_fixes > 0 && agree_run_ >= cfg_.relocalise_fixes) {
      jump_to(f, j, ix, iy, agree_spread_m_, kRelocaliseConsistent);
      ++fixes_used_;
      record(f, kFixRelocalised, d_sigma);
      return;
    }
    record(f, kFixGated, d_sigma);
    return;
  }
  // A fix that agrees with the estimate is fused, the first one too (a jump
  // to it would throw away the start pose's information).
  take_next_fix_ = false;
  gated_in_row_ = agree_run_ = 0;
  agree_spread_m_ = 0.0;
  // The fix carried to now by the dead reckoning since its time stamp.
  fix_now_x_ = x_ + ix;
  fix_now_y_ = y_ + iy;
  ekf_correct(x_, y_, slip_mean_, cx_, cy_, p_, ix, iy, r);
  SlipEkf& st = steady_;
  ekf_correct(st.x, st.y, st.slip, st.cx, st.cy, st.p, f.x_m - (hist_sx_[j] + st.cx),
              f.y_m - (hist_sy_[j] + st.cy), r);
  ++fixes_used_;
  record(f, kFixUsed, d_sigma);
}

void Estimator::update(double t_s, double dt_s, double nu_l_mps, double nu_r_mps,
                       double imu_yaw_rad, double imu_rate_radps, EstimatorOutput& out) {
  // Physical bounds, far beyond any real sensor (the loop checks those
  // tighter): past them a value counts as missing, so that no finite input,
  // however absurd, can overflow the state (tests/supervisor/
  // test_estimator_core.py fuzzes it). NaN keeps its meaning for the IMU.
  if (!(std::fabs(nu_l_mps) <= kWheelSpeedMaxMps)) nu_l_mps = 0.0;
  if (!(std::fabs(nu_r_mps) <= kWheelSpeedMaxMps)) nu_r_mps = 0.0;
  if (std::fabs(imu_rate_radps) > kImuRateMaxRadps) imu_rate_radps = imu_yaw_rad = std::nan("");
  if (std::fabs(imu_yaw_rad) > kImuYawMaxRad) imu_yaw_rad = std::nan("");
  if (!(dt_s >= 0.0)) dt_s = 0.0;
  if (dt_s > kDtMaxS) dt_s = kDtMaxS;
  const double d = cfg_.track_m;
  nu_l_ = nu_l_mps;
  nu_r_ = nu_r_mps;
  const double v_odo = 0.5 * (nu_l_mps + nu_r_mps);
  v_odo_ = v_odo;
  const bool imu_ok = !std::isnan(imu_rate_radps);
  const double w = imu_ok ? imu_rate_radps : (nu_r_mps - nu_l_mps) / d;
  w_ = w;
  // heading: integrate the rate, pull towards the IMU's absolute yaw
  double th0 = theta_;
  double th1;
  if (imu_ok && !std::isnan(imu_yaw_rad)) {
    const double yaw = imu_yaw_rad + cfg_.imu_yaw_offset_rad;
    if (!heading_initialised_) {
      th0 = yaw;
      heading_initialised_ = true;
    }
    const double err = std::remainder(yaw - (th0 + w * dt_s), kTwoPi);
    th1 = th0 + w * dt_s + std::min(1.0, cfg_.heading_gain_per_s * dt_s) * err;
    heading_from_imu_ = true;
  } else {
    th1 = th0 + w * dt_s;
    heading_from_imu_ = false;
  }
  theta_ = th1;
  // position: dead reckoning with the slip-corrected ground speed
  const double thm = 0.5 * (th0 + th1);
  const double c = std::cos(thm), sn = std::sin(thm);
  double v_g = (1.0 - slip_mean_) * v_odo;
  v_ = v_g;
  const double q_xy =
      std::pow(cfg_.odometry_noise_m_per_sqrt_m, 2.0) * std::fabs(v_odo) * dt_s + 1e-12;
  const double q_s = std::pow(cfg_.slip_process_noise_per_sqrt_s, 2.0) * dt_s;
  ekf_predict(x_, y_, p_, v_g, v_odo, c, sn, dt_s, q_xy, q_s);
  SlipEkf& st = steady_;
  const double q_ss = std::pow(cfg_.steady_slip_process_noise_per_sqrt_s, 2.0) * dt_s;
  ekf_predict(st.x, st.y, st.p, (1.0 - st.slip) * v_odo, v_odo, c, sn, dt_s, q_xy, q_ss);
  // lag-compensation history, in uncorrected coordinates
  hist_t_[hi_] = t_s;
  hist_x_[hi_] = x_ - cx_;
  hist_y_[hi_] = y_ - cy_;
  hist_sx_[hi_] = st.x - st.cx;
  hist_sy_[hi_] = st.y - st.cy;
  hi_ = (hi_ + 1) % kHistory;
  if (hn_ < kHistory) ++hn_;
  t_ = t_s;
  while (fix_count_ > 0) {
    const Fix f = fixes_[fix_head_];
    fix_head_ = (fix_head_ + 1) % kFixQueue;
    --fix_count_;
    apply_fix(f);
  }
  // per-wheel slip ratio from contact speeds
  const double half = 0.5 * w * d;
  v_g = (1.0 - slip_mean_) * v_odo;
  const double alpha = std::min(1.0, dt_s / cfg_.slip_filter_tau_s);
  slip_l_ += alpha * (slip_ratio(nu_l_mps, v_g - half) - slip_l_);
  slip_r_ += alpha * (slip_ratio(nu_r_mps, v_g + half) - slip_r_);
  const double v_gs = (1.0 - st.slip) * v_odo;
  steady_slip_l_ += alpha * (slip_ratio(nu_l_mps, v_gs - half) - steady_slip_l_);
  steady_slip_r_ += alpha * (slip_ratio(nu_r_mps, v_gs + half) - steady_slip_r_);

  out.x_m = x_;
  out.y_m = y_;
  out.theta_rad = theta_;
  out.v_mps = v_;
  out.w_radps = w_;
  out.slip_l = slip_l_;
  out.slip_r = slip_r_;
  out.slip_mean = slip_mean_;
}

double Estimator::position_sigma_m() const {
  return std::sqrt(std::max(0.0, 0.5 * (p_[0] + p_[3])));
}

double Estimator::slip_sigma() const { return std::sqrt(std::max(0.0, p_[5])); }

double Estimator::steady_slip_sigma() const {
  return std::sqrt(std::max(0.0, steady_.p[5]));
}

bool Estimator::restore_steady_slip(double mean, double sigma) {
  if (!(std::isfinite(mean) && std::isfinite(sigma) &&
        std::fabs(mean) <= kSteadySlipRestoreMax && sigma > 0.0 &&
        sigma <= kSteadySlipSigmaMax)) {
    return false;
  }
  steady_.slip = mean;
  steady_.p[2] = steady_.p[4] = 0.0;  // p02, p12: no tie to this start's position
  steady_.p[5] = sigma * sigma;
  return true;
}

}  // namespace slipd
