"""ROS 2 bridge benchmark: cmd_vel to torque, odom rate, and what the bridge
costs the control loop.

Usage::

    .venv/bin/python bench/ros2.py [--seconds 10] [--steps 20] [--json FILE]

Runs inside a private network namespace with only loopback (re-executes
itself under ``unshare -n`` when it is not in one: DDS and the multicast CAN
bus never see a real interface). Four processes, as on a robot: the virtual
robot (``slipd virtual-robot`` on python-can ``udp_multicast``), the daemon
(``slipd run``, the RateTimer loop at 1 kHz), ``slipd ros2-bridge``, and
this one: a ROS 2 peer (tests/ros2/ros_peer.py: ROS 2's names and types
only) that also listens on the CAN bus.

1. ``--seconds`` without the bridge: velocity commands (0.3 m/s, 0.1 rad/s)
   over the control socket every 50 ms, as the bridge would send them;
2. ``--seconds`` with the bridge at ``publish_rate_hz`` (50) odom: the peer
   publishes cmd_vel every 50 ms and reads odom;
3. ``--steps`` steps from rest: the peer publishes cmd_vel 0.4 m/s; the time
   to the first Set_Input_Torque frame on the bus whose torque leaves the
   band the frames at rest kept (the reference's acceleration feed-forward).

Figures (``--json FILE`` writes them): ``cmd_to_torque_ms_p99`` (p50, max;
bound 10 ms plus one loop period), ``odom_rate_hz`` against
``publish_rate_hz``, ``loop_miss_rate`` (timer overruns per cycle) and
``loop_cpu_share`` (the daemon process's CPU per wall second, /proc) of
phases 1 and 2 and their ratios, ``bridge_cpu_share``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "ros2"))

CLK_TCK = os.sysconf("SC_CLK_TCK")
DOMAIN = 9
GROUP = "239.74.163.2"
FIX_PORT = 47811
SET_INPUT_TORQUE = 0x0E


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(math.ceil(q * len(s))) - 1)] if s else math.nan


def _slipd(*args: str) -> list[str]:
    return [sys.executable, "-m", "slipd.cli", *args]


def _ready(p: subprocess.Popen, what: str) -> list[str]:
    seen = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if not line:
            raise RuntimeError(f"{what} exited")
        seen.append(line.strip())
        if line.strip() == "ready":
            return seen
    raise RuntimeError(f"{what} not ready")


class TorqueTap:
    """The Set_Input_Torque frames on the bus, time-stamped on arrival."""

    def __init__(self) -> None:
        import can

        self.bus = can.Bus(interface="udp_multicast", channel=GROUP, receive_own_messages=False)
        self.frames: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.bus.recv(0.1)
            if m is not None and m.arbitration_id == SET_INPUT_TORQUE \
                    and len(m.data) >= 4:  # node 0's (the left wheel's) torque
                self.frames.append((time.monotonic(), struct.unpack("<f", bytes(m.data[:4]))[0]))

    def close(self) -> None:
        self._stop.set()
        self.thread.join(2)
        self.bus.shutdown()


def run(seconds: float, steps: int, realtime_priority: int = 50) -> dict[str, Any]:
    import ros_peer as R
    from cyclonedds.core import Qos
    from cyclonedds.pub import DataWriter
    from cyclonedds.qos import Policy
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    from slipd.control.client import ControlClient
    from slipd.ros2.wire import open_domain

    work = Path(tempfile.mkdtemp(prefix="slipd-bench-ros2-"))
    procs: list[subprocess.Popen] = []
    out: dict[str, Any] = {"seconds": seconds, "realtime_priority": realtime_priority}
    tap = None
    dom = dp = cmd = odom = None
    try:
        robot = subprocess.Popen(
            _slipd("virtual-robot", "--floor", "floor-a", "--can-interface", "udp_multicast",
                   "--can-channel", GROUP, "--position-fix-udp", f"127.0.0.1:{FIX_PORT}",
                   "--imu-link", str(work / "imu0"), "--watchdog-timeout-s", "1.0"),
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1, cwd=work)
        procs.append(robot)
        imu = next(ln.split(":", 1)[1].strip() for ln in _ready(robot, "virtual-robot")
                   if ln.startswith("imu:"))
        sock = work / "slipd.sock"
        cfg = work / "slipd.toml"
        cfg.write_text(f"""
[can]
interface = "udp_multicast"
channel = "{GROUP}"
[imu]
port = "{imu}"
stale_timeout_s = 1.0
[loop]
realtime_priority = {realtime_priority}
lock_memory = false
overrun_streak_limit = 100000
stall_fault_s = 0.0
[drives]
heartbeat_timeout_s = 1.5
encoder_timeout_s = 1.0
[limits]
tracking_error_max_m = 5.0
heading_error_max_rad = 1.5
[state]
directory = "{work / 'state'}"
[socket]
path = "{sock}"
[ros2]
domain_id = {DOMAIN}
""")
        daemon = subprocess.Popen(_slipd("run", "--config", str(cfg), "--position-fix-udp",
                                         f"127.0.0.1:{FIX_PORT}"),
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=work)
        procs.append(daemon)
        c = ControlClient(str(sock), timeout_s=2.0, control=True)
        deadline = time.monotonic() + 60
        while True:
            try:
                st = c.call("status")
                if st["state"] == "idle" and st.get("arm_check_pending") is None \
                        and all(d.get("heartbeat_age_s") is not None for d in st["drives"]):
                    break
            except Exception:  # noqa: BLE001 - not up yet
                c.close()
            if time.monotonic() > deadline:
                raise RuntimeError("daemon not ready")
            time.sleep(0.2)
        time.sleep(1.0)
        rate = float(st["loop"]["rate_hz"])

        def loop_figures() -> tuple[int, int, float, float]:
            lp = c.call("status")["loop"]
            return int(lp["timer_cycles"]), int(lp["overruns"]), _cpu_s(daemon.pid), \
                time.monotonic()

        def phase(body: Any, bridge_pid: int | None) -> dict[str, float]:
            b0 = _cpu_s(bridge_pid) if bridge_pid else 0.0
            n0, o0, c0, w0 = loop_figures()
            body()
            n1, o1, c1, w1 = loop_figures()
            b1 = _cpu_s(bridge_pid) if bridge_pid else 0.0
            return {"miss_rate": (o1 - o0) / max(n1 - n0, 1), "cpu_share": (c1 - c0) / (w1 - w0),
                    "bridge_cpu_share": (b1 - b0) / (w1 - w0)}

        def direct() -> None:
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                c.call("velocity", v_mps=0.3, w_radps=0.1, timeout_s=0.5)
                time.sleep(0.05)

        base = phase(direct, None)
        c.call("stop")
        time.sleep(2.0)
        bridge = subprocess.Popen(_slipd("ros2-bridge", "--config", str(cfg)),
                                  stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                  cwd=work)
        procs.append(bridge)
        _ready(bridge, "ros2-bridge")
        q = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
                Policy.History.KeepLast(10), Policy.Durability.Volatile)
        dom, dp = open_domain(DOMAIN)
        cmd = DataWriter(dp, Topic(dp, "rt/cmd_vel", R.TwistStamped, qos=q), qos=q)
        odom = DataReader(dp, Topic(dp, "rt/odom", R.Odometry, qos=q),
                          qos=Qos(Policy.Reliability.Reliable(
                              max_blocking_time=duration(milliseconds=100)),
                              Policy.History.KeepLast(1000), Policy.Durability.Volatile))
        deadline = time.monotonic() + 30
        while (cmd.get_publication_matched_status().current_count == 0
               or odom.get_subscription_matched_status().current_count == 0):
            if time.monotonic() > deadline:
                raise RuntimeError("DDS endpoints did not match")
            time.sleep(0.02)
        time.sleep(0.5)

        def send(v: float, w: float) -> None:
            cmd.write(R.TwistStamped(header=R.Header(stamp=R.stamp_now(time.time())),
                                     twist=R.Twist(linear=R.Vector3(x=v),
                                                   angular=R.Vector3(z=w))))

        n_odom = [0]

        def over_dds() -> None:
            odom.take(N=1000)
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                send(0.3, 0.1)
                n_odom[0] += len(odom.take(N=1000))
                time.sleep(0.05)

        t0 = time.monotonic()
        load = phase(over_dds, bridge.pid)
        odom_wall = time.monotonic() - t0
        n_odom[0] += len(odom.take(N=1000))
        # steps from rest, seen on the bus
        c.call("stop")
        time.sleep(2.0)
        tap = TorqueTap()
        lat: list[float] = []
        debug: list[dict[str, Any]] = []
        for _ in range(steps):
            c.call("velocity", v_mps=0.0, w_radps=0.0, timeout_s=0.0)  # armed, at rest
            deadline = time.monotonic() + 10
            while c.call("status")["state"] != "running":
                if time.monotonic() > deadline:
                    raise RuntimeError("did not arm")
                time.sleep(0.05)
            time.sleep(0.4)
            t_rest = time.monotonic()
            time.sleep(0.3)
            rest = [tq for t, tq in tap.frames if t >= t_rest]
            mu = sum(rest) / len(rest)
            sd = math.sqrt(sum((x - mu) ** 2 for x in rest) / len(rest))
            t_pub = time.monotonic()
            send(0.4, 0.0)
            time.sleep(0.3)
            # the step's feed-forward is sustained (the reference accelerates
            # for 0.4 s): the first frame from which the median of six
            # frames leaves the rest's mean by 3 standard deviations
            after = [(t, tq) for t, tq in tap.frames if t >= t_pub]
            dev = [abs(tq - mu) for _, tq in after]
            hit = next((after[i][0] for i in range(len(after) - 6)
                        if sorted(dev[i:i + 6])[3] > 3 * sd + 1e-3), None)
            if len(debug) < 3:
                debug.append({"rest_mean_nm": mu, "rest_sd_nm": sd, "rest_frames": len(rest),
                              "after_frames": len(after),
                              "after_max_dev_nm": max(dev, default=None)})
            if hit is not None:
                lat.append((hit - t_pub) * 1e3)
            c.call("stop")
            deadline = time.monotonic() + 10
            while c.call("status")["state"] != "idle":
                if time.monotonic() > deadline:
                    raise RuntimeError("did not stop")
                time.sleep(0.05)
        pub_hz = 50.0
        out.update({
            "cmd_to_torque_ms_p50": _pct(lat, 0.5), "cmd_to_torque_ms_p99": _pct(lat, 0.99),
            "cmd_to_torque_ms_max": max(lat) if lat else math.nan,
            "cmd_to_torque_bound_ms": 10.0 + 1e3 / rate, "steps": steps,
            "steps_seen": len(lat), "step_detail": debug,
            "publish_rate_hz": pub_hz, "odom_rate_hz": n_odom[0] / odom_wall,
            "loop_miss_rate_without": base["miss_rate"], "loop_miss_rate_with": load["miss_rate"],
            "loop_cpu_share_without": base["cpu_share"], "loop_cpu_share_with": load["cpu_share"],
            "bridge_cpu_share": load["bridge_cpu_share"],
        })
        out["odom_rate_error"] = abs(out["odom_rate_hz"] / pub_hz - 1)
        out["miss_rate_ratio"] = (load["miss_rate"] / base["miss_rate"]
                                  if base["miss_rate"] > 0 else
                                  (1.0 if load["miss_rate"] == 0 else math.inf))
        out["cpu_share_ratio"] = load["cpu_share"] / base["cpu_share"]
        c.close()
    finally:
        if tap is not None:
            tap.close()
        cmd = odom = None
        del dp, dom  # the participant before the interpreter exits
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--realtime-priority", type=int, default=50, metavar="N",
                    help="the daemon's [loop] realtime_priority (SCHED_FIFO; 50, as deployed; "
                    "0: the normal class, where the bridge's process competes with the loop)")
    args = ap.parse_args()
    from firmware_io.netns import isolated_command, loopback_only, unshare_available

    if not loopback_only():
        ok, why = unshare_available()
        if not ok:
            print(f"bench/ros2.py: needs a private network namespace: {why}", file=sys.stderr)
            return 2
        return subprocess.call(isolated_command([sys.executable, *sys.argv]))
    res = run(args.seconds, args.steps, args.realtime_priority)
    print(json.dumps(res, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
