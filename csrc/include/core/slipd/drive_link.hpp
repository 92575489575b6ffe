// The hardware boundary of a wheel pair: cyclic drive frames in, feedback in
// SI units out; wheel torques in, drive frames out. One place converts
// between the wheel (what the controller speaks: m, m/s, N m at the wheel)
// and the motor (what a drive speaks: rev, rev/s, N m at the motor).
//
// A link consumes the frames a drive sends every period (ODrive CAN Simple:
// heartbeat, encoder estimates, Get_Error and Get_Torques answers) and keeps
// the latest of each with its receive time; everything else (SDO answers,
// version, health answers, other nodes) goes into a bounded queue for the
// supervisor. Nothing here allocates or takes a lock: drain() and read() are
// called by one thread (the control period), the queue is single-producer,
// single-consumer.
#pragma once

#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>

#include "slipd/frame_io.hpp"

namespace slipd {

// Wheel <-> motor: gear_ratio motor revolutions per wheel revolution,
// direction +1/-1 (a mirrored motor), wheel radius [m]. Lossless gearbox.
struct WheelScale {
  int direction = 1;
  double gear_ratio = 1.0;
  double wheel_radius_m = 0.0625;

  // rim distance [m] per motor revolution (signed)
  double rim_m_per_motor_rev() const {
    return static_cast<double>(direction) * 2.0 * M_PI / gear_ratio * wheel_radius_m;
  }
  double motor_torque_nm(double wheel_torque_nm) const {
    return static_cast<double>(direction) * wheel_torque_nm / gear_ratio;
  }
  double wheel_torque_nm(double motor_torque_nm) const {
    return static_cast<double>(direction) * motor_torque_nm * gear_ratio;
  }
  bool valid() const {
    return (direction == 1 || direction == -1) && std::isfinite(gear_ratio) && gear_ratio > 0 &&
           std::isfinite(wheel_radius_m) && wheel_radius_m > 0;
  }
};

// One wheel's feedback at read(now): SI values at the wheel, the drive's
// state words, receive times (NaN: never) and ages (inf: never) [s].
struct WheelFeedback {
  double position_m = std::numeric_limits<double>::quiet_NaN();
  double rim_mps = std::numeric_limits<double>::quiet_NaN();
  double torque_estimate_nm = std::numeric_limits<double>::quiet_NaN();
  std::uint32_t axis_state = 0;
  std::uint32_t axis_error = 0;
  std::uint32_t procedure_result = 0;
  bool trajectory_done = false;
  std::uint32_t active_errors = 0;
  std::uint32_t disarm_reason = 0;
  double hb_at_s = std::numeric_limits<double>::quiet_NaN();
  double enc_at_s = std::numeric_limits<double>::quiet_NaN();
  double err_at_s = std::numeric_limits<double>::quiet_NaN();
  double torques_at_s = std::numeric_limits<double>::quiet_NaN();
  double hb_age_s = std::numeric_limits<double>::infinity();
  double enc_age_s = std::numeric_limits<double>::infinity();
  // the drive's own units, for the supervisor's snapshots
  double pos_rev = std::numeric_limits<double>::quiet_NaN();
  double vel_rev_s = std::numeric_limits<double>::quiet_NaN();
  double torque_target_motor_nm = std::numeric_limits<double>::quiet_NaN();
  double torque_estimate_motor_nm = std::numeric_limits<double>::quiet_NaN();
};

struct TimedFrame {
  CanFrame frame;
  double at_s = 0.0;
};

// Bounded single-producer single-consumer queue of frames. A full queue
// drops the new frame and counts it (the consumer is late; the control
// period never waits for it).
class FrameQueue {
 public:
  static constexpr int kCapacity = 256;
  bool push(const CanFrame& f, double at_s);
  bool pop(TimedFrame& out);
  int size() const;
  std::uint64_t dropped() const { return dropped_.load(std::memory_order_relaxed); }

 private:
  TimedFrame slots_[kCapacity];
  std::atomic<std::uint32_t> head_{0}, tail_{0};  // head: next to pop, tail: next to push
  std::atomic<std::uint64_t> dropped_{0};
};

// The interface every protocol's link implements (wheel 0 left, 1 right).
class DriveLink {
 public:
  virtual ~DriveLink() = default;
  // One received frame: true if it was this link's cyclic feedback (kept),
  // false if it is for the supervisor (queued by drain()).
  virtual bool consume(const CanFrame& f, double now_s) = 0;
  // The feedback as of now_s.
  virtual void read(double now_s, WheelFeedback out[2]) const = 0;
  // The frames that command these wheel torques [N m at the wheel]; returns
  // their count (<= cap), or -1 if a torque cannot be sent (not finite, or
  // beyond what the frame carries): nothing is encoded then.
  // The motor-side torques [N m] of the last frames encoded are kept
  // (last_motor_torque_nm).
  virtual int encode_torque(double left_wheel_nm, double right_wheel_nm, CanFrame* out,
                            int cap) = 0;
  virtual const WheelScale& scale(int wheel) const = 0;

  // Receive what the bus holds now (at most max_frames): cyclic frames
  // consumed, the rest queued. Returns frames received, or -errno.
  int drain(FrameIo& io, double now_s, int max_frames);
  // Hand one frame received elsewhere (a bus without a descriptor) to the
  // link: consumed or queued, as drain() does.
  void feed(const CanFrame& f, double now_s);
  // write(): encode and send through io. Returns frames sent (a short count:
  // the socket buffer is full), -1 for a torque that cannot be sent, or
  // -errno - 1 for a failed send.
  int write(FrameIo& io, double left_wheel_nm, double right_wheel_nm, double timestamp_s);

  FrameQueue& queue() { return queue_; }
  // Error frames, apart from the rest: the bus's health is judged in the
  // period that receives them, the rest of the queue waits for the supervisor.
  FrameQueue& error_queue() { return errors_; }
  std::uint64_t cyclic_frames() const { return cyclic_; }
  std::uint64_t malformed_frames() const { return malformed_; }
  int last_malformed_cmd() const { return last_malformed_cmd_; }
  double last_motor_torque_nm(int wheel) const { return last_motor_nm_[wheel]; }

 protected:
  double last_motor_nm_[2] = {0.0, 0.0};
  FrameQueue queue_;
  FrameQueue errors_;
  std::uint64_t cyclic_ = 0, malformed_ = 0;
  int last_malformed_cmd_ = -1;
};

// ODrive CAN Simple 0.6 (firmware 0.6.10's DBC): two axes by node id.
class OdriveLink final : public DriveLink {
 public:
  static constexpr std::uint32_t kHeartbeat = 0x01, kGetError = 0x03, kEncoder = 0x09,
                                 kSetInputTorque = 0x0E, kTorques = 0x1C;
  OdriveLink(int left_node, int right_node, const WheelScale& left, const WheelScale& right);
  bool consume(const CanFrame& f, double now_s) override;
  void read(double now_s, WheelFeedback out[2]) const override;
  int encode_torque(double left_wheel_nm, double right_wheel_nm, CanFrame* out,
                    int cap) override;
  const WheelScale& scale(int wheel) const override { return scale_[wheel]; }
  int node(int wheel) const { return node_[wheel]; }
  // Forget everything received (a bus reopened).
  void reset();

 private:
  struct Latest {
    float pos_rev = 0, vel_rev_s = 0, tq_target = 0, tq_estimate = 0;
    std::uint32_t axis_error = 0, active_errors = 0, disarm_reason = 0;
    std::uint8_t axis_state = 0, procedure_result = 0;
    bool trajectory_done = false;
    double hb_at = std::numeric_limits<double>::quiet_NaN();
    double enc_at = std::numeric_limits<double>::quiet_NaN();
    double err_at = std::numeric_limits<double>::quiet_NaN();
    double tq_at = std::numeric_limits<double>::quiet_NaN();
  };
  int node_[2];
  WheelScale scale_[2];
  Latest latest_[2];
};

}  // namespace slipd
