// Plain configuration structs with defaults, and the fixed sizes chosen at
// compile time. Nothing here allocates; every struct is trivially copyable so
// that a gain swap is a plain assignment.
#pragma once

#include <Eigen/Dense>
#include <array>
#include <cstdint>

namespace slipd {

// Compile-time capacity of the RBF network. The active node count is chosen at
// run time (<= kMaxNodes); storage is fixed so the step never allocates.
inline constexpr int kMaxNodes = 128;
// Network input x = [e(2), de(2), nu_c(2), dnu_c(2)] (paper Eq. 16 without the
// optional second derivative of the reference).
inline constexpr int kInputDim = 8;

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Mat2 = Eigen::Matrix2d;
using InputVec = Eigen::Matrix<double, kInputDim, 1>;
// Row-major: each centre is contiguous, so the distance loop vectorises.
using CentreMat = Eigen::Matrix<double, kMaxNodes, kInputDim, Eigen::RowMajor>;
using NodeVec = Eigen::Matrix<double, kMaxNodes, 1>;
using WeightMat = Eigen::Matrix<double, kMaxNodes, 2>;

// Robot geometry and mass (paper Table 1). SI units.
struct RobotParams {
  double mass_kg = 69.263;
  double yaw_inertia_kg_m2 = 4.729;   // Ic about the body centre
  double wheel_radius_m = 0.0625;
  double track_m = 0.412;             // wheel separation d
  double wheel_inertia_kg_m2 = 0.0;   // per wheel, rotor+gear reflected; 0 = paper model
};

enum class ControllerKind : std::uint8_t {
  kNN = 0,          // RBF network + Kv*r + sliding robust term (paper Eq. 18-20)
  kPD = 1,          // Kv*r only
  kNNNoRobust = 2,  // RBF network + Kv*r, no sliding term
  kCT = 3,          // computed torque with the nominal no-slip model + Kv*r
  // kCT's nominal model + RBF network on the residual + Kv*r + sliding term:
  // the network learns only what the model lacks.
  kNNResidual = 4,
};

// Every tunable of the controller. Validated as a whole by validate_gains();
// swapped atomically at a step boundary.
struct Gains {
  // Outer kinematic loop, paper Eq. 10. k1 [1/s], k2 [1/m^2], k3 [1/m].
  double k1 = 2.0;
  double k2 = 4.0;
  double k3 = 4.0;
  // Inner loop, paper Eq. 13-20 (wheel space).
  Mat2 lambda = Mat2::Identity() * 5.0;  // [1/s], symmetric positive definite
  Vec2 kv = Vec2(50.0, 50.0);           // [N m s/m], diagonal of Kv
  double ks = 0.5;                      // k_s = eps_N + b_d [N m]
  double phi = 0.02;                    // boundary layer [m/s]; 0 = sgn
  double adapt_gain = 100.0;            // F = adapt_gain * I_N
  double kappa = 0.01;                  // e-modification [-], >= 0
  double w_max = 200.0;                 // Frobenius projection bound; 0 = none
  double r0 = 0.0;                      // dead zone on ||r|| [m/s]
  double tau_max = 20.0;                // per-wheel torque limit [N m]
  double e_max = 0.5;                   // integral clamp on |e_i| [m]
  // Nominal model terms used by the kCT baseline.
  double coulomb_nominal_n = 0.0;       // nominal Coulomb force per wheel [N]
};

// RBF network layout. Centres live in normalised input space (each input
// divided by input_scale); widths are per node.
struct RbfLayout {
  int n_nodes = 0;
  CentreMat centres = CentreMat::Zero();
  NodeVec widths = NodeVec::Ones();
  InputVec input_scale = InputVec::Ones();

  // Filled by prepare(): when every node has the same width and the centres
  // take few distinct values per dimension (a grid), a Gaussian factorises,
  // exp(-sum_d (x_d - c_d)^2 / b^2) = prod_d exp(-(x_d - c_d)^2 / b^2), so a
  // 3^4 grid needs 16 exponentials per step instead of 81.
  // Dimensions whose centres all share one value scale every node by the
  // same factor, so only the others (active_dims) are visited per node.
  bool separable = false;
  std::array<int, kInputDim> n_levels{};
  std::array<std::array<double, kMaxNodes>, kInputDim> levels{};
  std::array<std::array<std::uint8_t, kMaxNodes>, kInputDim> level_of{};  // [dim][node]
  int n_active_dims = 0;
  std::array<int, kInputDim> active_dims{};

  void prepare();
};

// Result of validating a configuration value (gains, robot, layout, governor
// parameters). `name` points at a string literal naming the offending field;
// `reason` says what is allowed.
struct Check {
  bool ok = true;
  const char* name = "";
  const char* reason = "";
  double value = 0.0;
};

// Error codes of the real-time path. The Python edge turns them into
// exceptions; the step itself never throws.
enum class StepStatus : std::uint8_t {
  kOk = 0,
  kNonFiniteMeasurement = 1,
  kNonFiniteReference = 2,
  kNonPositiveDt = 3,
};

}  // namespace slipd
