"""Does a flood of control-socket requests disturb the control loop?

Runs the daemon (supervisor + control socket) on an in-process virtual robot,
measures the loop's period jitter and deadline misses for --seconds while
idle-armed-free (baseline), then for --seconds while another process floods
the socket with malformed, unknown, oversized and status requests as fast as
it can. Prints both and their ratio; --json FILE writes them.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import socket
import struct
import sys
import tempfile
import time
import uuid
from pathlib import Path

import msgpack


def flood(path: str, seconds: float, counter: mp.Value) -> None:
    bad = [
        b"\xc1\xc1",  # not msgpack
        msgpack.packb({"v": 1, "id": 1, "cmd": "launch"}),
        msgpack.packb({"v": 1, "id": 2, "cmd": "velocity", "args": {"v_mps": "x"}}),
        msgpack.packb({"v": 9, "id": 3, "cmd": "status"}),
        msgpack.packb({"v": 1, "id": 4, "cmd": "status"}),
    ]
    frames = b"".join(struct.pack(">I", len(b)) + b for b in bad)
    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(1.0)
        try:
            s.connect(path)
            for _ in range(20):
                s.sendall(frames)
                got = 0
                while got < len(bad):
                    got += s.recv(65536).count(b"\x84\xa1v")  # one per reply map
                n += len(bad)
            s.sendall(struct.pack(">I", 1 << 30))  # oversized: the server closes
            s.recv(4096)
        except OSError:
            pass
        finally:
            s.close()
    counter.value = n


def window(loop, seconds: float) -> dict[str, float]:
    loop._timer.reset_stats()
    time.sleep(seconds)
    st = loop.timer_stats()
    return {"p50_jitter_us": st.period_jitter_p50_us, "p99_jitter_us": st.period_jitter_p99_us,
            "max_jitter_us": st.period_jitter_max_us,
            "miss_rate": st.overruns / max(1, st.cycles), "cycles": st.cycles}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()

    from hil.robot import VirtualRobot
    from slipd import config
    from slipd.control.handler import CommandHandler
    from slipd.control.server import ControlServer
    from slipd.supervisor import CommandError, Supervisor

    channel = f"flood-{uuid.uuid4().hex[:8]}"
    with tempfile.TemporaryDirectory() as d, \
            VirtualRobot(floor="floor-a", can_interface="virtual", can_channel=channel) as robot:
        cfg = config.from_dict({
            "can": {"interface": "virtual", "channel": channel},
            "imu": {"port": robot.imu_path, "baudrate": 921600},
            "loop": {"realtime_priority": 0, "lock_memory": False},
            "state": {"directory": d}, "socket": {"enabled": False},
        })
        with Supervisor(cfg) as sup:
            path = str(Path(d) / "s.sock")
            sc = cfg.socket
            with ControlServer(path, CommandHandler(sup, (CommandError,)),
                               max_requests_per_s=sc.max_requests_per_s,
                               max_busy_share=sc.max_busy_share) as server:
                time.sleep(1.0)
                base = window(sup.loop, args.seconds)
                count = mp.Value("q", 0)
                proc = mp.get_context("fork").Process(target=flood,
                                                      args=(path, args.seconds + 1.0, count))
                proc.start()
                time.sleep(0.5)
                flooded = window(sup.loop, args.seconds)
                proc.join()
                served = dict(server.counters)
    rate = count.value / (args.seconds + 1.0)
    print(f"loop at {cfg.loop.rate_hz:g} Hz, {args.seconds:g} s per window, pid {os.getpid()}")
    print(f"{'':24}{'baseline':>12}{'under flood':>14}{'ratio':>8}")
    for k in ("p50_jitter_us", "p99_jitter_us", "max_jitter_us", "miss_rate"):
        a, b = base[k], flooded[k]
        ratio = b / a if a else float("inf") if b else 1.0
        print(f"{k:<24}{a:>12.4g}{b:>14.4g}{ratio:>8.2f}")
    print(f"flood: {rate:.0f} requests/s answered; server counters {served}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"baseline": base, "flood": flooded, "flood_requests_per_s": rate,
                       "server": served}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
