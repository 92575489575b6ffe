"""Build the core with Eigen's EIGEN_RUNTIME_NO_MALLOC guard and an
interposed, counting malloc, and run every hot path under it."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_hot_paths_do_not_allocate(tmp_path):
    cmake = shutil.which("cmake", path=str(Path(sys.executable).parent)) or shutil.which("cmake")
    if cmake is None:
        pytest.fail("cmake is needed for the allocation check: pip install 'slipd[test]'")
    env = dict(os.environ)
    gen = ["-G", "Ninja"] if shutil.which("ninja", path=str(Path(sys.executable).parent)) else []
    cfg = subprocess.run(
        [cmake, "-S", str(ROOT), "-B", str(tmp_path), "-DSLIPD_BUILD_TESTS=ON",
         f"-DPython_EXECUTABLE={sys.executable}", "-DCMAKE_BUILD_TYPE=Release", *gen],
        capture_output=True, text=True, env=env)
    assert cfg.returncode == 0, cfg.stdout + cfg.stderr
    build = subprocess.run([cmake, "--build", str(tmp_path), "--target", "slipd_alloc_check"],
                           capture_output=True, text=True, env=env)
    assert build.returncode == 0, build.stdout + build.stderr
    run = subprocess.run([str(tmp_path / "slipd_alloc_check")], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "allocations in hot paths: 0" in run.stdout
    lines = [ln for ln in run.stdout.splitlines() if "allocations:" in ln]
    assert len(lines) >= 14 and all(ln.rstrip().endswith(": 0") for ln in lines)
