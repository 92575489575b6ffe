// State estimation for the control loop: pose, body velocity and wheel slip.
// The same equations as tests/reference/estimator_ref.py (the reference the
// differential tests compare against; slipd/estimation.py's module docstring
// has the derivation):
//  * heading: complementary filter of the gyro rate and the IMU yaw,
//    theta += w dt + min(1, k dt) wrap(yaw + offset - (theta + w dt));
//  * position: dead reckoning with the slip-corrected ground speed
//    (1 - s_bar) v_odo (brief section 3, u_i = (1 - s_i) nu_i) and an EKF on
//    X = (x, y, s_bar) corrected by late position fixes, each compared with
//    the estimate at its own time stamp from a ring buffer;
//  * per-wheel slip s_i = (nu_i - u_i) / max(|nu_i|, |u_i|), low-passed;
//  * a second EKF of the same form, the steady-slip channel, on the same
//    odometry, heading and fixes but with a slow random walk of its slip
//    (steady_slip_process_noise_per_sqrt_s): the steady part of the slip
//    (a wheel radius off, a floor's constant creep) without the fast
//    channel's noise, for the kinematic compensation (compensation.hpp).
// Fixed-size storage chosen at compile time: update() and add_fix() never
// allocate.
#pragma once

#include <array>
#include <mutex>

#include "slipd/config.hpp"

namespace slipd {

struct EstimatorConfig {
  double heading_gain_per_s = 5.0;            // weight of the IMU yaw [1/s]
  double imu_yaw_offset_rad = 0.0;            // world heading = IMU yaw + offset [rad]
  double position_fix_noise_m = 0.005;        // default 1-sigma of a fix [m]
  double odometry_noise_m_per_sqrt_m = 0.01;  // [m/sqrt(m)]
  double slip_process_noise_per_sqrt_s = 0.5; // random walk of s_bar [1/sqrt(s)]
  double slip_filter_tau_s = 0.05;            // per-wheel slip low-pass [s]
  // Random walk of the steady-slip channel's s_bar [1/sqrt(s)]: 0.01 learns
  // a 3 % radius error in about 1 m of travel with 5 mm fixes at 20 Hz, where
  // the fast channel's s_bar (0.5) swings by +-0.1 between fixes.
  double steady_slip_process_noise_per_sqrt_s = 0.01;
  double fix_max_age_s = 0.5;                 // older fixes are dropped [s]
  // Mahalanobis gate: a fix whose innovation is more than this many sigma
  // from the estimate (innovation covariance P_xy + sigma^2 I) is not fused,
  // only counted; 0 = no gate.
  double fix_gate_sigma = 0.0;
  // Re-localisation: this many gated fixes in a row whose innovations agree
  // with each other (the robot really is there, a localiser does not jump
  // about) move the estimate to them; 0 = never.
  int relocalise_fixes = 0;
  double wheel_radius_m = 0.0625;
  double track_m = 0.412;                     // wheel separation d [m]
};

// The first config value out of range, if any.
Check validate_estimator_config(const EstimatorConfig& c);

// What one update gives the loop.
struct EstimatorOutput {
  double x_m = 0.0, y_m = 0.0, theta_rad = 0.0;
  double v_mps = 0.0, w_radps = 0.0;
  double slip_l = 0.0, slip_r = 0.0, slip_mean = 0.0;
};

class Estimator {
 public:
  static constexpr int kHistory = 4096;   // lag-compensation slots (4 s at 1 kHz)
  static constexpr int kFixQueue = 64;    // queued fixes; the oldest goes when full
  static constexpr double kSlipSpeedFloorMps = 0.05;
  // Physical bounds of a fix: below 1 mm nothing measures a robot's position,
  // above 100 m a fix says nothing; sigma^2 and the innovations then stay far
  // from overflow (sigma 1e155 once made sigma^2 inf and the pose NaN).
  static constexpr double kFixSigmaMinM = 1e-3;
  static constexpr double kFixSigmaMaxM = 100.0;
  static constexpr double kFixCoordinateMaxM = 1e7;
  // update(): beyond these a wheel speed counts as 0, an IMU value as missing,
  // and dt is clamped to [0, kDtMaxS].
  static constexpr double kWheelSpeedMaxMps = 100.0;
  static constexpr double kImuRateMaxRadps = 100.0;  // a WIT gyro ends at 34.9 rad/s
  static constexpr double kImuYawMaxRad = 1e6;
  static constexpr double kDtMaxS = 1.0;  // |x|, |y| (the supervisor's workspace is tighter)
  // Two gated fixes agree when their innovations differ by at most
  // kAgreeSigmas times their combined sigma plus kAgreeMarginM (what the dead
  // reckoning can drift between two fixes while the wheels slide).
  static constexpr double kAgreeSigmas = 4.0;
  static constexpr double kAgreeMarginM = 0.05;
  static constexpr int kRelocaliseFixesMax = 1000;
  // Why the pose last jumped to a fix (last_relocalise_kind()).
  static constexpr int kRelocaliseNone = 0, kRelocaliseFirstFix = 1, kRelocaliseRequested = 2,
                       kRelocaliseConsistent = 3;
  // What became of a fix (fix_outcome()).
  static constexpr int kFixPending = 0, kFixUsed = 1, kFixGated = 2, kFixDropped = 3,
                       kFixRelocalised = 4, kFixUnknown = -1;

  // cfg must have passed validate_estimator_config.
  explicit Estimator(const EstimatorConfig& cfg);

  // Restart at a pose; without theta the next IMU yaw sets the heading. The
  // pose is then the caller's word: the next fix goes through the gate. (A
  // new estimator's first fix instead sets the pose: see relocalise().)
  void reset(double x_m, double y_m, double theta_rad, bool theta_known);

  // The next fix sets the pose whatever the gate says: fused if it agrees
  // with the estimate, jumped to (variance sigma^2) if the gate refuses it.
  void relocalise() { take_next_fix_ = true; }
  bool relocalise_pending() const { return take_next_fix_; }

  // What a slide can have moved the robot: while the traction estimator
  // flags a slide or its body speed and the wheels' odometry speed differ by
  // more than threshold_mps, the position's 1-sigma (each axis, both
  // channels) grows by that difference times dt_s, so that the fixes after
  // the slide pass the gate. Non-finite or negative inputs change nothing.
  void widen_for_slide(double body_speed_mps, bool sliding, double threshold_mps, double dt_s);

  // Queue an absolute position fix true at monotonic time t_s with 1-sigma
  // noise sigma_m. Returns false (and queues nothing) for a non-finite value,
  // sigma_m outside [kFixSigmaMinM, kFixSigmaMaxM] or a coordinate beyond
  // kFixCoordinateMaxM.
  bool add_fix(double x_m, double y_m, double t_s, double sigma_m);
  // The number add_fix gave the fix it queued last (1, 2, ...; 0: none yet).
  long last_fix_id() const { return fix_ids_; }
  // What became of fix `id` (kFix*), its Mahalanobis distance [sigma] and
  // the position it said (carried to now); kFixUnknown once 64 newer fixes
  // have been applied, or for an id never given.
  int fix_outcome(long id, double* distance_sigma = nullptr) const;

  // One cycle. imu_* NaN: the IMU is stale or absent (heading from
  // odometry). The other inputs must be finite (the loop checks first).
  void update(double t_s, double dt_s, double nu_l_mps, double nu_r_mps, double imu_yaw_rad,
              double imu_rate_radps, EstimatorOutput& out);

  const EstimatorConfig& config() const { return cfg_; }
  double x_m() const { return x_; }
  double y_m() const { return y_; }
  double theta_rad() const { return theta_; }
  double v_mps() const { return v_; }
  double w_radps() const { return w_; }
  double v_odo_mps() const { return v_odo_; }
  double nu_l_mps() const { return nu_l_; }
  double nu_r_mps() const { return nu_r_; }
  double slip_l() const { return slip_l_; }
  double slip_r() const { return slip_r_; }
  double slip_mean() const { return slip_mean_; }
  bool heading_initialised() const { return heading_initialised_; }
  bool heading_from_imu() const { return heading_from_imu_; }
  long fixes_used() const { return fixes_used_; }
  long fixes_dropped() const { return fixes_dropped_; }
  long fixes_gated() const { return fixes_gated_; }
  long gated_in_row() const { return gated_in_row_; }
  long relocalisations() const { return relocalisations_; }
  int last_relocalise_kind() const { return last_reloc_kind_; }
  double last_relocalise_jump_m() const { return last_reloc_jump_m_; }
  double last_distance_sigma() const { return last_d_sigma_; }
  double fix_now_x_m() const { return fix_now_x_; }
  double fix_now_y_m() const { return fix_now_y_; }
  double position_sigma_m() const;
  double slip_sigma() const;
  // The steady-slip channel: its mean slip, per-wheel slips (low-passed as
  // slip_l/slip_r) and the 1-sigma of its mean slip.
  double steady_slip_mean() const { return steady_.slip; }
  double steady_slip_l() const { return steady_slip_l_; }
  double steady_slip_r() const { return steady_slip_r_; }
  double steady_slip_sigma() const;
  // Start the steady channel from a slip learnt earlier (a checkpoint, read
  // back after a restart): its mean slip and the 1-sigma it had, the
  // position part of the channel untouched and uncorrelated with it.
  // Returns false (and changes nothing) unless both are finite,
  // |mean| <= kSteadySlipRestoreMax and 0 < sigma <= kSteadySlipSigmaMax.
  static constexpr double kSteadySlipRestoreMax = 0.5;
  static constexpr double kSteadySlipSigmaMax = 1.0;
  bool restore_steady_slip(double mean, double sigma);
  const std::array<double, 6>& covariance() const { return p_; }  // p00 p01 p02 p11 p12 p22

  // For callers that share the estimator between threads (the bindings hold
  // it for every call, Cycle::step for its whole use); the methods above do
  // not lock.
  std::mutex& mutex() const { return mutex_; }

 private:
  struct Fix {
    double x_m, y_m, t_s, sigma_m;
    long id;
  };
  struct Outcome {
    long id = 0;
    int code = kFixUnknown;
    double d_sigma = 0.0;
  };
  // The steady channel's EKF on X = (x, y, s_bar): position, covariance
  // (p00 p01 p02 p11 p12 p22) and the corrections applied so far (history
  // coordinates); the same equations as the main channel's (estimator.cpp's
  // ekf_predict and ekf_correct serve both).
  struct SlipEkf {
    double x = 0.0, y = 0.0, slip = 0.0;
    std::array<double, 6> p{};
    double cx = 0.0, cy = 0.0;
  };
  // Index of the newest history slot at or before t_s; -1: none.
  int history_index(double t_s) const;
  void apply_fix(const Fix& f);
  void record(const Fix& f, int code, double d_sigma);
  // Move both channels by their innovations to the fix (a jump), the
  // position variance r + spread^2, uncorrelated with the slip.
  void jump_to(const Fix& f, int j, double ix, double iy, double spread_m, int kind);

  mutable std::mutex mutex_;
  EstimatorConfig cfg_;
  double x_ = 0.0, y_ = 0.0, theta_ = 0.0;
  bool heading_initialised_ = false;
  bool heading_from_imu_ = true;
  double slip_mean_ = 0.0;
  std::array<double, 6> p_{};
  SlipEkf steady_{};
  double steady_slip_l_ = 0.0, steady_slip_r_ = 0.0;
  double v_ = 0.0, w_ = 0.0, v_odo_ = 0.0, nu_l_ = 0.0, nu_r_ = 0.0;
  double slip_l_ = 0.0, slip_r_ = 0.0;
  double cx_ = 0.0, cy_ = 0.0;  // corrections applied so far (history coordinates)
  int hi_ = 0, hn_ = 0;
  double t_;  // time of the last update [s]; -inf before the first
  std::array<double, kHistory> hist_t_{}, hist_x_{}, hist_y_{};
  std::array<double, kHistory> hist_sx_{}, hist_sy_{};  // the steady channel's
  std::array<Fix, kFixQueue> fixes_{};
  int fix_head_ = 0, fix_count_ = 0;
  long fixes_used_ = 0, fixes_dropped_ = 0, fixes_gated_ = 0;
  long fix_ids_ = 0;
  std::array<Outcome, kFixQueue> outcomes_{};
  bool take_next_fix_ = true;  // a new estimator's first fix sets the pose
  long gated_in_row_ = 0;      // gated fixes since the last one used
  long agree_run_ = 0;         // of those, how many in a row agree
  double agree_ix_ = 0.0, agree_iy_ = 0.0, agree_sigma_ = 0.0;  // the last gated one's
  double agree_spread_m_ = 0.0;  // largest disagreement within the run
  long relocalisations_ = 0;
  int last_reloc_kind_ = kRelocaliseNone;
  double last_reloc_jump_m_ = 0.0;
  double last_d_sigma_ = 0.0;
  double fix_now_x_ = 0.0, fix_now_y_ = 0.0;
};

}  // namespace slipd
