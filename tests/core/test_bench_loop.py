"""bench/loop.py --json: the daemon's figures beside the machine's floor (the
bare RateTimer, same rate and duration) and their ratios; a short run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "bench" / "loop.py"


def test_loop_bench_json_has_the_bare_timer_floor_and_ratios(tmp_path):
    out = tmp_path / "loop.json"
    p = subprocess.run([sys.executable, str(BENCH), "--seconds", "1", "--in-process",
                        "--realtime-priority", "0", "--json", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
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
