#include "slipd/sim.hpp"

namespace slipd {
namespace {

void put(double* row, int offset, const Vec2& v) {
  row[offset] = v(0);
  row[offset + 1] = v(1);
}
void put(double* row, int offset, const Vec3& v) {
  row[offset] = v(0);
  row[offset + 1] = v(1);
  row[offset + 2] = v(2);
}

}  // namespace

void simulate(Controller& controller, Plant& plant, SensorModel& sensors, ReferenceMode mode,
              const double* ref, long n, double dt, double* history) {
  sensors.reset(plant.state());
  const double radius = controller.robot().wheel_radius_m;
  const Mat2 lambda = controller.gains().lambda;
  StepDiagnostics d;
  for (long k = 0; k < n; ++k) {
    const PlantState& truth = plant.state();
    const Measurement m = sensors.measure(truth, dt);
    const Vec2 nu_meas = radius * m.wheel_speed_radps;
    double* row = history + k * kHistoryWidth;
    Vec3 ref_pose = Vec3::Zero();
    if (mode == ReferenceMode::kPose) {
      const double* q = ref + 7 * k;
      const Reference r{q[0], q[1], q[2], q[3], q[4], q[5], q[6]};
      ref_pose = Vec3(q[0], q[1], q[2]);
      controller.step(r, PoseMeasurement{m.position_m(0), m.position_m(1), m.yaw_rad}, nu_meas,
                      dt, d);
    } else {
      const double* q = ref + 4 * k;
      controller.step_wheel(nu_meas, Vec2(q[0], q[1]), Vec2(q[2], q[3]), dt, d);
    }
    row[0] = truth.t_s;
    put(row, 1, truth.pose);
    put(row, 4, Vec3(m.position_m(0), m.position_m(1), m.yaw_rad));
    put(row, 7, ref_pose);
    put(row, 10, truth.body);
    put(row, 12, Vec2(radius * truth.wheel_omega));
    put(row, 14, nu_meas);
    put(row, 16, d.nu_c);
    put(row, 18, d.dnu_c);
    put(row, 20, d.tau);
    put(row, 22, d.r);
    put(row, 24, d.e);
    put(row, 26, d.g_hat);
    put(row, 28, plant.required_torque(d.dnu_c + lambda * d.de));
    put(row, 30, d.robust);
    row[32] = d.weight_norm;
    put(row, 33, truth.slip);
    put(row, 35, Vec2(d.saturated[0] ? 1.0 : 0.0, d.saturated[1] ? 1.0 : 0.0));
    put(row, 37, d.pose_error);
    row[40] = static_cast<double>(d.status);
    put(row, 41, truth.mu_available);
    put(row, 43, truth.contact_force);
    plant.step(d.tau, dt);
  }
}

long simulate_cycle(Cycle& cycle, Plant& plant, SensorModel& sensors, const double* ref, long n,
                    double dt, double fix_sigma_m, double* plant_rows, double* cycle_rows) {
  sensors.reset(plant.state());
  const double radius = cycle.controller().robot().wheel_radius_m;
  const SensorParams& sp = sensors.params();
  const long fix_every = sp.position_period_steps > 0 ? sp.position_period_steps : 1;
  CycleInput in;
  in.powered = true;
  in.control = true;
  in.governed = ref == nullptr;
  CycleOutput out;
  for (long k = 0; k < n; ++k) {
    const PlantState& truth = plant.state();
    const Measurement m = sensors.measure(truth, dt);
    if (k % fix_every == 0)
      cycle.add_fix(m.position_m(0), m.position_m(1), truth.t_s - sp.delay_steps * dt,
                    fix_sigma_m);
    in.t_s = truth.t_s;
    in.dt_s = dt;
    in.nu_l_mps = radius * m.wheel_speed_radps(0);
    in.nu_r_mps = radius * m.wheel_speed_radps(1);
    in.imu_yaw_rad = m.yaw_rad;
    in.imu_rate_radps = m.yaw_rate_radps;
    if (ref != nullptr) {
      in.ref = ref + 7 * k;
      in.ref_final = k == n - 1;
    }
    double* prow = plant_rows + k * kPlantWidth;
    prow[0] = truth.t_s;
    put(prow, 1, truth.pose);
    put(prow, 4, Vec3(m.position_m(0), m.position_m(1), m.yaw_rad));
    put(prow, 7, truth.body);
    put(prow, 9, Vec2(radius * truth.wheel_omega));
    put(prow, 11, truth.slip);
    put(prow, 13, truth.mu_available);
    put(prow, 15, truth.contact_force);
    const CycleStatus s = cycle.step(in, out, cycle_rows + k * kCycleWidth);
    if (s != CycleStatus::kOk) return k + 1;
    plant.step(Vec2(out.tau_l_nm, out.tau_r_nm), dt);
  }
  return n;
}

}  // namespace slipd
