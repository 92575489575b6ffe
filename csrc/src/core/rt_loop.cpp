#include "slipd/rt_loop.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <time.h>

namespace slipd {

namespace {

double mono_now_s() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}

double ramp(double from, double to, double step) {
  const double d = to - from;
  return from + (d > step ? step : (d < -step ? -step : d));
}

bool positive(double v) { return std::isfinite(v) && v > 0.0; }

}  // namespace

Check validate_rt_loop_params(const RtLoopParams& p) {
  auto bad = [](const char* name, double v, const char* why) {
    Check c;
    c.ok = false;
    c.name = name;
    c.value = v;
    c.reason = why;
    return c;
  };
  if (!positive(p.period_s) || p.period_s > 0.1) return bad("period_s", p.period_s, "must be in (0, 0.1] s");
  if (!(p.spin_s >= 0.0 && p.spin_s < p.period_s)) return bad("spin_s", p.spin_s, "must be in [0, period_s)");
  if (p.realtime_priority < 0 || p.realtime_priority > 99)
    return bad("realtime_priority", p.realtime_priority, "must be 0-99");
  if (!(p.supervisor_timeout_s >= 0.0) || !std::isfinite(p.supervisor_timeout_s))
    return bad("supervisor_timeout_s", p.supervisor_timeout_s, "must be finite and >= 0 s");
  const struct { const char* n; double v; } pos[] = {
      {"heartbeat_timeout_s", p.heartbeat_timeout_s}, {"encoder_timeout_s", p.encoder_timeout_s},
      {"imu_stale_timeout_s", p.imu_stale_timeout_s}, {"accel_mps2", p.accel_mps2},
      {"brake_decel_mps2", p.brake_decel_mps2}, {"yaw_accel_radps2", p.yaw_accel_radps2},
      {"stop_max_s", p.stop_max_s}, {"at_rest_mps", p.at_rest_mps}};
  for (const auto& q : pos)
    if (!positive(q.v)) return bad(q.n, q.v, "must be finite and > 0");
  return Check{};
}

RtLoop::RtLoop(Cycle& cycle, DriveLink& link, FrameIo* io, int imu_fd, const RtLoopParams& p,
               int ring_rows)
    : cycle_(cycle), link_(link), io_(io), imu_fd_(imu_fd), p_(p),
      ring_(new double[static_cast<std::size_t>(ring_rows) * kRtRowWidth]()), ring_n_(ring_rows) {}

RtLoop::~RtLoop() { stop(); }

// -- mailboxes out ----------------------------------------------------------------

void RtLoop::event(double now_s, RtEventCode code, int wheel, double value) {
  RtEvent e;
  e.t_s = now_s;
  e.code = code;
  e.wheel = static_cast<std::int8_t>(wheel);
  e.value = value;
  events_.push(e);
}

void RtLoop::publish(double now_s) {
  snap_seq_.fetch_add(1, std::memory_order_acq_rel);  // odd: being written
  std::atomic_thread_fence(std::memory_order_release);
  snap_.t_s = now_s;
  snap_.state = state_;
  snap_.cycles = cycles_;
  snap_.overruns = overruns_;
  snap_.ring_rows = ring_written_.load(std::memory_order_relaxed);
  snap_.events_dropped = events_.dropped();
  snap_.tau_l_nm = tau_l_;
  snap_.tau_r_nm = tau_r_;
  snap_.v_ref_mps = v_ref_;
  snap_.w_ref_radps = w_ref_;
  snap_.last_beat_s = last_beat_.load(std::memory_order_acquire);
  std::atomic_thread_fence(std::memory_order_release);
  snap_seq_.fetch_add(1, std::memory_order_acq_rel);  // even: whole
}

RtSnapshot RtLoop::snapshot() const {
  RtSnapshot s;
  for (;;) {
    const std::uint32_t a = snap_seq_.load(std::memory_order_acquire);
    if (a & 1u) continue;
    std::atomic_thread_fence(std::memory_order_acquire);
    std::memcpy(static_cast<void*>(&s), &snap_, sizeof s);
    std::atomic_thread_fence(std::memory_order_acquire);
    if (snap_seq_.load(std::memory_order_acquire) == a) return s;
  }
}

int RtLoop::rows_since(std::uint64_t cursor, double* out, int max, std::uint64_t& next) const {
  const std::uint64_t end = ring_written_.load(std::memory_order_acquire);
  const std::uint64_t n = static_cast<std::uint64_t>(ring_n_);
  std::uint64_t first = cursor;
  if (end > n && first < end - n + 1) first = end - n + 1;  // overwritten (one row margin)
  if (first > end) first = end;
  int k = 0;
  for (std::uint64_t i = first; i < end && k < max; ++i, ++k)
    std::memcpy(out + static_cast<std::size_t>(k) * kRtRowWidth,
                ring_.get() + static_cast<std::size_t>(i % n) * kRtRowWidth,
                sizeof(double) * kRtRowWidth);
  next = first + static_cast<std::uint64_t>(k);
  return k;
}

// -- the period ---------------------------------------------------------------------

void RtLoop::send(double now_s, double tl, double tr) {
  if (io_ != nullptr) {
    const int sent = link_.write(*io_, tl, tr, now_s);
    out_count_ = 0;
    if (sent < 2 && state_ != RtState::kFault) {
      tau_l_ = tau_r_ = 0.0;
      fault0(now_s, RtEventCode::kSendFailed, -1, sent);
      return;
    }
  } else {
    out_count_ = link_.encode_torque(tl, tr, out_frames_, 2);
    if (out_count_ < 0) {
      out_count_ = link_.encode_torque(0.0, 0.0, out_frames_, 2);
      tl = tr = 0.0;
    }
  }
  tau_l_ = tl;
  tau_r_ = tr;
}

void RtLoop::fault0(double now_s, RtEventCode code, int wheel, double value) {
  // Category 0 in this cycle: zero torque out now, limiter reset, FAULT.
  state_ = RtState::kFault;
  cycle_.zero_torque();
  v_ref_ = w_ref_ = v_cmd_ = w_cmd_ = 0.0;
  event(now_s, code, wheel, value);
  send(now_s, 0.0, 0.0);
}

void RtLoop::begin_stop(double now_s, RtEventCode code, double value) {
  if (state_ != RtState::kRunning) return;
  state_ = RtState::kStopping;
  stop_t0_ = now_s;
  v_cmd_ = w_cmd_ = 0.0;
  event(now_s, code, -1, value);
}

void RtLoop::idle_now() {
  state_ = RtState::kIdle;
  cycle_.zero_torque();
  v_ref_ = w_ref_ = v_cmd_ = w_cmd_ = 0.0;
}

void RtLoop::take_commands(double now_s) {
  RtCommand c;
  while (commands_.pop(c)) {
    switch (c.kind) {
      case RtCommandKind::kVelocity:
        if (state_ == RtState::kRunning && std::isfinite(c.v_mps) && std::isfinite(c.w_radps)) {
          v_cmd_ = c.v_mps;
          w_cmd_ = c.w_radps;
        }
        break;
      case RtCommandKind::kRun:
        if (state_ == RtState::kIdle) {
          state_ = RtState::kRunning;
          cycle_.arm();
          const Estimator& e = cycle_.estimator();
          ref_[0] = e.x_m();
          ref_[1] = e.y_m();
          ref_[2] = e.theta_rad();
          v_ref_ = w_ref_ = v_cmd_ = w_cmd_ = 0.0;
          event(now_s, RtEventCode::kStarted, -1, 0.0);
        }
        break;
      case RtCommandKind::kStop:
        begin_stop(now_s, RtEventCode::kOperatorStop, 0.0);
        break;
      case RtCommandKind::kEstop:
        if (state_ == RtState::kRunning || state_ == RtState::kStopping)
          fault0(now_s, RtEventCode::kEstop, -1, 0.0);
        break;
      case RtCommandKind::kReset:
        if (state_ == RtState::kFault) {
          state_ = RtState::kIdle;
          event(now_s, RtEventCode::kReset, -1, 0.0);
        }
        break;
    }
  }
}

bool RtLoop::check_inputs(double now_s, const WheelFeedback fb[2]) {
  for (int w = 0; w < 2; ++w) {
    const WheelFeedback& f = fb[w];
    if (!(f.hb_age_s <= p_.heartbeat_timeout_s)) {
      fault0(now_s, RtEventCode::kHeartbeatStale, w, f.hb_age_s);
      return false;
    }
    if (!(f.enc_age_s <= p_.encoder_timeout_s)) {
      fault0(now_s, RtEventCode::kEncoderStale, w, f.enc_age_s);
      return false;
    }
    if (!std::isfinite(f.rim_mps)) {
      fault0(now_s, RtEventCode::kNonFinite, w, f.rim_mps);
      return false;
    }
    if (f.axis_error != 0) {
      fault0(now_s, RtEventCode::kDriveError, w, f.axis_error);
      return false;
    }
    if (f.axis_state != p_.closed_loop_state) {
      fault0(now_s, RtEventCode::kLeftClosedLoop, w, f.axis_state);
      return false;
    }
  }
  return true;
}

void RtLoop::period(double now_s, double dt_s) {
  ++cycles_;
  if (io_ != nullptr) link_.drain(*io_, now_s, FrameIo::kMaxBatch);
  if (imu_fd_ >= 0) {
    std::uint8_t buf[512];
    const ssize_t n = ::read(imu_fd_, buf, sizeof buf);
    if (n > 0) imu_.feed(buf, static_cast<std::size_t>(n), now_s);
  }
  take_commands(now_s);
  WheelFeedback fb[2];
  link_.read(now_s, fb);
  hb_age_[0] = fb[0].hb_age_s;
  hb_age_[1] = fb[1].hb_age_s;
  double yaw, rate, imu_age;
  imu_.latest_yaw(now_s, yaw, rate, imu_age);
  last_imu_age_ = imu_age;
  const bool imu_fresh = imu_age <= p_.imu_stale_timeout_s && std::isfinite(yaw) &&
                         std::isfinite(rate);
  const bool powered = state_ == RtState::kRunning || state_ == RtState::kStopping;
  if (powered && p_.supervisor_timeout_s > 0.0) {
    const double since = now_s - last_beat_.load(std::memory_order_acquire);
    if (since > p_.supervisor_timeout_s)
      begin_stop(now_s, RtEventCode::kSupervisorLost, since);
  }
  bool inputs_ok = true;
  if (powered) inputs_ok = check_inputs(now_s, fb);
  const bool control = inputs_ok && (state_ == RtState::kRunning || state_ == RtState::kStopping);
  // the velocity reference: ramps to the command; a stop ramps it to rest
  if (control) {
    const double a = (std::fabs(v_cmd_) > std::fabs(v_ref_) && v_cmd_ * v_ref_ >= 0.0)
                         ? p_.accel_mps2
                         : p_.brake_decel_mps2;
    const double v0 = v_ref_, w0 = w_ref_;
    v_ref_ = ramp(v_ref_, v_cmd_, a * dt_s);
    w_ref_ = ramp(w_ref_, w_cmd_, p_.yaw_accel_radps2 * dt_s);
    const double thm = ref_[2] + 0.5 * w_ref_ * dt_s;
    ref_[0] += v_ref_ * std::cos(thm) * dt_s;
    ref_[1] += v_ref_ * std::sin(thm) * dt_s;
    ref_[2] += w_ref_ * dt_s;
    ref_[3] = v_ref_;
    ref_[4] = w_ref_;
    ref_[5] = (v_ref_ - v0) / dt_s;
    ref_[6] = (w_ref_ - w0) / dt_s;
  }
  CycleInput in;
  in.t_s = now_s;
  in.dt_s = dt_s;
  in.nu_l_mps = std::isfinite(fb[0].rim_mps) ? fb[0].rim_mps : 0.0;
  in.nu_r_mps = std::isfinite(fb[1].rim_mps) ? fb[1].rim_mps : 0.0;
  in.imu_yaw_rad = imu_fresh ? yaw : 0.0;
  in.imu_rate_radps = imu_fresh ? rate : 0.0;
  in.imu_fresh = imu_fresh;
  in.ref = ref_;
  in.ref_final = v_ref_ == 0.0 && w_ref_ == 0.0 && v_cmd_ == 0.0 && w_cmd_ == 0.0;
  in.powered = control;
  in.control = control;
  CycleOutput out;
  double* row = ring_.get() +
                static_cast<std::size_t>(ring_written_.load(std::memory_order_relaxed) %
                                         static_cast<std::uint64_t>(ring_n_)) *
                    kRtRowWidth;
  const CycleStatus st = cycle_.step(in, out, row);
  if (control) {
    if (st != CycleStatus::kOk && st < CycleStatus::kTrackingError) {
      fault0(now_s, RtEventCode::kCycleRefused, -1, static_cast<double>(st));
    } else {
      if (st != CycleStatus::kOk) begin_stop(now_s, RtEventCode::kTrackingError, static_cast<double>(st));
      send(now_s, out.tau_l_nm, out.tau_r_nm);
      if (state_ == RtState::kStopping) {
        const bool rest = std::fabs(fb[0].rim_mps) < p_.at_rest_mps &&
                          std::fabs(fb[1].rim_mps) < p_.at_rest_mps && v_ref_ == 0.0 &&
                          w_ref_ == 0.0;
        if (rest || now_s - stop_t0_ > p_.stop_max_s) {
          idle_now();
          send(now_s, 0.0, 0.0);
          event(now_s, RtEventCode::kStopped, -1, rest ? 1.0 : 0.0);
        }
      }
    }
  } else if (state_ == RtState::kIdle) {
    out_count_ = 0;  // idle: nothing commanded (the supervisor arms and disarms the drives)
    tau_l_ = tau_r_ = 0.0;
  }
  double* extra = row + kCycleWidth;
  extra[0] = static_cast<double>(state_);
  extra[1] = v_cmd_;
  extra[2] = w_cmd_;
  extra[3] = last_imu_age_;
  extra[4] = hb_age_[0];
  extra[5] = hb_age_[1];
  row[22] = tau_l_;  // "tau": what went out this period
  row[23] = tau_r_;
  ring_written_.fetch_add(1, std::memory_order_release);
  publish(now_s);
}

void RtLoop::step_once(double now_s) { period(now_s, p_.period_s); }

// -- the thread -----------------------------------------------------------------------

bool RtLoop::start() {
  if (thread_running_.load()) return true;
  stop_flag_.store(false);
  timer_.reset(new RateTimer(static_cast<std::int64_t>(p_.period_s * 1e9 + 0.5),
                             static_cast<std::int64_t>(p_.spin_s * 1e9 + 0.5)));
  thread_ = std::thread([this] { run(); });
  while (!thread_running_.load(std::memory_order_acquire)) sched_yield();
  return true;
}

void RtLoop::stop() {
  stop_flag_.store(true);
  if (thread_.joinable()) thread_.join();
  thread_running_.store(false);
}

void RtLoop::run() {
  int denied = 0;
  if (p_.realtime_priority > 0) {
    sched_param sp{};
    sp.sched_priority = p_.realtime_priority;
    if (pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) != 0) denied |= 1;
  }
  if (p_.cpu_mask != 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    for (int c = 0; c < 64; ++c)
      if (p_.cpu_mask >> c & 1u) CPU_SET(c, &set);
    if (pthread_setaffinity_np(pthread_self(), sizeof set, &set) != 0) denied |= 2;
  }
  if (p_.lock_memory && mlockall(MCL_CURRENT | MCL_FUTURE) != 0) denied |= 4;
  denied_.store(denied, std::memory_order_release);
  timer_->start();
  double last = mono_now_s();
  thread_running_.store(true, std::memory_order_release);
  while (!stop_flag_.load(std::memory_order_acquire)) {
    if (!timer_->wait()) ++overruns_;
    const double now = mono_now_s();
    double dt = now - last;
    last = now;
    // integrate over the real interval, bounded as the Python loop bounds it
    if (dt < 0.5 * p_.period_s) dt = 0.5 * p_.period_s;
    if (dt > 10.0 * p_.period_s) dt = 10.0 * p_.period_s;
    period(now, dt);
  }
  // leaving: nothing stays commanded
  if (state_ == RtState::kRunning || state_ == RtState::kStopping) {
    idle_now();
    send(mono_now_s(), 0.0, 0.0);
  }
}

}  // namespace slipd
