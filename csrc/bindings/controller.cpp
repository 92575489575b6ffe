// The controller (paper Eq. 8-20), its gains and robot parameters, the outer loop.
#include "bindings.hpp"
#include "common.hpp"
#include "slipd/controller.hpp"
#include "slipd/kinematics.hpp"

namespace py = pybind11;
using namespace slipd;
using namespace slipd::bindings;

namespace {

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

}  // namespace

void bind_controller(py::module_& m) {
  m.attr("MAX_NODES") = kMaxNodes;
  m.attr("INPUT_DIM") = kInputDim;

  params_class(m, "RobotParams",
               "Robot geometry and mass (SI units)",
               SLIPD_FIELD(RobotParams, mass_kg),
               SLIPD_FIELD(RobotParams, yaw_inertia_kg_m2),
               SLIPD_FIELD(RobotParams, wheel_radius_m),
               SLIPD_FIELD(RobotParams, track_m),
               SLIPD_FIELD(RobotParams, wheel_inertia_kg_m2));

  params_class(m, "Gains",
               "Controller gains; see slipd.gains for names and units",
               SLIPD_FIELD(Gains, k1),
               SLIPD_FIELD(Gains, k2),
               SLIPD_FIELD(Gains, k3),
               // lambda is a Python keyword
               Field<Gains, decltype(Gains::lambda)>{"lambda_", &Gains::lambda},
               SLIPD_FIELD(Gains, kv),
               SLIPD_FIELD(Gains, ks),
               SLIPD_FIELD(Gains, phi),
               SLIPD_FIELD(Gains, adapt_gain),
               SLIPD_FIELD(Gains, kappa),
               SLIPD_FIELD(Gains, w_max),
               SLIPD_FIELD(Gains, r0),
               SLIPD_FIELD(Gains, tau_max),
               SLIPD_FIELD(Gains, e_max),
               SLIPD_FIELD(Gains, coulomb_nominal_n));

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
          return kinematic_dict(k);
        },
        "Outer loop alone (paper Eq. 8-12).");
  m.def("wrap_angle", &wrap_angle, "Wrap to (-pi, pi] [rad].");
}
