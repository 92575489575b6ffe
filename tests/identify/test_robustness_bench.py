"""bench/robustness.py --quick: the mismatch matrix's subset runs in lockstep
and its JSON has the shape the full matrix has (the figures themselves are
what the bench reports; the targets are judged on the full matrix)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "bench" / "robustness.py"
ROW_KEYS = {"case", "scenario", "controller", "model", "governed", "rms_error_m",
            "final_error_m", "overshoot_m", "time_to_goal_s", "time_vs_ungoverned",
            "time_vs_matched", "false_slides", "fault", "mu_hat_final", "mu_true_peak",
            "estimate_error_m"}


def test_quick_matrix_json_shape(tmp_path: Path) -> None:
    out = tmp_path / "robustness.json"
    proc = subprocess.run([sys.executable, str(BENCH), "--quick", "--jobs", "2", "--json",
                           str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    for key in ("cases", "worst_dry_probe_cost", "worst_dry_mu_hat_ratio", "false_faults",
                "identify_worst_rel_error"):
        assert key in doc
    rows = doc["cases"]
    # matched and wheel inertia x0.4, dry-trapezoid governed and not, nn;
    # the mismatched case with its identified model as well
    assert len(rows) == 6
    for r in rows:
        assert ROW_KEYS <= set(r), ROW_KEYS - set(r)
        assert r["scenario"] == "dry-trapezoid" and r["controller"] == "nn"
        assert r["model"] in ("configured", "identified")
    assert {(r["case"], r["model"]) for r in rows} == {
        ("matched", "configured"), ("wheel_inertia x0.4", "configured"),
        ("wheel_inertia x0.4", "identified")}
    matched = [r for r in rows if r["case"] == "matched" and r["governed"]]
    assert matched[0]["time_vs_matched"] == 1.0
    assert isinstance(doc["false_faults"], int)
    for key in ("worst_dry_probe_cost", "worst_dry_mu_hat_ratio", "identify_worst_rel_error"):
        assert isinstance(doc[key], float) and doc[key] > 0
    assert doc["identify_rel_errors"]["inertia_mass"] <= doc["identify_worst_rel_error"]
    assert "worst_dry_probe_cost" in proc.stdout


def test_unknown_case_one_line(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, str(BENCH), "--cases", "nope", "--json",
                           str(tmp_path / "x.json")], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "unknown case 'nope'" in proc.stderr
