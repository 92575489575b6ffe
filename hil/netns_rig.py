"""The daemon and the virtual robot as separate processes on python-can's
``udp_multicast`` bus, for runs inside a private network namespace
(firmware_io.netns): the start-up the netns runs share
(tests/supervisor/netns_hil.py, tests/ros2/netns_restart.py, bench/ros2.py).

The staleness limits of the daemon's configuration leave a second of room:
two processes on the wall clock of a possibly loaded machine (these runs
assert behaviour; timing figures are lockstep's).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

__all__ = ["daemon_config", "slipd_command", "start_virtual_robot"]


def slipd_command(*args: str) -> list[str]:
    """``slipd ARGS`` as this interpreter runs it."""
    return [sys.executable, "-m", "slipd.cli", *args]


def start_virtual_robot(work: Path, group: str, *, floor: str = "floor-a",
                        drives: str = "odrive", fix_port: int | None = None,
                        watchdog_timeout_s: float = 1.0,
                        ready_timeout_s: float = 60.0) -> tuple[subprocess.Popen, str]:
    """``slipd virtual-robot`` on multicast group ``group``, its IMU linked in
    ``work`` (not the user's runtime directory), position fixes sent to
    127.0.0.1:``fix_port`` if given; returns the process (stdin and stdout
    piped, for its fault-injection commands) and the IMU's port once it is
    ready. The drives' watchdog is ``watchdog_timeout_s`` [s]."""
    args = ["virtual-robot", "--floor", floor, "--drives", drives,
            "--can-interface", "udp_multicast", "--can-channel", group,
            "--imu-link", str(work / "imu0"), "--watchdog-timeout-s", str(watchdog_timeout_s)]
    if fix_port is not None:
        args += ["--position-fix-udp", f"127.0.0.1:{fix_port}"]
    p = subprocess.Popen(slipd_command(*args), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True, bufsize=1, cwd=work)
    imu = None
    deadline = time.monotonic() + ready_timeout_s
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if not line:
            raise RuntimeError("virtual-robot exited during start-up")
        if line.startswith("imu:"):
            imu = line.split(":", 1)[1].strip()
        if line.strip() == "ready":
            if imu is None:
                raise RuntimeError("virtual-robot was ready without naming its IMU port")
            return p, imu
    p.kill()
    raise RuntimeError(f"virtual-robot not ready within {ready_timeout_s:g} s")


def daemon_config(work: Path, group: str, imu: str, *, realtime_priority: int = 0,
                  drives: str = "", extra: str = "") -> Path:
    """``work``/slipd.toml for ``slipd run`` against that robot: its bus and
    IMU, no real-time settings but ``realtime_priority``, a second of room in
    the staleness limits, the state directory and socket in ``work``;
    ``drives`` is added to the [drives] section and ``extra`` (whole
    sections) at the end. Returns its path."""
    cfg = work / "slipd.toml"
    cfg.write_text(f"""
[can]
interface = "udp_multicast"
channel = "{group}"
[imu]
port = "{imu}"
stale_timeout_s = 1.0
[loop]
realtime_priority = {realtime_priority}
lock_memory = false
overrun_streak_limit = 100000
stall_fault_s = 0.0  # a loaded machine stalls; the drives' watchdog bounds it here
[drives]
heartbeat_timeout_s = 1.5
encoder_timeout_s = 1.0
{drives}
[state]
directory = "{work / 'state'}"
[socket]
path = "{work / 'slipd.sock'}"
{extra}""")
    return cfg
