"""firmware_io.netns.run_isolated: a command in a private network namespace
whose whole session is killed at its timeout, grandchildren included (a
cross-process test that hung once left its virtual robot running)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from firmware_io.netns import run_isolated, unshare_available

_SPAWNS_AND_HANGS = """
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)"])
print(child.pid, flush=True)
time.sleep(300)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie is gone for our purpose
        return f.read().rsplit(")", 1)[1].split()[0] != "Z"


@pytest.fixture(scope="module", autouse=True)
def netns():
    ok, reason = unshare_available()
    if not ok:
        pytest.skip(f"needs a private network namespace: {reason}")


def test_output_and_status_come_back():
    res = run_isolated([sys.executable, "-c", "import sys; print('hi'); sys.exit(3)"], 30)
    assert res.returncode == 3 and res.stdout == "hi\n"


def test_a_timeout_kills_the_commands_children_too():
    with pytest.raises(subprocess.TimeoutExpired) as exc:
        run_isolated([sys.executable, "-c", _SPAWNS_AND_HANGS], 5.0)
    child = int(exc.value.output.split()[0])  # what it printed before the timeout
    deadline = time.monotonic() + 5.0
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(child), f"grandchild {child} outlived the timeout"
