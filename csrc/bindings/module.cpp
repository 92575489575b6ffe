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

void bind_drive_link(py::module_& m);  // drive_link.cpp

namespace {

// The RtLoop and the Python objects it refers to (kept alive while it runs).
struct PyRtLoop {
  py::object cycle, link, io;
  std::unique_ptr<RtLoop> loop;
};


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
  bind_drive_link(m);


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
