"""`slipd run`: the control daemon.

Loads the configuration (``--config PATH``, default /etc/slipd/slipd.toml),
opens the drives and the IMU, runs the control loop until SIGTERM / SIGINT.
On a signal it stops any motion (decelerating along the path), waits for the
drives to be idle, checkpoints the learned weights and exits 0.

Motion is commanded through the control socket (``slipctl``; ``--socket
PATH`` overrides ``socket.path``) or from the command line: ``--start
'{"type": "line", "length_m": 2}'`` (a trajectory spec, see slipd.supervisor)
or ``--velocity V,W``; with ``--exit-when-idle`` the daemon exits when that
motion has ended (0 if it ended in IDLE, 3 in FAULT).
``--status-json FILE`` rewrites the status (atomically) every
``--status-period`` seconds and at exit. ``--position-fix-udp HOST:PORT``
is ``[position] udp``: absolute position fixes as msgpack datagrams (the
format and its time bases: slipd.position_udp, README "Position fixes").
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import threading
import time
from typing import Any

EXIT_CONFIG = 2
EXIT_FAULT = 3
_READY_TIMEOUT_S = 10.0


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def write_status(path: str, status: dict[str, Any]) -> None:
    from slipd.docfile import atomic_write

    atomic_write(path, json.dumps(_jsonable(status), indent=1).encode())


def _start_socket(cfg: Any, sup: Any, args: argparse.Namespace) -> Any:
    """The control socket (slipctl), unless disabled; None when off."""
    from slipd.control.handler import CommandHandler
    from slipd.control.server import ControlServer, policy_from
    from slipd.supervisor import CommandError

    sc = cfg.socket
    if args.no_socket or not (sc.enabled or args.socket):
        return None
    from slipd.control.client import control_socket_path

    path = args.socket or sc.path
    server = ControlServer(path, CommandHandler(sup, (CommandError,)), mode=sc.mode,
                           group=sc.group, policy=policy_from(sc.control_uids, sc.control_gids),
                           max_requests_per_s=sc.max_requests_per_s,
                           max_busy_share=sc.max_busy_share, limits=sc.server_limits(),
                           control_path=control_socket_path(path) if sc.control_socket
                           else None,
                           control_mode=0o660 if sc.control_group else 0o600,
                           control_group=sc.control_group,
                           realtime_priority=sc.realtime_priority(cfg.loop.realtime_priority))
    server.start()
    logging.getLogger("slipd.run").info("control socket on %s", path)
    return server


class _Health:
    """systemd notifications: READY once both drives answer, WATCHDOG only
    while the control loop is alive and cycling, STATUS on every change."""

    def __init__(self, sup: Any) -> None:
        from slipd.sdnotify import Notifier

        self.sup = sup
        self.notifier = Notifier()
        self.ready = False
        self._last_cycles = -1
        self._next_ping = 0.0
        self._status = ""

    def _drives_answer(self) -> bool:
        loop = self.sup.loop
        timeout = self.sup.cfg.drives.heartbeat_timeout_s
        return loop is not None and all(r.hb_age_s <= timeout for r in (loop.left, loop.right))

    def tick(self, now: float) -> None:
        loop = self.sup.loop
        if loop is None:
            return
        if not self.ready and self._drives_answer():
            self.ready = True
            self.notifier.ready("drives answered; idle")
        period = self.notifier.watchdog_period_s
        if period > 0 and now >= self._next_ping:
            self._next_ping = now + period / 3.0
            cycles = loop.telemetry.cycles
            if loop.alive and cycles != self._last_cycles:
                self.notifier.watchdog()
            self._last_cycles = cycles
        fault = loop.fault
        status = loop.state.value.upper() + (f" fault {int(fault.code)}: {fault.reason}"
                                             if fault is not None else "")
        if status != self._status:
            self._status = status
            self.notifier.status(status)


def run(args: argparse.Namespace) -> int:
    from slipd import config as config_mod
    from slipd.safety import DRIVING, State
    from slipd.supervisor import CommandError, Supervisor

    try:
        cfg = config_mod.load(args.config)
        if args.position_fix_udp:
            cfg = config_mod.replace(cfg, position={"udp": args.position_fix_udp})
    except config_mod.ConfigError as exc:
        print(f"slipd run: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    logging.basicConfig(
        level=(args.log_level or cfg.log.level).upper(),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    log = logging.getLogger("slipd.run")
    motion: tuple[str, Any] | None = None
    try:
        if args.start:
            motion = ("start", json.loads(args.start))
        elif args.velocity:
            v, w = (float(p) for p in args.velocity.split(","))
            motion = ("velocity", (v, w))
    except ValueError as exc:
        print(f"slipd run: bad --start/--velocity: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    stop_evt = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop_evt.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        sup = Supervisor(cfg).open()
    except Exception as exc:  # noqa: BLE001 - device open errors are one-line messages
        print(f"slipd run: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    server = None
    code = 0
    try:
        server = _start_socket(cfg, sup, args)
    except (OSError, ValueError) as exc:
        print(f"slipd run: control socket: {' '.join(str(exc).split())}", file=sys.stderr)
        sup.close()
        return 1
    health = _Health(sup)
    try:
        if motion is not None:
            deadline = time.monotonic() + _READY_TIMEOUT_S
            while True:
                try:
                    if motion[0] == "start":
                        log.info("start: %s", sup.start(motion[1]))
                    else:
                        log.info("velocity: %s", sup.set_velocity(*motion[1]))
                    break
                except CommandError as exc:
                    if time.monotonic() > deadline or stop_evt.is_set():
                        print(f"slipd run: {exc}", file=sys.stderr)
                        code = 1
                        stop_evt.set()
                        break
                    time.sleep(0.1)
        next_status = 0.0
        while not stop_evt.wait(0.05):
            now = time.monotonic()
            health.tick(now)
            if args.status_json and now >= next_status:
                next_status = now + args.status_period
                write_status(args.status_json, sup.status())
            if args.exit_when_idle and motion is not None and \
                    sup.state in (State.IDLE, State.FAULT, State.ESTOP):
                code = 0 if sup.state is State.IDLE else EXIT_FAULT
                break
        if sup.state in DRIVING:
            log.info("stopping motion before exit")
            sup.stop()
            # a controlled stop idles within stop.max_duration_s, at rest or not
            sup.wait_for_state({State.IDLE, State.FAULT, State.ESTOP},
                               cfg.stop.max_duration_s + 1.0)
    finally:
        health.notifier.stopping()
        if server is not None:
            server.stop()
        final = sup.status()
        sup.close()
        if args.status_json:
            write_status(args.status_json, final)
    return code


def register(sub: argparse._SubParsersAction) -> None:
    from slipd.config import DEFAULT_CONFIG_PATH

    p = sub.add_parser("run", help="run the control daemon")
    p.add_argument("--config", default=DEFAULT_CONFIG_PATH, metavar="PATH",
                   help="the configuration file (TOML; default %(default)s; "
                        "etc/virtual.toml runs against the virtual robot)")
    p.add_argument("--start", metavar="JSON", help="drive this trajectory spec at start-up")
    p.add_argument("--velocity", metavar="V,W", help="velocity command at start-up [m/s, rad/s]")
    p.add_argument("--exit-when-idle", action="store_true",
                   help="exit once the start-up motion has ended")
    p.add_argument("--status-json", metavar="FILE", help="keep the status in this JSON file")
    p.add_argument("--status-period", type=float, default=0.5, metavar="S")
    p.add_argument("--position-fix-udp", metavar="HOST:PORT",
                   help="take position fixes (msgpack datagrams) on this address: "
                        "[position] udp (README, \"Position fixes\")")
    p.add_argument("--socket", metavar="PATH",
                   help="control socket path (overrides socket.path; enables it)")
    p.add_argument("--no-socket", action="store_true", help="do not serve the control socket")
    p.add_argument("--log-level", choices=["debug", "info", "warning", "error"])
    p.set_defaults(func=run)
