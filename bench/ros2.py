"""ROS 2 bridge benchmark: cmd_vel to torque, odom rate, and what the bridge
costs the control loop.

Usage::

    .venv/bin/python bench/ros2.py [--seconds 5] [--rounds 3] [--steps 20] [--json FILE]

Runs inside a private network namespace with only loopback (re-executes
itself under ``unshare -n`` when it is not in one: DDS and the multicast CAN
bus never see a real interface). Four processes, as on a robot: the virtual
robot (``slipd virtual-robot`` on python-can ``udp_multicast``), the daemon
(``slipd run``, the RateTimer loop at 1 kHz), ``slipd ros2-bridge``, and
this one: a ROS 2 peer (tests/ros2/ros_peer.py: ROS 2's names and types
only) that also listens on the CAN bus.

Interleaved rounds (``--rounds``, each condition ``--seconds`` per round, so
that the machine's other load falls on every condition alike):

- ``without``: velocity commands (0.3 m/s, 0.1 rad/s) over the control
  socket every 50 ms, as the bridge would send them;
- ``ping_requests``, ``odometry_requests``: the same, plus a ``ping`` (a
  request that costs the handler nothing) or an ``odometry`` request per
  odom period, from this process: the daemon's share of the bridge's
  requests without the bridge's process;
- ``bridge_requests``: plus a ``status`` per diagnostics period: all the
  bridge asks of the daemon;
- ``bridge``: ``slipd ros2-bridge`` at ``publish_rate_hz`` (50) odom, the
  peer publishing cmd_vel every 50 ms and reading odom;
- ``bridge_socket_normal_class``: the same with the daemon's control-socket
  thread put in the normal class for the phase (``[socket] realtime =
  false``), so the kernel may preempt it while it holds the interpreter lock.

Then ``--steps`` steps from rest: the peer publishes cmd_vel 0.4 m/s; the
time to the first Set_Input_Torque frame on the bus whose torque leaves the
band the frames at rest kept (the reference's acceleration feed-forward).

Figures (``--json FILE`` writes them): ``cmd_to_torque_ms_p99`` (p50, max;
bound 10 ms plus one loop period), ``odom_rate_hz`` against
``publish_rate_hz``, ``loop_miss_rate`` (timer overruns per cycle) and
``loop_cpu_share`` (the daemon process's CPU per wall second, /proc)
without and with the bridge and their ratios, ``bridge_cpu_share``; per
condition (``conditions``) the miss rate and its ratio to ``without``, the
CPU shares of the daemon, its loop thread, its socket thread and the bridge,
how often the kernel preempted the socket thread, the requests made.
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

from hil.netns_rig import daemon_config, slipd_command, start_virtual_robot  # noqa: E402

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


def _thread_cpu_s(pid: int) -> dict[int, float]:
    """CPU seconds of each of ``pid``'s threads."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out[int(task.name)] = _cpu_s_of(task / "stat")
        except (OSError, ValueError):
            pass  # the thread ended
    return out


def _thread_preempted(pid: int) -> dict[int, int]:
    """Involuntary context switches of each of ``pid``'s threads: how often
    the kernel took the CPU from it while it ran (for a thread holding the
    interpreter lock, a window in which the control loop cannot run Python)."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            for line in (task / "status").read_text().splitlines():
                if line.startswith("nonvoluntary_ctxt_switches:"):
                    out[int(task.name)] = int(line.split()[1])
        except (OSError, ValueError):
            pass
    return out


def _cpu_s_of(stat: Path) -> float:
    fields = stat.read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _ratio(x: float, base: float) -> float:
    return x / base if base > 0 else (1.0 if x == 0 else math.inf)


def _summary(runs: list[dict[str, Any]], pid: int) -> dict[str, Any]:
    """One condition's rounds summed: miss rate, CPU shares (the daemon, its
    threads, the bridge), requests."""
    wall = sum(r["wall_s"] for r in runs)
    cycles = sum(r["cycles"] for r in runs)
    threads: dict[int, float] = {}
    for r in runs:
        for tid, cpu in r["threads_cpu_s"].items():
            threads[tid] = threads.get(tid, 0.0) + cpu
    preempted: dict[int, int] = {}
    for r in runs:
        for tid, n in r["threads_preempted"].items():
            preempted[tid] = preempted.get(tid, 0) + n
    requests: dict[str, int] = {}
    for r in runs:
        for k, n in r["requests"].items():
            requests[k] = requests.get(k, 0) + n
    loop_tid = _loop_thread(pid, threads)
    return {"rounds": len(runs), "wall_s": wall, "cycles": cycles,
            "overruns": sum(r["overruns"] for r in runs),
            "miss_rate": sum(r["overruns"] for r in runs) / max(cycles, 1),
            "cpu_share": sum(r["cpu_s"] for r in runs) / wall,
            "bridge_cpu_share": sum(r["bridge_cpu_s"] for r in runs) / wall,
            "threads_cpu_share": {tid: cpu / wall for tid, cpu in threads.items()},
            "threads_preempted_per_s": {tid: n / wall for tid, n in preempted.items()},
            "loop_thread": loop_tid, "loop_thread_cpu_share": threads[loop_tid] / wall,
            "requests": requests}


def _policy(pid: int, tid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/task/{tid}/stat").read_text().rsplit(")", 1)[1]
                   .split()[38])
    except (OSError, ValueError, IndexError):
        return -1


def _loop_thread(pid: int, cpu_s: dict[int, float]) -> int:
    """The control loop's thread: the SCHED_FIFO one, else the busiest."""
    fifo = [tid for tid in cpu_s if _policy(pid, tid) == 1]
    return fifo[0] if fifo else max(cpu_s, key=cpu_s.__getitem__)


def run(seconds: float, steps: int, realtime_priority: int = 50,
        rounds: int = 3) -> dict[str, Any]:
    import ros_peer as R
    from cyclonedds.core import Qos
    from cyclonedds.pub import DataWriter
    from cyclonedds.qos import Policy
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    from slipd import config as config_mod
    from slipd.control.client import ControlClient, ControlError
    from slipd.ros2.wire import open_domain

    work = Path(tempfile.mkdtemp(prefix="slipd-bench-ros2-"))
    procs: list[subprocess.Popen] = []
    out: dict[str, Any] = {"seconds": seconds, "rounds": rounds,
                           "realtime_priority": realtime_priority}
    tap = None
    dds: dict[str, Any] = {}
    try:
        robot, imu = start_virtual_robot(work, GROUP, fix_port=FIX_PORT)
        procs.append(robot)
        sock = work / "slipd.sock"
        cfg = daemon_config(work, GROUP, imu, realtime_priority=realtime_priority,
                            extra=f"""[limits]
tracking_error_max_m = 5.0
heading_error_max_rad = 1.5
[ros2]
domain_id = {DOMAIN}
""")
        daemon = subprocess.Popen(slipd_command("run", "--config", str(cfg), "--position-fix-udp",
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

        bridge_cfg = config_mod.load(str(cfg)).ros2
        diag_period = 1.0 / bridge_cfg.diagnostics_rate_hz
        odom_period = 1.0 / bridge_cfg.publish_rate_hz
        load = ControlClient(str(sock), timeout_s=2.0)  # the bridge's status connection

        def loop_figures() -> tuple[int, int, float, float, dict[int, float], dict[int, int]]:
            lp = c.call("status")["loop"]
            return int(lp["timer_cycles"]), int(lp["overruns"]), _cpu_s(daemon.pid), \
                time.monotonic(), _thread_cpu_s(daemon.pid), _thread_preempted(daemon.pid)

        def phase(body: Any, bridge_pid: int | None) -> dict[str, Any]:
            b0 = _cpu_s(bridge_pid) if bridge_pid else 0.0
            n0, o0, c0, w0, t0, p0 = loop_figures()
            requests = body()
            n1, o1, c1, w1, t1, p1 = loop_figures()
            b1 = _cpu_s(bridge_pid) if bridge_pid else 0.0
            wall = w1 - w0
            return {"cycles": n1 - n0, "overruns": o1 - o0, "wall_s": wall,
                    "cpu_s": c1 - c0, "bridge_cpu_s": b1 - b0,
                    "threads_cpu_s": {tid: t1[tid] - t0.get(tid, 0.0) for tid in t1},
                    "threads_preempted": {tid: p1[tid] - p0.get(tid, 0) for tid in p1},
                    "requests": requests}

        def paced(seconds: float, poll: str | None, status: bool) -> dict[str, int]:
            """What the bridge asks of the daemon, from this process: a velocity
            command every 50 ms (cmd_vel at 20 Hz), with ``poll`` (``odometry``,
            or ``ping``: a request that costs the handler nothing) one request
            per odom period, with ``status`` one status per diagnostics period."""
            counts = {"velocity": 0, "status": 0}
            t = time.monotonic()
            t_end = t + seconds
            due = {"velocity": t, "status": t if status else math.inf}
            every = {"velocity": 0.05, "status": diag_period}
            if poll is not None:
                counts[poll], due[poll], every[poll] = 0, t, odom_period
            while True:
                what = min(due, key=due.__getitem__)
                if due[what] >= t_end:
                    return counts
                delay = due[what] - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if what == "velocity":
                    c.call("velocity", v_mps=0.3, w_radps=0.1, timeout_s=0.5)
                else:
                    load.call(what)
                counts[what] += 1
                due[what] += every[what]

        def find_socket_thread() -> int:
            """The control socket's thread: the one (not the loop) whose CPU
            grows most over a burst of pings."""
            t0 = _thread_cpu_s(daemon.pid)
            for _ in range(1000):
                load.call("ping")
            t1 = _thread_cpu_s(daemon.pid)
            loop_tid = _loop_thread(daemon.pid, t1)
            return max((tid for tid in t1 if tid != loop_tid),
                       key=lambda tid: t1[tid] - t0.get(tid, 0.0))

        socket_tid = find_socket_thread()
        out["socket_thread"] = socket_tid
        out["socket_thread_policy"] = {os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_OTHER:
                                       "SCHED_OTHER"}.get(os.sched_getscheduler(socket_tid), "?")
        out["socket_thread_priority"] = os.sched_getparam(socket_tid).sched_priority

        def normal_class_socket(body: Any) -> Any:
            """``body`` with the control socket's thread in the normal class (as
            with ``[socket] realtime = false``), then back as it was: the
            kernel may preempt it for any other work while it holds the
            interpreter lock the loop waits for."""
            policy = os.sched_getscheduler(socket_tid)
            param = os.sched_getparam(socket_tid)
            os.sched_setscheduler(socket_tid, os.SCHED_OTHER, os.sched_param(0))
            try:
                return body()
            finally:
                os.sched_setscheduler(socket_tid, policy, param)

        n_odom = [0]
        odom_wall = [0.0]

        def start_bridge() -> subprocess.Popen:
            bridge = subprocess.Popen(slipd_command("ros2-bridge", "--config", str(cfg)),
                                      stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                      text=True, cwd=work)
            procs.append(bridge)
            _ready(bridge, "ros2-bridge")
            if not dds:
                q = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
                        Policy.History.KeepLast(10), Policy.Durability.Volatile)
                dds["dom"], dds["dp"] = open_domain(DOMAIN)
                dp = dds["dp"]
                dds["cmd"] = DataWriter(dp, Topic(dp, "rt/cmd_vel", R.TwistStamped, qos=q),
                                        qos=q)
                dds["odom"] = DataReader(dp, Topic(dp, "rt/odom", R.Odometry, qos=q),
                                         qos=Qos(Policy.Reliability.Reliable(
                                             max_blocking_time=duration(milliseconds=100)),
                                             Policy.History.KeepLast(1000),
                                             Policy.Durability.Volatile))
            cmd, odom = dds["cmd"], dds["odom"]
            deadline = time.monotonic() + 30
            while (cmd.get_publication_matched_status().current_count == 0
                   or odom.get_subscription_matched_status().current_count == 0):
                if time.monotonic() > deadline:
                    raise RuntimeError("DDS endpoints did not match")
                time.sleep(0.02)
            time.sleep(0.5)
            return bridge

        def stop_bridge(bridge: subprocess.Popen) -> None:
            bridge.send_signal(signal.SIGTERM)
            bridge.wait(15)
            # its participant leaves discovery before the next one comes
            deadline = time.monotonic() + 30
            while dds["cmd"].get_publication_matched_status().current_count:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.05)

        def bridge_phase() -> dict[str, Any]:
            bridge = start_bridge()
            odom = dds["odom"]

            def over_dds() -> dict[str, int]:
                odom.take(N=1000)
                t0 = time.monotonic()
                t_end = t0 + seconds
                n = 0
                while time.monotonic() < t_end:
                    send(0.3, 0.1)
                    n += 1
                    n_odom[0] += len(odom.take(N=1000))
                    time.sleep(0.05)
                n_odom[0] += len(odom.take(N=1000))
                odom_wall[0] += time.monotonic() - t0
                return {"cmd_vel": n}

            out = phase(over_dds, bridge.pid)
            stop_bridge(bridge)
            return out

        def send(v: float, w: float) -> None:
            dds["cmd"].write(R.TwistStamped(header=R.Header(stamp=R.stamp_now(time.time())),
                                            twist=R.Twist(linear=R.Vector3(x=v),
                                                          angular=R.Vector3(z=w))))

        # Interleaved rounds, so that the machine's other load falls on every
        # condition alike: without the bridge (velocity commands only), the
        # bridge's socket requests made from here (odometry only; odometry
        # and status: the daemon's share without the bridge's process), and
        # the bridge itself.
        conditions = {
            "without": lambda: phase(lambda: paced(seconds, None, False), None),
            "ping_requests": lambda: phase(lambda: paced(seconds, "ping", False), None),
            "odometry_requests": lambda: phase(lambda: paced(seconds, "odometry", False), None),
            "bridge_requests": lambda: phase(lambda: paced(seconds, "odometry", True), None),
            "bridge": bridge_phase,
            "bridge_socket_normal_class": lambda: normal_class_socket(bridge_phase),
        }
        phases: dict[str, list[dict[str, Any]]] = {k: [] for k in conditions}
        for _ in range(rounds):
            for name, body in conditions.items():
                phases[name].append(body())
                c.call("stop")
                time.sleep(0.5)
        load.close()
        figures = {name: _summary(runs, daemon.pid) for name, runs in phases.items()}
        out["conditions"] = figures
        out["loop_thread"] = figures["without"]["loop_thread"]
        for f in figures.values():
            f["socket_thread_cpu_share"] = f["threads_cpu_share"].get(out["socket_thread"], 0.0)
            f["socket_thread_preempted_per_s"] = f["threads_preempted_per_s"].get(
                out["socket_thread"], 0.0)
        base, with_bridge = figures["without"], figures["bridge"]
        # the daemon's CPU per request of its own: the requests' CPU over what
        # the velocity commands alone cost, per request
        for name in ("ping_requests", "odometry_requests", "bridge_requests"):
            f = figures[name]
            extra = sum(f["requests"].get(k, 0) for k in ("ping", "odometry", "status"))
            f["daemon_cpu_us_per_request"] = (
                (f["cpu_share"] - base["cpu_share"]) * f["wall_s"] / extra * 1e6
                if extra else math.nan)
        # steps from rest, seen on the bus
        c.call("stop")
        time.sleep(2.0)
        start_bridge()
        tap = TorqueTap()
        lat: list[float] = []
        debug: list[dict[str, Any]] = []

        def one_step() -> None:
            deadline = time.monotonic() + 10
            while True:  # armed, at rest (a stop may still be braking)
                try:
                    c.call("velocity", v_mps=0.0, w_radps=0.0, timeout_s=0.0)
                    break
                except ControlError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.1)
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

        out["steps_failed"] = 0
        for _ in range(steps):
            try:
                one_step()
            except (ControlError, RuntimeError) as exc:
                # one step lost (the machine's load can leave the robot
                # rolling); the figures of the others stand
                out["steps_failed"] += 1
                out["steps_error"] = str(exc)
                st = c.call("status")
                out["steps_error_state"] = [st["state"], st.get("fault")]
                try:
                    c.call("reset")
                except ControlError:
                    pass
                time.sleep(2.0)
        pub_hz = 50.0
        out.update({
            "cmd_to_torque_ms_p50": _pct(lat, 0.5), "cmd_to_torque_ms_p99": _pct(lat, 0.99),
            "cmd_to_torque_ms_max": max(lat) if lat else math.nan,
            "cmd_to_torque_bound_ms": 10.0 + 1e3 / rate, "steps": steps,
            "steps_seen": len(lat), "step_detail": debug,
            "publish_rate_hz": pub_hz, "odom_rate_hz": n_odom[0] / odom_wall[0],
            "loop_miss_rate_without": base["miss_rate"],
            "loop_miss_rate_with": with_bridge["miss_rate"],
            "loop_cpu_share_without": base["cpu_share"],
            "loop_cpu_share_with": with_bridge["cpu_share"],
            "bridge_cpu_share": with_bridge["bridge_cpu_share"],
        })
        out["odom_rate_error"] = abs(out["odom_rate_hz"] / pub_hz - 1)
        for f in figures.values():
            f["miss_rate_ratio"] = _ratio(f["miss_rate"], base["miss_rate"])
            f["cpu_share_ratio"] = f["cpu_share"] / base["cpu_share"]
        out["miss_rate_ratio"] = with_bridge["miss_rate_ratio"]
        out["cpu_share_ratio"] = with_bridge["cpu_share_ratio"]
        c.close()
    finally:
        if tap is not None:
            tap.close()
        dds.clear()  # the participant before the interpreter exits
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
    ap.add_argument("--seconds", type=float, default=5.0,
                    help="one condition's phase per round")
    ap.add_argument("--rounds", type=int, default=3,
                    help="rounds of the interleaved conditions")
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
    res = run(args.seconds, args.steps, args.realtime_priority, args.rounds)
    print(json.dumps(res, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
