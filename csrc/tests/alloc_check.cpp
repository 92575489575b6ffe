// Proves the real-time paths never touch the heap. Two independent guards:
//  1. Eigen's EIGEN_RUNTIME_NO_MALLOC: with set_is_malloc_allowed(false) any
//     Eigen allocation fails an eigen_assert (assertions are on in this build).
//  2. malloc itself is interposed and counted, which also catches operator new,
//     std containers and anything else in libstdc++.
// Exit status 0 and "allocations in hot paths: 0" means clean.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
}

static bool g_counting = false;
static long g_allocations = 0;

extern "C" void* malloc(std::size_t n) noexcept {
  if (g_counting) ++g_allocations;
  return __libc_malloc(n);
}
extern "C" void* calloc(std::size_t a, std::size_t b) noexcept {
  if (g_counting) ++g_allocations;
  return __libc_calloc(a, b);
}
extern "C" void* realloc(void* p, std::size_t n) noexcept {
  if (g_counting) ++g_allocations;
  return __libc_realloc(p, n);
}
extern "C" int posix_memalign(void** out, std::size_t align, std::size_t n) noexcept {
  if (g_counting) ++g_allocations;
  *out = __libc_memalign(align, n);
  return *out ? 0 : 12;
}
extern "C" void* aligned_alloc(std::size_t align, std::size_t n) noexcept {
  if (g_counting) ++g_allocations;
  return __libc_memalign(align, n);
}

#include <Eigen/Core>

#include <vector>

#include "slipd/controller.hpp"
#include "slipd/cycle.hpp"
#include "slipd/estimator.hpp"
#include "slipd/governor.hpp"
#include "slipd/plant.hpp"
#include "slipd/sensors.hpp"
#include "slipd/sim.hpp"
#include "slipd/drive_link.hpp"
#include "slipd/rt_loop.hpp"
#include "slipd/timer.hpp"
#include "slipd/wit.hpp"
#include "slipd/traction.hpp"

using namespace slipd;

namespace {

struct Guard {
  const char* what;
  long before;
  explicit Guard(const char* w) : what(w), before(g_allocations) {
    Eigen::internal::set_is_malloc_allowed(false);
    g_counting = true;
  }
  ~Guard() {
    g_counting = false;
    Eigen::internal::set_is_malloc_allowed(true);
    std::printf("%-44s allocations: %ld\n", what, g_allocations - before);
  }
};

RbfLayout grid_layout(int levels) {
  RbfLayout l;
  int n = 0;
  for (int a = 0; a < levels; ++a)
    for (int b = 0; b < levels; ++b)
      for (int c = 0; c < levels; ++c)
        for (int d = 0; d < levels; ++d) {
          const double s = 2.0 / (levels - 1);
          l.centres.row(n) << 0, 0, 0, 0, -1 + a * s, -1 + b * s, -1 + c * s, -1 + d * s;
          l.widths(n) = s;
          ++n;
        }
  l.n_nodes = n;
  return l;
}

RbfLayout scattered_layout(int n) {
  RbfLayout l;
  l.n_nodes = n;
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < kInputDim; ++i) l.centres(j, i) = std::sin(1.3 * j + 0.7 * i);
    l.widths(j) = 0.8 + 0.01 * j;
  }
  return l;
}

// Governor tables for an arc of radius 2 m and length 2 m traversed in 3 s
// with a smoothstep profile (what slipd.governor builds from a Trajectory).
struct ArcTables {
  std::vector<double> s, v, a, x, y, th, k, dk, gx, gy, gc, gsn;
  GovernorTables view;
  ArcTables() {
    const double radius = 2.0, length = 2.0, duration = 3.0, dt = 1e-3;
    const int n = 3001;
    for (int i = 0; i <= n; ++i) {
      const double u = std::fmin(i * dt / duration, 1.0);
      const double si = length * u * u * (3.0 - 2.0 * u);
      s.push_back(si);
      v.push_back(length * 6.0 * u * (1.0 - u) / duration);
      a.push_back(u < 1.0 ? length * (6.0 - 12.0 * u) / (duration * duration) : 0.0);
      x.push_back(radius * std::sin(si / radius));
      y.push_back(radius * (1.0 - std::cos(si / radius)));
      th.push_back(si / radius);
      k.push_back(1.0 / radius);
      dk.push_back(0.0);
    }
    const int m = 201;
    for (int j = 0; j < m; ++j) {
      const double sj = length * j / (m - 1);
      gx.push_back(radius * std::sin(sj / radius));
      gy.push_back(radius * (1.0 - std::cos(sj / radius)));
      gc.push_back(std::cos(sj / radius));
      gsn.push_back(std::sin(sj / radius));
    }
    view = GovernorTables{s.data(), v.data(), a.data(), x.data(), y.data(), th.data(),
                          k.data(), dk.data(), s.size(), gx.data(), gy.data(), gc.data(),
                          gsn.data(), gx.size(), length / (m - 1), length, duration, dt};
  }
};

}  // namespace

int main() {
  // Calibrate: the counter must see an allocation made through operator new.
  {
    g_counting = true;
    int* probe = new int(7);
    g_counting = false;
    const bool seen = g_allocations == 1;
    delete probe;
    g_allocations = 0;
    if (!seen) {
      std::printf("allocation counter is not interposed; check is void\n");
      return 2;
    }
  }
  RobotParams robot;
  robot.wheel_inertia_kg_m2 = 0.05;
  Gains gains;
  gains.w_max = 0.5;  // small, so the projection branch runs too
  const Reference ref{0.5, 0.1, 0.05, 1.0, 0.2, 0.5, 0.1};
  const PoseMeasurement pose{0.45, 0.12, 0.0};
  const Vec2 nu(0.9, 1.0);

  const ControllerKind kinds[] = {ControllerKind::kNN, ControllerKind::kPD,
                                  ControllerKind::kNNNoRobust, ControllerKind::kCT,
                                  ControllerKind::kNNResidual};
  const char* names[] = {"nn", "pd", "nn-norobust", "ct", "nn-residual"};
  for (int k = 0; k < 5; ++k) {
    for (int variant = 0; variant < 2; ++variant) {
      const RbfLayout layout = variant == 0 ? grid_layout(3) : scattered_layout(40);
      Controller c(kinds[k], robot, gains, layout);
      StepDiagnostics d;
      char label[64];
      std::snprintf(label, sizeof label, "Controller::step %s (%s)", names[k],
                    variant == 0 ? "grid" : "scattered");
      {
        Guard g(label);
        for (int i = 0; i < 2000; ++i) {
          c.step(ref, pose, nu, 1e-3, d);
          c.step_wheel(nu, Vec2(1.0, 1.1), Vec2(0.2, 0.3), 1e-3, d);
        }
        Gains g2 = gains;
        g2.kv = Vec2(60.0, 60.0);
        c.set_gains(g2);
      }
    }
  }

  TractionPlantParams tp;
  tp.floor.n_patches = 1;
  tp.floor.patches[0] = Patch{2.0, 3.0, -10.0, 10.0, kIce};
  tp.disturbance_amplitude_nm = 0.2;
  TractionPlant traction(tp);
  {
    Guard g("TractionPlant::step");
    for (int i = 0; i < 2000; ++i) traction.step(Vec2(2.0, 2.1), 1e-3);
  }
  PaperPlant paper(PaperPlantParams{});
  {
    Guard g("PaperPlant::step");
    for (int i = 0; i < 2000; ++i) paper.step(Vec2(0.1, 0.1), 1e-3);
  }
  SensorParams sp;
  sp.imu_yaw_noise_rad = 0.001;
  sp.position_noise_m = 0.001;
  sp.delay_steps = 5;
  SensorModel sensors(sp);
  {
    Guard g("SensorModel::measure");
    for (int i = 0; i < 2000; ++i) sensors.measure(traction.state(), 1e-3);
  }

  const long n = 3000;
  double* refs = static_cast<double*>(std::calloc(7 * n, sizeof(double)));
  double* hist = static_cast<double*>(std::calloc(kHistoryWidth * n, sizeof(double)));
  for (long i = 0; i < n; ++i) {
    refs[7 * i + 0] = 1e-3 * i;
    refs[7 * i + 3] = 1.0;
  }
  Controller sim_ctrl(ControllerKind::kNN, robot, gains, grid_layout(2));
  TractionPlant sim_plant(tp);
  {
    Guard g("simulate (3000 steps, traction)");
    simulate(sim_ctrl, sim_plant, sensors, ReferenceMode::kPose, refs, n, 1e-3, hist);
  }

  Estimator est(EstimatorConfig{});
  {
    Guard g("Estimator::update + add_fix (fixes, IMU gaps)");
    EstimatorOutput out;
    for (int i = 0; i < 6000; ++i) {
      const double t = 1e-3 * i;
      const double yaw = (i / 500) % 2 == 0 ? 0.1 * t : std::nan("");
      est.update(t, 1e-3, 1.0, 1.1, yaw, 0.1, out);
      if (i % 20 == 10) est.add_fix(out.x_m + 0.001, out.y_m, t - 0.03, 0.005);
    }
    for (int i = 0; i < 100; ++i) est.add_fix(0.0, 0.0, 0.0, 0.005);  // overflows the queue
    est.update(6.0, 1e-3, 1.0, 1.0, 0.0, 0.0, out);
    est.reset(0.0, 0.0, 0.0, false);
  }

  const ArcTables arc;
  Governor gov(GovernorParams{}, arc.view);
  {
    Guard g("Governor::update/stop/reset");
    for (int run = 0; run < 3; ++run) {
      for (int i = 0; i < 5000; ++i) {
        const GovernorOutput& o = gov.output();
        // Grip dropping to ice and back, the robot stuck for a while (lead
        // reaches lead_max), bad inputs and a bad period now and then.
        const double mu = (i / 500) % 2 ? 0.05 : 1.0;
        const bool stuck = i > 1000 && i < 1500;
        const double x = stuck ? 0.0 : o.ref[0], y = stuck ? 0.0 : o.ref[1];
        const double dt = i % 997 == 0 ? 0.0 : 1e-3;
        const double conf = i % 101 == 0 ? NAN : 0.5;
        if (run == 1 && i == 2500) gov.stop(1.0);
        gov.update(dt, i % 89 == 0 ? NAN : x, y, o.ref[3], i % 53 == 0 ? INFINITY : mu, conf);
      }
      gov.reset();
    }
  }

  // Traction estimator on the plant's measurements: rolling, sliding onto the
  // ice patch, held fixes, a period change (coefficients recomputed), bad input
  // and both resets.
  TractionPlant tr_plant(tp);
  SensorModel tr_sensors(sp);
  TractionEstimator tr_est(TractionEstimatorParams{});
  {
    Guard g("TractionEstimator::update + reset");
    for (int i = 0; i < 4000; ++i) {
      const Measurement& m = tr_sensors.measure(tr_plant.state(), 1e-3);
      const double tau = i < 2000 ? 3.0 : 12.0;
      const double dt = i % 500 == 499 ? 2e-3 : 1e-3;
      tr_est.update(dt, tau, tau, m.wheel_speed_radps(0), m.wheel_speed_radps(1),
                    m.position_m(0), m.position_m(1), m.yaw_rad, m.yaw_rate_radps, i % 5 == 0);
      tr_plant.step(Vec2(tau, tau), 1e-3);
    }
    tr_est.update(1e-3, std::nan(""), 0, 0, 0, 0, 0, 0, 0, true);
    tr_est.update(0.0, 0, 0, 0, 0, 0, 0, 0, 0, true);
    tr_est.reset(0.1, 0.2, 0.3);
    tr_est.update(1e-3, 1, 1, 2, 2, 0.1, 0.2, 0.3, 0.0, true);
    tr_est.reset();
  }

  // The whole period: estimator, traction estimator, governor or an external
  // row, controller, limiter, checks; bad input, arming, fixes from the
  // caller, then simulate_cycle on the traction plant, governed and not.
  Controller cyc_ctrl(ControllerKind::kNN, robot, gains, grid_layout(3));
  CycleParams cp;
  cp.weight_norm_max = 1e9;
  cp.tracking_error_max_m = 1e3;
  cp.heading_error_max_rad = 10.0;
  static Estimator cyc_est{EstimatorConfig{}};
  static Cycle cycle(cyc_ctrl, cyc_est, TractionEstimatorParams{}, cp);
  gov.reset();
  {
    Guard g("Cycle::step/add_fix/arm (governed, external)");
    double row[kCycleWidth];
    CycleOutput out;
    CycleInput in;
    in.powered = true;
    cycle.arm();
    for (int i = 0; i < 6000; ++i) {
      in.t_s = 1e-3 * i;
      in.dt_s = i % 777 == 0 ? -1.0 : 1e-3;
      in.nu_l_mps = i % 555 == 0 ? std::nan("") : 0.5;
      in.nu_r_mps = 0.52;
      in.imu_yaw_rad = (i / 700) % 2 ? std::nan("") : 0.01;
      in.imu_rate_radps = (i / 700) % 2 ? std::nan("") : 0.0;
      in.control = i > 20;
      in.governed = i < 3000;
      in.stopping = i > 2500 && i < 3000;
      if (i == 0) cycle.set_governor(&gov, 0.5);
      in.ref = refs + 7 * (i % n);
      in.ref_final = false;
      if (i % 10 == 3) cycle.add_fix(0.0005 * i, 0.0, in.t_s - 0.002, 0.002);
      if (i == 4000) cycle.zero_torque();
      cycle.step(in, out, row);
    }
    cycle.set_torque_sent(0.0, 0.0);
    cycle.set_governor(nullptr, 0.0);
  }
  TractionPlant cyc_plant(tp);
  double* prows = static_cast<double*>(std::calloc(kPlantWidth * n, sizeof(double)));
  double* crows = static_cast<double*>(std::calloc(kCycleWidth * n, sizeof(double)));
  {
    Guard g("simulate_cycle (3000 steps, ref and governed)");
    cycle.arm();
    simulate_cycle(cycle, cyc_plant, sensors, refs, n, 1e-3, 0.002, prows, crows);
    gov.reset();
    cycle.set_governor(&gov, 0.5);
    simulate_cycle(cycle, cyc_plant, sensors, nullptr, n, 1e-3, 0.002, prows, crows);
  }
  {
    // The same period with the kinematic compensation on (compensation.hpp).
    CycleParams cpc = cp;
    cpc.compensation.enabled = true;
    static Estimator comp_est{EstimatorConfig{}};
    static Cycle comp_cycle(cyc_ctrl, comp_est, TractionEstimatorParams{}, cpc);
    TractionPlant comp_plant(tp);
    Guard g("simulate_cycle with compensation (3000 steps)");
    comp_cycle.arm();
    simulate_cycle(comp_cycle, comp_plant, sensors, refs, n, 1e-3, 0.002, prows, crows);
    comp_cycle.compensation_state();
  }
  std::free(prows);
  std::free(crows);

  // The hardware boundary, the IMU stream and the real-time loop's period
  // (lockstep: frames fed, torques encoded for the caller).
  {
    static OdriveLink link(1, 2, WheelScale{1, 20.0, 0.0625}, WheelScale{-1, 20.0, 0.0625});
    static WitStream wit;
    RtLoopParams rp;
    rp.supervisor_timeout_s = 0.05;
    rp.max_duration_s = 0.3;  // the wheels never stand here: each stop ends on its bound
    rp.fix_timeout_s = 0.0;
    static Estimator rt_est{EstimatorConfig{}};
    static Cycle rt_cycle(cyc_ctrl, rt_est, TractionEstimatorParams{}, cp);
    static RtLoop rt(rt_cycle, link, nullptr, -1, rp, 1024);
    // an ungoverned plan's grid along the arc, with its arc length per row
    const std::size_t n_rows = arc.s.size();
    std::vector<double> grid(n_rows * 7), grid_s(arc.s);
    for (std::size_t r = 0; r < n_rows; ++r) {
      const double g[7] = {arc.x[r], arc.y[r], arc.th[r], arc.v[r], arc.v[r] * arc.k[r],
                           arc.a[r], arc.a[r] * arc.k[r]};
      std::memcpy(&grid[r * 7], g, sizeof g);
    }
    std::uint8_t pkt[11] = {0x55, 0x53, 1, 0, 2, 0, 3, 0, 0, 0, 0};
    for (int i = 0; i < 10; ++i) pkt[10] = static_cast<std::uint8_t>(pkt[10] + pkt[i]);
    unsigned refs_seen = 0, faults_seen = 0;
    Guard g("OdriveLink/WitStream/RtLoop::step_once (every mode and stop)");
    auto cmd = [](RtCommandKind k, double t) {
      RtCommand c;
      c.kind = k;
      c.t_s = t;
      return c;
    };
    for (int i = 0; i < 7000; ++i) {
      const double t = 1.0 + 1e-3 * i;
      const int phase = i / 1000, k = i % 1000;
      bool beat = true;
      if (k == 0) {
        rt.command(cmd(RtCommandKind::kReset, t));
        rt.command(cmd(RtCommandKind::kArm, t));
      }
      if (k == 5) {
        RtCommand c = cmd(RtCommandKind::kPlan, t);
        c.seq = static_cast<std::uint64_t>(phase + 1);
        if (phase == 0 || phase == 4) {
          c = cmd(RtCommandKind::kVelocity, t);  // velocity mode, a timeout in phase 0
          c.v_mps = 0.3;
          c.w_radps = 0.2;
          c.timeout_s = phase == 0 ? 0.3 : 0.0;
        } else if (phase == 2 || phase == 6) {
          gov.reset();
          c.governor = &gov;
          c.decel_mps2 = 1.0;
        } else {
          c.grid = grid.data();
          c.s_m = grid_s.data();
          c.rows = static_cast<int>(n_rows);
        }
        rt.command(c);
      }
      if (k == 600) {
        if (phase == 1 || phase == 2) {  // category 1 faults: path brake, governor stop
          RtCommand c = cmd(RtCommandKind::kFault, t);
          c.fault_code = fault::kTrackingError;
          rt.command(c);
        } else if (phase == 3) {  // an operator stop with its stop grid
          RtCommand c = cmd(RtCommandKind::kStopPlan, t);
          c.grid = grid.data() + 7 * 700;
          c.rows = static_cast<int>(n_rows) - 700;
          c.start_index = 700;
          rt.command(c);
          rt.command(cmd(RtCommandKind::kStop, t));
        } else if (phase == 5) {
          rt.command(cmd(RtCommandKind::kEstop, t));
        } else {
          rt.command(cmd(RtCommandKind::kStop, t));
        }
      }
      if (k == 300) {
        RtCommand c = cmd(RtCommandKind::kTauScale, t);
        c.value = 0.5;
        rt.command(c);
        c = cmd(RtCommandKind::kTauMax, t);  // set_gains' tau_max under the derate
        c.value = phase % 2 ? 4.0 : 5.0;
        rt.command(c);
        c = cmd(RtCommandKind::kImuFd, t);  // the IMU handed over again (none here)
        c.fd = -1;
        rt.command(c);
      }
      if (phase == 4 && k > 500) beat = false;  // the supervisor goes silent
      const bool on_time = !(phase == 6 && k > 800);  // an overrun streak
      for (int node = 1; node <= 2; ++node) {
        CanFrame f;
        f.id = static_cast<std::uint32_t>(node << 5 | 0x09);
        f.dlc = 8;
        const float pos = 0.001f * i, vel_rev = 0.5f;
        std::memcpy(f.data, &pos, 4);
        std::memcpy(f.data + 4, &vel_rev, 4);
        link.feed(f, t);
        CanFrame hb;
        hb.id = static_cast<std::uint32_t>(node << 5 | 0x01);
        hb.dlc = 8;
        hb.data[4] = 8;
        link.feed(hb, t);
        CanFrame sdo;
        sdo.id = static_cast<std::uint32_t>(node << 5 | 0x05);
        sdo.dlc = 8;
        link.feed(sdo, t);  // queued for the supervisor (full: counted)
      }
      wit.feed(pkt, i % 2 ? 11 : 5, t);
      if (beat) rt.beat(t);
      rt.step_once(t, on_time);
      RtEvent e;
      while (rt.pop_event(e)) {
        if (e.code == RtEventCode::kStopBegun) refs_seen |= 1u << e.reference;
        if (e.code == RtEventCode::kFault) faults_seen |= 1u << (e.fault % 32);
      }
      TimedFrame tf;
      if (i % 3 == 0)
        while (link.queue().pop(tf)) {
        }
    }
    double rows[4 * kRtRowWidth];
    std::uint64_t next = 0;
    rt.rows_since(0, rows, 4, next);
    rt.snapshot();
    // every reference a stop brakes with, and the faults driven above
    std::printf("RtLoop stop references seen 0x%x, faults seen 0x%x\n", refs_seen, faults_seen);
    if (refs_seen != 0x1f) ++g_allocations;  // counted as a failure: a mode went unexercised
  }

  RateTimer timer(200000);  // 200 us
  {
    Guard g("RateTimer::wait + stats");
    for (int i = 0; i < 200; ++i) timer.wait();
    timer.stats();
  }
  std::free(refs);
  std::free(hist);
  std::printf("allocations in hot paths: %ld\n", g_allocations);
  return g_allocations == 0 ? 0 : 1;
}
