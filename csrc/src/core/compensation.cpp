#include "slipd/compensation.hpp"

#include <cmath>

namespace slipd {
namespace {

double clamp(double x, double lim) { return x > lim ? lim : (x < -lim ? -lim : x); }

Check bad(const char* name, const char* reason, double v) { return Check{false, name, reason, v}; }

bool in_range(double v, double lo, double hi) { return std::isfinite(v) && v >= lo && v <= hi; }

}  // namespace

Check validate_compensation_params(const CompensationParams& p) {
  if (!in_range(p.ki_along_1ps2, 0.0, 1e3)) return bad("ki_along_1ps2", "must be in [0, 1e3]", p.ki_along_1ps2);
  if (!in_range(p.ki_cross_1pm2s, 0.0, 1e3))
    return bad("ki_cross_1pm2s", "must be in [0, 1e3]", p.ki_cross_1pm2s);
  if (!in_range(p.integral_max_mps, 0.0, 10.0))
    return bad("integral_max_mps", "must be in [0, 10]", p.integral_max_mps);
  if (!in_range(p.integral_max_radps, 0.0, 50.0))
    return bad("integral_max_radps", "must be in [0, 50]", p.integral_max_radps);
  if (!in_range(p.v_max_mps, 0.0, 10.0)) return bad("v_max_mps", "must be in [0, 10]", p.v_max_mps);
  if (!in_range(p.v_margin, 0.0, 1.0)) return bad("v_margin", "must be in [0, 1]", p.v_margin);
  if (!in_range(p.slip_max, 0.0, 0.5)) return bad("slip_max", "must be in [0, 0.5]", p.slip_max);
  if (!(std::isfinite(p.slip_filter_tau_s) && p.slip_filter_tau_s > 0.0 &&
        p.slip_filter_tau_s <= 100.0))
    return bad("slip_filter_tau_s", "must be in (0, 100]", p.slip_filter_tau_s);
  return {};
}

void KinematicCompensator::apply(KinematicOutput& k, const Reference& ref, double slip_l,
                                 double slip_r, bool sliding_l, bool sliding_r, double track_m,
                                 double dt, bool hold) {
  const double xe = k.pose_error(0), ye = k.pose_error(1);
  const double vr = ref.v_mps;
  // Integral terms of the extended Eq. 10 with the integrals so far; a term
  // at its bound contributes no derivative.
  double v_int = p_.ki_along_1ps2 * s_.z_along_ms;
  double dv_int = p_.ki_along_1ps2 * xe;
  if (std::fabs(v_int) >= p_.integral_max_mps) {
    v_int = clamp(v_int, p_.integral_max_mps);
    dv_int = 0.0;
  }
  double w_int = p_.ki_cross_1pm2s * vr * s_.z_cross_ms;
  double dw_int = p_.ki_cross_1pm2s * (ref.dv_mps2 * s_.z_cross_ms + vr * ye);
  if (std::fabs(w_int) >= p_.integral_max_radps) {
    w_int = clamp(w_int, p_.integral_max_radps);
    dw_int = 0.0;
  }
  double v_c = k.v_c + v_int, dv_c = k.dv_c + dv_int;
  const double w_c = k.w_c + w_int, dw_c = k.dw_c + dw_int;
  // Velocity limit on the outer loop's command.
  bool limited = false;
  if (p_.v_max_mps > 0.0) {
    const double lim = p_.v_max_mps * (1.0 + p_.v_margin);
    if (std::fabs(v_c) > lim) {
      v_c = clamp(v_c, lim);
      dv_c = 0.0;
      limited = true;
    }
  }
  // Conditional integration (anti-windup): nothing accumulates while the
  // command or the torque is at a limit.
  if (!hold && !limited) {
    s_.z_along_ms += xe * dt;
    s_.z_cross_ms += ye * dt;
  }
  k.v_c = v_c;
  k.w_c = w_c;
  k.dv_c = dv_c;
  k.dw_c = dw_c;
  // Eq. 12, then the slip correction of Eq. 7: nu_c,i = u_c,i / (1 - s_i).
  const double half = 0.5 * track_m;
  double gl = 1.0, gr = 1.0;
  if (p_.slip) {
    // Steady slip: a first-order low-pass of the clamped estimate while the
    // reference moves (a slip ratio at rest means nothing), held while the
    // wheel slides. (A running mean over the first seconds converged worse
    // with 20 Hz fixes: the estimate is biased while the EKF catches up at
    // low speed, and a mean weights those samples most.)
    if (std::fabs(vr) >= kMovingMps) {
      s_.slip_time_s += dt;
      const double span = p_.slip_filter_tau_s;
      const double a = dt < span ? dt / span : 1.0;
      if (!sliding_l && std::isfinite(slip_l))
        s_.slip_l += a * (clamp(slip_l, p_.slip_max) - s_.slip_l);
      if (!sliding_r && std::isfinite(slip_r))
        s_.slip_r += a * (clamp(slip_r, p_.slip_max) - s_.slip_r);
    }
    gl = 1.0 / (1.0 - s_.slip_l);
    gr = 1.0 / (1.0 - s_.slip_r);
  }
  k.nu_c = Vec2(gl * (v_c - w_c * half), gr * (v_c + w_c * half));
  k.dnu_c = Vec2(gl * (dv_c - dw_c * half), gr * (dv_c + dw_c * half));
  s_.v_int_mps = v_int;
  s_.w_int_radps = w_int;
  s_.v_limited = limited;
}

}  // namespace slipd
