"""`slipctl record FILE --ros2 DIR`: the recording just made, also as a
rosbag2 directory (slipd.ros2.rosbag), named and framed by the daemon's own
configuration ([ros2], [robot]) when this user can read it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_REFUSED = 1


def record_rosbag(args: argparse.Namespace, recording: Path) -> int:
    from slipd import config as config_mod
    from slipd.control.client import ControlClient

    try:
        from slipd.ros2.rosbag import RosbagError, write_rosbag
    except ImportError as exc:
        print(f"slipctl: --ros2 needs {exc.name or exc}: pip install 'slipd[ros2]'",
              file=sys.stderr)
        return EXIT_REFUSED
    with ControlClient(args.socket, timeout_s=args.timeout) as c:
        source = str(c.call("status").get("config") or "")
    try:
        cfg = config_mod.load(source) if source and Path(source).is_file() \
            else config_mod.Config()
    except (config_mod.ConfigError, OSError) as exc:
        print(f"slipctl: note: the daemon's configuration {source} is not readable here "
              f"({exc}); [ros2] and [robot] defaults used", file=sys.stderr)
        cfg = config_mod.Config()
    try:
        counts = write_rosbag(recording, args.ros2, cfg)
    except RosbagError as exc:
        print(f"slipctl: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    shown = ", ".join(f"{t} {k}" for t, k in counts.items())
    print(f"rosbag2 (MCAP, CDR, {cfg.ros2.distro}) in {args.ros2}: {shown}")
    return 0
