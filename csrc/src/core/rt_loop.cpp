#include "slipd/rt_loop.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <limits>
#include <time.h>

namespace slipd {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kGravityMps2 = 9.80665;
// This many position fixes gated in a row: localisation is lost (slipd.loop
// LOST_GATED_IN_ROW), and no stop ends "at rest" while it is.
constexpr long kLostGatedInRow = 2;

double mono_now_s() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}

// Python's max(a, b) and min(a, b), NaN included: the first argument unless
// the second compares greater (smaller). The ported arithmetic must round
// and order as slipd/loop.py does.
double pymax(double a, double b) { return b > a ? b : a; }
double pymin(double a, double b) { return b < a ? b : a; }
bool positive(double v) { return std::isfinite(v) && v > 0.0; }
bool isnan_(double v) { return v != v; }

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
  const struct { const char* n; double v; } nonneg[] = {
      {"supervisor_timeout_s", p.supervisor_timeout_s}, {"arm_settle_s", p.arm_settle_s},
      {"fix_timeout_s", p.fix_timeout_s}, {"stall_fault_s", p.stall_fault_s},
      {"stop_settle_s", p.stop_settle_s}, {"stop_body_speed_max_mps", p.stop_body_speed_max_mps},
      {"max_settle_s", p.max_settle_s}, {"divergence_m", p.divergence_m}};
  for (const auto& q : nonneg)
    if (!(std::isfinite(q.v) && q.v >= 0.0)) return bad(q.n, q.v, "must be finite and >= 0");
  const struct { const char* n; double v; } pos[] = {
      {"heartbeat_timeout_s", p.heartbeat_timeout_s}, {"encoder_timeout_s", p.encoder_timeout_s},
      {"arm_timeout_s", p.arm_timeout_s}, {"imu_stale_timeout_s", p.imu_stale_timeout_s},
      {"fix_max_age_s", p.fix_max_age_s}, {"a_max_mps2", p.a_max_mps2},
      {"d_max_mps2", p.d_max_mps2}, {"dw_max_radps2", p.dw_max_radps2},
      {"at_rest_mps", p.at_rest_mps}, {"brake_margin", p.brake_margin},
      {"driven_load_share", p.driven_load_share}, {"decel_min_mps2", p.decel_min_mps2},
      {"decel_max_mps2", p.decel_max_mps2}, {"max_duration_s", p.max_duration_s},
      {"leave_place_m", p.leave_place_m}, {"leave_place_rad", p.leave_place_rad},
      {"track_m", p.track_m}};
  for (const auto& q : pos)
    if (!positive(q.v)) return bad(q.n, q.v, "must be finite and > 0");
  if (p.decel_max_mps2 < p.decel_min_mps2)
    return bad("decel_max_mps2", p.decel_max_mps2, "must be >= decel_min_mps2");
  if (p.overrun_streak_limit < 1)
    return bad("overrun_streak_limit", p.overrun_streak_limit, "must be >= 1");
  if (p.send_error_streak_limit < 1)
    return bad("send_error_streak_limit", p.send_error_streak_limit, "must be >= 1");
  const struct { const char* n; int v; } cats[] = {
      {"category_imu", p.category_imu}, {"category_fixes", p.category_fixes},
      {"category_tracking", p.category_tracking}, {"category_weights", p.category_weights},
      {"category_overrun", p.category_overrun}};
  for (const auto& q : cats)
    if (q.v != 0 && q.v != 1) return bad(q.n, q.v, "must be 0 or 1");
  return Check{};
}

RtLoop::RtLoop(Cycle& cycle, DriveLink& link, FrameIo* io, int imu_fd, const RtLoopParams& p,
               int ring_rows)
    : cycle_(cycle), link_(link), io_(io), imu_fd_(imu_fd), p_(p), rate_hz_(1.0 / p.period_s),
      base_tau_max_nm_(cycle.tau_max_nm()),
      ring_(new double[static_cast<std::size_t>(ring_rows) * kRtRowWidth]()), ring_n_(ring_rows) {
  for (Reader& r : rd_) {
    r.hb_at = r.enc_at = r.err_at = kNaN;
    r.rim_mps = kNaN;
    r.hb_age_s = r.enc_age_s = kInf;
  }
  fix_at_ = -kInf;
  brake_decel_mps2_ = p_.d_max_mps2;
  {
    const Estimator& e = cycle_.estimator();
    std::lock_guard<std::mutex> lock(e.mutex());
    relocs_seen_ = e.relocalisations();
  }
  publish(0.0);
}

RtLoop::~RtLoop() { stop(); }

// -- feedback as DriveReader.store_link keeps it ----------------------------------

void RtLoop::Reader::store(const WheelFeedback& f) {
  hb_at = f.hb_at_s;
  enc_at = f.enc_at_s;
  hb_age_s = f.hb_age_s;
  enc_age_s = f.enc_age_s;
  rim_mps = f.rim_mps;
  if (!isnan_(hb_at)) {
    axis_state = f.axis_state;
    errors = f.axis_error;
    procedure = f.procedure_result;
  }
  if (!isnan_(f.err_at_s)) {
    if (f.err_at_s != err_at) {
      err_at = f.err_at_s;
      active = f.active_errors;
      disarm = f.disarm_reason;
    }
    if (isnan_(hb_at) || f.err_at_s > hb_at) errors = active;
  }
}

bool RtLoop::Reader::reported_before(double t) const {
  // the frames the errors came in (heartbeat, Get_Error) all arrived at or before t
  bool any = false;
  double latest = -kInf;
  if (!isnan_(hb_at)) { any = true; latest = hb_at; }
  if (!isnan_(err_at)) { any = true; latest = pymax(latest, err_at); }
  return any && latest <= t;
}

// -- mailboxes out ----------------------------------------------------------------

void RtLoop::simple_event(double now_s, RtEventCode code, int fault, int category, int wheel,
                          double value) {
  RtEvent e;
  e.t_s = now_s;
  e.code = code;
  e.fault = static_cast<std::int16_t>(fault);
  e.category = static_cast<std::int8_t>(category);
  e.wheel = static_cast<std::int8_t>(wheel);
  e.value = value;
  event(e);
}

void RtLoop::publish(double now_s) {
  snap_seq_.fetch_add(1, std::memory_order_acq_rel);  // odd: being written
  std::atomic_thread_fence(std::memory_order_release);
  snap_.t_s = now_s;
  snap_.state = state_;
  snap_.fault_code = fault_code_;
  snap_.cycles = cycles_;
  snap_.overruns = overruns_;
  snap_.ring_rows = ring_written_.load(std::memory_order_relaxed);
  snap_.events_dropped = events_.dropped();
  snap_.tau_l_nm = tau_l_;
  snap_.tau_r_nm = tau_r_;
  snap_.v_ref_mps = ref_[3];
  snap_.w_ref_radps = ref_[4];
  snap_.last_beat_s = last_beat_.load(std::memory_order_acquire);
  snap_.tau_max_nm = cycle_.tau_max_nm();
  snap_.index = index_;
  snap_.plan_seq = plan_seq_.load(std::memory_order_relaxed);
  snap_.busy_sum_s = busy_sum_s_;
  snap_.busy_max_us = busy_max_us_;
  snap_.moving_since_s = moving_since_s_;
  snap_.place_offset_m = place_offset_m_;
  snap_.place_turn_rad = place_turn_rad_;
  snap_.imu_fd = imu_fd_;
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

// -- torque out, faults, stops ------------------------------------------------------

void RtLoop::send(double now_s, double tl, double tr) {
  if (io_ != nullptr) {
    const int sent = link_.write(*io_, tl, tr, now_s);
    out_count_ = 0;
    if (sent < 2) {
      // the traction estimator is fed what went out, not what was asked
      cycle_.set_torque_sent(tau_l_, tau_r_);
      ++send_errors_;
      ++send_streak_;
      // ENETDOWN/ENODEV: the interface is down (bus-off), no later send can succeed
      const int err = sent < -1 ? -(sent + 1) : 0;
      if (state_ != RtState::kFault && state_ != RtState::kEstop) {
        if (err == ENETDOWN || err == ENODEV)
          raise_fault(now_s, fault::kCanBusOff, -1, err);
        else if (send_streak_ >= p_.send_error_streak_limit)
          raise_fault(now_s, fault::kSendFailed, -1, send_streak_);
      }
      return;
    }
    send_streak_ = 0;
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

int RtLoop::category(int code) const {
  switch (code) {
    case fault::kImuStale: return p_.category_imu;
    case fault::kFixesLost: return p_.category_fixes;
    case fault::kTrackingError:
    case fault::kHeadingError: return p_.category_tracking;
    case fault::kWeightNorm: return p_.category_weights;
    case fault::kOverrunStreak:
    case fault::kLoopStall: return p_.category_overrun;
    default: return 0;  // nothing left to brake with
  }
}

void RtLoop::zero_and_idle(double now_s) {
  cycle_.zero_torque();
  law_zeroed_ = true;  // what status shows: the drives get 0 from now on
  send(now_s, 0.0, 0.0);
}

void RtLoop::to_fault(double now_s, int code, int wheel, double value) {
  // Category 0: zero torque out in this cycle, FAULT; a robot driven until
  // now coasts (a stop measured until it stands).
  if (state_ == RtState::kEstop || state_ == RtState::kFault) return;
  const RtState src = state_;
  state_ = RtState::kFault;
  fault_code_ = code;
  simple_event(now_s, RtEventCode::kFault, code, 0, wheel, value);
  zero_and_idle(now_s);
  if (src == RtState::kRunning || src == RtState::kStopping) begin_coast(now_s);
}

void RtLoop::raise_fault(double now_s, int code, int wheel, double value) {
  const int cat = category(code);
  if (state_ == RtState::kFaultStop) {
    if (cat == 0) escalate(now_s, code, value);
    return;
  }
  if (cat == 1 && (state_ == RtState::kRunning || state_ == RtState::kStopping)) {
    state_ = RtState::kFaultStop;
    fault_code_ = code;
    simple_event(now_s, RtEventCode::kFault, code, 1, wheel, value);
    return;
  }
  to_fault(now_s, code, wheel, value);
}

bool RtLoop::fail(double now_s, int code, int wheel, double value) {
  raise_fault(now_s, code, wheel, value);
  return driving();
}

void RtLoop::escalate(double now_s, int code, double value) {
  // FAULT_STOP -> FAULT at once; the fault the stop began with stays latched.
  if (state_ != RtState::kFaultStop) return;
  state_ = RtState::kFault;
  simple_event(now_s, RtEventCode::kFault, code, 0, -1, value);
  zero_and_idle(now_s);
  // the same stop goes on as category 0, measured from where it began
  const bool braked = brake_on_;
  const double t0 = brake_t0_, x0 = brake_x0_, y0 = brake_y0_;
  end_brake(now_s, RtStopOutcome::kEscalated);
  if (braked) {
    coast_on_ = true;
    coast_t0_ = t0;
    coast_x0_ = x0;
    coast_y0_ = y0;
  }
  begin_coast(now_s);
}

void RtLoop::begin_coast(double now_s) {
  const Estimator& e = cycle_.estimator();
  double x, y, v;
  {
    std::lock_guard<std::mutex> lock(e.mutex());
    x = e.x_m();
    y = e.y_m();
    v = e.v_mps();
  }
  if (!coast_on_) {
    coast_t0_ = now_s;
    coast_x0_ = x;
    coast_y0_ = y;
  }
  coast_on_ = true;
  rest_on_ = false;
  if (moving_since_s_ != moving_since_s_) moving_since_s_ = coast_t0_;
  RtEvent ev;
  ev.t_s = now_s;
  ev.code = RtEventCode::kStopBegun;
  ev.category = 0;
  ev.detail = static_cast<std::uint8_t>(RtStopKind::kCoast);
  ev.reference = static_cast<std::uint8_t>(RtStopRef::kNone);
  ev.fault = static_cast<std::int16_t>(fault_code_);
  ev.value = coast_t0_;  // when the stop began (an escalated one: its controlled part)
  ev.value2 = v;
  ev.x_m = coast_x0_;
  ev.y_m = coast_y0_;
  event(ev);
}

double RtLoop::floor_decel_mps2() const {
  const TractionEstimate e = cycle_.traction_estimate();
  const double mu = pymin(e.mu_hat[0], e.mu_hat[1]);
  const double a_mu = mu * kGravityMps2 * p_.driven_load_share;
  const double a_lat = std::fabs(tel_ref_v_ * tel_ref_w_);
  double a = p_.brake_margin * std::sqrt(pymax(a_mu * a_mu - a_lat * a_lat, 0.0));
  if (!std::isfinite(a)) a = p_.decel_min_mps2;
  return pymin(pymax(a, p_.decel_min_mps2), p_.decel_max_mps2);
}

void RtLoop::begin_brake(double now_s) {
  // First braking cycle: the clock of max_duration_s starts, where the robot is.
  brake_on_ = true;
  brake_t0_ = now_s;
  const Estimator& e = cycle_.estimator();
  double v;
  {
    std::lock_guard<std::mutex> lock(e.mutex());
    brake_x0_ = e.x_m();
    brake_y0_ = e.y_m();
    v = e.v_mps();
  }
  const bool path_end = path_end_ && state_ == RtState::kStopping;
  path_end_ = false;
  brake_kind_ = path_end ? RtStopKind::kEndOfPath
                : supervisor_lost_ ? RtStopKind::kSupervisorLost
                : state_ == RtState::kFaultStop ? RtStopKind::kFault : RtStopKind::kOperator;
  brake_decel_mps2_ = pymin(p_.d_max_mps2, floor_decel_mps2());
  RtEvent ev;
  ev.t_s = now_s;
  ev.code = RtEventCode::kStopBegun;
  ev.detail = static_cast<std::uint8_t>(brake_kind_);
  ev.category = path_end ? -1 : 1;
  RtStopRef ref = RtStopRef::kVelocity;
  if (mode_ == 2) ref = gov_ != nullptr ? RtStopRef::kGovernor : RtStopRef::kStopPlan;
  if (state_ == RtState::kFaultStop && mode_ == 2 && gov_ == nullptr) {
    // the reference a fault stop brakes with: the path brake unless the
    // operator's stop grid is already being followed
    const int last = grid_rows_ - 1;
    const long k = index_ < 0 ? 0 : (index_ > last ? last : index_);
    if (stop_grid_ == nullptr || k < stop_start_) ref = RtStopRef::kPathBrake;
  }
  ev.reference = static_cast<std::uint8_t>(ref);
  ev.fault = static_cast<std::int16_t>(state_ == RtState::kFaultStop ? fault_code_ : 0);
  ev.value = state_ == RtState::kFaultStop ? floor_decel_mps2() : brake_decel_mps2_;
  ev.value2 = v;
  ev.x_m = brake_x0_;
  ev.y_m = brake_y0_;
  event(ev);
}

void RtLoop::begin_fault_stop(double now_s) {
  // Brake along the path at what the floor allows, from the reference where
  // it is: the governor's stop, the path brake on the grid, or the generator.
  (void)now_s;
  fstop_ready_ = true;
  fstop_err0_m_ = std::hypot(row_[15], row_[16]);
  const double decel = floor_decel_mps2();
  brake_decel_mps2_ = decel;
  if (mode_ == 2) {
    if (gov_ != nullptr) {
      bool stopping;
      {
        std::lock_guard<std::mutex> lock(gov_->mutex());
        stopping = gov_->stopping();
      }
      if (!stopping) {
        cycle_.set_governor(gov_, decel);
        cycle_gov_ = gov_;
      }
    } else {
      const int last = grid_rows_ - 1;
      const long k = index_ < 0 ? 0 : (index_ > last ? last : index_);
      if (stop_grid_ == nullptr || k < stop_start_) {
        const double length = grid_s_[last];
        pb_.s_m = pymin(pymax(grid_s_[k], 0.0), length);
        pb_.v_mps = pymax(0.0, grid_[k * 7 + 3]);
        pb_.decel_mps2 = decel;
        pb_.j = static_cast<int>(k);
        pb_.on = true;
        stop_grid_ = nullptr;
      }
    }
  }
  rest_on_ = final_on_ = false;
}

void RtLoop::end_brake(double now_s, RtStopOutcome outcome) {
  if (brake_on_) {
    const Estimator& e = cycle_.estimator();
    double x, y;
    {
      std::lock_guard<std::mutex> lock(e.mutex());
      x = e.x_m();
      y = e.y_m();
    }
    RtEvent ev;
    ev.t_s = now_s;
    ev.code = RtEventCode::kStopEnded;
    ev.detail = static_cast<std::uint8_t>(outcome);
    ev.fault = static_cast<std::int16_t>(fault_code_);
    ev.value = now_s - brake_t0_;
    ev.value2 = std::hypot(x - brake_x0_, y - brake_y0_);
    ev.x_m = x;
    ev.y_m = y;
    event(ev);
  }
  brake_on_ = false;
  fstop_ready_ = false;
  pb_.on = false;
  supervisor_lost_ = false;
  brake_decel_mps2_ = p_.d_max_mps2;
}

void RtLoop::finish_stop(double now_s, RtStopOutcome outcome) {
  // End of a controlled stop: zero torque, then IDLE (STOPPING) or FAULT
  // (FAULT_STOP, the latched fault kept).
  if (!braking()) return;
  const RtState st = state_;
  mode_ = 0;
  grid_ = grid_s_ = stop_grid_ = nullptr;
  gov_ = nullptr;
  has_vel_ = false;
  rest_on_ = final_on_ = false;
  zero_and_idle(now_s);
  end_brake(now_s, outcome);
  // idled before it stood: it may roll on
  if (outcome != RtStopOutcome::kAtRest && moving_since_s_ != moving_since_s_)
    moving_since_s_ = now_s;
  state_ = st == RtState::kFaultStop ? RtState::kFault : RtState::kIdle;
}

// -- commands in ------------------------------------------------------------------------

void RtLoop::take_commands(double now_s) {
  RtCommand c;
  while (commands_.pop(c)) {
    switch (c.kind) {
      case RtCommandKind::kVelocity:
        if (!(std::isfinite(c.v_mps) && std::isfinite(c.w_radps) && std::isfinite(c.timeout_s)))
          break;
        if ((!has_vel_ && mode_ != 2) || state_ == RtState::kIdle ||
            state_ == RtState::kArming) {
          vref_[0] = vref_[1] = 0.0;
          t0_ = -1.0;
        }
        has_vel_ = true;
        v_cmd_ = c.v_mps;
        w_cmd_ = c.w_radps;
        cmd_timeout_s_ = c.timeout_s;
        cmd_t_s_ = c.t_s;
        grid_ = grid_s_ = stop_grid_ = nullptr;
        gov_ = nullptr;
        mode_ = 1;
        // a new command while an operator stop brakes it drives on
        if (state_ == RtState::kStopping) state_ = RtState::kRunning;
        break;
      case RtCommandKind::kArm:
        if (state_ == RtState::kIdle) {
          state_ = RtState::kArming;
          t_arm_ = c.t_s;
          place_offset_m_ = place_turn_rad_ = 0.0;
          cycle_.arm();
          simple_event(now_s, RtEventCode::kArming, 0, -1, -1, c.t_s);
        }
        break;
      case RtCommandKind::kStop:
        if (state_ == RtState::kArming) {
          state_ = RtState::kIdle;
          zero_and_idle(now_s);
          simple_event(now_s, RtEventCode::kIdle, 0, -1, -1, 0.0);
        } else if (state_ == RtState::kRunning) {
          rest_on_ = final_on_ = false;
          state_ = RtState::kStopping;
        }
        break;
      case RtCommandKind::kEstop:
        if (state_ != RtState::kEstop) {
          const RtState src = state_;
          state_ = RtState::kEstop;
          simple_event(now_s, RtEventCode::kEstop, 0, 0, -1, 0.0);
          // Zero torque written in this period as well: the supervisor has
          // sent the drives' Estop from its own thread when it gave this
          // command, and a drive that missed that frame must not keep the
          // last torque. ControlLoop leaves the torque to the Estop frames.
          zero_and_idle(now_s);
          // the robot coasts from when the estop was given (the Estop frames)
          const double t_cut = std::isfinite(c.t_s) && c.t_s <= now_s ? c.t_s : now_s;
          if (src == RtState::kRunning || src == RtState::kStopping ||
              src == RtState::kFaultStop)
            begin_coast(t_cut);
        }
        break;
      case RtCommandKind::kReset:
        if (state_ == RtState::kFault || state_ == RtState::kEstop) {
          state_ = RtState::kIdle;
          fault_code_ = 0;
          simple_event(now_s, RtEventCode::kReset, 0, -1, -1, 0.0);
        }
        break;
      case RtCommandKind::kPlan:
        if (c.rows < 2 && c.governor == nullptr) break;
        mode_ = 2;
        grid_ = c.grid;
        grid_s_ = c.s_m;
        grid_rows_ = c.rows;
        gov_ = c.governor;
        plan_decel_mps2_ = c.decel_mps2;
        stop_grid_ = nullptr;
        has_vel_ = false;
        max_pose_error_m_ = 0.0;
        t0_ = -1.0;
        rest_on_ = final_on_ = false;
        plan_seq_.store(c.seq, std::memory_order_release);
        break;
      case RtCommandKind::kStopPlan:
        // a governed plan stops through its governor
        if (c.grid != nullptr && c.rows >= 1 && (mode_ != 2 || gov_ == nullptr)) {
          stop_grid_ = c.grid;
          stop_rows_ = c.rows;
          stop_start_ = c.start_index;
        }
        rest_on_ = final_on_ = false;
        break;
      case RtCommandKind::kFault:
        if (driving()) raise_fault(now_s, c.fault_code, -1, c.value);
        break;
      case RtCommandKind::kTauScale: {
        const double want = base_tau_max_nm_ * pymax(c.value, 1e-3);
        if (!std::isfinite(want)) break;
        tau_scale_ = c.value;
        if (cycle_.tau_max_nm() != want) cycle_.set_tau_max(want);
        break;
      }
      case RtCommandKind::kTauMax: {
        // the derate applies to the new base as to the old one
        if (!(std::isfinite(c.value) && c.value > 0.0)) break;
        base_tau_max_nm_ = c.value;
        const double want = base_tau_max_nm_ * pymax(tau_scale_, 1e-3);
        if (cycle_.tau_max_nm() != want) cycle_.set_tau_max(want);
        break;
      }
      case RtCommandKind::kImuFd:
        // a new connection: nothing of it is used until its bytes come, and
        // no partial packet of the old stream joins them
        imu_fd_ = c.fd;
        imu_.reset();
        imu_connected_ = false;
        break;
    }
  }
}

// -- the judgements of slipd.loop ControlLoop._check_inputs -----------------------------

bool RtLoop::check_inputs(double now_s, double imu_age, double yaw, double rate) {
  const bool arming_now = state_ == RtState::kArming;
  for (int w = 0; w < 2; ++w) {
    const Reader& r = rd_[w];
    // arming cleared the drives' errors: a report from before it is old
    if (r.errors != 0 && !(arming_now && r.reported_before(t_arm_)))
      return fail(now_s, fault::kDriveError, w, r.errors);
    if (r.hb_age_s > p_.heartbeat_timeout_s && now_s - t_arm_ > p_.heartbeat_timeout_s)
      return fail(now_s, fault::kHeartbeatStale, w, r.hb_age_s);
    if (r.enc_age_s > p_.encoder_timeout_s)
      return fail(now_s, fault::kEncoderStale, w, r.enc_age_s);
    if (!std::isfinite(r.rim_mps)) return fail(now_s, fault::kNonFiniteMeasurement, w, r.rim_mps);
    if (!arming_now && r.axis_state != p_.closed_loop_state && !isnan_(r.hb_at) &&
        r.hb_at > t_arm_)
      return fail(now_s, fault::kLeftClosedLoop, w, r.axis_state);
  }
  const long n = static_cast<long>(row_[47]);  // written by the last cycle
  if (n != fixes_seen_) {
    fixes_seen_ = n;
    fix_at_ = now_s;
  }
  const double since_fix = now_s - pymax(fix_at_, t_arm_);
  if (p_.fix_timeout_s > 0 && since_fix > p_.fix_timeout_s)
    if (!fail(now_s, fault::kFixesLost, -1, since_fix)) return false;
  if (imu_age <= p_.imu_stale_timeout_s) {
    if (!(std::isfinite(yaw) && std::isfinite(rate)))
      if (!fail(now_s, fault::kNonFiniteMeasurement, -1, yaw)) return false;
  } else if (p_.imu_fault_on_stale) {
    if (!fail(now_s, fault::kImuStale, -1, imu_age)) return false;
  }
  if (overrun_streak_ >= p_.overrun_streak_limit)
    if (!fail(now_s, fault::kOverrunStreak, -1, overrun_streak_)) return false;
  return true;
}

// -- references ---------------------------------------------------------------------

bool RtLoop::grid_brake_step(double dt_s) {
  // Advance the arc length at a speed falling at decel, the pose taken from
  // the grid by arc length (linear between rows), curvature from the grid's
  // heading change per metre.
  const double v0 = pb_.v_mps;
  double v1 = pymax(v0 - pb_.decel_mps2 * dt_s, 0.0);
  const int last = grid_rows_ - 1;
  const double end = grid_s_[last];
  double s1 = pb_.s_m + 0.5 * (v0 + v1) * dt_s;
  if (s1 >= end) {
    s1 = end;
    v1 = 0.0;
  }
  pb_.s_m = s1;
  pb_.v_mps = v1;
  int j = pb_.j;
  while (j < last - 1 && grid_s_[j + 1] <= s1) ++j;
  while (j > 0 && grid_s_[j] > s1) --j;
  pb_.j = j;
  const double* a = grid_ + static_cast<std::size_t>(j) * 7;
  const double* b = a + 7;
  const double ds = grid_s_[j + 1] - grid_s_[j];
  double f = ds > 0.0 ? (s1 - grid_s_[j]) / ds : 0.0;
  f = f < 0.0 ? 0.0 : (f > 1.0 ? 1.0 : f);
  const double kappa = ds > 0.0 ? (b[2] - a[2]) / ds : 0.0;
  const double acc = (v1 - v0) / dt_s;
  ref_[0] = a[0] + f * (b[0] - a[0]);
  ref_[1] = a[1] + f * (b[1] - a[1]);
  ref_[2] = a[2] + f * (b[2] - a[2]);
  ref_[3] = v1;
  ref_[4] = kappa * v1;
  ref_[5] = acc;
  ref_[6] = kappa * acc;
  return v1 == 0.0;
}

bool RtLoop::reference(double now_s, double dt_s, bool braking) {
  // slipd.loop ControlLoop._reference: the grid row, the stop grid, the path
  // brake or the velocity generator; true when at rest and final.
  if (mode_ == 2) {
    if (t0_ < 0) t0_ = now_s;
    const long k = static_cast<long>((now_s - t0_) * rate_hz_ + 0.5);
    index_ = k;
    if (pb_.on) return grid_brake_step(dt_s);
    const double* row;
    bool final;
    if (stop_grid_ != nullptr && k >= stop_start_) {
      const long j = k - stop_start_, last = stop_rows_ - 1;
      row = stop_grid_ + static_cast<std::size_t>(j < last ? j : last) * 7;
      final = j >= last;
    } else {
      const long last = grid_rows_ - 1;
      row = grid_ + static_cast<std::size_t>(k < last ? k : last) * 7;
      final = k >= last;
    }
    for (int i = 0; i < 7; ++i) ref_[i] = row[i];
    return final;
  }
  if (!has_vel_) {
    ref_[3] = ref_[4] = ref_[5] = ref_[6] = 0.0;
    return true;
  }
  if (t0_ < 0) {
    // start the generated reference where the robot is
    t0_ = now_s;
    const Estimator& e = cycle_.estimator();
    std::lock_guard<std::mutex> lock(e.mutex());
    ref_[0] = e.x_m();
    ref_[1] = e.y_m();
    ref_[2] = e.theta_rad();
  }
  double v_target = v_cmd_, w_target = w_cmd_;
  const bool timed_out = cmd_timeout_s_ > 0 && now_s - cmd_t_s_ > cmd_timeout_s_;
  timed_out_ = timed_out;
  if (timed_out || braking) v_target = w_target = 0.0;
  const double v0 = vref_[0], w0 = vref_[1];
  // accelerate in magnitude at a_max, decelerate at d_max (braking: at what
  // the floor allows); governed, or a command that timed out, no faster
  // than the floor carries
  const bool grip = p_.governor_enabled || timed_out;
  double a;
  if (std::fabs(v_target) > std::fabs(v0) && v_target * v0 >= 0)
    a = p_.a_max_mps2;
  else
    a = braking ? brake_decel_mps2_ : p_.d_max_mps2;
  if (grip && !braking) a = pymin(a, floor_decel_mps2());
  const double v1 = v0 + pymin(pymax(v_target - v0, -a * dt_s), a * dt_s);
  const double aw = p_.dw_max_radps2 * dt_s;
  const double w1 = w0 + pymin(pymax(w_target - w0, -aw), aw);
  vref_[0] = v1;
  vref_[1] = w1;
  const double th = ref_[2];
  const double thm = th + 0.5 * w1 * dt_s;
  ref_[0] += v1 * std::cos(thm) * dt_s;
  ref_[1] += v1 * std::sin(thm) * dt_s;
  ref_[2] = th + w1 * dt_s;
  ref_[3] = v1;
  ref_[4] = w1;
  ref_[5] = (v1 - v0) / dt_s;
  ref_[6] = (w1 - w0) / dt_s;
  return v1 == 0.0 && w1 == 0.0 && v_target == 0.0 && w_target == 0.0;
}

// -- arming, driving, the at-rest test --------------------------------------------------

void RtLoop::arming(double now_s) {
  send(now_s, 0.0, 0.0);
  bool ready = true;
  for (const Reader& r : rd_) {
    const bool fresh = !isnan_(r.hb_at) && r.hb_at > t_arm_;
    if (!(fresh && r.axis_state == p_.closed_loop_state)) ready = false;
  }
  if (ready && now_s - t_arm_ >= p_.arm_settle_s) {
    state_ = RtState::kRunning;
    simple_event(now_s, RtEventCode::kRunning, 0, -1, -1, now_s - t_arm_);
    return;
  }
  if (now_s - t_arm_ > p_.arm_timeout_s) {
    for (int w = 0; w < 2; ++w) {
      const Reader& r = rd_[w];
      const bool fresh = !isnan_(r.hb_at) && r.hb_at > t_arm_;
      if (!(fresh && r.axis_state == p_.closed_loop_state)) {
        raise_fault(now_s, fault::kRefusedClosedLoop, w, r.axis_state);
        return;
      }
    }
  }
}

bool RtLoop::body_moving(double now_s) const {
  const double vb = p_.stop_body_speed_max_mps;
  if (vb <= 0.0 || now_s - fix_at_ > p_.fix_max_age_s) return false;
  const double mean = rest_n_ ? rest_body_sum_ / static_cast<double>(rest_n_) : 0.0;
  return !(mean < vb);
}

bool RtLoop::at_rest(double now_s, double nu_l, double nu_r, double body_mps) {
  if (std::fabs(nu_l) < p_.at_rest_mps && std::fabs(nu_r) < p_.at_rest_mps) {
    if (!rest_on_) {
      rest_on_ = true;
      rest_since_ = now_s;
      rest_body_sum_ = 0.0;
      rest_n_ = 0;
    }
    // the magnitude: a slide that reverses averages to nothing
    rest_body_sum_ += std::fabs(body_mps);
    ++rest_n_;
  } else {
    rest_on_ = false;
  }
  bool settled = rest_on_ && now_s - rest_since_ >= p_.stop_settle_s;
  if (settled && body_moving(now_s)) {
    settled = false;
    rest_since_ = now_s;
    rest_body_sum_ = 0.0;
    rest_n_ = 0;
  }
  if (settled) {  // standing: from here on it moves again once it leaves its place
    moving_since_s_ = kNaN;
    place_offset_m_ = place_turn_rad_ = 0.0;
  }
  return settled;
}

void RtLoop::idle_sample(double now_s, double dt_s, double nu_l, double nu_r, double body_mps) {
  const long n = static_cast<long>(row_[47]);
  if (n != fixes_seen_) {
    fixes_seen_ = n;
    fix_at_ = now_s;
  }
  // a drive that sends no encoder estimate leaves its last speed frozen:
  // that wheel is judged by the other one; with both silent nothing is known
  const bool stale_l = rd_[0].enc_age_s > p_.encoder_timeout_s;
  const bool stale_r = rd_[1].enc_age_s > p_.encoder_timeout_s;
  if (stale_l && stale_r) {
    rest_on_ = false;
    moving_since_s_ = kNaN;
    return;
  }
  if (stale_l || stale_r) nu_l = nu_r = body_mps = stale_l ? nu_r : nu_l;
  const bool settled = at_rest(now_s, nu_l, nu_r, body_mps);
  if (moving_since_s_ != moving_since_s_ && std::isfinite(nu_l) && std::isfinite(nu_r)) {
    // odometry, which position fixes do not jump
    place_offset_m_ += 0.5 * (nu_l + nu_r) * dt_s;
    place_turn_rad_ += (nu_r - nu_l) / p_.track_m * dt_s;
    if (std::fabs(place_offset_m_) > p_.leave_place_m ||
        std::fabs(place_turn_rad_) > p_.leave_place_rad)
      moving_since_s_ = now_s;
  }
  if (coast_on_ && settled) {
    const Estimator& e = cycle_.estimator();
    double x, y;
    {
      std::lock_guard<std::mutex> lock(e.mutex());
      x = e.x_m();
      y = e.y_m();
    }
    RtEvent ev;
    ev.t_s = now_s;
    ev.code = RtEventCode::kStopEnded;
    ev.category = 0;
    ev.detail = static_cast<std::uint8_t>(RtStopOutcome::kCoastedToRest);
    ev.fault = static_cast<std::int16_t>(fault_code_);
    ev.value = now_s - coast_t0_;
    ev.value2 = std::hypot(x - coast_x0_, y - coast_y0_);
    ev.x_m = x;
    ev.y_m = y;
    event(ev);
    coast_on_ = false;
  }
}

void RtLoop::drive(double now_s, RtState state, double tl, double tr, CycleStatus st,
                   bool final) {
  // slipd.loop ControlLoop._drive: send, judge the cycle's check, end a path
  // or a stop. `state`: the period's state when the cycle stepped.
  if (st == CycleStatus::kControllerRejectedInput) {
    send(now_s, 0.0, 0.0);
    raise_fault(now_s, fault::kControllerRejected, -1, row_[53]);
    return;
  }
  if (state_ != state) return;  // a fault after the step (a jump to the fixes): next period
  send(now_s, tl, tr);
  law_zeroed_ = false;
  limited_shown_ = row_[28];
  if (state_ != state) return;  // the send failed
  tel_ref_v_ = row_[11];
  tel_ref_w_ = row_[12];
  const double err = std::hypot(row_[15], row_[16]);
  if (err > max_pose_error_m_) max_pose_error_m_ = err;
  if (st == CycleStatus::kTrackingError)
    raise_fault(now_s, fault::kTrackingError, -1, err);
  else if (st == CycleStatus::kHeadingError)
    raise_fault(now_s, fault::kHeadingError, -1, row_[17]);
  else if (st == CycleStatus::kWeightNorm)
    raise_fault(now_s, fault::kWeightNorm, -1, row_[26]);
  if (state_ != state) return;
  if (state == RtState::kRunning) {
    if (final && mode_ == 2) {
      // end of the path: STOPPING holds the final pose until at rest
      rest_on_ = final_on_ = false;
      path_end_ = true;
      state_ = RtState::kStopping;
    }
    return;
  }
  // Braking: a fault stop whose pose error grows is not under control any
  // more; no stop outlasts max_duration_s.
  if (state == RtState::kFaultStop && err > fstop_err0_m_ + p_.divergence_m) {
    escalate(now_s, fault::kTrackingError, err);
    return;
  }
  if (brake_on_ && now_s - brake_t0_ > p_.max_duration_s) {
    finish_stop(now_s, RtStopOutcome::kMaxDuration);
    return;
  }
  if (final) {
    const double nu_l = row_[6], nu_r = row_[7], body = row_[40];
    bool settled = at_rest(now_s, nu_l, nu_r, body);
    if (!final_on_) {
      final_on_ = true;
      final_since_ = now_s;
    }
    long gated;
    {
      const Estimator& e = cycle_.estimator();
      std::lock_guard<std::mutex> lock(e.mutex());
      gated = e.gated_in_row();
    }
    const bool lost = gated >= kLostGatedInRow;
    if (lost) settled = false;  // the wheels may stand while the robot slides
    const bool too_long = now_s - final_since_ > p_.stop_settle_s + p_.max_settle_s;
    if (settled) {
      finish_stop(now_s, RtStopOutcome::kAtRest);
    } else if (lost && too_long) {
      if (state == RtState::kFaultStop)
        finish_stop(now_s, RtStopOutcome::kLocalisationLost);
      else
        raise_fault(now_s, fault::kFixesLost, -1, static_cast<double>(gated));
    } else if (too_long) {
      finish_stop(now_s, RtStopOutcome::kSettleTimeout);
    }
  }
}

// -- the period ---------------------------------------------------------------------

int RtLoop::feed_imu(const std::uint8_t* data, std::size_t n, double now_s) {
  imu_connected_ = true;
  return imu_.feed(data, n, now_s);
}

void RtLoop::imu_disconnected() {
  imu_.reset();
  imu_connected_ = false;
}

void RtLoop::relocalised(double now_s) {
  // The pose jumped to the fixes: said, and while driving judged like a
  // tracking error (a jump beyond tracking_error_max_m is that fault).
  long n;
  double jump, x, y;
  int kind;
  {
    const Estimator& e = cycle_.estimator();
    std::lock_guard<std::mutex> lock(e.mutex());
    n = e.relocalisations();
    jump = e.last_relocalise_jump_m();
    kind = e.last_relocalise_kind();
    x = e.x_m();
    y = e.y_m();
  }
  if (n == relocs_seen_) return;
  relocs_seen_ = n;
  RtEvent ev;
  ev.t_s = now_s;
  ev.code = RtEventCode::kRelocalised;
  ev.detail = static_cast<std::uint8_t>(kind);
  ev.value = jump;
  ev.x_m = x;
  ev.y_m = y;
  event(ev);
  if (driving() && state_ != RtState::kArming && jump > cycle_.params().tracking_error_max_m)
    raise_fault(now_s, fault::kTrackingError, -1, jump);
}

void RtLoop::period(double now_s, double dt_s, bool on_time, double interval_s) {
  ++cycles_;
  out_count_ = 0;
  // the whole period on a real bus, the drain to the torques sent
  const double t_start = io_ != nullptr ? mono_now_s() : 0.0;
  if (io_ != nullptr) link_.drain(*io_, now_s, FrameIo::kMaxBatch);
  if (imu_fd_ >= 0) {
    std::uint8_t buf[512];
    const ssize_t n = ::read(imu_fd_, buf, sizeof buf);
    if (n > 0) {
      feed_imu(buf, static_cast<std::size_t>(n), now_s);
    } else if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
      // the device went away (EIO); the supervisor reopens it
      imu_disconnected();
      imu_fd_ = -1;
    }
  }
  if (on_time) {
    overrun_streak_ = 0;
  } else {
    ++overrun_streak_;
    ++overruns_;
  }
  take_commands(now_s);
  // one long stall leaves the torque of before it on the wheels all along
  if (p_.stall_fault_s > 0 && interval_s > p_.stall_fault_s && driving())
    raise_fault(now_s, fault::kLoopStall, -1, interval_s);
  if (driving() && p_.supervisor_timeout_s > 0.0) {
    const double since = now_s - last_beat_.load(std::memory_order_acquire);
    if (since > p_.supervisor_timeout_s) {
      if (state_ == RtState::kArming) {
        to_fault(now_s, 0, -1, since);
      } else if (state_ == RtState::kRunning || state_ == RtState::kStopping) {
        // a category 1 stop without a fault code of its own
        supervisor_lost_ = true;
        if (state_ == RtState::kStopping && brake_on_) end_brake(now_s, RtStopOutcome::kInterrupted);
        state_ = RtState::kFaultStop;
        fault_code_ = 0;
        simple_event(now_s, RtEventCode::kFault, 0, 1, -1, since);
        supervisor_lost_ = true;
      }
    }
  }
  WheelFeedback fb[2];
  link_.read(now_s, fb);
  rd_[0].store(fb[0]);
  rd_[1].store(fb[1]);
  double yaw = kNaN, rate = kNaN, imu_age = kInf;
  if (imu_connected_) imu_.latest_yaw(now_s, yaw, rate, imu_age);
  last_imu_age_ = imu_age;
  const bool was_driving = driving();
  if (was_driving && !check_inputs(now_s, imu_age, yaw, rate)) {
    write_ring(now_s, 0.0);
    publish(now_s);
    return;
  }
  const bool brake = braking();
  if (brake) {
    if (!brake_on_) {
      begin_brake(now_s);
      if (brake_kind_ == RtStopKind::kOperator && p_.operator_coasts) {
        finish_stop(now_s, RtStopOutcome::kOperatorCoast);
        begin_coast(now_s);
        write_ring(now_s, 0.0);
        publish(now_s);
        return;
      }
    }
    if (state_ == RtState::kFaultStop && !fstop_ready_) begin_fault_stop(now_s);
  } else if (brake_on_) {
    end_brake(now_s, RtStopOutcome::kInterrupted);  // left braking otherwise
  }
  bool imu_fresh = imu_age <= p_.imu_stale_timeout_s;
  if (imu_fresh && !(std::isfinite(yaw) && std::isfinite(rate))) imu_fresh = false;
  imu_degraded_ = !imu_fresh;
  if (!imu_fresh) yaw = rate = kNaN;
  const bool driving_now = driving();
  const bool running = state_ == RtState::kRunning || brake;
  bool final = false, governed = false;
  const double* ref = nullptr;
  if (running) {
    governed = mode_ == 2 && gov_ != nullptr;
    if (governed) {
      if (gov_ != cycle_gov_) {
        cycle_.set_governor(gov_, plan_decel_mps2_);
        cycle_gov_ = gov_;
      }
    } else {
      final = reference(now_s, dt_s, brake);
      ref = ref_;
    }
  }
  CycleInput in;
  in.t_s = now_s;
  in.dt_s = dt_s;
  in.nu_l_mps = rd_[0].rim_mps;
  in.nu_r_mps = rd_[1].rim_mps;
  in.imu_yaw_rad = yaw;
  in.imu_rate_radps = rate;
  in.imu_fresh = imu_fresh;
  in.ref = ref;
  in.ref_final = final;
  in.governed = governed;
  in.powered = driving_now;
  in.control = running;
  in.stopping = brake;
  CycleOutput out;
  const RtState stepped_state = state_;
  const CycleStatus st = cycle_.step(in, out, row_);
  if (running && governed) {
    index_ = static_cast<long>(row_[43] * rate_hz_ + 0.5);
    for (int i = 0; i < 7; ++i) ref_[i] = row_[8 + i];
  }
  if (row_[38] != 0.0 || row_[39] != 0.0) ++slide_cycles_;
  if (!(std::isfinite(row_[1]) && std::isfinite(row_[2]) && std::isfinite(row_[3]))) {
    // nothing may start from a pose like this (a reset re-initialises it)
    if (state_ != RtState::kFault && state_ != RtState::kEstop)
      raise_fault(now_s, fault::kNonFiniteEstimate, -1, row_[1]);
  } else {
    relocalised(now_s);
    if (st != CycleStatus::kOk && st < CycleStatus::kControllerRejectedInput) {
      raise_fault(now_s, fault::kNonFiniteMeasurement, -1, static_cast<double>(st));
    } else {
      if (!running) idle_sample(now_s, dt_s, row_[6], row_[7], row_[4]);
      if (stepped_state == RtState::kArming)
        arming(now_s);
      else if (running)
        drive(now_s, stepped_state, out.tau_l_nm, out.tau_r_nm, st, out.final);
    }
  }
  const double busy_us = io_ != nullptr ? (mono_now_s() - t_start) * 1e6 : 0.0;
  busy_sum_s_ += busy_us * 1e-6;
  if (busy_us > busy_max_us_) busy_max_us_ = busy_us;
  write_ring(now_s, busy_us);
  publish(now_s);
}

void RtLoop::write_ring(double now_s, double busy_us) {
  (void)now_s;
  double* row = ring_.get() +
                static_cast<std::size_t>(ring_written_.load(std::memory_order_relaxed) %
                                         static_cast<std::uint64_t>(ring_n_)) *
                    kRtRowWidth;
  std::memcpy(row, row_, sizeof row_);
  row[0] = now_s;
  // "tau": what went out this period (0 when nothing did)
  row[22] = out_count_ > 0 || io_ != nullptr ? tau_l_ : 0.0;
  row[23] = out_count_ > 0 || io_ != nullptr ? tau_r_ : 0.0;
  if (law_zeroed_) row[20] = row[21] = 0.0;
  row[28] = limited_shown_;  // as status shows it: the last driven period's
  double* x = row + kCycleWidth;
  int i = 0;
  x[i++] = static_cast<double>(state_);
  x[i++] = static_cast<double>(mode_);
  x[i++] = static_cast<double>(index_);
  x[i++] = v_cmd_;
  x[i++] = w_cmd_;
  x[i++] = last_imu_age_;
  x[i++] = imu_degraded_ ? 1.0 : 0.0;
  x[i++] = rd_[0].hb_age_s;
  x[i++] = rd_[1].hb_age_s;
  x[i++] = rd_[0].enc_age_s;
  x[i++] = rd_[1].enc_age_s;
  x[i++] = static_cast<double>(overrun_streak_);
  x[i++] = static_cast<double>(overruns_);
  x[i++] = static_cast<double>(send_errors_);
  x[i++] = timed_out_ ? 1.0 : 0.0;
  x[i++] = max_pose_error_m_;
  x[i++] = static_cast<double>(slide_cycles_);
  {
    const Estimator& e = cycle_.estimator();
    std::lock_guard<std::mutex> lock(e.mutex());
    x[i++] = static_cast<double>(e.gated_in_row());
  }
  x[i++] = static_cast<double>(relocs_seen_);
  x[i++] = cycle_.tau_max_nm();
  x[i++] = static_cast<double>(fault_code_);
  x[i++] = static_cast<double>(cycles_);
  x[i++] = busy_us;
  x[i++] = out_count_ > 0 ? 1.0 : 0.0;
  ring_written_.fetch_add(1, std::memory_order_release);
}

void RtLoop::step_once(double now_s, bool on_time, double late_s) {
  const bool late = late_s > 0.0;
  period(now_s, p_.period_s, on_time && !late, p_.period_s + (late ? late_s : 0.0));
}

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

bool RtLoop::timer_stats(TimerStats& out) const {
  if (!timer_) return false;
  out = timer_->stats();
  return true;
}

void RtLoop::reset_timer_stats() {
  if (timer_) timer_->reset_stats();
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
    const bool on_time = timer_->wait();
    const double now = mono_now_s();
    const double interval = now - last;
    last = now;
    // integrate over the real interval, bounded as the Python loop bounds it
    double dt = interval;
    if (dt < 0.5 * p_.period_s) dt = 0.5 * p_.period_s;
    if (dt > 10.0 * p_.period_s) dt = 10.0 * p_.period_s;
    period(now, dt, on_time, interval);
  }
  // leaving: nothing stays commanded
  if (driving()) {
    state_ = RtState::kIdle;
    zero_and_idle(mono_now_s());
  }
}

}  // namespace slipd
