// The one bindings file: converts between NumPy and the core's fixed-size
// types, turns error codes into Python exceptions, releases the GIL around
// the work. No control logic lives here.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <arpa/inet.h>
#include <netinet/in.h>

#include <cstring>
#include <memory>
#include <sstream>
#include <string>

#include "slipd/controller.hpp"
#include "slipd/cycle.hpp"
#include "slipd/drive_link.hpp"
#include "slipd/estimator.hpp"
#include "slipd/frame_io.hpp"
#include "slipd/friction.hpp"
#include "slipd/governor.hpp"
#include "slipd/plant.hpp"
#include "slipd/sensors.hpp"
#include "slipd/sim.hpp"
#include "slipd/timer.hpp"
#include "slipd/traction.hpp"
#include "slipd/wit.hpp"

namespace py = pybind11;
using namespace slipd;

// Bindings of their own files (csrc/bindings/<topic>.cpp).
void bind_rt_loop(py::module_& m);
// The core Cycle of a _core.Cycle object (TypeError for anything else).
slipd::Cycle& cycle_of(const py::handle& cycle);

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

[[noreturn]] void raise_check(const char* what, const Check& c) {
  std::ostringstream os;
  os << "invalid " << what << " " << c.name << "=" << c.value << ": " << c.reason;
  throw py::value_error(os.str());
}

Array as_array(const py::handle& obj, const char* name) {
  Array a = Array::ensure(obj);
  if (!a) throw py::value_error(std::string(name) + " must be an array of numbers");
  return a;
}

// A 1-D array of exactly n numbers, copied into out.
void read_vector(const py::handle& obj, const char* name, int n, double* out) {
  Array a = as_array(obj, name);
  if (a.ndim() != 1 || a.shape(0) != n) {
    std::ostringstream os;
    os << name << " must have shape (" << n << ",), got (";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) os << (i ? ", " : "") << a.shape(i);
    os << ")";
    throw py::value_error(os.str());
  }
  for (int i = 0; i < n; ++i) out[i] = a.data()[i];
}

Vec2 vec2(const py::handle& o, const char* name) {
  Vec2 v;
  read_vector(o, name, 2, v.data());
  return v;
}

// Seven numbers from a list or tuple (fast path, no array), else any array-like.
void read_seq7(const py::handle& obj, double* out) {
  PyObject* o = obj.ptr();
  if ((PyList_Check(o) || PyTuple_Check(o)) && PySequence_Fast_GET_SIZE(o) == 7) {
    PyObject** items = PySequence_Fast_ITEMS(o);
    for (int i = 0; i < 7; ++i) {
      const double v = PyFloat_AsDouble(items[i]);
      if (v == -1.0 && PyErr_Occurred()) {
        PyErr_Clear();
        throw py::value_error("ref must be 7 numbers");
      }
      out[i] = v;
    }
    return;
  }
  read_vector(obj, "ref", 7, out);
}

void raise_status(StepStatus s) {
  switch (s) {
    case StepStatus::kOk:
      return;
    case StepStatus::kNonFiniteMeasurement:
      throw py::value_error("measurement contains NaN or infinite values; step not taken");
    case StepStatus::kNonFiniteReference:
      throw py::value_error("reference contains NaN or infinite values; step not taken");
    case StepStatus::kNonPositiveDt:
      throw py::value_error("dt must be finite and > 0 s; step not taken");
  }
}

ControllerKind parse_kind(const std::string& s) {
  if (s == "nn") return ControllerKind::kNN;
  if (s == "pd") return ControllerKind::kPD;
  if (s == "nn-norobust") return ControllerKind::kNNNoRobust;
  if (s == "ct") return ControllerKind::kCT;
  if (s == "nn-residual") return ControllerKind::kNNResidual;
  throw py::value_error("unknown controller '" + s +
                        "': choose nn, pd, nn-norobust, ct or nn-residual");
}

const char* kind_name(ControllerKind k) {
  switch (k) {
    case ControllerKind::kNN: return "nn";
    case ControllerKind::kPD: return "pd";
    case ControllerKind::kNNNoRobust: return "nn-norobust";
    case ControllerKind::kCT: return "ct";
    case ControllerKind::kNNResidual: return "nn-residual";
  }
  return "?";
}

RbfLayout make_layout(const py::handle& centres_obj, const py::handle& widths_obj,
                      const py::handle& scale_obj) {
  RbfLayout layout;
  Array c = as_array(centres_obj, "centres");
  if (c.ndim() != 2 || c.shape(1) != kInputDim)
    throw py::value_error("centres must have shape (N, 8)");
  if (c.shape(0) > kMaxNodes)
    throw py::value_error("centres: at most " + std::to_string(kMaxNodes) + " nodes are supported");
  layout.n_nodes = static_cast<int>(c.shape(0));
  for (int j = 0; j < layout.n_nodes; ++j)
    for (int i = 0; i < kInputDim; ++i) layout.centres(j, i) = c.at(j, i);
  if (layout.n_nodes > 0) read_vector(widths_obj, "widths", layout.n_nodes, layout.widths.data());
  read_vector(scale_obj, "input_scale", kInputDim, layout.input_scale.data());
  return layout;
}

py::tuple pair_out(const std::array<double, 2>& a) { return py::make_tuple(a[0], a[1]); }

py::array_t<double> vec_out(const Vec2& v) {
  py::array_t<double> a(2);
  a.mutable_at(0) = v(0);
  a.mutable_at(1) = v(1);
  return a;
}

// The wording of slipd.governor.GovernorParams.__post_init__, the value as
// Python's repr: "GovernorParams.margin must be finite and > 0, got -0.1".
[[noreturn]] void raise_governor_params(const Check& c) {
  throw py::value_error(std::string("GovernorParams.") + c.name + " " + c.reason + ", got " +
                        py::repr(py::float_(c.value)).cast<std::string>());
}

// A 1-D array of numbers; n is its length, which every column of a table
// must share (n < 0: take this one's).
Array column(const py::handle& obj, const char* name, py::ssize_t& n) {
  Array a = as_array(obj, name);
  if (a.ndim() != 1) throw py::value_error(std::string(name) + " must be 1-D");
  if (n < 0) n = a.shape(0);
  if (a.shape(0) != n) {
    std::ostringstream os;
    os << name << " has " << a.shape(0) << " entries; the other columns of its table have " << n;
    throw py::value_error(os.str());
  }
  return a;
}

py::tuple governor_scalars(const GovernorOutput& o) {
  return py::make_tuple(o.ref[0], o.ref[1], o.ref[2], o.ref[3], o.ref[4], o.ref[5], o.ref[6],
                        o.time_scale, o.lead_m, o.virtual_time_s, o.done);
}

py::list column_list(const HistoryColumn* cols, std::size_t n) {
  py::list out;
  for (std::size_t i = 0; i < n; ++i)
    out.append(py::make_tuple(cols[i].name, cols[i].offset, cols[i].width));
  return out;
}

// A caller-owned output buffer: float64, C-contiguous, writable, shape
// (width,) for a row or (n, width) for a table.
double* out_buffer(const py::handle& obj, const char* name, py::ssize_t rows, int width) {
  if (!py::isinstance<py::array>(obj))
    throw py::type_error(std::string(name) + " must be a numpy float64 array");
  py::array a = py::reinterpret_borrow<py::array>(obj);
  if (!a.dtype().is(py::dtype::of<double>()))
    throw py::type_error(std::string(name) + " must have dtype float64");
  if (!(a.flags() & py::array::c_style))
    throw py::value_error(std::string(name) + " must be C-contiguous");
  if (!a.writeable()) throw py::value_error(std::string(name) + " must be writable");
  const bool ok = rows < 0 ? (a.ndim() == 1 && a.shape(0) == width)
                           : (a.ndim() == 2 && a.shape(0) == rows && a.shape(1) == width);
  if (!ok) {
    std::ostringstream os;
    os << name << " must have shape (";
    if (rows >= 0) os << rows << ", ";
    os << width << (rows < 0 ? ",)" : ")") << ", got (";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) os << (i ? ", " : "") << a.shape(i);
    os << (a.ndim() == 1 ? ",)" : ")");
    throw py::value_error(os.str());
  }
  return static_cast<double*>(a.mutable_data());
}

// A getter that holds the object's mutex() (objects the Cycle may be using
// from a thread without the GIL).
template <class T, class R>
auto locked(R (T::*get)() const) {
  return [get](const T& o) {
    std::lock_guard<std::mutex> lock(o.mutex());
    return (o.*get)();
  };
}

// The Cycle and the Python objects it refers to (kept alive while referred to).
struct PyCycle {
  py::object controller;
  py::object estimator;
  py::object governor;
  std::unique_ptr<Cycle> cycle;
  bool release_gil = true;
};

// The wire formats of FrameIo by name, as firmware_io.frame_batch names them.
Wire parse_wire(const std::string& wire) {
  if (wire == "socketcan") return Wire::SocketCan;
  if (wire == "python-can-udp") return Wire::PythonCanUdp;
  throw py::value_error("wire must be 'socketcan' or 'python-can-udp', got '" + wire + "'");
}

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

slipd::Cycle& cycle_of(const py::handle& cycle) { return *cycle.cast<PyCycle&>().cycle; }

PYBIND11_MODULE(_core, m) {
  m.doc() =
      "slipd control core (C++17/Eigen): controller, plants, sensors, simulator, timer, governor";
  m.attr("__version__") = SLIPD_VERSION;
  m.attr("MAX_NODES") = kMaxNodes;
  m.attr("INPUT_DIM") = kInputDim;
  m.attr("MAX_DELAY_STEPS") = kMaxDelaySteps;
  m.attr("MAX_PATCHES") = kMaxPatches;

  py::class_<RobotParams>(m, "RobotParams", "Robot geometry and mass (SI units)")
      .def(py::init<>())
      .def_readwrite("mass_kg", &RobotParams::mass_kg)
      .def_readwrite("yaw_inertia_kg_m2", &RobotParams::yaw_inertia_kg_m2)
      .def_readwrite("wheel_radius_m", &RobotParams::wheel_radius_m)
      .def_readwrite("track_m", &RobotParams::track_m)
      .def_readwrite("wheel_inertia_kg_m2", &RobotParams::wheel_inertia_kg_m2);

  py::class_<Gains>(m, "Gains", "Controller gains; see slipd.gains for names and units")
      .def(py::init<>())
      .def_readwrite("k1", &Gains::k1)
      .def_readwrite("k2", &Gains::k2)
      .def_readwrite("k3", &Gains::k3)
      .def_readwrite("lambda_", &Gains::lambda)
      .def_readwrite("kv", &Gains::kv)
      .def_readwrite("ks", &Gains::ks)
      .def_readwrite("phi", &Gains::phi)
      .def_readwrite("adapt_gain", &Gains::adapt_gain)
      .def_readwrite("kappa", &Gains::kappa)
      .def_readwrite("w_max", &Gains::w_max)
      .def_readwrite("r0", &Gains::r0)
      .def_readwrite("tau_max", &Gains::tau_max)
      .def_readwrite("e_max", &Gains::e_max)
      .def_readwrite("coulomb_nominal_n", &Gains::coulomb_nominal_n);

  m.def("validate_gains", [](const Gains& g) {
    if (Check c = validate_gains(g); !c.ok) raise_check("gain", c);
  }, "Raise ValueError naming the first invalid gain.");

  py::class_<StepDiagnostics>(m, "StepResult", "Torques and diagnostics of one step")
      .def_property_readonly("tau", [](const StepDiagnostics& d) { return vec_out(d.tau); })
      .def_property_readonly("tau_unsat", [](const StepDiagnostics& d) { return vec_out(d.tau_unsat); })
      .def_property_readonly("r", [](const StepDiagnostics& d) { return vec_out(d.r); })
      .def_property_readonly("e", [](const StepDiagnostics& d) { return vec_out(d.e); })
      .def_property_readonly("de", [](const StepDiagnostics& d) { return vec_out(d.de); })
      .def_property_readonly("g_hat", [](const StepDiagnostics& d) { return vec_out(d.g_hat); })
      .def_property_readonly("robust", [](const StepDiagnostics& d) { return vec_out(d.robust); })
      .def_property_readonly("nu_c", [](const StepDiagnostics& d) { return vec_out(d.nu_c); })
      .def_property_readonly("dnu_c", [](const StepDiagnostics& d) { return vec_out(d.dnu_c); })
      .def_property_readonly("pose_error", [](const StepDiagnostics& d) { return Vec3(d.pose_error); })
      .def_readonly("weight_norm", &StepDiagnostics::weight_norm)
      .def_property_readonly("saturated", [](const StepDiagnostics& d) {
        return py::make_tuple(d.saturated[0], d.saturated[1]);
      })
      .def_readonly("adapted", &StepDiagnostics::adapted)
      .def_property_readonly("tau_l", [](const StepDiagnostics& d) { return d.tau(0); })
      .def_property_readonly("tau_r", [](const StepDiagnostics& d) { return d.tau(1); });

  py::class_<Controller>(m, "Controller",
                         "Paper Eq. 8-20 controller (nn), baselines (pd, nn-norobust, ct) and\n"
                         "nn-residual (ct's nominal model + the network on the residual)")
      .def(py::init([](const std::string& kind, const RobotParams& robot, const Gains& gains,
                       const py::object& centres, const py::object& widths,
                       const py::object& input_scale) {
             const ControllerKind k = parse_kind(kind);
             if (Check c = validate_robot(robot); !c.ok) raise_check("robot parameter", c);
             if (Check c = validate_gains(gains); !c.ok) raise_check("gain", c);
             const RbfLayout layout = make_layout(centres, widths, input_scale);
             if (Check c = validate_layout(layout, k); !c.ok) raise_check("RBF layout", c);
             return new Controller(k, robot, gains, layout);
           }),
           py::arg("kind"), py::arg("robot"), py::arg("gains"), py::arg("centres"),
           py::arg("widths"), py::arg("input_scale"))
      .def("step",
           [](Controller& c, const py::object& pose, const py::object& nu, const py::object& ref,
              double dt) {
             double p[3], q[7];
             read_vector(pose, "pose", 3, p);
             read_vector(ref, "ref", 7, q);
             const Vec2 n = vec2(nu, "nu");
             StepDiagnostics d;
             {
               py::gil_scoped_release release;
               c.step(Reference{q[0], q[1], q[2], q[3], q[4], q[5], q[6]},
                      PoseMeasurement{p[0], p[1], p[2]}, n, dt, d);
             }
             raise_status(d.status);
             return d;
           },
           py::arg("pose"), py::arg("nu"), py::arg("ref"), py::arg("dt"),
           "Full step. pose (x [m], y [m], theta [rad]); nu rim speeds (v_l, v_r) [m/s];\n"
           "ref (x, y, theta, v, w, dv, dw). Returns StepResult; bad input raises ValueError\n"
           "and leaves the controller unchanged.")
      .def("step_scalars",
           [](Controller& c, double x, double y, double theta, double nu_l, double nu_r,
              const py::handle& ref, double dt) {
             double q[7];
             read_seq7(ref, q);
             StepDiagnostics d;
             // GIL held: the step takes a few microseconds, and releasing the
             // GIL here would hand it to any waiting thread for up to the
             // interpreter's switch interval.
             c.step(Reference{q[0], q[1], q[2], q[3], q[4], q[5], q[6]},
                    PoseMeasurement{x, y, theta}, Vec2(nu_l, nu_r), dt, d);
             raise_status(d.status);
             return py::make_tuple(d.tau(0), d.tau(1), d.pose_error(0), d.pose_error(1),
                                   d.pose_error(2), d.nu_c(0), d.nu_c(1), d.g_hat(0),
                                   d.g_hat(1), d.weight_norm,
                                   d.saturated[0] || d.saturated[1]);
           },
           py::arg("x"), py::arg("y"), py::arg("theta"), py::arg("nu_l"), py::arg("nu_r"),
           py::arg("ref"), py::arg("dt"),
           "The full step for a real-time loop: scalars in, one tuple of scalars out, no\n"
           "arrays, GIL held. ref is a list/tuple (or array) of 7 numbers. Returns (tau_l,\n"
           "tau_r, x_e, y_e, th_e, nu_c_l, nu_c_r, g_hat_l, g_hat_r, weight_norm,\n"
           "saturated) with saturated = either wheel at tau_max. Same step, same errors\n"
           "as step().")
      .def("step_wheel",
           [](Controller& c, const py::object& nu, const py::object& nu_c,
              const py::object& dnu_c, double dt) {
             const Vec2 n = vec2(nu, "nu"), nc = vec2(nu_c, "nu_c"), dnc = vec2(dnu_c, "dnu_c");
             StepDiagnostics d;
             {
               py::gil_scoped_release release;
               c.step_wheel(n, nc, dnc, dt, d);
             }
             raise_status(d.status);
             return d;
           },
           py::arg("nu"), py::arg("nu_c"), py::arg("dnu_c"), py::arg("dt"),
           "Inner loop only (paper section 4): wheel speed reference nu_c [m/s], dnu_c [m/s^2].")
      .def("set_gains",
           [](Controller& c, const Gains& g) {
             if (Check chk = c.set_gains(g); !chk.ok) raise_check("gain", chk);
           },
           "Swap in new gains at the next step boundary; invalid gains raise ValueError and\n"
           "leave the old ones in force.")
      .def_property_readonly("gains", &Controller::gains)
      .def_property_readonly("kind", [](const Controller& c) { return kind_name(c.kind()); })
      .def_property_readonly("n_nodes", [](const Controller& c) { return c.layout().n_nodes; })
      .def_property_readonly("centres", [](const Controller& c) {
        return Eigen::MatrixXd(c.layout().centres.topRows(c.layout().n_nodes));
      })
      .def_property_readonly("widths", [](const Controller& c) {
        return Eigen::VectorXd(c.layout().widths.head(c.layout().n_nodes));
      })
      .def_property_readonly("input_scale", [](const Controller& c) {
        return Eigen::VectorXd(c.layout().input_scale);
      })
      .def_property_readonly("robot", &Controller::robot)
      .def_property_readonly("integral_error", [](const Controller& c) {
        return vec_out(c.integral_error());
      })
      .def("get_weights", [](const Controller& c) {
        return Eigen::MatrixXd(c.weights().topRows(c.layout().n_nodes));
      }, "Network weights, shape (n_nodes, 2).")
      .def("set_weights", [](Controller& c, const py::object& w_obj) {
        Array a = as_array(w_obj, "weights");
        const int n = c.layout().n_nodes;
        if (a.ndim() != 2 || a.shape(0) != n || a.shape(1) != 2)
          throw py::value_error("weights must have shape (" + std::to_string(n) + ", 2)");
        WeightMat w = WeightMat::Zero();
        for (int j = 0; j < n; ++j)
          for (int i = 0; i < 2; ++i) {
            const double v = a.at(j, i);
            if (!std::isfinite(v)) throw py::value_error("weights contain NaN or infinite values");
            w(j, i) = v;
          }
        c.set_weights(w);
      })
      .def("activations", [](const Controller& c, const py::object& x_obj) {
        InputVec x;
        read_vector(x_obj, "x", kInputDim, x.data());
        NodeVec phi = NodeVec::Zero();
        rbf_activations(c.layout(), x, phi);
        return Eigen::VectorXd(phi.head(c.layout().n_nodes));
      }, "phi_j(x) for a normalised input x (paper Eq. 17).")
      .def("reset", &Controller::reset, "Zero the integral error and the weights.");

  m.def("kinematic_step",
        [](const py::object& ref, const py::object& pose, const py::object& nu, double k1,
           double k2, double k3, double track_m) {
          double q[7], p[3];
          read_vector(ref, "ref", 7, q);
          read_vector(pose, "pose", 3, p);
          const KinematicOutput k =
              kinematic_step(Reference{q[0], q[1], q[2], q[3], q[4], q[5], q[6]},
                             PoseMeasurement{p[0], p[1], p[2]}, vec2(nu, "nu"), k1, k2, k3, track_m);
          py::dict d;
          d["pose_error"] = Vec3(k.pose_error);
          d["v_c"] = k.v_c;
          d["w_c"] = k.w_c;
          d["dv_c"] = k.dv_c;
          d["dw_c"] = k.dw_c;
          d["nu_c"] = vec_out(k.nu_c);
          d["dnu_c"] = vec_out(k.dnu_c);
          return d;
        },
        "Outer loop alone (paper Eq. 8-12).");
  m.def("wrap_angle", &wrap_angle, "Wrap to (-pi, pi] [rad].");

  py::class_<Surface>(m, "Surface", "Burckhardt curve mu(s) = c1 (1 - exp(-c2 s)) - c3 s, odd")
      .def(py::init([](double c1, double c2, double c3) {
             if (!(std::isfinite(c1) && std::isfinite(c2) && std::isfinite(c3)) || c1 < 0 ||
                 c2 <= 0 || c3 < 0)
               throw py::value_error("Surface needs finite c1 >= 0, c2 > 0, c3 >= 0");
             return Surface{c1, c2, c3};
           }),
           py::arg("c1"), py::arg("c2"), py::arg("c3"))
      .def_readonly("c1", &Surface::c1)
      .def_readonly("c2", &Surface::c2)
      .def_readonly("c3", &Surface::c3)
      .def("mu", py::vectorize(&Surface::mu))
      .def_property_readonly("peak_mu", &Surface::peak_mu)
      .def_property_readonly("peak_slip", &Surface::peak_slip);
  py::dict surfaces;
  surfaces["dry"] = kDryAsphalt;
  surfaces["dry-concrete"] = kDryConcrete;
  surfaces["wet"] = kWetAsphalt;
  surfaces["snow"] = kSnow;
  surfaces["ice"] = kIce;
  m.attr("SURFACES") = surfaces;

  py::class_<Floor>(m, "Floor", "A base surface with up to MAX_PATCHES rectangular patches")
      .def(py::init([](const Surface& base) {
             Floor f;
             f.base = base;
             return f;
           }),
           py::arg("base"))
      .def("add_patch",
           [](Floor& f, double x0, double x1, double y0, double y1, const Surface& s) {
             if (f.n_patches >= kMaxPatches)
               throw py::value_error("a floor holds at most " + std::to_string(kMaxPatches) +
                                     " patches");
             if (!(x0 <= x1 && y0 <= y1))
               throw py::value_error("patch needs x0 <= x1 and y0 <= y1 [m]");
             f.patches[static_cast<std::size_t>(f.n_patches++)] = Patch{x0, x1, y0, y1, s};
           },
           py::arg("x0"), py::arg("x1"), py::arg("y0"), py::arg("y1"), py::arg("surface"))
      .def("at", [](const Floor& f, double x, double y) { return f.at(x, y); })
      .def_readonly("base", &Floor::base)
      .def_readonly("n_patches", &Floor::n_patches);

  py::class_<PlantState>(m, "PlantState")
      .def_readonly("t_s", &PlantState::t_s)
      .def_readonly("pose", &PlantState::pose)
      .def_readonly("body", &PlantState::body)
      .def_readonly("wheel_omega", &PlantState::wheel_omega)
      .def_readonly("wheel_angle", &PlantState::wheel_angle)
      .def_readonly("slip", &PlantState::slip)
      .def_readonly("transient_slip", &PlantState::transient_slip)
      .def_readonly("contact_force", &PlantState::contact_force)
      .def_readonly("mu_available", &PlantState::mu_available);

  py::class_<Plant>(m, "Plant")
      .def("step", [](Plant& p, const py::object& tau, double dt) {
             const Vec2 t = vec2(tau, "tau");
             if (!t.allFinite()) throw py::value_error("tau contains NaN or infinite values");
             if (!(dt > 0 && std::isfinite(dt))) throw py::value_error("dt must be > 0 s");
             py::gil_scoped_release release;
             p.step(t, dt);
           },
           py::arg("tau"), py::arg("dt"), "Advance dt [s] under wheel torques tau [N m].")
      .def_property_readonly("state", &Plant::state)
      .def("reset", [](Plant& p, const py::object& pose, double v) {
             Vec3 q;
             read_vector(pose, "pose", 3, q.data());
             p.reset(q, v);
           },
           py::arg("pose"), py::arg("v_mps") = 0.0)
      .def("required_torque", [](const Plant& p, const py::object& a) {
        return vec_out(p.required_torque(vec2(a, "rim_accel")));
      });

  py::class_<PaperPlantParams>(m, "PaperPlantParams")
      .def(py::init<>())
      .def_readwrite("robot", &PaperPlantParams::robot)
      .def_readwrite("slip_amplitude", &PaperPlantParams::slip_amplitude)
      .def_readwrite("coulomb_n", &PaperPlantParams::coulomb_n)
      .def_readwrite("disturbance_amplitude", &PaperPlantParams::disturbance_amplitude)
      .def_readwrite("disturbance_freq_radps", &PaperPlantParams::disturbance_freq_radps)
      .def_readwrite("substep_s", &PaperPlantParams::substep_s);
  py::class_<PaperPlant, Plant>(m, "PaperPlant", "Paper Eq. 1-7 with the prescribed slip profile")
      .def(py::init([](const PaperPlantParams& p) {
        if (Check c = validate_robot(p.robot); !c.ok) raise_check("robot parameter", c);
        if (!(p.substep_s > 0)) throw py::value_error("substep_s must be > 0 s");
        return new PaperPlant(p);
      }))
      .def("slip_of", [](const PaperPlant& p, const py::object& nu) {
        return vec_out(p.slip_of(vec2(nu, "nu")));
      });

  py::class_<TractionPlantParams>(m, "TractionPlantParams")
      .def(py::init<>())
      .def_readwrite("robot", &TractionPlantParams::robot)
      .def_readwrite("driven_load_share", &TractionPlantParams::driven_load_share)
      .def_readwrite("gravity_mps2", &TractionPlantParams::gravity_mps2)
      .def_readwrite("wheel_viscous_nms", &TractionPlantParams::wheel_viscous_nms)
      .def_readwrite("wheel_coulomb_nm", &TractionPlantParams::wheel_coulomb_nm)
      .def_readwrite("coulomb_smoothing_radps", &TractionPlantParams::coulomb_smoothing_radps)
      .def_readwrite("body_drag_ns_per_m", &TractionPlantParams::body_drag_ns_per_m)
      .def_readwrite("yaw_drag_nms", &TractionPlantParams::yaw_drag_nms)
      .def_readwrite("disturbance_amplitude_nm", &TractionPlantParams::disturbance_amplitude_nm)
      .def_readwrite("disturbance_freq_radps", &TractionPlantParams::disturbance_freq_radps)
      .def_readwrite("slip_speed_floor_mps", &TractionPlantParams::slip_speed_floor_mps)
      .def_readwrite("relaxation_length_m", &TractionPlantParams::relaxation_length_m)
      .def_readwrite("substep_s", &TractionPlantParams::substep_s)
      .def_readwrite("floor", &TractionPlantParams::floor);
  py::class_<TractionPlant, Plant>(m, "TractionPlant",
                                   "Wheel inertia + Burckhardt contact + rigid body (BRIEF s.3)")
      .def(py::init([](const TractionPlantParams& p) {
        if (Check c = validate_robot(p.robot); !c.ok) raise_check("robot parameter", c);
        if (!(p.robot.wheel_inertia_kg_m2 > 0))
          throw py::value_error("traction plant needs robot.wheel_inertia_kg_m2 > 0");
        if (!(p.substep_s > 0)) throw py::value_error("substep_s must be > 0 s");
        if (!(p.driven_load_share > 0 && p.driven_load_share <= 1))
          throw py::value_error("driven_load_share must be in (0, 1]");
        if (!(p.relaxation_length_m > 0 && std::isfinite(p.relaxation_length_m)))
          throw py::value_error("relaxation_length_m must be finite and > 0 m");
        return new TractionPlant(p);
      }))
      .def_property_readonly("normal_force_n", &TractionPlant::normal_force_n);

  py::class_<SensorParams>(m, "SensorParams")
      .def(py::init<>())
      .def_readwrite("encoder_counts_per_rev", &SensorParams::encoder_counts_per_rev)
      .def_readwrite("speed_filter_tau_s", &SensorParams::speed_filter_tau_s)
      .def_readwrite("imu_yaw_noise_rad", &SensorParams::imu_yaw_noise_rad)
      .def_readwrite("imu_yaw_bias_rad", &SensorParams::imu_yaw_bias_rad)
      .def_readwrite("imu_rate_noise_radps", &SensorParams::imu_rate_noise_radps)
      .def_readwrite("imu_rate_bias_radps", &SensorParams::imu_rate_bias_radps)
      .def_readwrite("position_noise_m", &SensorParams::position_noise_m)
      .def_readwrite("position_period_steps", &SensorParams::position_period_steps)
      .def_readwrite("delay_steps", &SensorParams::delay_steps)
      .def_readwrite("seed", &SensorParams::seed);

  py::class_<Measurement>(m, "Measurement")
      .def_readonly("wheel_angle_rad", &Measurement::wheel_angle_rad)
      .def_readonly("wheel_speed_radps", &Measurement::wheel_speed_radps)
      .def_readonly("yaw_rad", &Measurement::yaw_rad)
      .def_readonly("yaw_rate_radps", &Measurement::yaw_rate_radps)
      .def_readonly("position_m", &Measurement::position_m);

  py::class_<SensorModel>(m, "SensorModel", "Seeded encoder / IMU / position sensor models")
      .def(py::init([](const SensorParams& p) {
        if (p.delay_steps < 0 || p.delay_steps > kMaxDelaySteps)
          throw py::value_error("delay_steps must be in [0, " + std::to_string(kMaxDelaySteps) + "]");
        if (p.position_period_steps < 1) throw py::value_error("position_period_steps must be >= 1");
        for (double v : {p.encoder_counts_per_rev, p.speed_filter_tau_s, p.imu_yaw_noise_rad,
                         p.imu_rate_noise_radps, p.position_noise_m})
          if (!(std::isfinite(v) && v >= 0))
            throw py::value_error("sensor noise, filter and resolution values must be finite and >= 0");
        return new SensorModel(p);
      }))
      .def("reset", &SensorModel::reset)
      .def("measure", &SensorModel::measure, py::arg("truth"), py::arg("dt"));

  py::list cols;
  for (const HistoryColumn& c : kHistoryColumns) cols.append(py::make_tuple(c.name, c.offset, c.width));
  m.attr("HISTORY_COLUMNS") = cols;
  m.attr("HISTORY_WIDTH") = kHistoryWidth;

  m.def("simulate",
        [](Controller& c, Plant& p, SensorModel& s, const std::string& mode, const py::object& ref_obj,
           double dt) {
          Array ref = as_array(ref_obj, "ref");
          ReferenceMode rm;
          int cols_needed;
          if (mode == "pose") {
            rm = ReferenceMode::kPose;
            cols_needed = 7;
          } else if (mode == "wheel") {
            rm = ReferenceMode::kWheel;
            cols_needed = 4;
          } else {
            throw py::value_error("mode must be 'pose' or 'wheel'");
          }
          if (ref.ndim() != 2 || ref.shape(1) != cols_needed)
            throw py::value_error("ref must have shape (N, " + std::to_string(cols_needed) + ")");
          if (!(dt > 0 && std::isfinite(dt))) throw py::value_error("dt must be > 0 s");
          const long n = static_cast<long>(ref.shape(0));
          for (long i = 0; i < n * cols_needed; ++i)
            if (!std::isfinite(ref.data()[i])) throw py::value_error("ref contains NaN or infinite values");
          py::array_t<double> hist({static_cast<py::ssize_t>(n), static_cast<py::ssize_t>(kHistoryWidth)});
          double* out = hist.mutable_data();
          const double* in = ref.data();
          {
            py::gil_scoped_release release;
            simulate(c, p, s, rm, in, n, dt, out);
          }
          return hist;
        },
        py::arg("controller"), py::arg("plant"), py::arg("sensors"), py::arg("mode"), py::arg("ref"),
        py::arg("dt"),
        "Closed loop for N control steps of dt [s]; returns the (N, HISTORY_WIDTH) history.");

  py::class_<GovernorParams>(m, "GovernorParams",
                             "Reference governor tuning (SI units); see slipd.governor")
      .def(py::init<>())
      .def_readwrite("margin", &GovernorParams::margin)
      .def_readwrite("brake_margin", &GovernorParams::brake_margin)
      .def_readwrite("driven_load_share", &GovernorParams::driven_load_share)
      .def_readwrite("gravity_mps2", &GovernorParams::gravity_mps2)
      .def_readwrite("drag_per_mass_1ps", &GovernorParams::drag_per_mass_1ps)
      .def_readwrite("probe_gain", &GovernorParams::probe_gain)
      .def_readwrite("lead_target_m", &GovernorParams::lead_target_m)
      .def_readwrite("lead_gain_1ps", &GovernorParams::lead_gain_1ps)
      .def_readwrite("lead_max_m", &GovernorParams::lead_max_m)
      .def_readwrite("wait_decel_mps2", &GovernorParams::wait_decel_mps2)
      .def_readwrite("mu_floor", &GovernorParams::mu_floor)
      .def_readwrite("mu_cap", &GovernorParams::mu_cap)
      .def_readwrite("probing", &GovernorParams::probing)
      .def_readwrite("mu_assured", &GovernorParams::mu_assured)
      .def_readwrite("grip_hold_m", &GovernorParams::grip_hold_m)
      .def_readwrite("grip_fade_m", &GovernorParams::grip_fade_m)
      .def_readwrite("probe_accept", &GovernorParams::probe_accept)
      .def_readwrite("probe_lead_s", &GovernorParams::probe_lead_s)
      .def_readwrite("probe_duration_s", &GovernorParams::probe_duration_s)
      .def_readwrite("probe_jerk_mps3", &GovernorParams::probe_jerk_mps3)
      .def_readwrite("probe_min_speed_mps", &GovernorParams::probe_min_speed_mps)
      .def_readwrite("probe_confidence_max", &GovernorParams::probe_confidence_max);

  m.def("validate_governor_params", [](const GovernorParams& p) {
    if (Check c = validate_governor_params(p); !c.ok) raise_governor_params(c);
  }, "Raise ValueError naming the first invalid governor parameter.");

  py::class_<GovernorOutput>(m, "GovernorOutput", "One period's governed reference (a copy)")
      .def_readonly("ref", &GovernorOutput::ref)
      .def_readonly("s_ref_m", &GovernorOutput::s_ref_m)
      .def_readonly("s_robot_m", &GovernorOutput::s_robot_m)
      .def_readonly("lead_m", &GovernorOutput::lead_m)
      .def_readonly("time_scale", &GovernorOutput::time_scale)
      .def_readonly("virtual_time_s", &GovernorOutput::virtual_time_s)
      .def_readonly("accel_limit_mps2", &GovernorOutput::accel_limit_mps2)
      .def_readonly("decel_limit_mps2", &GovernorOutput::decel_limit_mps2)
      .def_readonly("done", &GovernorOutput::done)
      .def_readonly("rejected", &GovernorOutput::rejected)
      .def_readonly("mu_lcb", &GovernorOutput::mu_lcb)
      .def_readonly("mu_shown", &GovernorOutput::mu_shown)
      .def_readonly("probing", &GovernorOutput::probing)
      .def_readonly("probes", &GovernorOutput::probes)
      .def_readonly("mu_map_ahead", &GovernorOutput::mu_map_ahead);

  py::class_<Governor>(m, "Governor",
                       "Traction-aware reference governor (port of ReferenceGovernor,\n"
                       "tests/reference/governor_ref.py)")
      .def(py::init([](const py::handle& s, const py::handle& v, const py::handle& a,
                       const py::handle& x, const py::handle& y, const py::handle& th,
                       const py::handle& k, const py::handle& dk, const py::handle& gx,
                       const py::handle& gy, const py::handle& gc, const py::handle& gsn,
                       double grid_spacing_m, double length_m, double duration_s, double dt_s,
                       const GovernorParams& params, const py::handle& gmu) {
             if (Check c = validate_governor_params(params); !c.ok) raise_governor_params(c);
             py::ssize_t n = -1, m = -1;
             const Array cs = column(s, "s_m", n), cv = column(v, "v_mps", n),
                         ca = column(a, "a_mps2", n), cx = column(x, "x_m", n),
                         cy = column(y, "y_m", n), cth = column(th, "theta_rad", n),
                         ck = column(k, "kappa_1pm", n), cdk = column(dk, "dkappa_1pm2", n);
             const Array cgx = column(gx, "grid_x_m", m), cgy = column(gy, "grid_y_m", m),
                         cgc = column(gc, "grid_cos", m), cgs = column(gsn, "grid_sin", m);
             // The traction map's grip on the grid, optional.
             Array cmu;
             if (!gmu.is_none()) cmu = column(gmu, "grid_mu_prior", m);
             const GovernorTables t{cs.data(), cv.data(), ca.data(), cx.data(), cy.data(),
                                    cth.data(), ck.data(), cdk.data(),
                                    static_cast<std::size_t>(n), cgx.data(), cgy.data(),
                                    cgc.data(), cgs.data(), static_cast<std::size_t>(m),
                                    grid_spacing_m, length_m, duration_s, dt_s,
                                    gmu.is_none() ? nullptr : cmu.data()};
             if (Check c = validate_governor_tables(t); !c.ok) raise_check("governor table", c);
             return new Governor(params, t);
           }),
           py::arg("s_m"), py::arg("v_mps"), py::arg("a_mps2"), py::arg("x_m"), py::arg("y_m"),
           py::arg("theta_rad"), py::arg("kappa_1pm"), py::arg("dkappa_1pm2"),
           py::arg("grid_x_m"), py::arg("grid_y_m"), py::arg("grid_cos"), py::arg("grid_sin"),
           py::arg("grid_spacing_m"), py::arg("length_m"), py::arg("duration_s"),
           py::arg("dt_s"), py::arg("params"), py::arg("grid_mu_prior") = py::none(),
           "Per-tau tables on tau_k = k dt_s (k = 0..n) and the projection grid s_j = j\n"
           "grid_spacing_m, as slipd.governor builds them, and the traction map's grip on\n"
           "that grid (inf: unknown; None: no map); copied.")
      .def("reset",
           [](Governor& g) {
             std::lock_guard<std::mutex> lock(g.mutex());
             g.reset();
           },
           "Back to the start of the trajectory.")
      .def("stop",
           [](Governor& g, double decel) {
             std::lock_guard<std::mutex> lock(g.mutex());
             g.stop(decel);
           },
           py::arg("decel_mps2"),
           "Brake the reference to rest at decel_mps2 [m/s^2] or the grip's limit.")
      .def_property_readonly("stopping", locked(&Governor::stopping))
      .def("update",
           [](Governor& g, double dt, double x, double y, double v, double mu, double conf,
              double mu_used, bool sliding) {
             std::lock_guard<std::mutex> lock(g.mutex());
             // a bad dt counts in output.rejected
             g.update(dt, x, y, v, mu, conf, mu_used, sliding);
             return g.output();
           },
           py::arg("dt_s"), py::arg("x_m"), py::arg("y_m"), py::arg("robot_speed_mps"),
           py::arg("mu_hat"), py::arg("confidence"),
           py::arg("mu_used") = std::numeric_limits<double>::quiet_NaN(),
           py::arg("sliding") = false,
           "One period; returns a copy of the output (GovernorOutput).")
      .def("update_scalars",
           [](Governor& g, double dt, double x, double y, double v, double mu, double conf,
              double mu_used, bool sliding) {
             // GIL held: the update takes about a microsecond, and releasing
             // the GIL would hand it to any waiting thread for up to the
             // interpreter's switch interval.
             std::lock_guard<std::mutex> lock(g.mutex());
             g.update(dt, x, y, v, mu, conf, mu_used, sliding);
             return governor_scalars(g.output());
           },
           py::arg("dt_s"), py::arg("x_m"), py::arg("y_m"), py::arg("robot_speed_mps"),
           py::arg("mu_hat"), py::arg("confidence"),
           py::arg("mu_used") = std::numeric_limits<double>::quiet_NaN(),
           py::arg("sliding") = false,
           "The update for a real-time loop: scalars in, one tuple out, GIL held. Returns\n"
           "(x, y, theta, v, w, dv, dw, time_scale, lead_m, virtual_time_s, done).")
      .def_property_readonly("output", locked(&Governor::output),
                             "A copy of the last output.")
      .def_property_readonly("params", [](const Governor& g) { return g.params(); },
                             "A copy: the governor's own parameters cannot be changed.")
      .def_property_readonly("length_m", &Governor::length_m)
      .def_property_readonly("duration_s", &Governor::duration_s)
      .def_property_readonly("dt_s", &Governor::dt_s);
  py::class_<TractionEstimatorParams>(
      m, "TractionEstimatorParams",
      "Model and tuning of TractionEstimator (SI units); defaults and meanings as\n"
      "slipd.traction.TractionEstimatorParams. Validated when an estimator is built.")
      .def(py::init<>())
      .def_readwrite("wheel_radius_m", &TractionEstimatorParams::wheel_radius_m)
      .def_readwrite("track_m", &TractionEstimatorParams::track_m)
      .def_readwrite("mass_kg", &TractionEstimatorParams::mass_kg)
      .def_readwrite("yaw_inertia_kg_m2", &TractionEstimatorParams::yaw_inertia_kg_m2)
      .def_readwrite("wheel_inertia_kg_m2", &TractionEstimatorParams::wheel_inertia_kg_m2)
      .def_readwrite("driven_load_share", &TractionEstimatorParams::driven_load_share)
      .def_readwrite("gravity_mps2", &TractionEstimatorParams::gravity_mps2)
      .def_readwrite("body_drag_ns_per_m", &TractionEstimatorParams::body_drag_ns_per_m)
      .def_readwrite("yaw_drag_nms", &TractionEstimatorParams::yaw_drag_nms)
      .def_readwrite("wheel_viscous_nms", &TractionEstimatorParams::wheel_viscous_nms)
      .def_readwrite("wheel_coulomb_nm", &TractionEstimatorParams::wheel_coulomb_nm)
      .def_readwrite("coulomb_smoothing_radps", &TractionEstimatorParams::coulomb_smoothing_radps)
      .def_readwrite("mu_prior", &TractionEstimatorParams::mu_prior)
      .def_readwrite("mu_floor", &TractionEstimatorParams::mu_floor)
      .def_readwrite("body_force_weight", &TractionEstimatorParams::body_force_weight)
      .def_readwrite("position_bandwidth_radps", &TractionEstimatorParams::position_bandwidth_radps)
      .def_readwrite("yaw_rate_bandwidth_radps", &TractionEstimatorParams::yaw_rate_bandwidth_radps)
      .def_readwrite("wheel_bandwidth_radps", &TractionEstimatorParams::wheel_bandwidth_radps)
      .def_readwrite("bias_tau_s", &TractionEstimatorParams::bias_tau_s)
      .def_readwrite("force_filter_tau_s", &TractionEstimatorParams::force_filter_tau_s)
      .def_readwrite("slip_threshold", &TractionEstimatorParams::slip_threshold)
      .def_readwrite("slip_speed_threshold_mps", &TractionEstimatorParams::slip_speed_threshold_mps)
      .def_readwrite("slip_speed_floor_mps", &TractionEstimatorParams::slip_speed_floor_mps)
      .def_readwrite("slide_min_mu", &TractionEstimatorParams::slide_min_mu)
      .def_readwrite("slide_confirm_s", &TractionEstimatorParams::slide_confirm_s)
      .def_readwrite("slide_noise_sigmas", &TractionEstimatorParams::slide_noise_sigmas)
      .def_readwrite("slide_inertia_error", &TractionEstimatorParams::slide_inertia_error)
      .def_readwrite("slide_mass_error", &TractionEstimatorParams::slide_mass_error)
      .def_readwrite("fix_noise_tau_s", &TractionEstimatorParams::fix_noise_tau_s)
      .def_readwrite("wheel_accel_filter_tau_s", &TractionEstimatorParams::wheel_accel_filter_tau_s)
      .def_readwrite("grip_filter_tau_s", &TractionEstimatorParams::grip_filter_tau_s)
      .def_readwrite("grip_gain_tau_s", &TractionEstimatorParams::grip_gain_tau_s)
      .def_readwrite("grip_gain_noise_m", &TractionEstimatorParams::grip_gain_noise_m)
      .def_readwrite("grip_gain_max", &TractionEstimatorParams::grip_gain_max)
      .def_readwrite("sliding_tau_s", &TractionEstimatorParams::sliding_tau_s)
      .def_readwrite("peak_hold_tau_s", &TractionEstimatorParams::peak_hold_tau_s)
      .def_readwrite("raise_tau_s", &TractionEstimatorParams::raise_tau_s)
      .def_readwrite("raise_ratio", &TractionEstimatorParams::raise_ratio)
      .def_readwrite("recover_ratio", &TractionEstimatorParams::recover_ratio)
      .def_readwrite("recover_slip", &TractionEstimatorParams::recover_slip)
      .def_readwrite("recover_tau_s", &TractionEstimatorParams::recover_tau_s)
      .def_readwrite("confidence_tau_s", &TractionEstimatorParams::confidence_tau_s)
      .def_readwrite("confidence_rise_tau_s", &TractionEstimatorParams::confidence_rise_tau_s)
      .def_property_readonly("normal_force_n", &TractionEstimatorParams::normal_force_n);

  m.def("validate_traction_params", [](const TractionEstimatorParams& p) {
    if (Check c = validate_traction_params(p); !c.ok) raise_check("traction estimator parameter", c);
  }, "Raise ValueError naming the first invalid traction estimator parameter.");

  py::class_<TractionEstimate>(m, "TractionEstimate",
                               "A copy of the estimate after an update; pairs are (left, right)")
      .def_property_readonly("mu_hat", [](const TractionEstimate& e) { return pair_out(e.mu_hat); })
      .def_property_readonly("confidence",
                             [](const TractionEstimate& e) { return pair_out(e.confidence); })
      .def_property_readonly("mu_obs", [](const TractionEstimate& e) { return pair_out(e.mu_obs); })
      .def_property_readonly("slip", [](const TractionEstimate& e) { return pair_out(e.slip); })
      .def_property_readonly("sliding", [](const TractionEstimate& e) {
        return py::make_tuple(e.sliding[0], e.sliding[1]);
      })
      .def_property_readonly("force_n", [](const TractionEstimate& e) { return pair_out(e.force_n); })
      .def_readonly("body_speed_mps", &TractionEstimate::body_speed_mps)
      .def_readonly("body_accel_mps2", &TractionEstimate::body_accel_mps2)
      .def_readonly("speed_noise_mps", &TractionEstimate::speed_noise_mps)
      .def_readonly("model_speed_error_mps", &TractionEstimate::model_speed_error_mps)
      .def_readonly("grip_gain", &TractionEstimate::grip_gain)
      .def_property_readonly("mu_shown", [](const TractionEstimate& e) { return pair_out(e.mu_shown); })
      .def_readonly("rejected", &TractionEstimate::rejected);

  // GIL held in update and update_scalars: an update takes well under a
  // microsecond, and releasing the GIL would hand it to any waiting thread for
  // up to the interpreter's switch interval.
  py::class_<TractionEstimator>(m, "TractionEstimator",
                                "Per-wheel peak-friction estimator (C++ port of\n"
                                "TractionEstimator in tests/reference/traction_ref.py, same arithmetic)")
      .def(py::init([](const TractionEstimatorParams& p) {
             if (Check c = validate_traction_params(p); !c.ok)
               raise_check("traction estimator parameter", c);
             return new TractionEstimator(p);
           }),
           py::arg("params"))
      .def("reset", &TractionEstimator::reset, py::arg("x_m") = py::none(),
           py::arg("y_m") = py::none(), py::arg("yaw_rad") = py::none(),
           "Back to the prior (confidence 0); the observers start at rest at the pose\n"
           "(x [m], y [m], yaw [rad]) when all three are given, else at the first update.")
      .def("update",
           [](TractionEstimator& t, double dt, double tau_l, double tau_r, double omega_l,
              double omega_r, double x, double y, double yaw, double yaw_rate, bool fix_fresh) {
             t.update(dt, tau_l, tau_r, omega_l, omega_r, x, y, yaw, yaw_rate, fix_fresh);
             return t.estimate();
           },
           py::arg("dt_s"), py::arg("tau_l_nm"), py::arg("tau_r_nm"), py::arg("omega_l_radps"),
           py::arg("omega_r_radps"), py::arg("x_m"), py::arg("y_m"), py::arg("yaw_rad"),
           py::arg("yaw_rate_radps"), py::arg("fix_fresh") = true,
           "One control period: period [s], torques applied over it [N m], wheel speeds\n"
           "[rad/s], position fix [m], IMU yaw [rad] and yaw rate [rad/s]; fix_fresh False\n"
           "for a held fix. Returns a copy of the TractionEstimate. Bad input (NaN/inf,\n"
           "dt <= 0) changes nothing but estimate.rejected; it does not raise.")
      .def("update_scalars",
           [](TractionEstimator& t, double dt, double tau_l, double tau_r, double omega_l,
              double omega_r, double x, double y, double yaw, double yaw_rate, bool fix_fresh) {
             t.update(dt, tau_l, tau_r, omega_l, omega_r, x, y, yaw, yaw_rate, fix_fresh);
             const TractionEstimate& e = t.estimate();
             return py::make_tuple(e.mu_hat[0], e.mu_hat[1], e.confidence[0], e.confidence[1],
                                   e.body_speed_mps);
           },
           py::arg("dt_s"), py::arg("tau_l_nm"), py::arg("tau_r_nm"), py::arg("omega_l_radps"),
           py::arg("omega_r_radps"), py::arg("x_m"), py::arg("y_m"), py::arg("yaw_rad"),
           py::arg("yaw_rate_radps"), py::arg("fix_fresh") = true,
           "The same update for a real-time loop: scalars in, one tuple out, GIL held.\n"
           "Returns (mu_hat_l, mu_hat_r, confidence_l, confidence_r, body_speed_mps).")
      // Copies: a reference into the estimator would change under its holder
      // and let params be edited past validation.
      .def_property_readonly(
          "estimate", [](const TractionEstimator& t) { return TractionEstimate(t.estimate()); },
          "A copy of the current TractionEstimate.")
      .def_property_readonly("params", [](const TractionEstimator& t) {
        return TractionEstimatorParams(t.params());
      });

  py::class_<TimerStats>(m, "TimerStats")
      .def_readonly("cycles", &TimerStats::cycles)
      .def_readonly("overruns", &TimerStats::overruns)
      .def_readonly("consecutive_overruns", &TimerStats::consecutive_overruns)
      .def_readonly("skipped_periods", &TimerStats::skipped_periods)
      .def_readonly("period_jitter_p50_us", &TimerStats::period_jitter_p50_us)
      .def_readonly("period_jitter_p99_us", &TimerStats::period_jitter_p99_us)
      .def_readonly("period_jitter_max_us", &TimerStats::period_jitter_max_us)
      .def_readonly("latency_p50_us", &TimerStats::latency_p50_us)
      .def_readonly("latency_p99_us", &TimerStats::latency_p99_us)
      .def_readonly("latency_max_us", &TimerStats::latency_max_us);

  py::class_<RateTimer>(m, "RateTimer", "Absolute-deadline periodic timer on CLOCK_MONOTONIC")
      .def(py::init([](double period_s, double spin_s) {
             if (!(std::isfinite(period_s) && period_s >= 1e-5 && period_s <= 10.0))
               throw py::value_error("period_s must be in [1e-5, 10] s");
             if (!(std::isfinite(spin_s) && spin_s >= 0.0 && spin_s < period_s))
               throw py::value_error("spin_s must be in [0, period_s) s");
             return new RateTimer(static_cast<std::int64_t>(period_s * 1e9 + 0.5),
                                  static_cast<std::int64_t>(spin_s * 1e9 + 0.5));
           }),
           py::arg("period_s"), py::arg("spin_s") = 0.0,
           "spin_s: busy-wait the last spin_s [s] before each deadline instead of sleeping\n"
           "(removes a waking CPU's latency from the period; costs up to spin_s of CPU\n"
           "per period).")
      .def_property_readonly("period_s", [](const RateTimer& t) { return t.period_ns() * 1e-9; })
      .def_property_readonly("spin_s", [](const RateTimer& t) { return t.spin_ns() * 1e-9; })
      .def("start", &RateTimer::start)
      .def("wait", &RateTimer::wait, py::call_guard<py::gil_scoped_release>(),
           "Sleep to the next deadline with the GIL released; False on an overrun.")
      .def("stats", &RateTimer::stats)
      .def("reset_stats", &RateTimer::reset_stats)
      .def_static("now_ns", &RateTimer::now_ns);

  // Every method holds the GIL: add_fix() comes from other threads while the
  // loop thread calls update(), and the GIL is what serialises them (each
  // call is ~1 us; releasing it would hand it away for the switch interval).
  py::class_<Estimator>(m, "Estimator",
                        "Pose / velocity / slip estimator (the reference:\n"
                        "tests/reference/estimator_ref.py)")
      .def(py::init([](double heading_gain_per_s, double imu_yaw_offset_rad,
                       double position_fix_noise_m, double odometry_noise_m_per_sqrt_m,
                       double slip_process_noise_per_sqrt_s, double slip_filter_tau_s,
                       double fix_max_age_s, double wheel_radius_m, double track_m,
                       double fix_gate_sigma, double steady_slip_process_noise_per_sqrt_s,
                       int relocalise_fixes) {
             EstimatorConfig c;
             c.relocalise_fixes = relocalise_fixes;
             c.fix_gate_sigma = fix_gate_sigma;
             c.steady_slip_process_noise_per_sqrt_s = steady_slip_process_noise_per_sqrt_s;
             c.heading_gain_per_s = heading_gain_per_s;
             c.imu_yaw_offset_rad = imu_yaw_offset_rad;
             c.position_fix_noise_m = position_fix_noise_m;
             c.odometry_noise_m_per_sqrt_m = odometry_noise_m_per_sqrt_m;
             c.slip_process_noise_per_sqrt_s = slip_process_noise_per_sqrt_s;
             c.slip_filter_tau_s = slip_filter_tau_s;
             c.fix_max_age_s = fix_max_age_s;
             c.wheel_radius_m = wheel_radius_m;
             c.track_m = track_m;
             if (const Check k = validate_estimator_config(c); !k.ok)
               raise_check("estimator config", k);
             return new Estimator(c);
           }),
           py::kw_only(), py::arg("heading_gain_per_s"), py::arg("imu_yaw_offset_rad"),
           py::arg("position_fix_noise_m"), py::arg("odometry_noise_m_per_sqrt_m"),
           py::arg("slip_process_noise_per_sqrt_s"), py::arg("slip_filter_tau_s"),
           py::arg("fix_max_age_s"), py::arg("wheel_radius_m"), py::arg("track_m"),
           py::arg("fix_gate_sigma") = 0.0,
           py::arg("steady_slip_process_noise_per_sqrt_s") =
               EstimatorConfig{}.steady_slip_process_noise_per_sqrt_s,
           py::arg("relocalise_fixes") = 0)
      .def("reset",
           [](Estimator& e, double x, double y, const py::object& theta) {
             const bool known = !theta.is_none();
             std::lock_guard<std::mutex> lock(e.mutex());
             e.reset(x, y, known ? theta.cast<double>() : 0.0, known);
           },
           py::arg("x_m") = 0.0, py::arg("y_m") = 0.0, py::arg("theta_rad") = py::none(),
           "Restart at a pose; theta_rad=None takes the next IMU yaw.")
      .def("add_fix",
           [](Estimator& e, double x, double y, double t, const py::object& sigma_obj) {
             const double sigma = sigma_obj.is_none() ? e.config().position_fix_noise_m
                                                      : sigma_obj.cast<double>();
             {
               std::lock_guard<std::mutex> lock(e.mutex());
               if (e.add_fix(x, y, t, sigma)) return e.last_fix_id();
             }
             const char* names[] = {"x_m", "y_m", "t_s", "sigma_m"};
             const double values[] = {x, y, t, sigma};
             for (int i = 0; i < 4; ++i) {
               if (!std::isfinite(values[i])) {
                 throw py::value_error(std::string("position fix ") + names[i] + "=" +
                                       py::repr(py::float_(values[i])).cast<std::string>() +
                                       " must be finite");
               }
             }
             for (int i = 0; i < 2; ++i) {
               if (std::fabs(values[i]) > Estimator::kFixCoordinateMaxM) {
                 throw py::value_error(std::string("position fix ") + names[i] + "=" +
                                       py::repr(py::float_(values[i])).cast<std::string>() +
                                       " is beyond 1e7 m");
               }
             }
             throw py::value_error("position fix sigma_m=" +
                                   py::repr(py::float_(sigma)).cast<std::string>() +
                                   " must be in [0.001, 100] m");
           },
           py::arg("x_m"), py::arg("y_m"), py::arg("t_s"), py::arg("sigma_m") = py::none(),
           "Queue an absolute position fix true at monotonic time t_s [s] (any thread);\n"
           "returns its id (fix_outcome). Non-finite values, sigma_m outside [0.001, 100] m\n"
           "or a coordinate beyond 1e7 m raise ValueError and queue nothing.")
      .def("fix_outcome",
           [](const Estimator& e, long id) {
             std::lock_guard<std::mutex> lock(e.mutex());
             double d = std::nan("");
             const int code = e.fix_outcome(id, &d);
             const char* name = code == Estimator::kFixPending ? "pending"
                                : code == Estimator::kFixUsed ? "used"
                                : code == Estimator::kFixGated ? "gated"
                                : code == Estimator::kFixDropped ? "dropped"
                                : code == Estimator::kFixRelocalised ? "relocalised"
                                : "unknown";
             return py::make_tuple(name, d);
           },
           py::arg("fix_id"),
           "(outcome, distance_sigma) of the fix add_fix numbered fix_id: pending, used,\n"
           "gated, dropped, relocalised (the pose jumped to it) or unknown (too old)")
      .def("relocalise",
           [](Estimator& e) {
             std::lock_guard<std::mutex> lock(e.mutex());
             e.relocalise();
           },
           "the next fix sets the pose whatever the gate says (fused if it agrees with the\n"
           "estimate, jumped to if the gate refuses it)")
      .def("widen_for_slide",
           [](Estimator& e, double body, bool sliding, double threshold, double dt) {
             std::lock_guard<std::mutex> lock(e.mutex());
             e.widen_for_slide(body, sliding, threshold, dt);
           },
           py::arg("body_speed_mps"), py::arg("sliding"), py::arg("threshold_mps"),
           py::arg("dt_s"),
           "grow the position sigma by |v_odo - body_speed| dt while sliding or while that\n"
           "difference exceeds threshold_mps")
      .def_property_readonly("relocalise_pending", locked(&Estimator::relocalise_pending))
      .def_property_readonly("last_fix_id", locked(&Estimator::last_fix_id),
                             "the id add_fix gave the fix it queued last (0: none yet)")
      .def_property_readonly("gated_in_row", locked(&Estimator::gated_in_row),
                             "fixes gated since the last one used")
      .def_property_readonly("relocalisations", locked(&Estimator::relocalisations),
                             "jumps of the pose to a fix (first fix, asked for, consistent)")
      .def_property_readonly("last_relocalise_kind",
                             [](const Estimator& e) {
                               std::lock_guard<std::mutex> lock(e.mutex());
                               const int k = e.last_relocalise_kind();
                               return k == Estimator::kRelocaliseFirstFix ? "first fix"
                                      : k == Estimator::kRelocaliseRequested ? "requested"
                                      : k == Estimator::kRelocaliseConsistent
                                          ? "consistent fixes" : "";
                             })
      .def_property_readonly("last_relocalise_jump_m",
                             locked(&Estimator::last_relocalise_jump_m))
      .def_property_readonly("last_distance_sigma", locked(&Estimator::last_distance_sigma),
                             "the Mahalanobis distance of the last fix applied [sigma]")
      .def("update",
           [](Estimator& e, double t, double dt, double nu_l, double nu_r, double yaw,
              double rate) {
             EstimatorOutput o;
             std::lock_guard<std::mutex> lock(e.mutex());
             e.update(t, dt, nu_l, nu_r, yaw, rate, o);
           },
           py::arg("t_s"), py::arg("dt_s"), py::arg("nu_l_mps"), py::arg("nu_r_mps"),
           py::arg("imu_yaw_rad"), py::arg("imu_rate_radps"),
           "One cycle; imu_* NaN = IMU stale or absent (heading from odometry).")
      .def("update_scalars",
           [](Estimator& e, double t, double dt, double nu_l, double nu_r, double yaw,
              double rate) {
             EstimatorOutput o;
             std::lock_guard<std::mutex> lock(e.mutex());
             e.update(t, dt, nu_l, nu_r, yaw, rate, o);
             return py::make_tuple(o.x_m, o.y_m, o.theta_rad, o.v_mps, o.w_radps, o.slip_l,
                                   o.slip_r, o.slip_mean);
           },
           py::arg("t_s"), py::arg("dt_s"), py::arg("nu_l_mps"), py::arg("nu_r_mps"),
           py::arg("imu_yaw_rad"), py::arg("imu_rate_radps"),
           "update() for a real-time loop: returns (x_m, y_m, theta_rad, v_mps, w_radps,\n"
           "slip_l, slip_r, slip_mean).")
      .def_property_readonly("x_m", locked(&Estimator::x_m))
      .def_property_readonly("y_m", locked(&Estimator::y_m))
      .def_property_readonly("theta_rad", locked(&Estimator::theta_rad))
      .def_property_readonly("v_mps", locked(&Estimator::v_mps))
      .def_property_readonly("w_radps", locked(&Estimator::w_radps))
      .def_property_readonly("v_odo_mps", locked(&Estimator::v_odo_mps))
      .def_property_readonly("nu_l_mps", locked(&Estimator::nu_l_mps))
      .def_property_readonly("nu_r_mps", locked(&Estimator::nu_r_mps))
      .def_property_readonly("slip_l", locked(&Estimator::slip_l))
      .def_property_readonly("slip_r", locked(&Estimator::slip_r))
      .def_property_readonly("slip_mean", locked(&Estimator::slip_mean))
      .def_property_readonly("heading_initialised", locked(&Estimator::heading_initialised))
      .def_property_readonly("heading_source",
                             [](const Estimator& e) {
                               std::lock_guard<std::mutex> lock(e.mutex());
                               return e.heading_from_imu() ? "imu" : "odometry";
                             })
      .def_property_readonly("fixes_used", locked(&Estimator::fixes_used))
      .def_property_readonly("fixes_dropped", locked(&Estimator::fixes_dropped))
      .def_property_readonly("fixes_gated", locked(&Estimator::fixes_gated),
                             "fixes refused by the Mahalanobis gate (fix_gate_sigma)")
      .def_property_readonly("fix_now_x_m", locked(&Estimator::fix_now_x_m))
      .def_property_readonly("fix_now_y_m", locked(&Estimator::fix_now_y_m))
      .def_property_readonly("position_sigma_m", locked(&Estimator::position_sigma_m))
      .def_property_readonly("slip_sigma", locked(&Estimator::slip_sigma))
      .def_property_readonly("steady_slip_mean", locked(&Estimator::steady_slip_mean),
                             "the steady-slip channel's mean slip ratio")
      .def_property_readonly("steady_slip_l", locked(&Estimator::steady_slip_l))
      .def_property_readonly("steady_slip_r", locked(&Estimator::steady_slip_r))
      .def_property_readonly("steady_slip_sigma", locked(&Estimator::steady_slip_sigma))
      .def("restore_steady_slip",
           [](Estimator& e, double mean, double sigma) {
             std::lock_guard<std::mutex> lock(e.mutex());
             return e.restore_steady_slip(mean, sigma);
           },
           py::arg("mean"), py::arg("sigma"),
           "start the steady-slip channel from a learnt (mean, 1-sigma); False (nothing "
           "changed) unless finite, |mean| <= 0.5 and 0 < sigma <= 1")
      .def_property_readonly("covariance",
                             [](const Estimator& e) {
                               std::lock_guard<std::mutex> lock(e.mutex());
                               const auto& p = e.covariance();
                               return py::make_tuple(p[0], p[1], p[2], p[3], p[4], p[5]);
                             },
                             "(p00, p01, p02, p11, p12, p22) of the EKF on (x, y, s_bar)")
      .def_property_readonly("wheel_radius_m",
                             [](const Estimator& e) { return e.config().wheel_radius_m; })
      .def_property_readonly("track_m", [](const Estimator& e) { return e.config().track_m; });

  // -- one control period in the core (cycle.hpp) --------------------------------
  py::class_<CompensationParams>(
      m, "CompensationParams",
      "Slip compensation in the kinematic loop (compensation.hpp): integral action on\n"
      "x_e and y_e, a velocity limit on v_c, wheel references / (1 - s) (paper Eq. 7)")
      .def(py::init<>())
      .def_readwrite("enabled", &CompensationParams::enabled)
      .def_readwrite("ki_along_1ps2", &CompensationParams::ki_along_1ps2)
      .def_readwrite("ki_cross_1pm2s", &CompensationParams::ki_cross_1pm2s)
      .def_readwrite("integral_max_mps", &CompensationParams::integral_max_mps)
      .def_readwrite("integral_max_radps", &CompensationParams::integral_max_radps)
      .def_readwrite("v_max_mps", &CompensationParams::v_max_mps)
      .def_readwrite("v_margin", &CompensationParams::v_margin)
      .def_readwrite("slip", &CompensationParams::slip)
      .def_readwrite("slip_max", &CompensationParams::slip_max)
      .def_readwrite("slip_filter_tau_s", &CompensationParams::slip_filter_tau_s);
  m.def("validate_compensation_params", [](const CompensationParams& p) {
    if (Check c = validate_compensation_params(p); !c.ok) raise_check("compensation parameter", c);
  }, "Raise ValueError naming the first parameter out of range.");
  py::class_<CompensationState>(m, "CompensationState", "What the compensation did last period")
      .def_readonly("z_along_ms", &CompensationState::z_along_ms)
      .def_readonly("z_cross_ms", &CompensationState::z_cross_ms)
      .def_readonly("v_int_mps", &CompensationState::v_int_mps)
      .def_readonly("w_int_radps", &CompensationState::w_int_radps)
      .def_readonly("slip_l", &CompensationState::slip_l)
      .def_readonly("slip_r", &CompensationState::slip_r)
      .def_readonly("v_limited", &CompensationState::v_limited);

  py::class_<KinematicCompensator>(
      m, "KinematicCompensator",
      "The Cycle's kinematic compensation alone (differential tests): Eq. 8-12 via\n"
      "kinematic_step, then integral action, velocity limit and slip correction")
      .def(py::init([](const CompensationParams& p) {
             if (Check c = validate_compensation_params(p); !c.ok)
               raise_check("compensation parameter", c);
             return new KinematicCompensator(p);
           }),
           py::arg("params"))
      .def("step",
           [](KinematicCompensator& self, const py::object& ref, const py::object& pose,
              const py::object& nu, double k1, double k2, double k3, double track_m,
              double slip_l, double slip_r, bool sliding_l, bool sliding_r, double dt,
              bool hold) {
             double q[7], p[3];
             read_vector(ref, "ref", 7, q);
             read_vector(pose, "pose", 3, p);
             const Reference r{q[0], q[1], q[2], q[3], q[4], q[5], q[6]};
             KinematicOutput k = kinematic_step(r, PoseMeasurement{p[0], p[1], p[2]},
                                                vec2(nu, "nu"), k1, k2, k3, track_m);
             self.apply(k, r, slip_l, slip_r, sliding_l, sliding_r, track_m, dt, hold);
             py::dict d;
             d["pose_error"] = Vec3(k.pose_error);
             d["v_c"] = k.v_c;
             d["w_c"] = k.w_c;
             d["dv_c"] = k.dv_c;
             d["dw_c"] = k.dw_c;
             d["nu_c"] = vec_out(k.nu_c);
             d["dnu_c"] = vec_out(k.dnu_c);
             return d;
           },
           py::arg("ref"), py::arg("pose"), py::arg("nu"), py::arg("k1"), py::arg("k2"),
           py::arg("k3"), py::arg("track_m"), py::arg("slip_l"), py::arg("slip_r"),
           py::arg("sliding_l"), py::arg("sliding_r"), py::arg("dt"), py::arg("hold"),
           "One period: returns the compensated outer-loop output like kinematic_step.")
      .def_property_readonly("state", &KinematicCompensator::state)
      .def("reset", &KinematicCompensator::reset);

  py::class_<CycleParams>(m, "CycleParams",
                          "Limits of one Cycle: torque limiter, loop checks, absurd inputs")
      .def(py::init<>())
      .def_readwrite("tau_max_nm", &CycleParams::tau_max_nm)
      .def_readwrite("torque_rate_max_nm_per_s", &CycleParams::torque_rate_max_nm_per_s)
      .def_readwrite("nominal_dt_s", &CycleParams::nominal_dt_s)
      .def_readwrite("traction_every", &CycleParams::traction_every)
      .def_readwrite("tracking_error_max_m", &CycleParams::tracking_error_max_m)
      .def_readwrite("heading_error_max_rad", &CycleParams::heading_error_max_rad)
      .def_readwrite("weight_norm_max", &CycleParams::weight_norm_max)
      .def_readwrite("dt_max_s", &CycleParams::dt_max_s)
      .def_readwrite("wheel_speed_max_mps", &CycleParams::wheel_speed_max_mps)
      .def_readwrite("compensation", &CycleParams::compensation);

  py::dict status_codes;
  for (int i = 0; i < kCycleStatusCount; ++i)
    status_codes[cycle_status_name(static_cast<CycleStatus>(i))] = i;
  m.attr("CYCLE_STATUS") = status_codes;
  m.attr("CYCLE_COLUMNS") = column_list(kCycleColumns.data(), kCycleColumns.size());
  m.attr("CYCLE_WIDTH") = kCycleWidth;
  m.attr("PLANT_COLUMNS") = column_list(kPlantColumns.data(), kPlantColumns.size());
  m.attr("PLANT_WIDTH") = kPlantWidth;

  py::class_<PyCycle>(m, "Cycle",
                      "One control period: estimator, traction estimator, governor or an\n"
                      "external reference, controller, torque limiter, the loop's checks")
      .def(py::init([](const py::object& controller, const py::object& estimator,
                       const TractionEstimatorParams& tp, const CycleParams& params) {
             Controller& c = controller.cast<Controller&>();
             Estimator& e = estimator.cast<Estimator&>();
             if (Check k = validate_traction_params(tp); !k.ok)
               raise_check("traction estimator parameter", k);
             if (Check k = validate_cycle_params(params); !k.ok) raise_check("cycle parameter", k);
             if (std::fabs(tp.wheel_radius_m - c.robot().wheel_radius_m) > 1e-12)
               throw py::value_error("traction params wheel_radius_m differs from the controller's");
             auto* p = new PyCycle();
             p->controller = controller;
             p->estimator = estimator;
             p->cycle = std::make_unique<Cycle>(c, e, tp, params);
             return p;
           }),
           py::arg("controller"), py::arg("estimator"), py::arg("traction_params"),
           py::arg("params"),
           "controller and estimator (a _core.Estimator, e.g. slipd.estimation.CoreEstimator):\n"
           "referred to, not copied (gains and position fixes may come from other threads);\n"
           "the traction estimator is the Cycle's own, built from traction_params.")
      .def("step",
           [](PyCycle& self, double t, double dt, double nu_l, double nu_r, double yaw,
              double rate, const py::handle& ref, const py::handle& row, bool ref_final,
              bool governed, bool powered, bool control, bool stopping,
              const py::handle& imu_fresh) {
             CycleInput in;
             double q[7];
             if (!ref.is_none()) {
               read_seq7(ref, q);
               in.ref = q;
             }
             double* out_row = row.is_none() ? nullptr : out_buffer(row, "row", -1, kCycleWidth);
             in.t_s = t;
             in.dt_s = dt;
             in.nu_l_mps = nu_l;
             in.nu_r_mps = nu_r;
             in.imu_yaw_rad = yaw;
             in.imu_rate_radps = rate;
             // Default: both NaN = stale.
             in.imu_fresh = imu_fresh.is_none() ? !(std::isnan(yaw) && std::isnan(rate))
                                                : imu_fresh.cast<bool>();
             in.ref_final = ref_final;
             in.governed = governed;
             in.powered = powered;
             in.control = control;
             in.stopping = stopping;
             CycleOutput out;
             if (self.release_gil) {
               py::gil_scoped_release release;
               self.cycle->step(in, out, out_row);
             } else {
               self.cycle->step(in, out, out_row);
             }
             return py::make_tuple(out.tau_l_nm, out.tau_r_nm, static_cast<int>(out.status),
                                   out.final);
           },
           py::arg("t_s"), py::arg("dt_s"), py::arg("nu_l_mps"), py::arg("nu_r_mps"),
           py::arg("imu_yaw_rad"), py::arg("imu_rate_radps"), py::arg("ref") = py::none(),
           py::arg("row") = py::none(), py::arg("ref_final") = false,
           py::arg("governed") = false, py::arg("powered") = true, py::arg("control") = true,
           py::arg("stopping") = false, py::arg("imu_fresh") = py::none(),
           "One period (GIL released around it); pass the flags positionally in a loop\n"
           "(keywords cost about 1.5 us a call). imu_fresh: the IMU's data is fresh (then\n"
           "both values must be finite); None: fresh unless both are NaN. ref: 7 numbers (x, y, theta, v, w, dv, dw)\n"
           "or None when governed; row: None or a float64 array of shape (CYCLE_WIDTH,)\n"
           "that receives the telemetry row. Returns (tau_l_nm, tau_r_nm, status, final)\n"
           "with status a CYCLE_STATUS code; bad input is a status, never an exception.")
      .def("add_fix",
           [](PyCycle& self, double x, double y, double t, const py::object& sigma_obj) {
             const double sigma = sigma_obj.is_none()
                                      ? self.cycle->estimator().config().position_fix_noise_m
                                      : sigma_obj.cast<double>();
             if (!self.cycle->add_fix(x, y, t, sigma))
               throw py::value_error("position fix must be finite with sigma_m > 0, got x_m=" +
                                     py::repr(py::float_(x)).cast<std::string>() + " y_m=" +
                                     py::repr(py::float_(y)).cast<std::string>() + " t_s=" +
                                     py::repr(py::float_(t)).cast<std::string>() + " sigma_m=" +
                                     py::repr(py::float_(sigma)).cast<std::string>());
           },
           py::arg("x_m"), py::arg("y_m"), py::arg("t_s"), py::arg("sigma_m") = py::none(),
           "Queue a position fix for the estimator (any thread).")
      .def("arm", [](PyCycle& self) { self.cycle->arm(); },
           "The drives are arming: limiter, traction estimator and torque sent back to zero.")
      .def("zero_torque", [](PyCycle& self) { self.cycle->zero_torque(); },
           "Torque to zero: limiter reset, nothing sent.")
      .def("set_torque_sent",
           [](PyCycle& self, double l, double r) { self.cycle->set_torque_sent(l, r); },
           py::arg("tau_l_nm"), py::arg("tau_r_nm"),
           "What went out, where it differs from step's output (a failed send).")
      .def("set_governor",
           [](PyCycle& self, const py::object& gov, double decel) {
             if (gov.is_none()) {
               self.cycle->set_governor(nullptr, 0.0);
               self.governor = py::none();
               return;
             }
             Governor& g = gov.cast<Governor&>();
             self.cycle->set_governor(&g, decel);
             self.governor = gov;
           },
           py::arg("governor"), py::arg("stop_decel_mps2") = 0.0,
           "The plan's governor (a _core.Governor, or None), braked at stop_decel_mps2 on\n"
           "STOPPING; the Cycle alone updates it from then on.")
      .def("reset_estimator",
           [](PyCycle& self, double x, double y, const py::object& theta) {
             const bool known = !theta.is_none();
             self.cycle->reset_estimator(x, y, known ? theta.cast<double>() : 0.0, known);
           },
           py::arg("x_m") = 0.0, py::arg("y_m") = 0.0, py::arg("theta_rad") = py::none())
      .def_readwrite("release_gil", &PyCycle::release_gil,
                     "step() releases the GIL around the work (default). False keeps it:\n"
                     "a real-time loop then does not wait up to the switch interval to get\n"
                     "it back; the Cycle's locks still serialise it with other threads.")
      .def_property_readonly("governor", [](const PyCycle& self) { return self.governor; })
      .def_property_readonly("controller", [](const PyCycle& self) { return self.controller; })
      .def_property_readonly("estimator", [](const PyCycle& self) { return self.estimator; },
                             "The estimator the Cycle updates (the caller's).")
      .def_property("tau_max_nm", [](const PyCycle& self) { return self.cycle->tau_max_nm(); },
                    [](PyCycle& self, double v) {
                      if (!self.cycle->set_tau_max(v))
                        throw py::value_error("tau_max_nm must be finite and > 0, got " +
                                              py::repr(py::float_(v)).cast<std::string>());
                    },
                    "Torque limit of the limiter [N m] (set with the controller's gains).")
      .def_property_readonly("torque_limited",
                             [](const PyCycle& self) { return self.cycle->torque_limited(); },
                             "The limiter changed a torque in the last controlled step.")
      .def_property_readonly("traction_estimate",
                             [](const PyCycle& self) { return self.cycle->traction_estimate(); },
                             "A copy of the traction estimator's TractionEstimate.")
      .def_property_readonly("params", [](const PyCycle& self) { return self.cycle->params(); })
      .def_property_readonly("steps", [](const PyCycle& self) { return self.cycle->steps(); })
      .def_property_readonly("compensation_state",
                             [](const PyCycle& self) { return self.cycle->compensation_state(); },
                             "The kinematic compensation after the last period (a copy).")
      .def_property_readonly_static("columns", [](const py::object&) {
        return column_list(kCycleColumns.data(), kCycleColumns.size());
      });

  m.def("simulate_cycle",
        [](PyCycle& self, Plant& plant, SensorModel& sensors, const py::object& ref_obj,
           long n, double dt, double fix_sigma_m) {
          if (!(dt > 0 && std::isfinite(dt))) throw py::value_error("dt must be > 0 s");
          if (!(fix_sigma_m > 0 && std::isfinite(fix_sigma_m)))
            throw py::value_error("fix_sigma_m must be finite and > 0 m");
          if (n < 0) throw py::value_error("n must be >= 0");
          Array ref;
          const double* in = nullptr;
          if (!ref_obj.is_none()) {
            ref = as_array(ref_obj, "ref");
            if (ref.ndim() != 2 || ref.shape(1) != 7 || ref.shape(0) != n)
              throw py::value_error("ref must have shape (n, 7) = (" + std::to_string(n) +
                                    ", 7)");
            for (long i = 0; i < n * 7; ++i)
              if (!std::isfinite(ref.data()[i]))
                throw py::value_error("ref contains NaN or infinite values");
            in = ref.data();
          } else if (!self.cycle->has_governor()) {
            throw py::value_error("ref=None needs a governor on the cycle (set_governor)");
          }
          py::array_t<double> prow({static_cast<py::ssize_t>(n),
                                    static_cast<py::ssize_t>(kPlantWidth)});
          py::array_t<double> crow({static_cast<py::ssize_t>(n),
                                    static_cast<py::ssize_t>(kCycleWidth)});
          double* pp = prow.mutable_data();
          double* cp = crow.mutable_data();
          long done;
          {
            py::gil_scoped_release release;
            done = simulate_cycle(*self.cycle, plant, sensors, in, n, dt, fix_sigma_m, pp, cp);
          }
          return py::make_tuple(prow, crow, done);
        },
        py::arg("cycle"), py::arg("plant"), py::arg("sensors"), py::arg("ref"), py::arg("n"),
        py::arg("dt"), py::arg("fix_sigma_m"),
        "Closed loop through the Cycle for n periods of dt [s]: ref (n, 7) replayed, or\n"
        "None for the cycle's governor. Returns (plant_rows (n, PLANT_WIDTH), cycle_rows\n"
        "(n, CYCLE_WIDTH), steps run); it stops after the first step not OK (rows\n"
        "after it are not written).");

  // -- CAN frame I/O ----------------------------------------------------------
  // drain() and send() release the GIL around the system call only: the
  // frames are turned into / read from Python objects with it held.
  py::class_<FrameIo>(m, "FrameIo",
                      "Batch CAN frame receive/send on a socket descriptor (recvmmsg /\n"
                      "sendmmsg); wire 'socketcan' (struct can_frame) or 'python-can-udp'\n"
                      "(python-can udp_multicast's msgpack datagrams)")
      .def(py::init([](const std::string& wire, int rx_fd, int tx_fd, py::object dest) {
             const Wire w = parse_wire(wire);
             if (rx_fd < 0 || tx_fd < 0) throw py::value_error("descriptors must be >= 0");
             auto made = [](FrameIo* io) {
               if (!io->ok()) {
                 delete io;
                 PyErr_SetFromErrno(PyExc_OSError);
                 throw py::error_already_set();
               }
               return io;
             };
             if (dest.is_none()) return made(new FrameIo(w, rx_fd, tx_fd, nullptr, 0));
             auto t = dest.cast<py::tuple>();
             if (t.size() < 2) throw py::value_error("dest must be (host, port[, flowinfo, scope_id])");
             const auto host = t[0].cast<std::string>();
             const int port = t[1].cast<int>();
             if (port < 0 || port > 65535) throw py::value_error("dest port must be 0-65535");
             sockaddr_in v4{};
             if (inet_pton(AF_INET, host.c_str(), &v4.sin_addr) == 1) {
               v4.sin_family = AF_INET;
               v4.sin_port = htons(static_cast<std::uint16_t>(port));
               return made(new FrameIo(w, rx_fd, tx_fd, &v4, sizeof v4));
             }
             sockaddr_in6 v6{};
             if (inet_pton(AF_INET6, host.c_str(), &v6.sin6_addr) == 1) {
               v6.sin6_family = AF_INET6;
               v6.sin6_port = htons(static_cast<std::uint16_t>(port));
               if (t.size() >= 4) v6.sin6_scope_id = t[3].cast<std::uint32_t>();
               return made(new FrameIo(w, rx_fd, tx_fd, &v6, sizeof v6));
             }
             throw py::value_error("dest host is not a numeric IPv4 or IPv6 address: " + host);
           }),
           py::arg("wire"), py::arg("rx_fd"), py::arg("tx_fd"), py::arg("dest") = py::none())
      .def("drain",
           [](FrameIo& io, int max_frames) {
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
             py::list out(n);
             const CanFrame* f = io.frames();
             for (int k = 0; k < n; ++k) {
               const int len = f[k].remote ? 0 : f[k].dlc;
               out[static_cast<std::size_t>(k)] = py::make_tuple(
                   f[k].id, py::bytes(reinterpret_cast<const char*>(f[k].data), len),
                   f[k].extended, f[k].remote, f[k].error);
             }
             return out;
           },
           py::arg("max_frames") = FrameIo::kMaxBatch,
           "The frames buffered now (at most max_frames, <= 64) as (arbitration_id, data,\n"
           "is_extended_id, is_remote_frame, is_error_frame); never blocks. Bad datagrams\n"
           "are counted (bad_datagrams, last_error) and skipped. OSError if the receive\n"
           "failed.")
      .def("send",
           [](FrameIo& io, py::sequence frames, double timestamp_s) {
             const std::size_t n = py::len(frames);
             if (n > static_cast<std::size_t>(FrameIo::kMaxBatch))
               throw py::value_error("at most 64 frames per send");
             CanFrame buf[FrameIo::kMaxBatch];
             for (std::size_t k = 0; k < n; ++k) {
               auto t = frames[k].cast<py::tuple>();
               if (t.size() < 2 || t.size() > 4)
                 throw py::value_error("a frame is (arbitration_id, data[, extended, remote])");
               CanFrame& f = buf[k];
               f.extended = t.size() > 2 && t[2].cast<bool>();
               f.remote = t.size() > 3 && t[3].cast<bool>();
               const auto id = t[0].cast<long long>();
               if (id < 0 || id >= (f.extended ? 0x20000000LL : 0x800LL))
                 throw py::value_error("arbitration_id out of range");
               f.id = static_cast<std::uint32_t>(id);
               char* p = nullptr;
               Py_ssize_t len = 0;
               py::object d = t[1];
               if (PyBytes_Check(d.ptr())) {
                 PyBytes_AsStringAndSize(d.ptr(), &p, &len);
               } else if (py::isinstance<py::int_>(d) && f.remote) {
                 len = d.cast<Py_ssize_t>();  // an RTR names its requested length
               } else {
                 throw py::type_error("frame data must be bytes");
               }
               if (len < 0 || len > 8) throw py::value_error("frame data is 0-8 bytes");
               f.dlc = static_cast<std::uint8_t>(len);
               if (p != nullptr && !f.remote) std::memcpy(f.data, p, static_cast<std::size_t>(len));
             }
             int sent;
             {
               py::gil_scoped_release nogil;
               sent = io.send(buf, static_cast<int>(n), timestamp_s);
             }
             if (sent < 0) {
               errno = -sent;
               PyErr_SetFromErrno(PyExc_OSError);
               throw py::error_already_set();
             }
             return sent;
           },
           py::arg("frames"), py::arg("timestamp_s") = 0.0,
           "Send (arbitration_id, data[, extended, remote]) frames in one sendmmsg() without\n"
           "blocking; returns how many went out (fewer: the socket buffer is full).\n"
           "timestamp_s is the python-can-udp datagram's time stamp.")
      .def_property_readonly("bad_datagrams", &FrameIo::bad_datagrams)
      .def_property_readonly("fd_frames_skipped", &FrameIo::fd_frames_skipped)
      .def_property_readonly("last_error",
                             [](const FrameIo& io) { return std::string(decode_error_text(io.last_error())); })
      .def_property_readonly("wire", [](const FrameIo& io) {
        return std::string(io.wire() == Wire::SocketCan ? "socketcan" : "python-can-udp");
      });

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

  py::class_<WitStream>(m, "WitStream",
                        "The WIT serial stream parsed in C++ (firmware_io.imu.wit's rules and\n"
                        "counters); the latest packet of each type with its receive time")
      .def(py::init<>())
      .def("feed",
           [](WitStream& s, py::bytes data, double now_s) {
             char* p = nullptr;
             Py_ssize_t len = 0;
             PyBytes_AsStringAndSize(data.ptr(), &p, &len);
             return s.feed(reinterpret_cast<const std::uint8_t*>(p), static_cast<std::size_t>(len), now_s);
           },
           py::arg("data"), py::arg("now_s"), "Bytes read at now_s; returns packets decoded.")
      .def("reset", &WitStream::reset)
      .def("latest_yaw",
           [](const WitStream& s, double now_s) {
             double y, r, a;
             s.latest_yaw(now_s, y, r, a);
             return py::make_tuple(y, r, a);
           },
           py::arg("now_s"), "(yaw_rad, yaw_rate_rad_s, age_s of the older); (nan, nan, inf) before both.")
      .def("words",
           [](const WitStream& s, int kind) -> py::object {
             if (kind < 0 || kind >= WitStream::kKinds) throw py::value_error("kind is 0-3");
             if (!s.has(kind)) return py::none();
             const std::int16_t* w = s.words(kind);
             return py::make_tuple(int(w[0]), int(w[1]), int(w[2]), int(w[3]));
           },
           py::arg("kind"), "The latest raw words of kind 0 accel, 1 gyro, 2 angle, 3 quaternion.")
      .def("received_at",
           [](const WitStream& s, int kind) -> py::object {
             if (kind < 0 || kind >= WitStream::kKinds) throw py::value_error("kind is 0-3");
             if (!s.has(kind)) return py::none();
             return py::float_(s.received_at(kind));
           },
           py::arg("kind"))
      .def_readonly("packets", &WitStream::packets)
      .def_readonly("bad_checksums", &WitStream::bad_checksums)
      .def_readonly("dropped_bytes", &WitStream::dropped_bytes)
      .def_readonly("unknown_types", &WitStream::unknown_types)
      .def_readonly("bytes_fed", &WitStream::bytes_fed)
      .def_property_readonly("pending", &WitStream::pending);

  bind_rt_loop(m);
  m.def("decode_datagram",
        [](const std::string& wire, py::bytes datagram) -> py::object {
          const Wire w = parse_wire(wire);
          const std::string s = datagram;
          CanFrame f;
          const int rc = decode_datagram(w, reinterpret_cast<const std::uint8_t*>(s.data()),
                                         s.size(), f);
          if (rc == 1) return py::none();
          if (rc < 0) throw py::value_error(decode_error_text(rc));
          return py::make_tuple(f.id, py::bytes(reinterpret_cast<const char*>(f.data),
                                                f.remote ? 0 : f.dlc),
                                f.extended, f.remote, f.error, f.dlc);
        },
        py::arg("wire"), py::arg("datagram"),
        "One datagram as (id, data, extended, remote, error, dlc); None for a CAN FD frame;\n"
        "ValueError naming what is wrong otherwise.");
  m.def("encode_datagram",
        [](const std::string& wire, std::uint32_t id, py::bytes data, bool extended, bool remote,
           bool error, int dlc, double timestamp_s) {
          const Wire w = parse_wire(wire);
          const std::string s = data;
          CanFrame f;
          f.id = id;
          f.extended = extended;
          f.remote = remote;
          f.error = error;
          const int n = dlc >= 0 ? dlc : static_cast<int>(s.size());
          if (n > 8 || s.size() > 8) throw py::value_error("frame data is 0-8 bytes");
          f.dlc = static_cast<std::uint8_t>(n);
          std::memcpy(f.data, s.data(), s.size());
          std::uint8_t out[kMaxDatagram];
          const std::size_t len = encode_datagram(w, f, timestamp_s, out, sizeof out);
          return py::bytes(reinterpret_cast<const char*>(out), len);
        },
        py::arg("wire"), py::arg("arbitration_id"), py::arg("data"), py::arg("extended") = false,
        py::arg("remote") = false, py::arg("error") = false, py::arg("dlc") = -1,
        py::arg("timestamp_s") = 0.0, "One frame as a datagram of the wire format.");
}
