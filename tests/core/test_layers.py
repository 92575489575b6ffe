"""Layers that only point down, read from the sources (no build, no import).

The C++ real-time core (csrc/src/core, csrc/include/core) includes no header
of the simulation (csrc/include/sim); CMake gives the core's targets only the
core's include directory, and this test names the offending line before a
compiler would.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CSRC = ROOT / "csrc"
INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"', re.MULTILINE)


def _includes(path: Path) -> list[str]:
    return INCLUDE.findall(path.read_text(encoding="utf-8"))


def test_core_includes_no_simulation_header():
    sim_headers = {f"slipd/{p.name}" for p in (CSRC / "include" / "sim" / "slipd").glob("*.hpp")}
    assert {"slipd/plant.hpp", "slipd/sim.hpp"} <= sim_headers
    core_files = sorted((CSRC / "src" / "core").glob("*.cpp")) + sorted(
        (CSRC / "include" / "core" / "slipd").glob("*.hpp"))
    assert len(core_files) >= 20
    bad = [f"{p.relative_to(ROOT)}: #include \"{inc}\""
           for p in core_files for inc in _includes(p) if inc in sim_headers]
    assert not bad, "the real-time core includes the simulation:\n" + "\n".join(bad)


def test_every_source_is_in_one_layer():
    loose = sorted(p.name for p in (CSRC / "src").glob("*.cpp")) + sorted(
        p.name for p in (CSRC / "include").glob("*/*.hpp"))
    assert not loose, f"sources outside csrc/src/core and csrc/src/sim: {loose}"
