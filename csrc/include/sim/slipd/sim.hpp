// Closed-loop simulation: controller + plant + sensors at a fixed control
// rate, many steps per call, writing every time history into a caller-owned
// row-major buffer (so the loop itself never allocates).
#pragma once

#include <array>

#include "slipd/controller.hpp"
#include "slipd/cycle.hpp"
#include "slipd/plant.hpp"
#include "slipd/sensors.hpp"

namespace slipd {

// One row per control step; values are sampled at the start of the step,
// before the plant advances under the torque computed in it.
inline constexpr std::array<HistoryColumn, 22> kHistoryColumns{{
    {"t", 0, 1},             // [s]
    {"pose", 1, 3},          // true x, y [m], theta [rad]
    {"pose_meas", 4, 3},     // measured (position fix, IMU yaw)
    {"ref_pose", 7, 3},      // reference pose (pose mode), zeros in wheel mode
    {"body", 10, 2},         // true v [m/s], w [rad/s]
    {"nu", 12, 2},           // true rim speeds r*Omega [m/s]
    {"nu_meas", 14, 2},      // measured rim speeds [m/s]
    {"nu_c", 16, 2},         // wheel speed reference [m/s]
    {"dnu_c", 18, 2},        // its derivative [m/s^2]
    {"tau", 20, 2},          // applied torque [N m]
    {"r", 22, 2},            // filtered error [m/s]
    {"e", 24, 2},            // wheel path error [m]
    {"g_hat", 26, 2},        // network (or nominal-model) output [N m]
    {"g_true", 28, 2},       // plant's required torque for dnu_c + Lambda de [N m]
    {"robust", 30, 2},       // sliding term [N m]
    {"weight_norm", 32, 1},  // ||W||_F
    {"slip", 33, 2},         // true slip ratio per wheel
    {"saturated", 35, 2},    // 1 where |tau_i| hit tau_max
    {"pose_error", 37, 3},   // (x_e, y_e, th_e)
    {"status", 40, 1},       // StepStatus code
    {"mu_available", 41, 2}, // peak mu of the floor under each wheel
    {"contact_force", 43, 2},// ground force per wheel [N]
}};
inline constexpr int kHistoryWidth = 45;

enum class ReferenceMode { kPose, kWheel };

// Run n control steps of length dt. Pose mode: ref is n x 7 row-major
// [x, y, theta, v, w, dv, dw]; wheel mode: n x 4 [nu_c(2), dnu_c(2)].
// history must hold n x kHistoryWidth doubles. Sensors are reset from the
// plant's present state first; the controller keeps its learned state.
void simulate(Controller& controller, Plant& plant, SensorModel& sensors, ReferenceMode mode,
              const double* ref, long n, double dt, double* history);

// The daemon's whole period in the loop: sensors -> Cycle (state estimator,
// traction estimator, governor or the planned row, controller, torque
// limiter) -> plant. One truth row per step (kPlantColumns, sampled at the
// start of the step like kHistoryColumns) and one Cycle telemetry row
// (kCycleColumns).
inline constexpr std::array<HistoryColumn, 8> kPlantColumns{{
    {"t", 0, 1},              // [s]
    {"pose", 1, 3},           // true x, y [m], theta [rad]
    {"pose_meas", 4, 3},      // measured (position fix, IMU yaw)
    {"body", 7, 2},           // true v [m/s], w [rad/s]
    {"nu", 9, 2},             // true rim speeds r*Omega [m/s]
    {"slip", 11, 2},          // true slip ratio per wheel
    {"mu_available", 13, 2},  // peak mu of the floor under each wheel
    {"contact_force", 15, 2}, // ground force per wheel [N]
}};
inline constexpr int kPlantWidth = 17;

// Run n periods of dt. ref: n x 7 planned rows (replayed, the last one
// final), or nullptr to take the reference from the Cycle's governor. Each new
// position fix of the sensor model (every position_period_steps) goes to the
// estimator with its time stamp (delay_steps periods old) and fix_sigma_m.
// The drives are powered and the controller runs throughout. Stops early at
// the first step whose status is not kOk (returns the steps run); plant_rows
// holds n x kPlantWidth, cycle_rows n x kCycleWidth doubles.
long simulate_cycle(Cycle& cycle, Plant& plant, SensorModel& sensors, const double* ref, long n,
                    double dt, double fix_sigma_m, double* plant_rows, double* cycle_rows);

}  // namespace slipd
