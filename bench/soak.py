"""Soak with injected faults: the daemon driving the virtual robot on the wall
clock, an IMU unplugged every ~45 s (a category 1 fault: the controlled stop
brakes along the path, then the fault's dump is written), the robot reset
and driving again at once, while the dump is still being written.

Usage::

    .venv/bin/python bench/soak.py [--minutes 4] [--fault-every-s 45]
                                   [--writer child|thread] [--json FILE]

Counted: OVERRUN_STREAK and LOOP_STALL faults (the loop, late, stopping the
robot itself), whether every category 1 stop completed as category 1 (its
fault's reason "controlled stop: at rest", the stop's category 1; an
escalation to category 0 says otherwise), the dumps written, and the loop's
deadline misses over the soak and in the 15 s after each injection.
``--writer thread`` writes the dumps in the daemon's process (the recording
worker thread running the MCAP writer itself, as slipd did before the child
writer), for the comparison. The loop's limits are the defaults
(``loop.overrun_streak_limit`` 20, ``loop.stall_fault_s`` 0.05).

The robot runs in a process of its own in a private loopback-only network
namespace when one can be made (as bench/loop.py), else in this process.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import loop as loop_bench  # noqa: E402 - bench/loop.py: the robot process and the netns

WINDOW_S = 15.0
CIRCLE = {"type": "circle", "radius_m": 1.0, "turns": 40.0, "v_max_mps": 0.5}


class _Robot:
    """The virtual robot: its own process (stdin commands) or this one."""

    def __init__(self, separate: bool, state_dir: str) -> None:
        self.separate = separate
        if separate:
            self.proc = loop_bench._RobotProcess(0.002, os.path.join(state_dir, "imu0"))
            self.imu_path = self.proc.imu_path
        else:
            from hil.robot import VirtualRobot

            self.robot = VirtualRobot(floor="floor-a", can_channel="bench-soak", seed=5,
                                      encoder_period_s=0.002).start()
            self.imu_path = self.robot.imu_path

    def command(self, cmd: str) -> str:
        if not self.separate:
            getattr(self.robot, cmd.replace("-", "_"))()
            return "ok"
        p = self.proc.p
        p.stdin.write(cmd + "\n")
        p.stdin.flush()
        return p.stdout.readline().strip()

    def close(self) -> None:
        if self.separate:
            self.proc.close()
        else:
            self.robot.stop()


def _config(channel: str, interface: str, imu: str, state: str, prio: int) -> Any:
    from slipd import config

    return config.from_dict({
        "can": {"interface": interface, "channel": channel},
        "imu": {"port": imu},
        "loop": {"rate_hz": 1000.0, "realtime_priority": prio, "lock_memory": True},
        "drives": {"heartbeat_timeout_s": 0.5, "encoder_timeout_s": 0.1},
        "state": {"directory": state, "checkpoint_period_s": 30.0},
    })


def _wait(pred: Any, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return bool(pred())


def soak(args: argparse.Namespace) -> dict[str, Any]:
    from firmware_io.netns import loopback_only
    from hil.lockstep import heard_from
    from slipd.safety import State
    from slipd.supervisor import CommandError, Supervisor

    separate = loopback_only() and not args.in_process
    state_dir = tempfile.mkdtemp(prefix="slipd-soak-")
    robot = _Robot(separate, state_dir)
    if separate:
        cfg = _config(loop_bench.GROUP, "udp_multicast", robot.imu_path, state_dir,
                      args.realtime_priority)
    else:
        cfg = _config("bench-soak", "virtual", robot.imu_path, state_dir, args.realtime_priority)
    sup = Supervisor(cfg).open()
    sup.recordings_in_child = args.writer == "child"
    fixes = None
    stops: list[dict[str, Any]] = []
    lost: list[str] = []
    try:
        if separate:
            from slipd.position_udp import FixListener

            fixes = FixListener("127.0.0.1", loop_bench.FIX_PORT, sup.position_fix,
                                time.monotonic, cfg.estimation.fix_max_age_s,
                                cfg.position.max_clock_offset_s)
        else:
            robot.robot.on_position_fix = lambda t, x, y: sup.position_fix(x, y, t)
        timer = sup.loop._timer
        timer.reset_stats()
        t0 = time.monotonic()
        t_end = t0 + args.minutes * 60.0
        next_fault = t0 + args.fault_every_s
        while time.monotonic() < t_end:
            if sup.state in (State.FAULT, State.ESTOP):
                if sup.fault is not None:
                    lost.append(f"{sup.fault.code.name}: {sup.fault.reason}")
                sup.reset()
            if sup.state is not State.RUNNING:
                if not _wait(lambda: heard_from(sup), 10.0):
                    raise RuntimeError("drives and IMU not heard from within 10 s")
                try:
                    sup.start(CIRCLE)
                except CommandError as exc:  # a fault since the reset
                    lost.append(f"start refused: {exc}")
                    _wait(lambda: sup.state in (State.FAULT, State.ESTOP, State.IDLE), 10.0)
                    continue
                if sup.wait_for_state(State.RUNNING, 5.0) is not State.RUNNING:
                    lost.append(f"did not start: {sup.fault}")
                    continue
            while time.monotonic() < min(next_fault, t_end) and sup.state is State.RUNNING:
                time.sleep(0.05)
            if sup.state is not State.RUNNING:
                continue  # it faulted on its own: counted at the next reset
            if time.monotonic() >= t_end:
                break
            next_fault += args.fault_every_s
            before = timer.stats()
            dumps0 = sup.status()["recording"]["fault_dumps"]
            t_inj = time.monotonic()
            robot.command("unplug-imu")
            sup.wait_for_state({State.FAULT_STOP, State.FAULT}, 5.0)
            ended = sup.wait_for_state(State.FAULT, 10.0)
            robot.command("replug-imu")
            st = sup.status()
            stop = st.get("stop") or {}
            f = st.get("fault") or {}
            row: dict[str, Any] = {
                "t_s": t_inj - t0, "fault": f.get("name"), "reason": f.get("reason"),
                "stop_category": stop.get("category"), "ended": ended.value,
                "stop_s": time.monotonic() - t_inj}
            row["completed_as_category_1"] = (
                f.get("name") == "IMU_STALE" and stop.get("category") == 1
                and "controlled stop: at rest" in str(f.get("reason")))
            # Driving again at once: the dump is being written meanwhile.
            time.sleep(0.2)  # the IMU's port reopened
            sup.reset()
            if _wait(lambda: heard_from(sup), 10.0):
                try:
                    sup.start(CIRCLE)
                except CommandError as exc:
                    lost.append(f"start refused: {exc}")
            time.sleep(max(0.0, WINDOW_S - (time.monotonic() - t_inj)))
            after = timer.stats()
            row["window_overruns"] = int(after.overruns - before.overruns)
            row["window_miss_rate"] = ((after.overruns - before.overruns)
                                       / max(1, after.cycles - before.cycles))
            row["dump_written_within_window"] = sup.status()["recording"]["fault_dumps"] > dumps0
            stops.append(row)
            print(json.dumps(row), flush=True)
        st = timer.stats()
        wall = time.monotonic() - t0
        if sup.state in (State.FAULT, State.ESTOP) and sup.fault is not None:
            lost.append(f"{sup.fault.code.name}: {sup.fault.reason}")
        sup.stop()
        sup.wait_for_state({State.IDLE, State.FAULT}, 10.0)
        sup.flush_recordings()
        counts = {name: n for (_, name), n in sup.fault_counts.items()}
        rec = sup.status()["recording"]
    finally:
        if fixes is not None:
            fixes.close()
        sup.close()
        robot.close()
    return {
        "writer": args.writer, "minutes": wall / 60.0, "injected": len(stops),
        "overrun_streak_faults": counts.get("OVERRUN_STREAK", 0),
        "loop_stall_faults": counts.get("LOOP_STALL", 0),
        "category_1_completed": sum(1 for r in stops if r["completed_as_category_1"]),
        "fault_dumps": rec["fault_dumps"], "recording_error": rec["error"],
        "miss_rate": st.overruns / max(1, st.cycles), "overruns": int(st.overruns),
        "cycles": int(st.cycles),
        "max_window_overruns": max((r["window_overruns"] for r in stops), default=0),
        "fault_counts": counts, "other_faults": lost, "stops": stops,
        "robot": "separate process (udp_multicast, private netns)" if separate
        else "this process (virtual bus)",
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--minutes", type=float, default=4.0)
    p.add_argument("--fault-every-s", type=float, default=45.0)
    p.add_argument("--writer", choices=("child", "thread"), default="child")
    p.add_argument("--realtime-priority", type=int, default=50)
    p.add_argument("--in-process", action="store_true")
    p.add_argument("--json", metavar="FILE")
    args = p.parse_args()
    if not args.in_process and os.environ.get("SLIPD_BENCH_NETNS") != "1":
        from firmware_io.netns import isolated_command, unshare_available

        ok, reason = unshare_available()
        if ok:
            env = dict(os.environ, SLIPD_BENCH_NETNS="1")
            return subprocess.call(isolated_command([sys.executable, *sys.argv]), env=env)
        print(f"bench/soak.py: no private network namespace ({reason}); robot in process",
              file=sys.stderr)
        args.in_process = True
    res = soak(args)
    print(f"soak {res['minutes']:.1f} min, dumps by the {res['writer']} writer, robot in "
          f"{res['robot']}: {res['injected']} IMU faults injected, "
          f"{res['category_1_completed']} category 1 stops completed as category 1; "
          f"OVERRUN_STREAK faults {res['overrun_streak_faults']}, LOOP_STALL "
          f"{res['loop_stall_faults']}; {res['fault_dumps']} dumps; misses "
          f"{res['miss_rate'] * 100:.3f} % ({res['overruns']} of {res['cycles']}), at most "
          f"{res['max_window_overruns']} in the {WINDOW_S:g} s after an injection")
    if res["other_faults"]:
        print("  other faults: " + "; ".join(res["other_faults"]))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    ok = (res["overrun_streak_faults"] == 0 and res["loop_stall_faults"] == 0
          and res["category_1_completed"] == res["injected"])
    return 0 if ok and not math.isnan(res["miss_rate"]) else 1


if __name__ == "__main__":
    sys.exit(main())
