"""Every fault and warning code has help, and docs/real-robot.md's fault table
is exactly what `slipd fault-codes --markdown` prints (so neither drifts)."""

from __future__ import annotations

import re
from pathlib import Path

from slipd.cli import main
from slipd.fault_help import markdown_table, missing_help

DOC = Path(__file__).resolve().parents[2] / "docs" / "real-robot.md"


def test_every_code_has_help() -> None:
    assert missing_help() == []


def test_the_guide_embeds_the_generated_table() -> None:
    text = DOC.read_text()
    m = re.search(r"<!-- fault-codes:begin -->\n(.*?)\n<!-- fault-codes:end -->", text, re.S)
    assert m, "docs/real-robot.md lacks the fault-codes markers"
    assert m.group(1) == markdown_table(), \
        "regenerate the table: slipd fault-codes --markdown"


def test_cli_lists_codes(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["fault-codes"]) == 0
    out = capsys.readouterr().out
    assert " 40  TRACKING_ERROR (fault)" in out and "what to do:" in out
    assert main(["fault-codes", "--markdown"]) == 0
    assert capsys.readouterr().out.startswith("| code | name |")
