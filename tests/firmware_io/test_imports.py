"""Every firmware_io module imports on its own, and none pulls in slipd."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MODULES = [
    "firmware_io",
    "firmware_io.errors",
    "firmware_io.bus",
    "firmware_io.drivers",
    "firmware_io.odrive",
    "firmware_io.odrive.codec",
    "firmware_io.odrive.client",
    "firmware_io.odrive.link",
    "firmware_io.poller",
    "firmware_io.imu",
    "firmware_io.imu.base",
    "firmware_io.imu.wit",
    "firmware_io.imu.client",
    "firmware_io.cia402",
    "firmware_io.cia402.codec",
    "firmware_io.dbc",
    "firmware_io.dbc.generate",
    "firmware_io.netns",
]


@pytest.mark.parametrize("module", MODULES)
def test_module_imports_alone_without_slipd(module):
    code = (
        f"import sys, {module}\n"
        "bad = [m for m in sys.modules if m == 'slipd' or m.startswith('slipd.')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
        check=True,
        timeout=60,
    )
