"""Run inside a private network namespace (only loopback): the real daemon
process (`slipd run` on the virtual robot over python-can ``udp_multicast``),
`slipd ros2-bridge`, and a ROS 2 peer (netns_ros2.Peer: ROS 2's conventions
only). The daemon is killed with SIGKILL and started again while the bridge
runs. Prints one JSON line with what it measured.

Usage: python netns_restart.py WORKDIR
Not a test module itself; tests/ros2/test_daemon_restart.py runs it through
firmware_io.netns.run_isolated.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from netns_ros2 import Peer, start_bridge, wait  # noqa: E402

from firmware_io.netns import loopback_only  # noqa: E402
from hil.netns_rig import daemon_config, slipd_command, start_virtual_robot  # noqa: E402
from slipd.control.client import ControlClient  # noqa: E402

DOMAIN = 7  # netns_ros2.Peer's
GROUP = "239.74.163.3"
DIAG_RATE_HZ = 10.0
RECONNECT_S = 0.5  # [ros2] reconnect_s's default


def answers(sock: Path) -> bool:
    try:
        with ControlClient(str(sock), timeout_s=1.0) as c:
            c.call("ping")
        return True
    except Exception:  # noqa: BLE001 - not up (yet)
        return False


def main(work: Path) -> dict[str, Any]:
    assert loopback_only(), "run me inside unshare -n"
    out: dict[str, Any] = {"reconnect_s": RECONNECT_S, "diagnostics_rate_hz": DIAG_RATE_HZ}
    procs: list[subprocess.Popen] = []
    peer = None
    try:
        robot, imu = start_virtual_robot(work, GROUP)
        procs.append(robot)
        sock = work / "slipd.sock"
        cfg = daemon_config(work, GROUP, imu, extra=f"""[ros2]
domain_id = {DOMAIN}
diagnostics_rate_hz = {DIAG_RATE_HZ}
reconnect_s = {RECONNECT_S}
""")

        def start_daemon() -> subprocess.Popen:
            p = subprocess.Popen(slipd_command("run", "--config", str(cfg)),
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=work)
            procs.append(p)
            wait(lambda: answers(sock), 30, "the daemon's socket answers")
            return p

        daemon = start_daemon()
        bridge = start_bridge(cfg)
        procs.append(bridge)
        peer = Peer()
        wait(peer.matched, 20, "DDS endpoints matched")

        def link() -> dict[str, Any]:
            return peer.diagnostics().get("slipd: bridge", {})

        wait(lambda: link().get("connected") == "True", 20, "bridge connected")
        peer.odom.take(N=1000)
        time.sleep(0.5)
        out["odom_before"] = len(peer.odom.take(N=1000))

        # the daemon killed: no goodbye on its socket
        daemon.send_signal(signal.SIGKILL)
        daemon.wait(5)
        t_kill = time.monotonic()
        wait(lambda: link().get("connected") == "False", 10, "bridge says the daemon is gone")
        t_gone_ros = time.time()
        out["gone_reported_after_s"] = time.monotonic() - t_kill
        out["gone_diag"] = link()
        # what the bridge publishes while there is no daemon: nothing. The
        # odom of the last status it got before its first failed poll may
        # still be on its way (DDS on a loaded machine, another topic than
        # the diagnostics); its stamp (when the bridge took that status) is
        # before the failure was reported. One stamped later would be made up.
        peer.odom.take(N=1000)
        time.sleep(1.0)
        late = peer.odom.take(N=1000)
        out["odom_while_gone"] = len(late)
        out["odom_while_gone_stamped_after_report"] = sum(
            1 for o in late if o.header.stamp.sec + 1e-9 * o.header.stamp.nanosec > t_gone_ros)
        rep = peer.call("stop")
        out["stop_while_gone"] = [bool(rep.success), rep.message]
        rep = peer.call("estop")
        out["estop_while_gone"] = [bool(rep.success), rep.message]

        # the daemon back: the bridge reconnects by itself
        start_daemon()
        t_up = time.monotonic()
        wait(lambda: link().get("connected") == "True", 20, "bridge says reconnected")
        out["reconnected_after_s"] = time.monotonic() - t_up
        out["back_diag"] = link()
        peer.odom.take(N=1000)
        time.sleep(0.5)
        odom = peer.odom.take(N=1000)
        out["odom_after"] = len(odom)
        out["odom_after_stamp_age_s"] = (time.time() - (odom[-1].header.stamp.sec + 1e-9 *
                                                         odom[-1].header.stamp.nanosec)
                                         if odom else None)
        rep = peer.call("stop")
        out["stop_after"] = [bool(rep.success), rep.message]
        out["bridge_alive"] = bridge.poll() is None
    finally:
        if peer is not None:
            peer.close()
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    return out


if __name__ == "__main__":
    work = Path(sys.argv[1])
    work.mkdir(parents=True, exist_ok=True)
    os.environ.pop("CYCLONEDDS_URI", None)
    result: dict[str, Any] = {}
    t0 = time.monotonic()
    try:
        result = main(work)
    except Exception as exc:  # noqa: BLE001 - reported to the test as JSON
        result["error"] = f"{type(exc).__name__}: {exc}"
    result["wall_s"] = time.monotonic() - t0
    print(json.dumps(result))
