"""`slipd virtual-robot`: a virtual robot (two ODrives + WIT IMU) on CAN and a pty."""

from __future__ import annotations

import argparse
import sys


def run(args: argparse.Namespace) -> int:
    print("slipd virtual-robot: not implemented yet", file=sys.stderr)
    return 2


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("virtual-robot", help="virtual robot: ODrives on CAN, WIT IMU on a pty")
    p.set_defaults(func=run)
