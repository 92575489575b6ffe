"""The daemon's memory stays bounded (lockstep, deterministic, in a process
of its own: tests/supervisor/memory_soak.py): a plan longer than
limits.plan_max_mb is refused in one line, and over rounds of the longest
admitted plan (a 240 m line, 31 MB), a fault and its dump and a reset, the
resident set at rest does not grow (it did by 24 MB in four rounds, 139 ->
163 MB, before freed memory went back to the system and recordings were
encoded block by block), and while a new plan replaces the old one it
exceeds the resting size by at most one plan's budget plus 16 MB."""

import json
import subprocess
import sys
from pathlib import Path

from slipd import config

SOAK = Path(__file__).with_name("memory_soak.py")
MB = 1e6


def test_steady_rss_stays_within_its_budget():
    p = subprocess.run([sys.executable, str(SOAK), "4"], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    d = json.loads(p.stdout)
    plan_mb = config.LimitsConfig().plan_max_mb
    idle, rounds, planned = d["idle"], d["rounds"], d["planned"]
    print(f"RSS at rest {idle / MB:.1f} MB; after rounds "
          f"{[round(r / MB, 1) for r in rounds]} MB; while planning "
          f"{[round(r / MB, 1) for r in planned]} MB; {d['fault_dumps']} fault dumps")
    assert "limits.plan_max_mb" in d["refused"] and "\n" not in d["refused"]
    assert d["fault_dumps"] == 5
    assert max(rounds) - idle < 8 * MB, (idle, rounds)
    assert max(rounds) - min(rounds) < 4 * MB, rounds
    assert max(planned) < idle + (plan_mb + 16) * MB, (idle, planned)
