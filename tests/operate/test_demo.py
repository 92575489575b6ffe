"""`slipd demo` completes as the README's first command runs it."""

import json
import subprocess
import sys
from pathlib import Path

SLIPD = str(Path(sys.executable).parent / "slipd")


def test_demo_completes_and_both_controllers_reach_the_goal(tmp_path):
    out = tmp_path / "demo.json"
    p = subprocess.run([SLIPD, "demo", "--output-dir", str(tmp_path), "--json", str(out)],
                       capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "rms_position_error" in p.stdout and "nn" in p.stdout and "pd" in p.stdout
    assert "\r" not in p.stdout  # not a terminal: progress lines, not a redrawn bar
    doc = json.loads(out.read_text())
    assert set(doc) == {"nn", "pd"}
    for m in doc.values():
        assert m["faulted"] == 0.0, p.stdout
        assert m["final_position_error"] < 0.03, p.stdout
        assert m["max_position_error"] < 0.1, p.stdout
    assert doc["nn"]["final_weight_norm"] > 0 and doc["pd"]["final_weight_norm"] == 0
    png = tmp_path / "slipd-demo.png"
    assert png.exists() or "no plot" in p.stdout
