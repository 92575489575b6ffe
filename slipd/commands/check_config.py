"""`slipd check-config`: validate a configuration file (placeholder)."""

from __future__ import annotations

import argparse
import sys


def run(args: argparse.Namespace) -> int:
    print("slipd check-config: not implemented yet", file=sys.stderr)
    return 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check-config", help="validate a configuration file")
    p.add_argument("path", nargs="?", default="/etc/slipd/slipd.toml")
    p.set_defaults(func=run)
