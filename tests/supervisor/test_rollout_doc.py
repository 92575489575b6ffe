"""docs/real-robot.md quotes how far an ODrive robot rolls after a category
0 stop from 1 m/s; bench/rollout.py measures it in lockstep (deterministic),
and the guide's figures are the ones a run gives."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "real-robot.md"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_rollout", ROOT / "bench" / "rollout.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _documented(floor: str) -> dict[str, float]:
    text = DOC.read_text()
    table = re.search(r"<!-- rollout:begin -->\n(.*?)<!-- rollout:end -->", text, re.S)
    assert table, "docs/real-robot.md lacks the roll-out table"
    row = re.search(rf"^\| {floor} [^|]*\| ([\d.]+) m \| ([\d.]+) s \| ([\d.]+) m \| "
                    rf"([\d.]+) rad \|$", table.group(1), re.M)
    assert row, f"no {floor} row in the roll-out table"
    return dict(zip(("distance_m", "time_s", "drift_m", "heading_change_rad"),
                    map(float, row.groups()), strict=True))


@pytest.mark.parametrize("floor", ["floor-a", "floor-c"])
def test_the_guide_quotes_the_measured_rollout(floor):
    got = _bench().measure_rollout(floor, 1.0)
    doc = _documented(floor)
    assert got["distance_m"] == pytest.approx(doc["distance_m"], abs=0.006)
    assert got["time_s"] == pytest.approx(doc["time_s"], abs=0.06)
    assert got["drift_m"] == pytest.approx(doc["drift_m"], abs=0.006)
    assert got["heading_change_rad"] == pytest.approx(doc["heading_change_rad"], abs=6e-4)
    # what slipctl status says about the same stop
    assert got["status_category"] == 0 and got["status_outcome"] == "at rest (coasted)"
    assert got["status_distance_m"] == pytest.approx(got["distance_m"], rel=0.05)
