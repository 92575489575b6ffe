"""The mismatch matrix: the daemon in lockstep against a virtual robot whose
plant is off the configuration by one factor at a time.

Usage::

    .venv/bin/python bench/robustness.py --json FILE [--quick] [--jobs N]
                                         [--no-identify] [--controllers nn,ct]

Cases (``--plant`` overrides of the virtual robot, slipd.plant_overrides):
``matched`` (the plant is the configuration), wheel inertia x0.4 and x2.5,
mass x0.77 and x1.3, wheel radius x0.97 and x1.03, Coulomb friction x2, tyre
stiffness x0.5, 2 ms extra sensor latency. Scenarios (slipd.scenarios, their
floor, line and motion limits as the daemon's [limits]): floor-a,
ice-patch, ice-tail, floor-c-rush, dry-trapezoid. Controllers: nn,
nn-residual, ct. Models: ``configured`` (the daemon's [robot], wrong by the
case's factor) and ``identified`` (the [robot] that ``slipd identify
--lockstep`` measures on the case's plant). Every run is governed (the
default); dry-trapezoid also runs ungoverned, for the probe's cost.

Per row: ``rms_error_m`` (true position against the loop's reference,
every 10 ms while driving), ``final_error_m`` (true position against the
goal at the end), ``overshoot_m`` (past the goal along the line),
``time_to_goal_s`` (within 5 cm of the goal below 5 cm/s, true),
``time_vs_ungoverned`` (dry-trapezoid), ``time_vs_matched`` (against the
matched case, same scenario, controller and model), ``false_slides`` (slide
flags raised on a dry floor, where no wheel really slides at these limits;
None off dry floors), ``fault`` (code name or None), ``mu_hat_final``,
``mu_true_peak`` (the floor's peak under the robot at the end),
``estimate_error_m`` (the daemon's pose against the truth at the end).

Summary keys: ``worst_dry_probe_cost`` (governed / ungoverned time to goal
on dry-trapezoid, worst case, configured model), ``worst_dry_mu_hat_ratio``
(mu_hat_final / true peak, worst dry-floor row, configured model),
``false_faults`` (faults over the matrix: every scenario is one the daemon
should finish), ``identify_worst_rel_error`` (worst relative error of an
identified wheel inertia, friction, mass or yaw inertia over the cases;
``identify_rel_errors`` has it per group: ``inertia_mass`` and
``friction``), ``identify_targets_hold`` (each group within its own bound,
``IDENTIFY_BOUNDS``: 0.10 for inertia and mass, 0.25 for friction; None
without identifications), ``identified_hil_bounds_hold`` (every governed row with the
identified model within its scenario's HIL bound, ``HIL_BOUNDS``: overshoot
and final error, no fault; None without identified rows) with the rows that
miss it in ``identified_hil_failures``.

``--compensation on|off`` runs every row with ``[compensation] enabled``
set so (default: the configuration's, off).

Cost: a lockstep run takes about its simulated time on one loaded core
(5-16 s each); the full matrix is 10 cases x (5 + 1) scenarios x 3
controllers x 2 models = 360 runs plus 10 identifications (~35 s each):
about 1 h 30 min with ``--jobs 2`` on 2 free cores. ``--quick`` (matched and
wheel inertia x0.4, dry-trapezoid, nn; the mismatched case identified with
the short excitation): 6 runs and 1 identification, about 40 s on one core.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

CASES: dict[str, list[str]] = {
    "matched": [],
    "wheel_inertia x0.4": ["wheel_inertia=x0.4"],
    "wheel_inertia x2.5": ["wheel_inertia=x2.5"],
    "mass x0.77": ["mass=x0.77"],
    "mass x1.3": ["mass=x1.3"],
    "wheel_radius x0.97": ["wheel_radius=x0.97"],
    "wheel_radius x1.03": ["wheel_radius=x1.03"],
    "coulomb x2": ["coulomb=x2"],
    "tyre_stiffness x0.5": ["tyre_stiffness=x0.5"],
    "latency +2 ms": ["latency_s=0.002"],
}
# scenario -> the rig's floor and whether it is dry all along
SCENARIOS: dict[str, tuple[str, bool]] = {
    "floor-a": ("floor-a", True),
    "ice-patch": ("ice-patch", False),
    "ice-tail": ("ice-tail", False),
    "floor-c-rush": ("floor-c", False),
    "dry-trapezoid": ("floor-a", True),
}
CONTROLLERS = ("nn", "nn-residual", "ct")
MODELS = ("configured", "identified")
# The quick subset: the case that turned a dry floor into ice, on the
# trapezoid, one controller; identified with the short excitation, the
# matched case not identified.
QUICK = {"cases": ["matched", "wheel_inertia x0.4"], "scenarios": ["dry-trapezoid"],
         "controllers": ["nn"], "identify_repeats": 1}
SAMPLE_PERIOD_S = 0.01
# Each scenario's HIL bound (overshoot past the goal, final true error from
# it, both [m]; and no fault), as the lockstep tests hold the matched robot
# to: ice-tail tests/supervisor/test_hil_ice_tail.py, floor-c rush
# test_hil_governor.py, ice-patch's final error test_hil_tracking.py; floor-a
# the governed-goal bound of test_hil_governor.py. dry-trapezoid's HIL test
# (test_hil_model_error_slides.py) holds the final position within 0.03 m
# and bounds no overshoot (None): the controller overshoots a 3 m/s^2
# trapezoid without a jerk limit by 22 mm on the matched plant, governed or
# not.
HIL_BOUNDS: dict[str, tuple[float | None, float]] = {
    "floor-a": (0.03, 0.03),
    "ice-patch": (0.03, 0.010),
    "ice-tail": (0.02, 0.03),
    "floor-c-rush": (0.03, 0.03),
    "dry-trapezoid": (None, 0.03),
}
_END_MARGIN_S = 10.0
# What identification must reach, per parameter group (worst relative error).
IDENTIFY_BOUNDS: dict[str, float] = {"inertia_mass": 0.10, "friction": 0.25}


def _limits_section(lim: Any) -> dict[str, float]:
    return {"v_max_mps": lim.v_max, "a_max_mps2": lim.a_max, "d_max_mps2": lim.d_max,
            "j_max_mps3": 0.0 if math.isinf(lim.j_max) else lim.j_max}


def run_one(case: str, scenario: str, controller: str, model: str, governed: bool,
            robot: dict[str, float] | None, compensation: bool | None = None
            ) -> dict[str, Any]:
    """One lockstep run: the row of the matrix (see the module docstring)."""
    from hil.lockstep import lockstep_rig
    from slipd import scenarios
    from slipd.metrics import GOAL_SPEED_MPS, GOAL_TOLERANCE_M
    from slipd.safety import State

    sc = scenarios.build(scenario)
    floor, dry = SCENARIOS[scenario]
    goal = sc.goal_xy_m
    sections: dict[str, dict[str, Any]] = {
        "controller": {"kind": controller},
        "governor": {"enabled": governed},
        "limits": _limits_section(sc.trajectory.profile.limits),
        "state": {"restore_weights": False},
    }
    if robot:
        sections["robot"] = dict(robot)
    if compensation is not None:
        sections["compensation"] = {"enabled": compensation}
    row: dict[str, Any] = {"case": case, "scenario": scenario, "controller": controller,
                           "model": model, "governed": governed}
    with lockstep_rig(floor, seed=sc.sensors.seed, sections=sections,
                      plant=CASES[case]) as ls:
        ls.wait_ready()
        ls.sup.start({"type": "line", "length_m": sc.trajectory.path.length_m})
        ls.wait_state(State.RUNNING, 1.0)
        t0 = ls.t_s - ls.dt_s
        every = max(1, int(round(SAMPLE_PERIOD_S / ls.dt_s)))
        loop = ls.sup.loop
        assert loop is not None
        limit_s = sc.reference.shape[0] * sc.dt_s + _END_MARGIN_S
        sq = 0.0
        n = 0
        x_max = -math.inf
        reached = None
        slides = 0
        was_sliding = False
        traction = loop.traction
        while ls.sup.state in (State.RUNNING, State.STOPPING, State.FAULT_STOP):
            for _ in range(every):  # a slide flag can last a few periods only
                ls.step()
                sliding = any(bool(s) for s in traction.estimate.sliding)
                if sliding and not was_sliding:
                    slides += 1
                was_sliding = sliding
            tr = ls.robot.truth()
            tel = loop.telemetry
            if ls.sup.state is State.RUNNING:
                sq += (tr["x_m"] - tel.ref_x_m) ** 2 + (tr["y_m"] - tel.ref_y_m) ** 2
                n += 1
            x_max = max(x_max, tr["x_m"])
            if reached is None and math.hypot(tr["x_m"] - goal[0], tr["y_m"] - goal[1]) < \
                    GOAL_TOLERANCE_M and abs(tr["v_mps"]) < GOAL_SPEED_MPS:
                reached = ls.t_s - t0
            if ls.t_s - t0 > limit_s:
                row["note"] = f"not at rest within {limit_s:.0f} s"
                break
        tr = ls.robot.truth()
        st = ls.sup.status()
        fault = ls.sup.fault
        row.update(
            rms_error_m=math.sqrt(sq / n) if n else None,
            final_error_m=math.hypot(tr["x_m"] - goal[0], tr["y_m"] - goal[1]),
            overshoot_m=x_max - goal[0],
            time_to_goal_s=reached,
            false_slides=slides if dry else None,
            fault=fault.code.name if fault is not None else None,
            mu_hat_final=min(st["traction"]["mu_hat"]),
            mu_true_peak=float(min(tr["mu_available"])),
            estimate_error_m=math.hypot(loop.telemetry.x_m - tr["x_m"],
                                        loop.telemetry.y_m - tr["y_m"]),
            final_true_speed_mps=abs(tr["v_mps"]),
        )
    return row


_ROBOT_KEYS = ("wheel_inertia_kg_m2", "mass_kg", "yaw_inertia_kg_m2", "wheel_viscous_nms",
               "wheel_coulomb_nm", "body_drag_ns_per_m", "yaw_drag_nms")


def identify_case(case: str, repeats: int = 2) -> dict[str, Any]:
    """``slipd identify --lockstep`` on the case's plant: the identified
    [robot] values and each parameter's relative error against the plant."""
    from slipd.identify import IdentifyRefused, identify_lockstep
    from slipd.plant_overrides import parse_plant_overrides

    over = parse_plant_overrides(CASES[case])
    plant = over.plant_params("floor-a")
    truth = {"wheel_inertia": plant.robot.wheel_inertia_kg_m2,
             "wheel_viscous": plant.wheel_viscous_nms, "wheel_coulomb": plant.wheel_coulomb_nm,
             "mass": plant.robot.mass_kg, "yaw_inertia": plant.robot.yaw_inertia_kg_m2}
    t = time.monotonic()
    try:
        result, _ = identify_lockstep(over, repeats=repeats)
    except IdentifyRefused as exc:
        return {"case": case, "refused": str(exc), "robot": None, "errors": {},
                "wall_s": time.monotonic() - t}
    errors: dict[str, float] = {}
    for p in result.parameters:
        base = p.name.removesuffix("_left").removesuffix("_right")
        if base in truth:
            errors[p.name] = abs(p.value - truth[base]) / truth[base]
    robot = {k: v for k, v in result.robot_values().items() if k in _ROBOT_KEYS}
    return {"case": case, "refused": None, "robot": robot, "errors": errors,
            "wall_s": time.monotonic() - t}


def _star(job: tuple[Any, ...]) -> dict[str, Any]:
    t = time.monotonic()
    row = run_one(*job)
    row["wall_s"] = round(time.monotonic() - t, 2)
    return row


def summarise(rows: list[dict[str, Any]], idents: list[dict[str, Any]]) -> dict[str, Any]:
    """The summary keys from the rows (see the module docstring)."""
    def key(r: dict[str, Any], **kw: Any) -> tuple[Any, ...]:
        d = {**r, **kw}
        return (d["case"], d["scenario"], d["controller"], d["model"], d["governed"])

    index = {key(r): r for r in rows}
    for r in rows:
        t = r["time_to_goal_s"]
        m = index.get(key(r, case="matched"))
        r["time_vs_matched"] = (t / m["time_to_goal_s"]) if (
            t is not None and m is not None and m["time_to_goal_s"]) else None
        u = index.get(key(r, governed=False)) if r["governed"] else None
        r["time_vs_ungoverned"] = (t / u["time_to_goal_s"]) if (
            t is not None and u is not None and u["time_to_goal_s"]) else None
    probe = [r["time_vs_ungoverned"] for r in rows
             if r["scenario"] == "dry-trapezoid" and r["model"] == "configured" and r["governed"]]
    # A governed run that never reached the goal costs infinitely much.
    probe = [math.inf if p is None else p for p in probe]
    dry = [r["mu_hat_final"] / r["mu_true_peak"] for r in rows
           if SCENARIOS[r["scenario"]][1] and r["model"] == "configured" and r["governed"]
           and r["mu_true_peak"] > 0]
    inertia_mass = [e for i in idents for n, e in i["errors"].items()
                    if n.startswith(("wheel_inertia", "mass", "yaw_inertia"))]
    friction = [e for i in idents for n, e in i["errors"].items()
                if n.startswith(("wheel_viscous", "wheel_coulomb"))]
    def worst(xs: list[float], pick: Any = max) -> float | None:
        return float(pick(xs)) if xs else None

    failures = [f"{r['case']} / {r['scenario']} / {r['controller']}: {why}"
                for r in rows if r["model"] == "identified" and r["governed"]
                for why in hil_bound_misses(r)]
    identified = any(r["model"] == "identified" for r in rows)
    groups = {"inertia_mass": worst(inertia_mass), "friction": worst(friction)}
    targets = (all(v is not None and v <= IDENTIFY_BOUNDS[k] for k, v in groups.items())
               if idents else None)

    return {
        "worst_dry_probe_cost": worst(probe),
        "worst_dry_mu_hat_ratio": worst(dry, min),
        "false_faults": sum(1 for r in rows if r["fault"] is not None),
        "identify_worst_rel_error": worst(inertia_mass + friction),
        "identify_rel_errors": groups,
        "identify_targets_hold": targets,
        "identify_refused": [i["case"] for i in idents if i["refused"]],
        "identified_hil_bounds_hold": (not failures) if identified else None,
        "identified_hil_failures": failures,
    }


def hil_bound_misses(row: dict[str, Any]) -> list[str]:
    """What of its scenario's HIL bound (HIL_BOUNDS, and no fault) a row misses."""
    overshoot_max, final_max = HIL_BOUNDS[row["scenario"]]
    out = []
    if row["fault"] is not None:
        out.append(f"fault {row['fault']}")
    if overshoot_max is not None and row["overshoot_m"] > overshoot_max:
        out.append(f"overshoot {row['overshoot_m']:.3f} m > {overshoot_max} m")
    if row["final_error_m"] > final_max:
        out.append(f"final error {row['final_error_m']:.3f} m > {final_max} m")
    return out


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", metavar="FILE", required=True, help="write the matrix here")
    p.add_argument("--quick", action="store_true", help="the subset (see the docstring)")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                   help="runs in parallel (processes)")
    p.add_argument("--cases", help="comma-separated case names (default all, or --quick's)")
    p.add_argument("--scenarios", help="comma-separated scenario names")
    p.add_argument("--controllers", help="comma-separated controller kinds")
    p.add_argument("--no-identify", action="store_true",
                   help="the configured model only (no identification, no identified rows)")
    p.add_argument("--compensation", choices=("default", "on", "off"), default="default",
                   help="[compensation] enabled for every run (default: the configuration's)")
    p.add_argument("--identify-repeats", type=int, default=None,
                   help="the identification's excitation length (slipd.excitation repeats; "
                        "default 2, --quick 1)")
    args = p.parse_args(argv)
    cases = (args.cases.split(",") if args.cases else
             QUICK["cases"] if args.quick else list(CASES))
    scen = (args.scenarios.split(",") if args.scenarios else
            QUICK["scenarios"] if args.quick else list(SCENARIOS))
    ctrls = (args.controllers.split(",") if args.controllers else
             QUICK["controllers"] if args.quick else list(CONTROLLERS))
    for name, given, known in (("case", cases, CASES), ("scenario", scen, SCENARIOS),
                               ("controller", ctrls, CONTROLLERS)):
        bad = [g for g in given if g not in known]
        if bad:
            print(f"robustness: unknown {name} {bad[0]!r} (one of {', '.join(known)})",
                  file=sys.stderr)
            return 2
    if "matched" not in cases:
        cases = ["matched", *cases]  # time_vs_matched needs it
    t_start = time.monotonic()
    jobs = max(1, args.jobs)
    comp = None if args.compensation == "default" else args.compensation == "on"
    idents: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        if not args.no_identify:
            repeats = args.identify_repeats or (QUICK["identify_repeats"] if args.quick else 2)
            which = [c for c in cases if c != "matched"] if args.quick else cases
            idents = list(pool.map(identify_case, which, [repeats] * len(which)))
        robots = {i["case"]: i["robot"] for i in idents}
        work: list[tuple[Any, ...]] = []
        for case in cases:
            for s in scen:
                for c in ctrls:
                    for model in (MODELS if not args.no_identify else ("configured",)):
                        robot = None
                        if model == "identified":
                            robot = robots.get(case)
                            if robot is None:
                                continue  # refused: no identified model for this case
                        work.append((case, s, c, model, True, robot, comp))
                        if s == "dry-trapezoid":
                            work.append((case, s, c, model, False, robot, comp))
        rows = list(pool.map(_star, work))
    summary = summarise(rows, idents)
    doc = {"cases": rows, **summary, "identifications": idents,
           "selection": {"cases": cases, "scenarios": scen, "controllers": ctrls,
                         "quick": args.quick, "jobs": jobs,
                         "compensation": args.compensation},
           "wall_s": round(time.monotonic() - t_start, 1)}
    with open(args.json, "w") as f:
        json.dump(_finite(doc), f, indent=2)
        f.write("\n")
    for k in ("worst_dry_probe_cost", "worst_dry_mu_hat_ratio", "false_faults",
              "identify_worst_rel_error", "identify_rel_errors", "identify_targets_hold",
              "identified_hil_bounds_hold",
              "identified_hil_failures"):
        print(f"{k}: {summary[k]}")
    print(f"{len(rows)} runs, {len(idents)} identifications in {doc['wall_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
