#include "slipd/drive_link.hpp"

#include <cerrno>
#include <cstring>

namespace slipd {

namespace {

float f32_at(const std::uint8_t* p) {
  float v;
  std::memcpy(&v, p, sizeof v);  // little-endian host (x86-64, aarch64)
  return v;
}

std::uint32_t u32_at(const std::uint8_t* p) {
  return static_cast<std::uint32_t>(p[0]) | static_cast<std::uint32_t>(p[1]) << 8 |
         static_cast<std::uint32_t>(p[2]) << 16 | static_cast<std::uint32_t>(p[3]) << 24;
}

constexpr double kF32Max = 3.4028234663852886e38;

}  // namespace

// -- FrameQueue ---------------------------------------------------------------

bool FrameQueue::push(const CanFrame& f, double at_s) {
  const std::uint32_t tail = tail_.load(std::memory_order_relaxed);
  const std::uint32_t head = head_.load(std::memory_order_acquire);
  if (tail - head >= static_cast<std::uint32_t>(kCapacity)) {
    dropped_.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  TimedFrame& slot = slots_[tail % kCapacity];
  slot.frame = f;
  slot.at_s = at_s;
  tail_.store(tail + 1, std::memory_order_release);
  return true;
}

bool FrameQueue::pop(TimedFrame& out) {
  const std::uint32_t head = head_.load(std::memory_order_relaxed);
  const std::uint32_t tail = tail_.load(std::memory_order_acquire);
  if (head == tail) return false;
  out = slots_[head % kCapacity];
  head_.store(head + 1, std::memory_order_release);
  return true;
}

int FrameQueue::size() const {
  return static_cast<int>(tail_.load(std::memory_order_acquire) -
                          head_.load(std::memory_order_acquire));
}

// -- DriveLink ----------------------------------------------------------------

void DriveLink::feed(const CanFrame& f, double now_s) {
  if (consume(f, now_s)) return;
  (f.error ? errors_ : queue_).push(f, now_s);
}

int DriveLink::drain(FrameIo& io, double now_s, int max_frames) {
  const int n = io.drain(max_frames);
  if (n < 0) return n;
  const CanFrame* frames = io.frames();
  for (int k = 0; k < n; ++k) feed(frames[k], now_s);
  return n;
}

int DriveLink::write(FrameIo& io, double left_wheel_nm, double right_wheel_nm,
                     double timestamp_s) {
  CanFrame out[4];
  const int n = encode_torque(left_wheel_nm, right_wheel_nm, out, 4);
  if (n < 0) return -1;
  const int sent = io.send(out, n, timestamp_s);
  return sent < 0 ? sent - 1 : sent;
}

// -- OdriveLink -----------------------------------------------------------------

OdriveLink::OdriveLink(int left_node, int right_node, const WheelScale& left,
                       const WheelScale& right)
    : node_{left_node, right_node}, scale_{left, right} {}

void OdriveLink::reset() {
  latest_[0] = Latest{};
  latest_[1] = Latest{};
}

bool OdriveLink::consume(const CanFrame& f, double now_s) {
  if (f.extended || f.error || f.remote) return false;
  const int node = static_cast<int>(f.id >> 5);
  const std::uint32_t cmd = f.id & 0x1F;
  // One physical axis may drive both wheels only if both nodes differ; the
  // same node twice stores the frame for both.
  bool mine = false;
  for (int w = 0; w < 2; ++w) {
    if (node != node_[w]) continue;
    Latest& l = latest_[w];
    const std::uint8_t* d = f.data;
    switch (cmd) {
      case kEncoder: {
        if (f.dlc != 8) break;
        const float pos = f32_at(d), vel = f32_at(d + 4);
        if (!std::isfinite(pos) || !std::isfinite(vel)) break;
        l.pos_rev = pos;
        l.vel_rev_s = vel;
        l.enc_at = now_s;
        mine = true;
        continue;
      }
      case kHeartbeat: {
        if (f.dlc != 8) break;
        l.axis_error = u32_at(d);
        l.axis_state = d[4];
        l.procedure_result = d[5];
        l.trajectory_done = (d[6] & 1) != 0;  // one bit of the byte, as the DBC has it
        l.hb_at = now_s;
        mine = true;
        continue;
      }
      case kGetError: {
        if (f.dlc != 8) break;
        l.active_errors = u32_at(d);
        l.disarm_reason = u32_at(d + 4);
        l.err_at = now_s;
        mine = true;
        continue;
      }
      case kTorques: {
        if (f.dlc != 8) break;
        const float a = f32_at(d), b = f32_at(d + 4);
        if (!std::isfinite(a) || !std::isfinite(b)) break;
        l.tq_target = a;
        l.tq_estimate = b;
        l.tq_at = now_s;
        mine = true;
        continue;
      }
      default:
        return mine;  // not cyclic: the supervisor's
    }
    // a cyclic command of this node that is malformed: counted, dropped
    ++malformed_;
    last_malformed_cmd_ = static_cast<int>(cmd);
    return true;
  }
  if (mine) ++cyclic_;
  return mine;
}

void OdriveLink::read(double now_s, WheelFeedback out[2]) const {
  for (int w = 0; w < 2; ++w) {
    const Latest& l = latest_[w];
    const WheelScale& s = scale_[w];
    WheelFeedback& o = out[w];
    o = WheelFeedback{};
    const double k = s.rim_m_per_motor_rev();
    o.hb_at_s = l.hb_at;
    o.enc_at_s = l.enc_at;
    o.err_at_s = l.err_at;
    o.torques_at_s = l.tq_at;
    if (!std::isnan(l.enc_at)) {
      o.pos_rev = l.pos_rev;
      o.vel_rev_s = l.vel_rev_s;
      o.position_m = static_cast<double>(l.pos_rev) * k;
      o.rim_mps = static_cast<double>(l.vel_rev_s) * k;
      o.enc_age_s = now_s - l.enc_at;
    }
    if (!std::isnan(l.hb_at)) {
      o.axis_state = l.axis_state;
      o.axis_error = l.axis_error;
      o.procedure_result = l.procedure_result;
      o.trajectory_done = l.trajectory_done;
      o.hb_age_s = now_s - l.hb_at;
    }
    if (!std::isnan(l.err_at)) {
      o.active_errors = l.active_errors;
      o.disarm_reason = l.disarm_reason;
    }
    if (!std::isnan(l.tq_at)) {
      o.torque_target_motor_nm = l.tq_target;
      o.torque_estimate_motor_nm = l.tq_estimate;
      o.torque_estimate_nm = s.wheel_torque_nm(l.tq_estimate);
    }
  }
}

int OdriveLink::encode_torque(double left_wheel_nm, double right_wheel_nm, CanFrame* out,
                              int cap) {
  if (cap < 2) return -1;
  const double wheel[2] = {left_wheel_nm, right_wheel_nm};
  float motor[2];
  for (int w = 0; w < 2; ++w) {
    const double m = scale_[w].motor_torque_nm(wheel[w]);
    if (!(m >= -kF32Max && m <= kF32Max)) return -1;  // NaN too
    motor[w] = static_cast<float>(m);
  }
  for (int w = 0; w < 2; ++w) {
    CanFrame& f = out[w];
    f = CanFrame{};
    f.id = static_cast<std::uint32_t>(node_[w]) << 5 | kSetInputTorque;
    f.dlc = 8;  // Input_Torque float32, then zero padding (the DBC's length)
    std::memcpy(f.data, &motor[w], sizeof(float));
    last_motor_nm_[w] = static_cast<double>(motor[w]);
  }
  return 2;
}

}  // namespace slipd
