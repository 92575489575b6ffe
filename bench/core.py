"""Benchmark of the control core.

1. The C++ controller step called from Python against the plain NumPy
   reference (tests/reference) on the same inputs: median time per step and
   the speed-up (target >= 30).
2. The C++ closed-loop simulator on the traction plant at 1 kHz control:
   simulated seconds per wall second (target >= 1000), beside the same loop
   stepped from Python through the bindings.
3. The traction estimator update as the daemon's loop calls it: the core's
   update_scalars (bound once) against the Python reference
   TractionEstimator.update (tests/reference) on the same recorded inputs.

4. The reference governor's update per control period: the Python
   ReferenceGovernor.update (tests/reference) against
   CoreGovernor.update_scalars (the same law in C++, what the daemon's loop
   calls) on the same inputs.
5. The daemon's whole period in the core (slipd_core.Cycle: state
   estimator, traction estimator, governor, controller, limiter): the
   governed closed loop simulate_cycle on the traction plant at 1 kHz
   (governed_sim_realtime_factor, target >= 1000) and one Cycle.step called
   from Python with a caller-owned row (cycle_us).

All baselines are measured in the same run, because these machines are
shared and noisy. Usage: python bench/core.py [--json FILE] [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from reference.controller_ref import ReferenceController, RefGains  # noqa: E402
from reference.estimator_ref import Estimator  # noqa: E402
from reference.governor_ref import ReferenceGovernor  # noqa: E402
from reference.traction_ref import TractionEstimator  # noqa: E402

import slipd  # noqa: E402
import slipd_core  # noqa: E402
from slipd import scenarios, trajectory  # noqa: E402
from slipd.governor import CoreGovernor  # noqa: E402
from slipd.traction import CoreTractionEstimator  # noqa: E402


def ref_controller(sc: scenarios.Scenario) -> ReferenceController:
    g = sc.gains
    robot = {"mass_kg": sc.robot.mass_kg, "yaw_inertia_kg_m2": sc.robot.yaw_inertia_kg_m2,
             "wheel_radius_m": sc.robot.wheel_radius_m, "track_m": sc.robot.track_m,
             "wheel_inertia_kg_m2": sc.robot.wheel_inertia_kg_m2}
    rg = RefGains(k1=g.k1, k2=g.k2, k3=g.k3, lambda_=np.array(g.lambda_), kv=np.array(g.kv),
                  ks=g.ks, phi=g.phi, adapt_gain=g.adapt_gain, kappa=g.kappa, w_max=g.w_max,
                  r0=g.r0, tau_max=g.tau_max, e_max=g.e_max)
    lay = sc.layout
    return ReferenceController("nn", robot, rg, lay.centres, lay.widths, lay.input_scale)


def time_steps(step, inputs, repeats: int) -> float:
    """Median seconds per step over `repeats` batches."""
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for pose, nu, ref in inputs:
            step(pose, nu, ref, 1e-3)
        per.append((time.perf_counter() - t0) / len(inputs))
    return statistics.median(per)


def bench_step(repeats: int) -> dict[str, float]:
    sc = scenarios.build("floor-a")
    rng = np.random.default_rng(0)
    n = 2000
    inputs = [(rng.normal(size=3) * 0.01, 0.5 + rng.normal(size=2) * 0.1,
               np.array([0.0, 0.0, 0.0, 0.5, 0.05, 0.5, 0.1]) + rng.normal(size=7) * 0.01)
              for _ in range(n)]
    lay = sc.layout
    cpp = slipd.Controller("nn", sc.robot, sc.gains, lay.centres, lay.widths, lay.input_scale)
    ref = ref_controller(sc)
    t_cpp = time_steps(cpp.step, inputs, repeats)
    t_ref = time_steps(ref.step, inputs[: n // 10], max(3, repeats // 2))
    return {"cpp_step_us": t_cpp * 1e6, "numpy_step_us": t_ref * 1e6,
            "step_speedup_vs_numpy": t_ref / t_cpp, "n_nodes": lay.n_nodes}


def bench_sim(repeats: int) -> dict[str, float]:
    sc = scenarios.build("floor-a")
    ref = sc.reference
    sim_s = ref.shape[0] * sc.dt_s
    walls = []
    for _ in range(repeats):
        c = slipd.Controller("nn", sc.robot, sc.gains, sc.layout.centres, sc.layout.widths,
                             sc.layout.input_scale)
        plant, sensors = sc.make_plant(), slipd.SensorModel(sc.sensors)
        t0 = time.perf_counter()
        slipd.simulate(c, plant, sensors, "pose", ref, sc.dt_s)
        walls.append(time.perf_counter() - t0)
    wall = statistics.median(walls)

    # Baseline: the same closed loop stepped from Python through the bindings.
    c = slipd.Controller("nn", sc.robot, sc.gains, sc.layout.centres, sc.layout.widths,
                         sc.layout.input_scale)
    plant, sensors = sc.make_plant(), slipd.SensorModel(sc.sensors)
    sensors.reset(plant.state)
    r = sc.robot.wheel_radius_m
    n = 2000
    t0 = time.perf_counter()
    for k in range(n):
        m = sensors.measure(plant.state, sc.dt_s)
        out = c.step([m.position_m[0], m.position_m[1], m.yaw_rad], r * m.wheel_speed_radps,
                     ref[k], sc.dt_s)
        plant.step(out.tau, sc.dt_s)
    py_wall = (time.perf_counter() - t0) / n * ref.shape[0]
    return {"sim_realtime_factor": sim_s / wall, "sim_us_per_control_step": wall / ref.shape[0]
            * 1e6, "python_stepped_realtime_factor": sim_s / py_wall,
            "sim_speedup_vs_python_stepped": py_wall / wall}


def bench_cycle(repeats: int) -> dict[str, float]:
    """The governed rush on ice (floor-c-rush, 14 s at 1 kHz) through
    simulate_cycle, and Cycle.step from Python on that run's measurements."""
    from slipd import simulation

    sc = scenarios.build("floor-c-rush")
    n = sc.reference.shape[0]
    sim_s = n * sc.dt_s
    fix_sigma = max(sc.sensors.position_noise_m, 1e-3)
    walls = []
    for _ in range(repeats):
        ctrl = simulation.make_controller("nn", sc)
        cyc = simulation.make_cycle(sc, ctrl, simulation.estimator_params_for(sc))
        gov = CoreGovernor(sc.trajectory, sc.dt_s)
        cyc.set_governor(gov.core)
        plant, sensors = sc.make_plant(), slipd.SensorModel(sc.sensors)
        t0 = time.perf_counter()
        prow, crow, steps = slipd_core.simulate_cycle(cyc, plant, sensors, None, n, sc.dt_s,
                                                      fix_sigma)
        walls.append(time.perf_counter() - t0)
        assert steps == n
    wall = statistics.median(walls)

    # One step from Python, as a loop would call it, on the recorded inputs.
    cols = {name: (o, w) for name, o, w in slipd_core.CYCLE_COLUMNS}
    o_nu = cols["nu_meas"][0]
    inputs = [(float(prow[k, 0]), sc.dt_s, float(crow[k, o_nu]), float(crow[k, o_nu + 1]),
               float(prow[k, 6]), 0.0) for k in range(4000)]
    row = np.empty(slipd_core.CYCLE_WIDTH)
    per = []
    for _ in range(repeats):
        ctrl = simulation.make_controller("nn", sc)
        cyc = simulation.make_cycle(sc, ctrl, simulation.estimator_params_for(sc))
        gov = CoreGovernor(sc.trajectory, sc.dt_s)
        cyc.set_governor(gov.core)
        step = cyc.step
        t0 = time.perf_counter()
        for t, dt, nl, nr, yaw, rate in inputs:
            # positional, as the loop calls it (keywords cost ~1.5 us in pybind11)
            step(t, dt, nl, nr, yaw, rate, None, row, False, True, True, True, False, True)
        per.append((time.perf_counter() - t0) / len(inputs))
    return {"governed_sim_realtime_factor": sim_s / wall,
            "governed_sim_us_per_control_step": wall / n * 1e6,
            "cycle_us": statistics.median(per) * 1e6}


def time_updates(update, inputs, repeats: int, reset=None) -> float:
    """Median seconds per update over `repeats` batches (reset() before each)."""
    per = []
    for _ in range(repeats):
        if reset is not None:
            reset()
        t0 = time.perf_counter()
        for args in inputs:
            update(*args)
        per.append((time.perf_counter() - t0) / len(inputs))
    return statistics.median(per)


def bench_governor(repeats: int) -> dict[str, float]:
    """Per-update cost of both governors on a 5 m line, the robot 2 cm behind
    the planned reference and the grip stepping between dry and ice (so the
    limits bind and lambda < 1 part of the time)."""
    traj = trajectory.line(5.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0))
    dt = 1e-3
    planned = traj.sample_grid(dt, traj.duration_s)
    n = min(3000, planned.shape[0])
    inputs = [(dt, float(planned[k, 0]) - 0.02, float(planned[k, 1]), float(planned[k, 3]),
               0.05 if (k // 500) % 2 else 1.0, 0.8) for k in range(n)]

    py = ReferenceGovernor(traj, dt)
    core = CoreGovernor(traj, dt)
    t_py = time_updates(py.update, inputs, repeats, py.reset)
    t_core = time_updates(core.update_scalars, inputs, repeats, core.reset)
    t_core_obj = time_updates(core.update, inputs, repeats, core.reset)
    return {"py_governor_us": t_py * 1e6, "core_governor_scalars_us": t_core * 1e6,
            "core_governor_update_us": t_core_obj * 1e6,
            "governor_speedup_vs_python": t_py / t_core}


def bench_traction(repeats: int) -> dict[str, float]:
    # Inputs recorded from the traction plant on a wet floor under a torque
    # ramp (rolling, then sliding), fixes every 5th period as from a slower
    # position sensor.
    plant = slipd.TractionPlant(scenarios.traction_plant_params(slipd.Floor(
        slipd.SURFACES["wet"])))
    sensors = slipd.SensorModel(scenarios._traction_sensors(1))
    sensors.reset(plant.state)
    dt, n = 1e-3, 4000
    inputs = []
    tau = 0.0
    for k in range(n):
        m = sensors.measure(plant.state, dt)
        om, pos = m.wheel_speed_radps, m.position_m
        inputs.append((dt, tau, tau, float(om[0]), float(om[1]), float(pos[0]), float(pos[1]),
                       m.yaw_rad, m.yaw_rate_radps, k % 5 == 0))
        tau = min(8.0 * k * dt, 20.0)
        plant.step((tau, tau), dt)
    py, core = TractionEstimator(), CoreTractionEstimator()
    t_py = time_updates(py.update, inputs, max(3, repeats // 2))
    t_wrap = time_updates(core.update, inputs, repeats)
    t_core = time_updates(core.core.update_scalars, inputs, repeats)
    return {"traction_python_update_us": t_py * 1e6, "traction_core_scalars_us": t_core * 1e6,
            "traction_wrapper_update_us": t_wrap * 1e6,
            "traction_speedup_vs_python": t_py / t_core}


def bench_estimator(repeats: int) -> dict[str, float]:
    """Per-cycle cost of the state estimator: a 1 kHz drive along a turning,
    20 %-slipping path with IMU yaw and rate, and a position fix 30 ms old
    every 20th cycle (the Python reference against the core's update_scalars,
    as the loop calls it)."""
    from slipd.config import EstimationConfig
    from slipd.estimation import CoreEstimator

    cfg, dt, n = EstimationConfig(), 1e-3, 4000
    x = y = th = 0.0
    steps = []
    for k in range(n):
        t = 10.0 + k * dt
        th += 0.3 * dt
        x += 0.8 * math.cos(th) * dt
        y += 0.8 * math.sin(th) * dt
        fix = (x, y, t - 0.03) if k % 20 == 0 else None
        steps.append(((t, dt, 1.0 - 0.0618, 1.0 + 0.0618, th, 0.3), fix))

    def per_update(est, update) -> float:
        # time_updates' loop with the fixes queued in between, as the loop sees them
        per = []
        for _ in range(repeats):
            est.reset()
            t0 = time.perf_counter()
            for args, fix in steps:
                if fix is not None:
                    est.add_fix(*fix)
                update(*args)
            per.append((time.perf_counter() - t0) / n)
        return statistics.median(per)

    py = Estimator(cfg, 0.0625, 0.412)
    core = CoreEstimator(cfg, 0.0625, 0.412)
    t_py = per_update(py, py.update_scalars)
    t_core = per_update(core, core.update_scalars)
    return {"estimator_python_update_us": t_py * 1e6, "estimator_core_update_us": t_core * 1e6,
            "estimator_speedup_vs_python": t_py / t_core}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    step = bench_step(args.repeats)
    sim = bench_sim(args.repeats)
    gov = bench_governor(args.repeats)
    tr = bench_traction(args.repeats)
    est = bench_estimator(args.repeats)
    cyc = bench_cycle(args.repeats)
    print(f"controller step ({step['n_nodes']} RBF nodes), median per step:")
    print(f"  C++ via pybind11   {step['cpp_step_us']:9.2f} us")
    print(f"  NumPy reference    {step['numpy_step_us']:9.2f} us")
    print(f"  speed-up           {step['step_speedup_vs_numpy']:9.1f} x   (target >= 30)")
    print("closed-loop simulator, traction plant, 1 kHz control (floor-a, nn):")
    print(f"  C++ simulate()     {sim['sim_realtime_factor']:9.0f} x real time "
          f"({sim['sim_us_per_control_step']:.2f} us per control step; target >= 1000)")
    print(f"  stepped from Python{sim['python_stepped_realtime_factor']:9.0f} x real time "
          f"(C++ loop is {sim['sim_speedup_vs_python_stepped']:.0f} x faster)")
    print("reference governor update (5 m line, grip stepping dry/ice), median per update:")
    print(f"  Python ReferenceGovernor.update      {gov['py_governor_us']:7.2f} us")
    print(f"  C++ CoreGovernor.update_scalars      {gov['core_governor_scalars_us']:7.2f} us")
    print(f"  C++ CoreGovernor.update (+ output)   {gov['core_governor_update_us']:7.2f} us")
    print(f"  speed-up (update_scalars vs Python)  {gov['governor_speedup_vs_python']:7.1f} x")
    print("traction estimator update, median per update:")
    print(f"  C++ update_scalars {tr['traction_core_scalars_us']:9.2f} us   (bound, as the loop "
          f"calls it; {tr['traction_wrapper_update_us']:.2f} us via "
          "CoreTractionEstimator.update, which fills the estimate)")
    print(f"  Python reference   {tr['traction_python_update_us']:9.2f} us")
    print(f"  speed-up           {tr['traction_speedup_vs_python']:9.1f} x")
    print("state estimator update (turning, slipping, a fix every 20 cycles), median per "
          "update:")
    print(f"  C++ update_scalars {est['estimator_core_update_us']:9.2f} us")
    print(f"  Python reference   {est['estimator_python_update_us']:9.2f} us")
    print(f"  speed-up           {est['estimator_speedup_vs_python']:9.1f} x")
    print("the daemon's period in the core (Cycle: estimators, governor, controller, "
          "limiter):")
    print(f"  governed simulate_cycle {cyc['governed_sim_realtime_factor']:9.0f} x real time "
          f"({cyc['governed_sim_us_per_control_step']:.2f} us per period; floor-c-rush; "
          "target >= 1000)")
    print(f"  Cycle.step from Python  {cyc['cycle_us']:9.2f} us per period (governed, row "
          "written)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"step_speedup_vs_numpy": step["step_speedup_vs_numpy"],
                       "sim_realtime_factor": sim["sim_realtime_factor"],
                       "governor_speedup_vs_python": gov["governor_speedup_vs_python"],
                       "traction_speedup_vs_python": tr["traction_speedup_vs_python"],
                       "estimator_speedup_vs_python": est["estimator_speedup_vs_python"],
                       "governed_sim_realtime_factor": cyc["governed_sim_realtime_factor"],
                       "cycle_us": cyc["cycle_us"],
                       "details": {**step, **sim, **gov, **tr, **est, **cyc}}, f, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
