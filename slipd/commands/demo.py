"""`slipd demo`: the daemon against the virtual robot: nn vs pd across an icy
strip, then an infeasible profile on ice with the governor off and on."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def run(args: argparse.Namespace) -> int:
    from slipd.demo import results_json, run_demo

    out_dir = Path(args.output_dir)
    if not args.no_plot and not out_dir.is_dir():
        print(f"slipd demo: output directory {out_dir} does not exist", file=sys.stderr)
        return 2
    if args.json:
        parent = Path(args.json).resolve().parent
        if not parent.is_dir():
            print(f"slipd demo: cannot write {args.json}: directory {parent} does not exist",
                  file=sys.stderr)
            return 2
    results = run_demo(out_dir, tuple(args.controllers.split(",")), plot=not args.no_plot,
                       realtime=args.realtime)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results_json(results, args.realtime), f, indent=2, sort_keys=True)
            f.write("\n")
        print(f"wrote {args.json}")
    faulted = [r.label for runs in results.values() for r in runs if r.metrics["faulted"]]
    return 1 if faulted else 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="drive the virtual robot where the wheels slip: nn vs pd "
                                    "across an icy strip, the governor off vs on on ice")
    p.add_argument("--controllers", default="nn,pd",
                   help="controller kinds for the icy strip, comma-separated, in run order")
    p.add_argument("--output-dir", default=".", help="where slipd-demo.png goes (must exist)")
    p.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--realtime", action="store_true",
                   help="run on the wall clock (RateTimer loop, the robot's physics thread) "
                        "instead of lockstep; figures then vary with the machine's load")
    p.set_defaults(func=run)
