"""`slipd sim` end to end, as a user runs it."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from slipd.metrics import METRIC_NAMES

SLIPD = str(Path(sys.executable).parent / "slipd")


def run(*args):
    return subprocess.run([SLIPD, *args], capture_output=True, text=True, timeout=300)


def test_sim_compare_writes_json_with_every_metric(tmp_path):
    out = tmp_path / "r.json"
    p = run("sim", "--scenario", "ice-patch", "--compare", "--json", str(out))
    assert p.returncode == 0, p.stderr
    for kind in ("nn", "pd", "nn-norobust", "ct", "nn-residual"):
        assert kind in p.stdout
    doc = json.loads(out.read_text())
    assert doc["scenario"] == "ice-patch"
    assert set(doc["results"]) == {"nn", "pd", "nn-norobust", "ct", "nn-residual"}
    for metrics in doc["results"].values():
        assert set(METRIC_NAMES) <= set(metrics)
        assert all(isinstance(v, float) for v in metrics.values())


@pytest.mark.parametrize("scenario", ["paper", "floor-a", "floor-b", "floor-c"])
def test_each_scenario_runs(scenario):
    p = run("sim", "--scenario", scenario, "--controller", "pd")
    assert p.returncode == 0, p.stderr
    assert "rms_wheel_speed_error" in p.stdout


def test_unknown_scenario_and_controller_are_refused():
    p = run("sim", "--scenario", "mars")
    assert p.returncode == 2 and "invalid choice" in p.stderr
    p = run("sim", "--controller", "fuzzy")
    assert p.returncode == 2 and "invalid choice" in p.stderr


def test_plot_writes_png_or_says_how_to_install(tmp_path):
    png = tmp_path / "fig.png"
    p = run("sim", "--scenario", "floor-a", "--controller", "nn", "--plot", str(png))
    if importlib.util.find_spec("matplotlib") is None:
        assert p.returncode == 3
        assert "pip install 'slipd[plot]'" in p.stderr
    else:
        assert p.returncode == 0, p.stderr
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
