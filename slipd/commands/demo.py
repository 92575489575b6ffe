"""`slipd demo`: the daemon against the virtual robot, nn against pd."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def check_outputs(output_dir: str, json_path: str | None, plot: bool) -> str | None:
    """Before the run (which takes a minute): create ``output_dir`` if the plot
    goes there and check that it and ``json_path``'s directory can be written.
    Returns a one-line error, or None."""
    if plot:
        d = Path(output_dir)
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return f"--output-dir {output_dir}: cannot create it: {exc.strerror}"
        if not os.access(d, os.W_OK | os.X_OK):
            return f"--output-dir {output_dir}: not writable"
    if json_path:
        parent = Path(json_path).parent
        if not parent.is_dir():
            return f"--json {json_path}: directory {parent} does not exist"
        if Path(json_path).is_dir():
            return f"--json {json_path}: is a directory"
        if not os.access(parent, os.W_OK | os.X_OK):
            return f"--json {json_path}: directory {parent} is not writable"
    return None


def run(args: argparse.Namespace) -> int:
    from slipd.demo import run_demo

    error = check_outputs(args.output_dir, args.json, plot=not args.no_plot)
    if error is not None:
        print(f"slipd demo: {error}", file=sys.stderr)
        return 2
    runs = run_demo(args.output_dir, tuple(args.controllers.split(",")), plot=not args.no_plot)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({r.controller: r.metrics for r in runs}, f, indent=2)
        print(f"wrote {args.json}")
    return 0 if all(not r.metrics["faulted"] for r in runs) else 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="drive the virtual robot across an icy strip: nn vs pd")
    p.add_argument("--controllers", default="nn,pd", help="comma-separated, in run order")
    p.add_argument("--output-dir", default=".",
                   help="where slipd-demo.png goes (created if missing)")
    p.add_argument("--json", metavar="FILE", help="write the tracking figures as JSON")
    p.add_argument("--no-plot", action="store_true")
    p.set_defaults(func=run)
