"""`slipd run`: the control daemon (placeholder until the supervisor lands)."""

from __future__ import annotations

import argparse
import sys


def run(args: argparse.Namespace) -> int:
    print("slipd run: not implemented yet", file=sys.stderr)
    return 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the control daemon")
    p.add_argument("--config", default="/etc/slipd/slipd.toml", metavar="PATH")
    p.set_defaults(func=run)
