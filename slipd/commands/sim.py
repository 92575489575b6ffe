"""`slipd sim`: closed-loop simulation of a named scenario."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from slipd.scenarios import Scenario
    from slipd.simulation import SimResult


def run(args: argparse.Namespace) -> int:
    from slipd import scenarios
    from slipd.metrics import METRIC_NAMES
    from slipd.plotting import PlotUnavailable, plot_runs
    from slipd.report import format_table

    kinds = list(scenarios.CONTROLLERS) if args.compare else [args.controller]
    try:
        scenario = scenarios.build(args.scenario)
    except ValueError as exc:
        print(f"slipd sim: {exc}", file=sys.stderr)
        return 2
    mode = getattr(args, "governor", "auto")
    governed_on = scenario.governor_default if mode == "auto" else mode == "on"
    comp_on = getattr(args, "compensation", "off") == "on"
    if comp_on and (scenario.mode != "pose" or scenario.trajectory is None):
        print(f"slipd sim: --compensation on needs a pose trajectory; {scenario.name} has none",
              file=sys.stderr)
        return 2
    if governed_on and scenario.trajectory is None:
        print(f"slipd sim: --governor on needs a pose trajectory; {scenario.name} has none",
              file=sys.stderr)
        return 2
    print(f"scenario {scenario.name}: {scenario.description}"
          + (" [governor on]" if governed_on else "")
          + (" [compensation on]" if comp_on else ""))
    daemon_cfg = None
    if args.daemon_config is not None:
        from slipd import config

        try:
            daemon_cfg = (config.load(args.daemon_config) if args.daemon_config
                          else config.from_dict({}, source="<defaults>"))
        except (config.ConfigError, OSError) as exc:
            print(f"slipd sim: --daemon-config: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
        if scenario.mode != "pose" or scenario.trajectory is None:
            print(f"slipd sim: --daemon-config needs a pose trajectory; {scenario.name} has none",
                  file=sys.stderr)
            return 2
        print(f"  with the daemon's configuration ({daemon_cfg.source}) and the virtual "
              "robot's sensors, as a lockstep HIL run sees it")
    results = {}
    for kind in kinds:
        if daemon_cfg is not None:
            from slipd import config, twin

            cfg = config.replace(daemon_cfg, controller={"kind": kind})
            results[kind] = twin.run_daemon_scenario(scenario, cfg, governed_on)
        else:
            results[kind] = _run_one(scenario, kind, governed_on, comp_on)
    print(format_table({k: r.metrics for k, r in results.items()},
                       metrics=METRIC_NAMES + EXTRA_JSON_METRICS))
    if args.json:
        doc = {
            "scenario": scenario.name,
            "governor": governed_on,
            "compensation": comp_on,
            "results": {
                k: {m: _json_number(r.metrics.get(m)) for m in METRIC_NAMES + EXTRA_JSON_METRICS}
                for k, r in results.items()
            },
        }
        with open(args.json, "w") as f:
            json.dump(doc, f, indent=2, allow_nan=False)
        print(f"wrote {args.json}")
    if args.plot:
        try:
            plot_runs({k: r.history for k, r in results.items()}, args.plot,
                      title=f"{scenario.name}: {scenario.description}")
        except PlotUnavailable as exc:
            print(f"slipd sim: --plot: {exc}", file=sys.stderr)
            return 3
        print(f"wrote {args.plot}")
    return 0


# The goal figures and the traction estimate (null where undefined).
EXTRA_JSON_METRICS = ("overshoot", "max_path_error", "time_to_goal", "mu_hat_final")


def _json_number(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _run_one(scenario: Scenario, kind: str, governed_on: bool, comp_on: bool = False
             ) -> SimResult:
    """Governed or compensated runs go through the daemon's period in C++
    (slipd_core.Cycle via simulate_cycle: estimators, governor, kinematic
    compensation, controller, limiter); plain ones use simulate() and get the
    goal metrics from the history and mu_hat from a causal replay of the
    estimator over the recorded measurements."""
    from slipd import governed, simulation
    from slipd.metrics import path_metrics

    if comp_on:
        return simulation.run_cycle(scenario, kind, governor=governed_on,
                                    compensation=simulation.compensation_for(scenario))
    if governed_on:
        return governed.run(scenario, kind, governor=True)
    res = simulation.run(scenario, kind)
    path = simulation.path_polyline(scenario)
    h = res.history
    if path is not None:
        res.metrics.update(path_metrics(h["t"], h["pose"][:, :2], h["body"][:, 0], path))
    if scenario.mode == "pose":
        mu = governed.replay_estimator(h, scenario.dt_s, simulation.estimator_params_for(scenario))
        res.metrics["mu_hat_final"] = float(mu[-1].min())
    return res


def register(sub: argparse._SubParsersAction) -> None:
    from slipd import scenarios

    p = sub.add_parser("sim", help="closed-loop simulation of a named scenario")
    p.add_argument("--scenario", default="ice-patch", choices=list(scenarios.SCENARIOS))
    p.add_argument("--controller", default="nn", choices=list(scenarios.CONTROLLERS))
    p.add_argument("--compare", action="store_true", help="run every controller")
    p.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="draw a figure like the paper's Fig. 3")
    p.add_argument("--governor", choices=("auto", "on", "off"), default="auto",
                   help="traction-aware reference governor (auto: on for the *-rush scenarios)")
    p.add_argument("--compensation", choices=("off", "on"), default="off",
                   help="slip compensation in the kinematic loop (integral action, velocity "
                        "limit, wheel references / (1 - slip)) with the daemon's default "
                        "[compensation]; runs through the daemon's period (Cycle)")
    p.add_argument("--daemon-config", nargs="?", const="", metavar="FILE",
                   help="simulate with the daemon's configuration (FILE, or the defaults) and "
                        "the virtual robot's sensors: the figures a lockstep HIL run gives "
                        "(slipd.twin)")
    p.set_defaults(func=run)
