"""`slipd plot FILE`: the paper's Fig. 3 panels from a flight recording."""

from __future__ import annotations

import argparse
import sys

import numpy as np

RECORDED_G_LABEL = "law torque before limits"
RECORDED_POSITION_LABEL = "estimated position error"


def recording_history(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Recorder columns -> the history layout slipd.plotting draws."""
    def pair(a: str, b: str) -> np.ndarray:
        return np.stack([columns[a], columns[b]], axis=1)

    t = columns["t_s"] - columns["t_s"][0]
    return {
        "t": t,
        "nu_c": pair("nu_c_l_mps", "nu_c_r_mps"),
        "nu": pair("nu_l_mps", "nu_r_mps"),
        "tau": pair("tau_l_nm", "tau_r_nm"),
        "g_hat": pair("g_hat_l_nm", "g_hat_r_nm"),
        # A robot does not know its true unknown function; the law's own
        # torque (before limits) stands in as the reference curve.
        "g_true": pair("tau_law_l_nm", "tau_law_r_nm"),
        "pose": np.stack([columns["x_m"], columns["y_m"], columns["theta_rad"]], axis=1),
        "ref_pose": np.stack([columns["ref_x_m"], columns["ref_y_m"], columns["ref_theta_rad"]],
                             axis=1),
    }


def run(args: argparse.Namespace) -> int:
    from slipd.plotting import PlotUnavailable, plot_runs
    from slipd.telemetry.recordings import LEGACY_NOTE, RecordingError, read_recording

    try:
        doc = read_recording(args.file)
        # An MCAP file may hold several runs (slipd demo --mcap): one curve each.
        hists = {(prefix.strip("/") or "robot"): recording_history(run["columns"])
                 for prefix, run in doc["runs"].items()}
    except RecordingError as exc:
        print(f"slipd plot: {exc}", file=sys.stderr)
        return 2
    except (KeyError, IndexError) as exc:
        print(f"slipd plot: {args.file} lacks the column {exc} or has no rows",
              file=sys.stderr)
        return 2
    if doc.get("format") == "msgpack":
        print(f"slipd plot: {args.file}: {LEGACY_NOTE}", file=sys.stderr)
    out = args.output or (str(args.file).rsplit(".", 1)[0] + ".png")
    title = f"{args.file}: {doc['reason']}" if len(hists) == 1 else str(args.file)
    try:
        plot_runs(hists, out, title=title,
                  g_true_label=RECORDED_G_LABEL, position_label=RECORDED_POSITION_LABEL)
    except PlotUnavailable as exc:
        print(f"slipd plot: {exc}", file=sys.stderr)
        return 3
    h = next(iter(hists.values()))
    runs = f", {len(hists)} runs" if len(hists) > 1 else ""
    print(f"wrote {out} ({len(h['t'])} cycles, {h['t'][-1]:.2f} s{runs})")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="draw Fig. 3 panels from a flight recording")
    p.add_argument("file", help="a recording: an MCAP file (slipctl record, a fault dump, "
                   "slipd demo --mcap) or the deprecated msgpack format")
    p.add_argument("-o", "--output", metavar="FILE.png")
    p.set_defaults(func=run)
