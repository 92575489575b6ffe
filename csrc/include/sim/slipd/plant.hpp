// Plant models: the paper's prescribed-slip model (Eq. 1-7) and a traction
// model with wheel inertia and Burckhardt friction. Both integrate with RK4 on
// sub-steps independent of the control rate.
#pragma once

#include "slipd/config.hpp"
#include "slipd/friction.hpp"

#include <array>

namespace slipd {

struct PlantState {
  double t_s = 0.0;
  Vec3 pose = Vec3::Zero();         // x [m], y [m], theta [rad] (continuous)
  Vec2 body = Vec2::Zero();         // ground-truth v [m/s], w [rad/s]
  Vec2 wheel_omega = Vec2::Zero();  // wheel angular speed [rad/s]
  Vec2 wheel_angle = Vec2::Zero();  // wheel angle [rad]
  Vec2 slip = Vec2::Zero();         // s_i = (nu_i - u_i)/max(|nu_i|,|u_i|,eps): u_i = (1 - s_i) nu_i
  Vec2 transient_slip = Vec2::Zero();// kappa_i, the relaxed slip the force follows (traction)
  Vec2 contact_force = Vec2::Zero();// longitudinal ground force per wheel [N]
  Vec2 mu_available = Vec2::Zero(); // peak mu of the surface under each wheel
};

class Plant {
 public:
  virtual ~Plant() = default;
  // Advance by dt under constant wheel torques tau [N m].
  virtual void step(const Vec2& tau, double dt) = 0;
  virtual const PlantState& state() const = 0;
  virtual void reset(const Vec3& pose, double v_mps) = 0;
  // The torque each wheel needs now to give rim acceleration a [m/s^2]: the
  // "unknown function" the network learns (controller Eq. 15 with a =
  // dnu_c + Lambda de), evaluated from the plant's true state.
  virtual Vec2 required_torque(const Vec2& rim_accel) const = 0;
};

struct PaperPlantParams {
  RobotParams robot{};
  double slip_amplitude = 0.2;        // paper slip s_p = a sin(v_i)
  double coulomb_n = 0.02;            // F(nu) = F_c sgn(nu)
  double disturbance_amplitude = 0.2; // tau_d = A sin(omega t)
  double disturbance_freq_radps = 1.0;
  double substep_s = 5e-4;
};

// Paper Eq. 1-7 in wheel space: M_bar dnu + F(nu) + tau_d = B_bar tau with
// M_bar = D (S^T M S) D, B_bar = D / r, D = diag(1 - s), and q-dot = S D nu.
class PaperPlant final : public Plant {
 public:
  explicit PaperPlant(const PaperPlantParams& p);
  void step(const Vec2& tau, double dt) override;
  const PlantState& state() const override { return state_; }
  void reset(const Vec3& pose, double v_mps) override;
  Vec2 required_torque(const Vec2& rim_accel) const override;
  // Slip in this project's convention from the paper's profile: the paper's
  // factor 1/(1 - s_p) equals (1 - s), so s = -s_p / (1 - s_p).
  Vec2 slip_of(const Vec2& nu) const;

 private:
  struct X {  // integrated state
    Vec3 pose;
    Vec2 nu;
  };
  X deriv(const X& x, const Vec2& tau, double t) const;
  void publish();

  PaperPlantParams p_;
  Mat2 m0_;  // S^T M S
  X x_{};
  PlantState state_{};
};

struct TractionPlantParams {
  // Paper Table 1 plus a wheel inertia: a 1e-4 kg m^2 rotor behind a 20:1
  // gear reflects 0.04 kg m^2, plus the wheel itself.
  RobotParams robot{69.263, 4.729, 0.0625, 0.412, 0.05};
  double driven_load_share = 0.8;     // share of m g on the two driven wheels
  double gravity_mps2 = 9.80665;
  double wheel_viscous_nms = 0.01;    // wheel bearing/gear viscous friction [N m s/rad]
  double wheel_coulomb_nm = 0.05;     // gear Coulomb friction [N m]
  double coulomb_smoothing_radps = 0.05;
  double body_drag_ns_per_m = 2.0;    // linear drag on v [N s/m]
  double yaw_drag_nms = 0.5;          // yaw drag on w [N m s/rad]
  double disturbance_amplitude_nm = 0.0;  // wheel load torque A sin(omega t)
  double disturbance_freq_radps = 1.0;
  double slip_speed_floor_mps = 0.01; // eps in the slip denominator
  // First-order tyre relaxation: the contact force follows a transient slip
  // kappa with d kappa/dt = (r Omega - u - D kappa) / sigma, D = max(|r Omega|,
  // |u|, eps), whose steady state is the slip s. It removes the stiffness of
  // the instantaneous slip law near zero speed: the tyre mode sits near 30 Hz
  // on dry floors, so RK4 at 1 ms is accurate (tests compare against 0.1 ms).
  double relaxation_length_m = 0.02;
  double substep_s = 1e-3;
  Floor floor{};
};

// Traction model (BRIEF section 3): wheels with inertia driven through a
// Burckhardt contact, body with mass and yaw inertia, no lateral slip.
class TractionPlant final : public Plant {
 public:
  explicit TractionPlant(const TractionPlantParams& p);
  void step(const Vec2& tau, double dt) override;
  const PlantState& state() const override { return state_; }
  void reset(const Vec3& pose, double v_mps) override;
  Vec2 required_torque(const Vec2& rim_accel) const override;
  const TractionPlantParams& params() const { return p_; }
  double normal_force_n() const { return normal_n_; }

 private:
  struct X {
    Vec3 pose;
    Vec2 body;   // v, w
    Vec2 omega;  // wheel speeds
    Vec2 angle;  // wheel angles
    Vec2 kappa;  // transient slip
  };
  struct Contact {
    Vec2 rim, contact_speed, denom, force;
  };
  Contact contact(const X& x, double c, double s) const;
  struct Heading {  // cos and sin of the heading
    double c = 1.0, s = 0.0;
    static Heading of(double theta);
    Heading rotated(double delta) const;
  };
  // dist: the disturbance torque at the stage's time, computed once per
  // distinct RK4 stage time rather than once per evaluation.
  X deriv(const X& x, const Vec2& tau, double dist, const Heading& h) const;
  Vec2 wheel_losses(const Vec2& omega, double dist) const;
  double disturbance(double t) const;
  void publish();

  double peak_at(double x, double y) const;

  TractionPlantParams p_;
  double normal_n_;  // normal load per driven wheel [N]
  // Peak mu of the base surface and of each patch, computed once (it takes a log).
  double base_peak_;
  std::array<double, kMaxPatches> patch_peak_{};
  X x_{};
  PlantState state_{};
  double dist_now_ = 0.0;       // disturbance torque at state_.t_s [N m]
  Heading heading_{};           // of x_.pose(2)
  Vec2 losses_ = Vec2::Zero();  // wheel losses at state_.t_s [N m]
};

}  // namespace slipd
