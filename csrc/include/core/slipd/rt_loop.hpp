// The control period in a C++ thread of its own: absolute-deadline timer ->
// drive link read (the bus drained into it) and the IMU's stream -> input
// checks (ages, numbers, heartbeat states) -> Cycle::step -> link write -> a
// row into a fixed-size ring. Never takes the GIL, never allocates after
// construction, never waits on the supervisor: Python talks to it through
// fixed-size lock-free mailboxes (commands in; state, events and the
// non-cyclic frames, in the link's queue, out).
//
// Stops: a failed input check while the drives are powered is category 0
// in the cycle that sees it (zero torque written in that cycle, FAULT). A
// supervisor that stops beating (beat() older than supervisor_timeout_s) or
// an operator stop is category 1: the velocity reference ramps to rest at
// brake_decel_mps2 through the controller, then zero torque and IDLE; a
// stop not at rest within stop_max_s is idled anyway.
//
// step_once(now) runs one period without the thread, for lockstep: the
// same period body, so two lockstep runs fed the same frames are
// bit-identical.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <thread>

#include "slipd/cycle.hpp"
#include "slipd/drive_link.hpp"
#include "slipd/frame_io.hpp"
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
  double heartbeat_timeout_s = 0.1;
  double encoder_timeout_s = 0.02;
  double imu_stale_timeout_s = 0.05;
  std::uint32_t closed_loop_state = 8;  // ODrive AXIS_STATE_CLOSED_LOOP_CONTROL
  double accel_mps2 = 1.0;          // velocity reference ramp up [m/s^2]
  double brake_decel_mps2 = 1.0;    // category 1 stop's ramp down [m/s^2]
  double yaw_accel_radps2 = 4.0;    // turn-rate ramp [rad/s^2]
  double stop_max_s = 5.0;          // a category 1 stop idles after this, at rest or not
  double at_rest_mps = 0.02;        // both wheels below it: at rest
};

Check validate_rt_loop_params(const RtLoopParams& p);

enum class RtState : std::uint8_t { kIdle = 0, kRunning = 1, kStopping = 2, kFault = 3 };

// Why the loop changed state (the events mailbox).
enum class RtEventCode : std::uint8_t {
  kStarted = 0,            // RUN command taken
  kStopped = 1,            // a category 1 stop ended (at rest, or stop_max_s)
  kHeartbeatStale = 2,     // category 0; wheel in `wheel`, value: age [s]
  kEncoderStale = 3,       // category 0; value: age [s]
  kNonFinite = 4,          // category 0; a wheel speed NaN/inf
  kDriveError = 5,         // category 0; value: the axis error word
  kLeftClosedLoop = 6,     // category 0; value: the axis state
  kSupervisorLost = 7,     // category 1; value: seconds since the last beat
  kOperatorStop = 8,       // category 1
  kEstop = 9,              // category 0
  kCycleRefused = 10,      // category 0; value: CycleStatus
  kSendFailed = 11,        // category 0; value: the send's return
  kReset = 12,             // FAULT -> IDLE
  kTrackingError = 13,     // category 1; value: CycleStatus
};

struct RtEvent {
  double t_s = 0.0;
  RtEventCode code = RtEventCode::kStarted;
  std::int8_t wheel = -1;
  double value = 0.0;
};

enum class RtCommandKind : std::uint8_t { kVelocity = 0, kRun = 1, kStop = 2, kEstop = 3,
                                          kReset = 4 };
struct RtCommand {
  RtCommandKind kind = RtCommandKind::kVelocity;
  double v_mps = 0.0, w_radps = 0.0;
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

// The ring's row: the Cycle's telemetry row, then the loop's own columns.
inline constexpr int kRtExtraColumns = 6;  // state, v_cmd, w_cmd, imu_age, hb_age_l, hb_age_r
inline constexpr int kRtRowWidth = kCycleWidth + kRtExtraColumns;

// What the supervisor reads (seqlock: a copy never mixes two periods).
struct RtSnapshot {
  double t_s = 0.0;
  RtState state = RtState::kIdle;
  std::uint64_t cycles = 0, overruns = 0, ring_rows = 0, events_dropped = 0;
  double tau_l_nm = 0.0, tau_r_nm = 0.0, v_ref_mps = 0.0, w_ref_radps = 0.0;
  double last_beat_s = 0.0;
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

  // One period at now_s, dt the nominal period (lockstep; not while the thread runs).
  void step_once(double now_s);

  // -- mailboxes (any one Python thread each) --------------------------------
  bool command(const RtCommand& c) { return commands_.push(c); }
  // The supervisor is alive at now_s (its clock: the loop's).
  void beat(double now_s) { last_beat_.store(now_s, std::memory_order_release); }
  bool pop_event(RtEvent& e) { return events_.pop(e); }
  RtSnapshot snapshot() const;
  // Rows written since `cursor` (a row count), oldest first, at most max into
  // out (kRtRowWidth doubles each); returns how many, and the cursor to pass
  // next. Rows overwritten before they were read are skipped.
  int rows_since(std::uint64_t cursor, double* out, int max, std::uint64_t& next) const;
  int ring_capacity() const { return ring_n_; }
  // Lockstep without io: the frames the last period encoded (2) and whether
  // they are to be sent.
  const CanFrame* sent_frames() const { return out_frames_; }
  int sent_count() const { return out_count_; }

  WitStream& imu() { return imu_; }

 private:
  void run();
  void period(double now_s, double dt_s);
  bool check_inputs(double now_s, const WheelFeedback fb[2]);
  void fault0(double now_s, RtEventCode code, int wheel, double value);
  void begin_stop(double now_s, RtEventCode code, double value);
  void idle_now();
  void send(double now_s, double tl, double tr);
  void event(double now_s, RtEventCode code, int wheel, double value);
  void publish(double now_s);
  void take_commands(double now_s);

  Cycle& cycle_;
  DriveLink& link_;
  FrameIo* io_;
  int imu_fd_;
  RtLoopParams p_;
  WitStream imu_;

  RtState state_ = RtState::kIdle;
  double v_cmd_ = 0.0, w_cmd_ = 0.0, v_ref_ = 0.0, w_ref_ = 0.0;
  double ref_[7] = {0, 0, 0, 0, 0, 0, 0};
  double stop_t0_ = 0.0;
  double tau_l_ = 0.0, tau_r_ = 0.0;
  double last_imu_age_ = 0.0, hb_age_[2] = {0.0, 0.0};
  std::uint64_t cycles_ = 0, overruns_ = 0;
  CanFrame out_frames_[2];
  int out_count_ = 0;

  Mailbox<RtCommand, 64> commands_;
  Mailbox<RtEvent, 256> events_;
  std::atomic<double> last_beat_{0.0};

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
