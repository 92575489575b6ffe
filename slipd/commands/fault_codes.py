"""`slipd fault-codes [--markdown]`: every fault and warning code, what it
means and what to do about it (slipd.fault_help; docs/real-robot.md's table
is this command's --markdown output)."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from slipd.fault_help import markdown_table, text_table

    print(markdown_table() if args.markdown else text_table())
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fault-codes", help="list fault and warning codes with what to do",
                       description=__doc__)
    p.add_argument("--markdown", action="store_true", help="as a Markdown table")
    p.set_defaults(func=run)
