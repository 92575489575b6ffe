"""`slipd demo`: the daemon against the virtual robot: nn vs pd across an icy
strip, then an infeasible profile on ice with the governor off and on."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def check_outputs(output_dir: str, json_path: str | None, plot: bool,
                  mcap_path: str | None = None) -> str | None:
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
    for flag, path in (("--json", json_path), ("--mcap", mcap_path)):
        if not path:
            continue
        parent = Path(path).parent
        if not parent.is_dir():
            return f"{flag} {path}: directory {parent} does not exist"
        if Path(path).is_dir():
            return f"{flag} {path}: is a directory"
        if not os.access(parent, os.W_OK | os.X_OK):
            return f"{flag} {path}: directory {parent} is not writable"
    return None


def check_rosbag_dir(rosbag_dir: str, kinds: tuple[str, ...]) -> str | None:
    """Before the run: rosbags is installed, ``rosbag_dir`` is (or can be) a
    writable directory and none of the runs' rosbag2 directories is in it
    yet (rosbag2 writes a new directory). Returns a one-line error, or None."""
    import importlib.util

    from slipd.demo import experiments, rosbag_name

    if importlib.util.find_spec("rosbags") is None:
        return "--rosbag needs rosbags: pip install 'slipd[ros2]'"
    d = Path(rosbag_dir)
    if d.exists() and not d.is_dir():
        return f"--rosbag {rosbag_dir}: not a directory"
    probe = d if d.is_dir() else d.parent
    if not probe.is_dir():
        return f"--rosbag {rosbag_dir}: directory {probe} does not exist"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"--rosbag {rosbag_dir}: {probe} is not writable"
    for exp in experiments(kinds):
        for label, _ in exp.runs:
            if (d / rosbag_name(exp.name, label)).exists():
                return (f"--rosbag {rosbag_dir}: {rosbag_name(exp.name, label)} exists "
                        "(rosbag2 writes a new directory)")
    return None


def run(args: argparse.Namespace) -> int:
    from slipd.demo import results_json, run_demo, unexpected_faults

    kinds = tuple(args.controllers.split(","))
    error = check_outputs(args.output_dir, args.json, plot=not args.no_plot,
                          mcap_path=args.mcap)
    if error is None and args.rosbag:
        error = check_rosbag_dir(args.rosbag, kinds)
    if error is not None:
        print(f"slipd demo: {error}", file=sys.stderr)
        return 2
    results = run_demo(Path(args.output_dir), kinds,
                       plot=not args.no_plot, realtime=args.realtime, mcap_path=args.mcap,
                       drives=args.drives, rosbag_dir=args.rosbag)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results_json(results, args.realtime), f, indent=2, sort_keys=True)
            f.write("\n")
        print(f"wrote {args.json}")
    # The ungoverned ice rush faults by design; any other fault fails the demo.
    return 1 if unexpected_faults(results) else 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="drive the virtual robot where the wheels slip: nn vs pd "
                                    "across an icy strip, the governor off vs on on ice")
    p.add_argument("--controllers", default="nn,pd",
                   help="controller kinds for the icy strip, comma-separated, in run order")
    p.add_argument("--output-dir", default=".",
                   help="where slipd-demo.png goes (created if missing)")
    p.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--mcap", metavar="FILE.mcap",
                   help="write every run's flight record into one MCAP file (each run its "
                        "own channels, /<experiment>/<run>/...; open it in Foxglove)")
    p.add_argument("--rosbag", metavar="DIR",
                   help="also write every run as a rosbag2 directory DIR/<experiment>_<run> "
                        "(MCAP storage, CDR: /odom, /tf, /joint_states, /diagnostics; "
                        "ros2 bag, rosbags, Foxglove open it); needs slipd[ros2]")
    p.add_argument("--drives", default="odrive", choices=("odrive", "cia402"),
                   help="the virtual robot's drives: ODrives (CAN Simple) or CiA 402 nodes "
                        "(CANopen)")
    p.add_argument("--realtime", action="store_true",
                   help="run on the wall clock (RateTimer loop, the robot's physics thread) "
                        "instead of lockstep; figures then vary with the machine's load")
    p.set_defaults(func=run)
