// Outer kinematic backstepping loop (paper Eq. 8-12, corrected in BRIEF s.2).
#pragma once

#include "slipd/config.hpp"

namespace slipd {

// Reference at one instant: pose and body velocity with their derivatives.
struct Reference {
  double x_m = 0, y_m = 0, theta_rad = 0;
  double v_mps = 0, w_radps = 0;
  double dv_mps2 = 0, dw_radps2 = 0;
};

// Measured state the outer loop needs.
struct PoseMeasurement {
  double x_m = 0, y_m = 0, theta_rad = 0;
};

struct KinematicOutput {
  Vec3 pose_error = Vec3::Zero();  // (x_e, y_e, th_e) in the robot frame, Eq. 8
  double v_c = 0, w_c = 0;         // Eq. 10
  double dv_c = 0, dw_c = 0;       // Eq. 11 (analytic)
  Vec2 nu_c = Vec2::Zero();        // wheel rim speed references [m/s]
  Vec2 dnu_c = Vec2::Zero();       // their derivatives [m/s^2]
};

// Wrap an angle to (-pi, pi].
double wrap_angle(double a);

// Body velocity (v [m/s], w [rad/s]) from wheel rim speeds (v_l, v_r).
Vec2 body_velocity(const Vec2& nu, double track_m);

// Eq. 8-12: pose error, velocity command and its analytic derivative, mapped
// to wheel space. nu is the measured rim speed pair used for (v, w) in Eq. 9.
KinematicOutput kinematic_step(const Reference& ref, const PoseMeasurement& pose,
                               const Vec2& nu, double k1, double k2, double k3,
                               double track_m);

}  // namespace slipd
