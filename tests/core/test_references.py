"""The Python reference implementations live in tests/reference, outside the
package: nothing in slipd/ or firmware_io/ imports them (bench/ only in
bench/core.py, which times them as baselines), and the product modules no
longer define them."""

from __future__ import annotations

import ast
import importlib
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _imported_modules(path: Path) -> Iterator[str]:
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module


def test_the_product_never_imports_a_reference():
    files = [p for d in ("slipd", "firmware_io", "bench") for p in (ROOT / d).rglob("*.py")
             if p != ROOT / "bench" / "core.py"]
    assert len(files) > 20
    bad = [(str(p.relative_to(ROOT)), m) for p in files for m in _imported_modules(p)
           if m == "reference" or m.startswith("reference.")]
    assert not bad


@pytest.mark.parametrize("module,reference,name", [
    ("slipd.estimation", "reference.estimator_ref", "Estimator"),
    ("slipd.traction", "reference.traction_ref", "TractionEstimator"),
    ("slipd.governor", "reference.governor_ref", "ReferenceGovernor"),
    ("slipd.safety", "reference.limiter_ref", "TorqueLimiter"),
])
def test_the_references_are_not_in_the_package(module, reference, name):
    assert not hasattr(importlib.import_module(module), name)
    assert hasattr(importlib.import_module(reference), name)
