#include "slipd/kinematics.hpp"

#include <cmath>

namespace slipd {

double wrap_angle(double a) {
  constexpr double kPi = 3.14159265358979323846;
  double w = std::fmod(a + kPi, 2.0 * kPi);
  if (w < 0) w += 2.0 * kPi;
  w -= kPi;
  // fmod maps +pi to -pi; the convention is (-pi, pi].
  return w == -kPi ? kPi : w;
}

Vec2 body_velocity(const Vec2& nu, double track_m) {
  return Vec2(0.5 * (nu(0) + nu(1)), (nu(1) - nu(0)) / track_m);
}

KinematicOutput kinematic_step(const Reference& ref, const PoseMeasurement& pose,
                               const Vec2& nu, double k1, double k2, double k3,
                               double track_m) {
  KinematicOutput out;
  const double c = std::cos(pose.theta_rad), s = std::sin(pose.theta_rad);
  const double dx = ref.x_m - pose.x_m, dy = ref.y_m - pose.y_m;
  // Eq. 8: error in the robot frame.
  const double xe = c * dx + s * dy;
  const double ye = -s * dx + c * dy;
  const double the = wrap_angle(ref.theta_rad - pose.theta_rad);
  out.pose_error = Vec3(xe, ye, the);

  const Vec2 body = body_velocity(nu, track_m);
  const double v = body(0), w = body(1);
  const double vr = ref.v_mps, wr = ref.w_radps;
  const double cth = std::cos(the), sth = std::sin(the);

  // Eq. 9: error dynamics (signs corrected).
  const double dxe = w * ye - v + vr * cth;
  const double dye = -w * xe + vr * sth;
  const double dthe = wr - w;

  // Eq. 10: velocity command.
  out.v_c = vr * cth + k1 * xe;
  out.w_c = wr + k2 * vr * ye + k3 * vr * sth;

  // Eq. 11: analytic time derivative along the error dynamics.
  out.dv_c = ref.dv_mps2 * cth - vr * sth * dthe + k1 * dxe;
  out.dw_c = ref.dw_radps2 + k2 * (ref.dv_mps2 * ye + vr * dye) +
             k3 * (ref.dv_mps2 * sth + vr * cth * dthe);

  const double half = 0.5 * track_m;
  out.nu_c = Vec2(out.v_c - out.w_c * half, out.v_c + out.w_c * half);
  out.dnu_c = Vec2(out.dv_c - out.dw_c * half, out.dv_c + out.dw_c * half);
  return out;
}

}  // namespace slipd
