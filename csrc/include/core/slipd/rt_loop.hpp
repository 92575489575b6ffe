// The control period in a C++ thread of its own: absolute-deadline timer ->
// drive link read (the bus drained into it) and the IMU's stream -> the
// per-period judgements (ages, numbers, heartbeat states, position fixes,
// overrun streak, stall) -> the reference (velocity generator, a plan's
// grid, the plan's governor, a stop) -> Cycle::step -> link write -> a row
// into a fixed-size ring. Never takes the GIL, never allocates after
// construction, never waits on the supervisor: Python talks to it through
// fixed-size lock-free mailboxes (commands in; state, events and the
// non-cyclic frames, in the link's queue, out).
//
// The state machine and its semantics are those of slipd/loop.py's
// ControlLoop (the reference: tests/core/test_rt_loop_parity.py steps both
// on the same frames): states numbered as the flight recorder numbers
// slipd.safety.State; faults by slipd.safety.FaultCode with the stop
// category of their [stop] group. Category 0 is taken in the cycle that
// sees it (zero torque written in that cycle, FAULT). Category 1 brakes
// along the path at floor_decel_mps2() (FAULT_STOP): governed through the
// governor's stop, an ungoverned plan through a path brake on its grid
// (the arc length advanced at a falling speed, the pose interpolated by
// arc length), velocity mode through its generator; bounded by
// max_duration_s and by the pose error's divergence from where the stop
// began, ended by the at-rest test, then zero torque and FAULT. An
// operator stop (STOPPING) ends in IDLE. A supervisor that stops beating
// (beat() older than supervisor_timeout_s) brings a category 1 stop
// without a fault code.
//
// step_once(now) runs one period without the thread, for lockstep: the
// same period body, so two lockstep runs fed the same frames are
// bit-identical.
#pragma once

#include <atomic>
#include <cstdint>
#include <limits>
#include <memory>
#include <thread>

#include "slipd/cycle.hpp"
#include "slipd/drive_link.hpp"
#include "slipd/frame_io.hpp"
#include "slipd/governor.hpp"
#include "slipd/timer.hpp"
#include "slipd/wit.hpp"

namespace slipd {

struct RtLoopParams {
  double period_s = 1e-3;
  double spin_s = 50e-6;            // RateTimer's busy-wait before each deadline
  int realtime_priority = 0;        // SCHED_FIFO priority; 0: not asked for
  std::uint64_t cpu_mask = 0;       // CPU affinity (bit n: CPU n); 0: not asked for
  bool lock_memory = false;         // mlockall(MCL_CURRENT | MCL_FUTURE)
  double supervisor_timeout_s = 0.5;  // no beat() for this long: category 1 stop; 0: off
  // [drives]
  double heartbeat_timeout_s = 0.1;
  double encoder_timeout_s = 0.02;
  std::uint32_t closed_loop_state = 8;  // ODrive AXIS_STATE_CLOSED_LOOP_CONTROL
  double arm_settle_s = 0.05;       // armed: both closed loop since the request, this long after it
  double arm_timeout_s = 2.0;       // not armed this long after the request: DRIVE_REFUSED_CLOSED_LOOP
  int send_error_streak_limit = 5;  // this many failed sends in a row: DRIVE_SEND_FAILED
  // [imu]
  double imu_stale_timeout_s = 0.05;
  bool imu_fault_on_stale = false;  // on_stale = "fault" (else the heading degrades to odometry)
  // [estimation]
  double fix_timeout_s = 0.0;       // no fix used for this long while driving: POSITION_FIXES_LOST; 0: off
  double fix_max_age_s = 0.5;       // the body-speed part of the at-rest test needs a fix this recent
  // [loop]
  int overrun_streak_limit = 5;     // this many missed deadlines in a row: OVERRUN_STREAK
  double stall_fault_s = 0.0;       // one period longer than this while driving: LOOP_STALL; 0: off
  // [limits] the velocity generator and the at-rest test
  double a_max_mps2 = 1.0;
  double d_max_mps2 = 1.0;
  double dw_max_radps2 = 4.0;
  double at_rest_mps = 0.02;        // both wheels below it ...
  double stop_settle_s = 0.2;       // ... for this long ...
  double stop_body_speed_max_mps = 0.0;  // ... and the body's mean speed magnitude below it; 0: off
  double max_settle_s = 3.0;        // reference at rest, robot not within stop_settle_s + this: idled
  // A robot that stands moves again once its wheels (odometry) have taken
  // it this far or turned it this much outside driving: rocked or nudged in
  // place it still stands (slipd.loop _LEAVE_PLACE_M, _LEAVE_PLACE_RAD).
  double leave_place_m = 0.05;
  double leave_place_rad = 0.1;
  double track_m = 0.3;             // wheel track [m] (the place's turn from the wheels)
  // [governor] (the floor's braking limit) and [stop]
  bool governor_enabled = false;    // the velocity generator never outruns the floor's grip
  double brake_margin = 0.8;
  double driven_load_share = 0.8;
  double decel_min_mps2 = 0.2;
  double decel_max_mps2 = 3.0;
  double max_duration_s = 5.0;      // no controlled stop outlasts it
  double divergence_m = 0.25;       // a fault stop whose pose error grows by more escalates
  bool operator_coasts = false;     // stop.operator = 0
  // Stop category (0 or 1) per fault group of slipd.safety.FAULT_GROUPS.
  int category_imu = 1, category_fixes = 1, category_tracking = 1, category_weights = 1,
      category_overrun = 1;
};

Check validate_rt_loop_params(const RtLoopParams& p);

// Numbered as slipd.safety.State's order (the flight recorder's state codes).
enum class RtState : std::uint8_t {
  kIdle = 0, kArming = 1, kRunning = 2, kStopping = 3, kFault = 4, kEstop = 5, kFaultStop = 6
};

// slipd.safety.FaultCode numbers the loop raises itself.
namespace fault {
inline constexpr int kHeartbeatStale = 20, kEncoderStale = 21, kDriveError = 22,
                     kRefusedClosedLoop = 23, kLeftClosedLoop = 24, kSendFailed = 25, kCanBusOff = 26,
                     kImuStale = 30, kNonFiniteMeasurement = 31, kFixesLost = 32,
                     kNonFiniteEstimate = 33, kTrackingError = 40, kHeadingError = 41,
                     kWeightNorm = 42, kControllerRejected = 43, kOverrunStreak = 50,
                     kLoopStall = 52;
}

enum class RtEventCode : std::uint8_t {
  kArming = 0,     // arm request taken
  kRunning = 1,    // armed: both drives in closed loop
  kFault = 2,      // fault: `fault` its code, `category` its stop category, value a figure
  kStopBegun = 3,  // detail: RtStopKind, value: deceleration [m/s^2] (a coast: when the
                   // stop began), value2: speed [m/s], x/y: where
  kStopEnded = 4,  // detail: RtStopOutcome, value: duration [s], value2: distance [m]
  kEstop = 5,
  kReset = 6,      // FAULT/ESTOP -> IDLE
  kIdle = 7,       // ARMING -> IDLE (an operator stop before the drives armed)
  kRelocalised = 8,  // the pose jumped to the fixes: value the jump [m], detail its kind, x/y the pose
};
enum class RtStopKind : std::uint8_t {
  kOperator = 0, kFault = 1, kEndOfPath = 2, kSupervisorLost = 3, kCoast = 4
};
enum class RtStopRef : std::uint8_t {
  kVelocity = 0, kGovernor = 1, kStopPlan = 2, kPathBrake = 3, kNone = 4
};
enum class RtStopOutcome : std::uint8_t {
  kAtRest = 0, kMaxDuration = 1, kEscalated = 2, kInterrupted = 3, kSettleTimeout = 4,
  kLocalisationLost = 5, kOperatorCoast = 6, kCoastedToRest = 7
};

struct RtEvent {
  double t_s = 0.0;
  RtEventCode code = RtEventCode::kArming;
  std::int8_t wheel = -1;
  std::int8_t category = -1;
  std::uint8_t detail = 0;   // stop kind / outcome; kStopBegun: RtStopRef in `reference`
  std::uint8_t reference = 0;
  std::int16_t fault = 0;
  double value = 0.0, value2 = 0.0, x_m = 0.0, y_m = 0.0;
};

enum class RtCommandKind : std::uint8_t {
  kVelocity = 0,  // v, w, timeout_s (0: none), t_s: when it was given
  kArm = 1,       // IDLE -> ARMING at t_s (the supervisor has asked the drives to arm)
  kStop = 2,      // operator stop: ARMING -> IDLE, RUNNING -> STOPPING
  kEstop = 3,     // at t_s (the drives' Estop frames sent then): the coast is measured from it
  kReset = 4,     // FAULT/ESTOP -> IDLE
  kPlan = 5,      // a plan: grid (rows x 7) and s_m (rows), or governor (plus decel_mps2)
  kStopPlan = 6,  // an operator stop's deceleration grid from start_index on (ungoverned plan)
  kFault = 7,     // a fault the supervisor judged (health): fault_code, its category applies
  kTauScale = 8,  // the health derate: tau_max = base * max(value, 1e-3)
  kTauMax = 9,    // the base torque limit (set_gains' tau_max) [N m]: value
  kImuFd = 10,    // the IMU's descriptor after a reconnect: fd (-1: none); the old one
                  // is never read again once this is taken (snapshot imu_fd)
};
// A command. The arrays and the governor are the caller's and must outlive
// their use: a plan is in use from the period that takes it until one
// that takes the next plan (plan_seq_in_use() says which).
struct RtCommand {
  RtCommandKind kind = RtCommandKind::kVelocity;
  double t_s = 0.0;
  double v_mps = 0.0, w_radps = 0.0, timeout_s = 0.0;
  const double* grid = nullptr;
  const double* s_m = nullptr;
  int rows = 0;
  int start_index = 0;
  Governor* governor = nullptr;
  double decel_mps2 = 0.0;
  int fault_code = 0;
  double value = 0.0;
  int fd = -1;
  std::uint64_t seq = 0;
};

// Fixed-size single-producer single-consumer ring; push fails (counted) when full.
template <class T, int N>
class Mailbox {
 public:
  bool push(const T& v) {
    const std::uint32_t t = tail_.load(std::memory_order_relaxed);
    if (t - head_.load(std::memory_order_acquire) >= static_cast<std::uint32_t>(N)) {
      dropped_.fetch_add(1, std::memory_order_relaxed);
      return false;
    }
    slots_[t % N] = v;
    tail_.store(t + 1, std::memory_order_release);
    return true;
  }
  bool pop(T& out) {
    const std::uint32_t h = head_.load(std::memory_order_relaxed);
    if (h == tail_.load(std::memory_order_acquire)) return false;
    out = slots_[h % N];
    head_.store(h + 1, std::memory_order_release);
    return true;
  }
  std::uint64_t dropped() const { return dropped_.load(std::memory_order_relaxed); }

 private:
  T slots_[N];
  std::atomic<std::uint32_t> head_{0}, tail_{0};
  std::atomic<std::uint64_t> dropped_{0};
};

// The ring's row: the Cycle's telemetry row, then the loop's own columns
// (what slipd.loop.Telemetry and the flight recorder carry beyond it).
inline constexpr const char* kRtExtraColumns[] = {
    "state_code", "mode", "index", "v_cmd_mps", "w_cmd_radps", "imu_age_s", "imu_degraded",
    "hb_age_l_s", "hb_age_r_s", "enc_age_l_s", "enc_age_r_s", "overrun_streak", "overruns",
    "send_errors", "command_timed_out", "max_pose_error_m", "slide_cycles",
    "fixes_gated_in_row", "relocalisations", "tau_max_nm", "fault_code", "cycles", "busy_us",
    "sent"};
inline constexpr int kRtExtraWidth = sizeof kRtExtraColumns / sizeof kRtExtraColumns[0];
inline constexpr int kRtRowWidth = kCycleWidth + kRtExtraWidth;

// What the supervisor reads (seqlock: a copy never mixes two periods).
struct RtSnapshot {
  double t_s = 0.0;
  RtState state = RtState::kIdle;
  int fault_code = 0;
  std::uint64_t cycles = 0, overruns = 0, ring_rows = 0, events_dropped = 0;
  double tau_l_nm = 0.0, tau_r_nm = 0.0, v_ref_mps = 0.0, w_ref_radps = 0.0;
  double last_beat_s = 0.0;
  double tau_max_nm = 0.0;
  long index = 0;
  std::uint64_t plan_seq = 0;
  // With io (the thread, or a loop on a real bus): the periods' busy time,
  // wake-up (the drain) to the torques sent, summed [s] and its maximum [us].
  double busy_sum_s = 0.0, busy_max_us = 0.0;
  // Since when the robot moves [s] (ControlLoop.moving_s is now minus it):
  // torque cut while driven, a stop that idled it before it stood, or it
  // left the place it stood on; NaN once the at-rest test says it stands.
  double moving_since_s = std::numeric_limits<double>::quiet_NaN();
  double place_offset_m = 0.0, place_turn_rad = 0.0;  // from where it stood
  int imu_fd = -1;  // the descriptor the loop reads (-1: none, or dropped on a read error)
};

class RtLoop {
 public:
  // cycle and link are the caller's and must outlive the loop; io (the bus's
  // batch I/O) may be null (frames then come through link.feed() and the
  // torques are encoded for the caller: sent_frames()); imu_fd < 0: no IMU.
  // The ring holds ring_rows rows, allocated here.
  RtLoop(Cycle& cycle, DriveLink& link, FrameIo* io, int imu_fd, const RtLoopParams& p,
         int ring_rows);
  ~RtLoop();
  RtLoop(const RtLoop&) = delete;
  RtLoop& operator=(const RtLoop&) = delete;

  // The thread: start() returns once it runs; what was not granted of the
  // real-time settings is in denied() (bit 0 SCHED_FIFO, 1 affinity, 2 mlockall).
  bool start();
  void stop();
  bool running() const { return thread_running_.load(std::memory_order_acquire); }
  int denied() const { return denied_.load(std::memory_order_acquire); }
  // The thread's deadline timer (jitter, latency, overruns since start() or
  // the last reset); false before the first start().
  bool timer_stats(TimerStats& out) const;
  void reset_timer_stats();

  // One period at now_s with the nominal period as dt (lockstep; not while
  // the thread runs). on_time false: a missed deadline (towards
  // OVERRUN_STREAK); late_s > 0: the period came that much late (a stall).
  void step_once(double now_s, bool on_time = true, double late_s = 0.0);

  // -- mailboxes (any one Python thread each) --------------------------------
  bool command(const RtCommand& c) { return commands_.push(c); }
  // The supervisor is alive at now_s (its clock: the loop's).
  void beat(double now_s) { last_beat_.store(now_s, std::memory_order_release); }
  bool pop_event(RtEvent& e) { return events_.pop(e); }
  RtSnapshot snapshot() const;
  // The seq of the plan command in use (arrays of older plans may be freed).
  std::uint64_t plan_seq_in_use() const { return plan_seq_.load(std::memory_order_acquire); }
  // Rows written since `cursor` (a row count), oldest first, at most max into
  // out (kRtRowWidth doubles each); returns how many, and the cursor to pass
  // next. Rows overwritten before they were read are skipped.
  int rows_since(std::uint64_t cursor, double* out, int max, std::uint64_t& next) const;
  int ring_capacity() const { return ring_n_; }
  // Lockstep without io: the frames the last period encoded (2; 0 when it
  // sent nothing) and the wheel torques they carry [N m].
  const CanFrame* sent_frames() const { return out_frames_; }
  int sent_count() const { return out_count_; }
  double sent_torque(int wheel) const { return wheel == 0 ? tau_l_ : tau_r_; }
  // The deceleration the floor allows now [m/s^2] (slipd.loop floor_decel_mps2).
  double floor_decel_mps2() const;

  WitStream& imu() { return imu_; }
  // Lockstep (or the loop's own read failing): IMU bytes read at now_s; the
  // IMU disconnected (its data is not used until bytes come again, as the
  // IMU client reports nothing while disconnected).
  int feed_imu(const std::uint8_t* data, std::size_t n, double now_s);
  void imu_disconnected();

 private:
  // One wheel's feedback as slipd.loop.DriveReader keeps it.
  struct Reader {
    double rim_mps = 0.0, hb_age_s = 0.0, enc_age_s = 0.0;
    double hb_at = 0.0, enc_at = 0.0, err_at = 0.0;  // NaN: never
    std::uint32_t axis_state = 0, errors = 0, procedure = 0, active = 0, disarm = 0;
    void store(const WheelFeedback& f);
    bool reported_before(double t) const;
  };
  // A path brake on an ungoverned plan's grid.
  struct GridBrake {
    double s_m = 0.0, v_mps = 0.0, decel_mps2 = 0.0;
    int j = 0;
    bool on = false;
  };

  void run();
  void period(double now_s, double dt_s, bool on_time, double interval_s);
  bool check_inputs(double now_s, double imu_age, double yaw, double rate);
  bool fail(double now_s, int code, int wheel, double value);
  void raise_fault(double now_s, int code, int wheel, double value);
  void to_fault(double now_s, int code, int wheel, double value);
  void escalate(double now_s, int code, double value);
  void zero_and_idle(double now_s);
  void begin_brake(double now_s);
  void begin_fault_stop(double now_s);
  void end_brake(double now_s, RtStopOutcome outcome);
  void finish_stop(double now_s, RtStopOutcome outcome);
  void begin_coast(double now_s);
  bool reference(double now_s, double dt_s, bool braking);
  bool grid_brake_step(double dt_s);
  void arming(double now_s);
  void drive(double now_s, RtState state, double tl, double tr, CycleStatus st, bool final);
  bool at_rest(double now_s, double nu_l, double nu_r, double body_mps);
  bool body_moving(double now_s) const;
  void idle_sample(double now_s, double dt_s, double nu_l, double nu_r, double body_mps);
  void relocalised(double now_s);
  int category(int code) const;
  void send(double now_s, double tl, double tr);
  void event(const RtEvent& e) { events_.push(e); }
  void simple_event(double now_s, RtEventCode code, int fault, int category, int wheel,
                    double value);
  void publish(double now_s);
  void take_commands(double now_s);
  void write_ring(double now_s, double busy_us);
  bool driving() const {
    return state_ == RtState::kArming || state_ == RtState::kRunning ||
           state_ == RtState::kStopping || state_ == RtState::kFaultStop;
  }
  bool braking() const { return state_ == RtState::kStopping || state_ == RtState::kFaultStop; }

  Cycle& cycle_;
  DriveLink& link_;
  FrameIo* io_;
  int imu_fd_;
  RtLoopParams p_;
  double rate_hz_;
  double base_tau_max_nm_;
  double tau_scale_ = 1.0;  // the health derate last commanded
  WitStream imu_;
  bool imu_connected_ = true;

  RtState state_ = RtState::kIdle;
  int fault_code_ = 0;
  Reader rd_[2];
  double row_[kCycleWidth] = {};
  // the plan and the velocity command (mode: 0 none, 1 velocity, 2 trajectory)
  int mode_ = 0;
  const double* grid_ = nullptr;
  const double* grid_s_ = nullptr;
  int grid_rows_ = 0;
  Governor* gov_ = nullptr;
  Governor* cycle_gov_ = nullptr;
  double plan_decel_mps2_ = 0.0;
  const double* stop_grid_ = nullptr;
  int stop_rows_ = 0, stop_start_ = 0;
  bool has_vel_ = false;
  double v_cmd_ = 0.0, w_cmd_ = 0.0, cmd_timeout_s_ = 0.0, cmd_t_s_ = 0.0;
  bool timed_out_ = false;
  double t0_ = -1.0, t_arm_ = 0.0;
  long index_ = 0;
  double ref_[7] = {0, 0, 0, 0, 0, 0, 0};
  double vref_[2] = {0.0, 0.0};
  double tel_ref_v_ = 0.0, tel_ref_w_ = 0.0;  // the last driven period's reference v, w
  double max_pose_error_m_ = 0.0;
  // judgements
  long fixes_seen_ = 0;
  long relocs_seen_ = 0;
  double fix_at_ = 0.0;  // -inf: never
  int overrun_streak_ = 0;
  bool imu_degraded_ = false;
  double last_imu_age_ = 0.0;
  // braking
  bool brake_on_ = false;
  double brake_t0_ = 0.0, brake_x0_ = 0.0, brake_y0_ = 0.0;
  bool fstop_ready_ = false;
  double fstop_err0_m_ = 0.0;
  double brake_decel_mps2_ = 0.0;
  bool path_end_ = false;
  bool supervisor_lost_ = false;
  RtStopKind brake_kind_ = RtStopKind::kOperator;
  GridBrake pb_;
  // the at-rest test
  bool rest_on_ = false, final_on_ = false;
  double moving_since_s_ = std::numeric_limits<double>::quiet_NaN();
  double place_offset_m_ = 0.0, place_turn_rad_ = 0.0;
  double rest_since_ = 0.0, final_since_ = 0.0, rest_body_sum_ = 0.0;
  long rest_n_ = 0;
  // a category 0 stop being measured while the robot coasts
  bool coast_on_ = false;
  double coast_t0_ = 0.0, coast_x0_ = 0.0, coast_y0_ = 0.0;

  double tau_l_ = 0.0, tau_r_ = 0.0;
  bool law_zeroed_ = false;  // the torque law's columns read 0 until the next driven period
  double limited_shown_ = 0.0;
  std::uint64_t cycles_ = 0, overruns_ = 0, send_errors_ = 0, slide_cycles_ = 0;
  double busy_sum_s_ = 0.0, busy_max_us_ = 0.0;
  int send_streak_ = 0;
  CanFrame out_frames_[2];
  int out_count_ = 0;

  Mailbox<RtCommand, 64> commands_;
  Mailbox<RtEvent, 256> events_;
  std::atomic<double> last_beat_{0.0};
  std::atomic<std::uint64_t> plan_seq_{0};

  std::unique_ptr<double[]> ring_;
  int ring_n_;
  std::atomic<std::uint64_t> ring_written_{0};

  mutable std::atomic<std::uint32_t> snap_seq_{0};
  RtSnapshot snap_;

  std::unique_ptr<RateTimer> timer_;
  std::thread thread_;
  std::atomic<bool> stop_flag_{false}, thread_running_{false};
  std::atomic<int> denied_{0};
};

}  // namespace slipd
