#include <cmath>
#include <limits>

#include "slipd/plant.hpp"

namespace slipd {
namespace {
double sgn(double x) { return (x > 0.0) - (x < 0.0); }
}  // namespace

PaperPlant::PaperPlant(const PaperPlantParams& p) : p_(p) {
  const RobotParams& r = p.robot;
  const double m4 = r.mass_kg / 4.0;
  const double id2 = r.yaw_inertia_kg_m2 / (r.track_m * r.track_m);
  m0_ << m4 + id2, m4 - id2, m4 - id2, m4 + id2;
  reset(Vec3::Zero(), 0.0);
}

Vec2 PaperPlant::slip_of(const Vec2& nu) const {
  Vec2 s;
  for (int i = 0; i < 2; ++i) {
    const double sp = p_.slip_amplitude * std::sin(nu(i));
    s(i) = -sp / (1.0 - sp);
  }
  return s;
}

PaperPlant::X PaperPlant::deriv(const X& x, const Vec2& tau, double t) const {
  const Vec2 s = slip_of(x.nu);
  const Vec2 d = Vec2::Ones() - s;  // D = diag(1 - s)
  const Mat2 m_bar = d.asDiagonal() * m0_ * d.asDiagonal();
  const double dist = p_.disturbance_amplitude * std::sin(p_.disturbance_freq_radps * t);
  const Vec2 friction(p_.coulomb_n * sgn(x.nu(0)), p_.coulomb_n * sgn(x.nu(1)));
  const Vec2 b_tau = d.cwiseProduct(tau) / p_.robot.wheel_radius_m;
  X dx;
  dx.nu = m_bar.inverse() * (b_tau - friction - Vec2::Constant(dist));
  // q-dot = S D nu.
  const Vec2 ground = d.cwiseProduct(x.nu);
  const double v = 0.5 * (ground(0) + ground(1));
  const double w = (ground(1) - ground(0)) / p_.robot.track_m;
  dx.pose << v * std::cos(x.pose(2)), v * std::sin(x.pose(2)), w;
  return dx;
}

void PaperPlant::step(const Vec2& tau, double dt) {
  const int n = dt <= p_.substep_s ? 1 : static_cast<int>(std::ceil(dt / p_.substep_s - 1e-9));
  const double h = dt / n;
  double t = state_.t_s;
  for (int i = 0; i < n; ++i) {
    const X k1 = deriv(x_, tau, t);
    const X x2{x_.pose + 0.5 * h * k1.pose, x_.nu + 0.5 * h * k1.nu};
    const X k2 = deriv(x2, tau, t + 0.5 * h);
    const X x3{x_.pose + 0.5 * h * k2.pose, x_.nu + 0.5 * h * k2.nu};
    const X k3 = deriv(x3, tau, t + 0.5 * h);
    const X x4{x_.pose + h * k3.pose, x_.nu + h * k3.nu};
    const X k4 = deriv(x4, tau, t + h);
    x_.pose += (h / 6.0) * (k1.pose + 2.0 * k2.pose + 2.0 * k3.pose + k4.pose);
    x_.nu += (h / 6.0) * (k1.nu + 2.0 * k2.nu + 2.0 * k3.nu + k4.nu);
    state_.wheel_angle += (h / p_.robot.wheel_radius_m) * x_.nu;  // rim travel to angle
    t += h;
  }
  state_.t_s = t;
  publish();
}

void PaperPlant::reset(const Vec3& pose, double v_mps) {
  x_.pose = pose;
  x_.nu = Vec2::Constant(v_mps);
  state_ = PlantState{};
  publish();
}

void PaperPlant::publish() {
  state_.pose = x_.pose;
  state_.wheel_omega = x_.nu / p_.robot.wheel_radius_m;
  state_.slip = slip_of(x_.nu);
  const Vec2 ground = (Vec2::Ones() - state_.slip).cwiseProduct(x_.nu);
  state_.body << 0.5 * (ground(0) + ground(1)), (ground(1) - ground(0)) / p_.robot.track_m;
  state_.contact_force.setZero();
  state_.mu_available.setConstant(std::numeric_limits<double>::infinity());
}

Vec2 PaperPlant::required_torque(const Vec2& a) const {
  // tau = B_bar^-1 (M_bar a + F + tau_d) = r (M0 D a + D^-1 (F + tau_d)).
  const Vec2 d = Vec2::Ones() - state_.slip;
  const double dist =
      p_.disturbance_amplitude * std::sin(p_.disturbance_freq_radps * state_.t_s);
  const Vec2 friction(p_.coulomb_n * sgn(x_.nu(0)), p_.coulomb_n * sgn(x_.nu(1)));
  return p_.robot.wheel_radius_m *
         (m0_ * d.cwiseProduct(a) + (friction + Vec2::Constant(dist)).cwiseQuotient(d));
}

}  // namespace slipd
