"""`slipd demo`: the daemon against the virtual robot, nn against pd."""

from __future__ import annotations

import argparse
import json


def run(args: argparse.Namespace) -> int:
    from slipd.demo import run_demo

    runs = run_demo(args.output_dir, tuple(args.controllers.split(",")), plot=not args.no_plot)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({r.controller: r.metrics for r in runs}, f, indent=2)
        print(f"wrote {args.json}")
    return 0 if all(not r.metrics["faulted"] for r in runs) else 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="drive the virtual robot across an icy strip: nn vs pd")
    p.add_argument("--controllers", default="nn,pd", help="comma-separated, in run order")
    p.add_argument("--output-dir", default=".", help="where slipd-demo.png goes")
    p.add_argument("--json", metavar="FILE", help="write the tracking figures as JSON")
    p.add_argument("--no-plot", action="store_true")
    p.set_defaults(func=run)
