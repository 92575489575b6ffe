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
    # The identified row's verdict against the scenario's HIL bound.
    assert isinstance(doc["identified_hil_bounds_hold"], bool)
    assert doc["identified_hil_bounds_hold"] == (not doc["identified_hil_failures"])


def _bench():
    import importlib.util

    spec = importlib.util.spec_from_file_location("robustness_bench", BENCH)
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_hil_bound_verdict_names_each_miss() -> None:
    bench = _bench()
    row = {"case": "mass x1.3", "scenario": "ice-tail", "controller": "nn",
           "model": "identified", "governed": True, "fault": None, "overshoot_m": 0.01,
           "final_error_m": 0.002, "time_to_goal_s": 7.0, "mu_hat_final": 0.05,
           "mu_true_peak": 0.05}
    assert bench.hil_bound_misses(row) == []
    bad = {**row, "fault": "TRACKING_ERROR", "overshoot_m": 0.7, "final_error_m": 0.1}
    assert bench.hil_bound_misses(bad) == ["fault TRACKING_ERROR",
                                           "overshoot 0.700 m > 0.02 m",
                                           "final error 0.100 m > 0.03 m"]
    summary = bench.summarise([row, {**bad, "case": "wheel_inertia x2.5"}], [])
    assert summary["identified_hil_bounds_hold"] is False
    assert summary["identified_hil_failures"] == [
        "wheel_inertia x2.5 / ice-tail / nn: fault TRACKING_ERROR",
        "wheel_inertia x2.5 / ice-tail / nn: overshoot 0.700 m > 0.02 m",
        "wheel_inertia x2.5 / ice-tail / nn: final error 0.100 m > 0.03 m"]
    configured = {**row, "model": "configured"}
    assert bench.summarise([configured], [])["identified_hil_bounds_hold"] is None


def test_unknown_case_one_line(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, str(BENCH), "--cases", "nope", "--json",
                           str(tmp_path / "x.json")], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "unknown case 'nope'" in proc.stderr


def test_identify_targets_judged_per_group() -> None:
    """Inertia and mass against 0.10, friction against 0.25: 0.15 of viscous
    friction holds, 0.11 of the mass does not."""
    bench = _bench()
    ident = {"case": "c", "refused": None, "robot": {},
             "errors": {"wheel_inertia_left": 0.05, "mass": 0.067, "wheel_viscous_left": 0.15}}
    s = bench.summarise([], [ident])
    assert s["identify_rel_errors"] == {"inertia_mass": 0.067, "friction": 0.15}
    assert s["identify_targets_hold"] is True
    worse = {**ident, "errors": {**ident["errors"], "mass": 0.11}}
    assert bench.summarise([], [worse])["identify_targets_hold"] is False
    assert bench.summarise([], [])["identify_targets_hold"] is None


def test_ice_tail_with_a_lighter_wheel_stops_at_the_goal() -> None:
    """The matrix's ice-tail row, wheel inertia x0.4 with the configured
    (wrong) model, governed: no fault and within the HIL bound (20 mm
    overshoot, 30 mm final). It was 29 mm past the goal: the sliding wheel's
    force read 0.052 rising to 0.077 through the slide on the 0.05 ice, and
    the last reading set the grip ceiling at 0.061."""
    row = _bench().run_one("wheel_inertia x0.4", "ice-tail", "nn", "configured", True, None)
    assert row["fault"] is None
    assert row["overshoot_m"] <= 0.02 and row["final_error_m"] <= 0.03, row
