// Traction-aware reference governor: replays a planned trajectory through a
// virtual time tau advancing at dtau/dt = lambda in [0, 1], lambda chosen each
// period from the estimated grip, the braking distance left and the robot's
// lag (the path never changes, only how fast it is traversed).
//
// A port of ReferenceGovernor (tests/reference/governor_ref.py), which stays
// the reference implementation (slipd/governor.py documents the law): the
// same branches in the same order and the same floating-point operations in
// the same order, so the two agree to rounding (tests/governor/test_governor_core.py). Real-time path: the
// tables are copied at construction; update(), stop() and reset() never
// allocate or throw. Not thread-safe: one caller at a time (the bindings hold
// the GIL for every call, which serialises the loop and the status reader).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <mutex>
#include <vector>

#include "slipd/config.hpp"

namespace slipd {

// Tuning of the governor (SI units); defaults and meaning as
// slipd.governor.GovernorParams. Validated by validate_governor_params().
struct GovernorParams {
  double margin = 0.85;               // share of the estimated friction accelerating may use
  double brake_margin = 0.8;          // share braking may use (braking never probes)
  double driven_load_share = 0.8;     // share of the weight on the driven wheels
  double gravity_mps2 = 9.80665;
  double drag_per_mass_1ps = 2.0 / 69.263;  // body drag / mass [1/s] (accel budget only)
  double probe_gain = 0.5;            // extra acceleration budget at zero confidence
  double lead_target_m = 0.05;        // lead the reference may keep over the robot
  double lead_gain_1ps = 5.0;         // speed per metre of lead error
  double lead_max_m = 0.15;           // the reference holds at this lead
  double wait_decel_mps2 = 2.0;       // how hard the reference may slow to wait for the robot
  double mu_floor = 0.005;            // mu_hat is clamped to [mu_floor, mu_cap]
  double mu_cap = 2.0;
  // Grip before slip: braking planned from a lower confidence
  // bound on mu, deceleration probes before the bound's braking curve binds.
  bool probing = true;
  double mu_assured = 0.04;           // grip every floor is assumed to give (the bound's floor)
  double grip_hold_m = 1.5;           // shown grip is trusted this far of travel [m] ...
  double grip_fade_m = 0.5;           // ... then fades with this e-folding distance [m]
  double probe_accept = 0.95;         // shown grip within this share of the need covers it
  double probe_lead_s = 0.25;         // probe this long before the bound's curve binds [s]
  double probe_duration_s = 0.3;      // longest probe [s]
  double probe_jerk_mps3 = 10.0;      // jerk into and out of a probe [m/s^3]
  double probe_min_speed_mps = 0.1;   // no probe below this reference speed [m/s]
  double probe_confidence_max = 0.25; // no probe while mu_hat's confidence is above this
};

// The checks of GovernorParams.__post_init__, in its order; `name` is the
// field, without the "GovernorParams." prefix.
Check validate_governor_params(const GovernorParams& p);

// Borrowed views of the tables slipd.governor builds from a Trajectory (see
// its _governor_tables); the Governor copies them.
struct GovernorTables {
  // Per virtual time on the grid tau_k = k dt_s, k = 0..n, n_rows = n + 1:
  // arc length [m], speed [m/s], acceleration [m/s^2], pose [m, m, rad],
  // curvature [1/m] and its arc-length derivative [1/m^2].
  const double* s_m = nullptr;
  const double* v_mps = nullptr;
  const double* a_mps2 = nullptr;
  const double* x_m = nullptr;
  const double* y_m = nullptr;
  const double* theta_rad = nullptr;
  const double* kappa_1pm = nullptr;
  const double* dkappa_1pm2 = nullptr;
  std::size_t n_rows = 0;
  // Uniform arc-length grid s_j = j grid_spacing_m for projecting the robot
  // on the path: position [m] and the cosine/sine of the path heading.
  const double* grid_x_m = nullptr;
  const double* grid_y_m = nullptr;
  const double* grid_cos = nullptr;
  const double* grid_sin = nullptr;
  std::size_t n_grid = 0;
  double grid_spacing_m = 0.0;
  double length_m = 0.0;    // path length L
  double duration_s = 0.0;  // planned duration (tau stops there)
  double dt_s = 0.0;        // step of the per-tau grid
  // The traction map's remembered grip at each grid point (n_grid; inf:
  // unknown); nullptr: no map.
  const double* grid_mu_prior = nullptr;
};

// Sizes (n_rows, n_grid >= 2), finite entries, dt_s and grid_spacing_m > 0,
// length_m and duration_s >= 0.
Check validate_governor_tables(const GovernorTables& t);

// One period's reference (fields as slipd.governor.GovernorOutput).
struct GovernorOutput {
  std::array<double, 7> ref{};        // x, y, theta, v, w, dv, dw
  double s_ref_m = 0.0;               // reference arc length
  double s_robot_m = 0.0;             // robot's projection on the path (may pass L)
  double lead_m = 0.0;                // s_ref - s_robot
  double time_scale = 1.0;            // lambda = dtau/dt
  double virtual_time_s = 0.0;        // tau
  double accel_limit_mps2 = std::numeric_limits<double>::infinity();
  double decel_limit_mps2 = std::numeric_limits<double>::infinity();
  bool done = false;                  // the reference has reached the goal
  std::int64_t rejected = 0;          // updates refused (bad dt)
  double mu_lcb = std::numeric_limits<double>::quiet_NaN();  // bound braking was planned from
  double mu_shown = 0.0;              // grip the floor has shown (held, then fading)
  bool probing = false;               // a deceleration probe is on
  std::int64_t probes = 0;            // probes since reset
  double mu_map_ahead = std::numeric_limits<double>::infinity();  // least remembered grip ahead
};

class Governor {
 public:
  // Arguments must have passed validate_governor_params/_tables.
  Governor(const GovernorParams& params, const GovernorTables& tables);

  // Back to the start of the trajectory (at rest, lambda = 1).
  void reset();
  // Bring the reference to rest along the path at decel_mps2 or less (the
  // friction budget if smaller), never past the goal; NaN or <= 0 takes
  // wait_decel_mps2.
  void stop(double decel_mps2);
  bool stopping() const { return stopping_; }

  // Advance one control period of dt_s [s] from the measured position
  // (x_m, y_m) [m], the robot speed [m/s], mu_hat and its confidence in
  // [0, 1], the friction the wheels transmit now without sliding (mu_used,
  // NaN: nothing shown) and whether a wheel slides. Non-finite inputs fall
  // back as in Python. A dt_s that is not finite and > 0 changes nothing but
  // output().rejected and returns kNonPositiveDt; otherwise kOk.
  StepStatus update(double dt_s, double x_m, double y_m, double robot_speed_mps, double mu_hat,
                    double confidence,
                    double mu_used = std::numeric_limits<double>::quiet_NaN(),
                    bool sliding = false);
  const GovernorOutput& output() const { return out_; }

  const GovernorParams& params() const { return p_; }
  double length_m() const { return length_m_; }
  double duration_s() const { return duration_s_; }
  double dt_s() const { return dt_s_; }

  // For callers that share the governor between threads (the bindings hold
  // it for every call, Cycle::step while it updates the governor); the
  // methods above do not lock.
  std::mutex& mutex() const { return mutex_; }

 private:
  struct Row {
    std::size_t i;
    double f;  // fraction towards row i + 1; 0 on the grid
  };
  Row row(double tau) const;
  static double lerp(const std::vector<double>& col, Row r);
  void fill_at(Row r, double v, double dv, bool exact);
  double project(double x_m, double y_m) const;

  mutable std::mutex mutex_;
  GovernorParams p_;
  // Per-tau tables, n_ + 1 rows each.
  std::vector<double> s_, v_, a_, x_, y_, th_, k_, dk_;
  std::vector<double> brake_ahead_;  // largest planned deceleration from row k on [m/s^2]
  std::size_t n_ = 0;
  // Projection grid.
  std::vector<double> gx_, gy_, gc_, gsn_;
  std::vector<double> mu_map_;  // least remembered grip from grid point j on (inf: none)
  double gs_ = 0.0;
  double length_m_ = 0.0, duration_s_ = 0.0, dt_s_ = 0.0;

  // State (Python: _tau, _lam, _vref, _s_robot, _mu, _goal_s, _stop_decel,
  // stopping, _stopped).
  double tau_ = 0.0;
  double lam_ = 1.0;
  double vref_ = 0.0;
  double s_robot_ = 0.0;
  double mu_ = 0.0;
  double goal_s_ = 0.0;
  double stop_decel_ = 0.0;
  bool stopping_ = false;
  bool stopped_ = false;
  // Grip before slip (Python: _shown, _shown_dist, _probe_left, _probe_decel,
  // _probe_acc, _restoring).
  double shown_ = 0.0;
  double shown_dist_ = 0.0;
  double cap_ = std::numeric_limits<double>::infinity();  // ceiling a slide put on shown_
  double cap_dist_ = 0.0;                                  // travel since that slide [m]
  double probe_left_ = 0.0;
  double probe_decel_ = 0.0;
  double probe_jerk_ = 0.0;  // the probe's jerk [m/s^3]
  double probe_acc_ = 0.0;
  bool restoring_ = false;
  // The point estimate's braking limit of the last update, what stop() brakes
  // on; like the output's limits it survives reset().
  double a_dec_pt_ = std::numeric_limits<double>::infinity();
  GovernorOutput out_;
};

}  // namespace slipd
