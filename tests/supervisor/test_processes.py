"""`slipd run` and `slipd virtual-robot` as separate processes over python-can
`udp_multicast`, only inside a private network namespace whose only interface
is loopback (firmware_io.netns.isolated_command); skipped, with the reason,
where `unshare -n` is not permitted."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from firmware_io.netns import run_isolated, unshare_available

SCRIPT = Path(__file__).with_name("netns_hil.py")


@pytest.fixture(scope="module")
def netns():
    ok, reason = unshare_available()
    if not ok:
        pytest.skip(f"needs a private network namespace: {reason}")


def _run(case: str, work: Path, drives: str = "odrive") -> dict:
    proc = run_isolated([sys.executable, str(SCRIPT), case, str(work), drives], 120,
                        cwd=work)  # not the source tree: its slipd/ has no compiled core
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("drives", ["odrive", "cia402"])
def test_run_drives_virtual_robot_end_to_end(netns, tmp_path, drives):
    """Also with two virtual CiA 402 nodes (1 and 2) in the robot's process:
    SDO configuration, SYNC, PDOs and heartbeats across processes."""
    out = _run("track", tmp_path, drives)
    print(out)
    assert out["rc"] == 0, out["stderr"]
    assert out["state"] == "idle" and out["fault"] is None
    t = out["truth"]
    assert abs(t["x_m"] - 2.0) < 0.05 and abs(t["y_m"]) < 0.05, t
    assert abs(t["v_mps"]) < 0.05
    assert out["fixes_used"] > 20  # position fixes arrived over UDP and were fused


@pytest.mark.parametrize("drives", ["odrive", "cia402"])
def test_sigkilled_daemon_watchdog_idles_axes(netns, tmp_path, drives):
    """CiA 402: the drives' consumer heartbeat (1 s here, netns_hil's
    CIA402_DRIVES) raises their fault reaction, which brakes on the quick-stop
    ramp (0x605E) and then removes torque."""
    out = _run("kill", tmp_path, drives)
    print(out)
    assert "error" not in out, out
    assert out["rc"] == -9
    assert out["v_before"] > 0.05  # it was driving (slowly, on a loaded machine)
    # The drives' watchdog (1 s here, netns_hil.WATCHDOG_TIMEOUT_S) idles the
    # axes once the daemon is gone; the robot's timing thread notices it when
    # it next runs, which on a loaded machine can be later.
    assert out["idle_after_s"] is not None, out
    assert 0.5 < out["idle_after_s"] < 2.5, out
    if drives == "cia402":  # braked to rest by the drive itself, not left to coast
        assert abs(out["v_at_idle"]) < 0.05, out
