"""The unit file passes systemd-analyze verify and says what the issue asks."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parents[2] / "systemd" / "slipd.service"


def test_unit_verifies(tmp_path):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed on this machine")
    slipd = Path(sys.executable).parent / "slipd"
    unit = tmp_path / "slipd.service"
    # verify checks that ExecStart exists: point it at this environment's slipd.
    unit.write_text(UNIT.read_text().replace("/usr/local/bin/slipd", str(slipd)))
    p = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "slipd.service" not in p.stderr, p.stderr  # no warnings about the unit


def test_unit_has_what_a_robot_needs():
    text = UNIT.read_text()
    for line in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "RuntimeDirectory=slipd",
                 "StateDirectory=slipd", "ConfigurationDirectory=slipd", "User=slipd",
                 "Group=slipd", "LimitRTPRIO=", "LimitMEMLOCK=", "ProtectSystem=strict",
                 "ProtectHome=yes", "PrivateTmp=yes", "NoNewPrivileges=yes",
                 "DevicePolicy=closed", "DeviceAllow=char-ttyUSB rw"):
        assert line in text, line
