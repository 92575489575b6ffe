"""`slipd ros2-bridge --config F`: the daemon as a ROS 2 base controller over
DDS (slipd.ros2.bridge), a process of its own beside `slipd run`. Runs until
SIGTERM / SIGINT; needs pip install 'slipd[ros2]'."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from typing import Any


def run(args: argparse.Namespace) -> int:
    from slipd import config as config_mod
    from slipd.sdnotify import Notifier

    try:
        cfg = config_mod.load(args.config)
    except config_mod.ConfigError as exc:
        print(f"slipd ros2-bridge: {exc}", file=sys.stderr)
        return 2
    try:
        from slipd.ros2.bridge import Bridge
    except ImportError as exc:
        print(f"slipd ros2-bridge: {exc.name or exc} is missing: pip install 'slipd[ros2]'",
              file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="slipd ros2-bridge: %(message)s")
    try:
        bridge = Bridge(cfg, socket_path=args.socket)
    except Exception as exc:  # noqa: BLE001 - DDS set-up errors reach the user as one line
        print(f"slipd ros2-bridge: cannot open DDS: {' '.join(str(exc).split())}",
              file=sys.stderr)
        return 1
    done = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        done.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    bridge.start()
    r = cfg.ros2
    print(f"ros2-bridge: {bridge.names['cmd_vel']} ({bridge.cmd_type}) in, "
          f"{bridge.names['odom']} at {r.publish_rate_hz:g} Hz out, DDS domain {r.domain_id} "
          f"on {r.interface}, daemon at {bridge.socket_path}", flush=True)
    print("ready", flush=True)
    # Type=notify (systemd/slipd-ros2-bridge.service); a no-op outside systemd
    Notifier().ready(f"DDS domain {r.domain_id} on {r.interface}")
    while not done.wait(0.5):
        pass
    bridge.close()
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from slipd.config import DEFAULT_CONFIG_PATH

    p = sub.add_parser("ros2-bridge", help="ROS 2 base controller over DDS (cmd_vel in; "
                       "odom, tf, joint_states, diagnostics out)")
    p.add_argument("--config", default=DEFAULT_CONFIG_PATH, metavar="PATH",
                   help="the daemon's configuration ([ros2], [socket], [limits], [robot])")
    p.add_argument("--socket", default=None, metavar="PATH",
                   help="the daemon's socket (default: [socket] path)")
    p.set_defaults(func=run)
