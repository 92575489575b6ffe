// One control period in the core (cycle.hpp): the kinematic compensation, the
// Cycle's limits and the Cycle itself.
#include "bindings.hpp"
#include "common.hpp"
#include "slipd/compensation.hpp"
#include "slipd/controller.hpp"
#include "slipd/cycle.hpp"
#include "slipd/estimator.hpp"
#include "slipd/governor.hpp"
#include "slipd/traction.hpp"

namespace py = pybind11;
using namespace slipd;
using namespace slipd::bindings;

slipd::Cycle& cycle_of(const py::handle& cycle) { return *cycle.cast<PyCycle&>().cycle; }

void bind_cycle(py::module_& m) {
  // -- one control period in the core (cycle.hpp) --------------------------------
  params_class(m, "CompensationParams",
               "Slip compensation in the kinematic loop (compensation.hpp): integral action on\n"
               "x_e and y_e, a velocity limit on v_c, wheel references / (1 - s) (paper Eq. 7)",
               SLIPD_FIELD(CompensationParams, enabled),
               SLIPD_FIELD(CompensationParams, ki_along_1ps2),
               SLIPD_FIELD(CompensationParams, ki_cross_1pm2s),
               SLIPD_FIELD(CompensationParams, integral_max_mps),
               SLIPD_FIELD(CompensationParams, integral_max_radps),
               SLIPD_FIELD(CompensationParams, v_max_mps),
               SLIPD_FIELD(CompensationParams, v_margin),
               SLIPD_FIELD(CompensationParams, slip),
               SLIPD_FIELD(CompensationParams, slip_max),
               SLIPD_FIELD(CompensationParams, slip_filter_tau_s));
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
             return kinematic_dict(k);
           },
           py::arg("ref"), py::arg("pose"), py::arg("nu"), py::arg("k1"), py::arg("k2"),
           py::arg("k3"), py::arg("track_m"), py::arg("slip_l"), py::arg("slip_r"),
           py::arg("sliding_l"), py::arg("sliding_r"), py::arg("dt"), py::arg("hold"),
           "One period: returns the compensated outer-loop output like kinematic_step.")
      .def_property_readonly("state", &KinematicCompensator::state)
      .def("reset", &KinematicCompensator::reset);

  params_class(m, "CycleParams",
               "Limits of one Cycle: torque limiter, loop checks, absurd inputs",
               SLIPD_FIELD(CycleParams, tau_max_nm),
               SLIPD_FIELD(CycleParams, torque_rate_max_nm_per_s),
               SLIPD_FIELD(CycleParams, nominal_dt_s),
               SLIPD_FIELD(CycleParams, traction_every),
               SLIPD_FIELD(CycleParams, tracking_error_max_m),
               SLIPD_FIELD(CycleParams, heading_error_max_rad),
               SLIPD_FIELD(CycleParams, weight_norm_max),
               SLIPD_FIELD(CycleParams, dt_max_s),
               SLIPD_FIELD(CycleParams, wheel_speed_max_mps),
               SLIPD_FIELD(CycleParams, compensation));

  py::dict status_codes;
  for (int i = 0; i < kCycleStatusCount; ++i)
    status_codes[cycle_status_name(static_cast<CycleStatus>(i))] = i;
  m.attr("CYCLE_STATUS") = status_codes;
  m.attr("CYCLE_COLUMNS") = column_list(kCycleColumns.data(), kCycleColumns.size());
  m.attr("CYCLE_WIDTH") = kCycleWidth;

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
           "controller and estimator (a slipd_core.Estimator, e.g. slipd.estimation.CoreEstimator):\n"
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
           "The plan's governor (a slipd_core.Governor, or None), braked at stop_decel_mps2 on\n"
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
}
