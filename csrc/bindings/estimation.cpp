// The pose / velocity / slip estimator and the per-wheel traction estimator.
#include "bindings.hpp"
#include "common.hpp"
#include "slipd/estimator.hpp"
#include "slipd/traction.hpp"

namespace py = pybind11;
using namespace slipd;
using namespace slipd::bindings;

void bind_estimation(py::module_& m) {
  params_class(m, "TractionEstimatorParams",
               "Model and tuning of TractionEstimator (SI units); defaults and meanings as\n"
               "slipd.traction.TractionEstimatorParams. Validated when an estimator is built.",
               SLIPD_FIELD(TractionEstimatorParams, wheel_radius_m),
               SLIPD_FIELD(TractionEstimatorParams, track_m),
               SLIPD_FIELD(TractionEstimatorParams, mass_kg),
               SLIPD_FIELD(TractionEstimatorParams, yaw_inertia_kg_m2),
               SLIPD_FIELD(TractionEstimatorParams, wheel_inertia_kg_m2),
               SLIPD_FIELD(TractionEstimatorParams, driven_load_share),
               SLIPD_FIELD(TractionEstimatorParams, gravity_mps2),
               SLIPD_FIELD(TractionEstimatorParams, body_drag_ns_per_m),
               SLIPD_FIELD(TractionEstimatorParams, yaw_drag_nms),
               SLIPD_FIELD(TractionEstimatorParams, wheel_viscous_nms),
               SLIPD_FIELD(TractionEstimatorParams, wheel_coulomb_nm),
               SLIPD_FIELD(TractionEstimatorParams, coulomb_smoothing_radps),
               SLIPD_FIELD(TractionEstimatorParams, mu_prior),
               SLIPD_FIELD(TractionEstimatorParams, mu_floor),
               SLIPD_FIELD(TractionEstimatorParams, body_force_weight),
               SLIPD_FIELD(TractionEstimatorParams, position_bandwidth_radps),
               SLIPD_FIELD(TractionEstimatorParams, yaw_rate_bandwidth_radps),
               SLIPD_FIELD(TractionEstimatorParams, wheel_bandwidth_radps),
               SLIPD_FIELD(TractionEstimatorParams, bias_tau_s),
               SLIPD_FIELD(TractionEstimatorParams, force_filter_tau_s),
               SLIPD_FIELD(TractionEstimatorParams, slip_threshold),
               SLIPD_FIELD(TractionEstimatorParams, slip_speed_threshold_mps),
               SLIPD_FIELD(TractionEstimatorParams, slip_speed_floor_mps),
               SLIPD_FIELD(TractionEstimatorParams, slide_min_mu),
               SLIPD_FIELD(TractionEstimatorParams, slide_confirm_s),
               SLIPD_FIELD(TractionEstimatorParams, slide_noise_sigmas),
               SLIPD_FIELD(TractionEstimatorParams, slide_inertia_error),
               SLIPD_FIELD(TractionEstimatorParams, slide_mass_error),
               SLIPD_FIELD(TractionEstimatorParams, fix_noise_tau_s),
               SLIPD_FIELD(TractionEstimatorParams, wheel_accel_filter_tau_s),
               SLIPD_FIELD(TractionEstimatorParams, grip_filter_tau_s),
               SLIPD_FIELD(TractionEstimatorParams, grip_gain_tau_s),
               SLIPD_FIELD(TractionEstimatorParams, grip_gain_noise_m),
               SLIPD_FIELD(TractionEstimatorParams, grip_gain_max),
               SLIPD_FIELD(TractionEstimatorParams, sliding_tau_s),
               SLIPD_FIELD(TractionEstimatorParams, peak_hold_tau_s),
               SLIPD_FIELD(TractionEstimatorParams, raise_tau_s),
               SLIPD_FIELD(TractionEstimatorParams, raise_ratio),
               SLIPD_FIELD(TractionEstimatorParams, recover_ratio),
               SLIPD_FIELD(TractionEstimatorParams, recover_slip),
               SLIPD_FIELD(TractionEstimatorParams, recover_tau_s),
               SLIPD_FIELD(TractionEstimatorParams, confidence_tau_s),
               SLIPD_FIELD(TractionEstimatorParams, confidence_rise_tau_s))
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
}
