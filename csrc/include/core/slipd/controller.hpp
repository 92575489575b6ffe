// Inner torque loop (paper Eq. 13-20) on top of the outer kinematic loop, with
// the baselines behind the same interface. Real-time path: no allocation, no
// exceptions; errors come back as StepStatus.
#pragma once

#include <array>
#include <mutex>

#include "slipd/config.hpp"
#include "slipd/kinematics.hpp"

namespace slipd {

Check validate_gains(const Gains& g);
Check validate_robot(const RobotParams& p);
Check validate_layout(const RbfLayout& layout, ControllerKind kind);

struct StepDiagnostics {
  StepStatus status = StepStatus::kOk;
  Vec2 tau = Vec2::Zero();         // applied wheel torques after the limit [N m]
  Vec2 tau_unsat = Vec2::Zero();   // law output before the limit [N m]
  Vec2 r = Vec2::Zero();           // filtered error, Eq. 14 [m/s]
  Vec2 e = Vec2::Zero();           // wheel path error (integral) [m], after this step
  Vec2 de = Vec2::Zero();          // wheel speed error nu_c - nu [m/s]
  Vec2 g_hat = Vec2::Zero();       // network output W^T phi [N m]
  Vec2 robust = Vec2::Zero();      // sliding term [N m]
  Vec2 nu_c = Vec2::Zero();        // wheel speed reference [m/s]
  Vec2 dnu_c = Vec2::Zero();       // its derivative [m/s^2]
  Vec3 pose_error = Vec3::Zero();  // (x_e, y_e, th_e) [m, m, rad]
  double weight_norm = 0.0;        // ||W||_F after this step
  std::array<bool, 2> saturated{{false, false}};
  bool adapted = false;            // weights changed this step
};

// Gaussian activations phi_j(x) = exp(-||x - c_j||^2 / b_j^2), paper Eq. 17.
// Writes the first layout.n_nodes entries of phi.
void rbf_activations(const RbfLayout& layout, const InputVec& x_normalised, NodeVec& phi);

class Controller {
 public:
  // Arguments must have passed the validate_* checks.
  Controller(ControllerKind kind, const RobotParams& robot, const Gains& gains,
             const RbfLayout& layout);

  // Full step: outer loop (Eq. 8-12) then inner loop (Eq. 13-20).
  StepStatus step(const Reference& ref, const PoseMeasurement& pose, const Vec2& nu, double dt,
                  StepDiagnostics& out);
  // Inner loop only, from a wheel-speed reference (paper section 4 simulation).
  StepStatus step_wheel(const Vec2& nu, const Vec2& nu_c, const Vec2& dnu_c, double dt,
                        StepDiagnostics& out);

  // Validates and, if valid, replaces the gains between two steps.
  Check set_gains(const Gains& g);
  Gains gains() const;

  // Weights are N x 2 (only the first n_nodes rows are meaningful).
  WeightMat weights() const;
  void set_weights(const WeightMat& w);
  Vec2 integral_error() const;
  void reset();

  ControllerKind kind() const { return kind_; }
  const RbfLayout& layout() const { return layout_; }
  const RobotParams& robot() const { return robot_; }
  bool uses_network() const {
    return kind_ == ControllerKind::kNN || kind_ == ControllerKind::kNNNoRobust ||
           kind_ == ControllerKind::kNNResidual;
  }

 private:
  StepStatus inner_step(const Vec2& nu, const Vec2& nu_c, const Vec2& dnu_c, double dt,
                        StepDiagnostics& out);

  ControllerKind kind_;
  RobotParams robot_;
  RbfLayout layout_;
  Mat2 nominal_inertia_;  // S^T M S + I_w/r^2, the kCT model [kg]

  mutable std::mutex mutex_;  // held for a whole step; set_gains waits for its end
  Gains gains_;
  Vec2 e_ = Vec2::Zero();
  WeightMat w_ = WeightMat::Zero();
  NodeVec phi_ = NodeVec::Zero();
};

}  // namespace slipd
