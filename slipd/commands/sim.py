"""`slipd sim`: closed-loop simulation of a named scenario."""

from __future__ import annotations

import argparse
import json
import sys


def run(args: argparse.Namespace) -> int:
    from slipd import scenarios, simulation
    from slipd.metrics import METRIC_NAMES
    from slipd.plotting import PlotUnavailable, plot_runs
    from slipd.report import format_table

    kinds = list(scenarios.CONTROLLERS) if args.compare else [args.controller]
    try:
        scenario = scenarios.build(args.scenario)
    except ValueError as exc:
        print(f"slipd sim: {exc}", file=sys.stderr)
        return 2
    print(f"scenario {scenario.name}: {scenario.description}")
    results = {}
    for kind in kinds:
        results[kind] = simulation.run(scenario, kind)
    print(format_table({k: r.metrics for k, r in results.items()}))
    if args.json:
        doc = {
            "scenario": scenario.name,
            "results": {
                k: {m: float(r.metrics[m]) for m in METRIC_NAMES} for k, r in results.items()
            },
        }
        with open(args.json, "w") as f:
            json.dump(doc, f, indent=2)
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


def register(sub: argparse._SubParsersAction) -> None:
    from slipd import scenarios

    p = sub.add_parser("sim", help="closed-loop simulation of a named scenario")
    p.add_argument("--scenario", default="ice-patch", choices=list(scenarios.SCENARIOS))
    p.add_argument("--controller", default="nn", choices=list(scenarios.CONTROLLERS))
    p.add_argument("--compare", action="store_true", help="run all four controllers")
    p.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="draw a figure like the paper's Fig. 3")
    p.set_defaults(func=run)
