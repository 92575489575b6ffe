// Port of ReferenceGovernor, tests/reference/governor_ref.py (see governor.hpp). Each block
// below follows the Python statement by statement; where the Python relies
// on a built-in (int(), min(), a chained comparison) the C++ spells out the
// same result. The file is built with -ffp-contract=off (CMakeLists.txt): a
// fused multiply-add would round differently from CPython's arithmetic.
#include "slipd/governor.hpp"

#include <cmath>

namespace slipd {
namespace {

Check fail(const char* name, const char* reason, double value) {
  return Check{false, name, reason, value};
}

bool finite(double v) { return std::isfinite(v); }

bool all_finite(const double* p, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i)
    if (!finite(p[i])) return false;
  return true;
}

}  // namespace

Check validate_governor_params(const GovernorParams& p) {
  for (auto [name, v] : {std::pair{"margin", p.margin}, {"brake_margin", p.brake_margin},
                         {"driven_load_share", p.driven_load_share},
                         {"gravity_mps2", p.gravity_mps2}, {"lead_target_m", p.lead_target_m},
                         {"lead_gain_1ps", p.lead_gain_1ps}, {"lead_max_m", p.lead_max_m},
                         {"wait_decel_mps2", p.wait_decel_mps2}, {"mu_floor", p.mu_floor},
                         {"mu_cap", p.mu_cap}}) {
    if (!(finite(v) && v > 0.0)) return fail(name, "must be finite and > 0", v);
  }
  for (auto [name, v] :
       {std::pair{"drag_per_mass_1ps", p.drag_per_mass_1ps}, {"probe_gain", p.probe_gain}}) {
    if (!(finite(v) && v >= 0.0)) return fail(name, "must be finite and >= 0", v);
  }
  for (auto [name, v] : {std::pair{"mu_assured", p.mu_assured}, {"grip_fade_m", p.grip_fade_m},
                         {"probe_duration_s", p.probe_duration_s},
                         {"probe_jerk_mps3", p.probe_jerk_mps3}}) {
    if (!(finite(v) && v > 0.0)) return fail(name, "must be finite and > 0", v);
  }
  for (auto [name, v] : {std::pair{"grip_hold_m", p.grip_hold_m},
                         {"probe_lead_s", p.probe_lead_s},
                         {"probe_min_speed_mps", p.probe_min_speed_mps}}) {
    if (!(finite(v) && v >= 0.0)) return fail(name, "must be finite and >= 0", v);
  }
  if (!(0.0 <= p.probe_confidence_max && p.probe_confidence_max <= 1.0))
    return fail("probe_confidence_max", "must be in [0, 1]", p.probe_confidence_max);
  if (!(0.0 < p.probe_accept && p.probe_accept <= 1.0))
    return fail("probe_accept", "must be in (0, 1]", p.probe_accept);
  if (p.lead_max_m <= p.lead_target_m)
    return fail("lead_max_m", "must exceed lead_target_m", p.lead_max_m);
  if (p.mu_floor >= p.mu_cap) return fail("mu_floor", "must be < mu_cap", p.mu_floor);
  return {};
}

Check validate_governor_tables(const GovernorTables& t) {
  if (t.n_rows < 2) return fail("n_rows", "must be >= 2", static_cast<double>(t.n_rows));
  if (t.n_grid < 2) return fail("n_grid", "must be >= 2", static_cast<double>(t.n_grid));
  for (auto [name, col] : {std::pair{"s_m", t.s_m}, {"v_mps", t.v_mps}, {"a_mps2", t.a_mps2},
                           {"x_m", t.x_m}, {"y_m", t.y_m}, {"theta_rad", t.theta_rad},
                           {"kappa_1pm", t.kappa_1pm}, {"dkappa_1pm2", t.dkappa_1pm2}}) {
    if (col == nullptr || !all_finite(col, t.n_rows))
      return fail(name, "must be n_rows finite numbers", static_cast<double>(t.n_rows));
  }
  for (auto [name, col] : {std::pair{"grid_x_m", t.grid_x_m}, {"grid_y_m", t.grid_y_m},
                           {"grid_cos", t.grid_cos}, {"grid_sin", t.grid_sin}}) {
    if (col == nullptr || !all_finite(col, t.n_grid))
      return fail(name, "must be n_grid finite numbers", static_cast<double>(t.n_grid));
  }
  if (t.grid_mu_prior != nullptr) {
    for (std::size_t j = 0; j < t.n_grid; ++j)
      if (!(t.grid_mu_prior[j] > 0.0))  // NaN fails too; inf = unknown
        return fail("grid_mu_prior", "must be > 0 (inf: unknown)", t.grid_mu_prior[j]);
  }
  if (!(finite(t.grid_spacing_m) && t.grid_spacing_m > 0.0))
    return fail("grid_spacing_m", "must be finite and > 0", t.grid_spacing_m);
  if (!(finite(t.dt_s) && t.dt_s > 0.0)) return fail("dt_s", "must be finite and > 0", t.dt_s);
  if (!(finite(t.length_m) && t.length_m >= 0.0))
    return fail("length_m", "must be finite and >= 0", t.length_m);
  if (!(finite(t.duration_s) && t.duration_s >= 0.0))
    return fail("duration_s", "must be finite and >= 0", t.duration_s);
  return {};
}

Governor::Governor(const GovernorParams& params, const GovernorTables& t)
    : p_(params),
      s_(t.s_m, t.s_m + t.n_rows),
      v_(t.v_mps, t.v_mps + t.n_rows),
      a_(t.a_mps2, t.a_mps2 + t.n_rows),
      x_(t.x_m, t.x_m + t.n_rows),
      y_(t.y_m, t.y_m + t.n_rows),
      th_(t.theta_rad, t.theta_rad + t.n_rows),
      k_(t.kappa_1pm, t.kappa_1pm + t.n_rows),
      dk_(t.dkappa_1pm2, t.dkappa_1pm2 + t.n_rows),
      n_(t.n_rows - 1),
      gx_(t.grid_x_m, t.grid_x_m + t.n_grid),
      gy_(t.grid_y_m, t.grid_y_m + t.n_grid),
      gc_(t.grid_cos, t.grid_cos + t.n_grid),
      gsn_(t.grid_sin, t.grid_sin + t.n_grid),
      gs_(t.grid_spacing_m),
      length_m_(t.length_m),
      duration_s_(t.duration_s),
      dt_s_(t.dt_s) {
  // Largest planned deceleration from row k to the end (suffix maximum, >= 0).
  // The traction map's least grip from grid point j to the goal (suffix
  // minimum; inf where nothing is remembered).
  mu_map_.assign(gx_.size(), std::numeric_limits<double>::infinity());
  double mm = std::numeric_limits<double>::infinity();
  for (std::size_t j = gx_.size(); j-- > 0;) {
    if (t.grid_mu_prior != nullptr && t.grid_mu_prior[j] < mm) mm = t.grid_mu_prior[j];
    mu_map_[j] = mm;
  }
  brake_ahead_.assign(n_ + 1, 0.0);
  double m = 0.0;
  for (std::size_t k = n_ + 1; k-- > 0;) {
    const double d = -a_[k];
    if (d > m) m = d;
    brake_ahead_[k] = m;
  }
  reset();
}

void Governor::reset() {
  tau_ = 0.0;
  lam_ = 1.0;
  vref_ = 0.0;
  s_robot_ = 0.0;
  mu_ = p_.mu_cap;
  goal_s_ = length_m_;  // where the reference comes to rest
  stop_decel_ = std::numeric_limits<double>::infinity();
  stopping_ = false;
  stopped_ = false;
  shown_ = shown_dist_ = probe_left_ = probe_decel_ = probe_acc_ = probe_jerk_ = 0.0;
  cap_ = std::numeric_limits<double>::infinity();
  cap_dist_ = 0.0;
  restoring_ = false;
  out_.mu_lcb = mu_;
  out_.mu_shown = 0.0;
  out_.probing = false;
  out_.probes = 0;
  out_.mu_map_ahead = mu_map_[0];
  fill_at(row(0.0), 0.0, 0.0, true);
  // The first update advances to tau = 0: update k returns the planned
  // sample k, as a precomputed reference would. (accel/decel limits keep
  // their last values, as in Python.)
  tau_ = -dt_s_;
  out_.s_robot_m = 0.0;
  out_.lead_m = 0.0;
  out_.time_scale = 1.0;
  out_.virtual_time_s = 0.0;
  out_.done = false;
  out_.rejected = 0;
}

// ------------------------------------------------------------------ tables

Governor::Row Governor::row(double tau) const {
  const double q = (tau > 0.0 ? tau : 0.0) / dt_s_;
  // int(q) >= n ends at row n whatever the fraction; deciding it on q first
  // keeps the cast below in range.
  if (!(q < static_cast<double>(n_))) return {n_, 0.0};
  std::size_t i = static_cast<std::size_t>(q);
  double f = q - static_cast<double>(i);
  if (f > 1.0 - 1e-7) {  // snap to the grid (lambda = 1 keeps tau on it)
    ++i;
    f = 0.0;
  } else if (f < 1e-7) {
    f = 0.0;
  }
  if (i >= n_) return {n_, 0.0};
  return {i, f};
}

double Governor::lerp(const std::vector<double>& col, Row r) {
  return r.f == 0.0 ? col[r.i] : col[r.i] + r.f * (col[r.i + 1] - col[r.i]);
}

void Governor::fill_at(Row r, double v, double dv, bool exact) {
  std::array<double, 7>& ref = out_.ref;
  double k, dk;
  if (r.f == 0.0) {  // on the grid: plain samples
    k = k_[r.i];
    if (exact) {  // lambda = 1 throughout: the planned sample itself
      v = v_[r.i];
      dv = a_[r.i];
    }
    ref[0] = x_[r.i];
    ref[1] = y_[r.i];
    ref[2] = th_[r.i];
    dk = dk_[r.i];
    out_.s_ref_m = s_[r.i];
  } else {
    k = lerp(k_, r);
    if (exact) {
      v = lerp(v_, r);
      dv = lerp(a_, r);
    }
    ref[0] = lerp(x_, r);
    ref[1] = lerp(y_, r);
    ref[2] = lerp(th_, r);
    dk = lerp(dk_, r);
    out_.s_ref_m = lerp(s_, r);
  }
  ref[3] = v;
  ref[4] = k * v;
  ref[5] = dv;
  ref[6] = dk * v * v + k * dv;
}

double Governor::project(double x, double y) const {
  // Arc length of the path point nearest (x, y), searched locally from the
  // last projection (extrapolated past the end).
  double s = s_robot_;
  const std::size_t last = gx_.size() - 1;
  for (int it = 0; it < 3; ++it) {
    // Python: j = int(s / gs) clamped to [0, last]; compared as a double
    // first so that the cast is always defined (s is never NaN for finite x,
    // y, but a huge s would overflow it).
    const double q = s / gs_;
    std::size_t j;
    if (q >= static_cast<double>(last))
      j = last;
    else if (q > 0.0)
      j = static_cast<std::size_t>(q);
    else
      j = 0;
    const double ds = (x - gx_[j]) * gc_[j] + (y - gy_[j]) * gsn_[j];
    double s_new = static_cast<double>(j) * gs_ + ds;
    if (j == last && ds > 0.0) return s_new;  // past the goal: keep the extrapolation
    if (s_new < 0.0) s_new = 0.0;
    const double d = s_new - s;
    if (-1e-9 < d && d < 1e-9) return s_new;
    s = s_new;
  }
  return s;
}

// ------------------------------------------------------------------ stop

void Governor::stop(double decel_mps2) {
  const double d = finite(decel_mps2) && decel_mps2 > 0.0 ? decel_mps2 : p_.wait_decel_mps2;
  const double lim = a_dec_pt_;
  // Python min(a, b) returns b only if b < a.
  const double d_eff = lim > 0.0 ? (lim < d ? lim : d) : d;
  const double v = vref_;
  stop_decel_ = d;
  const double goal = out_.s_ref_m + v * v / (2.0 * d_eff);
  goal_s_ = goal < length_m_ ? goal : length_m_;
  stopping_ = true;
}

// ------------------------------------------------------------------ step

StepStatus Governor::update(double dt_s, double x_m, double y_m, double robot_speed_mps,
                            double mu_hat, double confidence, double mu_used, bool sliding) {
  GovernorOutput& o = out_;
  const GovernorParams& p = p_;
  if (!(finite(dt_s) && dt_s > 0.0)) {
    ++o.rejected;
    return StepStatus::kNonPositiveDt;
  }
  const double dt = dt_s;
  if (finite(mu_hat))
    mu_ = mu_hat < p.mu_floor ? p.mu_floor : (mu_hat > p.mu_cap ? p.mu_cap : mu_hat);
  const double mu = mu_;
  double conf;
  if (finite(confidence))
    conf = confidence < 0.0 ? 0.0 : (confidence > 1.0 ? 1.0 : confidence);
  else
    conf = 0.0;
  if (finite(x_m) && finite(y_m)) s_robot_ = project(x_m, y_m);
  const double v_prev = vref_;
  const double v_rob = finite(robot_speed_mps) ? robot_speed_mps : v_prev;
  const double s_ref = o.s_ref_m;
  const double lead = s_ref - s_robot_;
  o.s_robot_m = s_robot_;
  o.lead_m = lead;

  if (stopped_) {  // stop() brought the reference to rest: hold it
    o.time_scale = 0.0;
    o.done = true;
    return StepStatus::kOk;
  }

  if (tau_ >= duration_s_) {
    tau_ = duration_s_;
    lam_ = 0.0;
    vref_ = 0.0;
    fill_at(row(tau_), 0.0, 0.0, true);
    o.time_scale = 0.0;
    o.virtual_time_s = tau_;
    o.done = true;
    return StepStatus::kOk;
  }

  // Friction budgets along the path (friction ellipse with the lateral part).
  Row r = row(tau_);
  const double kappa = r.f == 0.0 ? k_[r.i] : lerp(k_, r);
  const double g_share = p.gravity_mps2 * p.driven_load_share;
  const double a_mu = mu * g_share;
  const double a_lat = std::fabs(kappa) * v_prev * v_prev;
  const double xx = a_mu * a_mu - a_lat * a_lat;
  const double a_tan = xx > 0.0 ? std::sqrt(xx) : 0.0;
  // The traction map: braking is planned on the least grip
  // remembered from here to the goal, when it is below mu_hat.
  const double qm = s_robot_ / gs_;
  const std::size_t last_m = mu_map_.size() - 1;
  std::size_t jm;
  if (qm >= static_cast<double>(last_m))
    jm = last_m;
  else if (qm > 0.0)
    jm = static_cast<std::size_t>(qm);
  else
    jm = 0;
  const double mu_map = mu_map_[jm];
  o.mu_map_ahead = mu_map;
  double mu_b = mu;
  double a_tan_b = a_tan;
  if (mu_map < mu) {
    mu_b = mu_map;
    const double a_m = mu_map * g_share;
    const double xm = a_m * a_m - a_lat * a_lat;
    a_tan_b = xm > 0.0 ? std::sqrt(xm) : 0.0;
  }
  double a_dec = p.brake_margin * a_tan_b;
  double a_pt = a_dec;
  if (a_pt > stop_decel_) a_pt = stop_decel_;
  if (a_pt < 1e-3) a_pt = 1e-3;
  a_dec_pt_ = a_pt;
  double lcb = mu;
  double mu_need = 0.0;
  double a_need = 0.0;
  bool slid = sliding;
  // A stop (stop()) brakes on the point estimate as it always did: it must
  // happen now, and a slide during it is learned as usual.
  if (p.probing && !stopping_) {
    // Grip the floor has shown: held for grip_hold_m of travel,
    // then fading; a slide caps it at what the floor gives.
    const double ds = (v_rob > 0.0 ? v_rob : -v_rob) * dt;
    double shown = shown_;
    // A slide at less force than the grip the floor has just shown (held) is
    // not the floor's peak (the estimator reads one as the force is
    // released): it neither caps the bound nor ends a probe.
    slid = sliding && !(finite(mu_used) && mu_used < shown);
    if (slid) {
      // The floor gives what a sliding wheel transmits: for grip_hold_m
      // nothing raises the bound above brake_margin of it (the observed force
      // reads high right after a slide).
      const double peak = finite(mu_used) ? mu_used : mu_b;
      // A slide lowers the ceiling, never raises it while it holds: the
      // force a sliding wheel reads grows as the wheel spins up or down apart
      // from the body (wheel inertia off the model), and the slide's first
      // reading is the floor's.
      const double cap = p.brake_margin * peak;
      if (cap < cap_) cap_ = cap;
      cap_dist_ = 0.0;
      shown_dist_ = 0.0;
    } else if (finite(mu_used)) {
      const double lat = std::fabs(kappa) * v_rob * v_rob / g_share;
      const double used = std::sqrt(mu_used * mu_used + lat * lat);
      if (used >= shown) {
        shown = used;
        shown_dist_ = 0.0;
      }
    }
    const double dist = shown_dist_ + ds;
    shown_dist_ = dist;
    if (dist > p.grip_hold_m) shown -= shown * ds / (p.grip_fade_m + ds);
    const double cap_dist = cap_dist_ + ds;
    cap_dist_ = cap_dist;
    if (cap_dist > p.grip_hold_m) cap_ = std::numeric_limits<double>::infinity();
    if (shown > cap_) shown = cap_;
    shown_ = shown;
    // Lower confidence bound on mu; braking is planned from it.
    lcb = p.mu_assured;
    if (shown > lcb) lcb = shown;
    if (lcb > mu_b) lcb = mu_b;
    const double a_b = lcb * g_share;
    const double xb = a_b * a_b - a_lat * a_lat;
    const double a_lcb = xb > 0.0 ? std::sqrt(xb) : 0.0;
    if (a_lcb < a_dec) a_dec = a_lcb;
    // The braking the path ahead needs (no more than the point estimate
    // allows), as friction with the lateral part.
    a_need = brake_ahead_[r.i];
    if (a_need > p.brake_margin * a_tan_b) a_need = p.brake_margin * a_tan_b;
    mu_need = std::sqrt(a_need * a_need + a_lat * a_lat) / g_share;
    if (mu_need > mu_b) mu_need = mu_b;
  }
  o.mu_lcb = lcb;
  o.mu_shown = shown_;
  if (a_dec > stop_decel_) a_dec = stop_decel_;
  if (a_dec < 1e-3) a_dec = 1e-3;
  double a_acc =
      p.margin * a_tan * (1.0 + p.probe_gain * (1.0 - conf)) - p.drag_per_mass_1ps * v_prev;
  if (a_acc < 0.0) a_acc = 0.0;
  o.accel_limit_mps2 = a_acc;
  o.decel_limit_mps2 = a_dec;

  // Speed caps for the next period.
  const double remaining = goal_s_ - s_ref;
  const double v_brake = remaining > 0.0 ? std::sqrt(2.0 * a_dec * remaining) : 0.0;
  double v_lead;
  if (lead >= p.lead_max_m) {
    v_lead = 0.0;
  } else {
    v_lead = v_rob + p.lead_gain_1ps * (p.lead_target_m - lead);
    if (v_lead < 0.0) v_lead = 0.0;
  }
  const double v_hi = v_prev + a_acc * dt;
  const double wd = p.wait_decel_mps2;
  double v_lo = v_prev - (a_dec > wd ? a_dec : wd) * dt;
  if (v_lo < 0.0) v_lo = 0.0;
  double v_target = v_brake < v_lead ? v_brake : v_lead;
  if (v_hi < v_target) v_target = v_hi;
  const double t_next = tau_ + dt;
  const Row rn = row(t_next < duration_s_ ? t_next : duration_s_);
  const double v_orig_next = rn.f == 0.0 ? v_[rn.i] : lerp(v_, rn);
  if (p.probing) {
    if (probe_left_ > 0.0) {
      // A slide has measured the floor (and capped the bound), or the floor
      // showed the grip: either way the probe has its answer. The speed comes
      // back as after any probe (the restore below), up to what the bound's
      // braking curve and the acceleration budget allow: a slide must not
      // hold the probe's speed.
      if (slid || lcb >= p.probe_accept * mu_need) probe_left_ = 0.0;
    }
    // No probe while a recent slide has measured the floor (the traction
    // estimate is confident): mu_hat is then its peak.
    // ... nor where the map remembers the floor ahead.
    // ... nor while the plan itself brakes: that braking shows the grip as
    // a probe would (a second probe in the final stop of a dry line cut it
    // short, ahead of the plan).
    if (probe_left_ <= 0.0 && !stopping_ && !sliding &&
        mu_map == std::numeric_limits<double>::infinity() && conf < p.probe_confidence_max &&
        lcb < p.probe_accept * mu_need &&
        a_need > 1e-3 && lerp(a_, r) >= 0.0 &&
        v_prev > p.probe_min_speed_mps &&
        remaining - v_prev * v_prev / (2.0 * a_dec) <= v_prev * p.probe_lead_s) {
      probe_left_ = p.probe_duration_s;
      // Braking a_need leaves the wheels less than m a_need to transmit
      // (rolling resistance and drag brake too): probing at a_need alone
      // showed 0.85 of mu_need on a dry floor. Over by 1 / probe_accept.
      probe_decel_ = a_need / p.probe_accept;
      // Steep enough to reach the need within a tenth of the probe, so the
      // grip shows early and the probe costs little speed (a trapezoid
      // plan's 3 m/s^2 takes 100 m/s^3, still smoother than the plan's own
      // steps; probe_jerk_mps3 alone reached 1.5 m/s^2 and probed again; a
      // third of the probe cost 4.2 %, a sixth 2.6 % in slipd sim and 3.0 %
      // in lockstep).
      probe_jerk_ = 10.0 * a_need / p.probe_duration_s;
      if (probe_jerk_ < p.probe_jerk_mps3) probe_jerk_ = p.probe_jerk_mps3;
      if (!restoring_) probe_acc_ = 0.0;
      restoring_ = true;
      ++o.probes;
    }
    // The probe's acceleration is jerk-limited both ways: down to -a_need
    // while probing, then back up, easing into the planned speed (an S-curve:
    // a <= sqrt(2 j dv) arrives with a = 0).
    const double jerk_dt = probe_jerk_ * dt;
    if (probe_left_ > 0.0) {
      double pa = probe_acc_ - jerk_dt;
      if (pa < -probe_decel_) pa = -probe_decel_;
      probe_acc_ = pa;
      probe_left_ -= dt;
    } else if (restoring_) {
      double pa = probe_acc_ + jerk_dt;
      if (pa > probe_decel_) pa = probe_decel_;
      const double dv_left = v_orig_next - v_prev;
      const double ease = dv_left > 0.0 ? std::sqrt(2.0 * probe_jerk_ * dv_left) : 0.0;
      if (pa > ease) pa = ease;
      probe_acc_ = pa;
    }
    if (restoring_) {
      // The probe's own deceleration is planned, not a wait for the robot:
      // the floor under v_lo (wait_decel_mps2, or the bound's braking) does
      // not hold it back (it held a 3 m/s^2 probe at 2 m/s^2, and the grip
      // never showed before the probe ended).
      double v_p = v_prev + probe_acc_ * dt;
      if (v_p < 0.0) v_p = 0.0;
      if (v_p < v_target) v_target = v_p;
      if (v_p < v_lo) v_lo = v_p;
    }
  }
  o.probing = probe_left_ > 0.0;
  if (v_target < v_lo) v_target = v_lo;

  // Largest lambda in [0, 1] whose speed lambda * ds/dtau(tau + lambda dt)
  // stays below v_target.
  double lam;
  if (v_target >= v_orig_next - 1e-9) {
    lam = 1.0;
  } else {
    const double sd = lerp(v_, r);
    const double sdd = lerp(a_, r) * dt;
    if (sdd > 1e-12)
      lam = (-sd + std::sqrt(sd * sd + 4.0 * sdd * v_target)) / (2.0 * sdd);
    else if (sd > 1e-12)
      lam = v_target / sd;
    else
      lam = 1.0;
    lam = lam < 0.0 ? 0.0 : (lam > 1.0 ? 1.0 : lam);
  }
  if (lam == 1.0 && probe_left_ <= 0.0) {  // back on the plan
    restoring_ = false;
    probe_acc_ = 0.0;
  }
  const bool exact = lam == 1.0 && lam_ == 1.0;
  double tau = tau_ + lam * dt;
  if (tau > duration_s_) tau = duration_s_;
  tau_ = tau;
  r = row(tau);
  double v_new;
  if (exact) {
    fill_at(r, 0.0, 0.0, true);
    v_new = o.ref[3];
  } else {
    v_new = lam * (r.f == 0.0 ? v_[r.i] : lerp(v_, r));
    fill_at(r, v_new, (v_new - v_prev) / dt, false);
  }
  lam_ = lam;
  vref_ = v_new;
  o.time_scale = lam;
  o.virtual_time_s = tau > 0.0 ? tau : 0.0;
  o.done = tau >= duration_s_;
  if (stopping_ && v_new <= 1e-9) {
    stopped_ = true;
    o.ref[3] = o.ref[4] = o.ref[5] = o.ref[6] = 0.0;
    o.time_scale = 0.0;
    o.done = true;
  }
  return StepStatus::kOk;
}

}  // namespace slipd
