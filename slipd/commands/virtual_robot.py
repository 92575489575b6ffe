"""`slipd virtual-robot`: a virtual robot (two ODrives on CAN, WIT IMU on a pty,
position sensor) running the traction plant in real time until SIGINT/SIGTERM.

Start-up prints, one per line::

    imu: /run/user/UID/slipd/imu0        (stable link to the pty, --imu-link; open it with pyserial)
    imu-pty: /dev/pts/N
    can: <interface> <channel> nodes 0,1 gear 20 wheel-radius 0.0625 m
    floor: ice-patch
    position-fix-udp: 127.0.0.1:PORT     (only with --position-fix-udp)
    ready

Fault injection on stdin, one command per line; each gets one line back,
``ok ...`` or ``error: ...``. Started in the background of a terminal
(``&``), the robot leaves the terminal to the shell and reads commands only
once brought to the foreground (``fg``)::

    silence I | unsilence I | drop I FRACTION | delay I SECONDS
    badframe I KIND | error I NAME[|NAME] (CiA 402 drives: an EMCY code, error 0 0x2310)
    | clear I NAME (end a persistent error)
    param I PATH [VALUE] (read or set a drive endpoint, e.g. to misconfigure it
    for `slipd drives`) | save I (save its configuration) | hot I FET_C MOTOR_C
    | vbus I VOLTS
    unplug-imu | replug-imu | garbage N | truth | stats | reset [X Y THETA]
    help | quit

``I`` is 0 (left, node 0) or 1 (right, node 1). ``truth`` and ``stats``
answer ``ok truth {json}`` / ``ok stats {json}``. EOF on stdin is not a stop
request: the robot runs until a signal (or ``quit``).

``--position-fix-udp HOST:PORT`` sends each position fix as one msgpack map
``{"t_monotonic_s", "x_m", "y_m", "seq"}`` per UDP datagram, to a loopback
address only.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import logging
import math
import os
import select
import signal
import socket
import sys
import threading
from collections.abc import Callable
from typing import Any

log = logging.getLogger("slipd.virtual_robot")

# etc/virtual.toml's imu.port: the user's own directory (slipd.config.runtime_dir)
DEFAULT_IMU_LINK = "${SLIPD_RUNTIME_DIR}/imu0"

_HELP = (
    "commands: silence I, unsilence I, drop I FRACTION, delay I SECONDS, badframe I KIND, "
    "error I NAME, transient I NAME, clear I NAME, param I PATH [VALUE], save I, "
    "hot I FET_C MOTOR_C, vbus I VOLTS, unplug-imu, replug-imu, garbage N, truth, stats, "
    "reset [X Y THETA], help, quit"
)


class _FixSender:
    """Sends position fixes as msgpack datagrams to a loopback address."""

    def __init__(self, addr: str, port: int) -> None:
        import msgpack

        self._packb = msgpack.packb
        family = socket.AF_INET6 if ":" in addr else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._dest = (addr, port)
        self.seq = 0
        self.errors = 0

    def __call__(self, t_monotonic_s: float, x_m: float, y_m: float) -> None:
        self.seq += 1
        doc = {"t_monotonic_s": t_monotonic_s, "x_m": x_m, "y_m": y_m, "seq": self.seq}
        try:
            self._sock.sendto(self._packb(doc), self._dest)
        except OSError:
            self.errors += 1  # nobody listening yet (ICMP refused) or buffer full

    def close(self) -> None:
        self._sock.close()


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _index(text: str) -> int:
    if text not in ("0", "1"):
        raise ValueError(f"drive index must be 0 or 1, got {text!r}")
    return int(text)


def _float(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{what} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {text!r}")
    return value


def _endpoint_value(drive: Any, path: str, text: str) -> Any:
    """``text`` as a value of the endpoint's type (true/false for a bool)."""
    from firmware_io.odrive.endpoints import EndpointError

    try:
        etype = drive.endpoints[path].type
    except EndpointError as exc:
        raise ValueError(str(exc)) from None
    if etype == "bool":
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"{path} is a bool: true or false, got {text!r}")
        return text.lower() in ("true", "1")
    if etype == "float":
        return _float(text, path)
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"{path} is a {etype}: an integer, got {text!r}") from None


def _error_name(err: Any) -> str:
    """An ODrive error flag by name, a CiA 402 EMCY code (a plain int) in hex."""
    name = getattr(err, "name", None)
    return name if name else f"0x{int(err):04X}"


def handle_command(robot: Any, line: str, stop: threading.Event | None = None) -> str:
    """Run one stdin command on ``robot``; returns the one-line answer."""
    words = line.split()
    if not words:
        return ""
    cmd, args = words[0].lower(), words[1:]

    def need(n: int, usage: str) -> None:
        if len(args) != n:
            raise ValueError(f"usage: {usage}")

    try:
        if cmd in ("silence", "unsilence"):
            need(1, f"{cmd} I")
            robot.silence_drive(_index(args[0]), cmd == "silence")
        elif cmd == "drop":
            need(2, "drop I FRACTION")
            robot.drop_frames(_index(args[0]), _float(args[1], "fraction"))
        elif cmd == "delay":
            need(2, "delay I SECONDS")
            robot.delay_frames(_index(args[0]), _float(args[1], "delay"))
        elif cmd == "badframe":
            need(2, "badframe I KIND")
            robot.inject_bad_frame(_index(args[0]), args[1])
        elif cmd == "error":
            need(2, "error I NAME")
            err = robot.force_drive_error(_index(args[0]), args[1])
            return f"ok error {args[0]} {_error_name(err)}"
        elif cmd == "transient":
            # disarms; only Get_Error's disarm reason keeps the error
            need(2, "transient I NAME")
            err = robot.transient_drive_error(_index(args[0]), args[1])
            return f"ok transient {args[0]} {_error_name(err)}"
        elif cmd == "clear":
            need(2, "clear I NAME")
            robot.release_drive_error(_index(args[0]), args[1])
        elif cmd == "param":
            if len(args) not in (2, 3):
                raise ValueError("usage: param I PATH [VALUE]")
            drive = robot.drives[_index(args[0])]
            if len(args) == 3:
                drive.set_param(args[1], _endpoint_value(drive, args[1], args[2]))
            return f"ok param {args[0]} {args[1]} {drive.param(args[1])!r}"
        elif cmd == "save":
            need(1, "save I")
            robot.drives[_index(args[0])].save_configuration()
        elif cmd == "hot":
            need(3, "hot I FET_C MOTOR_C")
            robot.drives[_index(args[0])].set_temperatures(_float(args[1], "temperature"),
                                                           _float(args[2], "temperature"))
        elif cmd == "vbus":
            need(2, "vbus I VOLTS")
            robot.drives[_index(args[0])].set_bus_voltage(_float(args[1], "voltage"))
        elif cmd == "unplug-imu":
            need(0, "unplug-imu")
            robot.unplug_imu()
        elif cmd == "replug-imu":
            need(0, "replug-imu")
            return f"ok replug-imu {robot.replug_imu()}"
        elif cmd == "garbage":
            need(1, "garbage N")
            try:
                n = int(args[0])
            except ValueError:
                raise ValueError(f"byte count must be an integer, got {args[0]!r}") from None
            robot.inject_imu_garbage(n)
        elif cmd in ("truth", "stats"):
            need(0, cmd)
            doc = robot.truth() if cmd == "truth" else robot.stats()
            body = json.dumps({k: _jsonable(v) for k, v in doc.items()}, separators=(",", ":"))
            return f"ok {cmd} {body}"
        elif cmd == "reset":
            if len(args) not in (0, 3):
                raise ValueError("usage: reset [X Y THETA]")
            pose = [_float(a, "pose") for a in args] if args else [0.0, 0.0, 0.0]
            robot.reset(*pose)
        elif cmd == "help":
            return f"ok {_HELP}"
        elif cmd in ("quit", "exit"):
            if stop is not None:
                stop.set()
        else:
            raise ValueError(f"unknown command {cmd!r}; {_HELP}")
    except KeyError as exc:  # an endpoint the drive does not serve
        return f"error: {exc.args[0] if exc.args else exc}"
    except (ValueError, IndexError, TypeError, OSError) as exc:
        return f"error: {' '.join(str(exc).split()) or type(exc).__name__}"
    return "ok " + " ".join(words)


def _in_background(fd: int) -> bool:
    """True when ``fd`` is a terminal whose foreground job is not ours (started
    with ``&``): reading it would stop the process (SIGTTIN) and take the
    shell's input. Such a robot reads commands once brought to the
    foreground (``fg``)."""
    try:
        return os.isatty(fd) and os.tcgetpgrp(fd) != os.getpgrp()
    except OSError:
        return False


def _serve_stdin(stop: threading.Event, answer: Callable[[str], None],
                 robot: Any) -> None:
    """Read commands from stdin until ``stop``; EOF ends reading, not the run."""
    try:
        fd = sys.stdin.fileno()
    except (AttributeError, ValueError, OSError):
        fd = -1
    buf = b""
    while not stop.is_set():
        if fd < 0 or _in_background(fd):
            stop.wait(0.2)
            continue
        try:
            ready, _, _ = select.select([fd], [], [], 0.2)
        except (OSError, ValueError):
            fd = -1
            continue
        if not ready or _in_background(fd):  # sent to the background while waiting
            continue
        try:
            chunk = os.read(fd, 4096)
        except OSError as exc:
            if exc.errno == errno.EIO and _in_background(fd):
                continue  # SIGTTIN is ignored (run()): a background read fails instead
            chunk = b""
        if not chunk:
            fd = -1  # EOF: keep running until a signal
            continue
        buf += chunk
        while b"\n" in buf:
            raw, buf = buf.split(b"\n", 1)
            text = raw.decode("utf-8", "replace")
            try:
                reply = handle_command(robot, text, stop)
            except Exception as exc:  # noqa: BLE001 - one bad command must not end the reading
                log.exception("virtual-robot command %r failed", text)
                reply = f"error: {type(exc).__name__}: {' '.join(str(exc).split())}"
            if reply:
                answer(reply)


def run(args: argparse.Namespace) -> int:
    from firmware_io.bus import BusOpenError
    from firmware_io.netns import MulticastIsolationError
    from hil.robot import VirtualRobot

    def say(text: str) -> None:
        print(text, flush=True)

    def fail(text: str, code: int = 2) -> int:
        print(f"slipd virtual-robot: {text}", file=sys.stderr, flush=True)
        return code

    from slipd.config import ConfigError, expand_path

    try:
        imu_link = expand_path("--imu-link", args.imu_link or DEFAULT_IMU_LINK)
    except ConfigError as exc:
        return fail(str(exc))
    sender: _FixSender | None = None
    if args.position_fix_udp:
        from slipd.position_udp import parse_address

        try:
            sender = _FixSender(*parse_address(args.position_fix_udp, any_port=False,
                                               remote_hint="position fixes go to localhost only"))
        except ValueError as exc:
            return fail(f"--position-fix-udp: {exc}")
    from slipd.plant_overrides import parse_plant_overrides

    try:
        plant = parse_plant_overrides(args.plant)
        plant_kwargs = plant.robot_kwargs(args.floor, args.rate_hz)
    except ValueError as exc:
        if sender is not None:
            sender.close()
        return fail(str(exc))
    # A dedicated process: a shorter GIL switch interval keeps the 1 kHz
    # physics thread's wake-up latency low against the CAN receive threads.
    sys.setswitchinterval(0.0005)
    try:
        robot = VirtualRobot(
            floor=args.floor,
            can_interface=args.can_interface,
            can_channel=args.can_channel,
            rate_hz=args.rate_hz,
            imu_rate_hz=args.imu_rate_hz,
            position_rate_hz=args.position_rate_hz,
            position_noise_m=args.position_noise_m,
            on_position_fix=sender,
            seed=args.seed,
            watchdog_timeout_s=args.watchdog_timeout_s,
            heartbeat_period_s=args.heartbeat_period_s,
            encoder_period_s=args.encoder_period_s,
            imu_link_path=imu_link,
            drives=args.drives,
            cia402_nodes=args.cia402_nodes,
            cia402_velocity_unit=args.cia402_velocity_unit,
            **plant_kwargs,
        )
    except (BusOpenError, MulticastIsolationError, ValueError, OSError) as exc:
        if sender is not None:
            sender.close()
        return fail(" ".join(str(exc).split()))

    stop = threading.Event()
    previous: dict[int, Any] = {}

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):  # not the main thread
            previous[sig] = signal.signal(sig, on_signal)
    # Started with `&` on a terminal, a read of stdin racing a move to the
    # background must fail (EIO), not stop the robot ("Stopped (tty input)")
    # and with it the drives the daemon is talking to.
    with contextlib.suppress(ValueError):
        previous[signal.SIGTTIN] = signal.signal(signal.SIGTTIN, signal.SIG_IGN)
    try:
        robot.start()
        say(f"imu: {robot.imu_path}")
        say(f"imu-pty: {robot.imu.path}")
        say(f"can: {args.can_interface} {args.can_channel} nodes "
            f"{','.join(map(str, robot.node_ids))} gear {robot.gear_ratio:g} "
            f"wheel-radius {robot.wheel_radius_m:g} m")
        say(f"drives: {robot.protocol}")
        say(f"floor: {args.floor}")
        if plant:
            say(f"plant: {plant.describe()}")
        if args.position_fix_udp:
            say(f"position-fix-udp: {args.position_fix_udp}")
        say("ready")
        reader = threading.Thread(
            target=_serve_stdin, args=(stop, say, robot), name="virtual-robot-stdin", daemon=True
        )
        reader.start()
        deadline = None if args.duration_s is None else args.duration_s
        waited = 0.0
        while not stop.wait(0.1):
            waited += 0.1
            if deadline is not None and waited >= deadline:
                break
        stop.set()
        reader.join(timeout=1.0)
    finally:
        robot.stop()
        if sender is not None:
            sender.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    st = robot.stats()
    say(f"stopped steps {st['steps']} overruns {st['overruns']} "
        f"lost_steps {st['lost_steps']} frames_sent {st['frames_sent']}")
    if st["error"]:
        return fail(f"physics failed: {st['error']}", 1)
    return 0


def _cia402_nodes(text: str) -> tuple[tuple[int, int], tuple[int, int]]:
    try:
        pairs = [tuple(int(v) for v in part.split(":")) for part in text.split(",")]
        (ln, la), (rn, ra) = pairs  # type: ignore[misc]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: want left_node:axis,right_node:axis, "
                                         "e.g. 1:0,2:0") from None
    if not (1 <= ln <= 127 and 1 <= rn <= 127 and la in (0, 1) and ra in (0, 1)) or \
            (ln, la) == (rn, ra):
        raise argparse.ArgumentTypeError(f"{text!r}: nodes 1-127, axes 0 or 1, two wheels")
    return (ln, la), (rn, ra)


def register(sub: argparse._SubParsersAction) -> None:
    from slipd.scenarios import FLOORS

    p = sub.add_parser(
        "virtual-robot",
        help="virtual robot: two ODrives on CAN, WIT IMU on a pty, traction plant",
        description="Run a virtual robot until SIGINT/SIGTERM; fault injection on stdin "
        "(type 'help').",
    )
    p.add_argument("--floor", default="ice-patch", choices=list(FLOORS))
    p.add_argument("--drives", default="odrive", choices=("odrive", "cia402"),
                   help="virtual ODrives (nodes 0, 1) or virtual CiA 402 nodes")
    p.add_argument("--cia402-nodes", type=_cia402_nodes, default=None, metavar="N:A,N:A",
                   help="CiA 402: (node:axis) of the left and right wheel (default 1:0,2:0; "
                        "1:0,1:1 is one dual-channel node)")
    p.add_argument("--cia402-velocity-unit", default="increments_per_s",
                   choices=("increments_per_s", "rpm", "0.1rpm", "0.01rpm", "0.001rpm"),
                   help="CiA 402: the unit the nodes report velocity 0x606C in (their SI unit "
                        "velocity 0x60A9; match it with [drives] velocity_unit, or from_drive)")
    p.add_argument("--plant", action="append", default=[], metavar="NAME=VALUE",
                   help="plant parameter unlike the daemon's configuration, e.g. "
                        "wheel_inertia=0.02, mass=x1.3 (x: times the default); repeatable "
                        "(names: slipd.plant_overrides)")
    p.add_argument("--can-interface", required=True,
                   help="python-can interface (virtual, socketcan, udp_multicast in a netns)")
    p.add_argument("--can-channel", required=True, help="python-can channel (vcan0, 239.x.y.z)")
    p.add_argument("--rate-hz", type=float, default=1000.0, help="physics step rate [Hz]")
    p.add_argument("--imu-rate-hz", type=float, default=200.0, help="IMU packet rate [Hz]")
    p.add_argument("--position-rate-hz", type=float, default=20.0,
                   help="absolute position fix rate [Hz]")
    p.add_argument("--position-noise-m", type=float, default=0.005,
                   help="position fix noise, standard deviation per axis [m]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--watchdog-timeout-s", type=float, default=0.1,
                   help="drive watchdog timeout [s]; 0 disables")
    p.add_argument("--heartbeat-period-s", type=float, default=0.1)
    p.add_argument("--encoder-period-s", type=float, default=0.001)
    p.add_argument("--imu-link", metavar="PATH",
                   help=f"where to publish the IMU pty link (default {DEFAULT_IMU_LINK}, "
                   "etc/virtual.toml's imu.port: $SLIPD_RUNTIME_DIR, else "
                   "$XDG_RUNTIME_DIR/slipd, else /tmp/slipd-<uid>)")
    p.add_argument("--position-fix-udp", metavar="127.0.0.1:PORT",
                   help="send position fixes as msgpack datagrams (loopback only)")
    p.add_argument("--duration-s", type=float, help="stop after this long [s]")
    p.set_defaults(func=run)
