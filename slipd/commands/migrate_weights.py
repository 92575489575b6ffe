"""`slipd migrate-weights --config FILE [WEIGHTS]`: rewrite a version 1
weights file (no checksum, refused at start) as version 2, once, after
checking that its weights fit the configured network, are finite and have a
norm within the projection bound (controller.gains.w_max, or
limits.weight_norm_max without projection). The original is kept as
``<name>.v1``. WEIGHTS defaults to the checkpoint in the state directory."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def run(args: argparse.Namespace) -> int:
    from slipd import config as config_mod
    from slipd.weights import WeightsFileError, migrate_weights
    from slipd_core import Controller

    try:
        cfg = config_mod.load(args.config)
    except config_mod.ConfigError as exc:
        print(f"slipd migrate-weights: {exc}", file=sys.stderr)
        return 2
    path = Path(args.weights) if args.weights else cfg.weights_path
    layout = cfg.rbf_layout()
    c = Controller(cfg.controller.kind, cfg.robot_params(), cfg.gains(), layout.centres,
                   layout.widths, layout.input_scale)
    w_max = float(cfg.gains().w_max)
    bound = w_max * (1.0 + 1e-9) if w_max > 0 else cfg.limits.weight_norm_max
    try:
        kept, norm = migrate_weights(path, c, bound)
    except (WeightsFileError, OSError) as exc:
        print(f"slipd migrate-weights: {exc}", file=sys.stderr)
        return 1
    print(f"{path}: rewritten as version 2 (norm {norm:.4g} <= {bound:.6g}); "
          f"the original is kept as {kept.name}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from slipd.config import DEFAULT_CONFIG_PATH

    p = sub.add_parser("migrate-weights", help="rewrite a version 1 weights file as "
                       "version 2 (its norm checked)", description=__doc__)
    p.add_argument("--config", default=DEFAULT_CONFIG_PATH, metavar="FILE",
                   help="the daemon's configuration (default %(default)s)")
    p.add_argument("weights", nargs="?", help="the file (default: the checkpoint in "
                   "[state] directory)")
    p.set_defaults(func=run)
