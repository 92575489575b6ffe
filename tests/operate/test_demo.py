"""`slipd demo` completes as the README's first command runs it."""

import json
import subprocess
import sys
from pathlib import Path

SLIPD = str(Path(sys.executable).parent / "slipd")


def test_demo_completes_and_both_controllers_reach_the_goal(tmp_path):
    out = tmp_path / "demo.json"
    out_dir = tmp_path / "not" / "yet"  # a missing --output-dir is created before the run
    p = subprocess.run([SLIPD, "demo", "--output-dir", str(out_dir), "--json", str(out)],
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
    png = out_dir / "slipd-demo.png"
    assert png.exists() or "no plot" in p.stdout


def test_unusable_output_paths_are_refused_before_the_run(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for extra in (["--output-dir", str(blocker / "sub")],
                  ["--output-dir", str(tmp_path), "--json", str(tmp_path / "missing" / "d.json")]):
        p = subprocess.run([SLIPD, "demo", *extra], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2, p.stdout + p.stderr
        assert p.stdout == ""  # refused before the run started
        err = p.stderr.strip()
        assert "\n" not in err and err.startswith("slipd demo: --"), err


def test_missing_output_dir_is_created_before_the_run(tmp_path):
    from slipd.commands.demo import check_outputs

    out = tmp_path / "new" / "dir"
    assert check_outputs(str(out), str(out / "demo.json"), plot=True) is None
    assert out.is_dir()
    assert check_outputs(str(tmp_path / "unused"), None, plot=False) is None
    assert not (tmp_path / "unused").exists()  # no plot: the directory is not needed
