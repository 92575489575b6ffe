"""RtLoop's own thread measured where the Python daemon's loop is (bench/loop.py).

Usage (on its own; bench/loop.py calls :func:`measure` in its run)::

    .venv/bin/python bench/rt_thread.py [--seconds 20] [--hog-s 10] [--json FILE]

``slipd_core.RtLoop`` runs its period in a C++ thread (``start()``) on the
same configuration, the same virtual robot process and the same
transport as the daemon in bench/loop.py: the udp_multicast HIL bus in a
private network namespace, frames drained and torques sent by the core's
``FrameIo`` on the bus's own sockets, the IMU's pty read by the loop
thread. No Python touches a frame inside the period. Python does what the
supervisor will: it arms the drives (their requests through python-can,
outside the period), gives one velocity command (0.5 m/s, 0.5 rad/s: a
1 m circle), beats every 20 ms (``supervisor_timeout_s`` 0.5 s) and reads
the ring and the events every 20 ms, as the recorder will; that thread's CPU
is reported apart (``supervisor_cpu_share``), it is outside the period.

Measured in one window of ``seconds`` driving, then ``hog_s`` with the GIL
hog of bench/gil_hog.py in this process: the loop timer's misses and
jitter (``RtLoop.timer_stats``), the loop thread's CPU share of a core
(schedstat), the period's busy time from the drain to the torques sent
(``busy_sum_s`` of the snapshot over the cycles), the faults raised.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

V_MPS, W_RADPS = 0.5, 0.5  # a circle of 1 m radius at the daemon's circle speed
BEAT_S = 0.02
SUPERVISOR_TIMEOUT_S = 0.5


def _tids() -> set[int]:
    return {int(t) for t in os.listdir("/proc/self/task")}


def _cpu_s(tid: int) -> float:
    """A thread's on-CPU time [s] (schedstat, ns)."""
    try:
        return int(Path(f"/proc/self/task/{tid}/schedstat").read_text().split()[0]) * 1e-9
    except (OSError, ValueError):
        return float("nan")


class _Supervisor(threading.Thread):
    """Beats, reads the ring and the events every BEAT_S (the supervisor's
    part, outside the period)."""

    def __init__(self, rt: Any) -> None:
        super().__init__(name="bench-rt-supervisor", daemon=True)
        self.rt = rt
        self.cursor = 0
        self.rows = 0
        self.events: list[dict[str, Any]] = []
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.wait(BEAT_S):
            self.rt.beat(time.monotonic())
            rows, self.cursor = self.rt.rows_since(self.cursor, 4096)
            self.rows += len(rows)
            self.events.extend(self.rt.events())


def _window(rt: Any, tids: tuple[int, int], seconds: float) -> dict[str, Any]:
    loop_tid, sup_tid = tids
    rt.reset_timer_stats()
    s0 = rt.snapshot()
    c0, p0, w0 = _cpu_s(loop_tid), _cpu_s(sup_tid), time.monotonic()
    time.sleep(seconds)
    c1, p1, w1 = _cpu_s(loop_tid), _cpu_s(sup_tid), time.monotonic()
    s1 = rt.snapshot()
    st = rt.timer_stats()
    wall = w1 - w0
    cycles = s1["cycles"] - s0["cycles"]
    return {"seconds": wall, "cycles": int(st.cycles), "overruns": int(st.overruns),
            "miss_rate": st.overruns / max(1, st.cycles),
            "skipped_periods": int(st.skipped_periods),
            "p50_jitter_us": st.period_jitter_p50_us, "p99_jitter_us": st.period_jitter_p99_us,
            "max_jitter_us": st.period_jitter_max_us,
            "cpu_share": (c1 - c0) / wall, "supervisor_cpu_share": (p1 - p0) / wall,
            "cycle_us": (s1["busy_sum_s"] - s0["busy_sum_s"]) / max(1, cycles) * 1e6,
            "busy_max_us": s1["busy_max_us"],
            "state": _state(s1["state"]), "fault_code": s1["fault_code"]}


def _state(code: int) -> str:
    from slipd_core import RT_STATES

    return str(RT_STATES[code])


def measure(cfg: Any, seconds: float, hog_s: float) -> dict[str, Any]:
    """RtLoop's thread on ``cfg``'s udp_multicast bus and IMU port, driving
    for ``seconds`` and then ``hog_s`` under the GIL hog (0: none); the
    figures of each window."""
    from gil_hog import GilHog

    import slipd_core as _core
    from firmware_io.bus import open_bus
    from firmware_io.frame_batch import batch_io
    from firmware_io.odrive.client import ODriveAxis
    from firmware_io.poller import BusPoller
    from slipd.estimation import CoreEstimator
    from slipd.rt_loop import cycle_params, rt_loop_params

    d, r = cfg.drives, cfg.robot
    bus = open_bus(cfg.can.interface, cfg.can.channel)
    imu_fd = os.open(cfg.imu.port, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
    try:
        # The axes only send (the arm requests); their listeners go to a
        # poller nobody polls: every frame is the loop's.
        unpolled = BusPoller(bus)
        axes = [ODriveAxis(bus, node, r.gear_ratio, r.wheel_radius_m, direction=direction,
                           notifier=unpolled)
                for node, direction in ((d.left_node_id, d.left_direction),
                                        (d.right_node_id, d.right_direction))]
        io = batch_io(bus)
        if io is None:
            raise RuntimeError(f"{cfg.can.interface} bus has no descriptor for FrameIo")
        link = _core.OdriveLink(*(a.node_id for a in axes),
                                *((a.direction, a.gear_ratio, a.wheel_radius_m) for a in axes))
        layout = cfg.rbf_layout()
        controller = _core.Controller(cfg.controller.kind, cfg.robot_params(), cfg.gains(),
                                      layout.centres, layout.widths, layout.input_scale)
        estimator = CoreEstimator(cfg.estimation, r.wheel_radius_m, r.track_m)
        cycle = _core.Cycle(controller, estimator, cfg.traction_params(),
                            cycle_params(cfg, controller))
        rt = _core.RtLoop(cycle, link, io=io, imu_fd=imu_fd,
                          params=rt_loop_params(cfg, SUPERVISOR_TIMEOUT_S), ring_rows=1 << 14)
        before = _tids()
        rt.beat(time.monotonic())
        rt.start()
        (loop_tid,) = _tids() - before
        sup = _Supervisor(rt)
        sup.start()
        assert sup.native_id is not None
        try:
            # idle first, as the daemon is before a start: the estimator's
            # heading settles on the IMU's yaw before anything is driven
            time.sleep(1.0)
            for a in axes:
                a.clear_faults()
                a.arm()
            # the command first, then the arm request, as the supervisor
            # posts them: RUNNING starts the reference where the robot is
            rt.command("velocity", V_MPS, W_RADPS, t_s=time.monotonic())
            rt.command("arm", t_s=time.monotonic())
            end = time.monotonic() + 5.0
            while _state(rt.snapshot()["state"]) != "running" and time.monotonic() < end:
                time.sleep(0.01)
            if _state(rt.snapshot()["state"]) != "running":
                raise RuntimeError(f"RtLoop did not arm: {rt.snapshot()}")
            time.sleep(1.0)  # arming and acceleration are not the steady state
            plain = _window(rt, (loop_tid, sup.native_id), seconds)
            hog: dict[str, Any] | None = None
            if hog_s > 0:
                with GilHog() as h:
                    hog = _window(rt, (loop_tid, sup.native_id), hog_s)
                hog["gil_holds_50ms"] = h.holds
            rt.command("stop")
            end = time.monotonic() + 10.0
            while _state(rt.snapshot()["state"]) not in ("idle", "fault") and \
                    time.monotonic() < end:
                time.sleep(0.02)
        finally:
            sup.done.set()
            sup.join()
            rt.stop()
            for a in axes:
                a.disarm()
        faults = [e for e in sup.events + rt.events() if e["code"] == _core.RT_EVENTS["FAULT"]]
        return {"plain": plain, "gil_hog": hog, "denied": rt.denied,
                "ring_rows_read": sup.rows, "faults": faults,
                "state_at_end": _state(rt.snapshot()["state"]),
                "transport": "FrameIo on the udp_multicast bus's sockets (no Python pump)"}
    finally:
        os.close(imu_fd)
        bus.shutdown()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--hog-s", type=float, default=10.0)
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--realtime-priority", type=int, default=50)
    p.add_argument("--json", metavar="FILE")
    args = p.parse_args()
    from firmware_io.netns import isolated_command, loopback_only, unshare_available

    if not loopback_only():
        ok, reason = unshare_available()
        if not ok:
            print(f"bench/rt_thread.py: needs a private network namespace ({reason})",
                  file=sys.stderr)
            return 2
        return subprocess.call(isolated_command([sys.executable, *sys.argv]))
    import tempfile

    from loop import GROUP, _config, _RobotProcess

    state_dir = tempfile.mkdtemp(prefix="slipd-bench-rt-")
    robot = _RobotProcess(0.002, os.path.join(state_dir, "imu0"))
    try:
        ns = argparse.Namespace(rate=args.rate, realtime_priority=args.realtime_priority, cpu=-1,
                                spin_us=50.0, no_batch_io=False, no_governor=False)
        res = measure(_config(GROUP, "udp_multicast", robot.imu_path, state_dir, ns),
                      args.seconds, args.hog_s)
    finally:
        robot.close()
    for name in ("plain", "gil_hog"):
        w = res[name]
        if w is not None:
            print(f"  rt {name:8s}: misses {w['miss_rate'] * 100:.3f} % ({w['overruns']} of "
                  f"{w['cycles']}), jitter p99 {w['p99_jitter_us']:.0f} us, max "
                  f"{w['max_jitter_us']:.0f} us; CPU {w['cpu_share'] * 100:.2f} %, cycle "
                  f"{w['cycle_us']:.0f} us; {w['state']}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
