// The module: its constants, the bindings by topic (bindings.hpp) in
// dependency order, and the drive link and the real-time loop.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cerrno>
#include <cstring>
#include <memory>
#include <string>

#include "bindings.hpp"
#include "common.hpp"
#include "slipd/drive_link.hpp"
#include "slipd/frame_io.hpp"
#include "slipd/rt_loop.hpp"

namespace py = pybind11;
using namespace slipd;
using namespace slipd::bindings;

namespace {

// The RtLoop and the Python objects it refers to (kept alive while it runs).
struct PyRtLoop {
  py::object cycle, link, io;
  std::unique_ptr<RtLoop> loop;
};


// A frame tuple (arbitration_id, data, extended, remote, error) as a CanFrame.
CanFrame frame_from(std::uint32_t id, const py::bytes& data, bool extended, bool remote,
                    bool error) {
  CanFrame f;
  char* p = nullptr;
  Py_ssize_t len = 0;
  PyBytes_AsStringAndSize(data.ptr(), &p, &len);
  if (len < 0 || len > 8) throw py::value_error("frame data is 0-8 bytes");
  f.id = id;
  f.extended = extended;
  f.remote = remote;
  f.error = error;
  f.dlc = static_cast<std::uint8_t>(len);
  if (p != nullptr) std::memcpy(f.data, p, static_cast<std::size_t>(len));
  return f;
}

// The columns of OdriveLink.read's (2, FEEDBACK_WIDTH) row, in order.
const char* const kFeedbackColumns[] = {
    "position_m", "rim_mps", "torque_estimate_nm", "axis_state", "axis_error",
    "procedure_result", "trajectory_done", "active_errors", "disarm_reason", "hb_at_s",
    "enc_at_s", "err_at_s", "torques_at_s", "hb_age_s", "enc_age_s", "pos_rev", "vel_rev_s",
    "torque_target_motor_nm", "torque_estimate_motor_nm"};
constexpr int kFeedbackWidth = sizeof kFeedbackColumns / sizeof kFeedbackColumns[0];

void feedback_row(const WheelFeedback& f, double* r) {
  const double v[kFeedbackWidth] = {
      f.position_m, f.rim_mps, f.torque_estimate_nm, double(f.axis_state), double(f.axis_error),
      double(f.procedure_result), f.trajectory_done ? 1.0 : 0.0, double(f.active_errors),
      double(f.disarm_reason), f.hb_at_s, f.enc_at_s, f.err_at_s, f.torques_at_s, f.hb_age_s,
      f.enc_age_s, f.pos_rev, f.vel_rev_s, f.torque_target_motor_nm, f.torque_estimate_motor_nm};
  std::memcpy(r, v, sizeof v);
}

WheelScale scale_from(const py::tuple& t) {
  if (t.size() != 3) throw py::value_error("a wheel scale is (direction, gear_ratio, wheel_radius_m)");
  WheelScale s;
  s.direction = t[0].cast<int>();
  s.gear_ratio = t[1].cast<double>();
  s.wheel_radius_m = t[2].cast<double>();
  if (!s.valid())
    throw py::value_error("wheel scale needs direction +1/-1, finite gear_ratio > 0 and "
                          "wheel_radius_m > 0");
  return s;
}

}  // namespace

PYBIND11_MODULE(slipd_core, m) {
  m.doc() =
      "slipd control core (C++17/Eigen): controller, plants, sensors, simulator, timer, governor";
  m.attr("__version__") = SLIPD_VERSION;

  bind_controller(m);
  bind_estimation(m);
  bind_governor(m);
  bind_timer(m);
  bind_cycle(m);
  bind_sim(m);
  bind_io(m);

  // -- the drives' hardware boundary and the IMU stream ------------------------
  {
    py::list cols;
    for (const char* c : kFeedbackColumns) cols.append(c);
    m.attr("FEEDBACK_COLUMNS") = py::tuple(cols);
    m.attr("FEEDBACK_WIDTH") = kFeedbackWidth;
  }
  py::class_<OdriveLink>(m, "OdriveLink",
                         "Two ODrive axes (CAN Simple 0.6) as one hardware boundary: cyclic\n"
                         "frames (heartbeat, encoder estimates, Get_Error, Get_Torques) kept in\n"
                         "C++, feedback in SI units at the wheel, wheel torques encoded as\n"
                         "Set_Input_Torque; every other frame queued for the supervisor")
      .def(py::init([](int left_node, int right_node, py::tuple left, py::tuple right) {
             if (left_node < 0 || left_node > 0x3F || right_node < 0 || right_node > 0x3F)
               throw py::value_error("node ids are 0-63");
             if (left_node == right_node)
               throw py::value_error("the two wheels need two ODrive nodes");
             return new OdriveLink(left_node, right_node, scale_from(left), scale_from(right));
           }),
           py::arg("left_node"), py::arg("right_node"), py::arg("left_scale"),
           py::arg("right_scale"),
           "Scales are (direction, gear_ratio, wheel_radius_m) per wheel.")
      .def("drain",
           [](OdriveLink& link, FrameIo& io, double now_s, int max_frames) {
             if (max_frames < 1 || max_frames > FrameIo::kMaxBatch)
               throw py::value_error("max_frames is 1-64");
             int n;
             {
               py::gil_scoped_release nogil;
               n = io.drain(max_frames);
             }
             if (n < 0) {
               errno = -n;
               PyErr_SetFromErrno(PyExc_OSError);
               throw py::error_already_set();
             }
             // with the GIL held: a Python reader of the link sees whole updates
             const CanFrame* f = io.frames();
             for (int k = 0; k < n; ++k) link.feed(f[k], now_s);
             return n;
           },
           py::arg("io"), py::arg("now_s"), py::arg("max_frames") = FrameIo::kMaxBatch,
           "Receive what io holds now (one recvmmsg): cyclic frames kept, the rest\n"
           "queued (take_frames). Returns frames received; OSError if the receive failed.")
      .def("consume",
           [](OdriveLink& link, std::uint32_t id, py::bytes data, bool extended, bool remote,
              bool error, double now_s) {
             return link.consume(frame_from(id, data, extended, remote, error), now_s);
           },
           py::arg("arbitration_id"), py::arg("data"), py::arg("extended"), py::arg("remote"),
           py::arg("error"), py::arg("now_s"),
           "One frame received elsewhere (a bus without a descriptor): True if it was\n"
           "cyclic feedback of these axes (kept, or counted as malformed and dropped).")
      .def("feed",
           [](OdriveLink& link, std::uint32_t id, py::bytes data, bool extended, bool remote,
              bool error, double now_s) {
             link.feed(frame_from(id, data, extended, remote, error), now_s);
           },
           py::arg("arbitration_id"), py::arg("data"), py::arg("extended"), py::arg("remote"),
           py::arg("error"), py::arg("now_s"),
           "As drain() does with each frame: cyclic feedback kept, the rest queued.")
      .def("read",
           [](const OdriveLink& link, double now_s, py::array_t<double> out) {
             if (out.ndim() != 2 || out.shape(0) != 2 || out.shape(1) != kFeedbackWidth ||
                 !(out.flags() & py::array::c_style))
               throw py::value_error("out must be a C-contiguous (2, FEEDBACK_WIDTH) float64 array");
             WheelFeedback fb[2];
             link.read(now_s, fb);
             double* r = out.mutable_data();
             feedback_row(fb[0], r);
             feedback_row(fb[1], r + kFeedbackWidth);
           },
           py::arg("now_s"), py::arg("out"),
           "Both wheels' feedback as of now_s into out (FEEDBACK_COLUMNS).")
      .def("write",
           [](OdriveLink& link, FrameIo& io, double left_nm, double right_nm, double ts) {
             int n;
             {
               py::gil_scoped_release nogil;
               n = link.write(io, left_nm, right_nm, ts);
             }
             if (n == -1)
               throw py::value_error("wheel torque not sendable (not finite or beyond float32)");
             if (n < -1) {
               errno = -(n + 1);
               PyErr_SetFromErrno(PyExc_OSError);
               throw py::error_already_set();
             }
             return n;
           },
           py::arg("io"), py::arg("left_wheel_nm"), py::arg("right_wheel_nm"),
           py::arg("timestamp_s") = 0.0,
           "Both wheels' Set_Input_Torque in one sendmmsg; returns frames sent (fewer: the\n"
           "socket buffer is full). ValueError for a torque no frame can carry.")
      .def("torque_frames",
           [](OdriveLink& link, double left_nm, double right_nm) {
             CanFrame out[2];
             if (link.encode_torque(left_nm, right_nm, out, 2) != 2)
               throw py::value_error("wheel torque not sendable (not finite or beyond float32)");
             py::list l;
             for (const CanFrame& f : out)
               l.append(py::make_tuple(f.id, py::bytes(reinterpret_cast<const char*>(f.data), f.dlc)));
             return l;
           },
           py::arg("left_wheel_nm"), py::arg("right_wheel_nm"),
           "The two Set_Input_Torque frames (arbitration_id, data) for these wheel torques\n"
           "(for a bus without a descriptor).")
      .def("take_frames",
           [](OdriveLink& link, int max_frames) {
             py::list out;
             TimedFrame t;
             for (int k = 0; k < max_frames && link.queue().pop(t); ++k) {
               const CanFrame& f = t.frame;
               out.append(py::make_tuple(
                   f.id, py::bytes(reinterpret_cast<const char*>(f.data), f.remote ? 0 : f.dlc),
                   f.extended, f.remote, f.error, t.at_s));
             }
             return out;
           },
           py::arg("max_frames") = FrameQueue::kCapacity,
           "The queued non-cyclic frames, oldest first, as (arbitration_id, data, extended,\n"
           "remote, error, received_at_s).")
      .def("reset", &OdriveLink::reset, "Forget every frame received.")
      .def("scale",
           [](const OdriveLink& link, int wheel) {
             if (wheel != 0 && wheel != 1) throw py::value_error("wheel is 0 (left) or 1 (right)");
             const WheelScale& s = link.scale(wheel);
             return py::make_tuple(s.direction, s.gear_ratio, s.wheel_radius_m);
           },
           py::arg("wheel"))
      .def_property_readonly("nodes", [](const OdriveLink& l) { return py::make_tuple(l.node(0), l.node(1)); })
      .def_property_readonly("queued", [](OdriveLink& l) { return l.queue().size(); })
      .def_property_readonly("queue_dropped", [](OdriveLink& l) { return l.queue().dropped(); })
      .def_property_readonly("last_motor_torque_nm",
                             [](const OdriveLink& l) {
                               return py::make_tuple(l.last_motor_torque_nm(0), l.last_motor_torque_nm(1));
                             })
      .def_property_readonly("cyclic_frames", &OdriveLink::cyclic_frames)
      .def_property_readonly("malformed_frames", &OdriveLink::malformed_frames)
      .def_property_readonly("last_malformed_cmd", &OdriveLink::last_malformed_cmd);


  // -- the real-time loop (its own tests only: not yet in the daemon's path) ----
  py::class_<RtLoopParams>(m, "RtLoopParams", "RtLoop settings (SI units)")
      .def(py::init<>())
      .def_readwrite("period_s", &RtLoopParams::period_s)
      .def_readwrite("spin_s", &RtLoopParams::spin_s)
      .def_readwrite("realtime_priority", &RtLoopParams::realtime_priority)
      .def_readwrite("cpu_mask", &RtLoopParams::cpu_mask)
      .def_readwrite("lock_memory", &RtLoopParams::lock_memory)
      .def_readwrite("supervisor_timeout_s", &RtLoopParams::supervisor_timeout_s)
      .def_readwrite("heartbeat_timeout_s", &RtLoopParams::heartbeat_timeout_s)
      .def_readwrite("encoder_timeout_s", &RtLoopParams::encoder_timeout_s)
      .def_readwrite("imu_stale_timeout_s", &RtLoopParams::imu_stale_timeout_s)
      .def_readwrite("closed_loop_state", &RtLoopParams::closed_loop_state)
      .def_readwrite("accel_mps2", &RtLoopParams::accel_mps2)
      .def_readwrite("brake_decel_mps2", &RtLoopParams::brake_decel_mps2)
      .def_readwrite("yaw_accel_radps2", &RtLoopParams::yaw_accel_radps2)
      .def_readwrite("stop_max_s", &RtLoopParams::stop_max_s)
      .def_readwrite("at_rest_mps", &RtLoopParams::at_rest_mps);
  {
    py::dict codes;
    const char* names[] = {"STARTED", "STOPPED", "HEARTBEAT_STALE", "ENCODER_STALE",
                           "NONFINITE", "DRIVE_ERROR", "LEFT_CLOSED_LOOP", "SUPERVISOR_LOST",
                           "OPERATOR_STOP", "ESTOP", "CYCLE_REFUSED", "SEND_FAILED", "RESET",
                           "TRACKING_ERROR"};
    for (int k = 0; k < 14; ++k) codes[names[k]] = k;
    m.attr("RT_EVENTS") = codes;
    m.attr("RT_STATES") = py::make_tuple("IDLE", "RUNNING", "STOPPING", "FAULT");
    m.attr("RT_ROW_WIDTH") = kRtRowWidth;
  }
  py::class_<PyRtLoop>(m, "RtLoop",
                       "The control period in a C++ thread of its own (or stepped with\n"
                       "step_once in lockstep): link read, input checks, Cycle.step, link\n"
                       "write, a ring row; mailboxes for commands, events and state")
      .def(py::init([](py::object cycle, py::object link, py::object io, int imu_fd,
                       const RtLoopParams& p, int ring_rows) {
             const Check c = validate_rt_loop_params(p);
             if (!c.ok) raise_check("RtLoopParams", c);
             if (ring_rows < 2 || ring_rows > 1 << 22) throw py::value_error("ring_rows is 2-4194304");
             auto& pc = cycle.cast<PyCycle&>();
             auto& l = link.cast<OdriveLink&>();
             FrameIo* fio = io.is_none() ? nullptr : &io.cast<FrameIo&>();
             if (std::fabs(pc.cycle->params().nominal_dt_s - p.period_s) > 1e-12)
               throw py::value_error("the Cycle's nominal_dt_s must be the loop's period_s");
             auto* r = new PyRtLoop{cycle, link, io, nullptr};
             r->loop.reset(new RtLoop(*pc.cycle, l, fio, imu_fd, p, ring_rows));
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
      .def("step_once",
           [](PyRtLoop& r, double now_s) {
             if (r.loop->running()) throw py::value_error("step_once while the thread runs");
             py::gil_scoped_release nogil;
             r.loop->step_once(now_s);
           },
           py::arg("now_s"), "One period at now_s (lockstep).")
      .def("command",
           [](PyRtLoop& r, const std::string& kind, double v, double w) {
             RtCommand c;
             if (kind == "velocity") c.kind = RtCommandKind::kVelocity;
             else if (kind == "run") c.kind = RtCommandKind::kRun;
             else if (kind == "stop") c.kind = RtCommandKind::kStop;
             else if (kind == "estop") c.kind = RtCommandKind::kEstop;
             else if (kind == "reset") c.kind = RtCommandKind::kReset;
             else throw py::value_error("command is velocity, run, stop, estop or reset: " + kind);
             if (!std::isfinite(v) || !std::isfinite(w)) throw py::value_error("v and w must be finite");
             c.v_mps = v;
             c.w_radps = w;
             return r.loop->command(c);
           },
           py::arg("kind"), py::arg("v_mps") = 0.0, py::arg("w_radps") = 0.0,
           "Queue a command (False: the mailbox is full).")
      .def("beat", [](PyRtLoop& r, double now_s) { r.loop->beat(now_s); }, py::arg("now_s"),
           "The supervisor is alive at now_s (time.monotonic, or the lockstep clock).")
      .def("events",
           [](PyRtLoop& r) {
             py::list out;
             RtEvent e;
             while (r.loop->pop_event(e))
               out.append(py::make_tuple(e.t_s, static_cast<int>(e.code), static_cast<int>(e.wheel), e.value));
             return out;
           },
           "Events since the last call: (t_s, RT_EVENTS code, wheel or -1, value).")
      .def("snapshot",
           [](const PyRtLoop& r) {
             const RtSnapshot s = r.loop->snapshot();
             py::dict d;
             d["t_s"] = s.t_s;
             d["state"] = static_cast<int>(s.state);
             d["cycles"] = s.cycles;
             d["overruns"] = s.overruns;
             d["ring_rows"] = s.ring_rows;
             d["events_dropped"] = s.events_dropped;
             d["tau_nm"] = py::make_tuple(s.tau_l_nm, s.tau_r_nm);
             d["ref"] = py::make_tuple(s.v_ref_mps, s.w_ref_radps);
             d["last_beat_s"] = s.last_beat_s;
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
           "Without io: the torque frames the last period encoded, to send.")
      .def("feed_imu",
           [](PyRtLoop& r, py::bytes data, double now_s) {
             if (r.loop->running()) throw py::value_error("feed_imu while the thread runs");
             char* p = nullptr;
             Py_ssize_t len = 0;
             PyBytes_AsStringAndSize(data.ptr(), &p, &len);
             return r.loop->imu().feed(reinterpret_cast<const std::uint8_t*>(p), static_cast<std::size_t>(len), now_s);
           },
           py::arg("data"), py::arg("now_s"), "Lockstep: IMU bytes read at now_s.");
}
