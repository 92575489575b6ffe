"""`slipd check-config [PATH]`: validate a configuration without touching
hardware. Prints ``ok: PATH`` and a summary (exit 0), or the first error
naming the key, the value and what is allowed (exit 2)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def run(args: argparse.Namespace) -> int:
    from slipd import config as config_mod

    try:
        cfg = config_mod.load(args.path)
        can = cfg.can_bus_config()
        _check_host(cfg)
    except config_mod.ConfigError as exc:
        print(f"slipd check-config: {exc}", file=sys.stderr)
        return 2
    if args.dump:
        print(json.dumps(cfg.as_dict(), indent=2))
        return 0
    layout = cfg.rbf_layout()
    print(f"ok: {args.path}")
    print(f"  can: {can['interface']} {can['channel']}"
          + (f" at {can['bitrate']} bit/s" if can["bitrate"] else ""))
    print(f"  drives: {cfg.drives.protocol}, nodes {cfg.drives.left_node_id} (left) and "
          f"{cfg.drives.right_node_id} (right), gear {cfg.robot.gear_ratio:g}:1")
    print(f"  imu: {cfg.imu.protocol} on {cfg.imu.port} at {cfg.imu.baudrate} baud, "
          f"stale after {cfg.imu.stale_timeout_s:g} s -> {cfg.imu.on_stale}")
    print(f"  loop: {cfg.loop.rate_hz:g} Hz, SCHED_FIFO {cfg.loop.realtime_priority or 'off'}, "
          f"CPUs {cfg.loop.cpu_affinity or 'any'}")
    print(f"  controller: {cfg.controller.kind}, {layout.n_nodes} RBF nodes")
    comp = cfg.compensation
    if comp.enabled:
        vlim = (f"|v_c| <= {cfg.limits.v_max_mps * (1 + comp.v_margin):g} m/s"
                if comp.velocity_limit else "no velocity limit")
        print(f"  compensation: on (integral gains {comp.ki_along_1ps2:g} along, "
              f"{comp.ki_cross_1pm2s:g} cross; {vlim}; slip {'on' if comp.slip else 'off'})")
    else:
        print("  compensation: off")
    print(f"  state: {cfg.state.directory}")
    print(f"  flight recorder: {cfg.telemetry.recorder_s:g} s, "
          f"{recorder_bytes(cfg) / 2**20:.1f} MiB, {_memlock_note(cfg)}")
    return 0


# The unit's MemoryMax= is 768M; the locked flight recorder may take a third.
MAX_RECORDER_BYTES = 256 << 20


def _check_host(cfg: Any) -> None:
    """What depends on this machine, not on the file alone: the socket's
    groups exist, and the flight recorder's ring fits in locked memory."""
    import grp

    from slipd.config import ConfigError

    hint = ("; systemd/slipd.sysusers.conf creates slipd-operators (README, \"Running on a "
            "real robot\", step 4)")
    named = [("socket.group", cfg.socket.group), ("socket.control_group", cfg.socket.control_group)]
    named += [("socket.control_gids", g) for g in cfg.socket.control_gids if isinstance(g, str)]
    for key, group in named:
        if group is not None:
            try:
                grp.getgrnam(group) if isinstance(group, str) else grp.getgrgid(group)
            except KeyError:
                raise ConfigError(key, f"group {group!r} does not exist on this machine"
                                  + (hint if group == "slipd-operators" else "")) from None
    import pwd

    for user in cfg.socket.control_uids:
        if isinstance(user, str):
            try:
                pwd.getpwnam(user)
            except KeyError:
                raise ConfigError("socket.control_uids",
                                  f"user {user!r} does not exist on this machine") from None
    ring = recorder_bytes(cfg)
    if ring > MAX_RECORDER_BYTES:
        raise ConfigError("telemetry.recorder_s",
                          f"{cfg.telemetry.recorder_s:g} s at {cfg.loop.rate_hz:g} Hz is a "
                          f"{ring / 2**20:.0f} MiB flight recorder; at most "
                          f"{MAX_RECORDER_BYTES / 2**20:.0f} MiB are locked in memory (a third "
                          "of the unit's MemoryMax=768M)")


def recorder_bytes(cfg: Any) -> int:
    from slipd.supervisor import RECORDED_FIELDS

    return int(cfg.telemetry.recorder_s * cfg.loop.rate_hz) * len(RECORDED_FIELDS) * 8


def _memlock_note(cfg: Any) -> str:
    import resource

    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if not cfg.loop.lock_memory:
        return "not locked (loop.lock_memory = false)"
    if soft == resource.RLIM_INFINITY:
        return "locked (RLIMIT_MEMLOCK unlimited)"
    return (f"locked if RLIMIT_MEMLOCK allows: {soft / 2**20:.0f} MiB for this shell; the "
            "unit sets LimitMEMLOCK=infinity")


def register(sub: argparse._SubParsersAction) -> None:
    from slipd.config import DEFAULT_CONFIG_PATH

    p = sub.add_parser("check-config", help="validate a configuration file (no hardware)")
    p.add_argument("path", nargs="?", default=DEFAULT_CONFIG_PATH, metavar="PATH",
                   help="the configuration file (TOML; default %(default)s)")
    p.add_argument("--dump", action="store_true", help="print the full configuration as JSON")
    p.set_defaults(func=run)
