"""`slipd traction-map [--config FILE | --file MAP] [--plot OUT.png]`: the
traction map the daemon keeps in its state directory: each cell's
remembered peak mu and the confidence left, as a table and, with --plot, a
picture of the floor."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def run(args: argparse.Namespace) -> int:
    from slipd import config as config_mod
    from slipd.traction_map import TractionMap, TractionMapError

    try:
        cfg_path = args.config or config_mod.DEFAULT_CONFIG_PATH
        path = Path(args.file) if args.file else config_mod.load(cfg_path).traction_map_path
        # Ages are stored relative to the moment of writing: read them at "now".
        now = time.monotonic()
        tmap = TractionMap.read(path, now)
    except (config_mod.ConfigError, TractionMapError) as exc:
        print(f"slipd traction-map: {exc}", file=sys.stderr)
        return 2
    cells = tmap.cells(now)
    summary = tmap.summary(now)
    print(f"{path}: {summary['cells']} cells of {tmap.cell_m:g} m, {summary['trusted_cells']} "
          f"trusted (confidence >= {tmap.min_confidence:g}, memory {tmap.memory_s:g} s)")
    if cells:
        print(f"{'x [m]':>15s} {'y [m]':>15s} {'mu':>7s} {'confidence':>10s}")
        for x0, y0, mu, conf in cells:
            print(f"{x0:7.2f}-{x0 + tmap.cell_m:<7.2f} {y0:7.2f}-{y0 + tmap.cell_m:<7.2f} "
                  f"{mu:7.3f} {conf:10.3f}")
    if args.plot:
        from slipd.plotting import PlotUnavailable, plot_traction_map

        try:
            plot_traction_map(cells, tmap.cell_m, args.plot, title=str(path))
        except PlotUnavailable as exc:
            print(f"slipd traction-map: {exc}", file=sys.stderr)
            return 3
        print(f"wrote {args.plot}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("traction-map", help="show (and plot) the remembered floor grip",
                       description=__doc__)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--config", default=None, metavar="FILE",
                     help="the daemon's configuration (its [state] directory holds the map; "
                          "default /etc/slipd/slipd.toml)")
    src.add_argument("--file", metavar="MAP", help="a traction map file")
    p.add_argument("--plot", metavar="OUT.png", help="draw the map (needs slipd[plot])")
    p.set_defaults(func=run)
