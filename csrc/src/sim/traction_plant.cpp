#include <algorithm>
#include <cmath>

#include "slipd/plant.hpp"

namespace slipd {
namespace {
// Smooth sign for Coulomb friction; cheaper than tanh and as well behaved.
double smooth_sign(double x) { return x / std::sqrt(1.0 + x * x); }
}  // namespace

TractionPlant::TractionPlant(const TractionPlantParams& p)
    : p_(p),
      normal_n_(0.5 * p.driven_load_share * p.robot.mass_kg * p.gravity_mps2),
      base_peak_(p.floor.base.peak_mu()) {
  for (int i = 0; i < p.floor.n_patches; ++i)
    patch_peak_[static_cast<std::size_t>(i)] =
        p.floor.patches[static_cast<std::size_t>(i)].surface.peak_mu();
  reset(Vec3::Zero(), 0.0);
}

double TractionPlant::peak_at(double x, double y) const {
  const int i = p_.floor.index_at(x, y);
  return i < 0 ? base_peak_ : patch_peak_[static_cast<std::size_t>(i)];
}

TractionPlant::Contact TractionPlant::contact(const X& x, double c, double s) const {
  const double half = 0.5 * p_.robot.track_m;
  const double r = p_.robot.wheel_radius_m;
  // Left wheel at +half along the body y axis.
  const double u[2] = {x.body(0) - x.body(1) * half, x.body(0) + x.body(1) * half};
  const double px[2] = {x.pose(0) - half * s, x.pose(0) + half * s};
  const double py[2] = {x.pose(1) + half * c, x.pose(1) - half * c};
  Contact out;
  for (int i = 0; i < 2; ++i) {
    const double rim = r * x.omega(i);
    out.rim(i) = rim;
    out.contact_speed(i) = u[i];
    out.denom(i) = std::max(std::max(std::abs(rim), std::abs(u[i])), p_.slip_speed_floor_mps);
    // Past |kappa| = 1 the tread slides: the curve is not extrapolated.
    const double kappa = std::clamp(x.kappa(i), -1.0, 1.0);
    out.force(i) = p_.floor.at(px[i], py[i]).mu(kappa) * normal_n_;
  }
  return out;
}

double TractionPlant::disturbance(double t) const {
  return p_.disturbance_amplitude_nm == 0.0
             ? 0.0
             : p_.disturbance_amplitude_nm * std::sin(p_.disturbance_freq_radps * t);
}

Vec2 TractionPlant::wheel_losses(const Vec2& omega, double dist) const {
  Vec2 loss;
  for (int i = 0; i < 2; ++i)
    loss(i) = p_.wheel_viscous_nms * omega(i) +
              p_.wheel_coulomb_nm * smooth_sign(omega(i) / p_.coulomb_smoothing_radps) + dist;
  return loss;
}

TractionPlant::X TractionPlant::deriv(const X& x, const Vec2& tau, double dist,
                                      const Heading& h) const {
  const RobotParams& rp = p_.robot;
  const double c = h.c, s = h.s;
  const Contact k = contact(x, c, s);
  const Vec2 loss = wheel_losses(x.omega, dist);
  X dx;
  // Wheel: I_w dOmega = tau - r F - losses.
  dx.omega = (tau - rp.wheel_radius_m * k.force - loss) / rp.wheel_inertia_kg_m2;
  dx.angle = x.omega;
  dx.kappa = (k.rim - k.contact_speed - k.denom.cwiseProduct(x.kappa)) / p_.relaxation_length_m;
  // Body: m dv = F_l + F_r - drag, Ic dw = (d/2)(F_r - F_l) - drag; no lateral slip.
  dx.body(0) = (k.force(0) + k.force(1) - p_.body_drag_ns_per_m * x.body(0)) / rp.mass_kg;
  dx.body(1) = (0.5 * rp.track_m * (k.force(1) - k.force(0)) - p_.yaw_drag_nms * x.body(1)) /
               rp.yaw_inertia_kg_m2;
  dx.pose << x.body(0) * c, x.body(0) * s, x.body(1);
  return dx;
}

void TractionPlant::step(const Vec2& tau, double dt) {
  const int n = dt <= p_.substep_s ? 1 : static_cast<int>(std::ceil(dt / p_.substep_s - 1e-9));
  const double h = dt / n;
  double t = state_.t_s;
  auto axpy = [](const X& a, double s, const X& d) {
    return X{a.pose + s * d.pose, a.body + s * d.body, a.omega + s * d.omega,
             a.angle + s * d.angle, a.kappa + s * d.kappa};
  };
  for (int i = 0; i < n; ++i) {
    const double d_mid = disturbance(t + 0.5 * h), d_end = disturbance(t + h);
    const X k1 = deriv(x_, tau, dist_now_, heading_);
    const X k2 = deriv(axpy(x_, 0.5 * h, k1), tau, d_mid, heading_.rotated(0.5 * h * k1.pose(2)));
    const X k3 = deriv(axpy(x_, 0.5 * h, k2), tau, d_mid, heading_.rotated(0.5 * h * k2.pose(2)));
    const X k4 = deriv(axpy(x_, h, k3), tau, d_end, heading_.rotated(h * k3.pose(2)));
    dist_now_ = d_end;
    const double w = h / 6.0;
    x_.pose += w * (k1.pose + 2.0 * k2.pose + 2.0 * k3.pose + k4.pose);
    x_.body += w * (k1.body + 2.0 * k2.body + 2.0 * k3.body + k4.body);
    x_.omega += w * (k1.omega + 2.0 * k2.omega + 2.0 * k3.omega + k4.omega);
    x_.angle += w * (k1.angle + 2.0 * k2.angle + 2.0 * k3.angle + k4.angle);
    x_.kappa += w * (k1.kappa + 2.0 * k2.kappa + 2.0 * k3.kappa + k4.kappa);
    // A sliding tread carries no more deflection than full slip.
    x_.kappa = x_.kappa.cwiseMax(-1.0).cwiseMin(1.0);
    heading_ = Heading::of(x_.pose(2));
    t += h;
  }
  state_.t_s = t;
  publish();
}

void TractionPlant::reset(const Vec3& pose, double v_mps) {
  x_.pose = pose;
  x_.body = Vec2(v_mps, 0.0);
  x_.omega = Vec2::Constant(v_mps / p_.robot.wheel_radius_m);
  x_.angle.setZero();
  x_.kappa.setZero();
  state_ = PlantState{};
  dist_now_ = disturbance(0.0);
  heading_ = Heading::of(x_.pose(2));
  publish();
}

TractionPlant::Heading TractionPlant::Heading::of(double theta) {
  return Heading{std::cos(theta), std::sin(theta)};
}

TractionPlant::Heading TractionPlant::Heading::rotated(double delta) const {
  // Within one sub-step the heading turns by milliradians: a short Taylor
  // series is exact to double precision there and saves a sincos per stage.
  if (std::abs(delta) > 1e-2) {
    const double cd = std::cos(delta), sd = std::sin(delta);
    return Heading{c * cd - s * sd, s * cd + c * sd};
  }
  const double d2 = delta * delta;
  const double cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)));
  const double sd = delta * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))));
  return Heading{c * cd - s * sd, s * cd + c * sd};
}

void TractionPlant::publish() {
  const double c = heading_.c, s = heading_.s;
  const Contact k = contact(x_, c, s);
  state_.pose = x_.pose;
  state_.body = x_.body;
  state_.wheel_omega = x_.omega;
  state_.wheel_angle = x_.angle;
  state_.slip = (k.rim - k.contact_speed).cwiseQuotient(k.denom);
  state_.transient_slip = x_.kappa;
  state_.contact_force = k.force;
  losses_ = wheel_losses(x_.omega, dist_now_);
  const double half = 0.5 * p_.robot.track_m;
  state_.mu_available(0) = peak_at(x_.pose(0) - half * s, x_.pose(1) + half * c);
  state_.mu_available(1) = peak_at(x_.pose(0) + half * s, x_.pose(1) - half * c);
}

Vec2 TractionPlant::required_torque(const Vec2& a) const {
  // I_w a / r + r F + losses: the torque that gives rim acceleration a with the
  // contact forces held at their present values.
  const RobotParams& rp = p_.robot;
  return rp.wheel_inertia_kg_m2 * a / rp.wheel_radius_m +
         rp.wheel_radius_m * state_.contact_force + losses_;
}

}  // namespace slipd
