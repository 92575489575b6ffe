// One control period of the daemon's loop, in the core: state estimator ->
// traction estimator (while the drives are powered, every traction_every
// periods on the time-weighted mean torque sent) -> reference (an external row
// or the governor) -> Controller::step (paper Eq. 8-20) -> torque and
// torque-rate limiter -> the loop's numeric checks. tests/core/test_cycle.py
// composes the same steps from the core's parts and the Python limiter of
// tests/reference/limiter_ref.py, in the same order and with the same
// arithmetic, and checks the two agree to the bit. simulate_cycle() (sim.hpp)
// runs the same Cycle between the sensor models and the plant.
//
// Real-time rules as Controller: fixed-size state, no allocation and no
// exception in step(); errors come back as a CycleStatus. A step refused for
// bad input (CycleStatus below kControllerRejectedInput) changes nothing.
// Thread safety: step(), arm(), zero_torque(), set_governor() and the other
// setters hold the Cycle's mutex; step() also holds the estimator's (and, when
// governed, the governor's) mutex() while it uses them, so position fixes
// may come to the estimator from any thread (the bindings lock it too) while
// the loop steps with the GIL released. The Controller keeps its own mutex
// (gains are swapped by the daemon between two steps).
#pragma once

#include <array>
#include <cstdint>
#include <mutex>

#include "slipd/compensation.hpp"
#include "slipd/config.hpp"
#include "slipd/controller.hpp"
#include "slipd/estimator.hpp"
#include "slipd/governor.hpp"
#include "slipd/traction.hpp"

namespace slipd {

struct HistoryColumn {
  const char* name;
  int offset;
  int width;
};

// The limits of slipd.config [limits] the loop checks, the torque limiter's
// (tests/reference/limiter_ref.py) and the bounds past which an input is absurd.
struct CycleParams {
  double tau_max_nm = 20.0;                 // per wheel, |tau| <= tau_max
  double torque_rate_max_nm_per_s = 2000.0; // |d tau| <= rate * nominal_dt_s per period
  double nominal_dt_s = 1e-3;               // the loop's period [s]
  int traction_every = 2;                   // traction update every N periods (~500 Hz)
  double tracking_error_max_m = 0.5;        // hypot(x_e, y_e) above it: kTrackingError
  double heading_error_max_rad = 0.8;       // |th_e| above it: kHeadingError
  double weight_norm_max = 1e6;             // ||W||_F above it (or NaN): kWeightNorm
  double dt_max_s = 0.01;                   // a period outside (0, dt_max_s]: kBadTime
  double wheel_speed_max_mps = 100.0;       // |nu_i| above it: kBadWheelSpeed
  // Slip compensation in the kinematic loop (compensation.hpp); off by default.
  CompensationParams compensation{};
};

Check validate_cycle_params(const CycleParams& p);

// Status of one period. Codes below kControllerRejectedInput: the step was
// refused, nothing changed, the torques are zero. From kTrackingError on: the
// step was taken and the torques are those to send; the check failed after.
enum class CycleStatus : std::uint8_t {
  kOk = 0,
  kBadTime = 1,            // t not finite, or dt not in (0, dt_max_s]
  kBadWheelSpeed = 2,      // powered and a wheel speed NaN/inf or beyond wheel_speed_max_mps
  kBadImu = 3,             // powered, the IMU fresh and its yaw or rate NaN/inf
  kNoGovernor = 4,         // governed reference asked for and no governor set
  kControllerRejectedInput = 5,  // Controller::step refused (e.g. NaN reference): torques 0
  kTrackingError = 6,      // hypot(x_e, y_e) > tracking_error_max_m
  kHeadingError = 7,       // |th_e| > heading_error_max_rad
  kWeightNorm = 8,         // !(||W||_F <= weight_norm_max)
};
inline constexpr int kCycleStatusCount = 9;
const char* cycle_status_name(CycleStatus s);

struct CycleInput {
  double t_s = 0.0;              // monotonic time of this period [s]
  double dt_s = 1e-3;            // its length [s]
  double nu_l_mps = 0.0;         // wheel rim speeds [m/s]; NaN = no estimate
  double nu_r_mps = 0.0;
  double imu_yaw_rad = 0.0;      // IMU yaw [rad] and yaw rate [rad/s]
  double imu_rate_radps = 0.0;
  // The IMU's data is fresh: both values must then be finite (powered:
  // kBadImu). Not fresh, they are ignored (heading from odometry).
  bool imu_fresh = true;
  const double* ref = nullptr;   // external reference row x, y, theta, v, w, dv, dw
  bool ref_final = false;        // ... which is at rest and final
  bool governed = false;         // reference from the governor instead of ref
  bool powered = false;          // drives powered (ARMING, RUNNING, STOPPING)
  bool control = false;          // run the controller (RUNNING, STOPPING)
  bool stopping = false;         // STOPPING: a governed reference brakes to rest
};

struct CycleOutput {
  double tau_l_nm = 0.0;  // limited torques to send
  double tau_r_nm = 0.0;
  CycleStatus status = CycleStatus::kOk;
  bool final = false;     // reference at rest and final
};

// Telemetry row of one period, written into a caller-owned double buffer.
inline constexpr std::array<HistoryColumn, 32> kCycleColumns{{
    {"t", 0, 1},               // [s]
    {"pose_est", 1, 3},        // estimated x, y [m], theta [rad]
    {"body_est", 4, 2},        // estimated v [m/s], w [rad/s]
    {"nu_meas", 6, 2},         // wheel rim speeds the step used [m/s]
    {"ref", 8, 7},             // reference x, y, theta, v, w, dv, dw
    {"pose_error", 15, 3},     // (x_e, y_e, th_e), paper Eq. 8
    {"nu_c", 18, 2},           // wheel speed reference, Eq. 12 [m/s]
    {"tau_law", 20, 2},        // torque law output, Eq. 18 [N m]
    {"tau", 22, 2},            // limited torque sent [N m]
    {"g_hat", 24, 2},          // network output W^T phi [N m]
    {"weight_norm", 26, 1},    // ||W||_F
    {"saturated", 27, 1},      // 1 when either wheel hit tau_max in the law
    {"torque_limited", 28, 1}, // 1 when the limiter changed a torque
    {"slip_est", 29, 3},       // estimated slip l, r, mean
    {"mu_hat", 32, 2},         // peak friction estimate per wheel
    {"mu_confidence", 34, 2},  // its confidence [0, 1]
    {"mu_obs", 36, 2},         // observed |F|/N per wheel
    {"sliding", 38, 2},        // 1 while the wheel is judged sliding
    {"body_speed_tr", 40, 1},  // traction observer's body speed [m/s]
    {"time_scale", 41, 1},     // governor lambda = dtau/dt (1 ungoverned)
    {"lead", 42, 1},           // governor lead s_ref - s_robot [m]
    {"virtual_time", 43, 1},   // governor tau [s]
    {"s_ref", 44, 1},          // governor path parameter: reference arc length [m]
    {"s_robot", 45, 1},        // robot's projection on the path [m]
    {"heading_imu", 46, 1},    // 1 heading from the IMU, 0 from odometry
    {"fixes_used", 47, 1},     // position fixes the estimator has used
    {"status", 48, 1},         // CycleStatus code
    {"final", 49, 1},          // 1 reference at rest and final
    {"controlled", 50, 1},     // 1 the controller ran this period
    {"traction_updated", 51, 1},  // 1 the traction estimator updated this period
    {"governed", 52, 1},       // 1 the reference came from the governor
    {"step_status", 53, 1},    // the controller's StepStatus (why it rejected a step)
}};
inline constexpr int kCycleWidth = 54;

class Cycle {
 public:
  // controller and estimator are the caller's (the daemon sets gains on the
  // one and fixes on the other) and must outlive the Cycle. Arguments must
  // have passed the validate_* checks (traction params, cycle params).
  Cycle(Controller& controller, Estimator& estimator, const TractionEstimatorParams& tp,
        const CycleParams& params);

  // One period; row (kCycleWidth doubles) may be null.
  CycleStatus step(const CycleInput& in, CycleOutput& out, double* row);

  // Position fix for the estimator (any thread); false for bad values.
  bool add_fix(double x_m, double y_m, double t_s, double sigma_m);
  // Torque limit of the limiter (the daemon's set_gains changes tau_max);
  // false, and no change, unless finite and > 0.
  bool set_tau_max(double tau_max_nm);
  // The drives were asked to arm (slipd/loop.py begin_arming): limiter,
  // traction estimator and its torque accumulators back to zero.
  void arm();
  // Torque to zero (loop _zero_and_idle): limiter reset, nothing sent.
  void zero_torque();
  // What actually went out when it differs from the step's output (a send
  // that failed keeps the previous torque).
  void set_torque_sent(double tau_l_nm, double tau_r_nm);
  // The plan's governor (nullptr: none), braked at stop_decel_mps2 on STOPPING.
  // The governor must outlive its use here.
  void set_governor(Governor* governor, double stop_decel_mps2);
  bool has_governor() const;
  void reset_estimator(double x_m, double y_m, double theta_rad, bool theta_known);

  Estimator& estimator() { return estimator_; }
  // Copies under the lock.
  TractionEstimate traction_estimate() const;
  double tau_max_nm() const;
  bool torque_limited() const;
  const CycleParams& params() const { return p_; }
  const TractionEstimatorParams& traction_params() const { return traction_.params(); }
  Controller& controller() { return controller_; }
  long steps() const;
  // The kinematic compensation's state after the last period (a copy).
  CompensationState compensation_state() const;

 private:
  void write_row(double* row, const CycleInput& in, CycleStatus s, bool final,
                 bool controlled, bool traction_updated) const;
  void apply_limiter(double law_l, double law_r);

  mutable std::mutex mutex_;
  Controller& controller_;
  Estimator& estimator_;
  TractionEstimator traction_;
  CycleParams p_;
  Governor* governor_ = nullptr;
  double stop_decel_mps2_ = 0.0;
  double inv_radius_;
  double step_nm_;
  // Torque limiter (its Python reference: tests/reference/limiter_ref.py).
  double lim_l_ = 0.0, lim_r_ = 0.0;
  bool limited_ = false;
  // Torque sent last period (applied over the one that just ended).
  double sent_l_ = 0.0, sent_r_ = 0.0;
  // Traction accumulators and its last output (mu_l, mu_r, c_l, c_r, v,
  // min mu_obs, 1 if a wheel slides).
  int tr_n_ = 0;
  double tr_dt_ = 0.0, tr_tl_ = 0.0, tr_tr_ = 0.0;
  long fixes_seen_ = 0;
  std::array<double, 7> tr_out_{};
  // Last values for the telemetry row.
  EstimatorOutput est_out_{};
  double nu_l_ = 0.0, nu_r_ = 0.0;
  std::array<double, 7> ref_{};
  StepDiagnostics diag_{};
  KinematicCompensator comp_;
  double time_scale_ = 1.0, lead_ = 0.0, vtime_ = 0.0, s_ref_ = 0.0, s_robot_ = 0.0;
  long steps_ = 0;
};

}  // namespace slipd
