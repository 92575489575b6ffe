// Slip compensation in the kinematic loop, applied by the
// Cycle between the paper's outer loop (Eq. 8-12) and its inner loop
// (Eq. 13-20). The paper's Eq. 10 has proportional action only, so a steady
// slip s (or a wheel radius off by the same ratio) leaves a steady lag
// x_e = s v_r / k1. Three terms, each opt-in:
//
//  * integral action (Eq. 10 with integrals of the Eq. 8 errors):
//      v_c = v_r cos th_e + k1 x_e + k_ix z_x,            z_x = int x_e dt
//      w_c = w_r + k2 v_r y_e + k3 v_r sin th_e + k_iy v_r z_y,  z_y = int y_e dt
//    and their derivatives (Eq. 11) gain k_ix x_e and k_iy (dv_r z_y + v_r y_e);
//  * velocity limit: |v_c| <= v_max (1 + margin); at the limit dv_c = 0, so
//    a reference the robot cannot follow is slowed, not chased;
//  * slip correction (paper Eq. 7: the ground speed of wheel i is
//    u_i = (1 - s_i) nu_i): the wheel references of Eq. 12 become
//    nu_c,i / (1 - s_i) with s_i the steady part of the estimator's slip
//    (its steady-slip channel, estimator.hpp: the fast channel's slip
//    swings by +-0.1 between 5 mm fixes, and that noise in the wheel
//    references cost more tracking than a 3 % radius error):
//    low-passed (slip_filter_tau_s) while the reference moves, held while
//    the traction estimator judges the wheel sliding, clamped to
//    +-slip_max, and kept from one run to the next. A sliding wheel's slip
//    is not steady, and asking it for more speed would only make it slide
//    more (positive feedback measured on ice); that slip is the governor's.
//    s_i is taken as constant over a period, so dnu_c,i scales the same way.
//
// Anti-windup: the integrals stop while the velocity limit holds, while the
// torque was saturated or rate-limited in the period before, and each
// integral term is clamped (|k_ix z_x| <= integral_max_mps, |k_iy v_r z_y|
// <= integral_max_radps). No allocation; plain arithmetic.
#pragma once

#include "slipd/config.hpp"
#include "slipd/kinematics.hpp"

namespace slipd {

struct CompensationParams {
  bool enabled = false;             // off: the paper's Eq. 10-12 unchanged
  double ki_along_1ps2 = 1.0;       // k_ix [1/s^2]; 0 = no along-track integral
  double ki_cross_1pm2s = 2.0;      // k_iy [1/(m^2 s)]; 0 = no cross-track integral
  double integral_max_mps = 0.1;    // bound on k_ix z_x [m/s]
  double integral_max_radps = 0.2;  // bound on k_iy v_r z_y [rad/s]
  double v_max_mps = 1.0;           // limit on |v_c| is v_max_mps (1 + v_margin); 0 = none
  double v_margin = 0.1;            // [-]
  bool slip = true;                 // nu_c,i / (1 - s_i)
  double slip_max = 0.05;           // |s_i| used at most [-]
  double slip_filter_tau_s = 0.25;  // low-pass of the slip used [s]
};

Check validate_compensation_params(const CompensationParams& p);

// What the compensation did in the last period (telemetry, tests).
struct CompensationState {
  double z_along_ms = 0.0;   // z_x = int x_e dt [m s]
  double z_cross_ms = 0.0;   // z_y = int y_e dt [m s]
  double v_int_mps = 0.0;    // k_ix z_x as applied [m/s]
  double w_int_radps = 0.0;  // k_iy v_r z_y as applied [rad/s]
  double slip_l = 0.0;       // s_i as applied (filtered, clamped) [-]
  double slip_r = 0.0;
  bool v_limited = false;    // |v_c| was clamped
  double slip_time_s = 0.0;  // time the slip filter has averaged over [s]
};

class KinematicCompensator {
 public:
  // p must have passed validate_compensation_params.
  explicit KinematicCompensator(const CompensationParams& p) : p_(p) {}

  // Rewrites k (the output of kinematic_step for ref) in place: v_c, w_c,
  // dv_c, dw_c, nu_c, dnu_c. slip_*: the estimator's per-wheel slip;
  // sliding_*: the traction estimator's judgement (holds that wheel's
  // filtered slip); hold: the torque was saturated or limited last period
  // (no integration).
  void apply(KinematicOutput& k, const Reference& ref, double slip_l, double slip_r,
             bool sliding_l, bool sliding_r, double track_m, double dt, bool hold);
  // A new run (the drives arm): the integrals restart; the steady slip,
  // a property of the robot and its floor, is kept.
  void reset() {
    const CompensationState kept = s_;
    s_ = CompensationState{};
    s_.slip_l = kept.slip_l;
    s_.slip_r = kept.slip_r;
    s_.slip_time_s = kept.slip_time_s;
  }
  // Everything back to zero, the steady slip too.
  void forget() { s_ = CompensationState{}; }
  // Below this reference speed the slip filter holds [m/s].
  static constexpr double kMovingMps = 0.05;

  const CompensationParams& params() const { return p_; }
  const CompensationState& state() const { return s_; }

 private:
  CompensationParams p_;
  CompensationState s_{};
};

}  // namespace slipd
