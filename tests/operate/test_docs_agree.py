"""README, docs/real-robot.md, ARCHITECTURE.md, etc/slipd.toml, the fault
help and the command-line help say the same thing as the code and each
other, and cite nothing a user does not have (the project's brief, its
issue numbers)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from slipd import config
from slipd.drive_checks import VEL_LIMIT_MARGIN, fastest_motor_speed_rev_s
from slipd.fault_help import markdown_table
from slipd.gains import ALIASES, GAIN_DOCS

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()
GUIDE = (ROOT / "docs" / "real-robot.md").read_text()
ARCH = (ROOT / "ARCHITECTURE.md").read_text()
SHIPPED = config.load(ROOT / "etc" / "slipd.toml")
USER_DOCS = {"README.md": README, "docs/real-robot.md": GUIDE, "ARCHITECTURE.md": ARCH,
             **{str(p.relative_to(ROOT)): p.read_text()
                for p in [*(ROOT / "etc").glob("*.toml"), *(ROOT / "systemd").glob("*")]
                if p.is_file()}}


def test_slipctl_record_is_given_a_file_and_seconds():
    """`slipctl record FILE --seconds N`: a bare number is a file name."""
    uses = re.findall(r"slipctl record ([^`\n]*)", README + GUIDE)
    assert uses
    for args in uses:
        first = args.split()[0]
        assert first in ("FILE",) or first.endswith(".mcap"), args
        assert not re.fullmatch(r"[\d.]+", first), args


def test_the_odrivetool_vel_limit_is_what_slipd_drives_wants():
    need = fastest_motor_speed_rev_s(SHIPPED) * VEL_LIMIT_MARGIN
    m = re.search(r"controller\.config\.vel_limit = ([\d.]+)\s+#([^\n]*)", GUIDE)
    assert m, "no vel_limit in the odrivetool example"
    assert float(m.group(1)) >= need
    assert f">= {need:.3g}" in m.group(2)


def test_the_encoder_message_rate_is_the_same_everywhere():
    period_ms = 1000.0 / SHIPPED.loop.rate_hz
    m = re.search(r"encoder_msg_rate_ms = (\d+)", GUIDE)
    assert m and 1 <= int(m.group(1)) <= 2 * period_ms
    rates = re.findall(r"encoder\S* (?:message |msg_rate_ms )?(?:every |at |\()?(\d+)-(\d+) ms",
                       README + GUIDE + markdown_table())
    rates += re.findall(r"encoder_msg_rate_ms = \d+\s+# (\d+)-(\d+) ms", GUIDE)
    assert rates
    assert set(rates) == {("1", f"{2 * period_ms:g}")}, rates


def test_the_readme_pins_the_loop_where_etc_slipd_toml_does():
    shown = re.findall(r"cpu_affinity = \[(\d+)\]", README)
    assert shown and {int(c) for c in shown} == set(SHIPPED.loop.cpu_affinity)
    assert f"isolcpus={SHIPPED.loop.cpu_affinity[0]}" in README


def test_the_twin_agreement_figure_is_the_same():
    arch = re.search(r"time to goal within ([\d.]+) %", ARCH)
    readme = re.search(r"and now within ([\d.]+) %", README)
    assert arch and readme and arch.group(1) == readme.group(1)


def test_every_gain_the_help_names_exists():
    # "(gains eta)" in advice, "gains set kv=60" in examples
    named = re.findall(r"(?:\(gains |gains set )([a-z_]+)(?:\)|=)(?!value)",
                       markdown_table() + README + GUIDE)
    assert named
    for name in named:
        if name in ("get", "set"):
            continue
        assert name in GAIN_DOCS or name in ALIASES, name


@pytest.mark.parametrize("name", sorted(USER_DOCS))
def test_docs_cite_nothing_a_user_lacks(name):
    text = USER_DOCS[name]
    assert "BRIEF" not in text, name
    assert not re.search(r"\bissues? \d+", text), (name, re.findall(r".{30}issues? \d+.{10}",
                                                                     text))


def _help_texts() -> list[tuple[str, str]]:
    from slipd import cli, ctl

    out = []
    for prog, parser in (("slipd", cli.build_parser()), ("slipctl", ctl.build_parser())):
        out.append((prog, parser.format_help()))
        stack = [(prog, parser)]
        while stack:
            name, p = stack.pop()
            for action in p._actions:
                choices = getattr(action, "choices", None)
                if not isinstance(choices, dict):
                    continue
                for sub, sp in choices.items():
                    if hasattr(sp, "format_help"):
                        out.append((f"{name} {sub}", sp.format_help()))
                        stack.append((f"{name} {sub}", sp))
    return out


def test_help_texts_cite_nothing_a_user_lacks():
    helps = _help_texts()
    assert len(helps) > 20
    for name, text in helps:
        assert "BRIEF" not in text, name
        assert not re.search(r"\bissues? \d+", text), (name, text)
