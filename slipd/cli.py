"""The `slipd` command line: each subcommand lives in slipd/commands/."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from slipd import __version__

# Subcommand modules under slipd.commands, in help order.
COMMANDS = ("demo", "sim", "run", "check_config", "drives", "virtual_robot", "identify", "plot",
            "traction_map", "migrate_weights", "systemd_dropin", "fault_codes",
            "ros2_bridge")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="slipd", description="slip-compensating motion control")
    p.add_argument("--version", action="version", version=f"slipd {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(f"slipd.commands.{name}").register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from slipd.pipes import quiet_on_broken_pipe

    def run() -> int:
        args = build_parser().parse_args(argv)
        return int(args.func(args))

    return quiet_on_broken_pipe(run)


if __name__ == "__main__":
    sys.exit(main())
