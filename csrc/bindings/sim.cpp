// The simulation: friction surfaces and floors, the two plants, the sensor
// models and the closed loops (simulate, simulate_cycle).
#include "bindings.hpp"
#include "common.hpp"
#include "slipd/friction.hpp"
#include "slipd/plant.hpp"
#include "slipd/sensors.hpp"
#include "slipd/sim.hpp"

namespace py = pybind11;
using namespace slipd;
using namespace slipd::bindings;

void bind_sim(py::module_& m) {
  m.attr("MAX_DELAY_STEPS") = kMaxDelaySteps;
  m.attr("MAX_PATCHES") = kMaxPatches;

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

  params_class(m, "PaperPlantParams",
               "PaperPlant model: robot, slip profile, Coulomb friction, disturbance (SI units)",
               SLIPD_FIELD(PaperPlantParams, robot),
               SLIPD_FIELD(PaperPlantParams, slip_amplitude),
               SLIPD_FIELD(PaperPlantParams, coulomb_n),
               SLIPD_FIELD(PaperPlantParams, disturbance_amplitude),
               SLIPD_FIELD(PaperPlantParams, disturbance_freq_radps),
               SLIPD_FIELD(PaperPlantParams, substep_s));
  py::class_<PaperPlant, Plant>(m, "PaperPlant", "Paper Eq. 1-7 with the prescribed slip profile")
      .def(py::init([](const PaperPlantParams& p) {
        if (Check c = validate_robot(p.robot); !c.ok) raise_check("robot parameter", c);
        if (!(p.substep_s > 0)) throw py::value_error("substep_s must be > 0 s");
        return new PaperPlant(p);
      }))
      .def("slip_of", [](const PaperPlant& p, const py::object& nu) {
        return vec_out(p.slip_of(vec2(nu, "nu")));
      });

  params_class(m, "TractionPlantParams",
               "TractionPlant model: robot, wheel friction, drag, contact, floor (SI units)",
               SLIPD_FIELD(TractionPlantParams, robot),
               SLIPD_FIELD(TractionPlantParams, driven_load_share),
               SLIPD_FIELD(TractionPlantParams, gravity_mps2),
               SLIPD_FIELD(TractionPlantParams, wheel_viscous_nms),
               SLIPD_FIELD(TractionPlantParams, wheel_coulomb_nm),
               SLIPD_FIELD(TractionPlantParams, coulomb_smoothing_radps),
               SLIPD_FIELD(TractionPlantParams, body_drag_ns_per_m),
               SLIPD_FIELD(TractionPlantParams, yaw_drag_nms),
               SLIPD_FIELD(TractionPlantParams, disturbance_amplitude_nm),
               SLIPD_FIELD(TractionPlantParams, disturbance_freq_radps),
               SLIPD_FIELD(TractionPlantParams, slip_speed_floor_mps),
               SLIPD_FIELD(TractionPlantParams, relaxation_length_m),
               SLIPD_FIELD(TractionPlantParams, substep_s),
               SLIPD_FIELD(TractionPlantParams, floor));
  py::class_<TractionPlant, Plant>(m, "TractionPlant",
                                   "Wheel inertia + Burckhardt contact + rigid body")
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

  params_class(m, "SensorParams",
               "SensorModel noise, bias, resolution, rate and delay (SI units)",
               SLIPD_FIELD(SensorParams, encoder_counts_per_rev),
               SLIPD_FIELD(SensorParams, speed_filter_tau_s),
               SLIPD_FIELD(SensorParams, imu_yaw_noise_rad),
               SLIPD_FIELD(SensorParams, imu_yaw_bias_rad),
               SLIPD_FIELD(SensorParams, imu_rate_noise_radps),
               SLIPD_FIELD(SensorParams, imu_rate_bias_radps),
               SLIPD_FIELD(SensorParams, position_noise_m),
               SLIPD_FIELD(SensorParams, position_period_steps),
               SLIPD_FIELD(SensorParams, delay_steps),
               SLIPD_FIELD(SensorParams, seed));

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

  m.attr("PLANT_COLUMNS") = column_list(kPlantColumns.data(), kPlantColumns.size());
  m.attr("PLANT_WIDTH") = kPlantWidth;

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
}
