"""Layers that only point down, read from the sources (no build, no import).

C++: the real-time core (csrc/src/core, csrc/include/core) includes no header
of the simulation (csrc/include/sim); CMake gives the core's targets only the
core's include directory, and this test names the offending line before a
compiler would. Python: slipd_core (the compiled core) at the bottom,
firmware_io above it, slipd above that, hil on top; firmware_io imports
nothing of slipd or hil, anywhere in a module, and no module's imports lead
back to it.
"""

from __future__ import annotations

import ast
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


# -- Python: firmware_io beneath slipd, hil above both, no import circles ----

PACKAGES = ("slipd", "firmware_io", "hil")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            parts = p.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def _imported(node: ast.AST) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
        return [node.module] + [f"{node.module}.{a.name}" for a in node.names]
    return []


def _upward_imports(source: str) -> list[tuple[int, str]]:
    """(line, module) of every import of slipd or hil in source, function
    bodies and TYPE_CHECKING blocks included."""
    return [(node.lineno, name) for node in ast.walk(ast.parse(source))
            for name in _imported(node) if name.split(".")[0] in ("slipd", "hil")]


def test_the_scan_sees_every_kind_of_import():
    source = ("import slipd_core\nimport slipd.config\n"
              "def f():\n    from slipd import SensorParams\n    import hil.robot\n")
    assert [m for _, m in _upward_imports(source)] == [
        "slipd.config", "slipd", "slipd.SensorParams", "hil.robot"]


def test_firmware_io_imports_nothing_of_slipd_or_hil():
    files = sorted((ROOT / "firmware_io").rglob("*.py"))
    assert len(files) >= 20
    bad = [f"{p.relative_to(ROOT)}:{line}: {name}" for p in files
           for line, name in _upward_imports(p.read_text(encoding="utf-8"))]
    assert not bad, "firmware_io imports the layers above it:\n" + "\n".join(bad)


def _module_level_imports(path: Path, modules: dict[str, Path]) -> set[str]:
    out: set[str] = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.dump(node.test):
            continue
        for n in node.body if isinstance(node, ast.Try) else [node]:
            out.update(name for name in _imported(n) if name in modules)
    return out


def test_no_import_circles_at_module_level():
    """An import at module level that leads back to its own module (the
    recording reader and the recorder, the governed runs and the
    simulations once were): none among slipd, firmware_io and hil."""
    modules = _modules()
    graph = {m: _module_level_imports(p, modules) - {m} for m, p in modules.items()}
    circles = []
    for start in graph:
        stack, seen = [(start, (start,))], set()
        while stack:
            node, path = stack.pop()
            for nxt in graph[node]:
                if nxt == start:
                    circles.append(" -> ".join((*path, start)))
                elif nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, (*path, nxt)))
    assert not circles, "import circles:\n" + "\n".join(sorted(set(circles))[:20])
