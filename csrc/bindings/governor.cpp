// The traction-aware reference governor, its parameters and output.
#include <limits>

#include "bindings.hpp"
#include "common.hpp"
#include "slipd/governor.hpp"

namespace py = pybind11;
using namespace slipd;
using namespace slipd::bindings;

namespace {

// The wording of slipd.governor.GovernorParams.__post_init__, the value as
// Python's repr: "GovernorParams.margin must be finite and > 0, got -0.1".
[[noreturn]] void raise_governor_params(const Check& c) {
  throw py::value_error(std::string("GovernorParams.") + c.name + " " + c.reason + ", got " +
                        py::repr(py::float_(c.value)).cast<std::string>());
}


py::tuple governor_scalars(const GovernorOutput& o) {
  return py::make_tuple(o.ref[0], o.ref[1], o.ref[2], o.ref[3], o.ref[4], o.ref[5], o.ref[6],
                        o.time_scale, o.lead_m, o.virtual_time_s, o.done);
}

}  // namespace

void bind_governor(py::module_& m) {
  params_class(m, "GovernorParams",
               "Reference governor tuning (SI units); see slipd.governor",
               SLIPD_FIELD(GovernorParams, margin),
               SLIPD_FIELD(GovernorParams, brake_margin),
               SLIPD_FIELD(GovernorParams, driven_load_share),
               SLIPD_FIELD(GovernorParams, gravity_mps2),
               SLIPD_FIELD(GovernorParams, drag_per_mass_1ps),
               SLIPD_FIELD(GovernorParams, probe_gain),
               SLIPD_FIELD(GovernorParams, lead_target_m),
               SLIPD_FIELD(GovernorParams, lead_gain_1ps),
               SLIPD_FIELD(GovernorParams, lead_max_m),
               SLIPD_FIELD(GovernorParams, wait_decel_mps2),
               SLIPD_FIELD(GovernorParams, mu_floor),
               SLIPD_FIELD(GovernorParams, mu_cap),
               SLIPD_FIELD(GovernorParams, probing),
               SLIPD_FIELD(GovernorParams, mu_assured),
               SLIPD_FIELD(GovernorParams, grip_hold_m),
               SLIPD_FIELD(GovernorParams, grip_fade_m),
               SLIPD_FIELD(GovernorParams, probe_accept),
               SLIPD_FIELD(GovernorParams, probe_lead_s),
               SLIPD_FIELD(GovernorParams, probe_duration_s),
               SLIPD_FIELD(GovernorParams, probe_jerk_mps3),
               SLIPD_FIELD(GovernorParams, probe_min_speed_mps),
               SLIPD_FIELD(GovernorParams, probe_confidence_max));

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
}
