"""The `slipd` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from slipd import __version__


def _cmd_sim(args: argparse.Namespace) -> int:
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
            "results": {k: {m: float(r.metrics[m]) for m in METRIC_NAMES} for k, r in results.items()},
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


def build_parser() -> argparse.ArgumentParser:
    from slipd import scenarios

    p = argparse.ArgumentParser(prog="slipd", description="slip-compensating motion control")
    p.add_argument("--version", action="version", version=f"slipd {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("sim", help="closed-loop simulation of a named scenario")
    sim.add_argument("--scenario", default="ice-patch", choices=list(scenarios.SCENARIOS))
    sim.add_argument("--controller", default="nn", choices=list(scenarios.CONTROLLERS))
    sim.add_argument("--compare", action="store_true", help="run all four controllers")
    sim.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    sim.add_argument("--plot", metavar="FILE.png", help="draw a figure like the paper's Fig. 3")
    sim.set_defaults(func=_cmd_sim)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
