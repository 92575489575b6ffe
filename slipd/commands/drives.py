"""`slipd drives [--apply]`: find the ODrives on the CAN bus, read the
configuration slipd depends on over SDO (watchdog, control and input mode,
torque constant, velocity and current limits, encoder and heartbeat rates,
CAN bitrate), print what is wrong and why, and with ``--apply`` write the
fixes and save them on the drives.

``--apply`` is refused while a daemon answers on its control socket: the
drives are then the daemon's. Exit status: 0 every drive is as slipd needs
it, 1 something is wrong (or could not be read), 2 bad usage or no bus.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any


def _daemon_socket(paths: list[str]) -> str | None:
    """The first socket a daemon answers ``ping`` on, or None."""
    from slipd.control.client import ControlClient, ControlError, DaemonUnreachable

    for path in paths:
        try:
            with ControlClient(path, timeout_s=1.0) as c:
                c.call("ping")
        except DaemonUnreachable:
            continue
        except ControlError:
            return path  # it answered, if only to refuse
        return path
    return None


def run(args: argparse.Namespace) -> int:
    import can

    from firmware_io.odrive.client import DriveSendError
    from firmware_io.odrive.endpoints import EndpointError, load_table
    from slipd import config as config_mod
    from slipd.control.client import default_socket_path
    from slipd.drives import render, survey

    try:
        cfg = config_mod.load(args.config)
        can_cfg = cfg.can_bus_config()
    except config_mod.ConfigError as exc:
        print(f"slipd drives: {exc}", file=sys.stderr)
        return 2
    if cfg.drives.protocol == "cia402":
        return _run_cia402(args, cfg, can_cfg)
    try:
        table = load_table(args.endpoints or cfg.drives.endpoints_file)
    except EndpointError as exc:
        print(f"slipd drives: {exc}", file=sys.stderr)
        return 2
    if args.apply:
        sockets = [args.socket] if args.socket else list(dict.fromkeys(
            [cfg.socket.path, default_socket_path()]))
        busy = _daemon_socket(sockets)
        if busy is not None:
            print(f"slipd drives: a daemon answers on {busy}: stop it first; --apply never "
                  "writes to drives the daemon controls (nothing was written)", file=sys.stderr)
            return 2
    bus = _open_bus(can_cfg)
    if bus is None:
        return 2
    try:
        nodes = args.node if args.node else [cfg.drives.left_node_id, cfg.drives.right_node_id]
        reports = survey(bus, cfg, table, clock=time.monotonic,
                         world_step=lambda: time.sleep(0.0005), nodes=nodes,
                         listen_s=args.listen_s, timeout_s=args.timeout_s, apply=args.apply)
    except (can.CanError, DriveSendError, OSError) as exc:  # a frame refused (bus off, down)
        print(f"slipd drives: CAN: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    finally:
        bus.shutdown()
    print(render(reports, table))
    return 0 if reports and all(r.ok for r in reports) else 1


def _open_bus(can_cfg: dict) -> Any:
    """The configured bus, or None after one line on stderr."""
    from firmware_io.bus import BusOpenError, open_bus

    try:
        return open_bus(can_cfg["interface"], can_cfg["channel"], can_cfg["bitrate"],
                        **can_cfg["options"])
    except BusOpenError as exc:
        print(f"slipd drives: {exc}", file=sys.stderr)
        return None


def _run_cia402(args: argparse.Namespace, cfg: object, can_cfg: dict) -> int:
    """CiA 402 nodes: read and check only (slipd configures them at start-up)."""
    import can

    from slipd.cia402_survey import render_cia402, survey_cia402

    if args.apply:
        print("slipd drives: --apply is for ODrives; slipd configures CiA 402 nodes itself "
              "at start-up (nothing was written)", file=sys.stderr)
        return 2
    bus = _open_bus(can_cfg)
    if bus is None:
        return 2
    notifiers: list[can.Notifier] = []
    try:
        reports = survey_cia402(
            bus, cfg, clock=time.monotonic,  # type: ignore[arg-type]
            listener_sink=lambda lst: notifiers.append(can.Notifier(bus, [lst], 0.1)))
    except (can.CanError, OSError) as exc:
        print(f"slipd drives: CAN: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    finally:
        for n in notifiers:
            n.stop(1.0)
        bus.shutdown()
    print(render_cia402(reports))
    return 0 if reports and all(r.ok for r in reports) else 1


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not 0.0 < value <= 60.0:
        raise argparse.ArgumentTypeError(f"{text} s must be in (0, 60]")
    return value


def _node(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a node id") from None
    if not 0 <= value <= 62:
        raise argparse.ArgumentTypeError(f"node id {value} must be in 0..62")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    from slipd.config import DEFAULT_CONFIG_PATH

    p = sub.add_parser("drives", help="find the drives on the bus, check (and --apply fix) "
                       "their configuration")
    p.add_argument("--config", default=DEFAULT_CONFIG_PATH, metavar="PATH")
    p.add_argument("--apply", action="store_true",
                   help="write the fixes and save_configuration (refused while the daemon "
                        "runs)")
    p.add_argument("--endpoints", metavar="FILE",
                   help="ODrive's flat_endpoints.json for the drives' firmware (default: "
                        "drives.endpoints_file, else the table slipd ships for 0.6.10)")
    p.add_argument("--node", type=_node, action="append", metavar="N",
                   help="a node to check even if it is not heard (repeatable; default: the "
                        "configured left and right nodes)")
    p.add_argument("--listen-s", type=_seconds, default=0.3, metavar="S",
                   help="how long to listen for heartbeats (default 0.3)")
    p.add_argument("--timeout-s", type=_seconds, default=0.1, metavar="S",
                   help="per SDO answer (default 0.1; two attempts)")
    p.add_argument("--socket", metavar="PATH",
                   help="the daemon's control socket (default: socket.path of the config)")
    p.set_defaults(func=run)
