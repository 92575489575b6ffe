"""The real daemon process (`slipd run` on the virtual robot) killed with
SIGKILL and started again while `slipd ros2-bridge` runs, in a private
network namespace (only loopback). One run of tests/ros2/netns_restart.py
measures; the tests below judge.

Figures of one run (2-core machine shared with three other builds, load
average 11): the daemon's absence in /diagnostics (ERROR) 0.015 s after the
kill; no odom in the second after it (one of before the kill may still be
in flight on a loaded machine; none is stamped after the report); ~/stop and ~/estop refused with
"daemon unreachable: nothing listens on ...: a stale socket"; reconnected
0.26 s after the new daemon's socket answered (bound: reconnect_s 0.5 + a
diagnostics period 0.1 + 0.5 s of slack), odom at 50 Hz again, a stop
served; the whole run 8.9 s (the test 12 s)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")
pytest.importorskip("rosbags")

from firmware_io.netns import run_isolated, unshare_available  # noqa: E402

SCRIPT = Path(__file__).with_name("netns_restart.py")
SLACK_S = 0.5  # a loaded machine's scheduling


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> dict:
    ok, why = unshare_available()
    if not ok:
        pytest.skip(why)
    work = tmp_path_factory.mktemp("ros2-restart")
    proc = run_isolated([sys.executable, str(SCRIPT), str(work / "run")], timeout_s=120,
                        cwd=str(work))
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"no result; stderr:\n{proc.stderr[-3000:]}"
    out = json.loads(lines[-1])
    assert "error" not in out, f"{out['error']}\nstderr:\n{proc.stderr[-3000:]}"
    print(json.dumps(out))
    return out


def _diag_period_s(run) -> float:
    return 1.0 / run["diagnostics_rate_hz"]


def test_the_daemon_gone_is_an_error_in_diagnostics(run):
    d = run["gone_diag"]
    assert d["level"] == 2 and d["connected"] == "False", d  # ERROR
    assert "no daemon at" in d["message"], d
    # the bridge's next poll (an odom period) fails; the next diagnostics say so
    assert run["gone_reported_after_s"] <= 0.02 + _diag_period_s(run) + SLACK_S, run


def test_no_stale_odom_while_the_daemon_is_gone(run):
    assert run["odom_before"] > 10  # 50 Hz over 0.5 s before the kill
    # none made up after the bridge said the daemon was gone; at most the
    # one of its last good status still in flight
    assert run["odom_while_gone_stamped_after_report"] == 0, run
    assert run["odom_while_gone"] <= 1, run


def test_services_are_refused_with_a_clear_message_while_it_is_gone(run):
    for s in ("stop", "estop"):
        ok, message = run[f"{s}_while_gone"]
        assert ok is False
        assert message.startswith(f"{s}: daemon unreachable"), message


def test_the_bridge_reconnects_by_itself_within_its_retry_period(run):
    assert run["bridge_alive"] is True
    assert run["reconnected_after_s"] <= run["reconnect_s"] + _diag_period_s(run) + SLACK_S, run
    d = run["back_diag"]
    assert d["level"] == 0 and d["reconnects"] == "1", d
    assert "reconnected 1 times" in d["message"], d
    assert run["odom_after"] > 10, run  # odom flows again, fresh
    assert run["odom_after_stamp_age_s"] < 0.5, run
    assert run["stop_after"][0] is True, run
