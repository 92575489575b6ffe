// Bindings of slipd::RtLoop (the control period in a C++ thread, or stepped
// in lockstep): NumPy in and out, one-line ValueErrors for bad input, the
// Python objects the loop refers to kept alive while it may use them.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <fcntl.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "slipd/rt_loop.hpp"

namespace py = pybind11;
using namespace slipd;

slipd::Cycle& cycle_of(const py::handle& cycle);

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

[[noreturn]] void raise_params(const Check& c) {
  std::ostringstream os;
  os << "invalid RtLoopParams " << c.name << "=" << c.value << ": " << c.reason;
  throw py::value_error(os.str());
}

// The RtLoop and the Python objects it refers to: the cycle, link and io
// for its lifetime; each plan's arrays or governor from its handover until
// a later plan is in use.
struct PyRtLoop {
  py::object cycle, link, io;
  std::unique_ptr<RtLoop> loop;
  std::vector<std::pair<std::uint64_t, py::object>> held;
  std::uint64_t next_seq = 1;

  std::uint64_t hold(py::object obj) {
    const std::uint64_t in_use = loop->plan_seq_in_use();
    std::vector<std::pair<std::uint64_t, py::object>> keep;
    for (auto& h : held)
      if (h.first >= in_use) keep.push_back(std::move(h));
    held.swap(keep);
    const std::uint64_t seq = next_seq++;
    held.emplace_back(seq, std::move(obj));
    return seq;
  }
  double now_or(double t_s) const { return std::isfinite(t_s) ? t_s : loop->snapshot().t_s; }
};

Array finite_array(const py::handle& obj, const char* name) {
  Array a = Array::ensure(obj);
  if (!a) throw py::value_error(std::string(name) + " must be an array of numbers");
  const double* p = a.data();
  for (py::ssize_t i = 0; i < a.size(); ++i)
    if (!std::isfinite(p[i])) throw py::value_error(std::string(name) + " must be finite");
  return a;
}

Array grid_array(const py::handle& obj, const char* name) {
  Array g = finite_array(obj, name);
  if (g.ndim() != 2 || g.shape(1) != 7 || g.shape(0) < 1 || g.shape(0) > (1 << 30))
    throw py::value_error(std::string(name) +
                          " must have shape (N, 7): x, y, theta, v, w, dv, dw per period");
  return g;
}

py::dict event_dict(const RtEvent& e) {
  py::dict d;
  d["t_s"] = e.t_s;
  d["code"] = static_cast<int>(e.code);
  d["fault"] = static_cast<int>(e.fault);
  d["category"] = static_cast<int>(e.category);
  d["wheel"] = static_cast<int>(e.wheel);
  d["detail"] = static_cast<int>(e.detail);
  d["reference"] = static_cast<int>(e.reference);
  d["value"] = e.value;
  d["value2"] = e.value2;
  d["x_m"] = e.x_m;
  d["y_m"] = e.y_m;
  return d;
}

bool push(PyRtLoop& r, RtCommand c) { return r.loop->command(c); }

}  // namespace

void bind_rt_loop(py::module_& m) {
  py::class_<RtLoopParams>(m, "RtLoopParams",
                           "RtLoop settings (SI units; slipd.rt_loop.rt_loop_params builds them\n"
                           "from a Config)")
      .def(py::init<>())
      .def_readwrite("period_s", &RtLoopParams::period_s)
      .def_readwrite("spin_s", &RtLoopParams::spin_s)
      .def_readwrite("realtime_priority", &RtLoopParams::realtime_priority)
      .def_readwrite("cpu_mask", &RtLoopParams::cpu_mask)
      .def_readwrite("lock_memory", &RtLoopParams::lock_memory)
      .def_readwrite("supervisor_timeout_s", &RtLoopParams::supervisor_timeout_s)
      .def_readwrite("heartbeat_timeout_s", &RtLoopParams::heartbeat_timeout_s)
      .def_readwrite("encoder_timeout_s", &RtLoopParams::encoder_timeout_s)
      .def_readwrite("closed_loop_state", &RtLoopParams::closed_loop_state)
      .def_readwrite("arm_settle_s", &RtLoopParams::arm_settle_s)
      .def_readwrite("arm_timeout_s", &RtLoopParams::arm_timeout_s)
      .def_readwrite("send_error_streak_limit", &RtLoopParams::send_error_streak_limit)
      .def_readwrite("imu_stale_timeout_s", &RtLoopParams::imu_stale_timeout_s)
      .def_readwrite("imu_fault_on_stale", &RtLoopParams::imu_fault_on_stale)
      .def_readwrite("fix_timeout_s", &RtLoopParams::fix_timeout_s)
      .def_readwrite("fix_max_age_s", &RtLoopParams::fix_max_age_s)
      .def_readwrite("overrun_streak_limit", &RtLoopParams::overrun_streak_limit)
      .def_readwrite("stall_fault_s", &RtLoopParams::stall_fault_s)
      .def_readwrite("a_max_mps2", &RtLoopParams::a_max_mps2)
      .def_readwrite("d_max_mps2", &RtLoopParams::d_max_mps2)
      .def_readwrite("dw_max_radps2", &RtLoopParams::dw_max_radps2)
      .def_readwrite("at_rest_mps", &RtLoopParams::at_rest_mps)
      .def_readwrite("stop_settle_s", &RtLoopParams::stop_settle_s)
      .def_readwrite("stop_body_speed_max_mps", &RtLoopParams::stop_body_speed_max_mps)
      .def_readwrite("max_settle_s", &RtLoopParams::max_settle_s)
      .def_readwrite("leave_place_m", &RtLoopParams::leave_place_m)
      .def_readwrite("leave_place_rad", &RtLoopParams::leave_place_rad)
      .def_readwrite("track_m", &RtLoopParams::track_m)
      .def_readwrite("governor_enabled", &RtLoopParams::governor_enabled)
      .def_readwrite("brake_margin", &RtLoopParams::brake_margin)
      .def_readwrite("driven_load_share", &RtLoopParams::driven_load_share)
      .def_readwrite("decel_min_mps2", &RtLoopParams::decel_min_mps2)
      .def_readwrite("decel_max_mps2", &RtLoopParams::decel_max_mps2)
      .def_readwrite("max_duration_s", &RtLoopParams::max_duration_s)
      .def_readwrite("divergence_m", &RtLoopParams::divergence_m)
      .def_readwrite("operator_coasts", &RtLoopParams::operator_coasts)
      .def_readwrite("category_imu", &RtLoopParams::category_imu)
      .def_readwrite("category_fixes", &RtLoopParams::category_fixes)
      .def_readwrite("category_tracking", &RtLoopParams::category_tracking)
      .def_readwrite("category_weights", &RtLoopParams::category_weights)
      .def_readwrite("category_overrun", &RtLoopParams::category_overrun);
  {
    py::dict codes;
    const char* names[] = {"ARMING", "RUNNING", "FAULT", "STOP_BEGUN", "STOP_ENDED",
                           "ESTOP", "RESET", "IDLE", "RELOCALISED"};
    for (int k = 0; k < 9; ++k) codes[names[k]] = k;
    m.attr("RT_EVENTS") = codes;
    m.attr("RT_STATES") = py::make_tuple("idle", "arming", "running", "stopping", "fault",
                                         "estop", "fault_stop");
    m.attr("RT_STOP_KINDS") = py::make_tuple("operator", "fault", "end of path",
                                             "supervisor lost", "coast");
    m.attr("RT_STOP_REFERENCES") = py::make_tuple("velocity generator", "governor",
                                                  "stop plan", "path brake", "none");
    m.attr("RT_STOP_OUTCOMES") = py::make_tuple(
        "at rest", "not at rest within stop.max_duration_s", "escalated", "interrupted",
        "reference at rest, robot not within the settle time", "localisation lost",
        "stop.operator = 0: drives idled at once", "at rest (coasted)");
    py::tuple extra(kRtExtraWidth);
    for (int k = 0; k < kRtExtraWidth; ++k) extra[k] = kRtExtraColumns[k];
    m.attr("RT_EXTRA_COLUMNS") = extra;
    m.attr("RT_ROW_WIDTH") = kRtRowWidth;
  }
  py::class_<PyRtLoop>(m, "RtLoop",
                       "The control period in a C++ thread of its own (or stepped with\n"
                       "step_once in lockstep): link read, the loop's judgements, the\n"
                       "reference, Cycle.step, link write, a ring row; mailboxes for\n"
                       "commands, plans, events and state")
      .def(py::init([](py::object cycle, py::object link, py::object io, int imu_fd,
                       const RtLoopParams& p, int ring_rows) {
             const Check c = validate_rt_loop_params(p);
             if (!c.ok) raise_params(c);
             if (ring_rows < 2 || ring_rows > 1 << 22) throw py::value_error("ring_rows is 2-4194304");
             Cycle& cy = cycle_of(cycle);
             auto& l = link.cast<OdriveLink&>();
             FrameIo* fio = io.is_none() ? nullptr : &io.cast<FrameIo&>();
             if (std::fabs(cy.params().nominal_dt_s - p.period_s) > 1e-12)
               throw py::value_error("the Cycle's nominal_dt_s must be the loop's period_s");
             auto* r = new PyRtLoop{cycle, link, io, nullptr, {}, 1};
             r->loop.reset(new RtLoop(cy, l, fio, imu_fd, p, ring_rows));
             return r;
           }),
           py::arg("cycle"), py::arg("link"), py::arg("io") = py::none(), py::arg("imu_fd") = -1,
           py::arg("params") = RtLoopParams{}, py::arg("ring_rows") = 4096)
      .def("start",
           [](PyRtLoop& r) {
             py::gil_scoped_release nogil;
             r.loop->start();
           },
           "Start the thread (returns once it runs).")
      .def("stop",
           [](PyRtLoop& r) {
             py::gil_scoped_release nogil;
             r.loop->stop();
           },
           "Stop and join the thread (torque zero if it was driving).")
      .def_property_readonly("running", [](const PyRtLoop& r) { return r.loop->running(); })
      .def_property_readonly("denied", [](const PyRtLoop& r) { return r.loop->denied(); },
                             "Real-time settings not granted: bit 0 SCHED_FIFO, 1 affinity, 2 mlockall.")
      .def("timer_stats",
           [](const PyRtLoop& r) {
             TimerStats st;
             if (!r.loop->timer_stats(st)) throw py::value_error("timer_stats before start()");
             return st;
           },
           "The thread's deadline timer: TimerStats since start() or reset_timer_stats().")
      .def("reset_timer_stats", [](PyRtLoop& r) { r.loop->reset_timer_stats(); },
           "Restart the timer's statistics (a measurement window).")
      .def("step_once",
           [](PyRtLoop& r, double now_s, bool on_time, double late_s) {
             if (r.loop->running()) throw py::value_error("step_once while the thread runs");
             if (!std::isfinite(now_s)) throw py::value_error("now_s must be finite");
             py::gil_scoped_release nogil;
             r.loop->step_once(now_s, on_time, late_s);
           },
           py::arg("now_s"), py::arg("on_time") = true, py::arg("late_s") = 0.0,
           "One period at now_s (lockstep); on_time=False: a missed deadline, late_s: a stall.")
      .def("command",
           [](PyRtLoop& r, const std::string& kind, double v, double w, double timeout_s,
              double t_s) {
             RtCommand c;
             if (kind == "velocity") c.kind = RtCommandKind::kVelocity;
             else if (kind == "arm") c.kind = RtCommandKind::kArm;
             else if (kind == "stop") c.kind = RtCommandKind::kStop;
             else if (kind == "estop") c.kind = RtCommandKind::kEstop;
             else if (kind == "reset") c.kind = RtCommandKind::kReset;
             else throw py::value_error("command is velocity, arm, stop, estop or reset: " + kind);
             if (!std::isfinite(v) || !std::isfinite(w)) throw py::value_error("v and w must be finite");
             if (!(std::isfinite(timeout_s) && timeout_s >= 0.0))
               throw py::value_error("timeout_s must be finite and >= 0 (0: none)");
             c.v_mps = v;
             c.w_radps = w;
             c.timeout_s = timeout_s;
             c.t_s = r.now_or(t_s);
             return push(r, c);
           },
           py::arg("kind"), py::arg("v_mps") = 0.0, py::arg("w_radps") = 0.0,
           py::arg("timeout_s") = 0.0, py::arg("t_s") = std::nan(""),
           "Queue a command (False: the mailbox is full). t_s: when it was given, on the\n"
           "loop's clock (default: the last period's time).")
      .def("set_plan",
           [](PyRtLoop& r, const py::object& grid, const py::object& s_m) {
             Array g = grid_array(grid, "grid");
             Array s = finite_array(s_m, "s_m");
             const py::ssize_t n = g.shape(0);
             if (n < 2) throw py::value_error("grid needs at least 2 rows");
             if (s.ndim() != 1 || s.shape(0) != n)
               throw py::value_error("s_m must have one arc length per grid row");
             for (py::ssize_t i = 1; i < n; ++i)
               if (s.data()[i] < s.data()[i - 1])
                 throw py::value_error("s_m must not decrease");
             RtCommand c;
             c.kind = RtCommandKind::kPlan;
             c.grid = g.data();
             c.s_m = s.data();
             c.rows = static_cast<int>(n);
             c.seq = r.hold(py::make_tuple(g, s));
             return push(r, c);
           },
           py::arg("grid"), py::arg("s_m"),
           "An ungoverned plan: its reference grid (N, 7) on the loop's period and the\n"
           "path arc length per row (N,), taken at the next period boundary.")
      .def("set_governed_plan",
           [](PyRtLoop& r, const py::object& governor, double decel_mps2) {
             Governor& g = governor.cast<Governor&>();
             if (!(std::isfinite(decel_mps2) && decel_mps2 > 0.0))
               throw py::value_error("decel_mps2 must be finite and > 0");
             RtCommand c;
             c.kind = RtCommandKind::kPlan;
             c.governor = &g;
             c.decel_mps2 = decel_mps2;
             c.seq = r.hold(governor);
             return push(r, c);
           },
           py::arg("governor"), py::arg("decel_mps2"),
           "A governed plan: its slipd_core.Governor (the loop updates it from then on) and the\n"
           "plan's deceleration limit an operator stop brakes at.")
      .def("stop_plan",
           [](PyRtLoop& r, const py::object& grid, int start_index) {
             Array g = grid_array(grid, "grid");
             if (start_index < 0) throw py::value_error("start_index must be >= 0");
             RtCommand c;
             c.kind = RtCommandKind::kStopPlan;
             c.grid = g.data();
             c.rows = static_cast<int>(g.shape(0));
             c.start_index = start_index;
             c.seq = r.hold(g);
             return push(r, c);
           },
           py::arg("grid"), py::arg("start_index"),
           "An operator stop's deceleration grid for an ungoverned plan, followed from\n"
           "plan row start_index on.")
      .def("fault",
           [](PyRtLoop& r, int code, double value) {
             if (code < 1 || code > 99) throw py::value_error("code must be a FaultCode (1-99)");
             RtCommand c;
             c.kind = RtCommandKind::kFault;
             c.fault_code = code;
             c.value = value;
             return push(r, c);
           },
           py::arg("code"), py::arg("value") = 0.0,
           "A fault the supervisor judged (health): its [stop] category applies.")
      .def("tau_scale",
           [](PyRtLoop& r, double factor) {
             if (!(std::isfinite(factor) && factor >= 0.0 && factor <= 1.0))
               throw py::value_error("factor must be in [0, 1]");
             RtCommand c;
             c.kind = RtCommandKind::kTauScale;
             c.value = factor;
             return push(r, c);
           },
           py::arg("factor"), "The health derate: tau_max = configured * max(factor, 1e-3).")
      .def("tau_max",
           [](PyRtLoop& r, double tau_max_nm) {
             if (!(std::isfinite(tau_max_nm) && tau_max_nm > 0.0))
               throw py::value_error("tau_max_nm must be finite and > 0");
             RtCommand c;
             c.kind = RtCommandKind::kTauMax;
             c.value = tau_max_nm;
             return push(r, c);
           },
           py::arg("tau_max_nm"),
           "The base torque limit [N m] (set_gains' tau_max), taken at the next period\n"
           "boundary; the health derate applies to it.")
      .def("imu_fd",
           [](PyRtLoop& r, int fd) {
             if (fd < -1) throw py::value_error("fd must be a descriptor or -1 (no IMU)");
             if (fd >= 0) {
               const int fl = ::fcntl(fd, F_GETFL);
               if (fl < 0) throw py::value_error("fd " + std::to_string(fd) + " is not open");
               if (!(fl & O_NONBLOCK))
                 throw py::value_error("fd " + std::to_string(fd) +
                                       " must be non-blocking (O_NONBLOCK): the period reads it");
             }
             RtCommand c;
             c.kind = RtCommandKind::kImuFd;
             c.fd = fd;
             return push(r, c);
           },
           py::arg("fd"),
           "The IMU's descriptor after the supervisor reconnected it (-1: none), taken at\n"
           "the next period boundary: the old one is never read again once snapshot()'s\n"
           "imu_fd is the new one (close it then). Nothing of the new stream is used until\n"
           "its bytes come.")
      .def("beat", [](PyRtLoop& r, double now_s) { r.loop->beat(now_s); }, py::arg("now_s"),
           "The supervisor is alive at now_s (time.monotonic, or the lockstep clock).")
      .def("events",
           [](PyRtLoop& r) {
             py::list out;
             RtEvent e;
             while (r.loop->pop_event(e)) out.append(event_dict(e));
             return out;
           },
           "Events since the last call, as dicts (code: RT_EVENTS; fault: FaultCode; detail:\n"
           "RT_STOP_KINDS / RT_STOP_OUTCOMES index; reference: RT_STOP_REFERENCES index).")
      .def("snapshot",
           [](const PyRtLoop& r) {
             const RtSnapshot s = r.loop->snapshot();
             py::dict d;
             d["t_s"] = s.t_s;
             d["state"] = static_cast<int>(s.state);
             d["fault_code"] = s.fault_code;
             d["cycles"] = s.cycles;
             d["overruns"] = s.overruns;
             d["ring_rows"] = s.ring_rows;
             d["events_dropped"] = s.events_dropped;
             d["tau_nm"] = py::make_tuple(s.tau_l_nm, s.tau_r_nm);
             d["ref"] = py::make_tuple(s.v_ref_mps, s.w_ref_radps);
             d["last_beat_s"] = s.last_beat_s;
             d["tau_max_nm"] = s.tau_max_nm;
             d["index"] = s.index;
             d["plan_seq"] = s.plan_seq;
             d["busy_sum_s"] = s.busy_sum_s;
             d["busy_max_us"] = s.busy_max_us;
             d["moving_since_s"] = std::isnan(s.moving_since_s) ? py::object(py::none())
                                                                : py::object(py::float_(s.moving_since_s));
             d["place_offset_m"] = s.place_offset_m;
             d["place_turn_rad"] = s.place_turn_rad;
             d["imu_fd"] = s.imu_fd;
             return d;
           })
      .def("rows_since",
           [](const PyRtLoop& r, std::uint64_t cursor, int max_rows) {
             if (max_rows < 1) throw py::value_error("max_rows must be >= 1");
             py::array_t<double> out({max_rows, kRtRowWidth});
             std::uint64_t next = cursor;
             const int n = r.loop->rows_since(cursor, out.mutable_data(), max_rows, next);
             return py::make_tuple(out[py::slice(0, n, 1)], next);
           },
           py::arg("cursor"), py::arg("max_rows") = 4096,
           "(rows (n, RT_ROW_WIDTH), next cursor): the ring's rows after cursor.")
      .def("sent_frames",
           [](const PyRtLoop& r) {
             py::list l;
             const CanFrame* f = r.loop->sent_frames();
             for (int k = 0; k < r.loop->sent_count(); ++k)
               l.append(py::make_tuple(f[k].id, py::bytes(reinterpret_cast<const char*>(f[k].data), f[k].dlc)));
             return l;
           },
           "Without io: the torque frames the last period encoded, to send (none: it sent nothing).")
      .def("sent_torques",
           [](const PyRtLoop& r) -> py::object {
             if (r.loop->sent_count() <= 0) return py::none();
             return py::make_tuple(r.loop->sent_torque(0), r.loop->sent_torque(1));
           },
           "Without io: the wheel torques [N m] the last period sent, or None.")
      .def("floor_decel_mps2", [](const PyRtLoop& r) { return r.loop->floor_decel_mps2(); },
           "The deceleration the floor allows now [m/s^2].")
      .def_property_readonly("plan_seq_in_use",
                             [](const PyRtLoop& r) { return r.loop->plan_seq_in_use(); })
      .def("feed_imu",
           [](PyRtLoop& r, py::bytes data, double now_s) {
             if (r.loop->running()) throw py::value_error("feed_imu while the thread runs");
             char* p = nullptr;
             Py_ssize_t len = 0;
             PyBytes_AsStringAndSize(data.ptr(), &p, &len);
             return r.loop->feed_imu(reinterpret_cast<const std::uint8_t*>(p), static_cast<std::size_t>(len), now_s);
           },
           py::arg("data"), py::arg("now_s"), "Lockstep: IMU bytes read at now_s.")
      .def("imu_disconnected",
           [](PyRtLoop& r) {
             if (r.loop->running()) throw py::value_error("imu_disconnected while the thread runs");
             r.loop->imu_disconnected();
           },
           "Lockstep: the IMU disconnected (no IMU data until bytes come again).");
}
