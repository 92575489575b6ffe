"""bench/loop.py --json: the daemon's figures beside the machine's floor (the
bare RateTimer, same rate and duration) and their ratios, and the figures
under a fault dump, the live view and a GIL hog; a short run (shape, not
timing)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench" / "loop.py"


def test_loop_bench_json_has_the_bare_timer_floor_and_ratios(tmp_path):
    out = tmp_path / "loop.json"
    p = subprocess.run([sys.executable, str(BENCH), "--seconds", "1", "--in-process",
                        "--realtime-priority", "0", "--phase-s", "0.5", "--json", str(out)],
                       capture_output=True, text=True, timeout=180, cwd=tmp_path)
    # 1: the daemon faulted during the run (a loaded machine); the figures are still written
    assert p.returncode in (0, 1), p.stdout + p.stderr
    doc = json.loads(out.read_text())
    for key in ("miss_rate", "miss_rate_bare_timer", "p99_jitter_us", "p99_jitter_us_bare_timer",
                "cpu_share", "cpu_share_bare_timer", "p99_jitter_us_sleep_loop"):
        assert isinstance(doc[key], float) and doc[key] >= 0, key
    for which in ("bare_timer", "bare_timer_alone"):
        bare = doc["details"][which]
        # 1000 periods of 1 ms; a loaded machine may stretch the wall time
        # (the timer skips whole missed periods), never shorten it.
        assert bare["cycles"] == 1000 and 0.9 < bare["seconds"] < 5.0, which
    # in-process robot: no udp_multicast transport to measure
    assert doc["cpu_share_transport_floor"] is None and doc["details"]["transport_floor"] is None
    for ratio, a, b in (("p99_jitter_over_bare_timer", "p99_jitter_us", "p99_jitter_us_bare_timer"),
                        ("miss_rate_over_bare_timer", "miss_rate", "miss_rate_bare_timer")):
        if doc[b] > 0:
            assert abs(doc[ratio] - doc[a] / doc[b]) < 1e-9
        else:
            assert doc[ratio] == (1.0 if doc[a] == 0 else None)
    assert "bare timer" in p.stdout
    # the conditions, each with its ratios to the plain figures of the run
    assert isinstance(doc["cycle_us"], float) and doc["cycle_us"] > 0
    for key in ("miss_rate_dump", "miss_rate_dump_in_thread", "miss_rate_telemetry",
                "miss_rate_gil_hog", "p99_jitter_us_gil_hog"):
        assert isinstance(doc[key], float) and doc[key] >= 0, key
        plain = doc["p99_jitter_us" if key.startswith("p99") else "miss_rate"]
        if plain > 0:
            assert abs(doc["ratios"][key]["over_daemon"] - doc[key] / plain) < 1e-9, key
    phases = doc["details"]["phases"]
    for which, writer in (("dump", "child process"),
                          ("dump_in_thread", "worker thread in the daemon")):
        assert phases[which]["written"] and phases[which]["writer"] == writer, phases[which]
        assert phases[which]["rows"] > 500 and phases[which]["bytes"] > 0
    assert phases["gil_hog"]["gil_holds_50ms"] >= 1
    assert phases["telemetry"]["client"]["scrapes"] >= 1
    # RtLoop's thread needs FrameIo on a socket: the in-process bus has none
    assert "socket" in doc["details"]["rt_thread"]["skipped"]
    for key in ("rt_miss_rate", "rt_miss_rate_gil_hog", "rt_p99_jitter_us_gil_hog",
                "rt_cpu_share", "rt_cycle_us"):
        assert doc[key] is None, key


def test_loop_bench_runs_the_daemon_on_cia402_drives(tmp_path):
    """--drives cia402: the same run with two virtual CiA 402 nodes, the loop
    on the core's CiA 402 link (shape, not timing)."""
    out = tmp_path / "loop.json"
    p = subprocess.run([sys.executable, str(BENCH), "--seconds", "0.5", "--in-process",
                        "--realtime-priority", "0", "--phase-s", "0", "--drives", "cia402",
                        "--json", str(out)],
                       capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert p.returncode in (0, 1), p.stdout + p.stderr
    doc = json.loads(out.read_text())
    d = doc["details"]
    assert d["drives"] == "cia402" and d["drive_link"] == "Cia402WheelLink"
    assert d["cycles"] > 0 and isinstance(doc["cycle_us"], float) and doc["cycle_us"] > 0
    assert isinstance(doc["cpu_share"], float) and doc["cpu_share"] > 0
    assert "[cia402 drives, link Cia402WheelLink]" in p.stdout


def test_rt_thread_bench_measures_rtloops_own_thread(tmp_path):
    """bench/rt_thread.py on its own: RtLoop's thread on the udp_multicast
    bus to a virtual robot process in a private network namespace, plain
    and under the GIL hog (shape, not timing)."""
    from firmware_io.netns import unshare_available

    ok, reason = unshare_available()
    if not ok:
        pytest.skip(f"no private network namespace: {reason}")
    out = tmp_path / "rt.json"
    p = subprocess.run([sys.executable, str(BENCH.with_name("rt_thread.py")), "--seconds", "1",
                        "--hog-s", "0.5", "--realtime-priority", "0", "--json", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    doc = json.loads(out.read_text())
    plain, hog = doc["plain"], doc["gil_hog"]
    # periods of 1 ms for 1 s and 0.5 s; a loaded machine without SCHED_FIFO
    # skips some (counted apart), so only their order of magnitude
    assert plain["cycles"] >= 300 and hog["cycles"] >= 150
    assert hog["gil_holds_50ms"] >= 1
    for w in (plain, hog):
        assert 0 < w["cpu_share"] < 1 and w["cycle_us"] > 0 and 0 <= w["miss_rate"] <= 1
    assert doc["ring_rows_read"] > 500  # the supervisor's thread read the ring
    assert "FrameIo" in doc["transport"] and "rt plain" in p.stdout
