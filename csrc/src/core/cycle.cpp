#include "slipd/cycle.hpp"

#include <cmath>

namespace slipd {

namespace {

bool finite_pos(double v) { return std::isfinite(v) && v > 0.0; }

}  // namespace

Check validate_cycle_params(const CycleParams& p) {
  if (!finite_pos(p.tau_max_nm)) return {false, "tau_max_nm", "must be finite and > 0", p.tau_max_nm};
  if (!finite_pos(p.torque_rate_max_nm_per_s))
    return {false, "torque_rate_max_nm_per_s", "must be finite and > 0",
            p.torque_rate_max_nm_per_s};
  if (!finite_pos(p.nominal_dt_s))
    return {false, "nominal_dt_s", "must be finite and > 0", p.nominal_dt_s};
  if (p.traction_every < 1 || p.traction_every > 1000)
    return {false, "traction_every", "must be in [1, 1000]",
            static_cast<double>(p.traction_every)};
  if (!finite_pos(p.tracking_error_max_m))
    return {false, "tracking_error_max_m", "must be finite and > 0", p.tracking_error_max_m};
  if (!finite_pos(p.heading_error_max_rad))
    return {false, "heading_error_max_rad", "must be finite and > 0", p.heading_error_max_rad};
  if (!(p.weight_norm_max > 0.0))
    return {false, "weight_norm_max", "must be > 0", p.weight_norm_max};
  if (!(finite_pos(p.dt_max_s) && p.dt_max_s >= p.nominal_dt_s))
    return {false, "dt_max_s", "must be finite and >= nominal_dt_s", p.dt_max_s};
  if (!finite_pos(p.wheel_speed_max_mps))
    return {false, "wheel_speed_max_mps", "must be finite and > 0", p.wheel_speed_max_mps};
  return validate_compensation_params(p.compensation);
}

const char* cycle_status_name(CycleStatus s) {
  switch (s) {
    case CycleStatus::kOk: return "OK";
    case CycleStatus::kBadTime: return "BAD_TIME";
    case CycleStatus::kBadWheelSpeed: return "BAD_WHEEL_SPEED";
    case CycleStatus::kBadImu: return "BAD_IMU";
    case CycleStatus::kNoGovernor: return "NO_GOVERNOR";
    case CycleStatus::kControllerRejectedInput: return "CONTROLLER_REJECTED_INPUT";
    case CycleStatus::kTrackingError: return "TRACKING_ERROR";
    case CycleStatus::kHeadingError: return "HEADING_ERROR";
    case CycleStatus::kWeightNorm: return "WEIGHT_NORM";
  }
  return "?";
}

Cycle::Cycle(Controller& controller, Estimator& estimator,
             const TractionEstimatorParams& tp, const CycleParams& params)
    : controller_(controller),
      estimator_(estimator),
      traction_(tp),
      p_(params),
      inv_radius_(1.0 / tp.wheel_radius_m),
      step_nm_(params.torque_rate_max_nm_per_s * params.nominal_dt_s),
      comp_(params.compensation) {
  const TractionEstimate& e = traction_.estimate();
  tr_out_ = {e.mu_hat[0], e.mu_hat[1], e.confidence[0], e.confidence[1], e.body_speed_mps,
             e.mu_shown[0] < e.mu_shown[1] ? e.mu_shown[0] : e.mu_shown[1],
             e.sliding[0] || e.sliding[1] ? 1.0 : 0.0};
  std::lock_guard<std::mutex> est_lock(estimator_.mutex());
  fixes_seen_ = estimator_.fixes_used();
}

bool Cycle::add_fix(double x_m, double y_m, double t_s, double sigma_m) {
  std::lock_guard<std::mutex> lock(estimator_.mutex());
  return estimator_.add_fix(x_m, y_m, t_s, sigma_m);
}

bool Cycle::set_tau_max(double tau_max_nm) {
  if (!(std::isfinite(tau_max_nm) && tau_max_nm > 0.0)) return false;
  std::lock_guard<std::mutex> lock(mutex_);
  p_.tau_max_nm = tau_max_nm;
  return true;
}

double Cycle::tau_max_nm() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return p_.tau_max_nm;
}

bool Cycle::torque_limited() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return limited_;
}

void Cycle::arm() {
  std::lock_guard<std::mutex> lock(mutex_);
  std::lock_guard<std::mutex> est_lock(estimator_.mutex());
  lim_l_ = lim_r_ = 0.0;
  limited_ = false;
  traction_.reset();
  const TractionEstimate& e = traction_.estimate();
  tr_out_ = {e.mu_hat[0], e.mu_hat[1], e.confidence[0], e.confidence[1], e.body_speed_mps,
             e.mu_shown[0] < e.mu_shown[1] ? e.mu_shown[0] : e.mu_shown[1],
             e.sliding[0] || e.sliding[1] ? 1.0 : 0.0};
  sent_l_ = sent_r_ = 0.0;
  fixes_seen_ = estimator_.fixes_used();
  tr_n_ = 0;
  tr_dt_ = tr_tl_ = tr_tr_ = 0.0;
  comp_.reset();
}

void Cycle::zero_torque() {
  std::lock_guard<std::mutex> lock(mutex_);
  lim_l_ = lim_r_ = 0.0;
  limited_ = false;
  sent_l_ = sent_r_ = 0.0;
}

void Cycle::set_torque_sent(double tau_l_nm, double tau_r_nm) {
  std::lock_guard<std::mutex> lock(mutex_);
  sent_l_ = tau_l_nm;
  sent_r_ = tau_r_nm;
}

void Cycle::set_governor(Governor* governor, double stop_decel_mps2) {
  std::lock_guard<std::mutex> lock(mutex_);
  governor_ = governor;
  stop_decel_mps2_ = stop_decel_mps2;
  time_scale_ = 1.0;
  lead_ = vtime_ = s_ref_ = s_robot_ = 0.0;
}

bool Cycle::has_governor() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return governor_ != nullptr;
}

void Cycle::reset_estimator(double x_m, double y_m, double theta_rad, bool theta_known) {
  std::lock_guard<std::mutex> lock(mutex_);
  std::lock_guard<std::mutex> est_lock(estimator_.mutex());
  estimator_.reset(x_m, y_m, theta_rad, theta_known);
  fixes_seen_ = estimator_.fixes_used();
}

TractionEstimate Cycle::traction_estimate() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return traction_.estimate();
}

CompensationState Cycle::compensation_state() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return comp_.state();
}

long Cycle::steps() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return steps_;
}

// The limiter (tests/reference/limiter_ref.py): clamp to +-tau_max, then the change to
// +-rate * dt from the last output. Python's min(max(x, lo), hi) for finite
// numbers is exactly these comparisons.
void Cycle::apply_limiter(double law_l, double law_r) {
  const double m = p_.tau_max_nm, s = step_nm_;
  const double lo = lim_l_;
  double tl = law_l < -m ? -m : law_l;
  tl = m < tl ? m : tl;
  tl = tl < lo - s ? lo - s : tl;
  tl = lo + s < tl ? lo + s : tl;
  const double ro = lim_r_;
  double tr = law_r < -m ? -m : law_r;
  tr = m < tr ? m : tr;
  tr = tr < ro - s ? ro - s : tr;
  tr = ro + s < tr ? ro + s : tr;
  limited_ = tl != law_l || tr != law_r;
  lim_l_ = tl;
  lim_r_ = tr;
}

CycleStatus Cycle::step(const CycleInput& in, CycleOutput& out, double* row) {
  std::lock_guard<std::mutex> lock(mutex_);
  std::lock_guard<std::mutex> est_lock(estimator_.mutex());
  out.tau_l_nm = out.tau_r_nm = 0.0;
  out.final = false;
  const auto refuse = [&](CycleStatus s) {
    out.status = s;
    write_row(row, in, s, false, false, false);
    return s;
  };
  // -- input checks (loop _check_inputs, numeric part): nothing changes ------
  if (!std::isfinite(in.t_s) || !(std::isfinite(in.dt_s) && in.dt_s > 0.0 &&
                                  in.dt_s <= p_.dt_max_s))
    return refuse(CycleStatus::kBadTime);
  double nu_l = in.nu_l_mps, nu_r = in.nu_r_mps;
  const bool ok_l = std::isfinite(nu_l) && std::fabs(nu_l) <= p_.wheel_speed_max_mps;
  const bool ok_r = std::isfinite(nu_r) && std::fabs(nu_r) <= p_.wheel_speed_max_mps;
  if (in.powered && !(ok_l && ok_r)) return refuse(CycleStatus::kBadWheelSpeed);
  // Unpowered, a missing or absurd speed is taken as standing still (the loop:
  // NaN -> 0).
  if (!ok_l) nu_l = 0.0;
  if (!ok_r) nu_r = 0.0;
  double yaw = in.imu_yaw_rad, rate = in.imu_rate_radps;
  if (!in.imu_fresh) {
    yaw = rate = std::nan("");  // stale: heading from odometry
  } else if (!(std::isfinite(yaw) && std::isfinite(rate))) {
    if (in.powered) return refuse(CycleStatus::kBadImu);
    yaw = rate = std::nan("");  // outside DRIVING a bad IMU value is only ignored
  }
  if (in.control && in.governed && governor_ == nullptr) return refuse(CycleStatus::kNoGovernor);
  if (in.control && !in.governed && in.ref == nullptr)
    return refuse(CycleStatus::kControllerRejectedInput);

  ++steps_;
  // -- state estimate: pose, body velocity, slip ------------------------------
  estimator_.update(in.t_s, in.dt_s, nu_l, nu_r, yaw, rate, est_out_);
  nu_l_ = nu_l;
  nu_r_ = nu_r;

  // -- traction estimator (loop _traction): torque sent last period = applied
  // over the period that just ended, time-weighted over traction_every periods.
  bool tr_updated = false;
  if (in.powered) {
    const double dt = in.dt_s;
    tr_dt_ += dt;
    tr_tl_ += sent_l_ * dt;
    tr_tr_ += sent_r_ * dt;
    ++tr_n_;
    if (tr_n_ >= p_.traction_every) {
      const double span = tr_dt_;
      const double tl = tr_tl_ / span, tr = tr_tr_ / span;
      tr_n_ = 0;
      tr_dt_ = tr_tl_ = tr_tr_ = 0.0;
      const long n = estimator_.fixes_used();
      const bool fresh = n != fixes_seen_;
      fixes_seen_ = n;
      const double k = inv_radius_;
      traction_.update(span, tl, tr, nu_l * k, nu_r * k, estimator_.fix_now_x_m(),
                       estimator_.fix_now_y_m(), estimator_.theta_rad(), estimator_.w_radps(),
                       fresh);
      const TractionEstimate& e = traction_.estimate();
      tr_out_ = {e.mu_hat[0], e.mu_hat[1], e.confidence[0], e.confidence[1], e.body_speed_mps,
                 e.mu_shown[0] < e.mu_shown[1] ? e.mu_shown[0] : e.mu_shown[1],
                 e.sliding[0] || e.sliding[1] ? 1.0 : 0.0};
      // A slide moves the robot where the odometry does not say: the pose's
      // uncertainty grows by it, so that the fixes after it are fused.
      estimator_.widen_for_slide(e.body_speed_mps, e.sliding[0] || e.sliding[1],
                                 traction_.params().slip_speed_threshold_mps, span);
      tr_updated = true;
    }
  }

  if (!in.control) {
    // ARMING sends zero torque; unpowered nothing is sent.
    if (in.powered) sent_l_ = sent_r_ = 0.0;
    out.status = CycleStatus::kOk;
    write_row(row, in, CycleStatus::kOk, false, false, tr_updated);
    return CycleStatus::kOk;
  }

  // -- reference (loop _reference / _governed) --------------------------------
  bool final;
  if (in.governed) {
    Governor& g = *governor_;
    std::lock_guard<std::mutex> gov_lock(g.mutex());
    if (in.stopping && !g.stopping()) g.stop(stop_decel_mps2_);
    const double mu_l = tr_out_[0], mu_r = tr_out_[1], c_l = tr_out_[2], c_r = tr_out_[3];
    // The smaller wheel's grip and confidence; the grip in use (mu_shown) is
    // what the floor has shown unless a wheel slides (the governor's probing).
    g.update(in.dt_s, estimator_.x_m(), estimator_.y_m(), tr_out_[4], mu_l < mu_r ? mu_l : mu_r,
             c_l < c_r ? c_l : c_r, tr_out_[5], tr_out_[6] != 0.0);
    const GovernorOutput& o = g.output();
    ref_ = o.ref;
    time_scale_ = o.time_scale;
    lead_ = o.lead_m;
    vtime_ = o.virtual_time_s;
    s_ref_ = o.s_ref_m;
    s_robot_ = o.s_robot_m;
    final = o.done;
  } else {
    for (int i = 0; i < 7; ++i) ref_[static_cast<std::size_t>(i)] = in.ref[i];
    final = in.ref_final;
  }

  // -- controller, paper Eq. 8-20 ----------------------------------------------
  const Reference r{ref_[0], ref_[1], ref_[2], ref_[3], ref_[4], ref_[5], ref_[6]};
  const PoseMeasurement pose{estimator_.x_m(), estimator_.y_m(), estimator_.theta_rad()};
  const Vec2 nu(nu_l, nu_r);
  StepStatus st;
  const bool finite_ref = std::isfinite(r.x_m) && std::isfinite(r.y_m) &&
                          std::isfinite(r.theta_rad) && std::isfinite(r.v_mps) &&
                          std::isfinite(r.w_radps) && std::isfinite(r.dv_mps2) &&
                          std::isfinite(r.dw_radps2);
  const bool finite_pose =
      std::isfinite(pose.x_m) && std::isfinite(pose.y_m) && std::isfinite(pose.theta_rad);
  if (p_.compensation.enabled && finite_ref && finite_pose) {
    // Eq. 8-12, the compensation of compensation.hpp (integral action,
    // velocity limit, Eq. 7 slip correction), then the inner loop Eq. 13-20.
    // Anti-windup: the torque of the period before was saturated or limited.
    const bool hold = limited_ || diag_.saturated[0] || diag_.saturated[1];
    const Gains g = controller_.gains();
    const double track = controller_.robot().track_m;
    KinematicOutput k = kinematic_step(r, pose, nu, g.k1, g.k2, g.k3, track);
    const TractionEstimate& te = traction_.estimate();
    // The steady-slip channel's slips: the fast channel's s_bar swings by
    // +-0.1 between 5 mm fixes, and wheel references scaled by that noise
    // cost more tracking than a 3 % radius error (estimator.hpp).
    comp_.apply(k, r, estimator_.steady_slip_l(), estimator_.steady_slip_r(), te.sliding[0],
                te.sliding[1], track, in.dt_s, hold);
    st = controller_.step_wheel(nu, k.nu_c, k.dnu_c, in.dt_s, diag_);
    diag_.pose_error = k.pose_error;
  } else {
    // The paper's law as it stands (and any refusal of bad input).
    st = controller_.step(r, pose, nu, in.dt_s, diag_);
  }
  if (st != StepStatus::kOk) {
    // The loop sends zero torque and faults; the limiter is reset with it.
    sent_l_ = sent_r_ = 0.0;
    out.status = CycleStatus::kControllerRejectedInput;
    write_row(row, in, out.status, final, true, tr_updated);
    return out.status;
  }

  // -- torque and torque-rate limits, then the checks (loop _drive) -----------
  apply_limiter(diag_.tau(0), diag_.tau(1));
  sent_l_ = lim_l_;
  sent_r_ = lim_r_;
  out.tau_l_nm = lim_l_;
  out.tau_r_nm = lim_r_;
  out.final = final;
  CycleStatus s = CycleStatus::kOk;
  const double err = std::hypot(diag_.pose_error(0), diag_.pose_error(1));
  if (err > p_.tracking_error_max_m) {
    s = CycleStatus::kTrackingError;
  } else if (std::fabs(diag_.pose_error(2)) > p_.heading_error_max_rad) {
    s = CycleStatus::kHeadingError;
  } else if (!(diag_.weight_norm <= p_.weight_norm_max)) {
    s = CycleStatus::kWeightNorm;
  }
  out.status = s;
  write_row(row, in, s, final, true, tr_updated);
  return s;
}

void Cycle::write_row(double* row, const CycleInput& in, CycleStatus s, bool final,
                      bool controlled, bool traction_updated) const {
  if (row == nullptr) return;
  const auto b = [](bool v) { return v ? 1.0 : 0.0; };
  row[0] = in.t_s;
  row[1] = estimator_.x_m();
  row[2] = estimator_.y_m();
  row[3] = estimator_.theta_rad();
  row[4] = estimator_.v_mps();
  row[5] = estimator_.w_radps();
  row[6] = nu_l_;
  row[7] = nu_r_;
  for (int i = 0; i < 7; ++i) row[8 + i] = ref_[static_cast<std::size_t>(i)];
  for (int i = 0; i < 3; ++i) row[15 + i] = diag_.pose_error(i);
  row[18] = diag_.nu_c(0);
  row[19] = diag_.nu_c(1);
  row[20] = diag_.tau(0);
  row[21] = diag_.tau(1);
  row[22] = sent_l_;
  row[23] = sent_r_;
  row[24] = diag_.g_hat(0);
  row[25] = diag_.g_hat(1);
  row[26] = diag_.weight_norm;
  row[27] = b(diag_.saturated[0] || diag_.saturated[1]);
  row[28] = b(limited_);
  row[29] = estimator_.slip_l();
  row[30] = estimator_.slip_r();
  row[31] = estimator_.slip_mean();
  const TractionEstimate& e = traction_.estimate();
  row[32] = e.mu_hat[0];
  row[33] = e.mu_hat[1];
  row[34] = e.confidence[0];
  row[35] = e.confidence[1];
  row[36] = e.mu_obs[0];
  row[37] = e.mu_obs[1];
  row[38] = b(e.sliding[0]);
  row[39] = b(e.sliding[1]);
  row[40] = e.body_speed_mps;
  row[41] = time_scale_;
  row[42] = lead_;
  row[43] = vtime_;
  row[44] = s_ref_;
  row[45] = s_robot_;
  row[46] = b(estimator_.heading_from_imu());
  row[47] = static_cast<double>(estimator_.fixes_used());
  row[48] = static_cast<double>(static_cast<int>(s));
  row[49] = b(final);
  row[50] = b(controlled);
  row[51] = b(traction_updated);
  row[52] = b(in.governed && controlled);
  row[53] = static_cast<double>(static_cast<int>(diag_.status));
}

}  // namespace slipd
