"""Run inside a private network namespace (only loopback, multicast route on
lo): `slipd virtual-robot` and `slipd run` as separate processes on the
`udp_multicast` CAN bus. Prints one JSON line with the results.

Usage: python netns_hil.py CASE WORKDIR [DRIVES]   (CASE: track | kill;
DRIVES: odrive (default) | cia402, two virtual CiA 402 nodes 1 and 2)
Not a test module itself; tests/supervisor/test_processes.py runs it through
firmware_io.netns.isolated_command.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from firmware_io.netns import check_multicast_isolation
from hil.netns_rig import daemon_config, slipd_command, start_virtual_robot

GROUP = "239.74.163.2"
FIX_PORT = 47801


WATCHDOG_TIMEOUT_S = 1.0


class Robot:
    def __init__(self, floor: str, work: Path, drives: str = "odrive") -> None:
        # Two processes on a possibly loaded machine: a second of room
        # before the drives' watchdog idles them.
        self.p, self.imu = start_virtual_robot(work, GROUP, floor=floor, drives=drives,
                                               fix_port=FIX_PORT,
                                               watchdog_timeout_s=WATCHDOG_TIMEOUT_S)

    def ask(self, cmd: str) -> dict:
        self.p.stdin.write(cmd + "\n")
        self.p.stdin.flush()
        line = self.p.stdout.readline()
        if not line.startswith(f"ok {cmd}"):
            raise RuntimeError(f"virtual-robot answered {line!r}")
        return json.loads(line.split(" ", 2)[2])

    def close(self) -> None:
        self.p.send_signal(signal.SIGTERM)
        try:
            self.p.wait(10)
        except subprocess.TimeoutExpired:
            self.p.kill()


# CiA 402 on the wall clock of a loaded machine: a second of room for the
# drives' answers (SYNCs unanswered, heartbeats) and for slipd's heartbeat
# the drives consume, as for the ODrive's watchdog.
CIA402_DRIVES = """protocol = "cia402"
left_node_id = 1
right_node_id = 2
sync_miss_limit = 1000
drive_consumer_timeout_s = 1.0
"""


def write_config(work: Path, imu: str, drives: str = "odrive") -> Path:
    return daemon_config(work, GROUP, imu, drives=CIA402_DRIVES if drives == "cia402" else "")


def read_status(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def case_track(work: Path, robot: Robot, drives: str) -> dict:
    cfg = write_config(work, robot.imu, drives)
    status = work / "status.json"
    t0 = time.monotonic()
    proc = subprocess.run(
        slipd_command("run", "--config", str(cfg), "--start", '{"type": "line", "length_m": 2.0}',
              "--exit-when-idle", "--status-json", str(status),
              "--position-fix-udp", f"127.0.0.1:{FIX_PORT}"),
        capture_output=True, text=True, timeout=60)
    truth = robot.ask("truth")
    st = read_status(status) or {}
    return {"rc": proc.returncode, "stderr": proc.stderr[-2000:], "seconds": time.monotonic() - t0,
            "truth": {k: truth[k] for k in ("x_m", "y_m", "theta_rad", "v_mps")},
            "state": st.get("state"), "fault": st.get("fault"),
            "fixes_used": st.get("estimation", {}).get("fixes_used"),
            "max_pose_error_m": st.get("tracking", {}).get("max_pose_error_m"),
            "loop": st.get("loop")}


def case_kill(work: Path, robot: Robot, drives: str) -> dict:
    cfg = write_config(work, robot.imu, drives)
    status = work / "status.json"
    proc = subprocess.Popen(
        slipd_command("run", "--config", str(cfg), "--start",
              '{"type": "line", "length_m": 30.0, "v_max_mps": 0.5}',
              "--status-json", str(status), "--status-period", "0.1"),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        st = read_status(status)
        if st and st.get("state") == "running":
            break
        time.sleep(0.05)
    else:
        proc.kill()
        return {"error": "daemon never reached running", "stderr": proc.stderr.read()[-2000:]}
    time.sleep(0.5)
    before = robot.ask("truth")
    proc.send_signal(signal.SIGKILL)
    proc.wait(5)
    t_kill = time.monotonic()
    idle_after = v_idle = None
    while time.monotonic() - t_kill < 3.0:
        truth = robot.ask("truth")
        if truth["tau_nm"] == [0.0, 0.0]:
            idle_after = time.monotonic() - t_kill
            v_idle = truth["v_mps"]
            break
        time.sleep(0.005)
    return {"tau_before": before["tau_nm"], "v_before": before["v_mps"],
            "idle_after_s": idle_after, "v_at_idle": v_idle, "rc": proc.returncode}


def main() -> int:
    case, work = sys.argv[1], Path(sys.argv[2])
    drives = sys.argv[3] if len(sys.argv) > 3 else "odrive"
    check_multicast_isolation("udp_multicast")  # refuses unless only lo is here
    robot = Robot("floor-a", work, drives)
    try:
        out = {"track": case_track, "kill": case_kill}[case](work, robot, drives)
    finally:
        robot.close()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
