#include "slipd/controller.hpp"

#include <cmath>

namespace slipd {
namespace {

// Upper bound on any gain: beyond it a value is a typo, not a tuning.
constexpr double kGainUpper = 1e6;

Check fail(const char* name, const char* reason, double value) {
  return Check{false, name, reason, value};
}

bool finite(double v) { return std::isfinite(v); }

Check positive(const char* name, double v) {
  if (!finite(v) || v <= 0.0 || v > kGainUpper)
    return fail(name, "must be finite and in (0, 1e6]", v);
  return {};
}

Check non_negative(const char* name, double v) {
  if (!finite(v) || v < 0.0 || v > kGainUpper)
    return fail(name, "must be finite and in [0, 1e6]", v);
  return {};
}

double sat(double x) { return x > 1.0 ? 1.0 : (x < -1.0 ? -1.0 : x); }
double sgn(double x) { return (x > 0.0) - (x < 0.0); }

}  // namespace

Check validate_gains(const Gains& g) {
  for (auto [name, v] : {std::pair{"k1", g.k1}, {"k2", g.k2}, {"k3", g.k3},
                         {"kv[0]", g.kv(0)}, {"kv[1]", g.kv(1)}, {"tau_max", g.tau_max},
                         {"e_max", g.e_max}}) {
    if (Check c = positive(name, v); !c.ok) return c;
  }
  for (auto [name, v] : {std::pair{"ks", g.ks}, {"phi", g.phi}, {"adapt_gain", g.adapt_gain},
                         {"kappa", g.kappa}, {"w_max", g.w_max}, {"r0", g.r0},
                         {"coulomb_nominal_n", g.coulomb_nominal_n}}) {
    if (Check c = non_negative(name, v); !c.ok) return c;
  }
  const Mat2& L = g.lambda;
  for (int i = 0; i < 4; ++i)
    if (!finite(L.data()[i]) || std::abs(L.data()[i]) > kGainUpper)
      return fail("lambda", "entries must be finite and within +-1e6", L.data()[i]);
  if (std::abs(L(0, 1) - L(1, 0)) > 1e-12 * (1.0 + L.norm()))
    return fail("lambda", "must be symmetric", L(0, 1) - L(1, 0));
  if (L(0, 0) <= 0.0 || L.determinant() <= 0.0)
    return fail("lambda", "must be positive definite", L.determinant());
  return {};
}

Check validate_robot(const RobotParams& p) {
  for (auto [name, v] : {std::pair{"mass_kg", p.mass_kg}, {"yaw_inertia_kg_m2", p.yaw_inertia_kg_m2},
                         {"wheel_radius_m", p.wheel_radius_m}, {"track_m", p.track_m}}) {
    if (Check c = positive(name, v); !c.ok) return c;
  }
  return non_negative("wheel_inertia_kg_m2", p.wheel_inertia_kg_m2);
}

Check validate_layout(const RbfLayout& layout, ControllerKind kind) {
  const bool needs_nodes = kind == ControllerKind::kNN || kind == ControllerKind::kNNNoRobust ||
                           kind == ControllerKind::kNNResidual;
  if (layout.n_nodes < (needs_nodes ? 1 : 0) || layout.n_nodes > kMaxNodes)
    return fail("n_nodes", needs_nodes ? "must be in [1, kMaxNodes]" : "must be in [0, kMaxNodes]",
                layout.n_nodes);
  for (int i = 0; i < kInputDim; ++i)
    if (!finite(layout.input_scale(i)) || layout.input_scale(i) <= 0.0)
      return fail("input_scale", "entries must be finite and > 0", layout.input_scale(i));
  for (int j = 0; j < layout.n_nodes; ++j) {
    if (!finite(layout.widths(j)) || layout.widths(j) <= 0.0)
      return fail("widths", "entries must be finite and > 0", layout.widths(j));
    for (int i = 0; i < kInputDim; ++i)
      if (!finite(layout.centres(j, i)))
        return fail("centres", "entries must be finite", layout.centres(j, i));
  }
  return {};
}

void RbfLayout::prepare() {
  separable = false;
  if (n_nodes < 1) return;
  for (int j = 1; j < n_nodes; ++j)
    if (widths(j) != widths(0)) return;
  int total_levels = 0;
  for (int d = 0; d < kInputDim; ++d) {
    int count = 0;
    for (int j = 0; j < n_nodes; ++j) {
      const double c = centres(j, d);
      int k = 0;
      while (k < count && levels[d][k] != c) ++k;
      if (k == count) levels[d][count++] = c;
      level_of[d][j] = static_cast<std::uint8_t>(k);
    }
    n_levels[d] = count;
    total_levels += count;
  }
  n_active_dims = 0;
  for (int d = 0; d < kInputDim; ++d)
    if (n_levels[d] > 1) active_dims[n_active_dims++] = d;
  // Worth it only when it saves exponentials.
  separable = total_levels < n_nodes;
}

void rbf_activations(const RbfLayout& layout, const InputVec& x, NodeVec& phi) {
  const int n = layout.n_nodes;
  if (layout.separable) {
    const double inv_b2 = 1.0 / (layout.widths(0) * layout.widths(0));
    // Single-level dimensions: one shared factor, folded into one exponential.
    double shared = 0.0;
    for (int d = 0; d < kInputDim; ++d)
      if (layout.n_levels[d] == 1) {
        const double diff = x(d) - layout.levels[d][0];
        shared += diff * diff;
      }
    phi.head(n).setConstant(std::exp(-shared * inv_b2));
    std::array<double, kMaxNodes> factor;
    for (int a = 0; a < layout.n_active_dims; ++a) {
      const int d = layout.active_dims[a];
      for (int k = 0; k < layout.n_levels[d]; ++k) {
        const double diff = x(d) - layout.levels[d][k];
        factor[k] = std::exp(-diff * diff * inv_b2);
      }
      const std::uint8_t* idx = layout.level_of[d].data();
      for (int j = 0; j < n; ++j) phi(j) *= factor[idx[j]];
    }
    return;
  }
  for (int j = 0; j < n; ++j) {
    const double d2 = (layout.centres.row(j).transpose() - x).squaredNorm();
    const double b = layout.widths(j);
    phi(j) = std::exp(-d2 / (b * b));
  }
}

Controller::Controller(ControllerKind kind, const RobotParams& robot, const Gains& gains,
                       const RbfLayout& layout)
    : kind_(kind), robot_(robot), layout_(layout), gains_(gains) {
  layout_.prepare();
  const double m4 = robot.mass_kg / 4.0;
  const double id2 = robot.yaw_inertia_kg_m2 / (robot.track_m * robot.track_m);
  const double iw = robot.wheel_inertia_kg_m2 / (robot.wheel_radius_m * robot.wheel_radius_m);
  nominal_inertia_ << m4 + id2 + iw, m4 - id2, m4 - id2, m4 + id2 + iw;
}

Check Controller::set_gains(const Gains& g) {
  Check c = validate_gains(g);
  if (!c.ok) return c;
  std::lock_guard<std::mutex> lock(mutex_);
  gains_ = g;
  return c;
}

Gains Controller::gains() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return gains_;
}

WeightMat Controller::weights() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return w_;
}

void Controller::set_weights(const WeightMat& w) {
  std::lock_guard<std::mutex> lock(mutex_);
  w_ = w;
  w_.bottomRows(kMaxNodes - layout_.n_nodes).setZero();
}

Vec2 Controller::integral_error() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return e_;
}

void Controller::reset() {
  std::lock_guard<std::mutex> lock(mutex_);
  e_.setZero();
  w_.setZero();
}

StepStatus Controller::step(const Reference& ref, const PoseMeasurement& pose, const Vec2& nu,
                            double dt, StepDiagnostics& out) {
  out = StepDiagnostics{};
  if (!(finite(pose.x_m) && finite(pose.y_m) && finite(pose.theta_rad) && nu.allFinite()))
    return out.status = StepStatus::kNonFiniteMeasurement;
  if (!(finite(ref.x_m) && finite(ref.y_m) && finite(ref.theta_rad) && finite(ref.v_mps) &&
        finite(ref.w_radps) && finite(ref.dv_mps2) && finite(ref.dw_radps2)))
    return out.status = StepStatus::kNonFiniteReference;
  if (!(dt > 0.0 && finite(dt))) return out.status = StepStatus::kNonPositiveDt;

  std::lock_guard<std::mutex> lock(mutex_);
  const KinematicOutput k =
      kinematic_step(ref, pose, nu, gains_.k1, gains_.k2, gains_.k3, robot_.track_m);
  out.pose_error = k.pose_error;
  return inner_step(nu, k.nu_c, k.dnu_c, dt, out);
}

StepStatus Controller::step_wheel(const Vec2& nu, const Vec2& nu_c, const Vec2& dnu_c, double dt,
                                  StepDiagnostics& out) {
  out = StepDiagnostics{};
  if (!nu.allFinite()) return out.status = StepStatus::kNonFiniteMeasurement;
  if (!(nu_c.allFinite() && dnu_c.allFinite())) return out.status = StepStatus::kNonFiniteReference;
  if (!(dt > 0.0 && finite(dt))) return out.status = StepStatus::kNonPositiveDt;
  std::lock_guard<std::mutex> lock(mutex_);
  return inner_step(nu, nu_c, dnu_c, dt, out);
}

StepStatus Controller::inner_step(const Vec2& nu, const Vec2& nu_c, const Vec2& dnu_c, double dt,
                                  StepDiagnostics& out) {
  const Gains& g = gains_;
  out.nu_c = nu_c;
  out.dnu_c = dnu_c;
  // Eq. 13-14: speed error and filtered error.
  const Vec2 de = nu_c - nu;
  const Vec2 r = de + g.lambda * e_;
  out.de = de;
  out.r = r;

  Vec2 tau = g.kv.cwiseProduct(r);  // Kv r, common to every law
  const bool network = uses_network();
  const int n = layout_.n_nodes;
  if (network) {
    // Eq. 16-17: normalised input and activations; Eq. 18: g_hat = W^T phi.
    InputVec x;
    x << e_, de, nu_c, dnu_c;
    x = x.cwiseQuotient(layout_.input_scale);
    rbf_activations(layout_, x, phi_);
    // Column-wise dot products over the active rows: coefficient-wise Eigen
    // expressions on segments never allocate (a block product might).
    out.g_hat(0) = w_.col(0).head(n).dot(phi_.head(n));
    out.g_hat(1) = w_.col(1).head(n).dot(phi_.head(n));
    tau += out.g_hat;
  }
  if (kind_ == ControllerKind::kNN || kind_ == ControllerKind::kNNResidual) {
    // Eq. 19: sliding robust term with boundary layer (phi = 0: sgn, the paper's law).
    for (int i = 0; i < 2; ++i)
      out.robust(i) = g.ks * (g.phi > 0.0 ? sat(r(i) / g.phi) : sgn(r(i)));
    tau += out.robust;
  }
  if (kind_ == ControllerKind::kCT || kind_ == ControllerKind::kNNResidual) {
    // Nominal model, no slip: g = r_w (M0 (dnu_c + Lambda de) + F_c sgn(nu)).
    // nn-residual adds it to the network's W^T phi (Eq. 18 with g = g_0 +
    // residual): Eq. 20 then adapts W on the residual only; g_hat reports the
    // sum, the whole estimate of the unknown function.
    Vec2 coulomb(sgn(nu(0)), sgn(nu(1)));
    const Vec2 g0 = robot_.wheel_radius_m *
                    (nominal_inertia_ * (dnu_c + g.lambda * de) + g.coulomb_nominal_n * coulomb);
    out.g_hat += g0;
    tau += g0;
  }

  out.tau_unsat = tau;
  bool any_sat = false;
  for (int i = 0; i < 2; ++i) {
    out.saturated[i] = std::abs(tau(i)) >= g.tau_max;
    any_sat = any_sat || out.saturated[i];
    out.tau(i) = tau(i) > g.tau_max ? g.tau_max : (tau(i) < -g.tau_max ? -g.tau_max : tau(i));
  }

  // Conditional integration (anti-windup) and adaptation frozen under saturation.
  if (!any_sat) {
    e_ = (e_ + dt * de).cwiseMax(-g.e_max).cwiseMin(g.e_max);
    const double rn = r.norm();
    if (network && rn >= g.r0 && g.adapt_gain > 0.0) {
      // Eq. 20 with e-modification: W += dt F (phi r^T - kappa ||r|| W).
      const double step = dt * g.adapt_gain;
      const double keep = 1.0 - step * g.kappa * rn;
      for (int i = 0; i < 2; ++i)
        w_.col(i).head(n) = keep * w_.col(i).head(n) + (step * r(i)) * phi_.head(n);
      const double norm2 = w_.col(0).head(n).squaredNorm() + w_.col(1).head(n).squaredNorm();
      if (g.w_max > 0.0 && norm2 > g.w_max * g.w_max) {
        const double shrink = g.w_max / std::sqrt(norm2);  // Frobenius-norm projection
        w_.col(0).head(n) *= shrink;
        w_.col(1).head(n) *= shrink;
      }
      out.adapted = true;
    }
  }
  out.e = e_;
  out.weight_norm =
      std::sqrt(w_.col(0).head(n).squaredNorm() + w_.col(1).head(n).squaredNorm());
  return out.status = StepStatus::kOk;
}

}  // namespace slipd
