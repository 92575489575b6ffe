"""slipctl: start and stop motion, set gains and watch a running slipd.

Exit codes, for scripts:
  0  done
  1  the daemon refused the command (wrong state, invalid gain, bad arguments)
  2  usage error (bad command line)
  3  no daemon answers on the socket
  4  not allowed (this user may only read status)
  5  internal error in the daemon (it logged the details)
The socket is --socket PATH, else $SLIPD_SOCKET, else slipd.sock in your
runtime directory if it exists (${SLIPD_RUNTIME_DIR} of etc/virtual.toml:
$SLIPD_RUNTIME_DIR, $XDG_RUNTIME_DIR/slipd or /tmp/slipd-<uid>), else
/run/slipd/slipd.sock.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from slipd.control import protocol as P
from slipd.control.client import ControlClient, ControlError, DaemonUnreachable, default_socket_path

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_UNREACHABLE, EXIT_FORBIDDEN, EXIT_INTERNAL = range(6)


def _fmt(v: Any, unit: str = "", prec: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{prec}f}{(' ' + unit) if unit else ''}"
    if isinstance(v, list):
        return " / ".join(_fmt(x, "", prec) for x in v) + (f" {unit}" if unit else "")
    return f"{v}{(' ' + unit) if unit else ''}"


def _age_text(age_s: float) -> str:
    """An age as a person reads it: 4.2 s, 12 min, 3.1 h."""
    if age_s < 60:
        return f"{max(age_s, 0.0):.1f} s"
    if age_s < 3600:
        return f"{age_s / 60:.0f} min"
    return f"{age_s / 3600:.1f} h"


def status_lines(s: dict[str, Any]) -> list[str]:
    """A readable table of a status reply (used by `status` and `watch`)."""
    pose, vel, wheels = s.get("pose", {}), s.get("velocity", {}), s.get("wheels", {})
    ref, trk, tq = s.get("reference"), s.get("tracking", {}), s.get("torque", {})
    net, loop, imu = s.get("network", {}), s.get("loop", {}), s.get("imu", {})
    fault = s.get("fault")
    rows = [
        ("state", f"{s.get('state', '?').upper()}  mode {s.get('mode', '-')}"),
        ("fault", "-" if not fault else f"{fault.get('code')} {fault.get('name', '')}: "
                                        f"{fault.get('reason', '')}"),
        ("pose", f"x {_fmt(pose.get('x_m'))} m  y {_fmt(pose.get('y_m'))} m  "
                 f"theta {_fmt(pose.get('theta_rad'))} rad"),
        ("reference", "none (not driving)" if not ref else
                      f"x {_fmt(ref.get('x_m'))} m  y {_fmt(ref.get('y_m'))} m  "
                      f"v {_fmt(ref.get('v_mps'))} m/s  w {_fmt(ref.get('w_radps'))} rad/s"),
        ("speed", f"v {_fmt(vel.get('v_mps'))} m/s  w {_fmt(vel.get('w_radps'))} rad/s  "
                  f"wheels {_fmt(wheels.get('nu_mps'), 'm/s')}"),
        ("slip (l / r)", _fmt(wheels.get("slip"))),
        ("tracking error", f"x_e {_fmt(trk.get('x_e_m'))} m  y_e {_fmt(trk.get('y_e_m'))} m  "
                           f"th_e {_fmt(trk.get('th_e_rad'))} rad"),
        ("torque (l / r)", f"{_fmt(tq.get('tau_nm'), 'N m')}"
                           f"{'  SATURATED' if tq.get('saturated') else ''}"),
        ("network", f"{net.get('kind', '-')}  ||W|| {_fmt(net.get('weight_norm'))}  "
                    f"g_hat {_fmt(net.get('g_hat_nm'), 'N m')}"),
        ("loop", f"{_fmt(loop.get('rate_hz'), 'Hz', 0)}  jitter p50/p99/max "
                 f"{_fmt(loop.get('period_jitter_p50_us'), '', 0)}/"
                 f"{_fmt(loop.get('period_jitter_p99_us'), '', 0)}/"
                 f"{_fmt(loop.get('period_jitter_max_us'), 'us', 0)}  overruns "
                 f"{loop.get('overruns', '-')}"),
    ]
    stop = s.get("stop")
    if stop:
        cat = stop.get("category")
        coast = cat == 0  # the drives idle: the robot rolls until it stands
        outcome = stop.get("outcome") or ("rolling" if coast else "braking")
        how = "" if coast and stop.get("outcome") else \
            "  coasting (drives idle)" if coast else \
            f"  at {_fmt(stop.get('decel_mps2'), 'm/s^2', 2)}"
        rows.append(("last stop", f"{stop.get('kind', '?')}"
                                  + ("" if cat is None else f" category {cat}")
                                  + f"  {outcome}{how}  "
                                  f"{_fmt(stop.get('distance_m'), 'm', 2)} in "
                                  f"{_fmt(stop.get('duration_s'), 's', 2)}"))
    for d in s.get("drives", []):
        if d.get("silent"):
            since = d.get("silent_for_s")
            rows.append((f"drive {d.get('name', '?')}",
                         "SILENT " + ("(never heard from)" if since is None else
                                      f"for {_fmt(since, 's', 1)} (no heartbeat since)")))
            continue
        rows.append((f"drive {d.get('name', '?')}",
                     f"{d.get('status', '?')}  axis "
                     f"{d.get('axis_state_name') or d.get('axis_state', '?')}  errors "
                     f"{','.join(d.get('error_names') or []) or 'none'}  heartbeat age "
                     f"{_fmt(d.get('heartbeat_age_s'), 's')}"))
    if s.get("arm_check_pending"):
        rows.append(("arm check", f"waiting: {s['arm_check_pending']}"))
    health = s.get("health", {})
    for d in health.get("drives", []) if health.get("enabled") else ():
        rows.append((f"health {d.get('name', '?')}",
                     f"bus {_fmt(d.get('bus_voltage_v'), 'V')} "
                     f"{_fmt(d.get('bus_current_a'), 'A')}  FET "
                     f"{_fmt(d.get('fet_temperature_c'), 'C', 1)}  motor "
                     f"{_fmt(d.get('motor_temperature_c'), 'C', 1)}  Iq "
                     f"{_fmt(d.get('iq_measured_a'), 'A')}"
                     + (f"  ({d['source']})" if d.get("source") else "")))
    if health.get("enabled") and health.get("undervoltage_source"):
        uv = health.get("undervoltage_v")
        rows.append(("undervoltage", f"{_fmt(uv, 'V') if uv else 'not yet'}  "
                                     f"({health['undervoltage_source']})"))
    if health.get("enabled") and health.get("torque_derate", 1.0) < 1.0:
        rows.append(("torque derate", f"{_fmt(health.get('torque_derate'))} (hot drive)"))
    if imu.get("present"):
        rows.append(("imu", f"{'connected' if imu.get('connected') else 'DISCONNECTED'}  "
                            f"age {_fmt(imu.get('age_s'), 's')}  bad checksums "
                            f"{imu.get('bad_checksums', 0)}  dropped bytes "
                            f"{imu.get('dropped_bytes', 0)}  disconnects "
                            f"{imu.get('disconnects', 0)}"))
    can_rx = s.get("can", {})
    if can_rx.get("receive") == "loop":
        rows.append(("can", f"polled by the loop  frames {can_rx.get('frames', 0)}  receive "
                            f"errors {can_rx.get('errors', 0)}  backlogged polls "
                            f"{can_rx.get('backlog_polls', 0)}  failed sends "
                            f"{can_rx.get('send_errors', 0)}"
                            + ("  (batch I/O)" if can_rx.get("batch_io") else "")))
        bus = can_rx.get("bus")
        if bus:
            rows.append(("can bus", f"{bus.get('state')}  error frames {bus.get('error_frames', 0)}"
                                    f"  bus-off {bus.get('bus_off_count', 0)}  restarts "
                                    f"{bus.get('restarts', 0)}"
                                    + (f"  last: {bus['last_error']}" if bus.get("last_error")
                                       else "")))
    pu = s.get("position_udp")
    if pu:
        rows.append(("position udp", f"{pu.get('address')}  used {pu.get('used', 0)} of "
                                     f"{pu.get('received', 0)}  stale {pu.get('stale', 0)}  "
                                     f"future {pu.get('future', 0)}  malformed "
                                     f"{pu.get('malformed', 0)}  refused {pu.get('refused', 0)}"
                                     + (f"  last: {pu['last_refusal']}"
                                        if pu.get("last_refusal") else "")))
    rec = s.get("recording") or {}
    if rec.get("directory"):
        kf, kb = rec.get("keep_files", 0), rec.get("keep_bytes", 0)
        rows.append(("recordings", f"{rec.get('directory_files', 0)} files "
                                   f"{rec.get('directory_bytes', 0) / 1e6:.1f} MB in "
                                   f"{rec['directory']} (keeps {kf or 'any number of'} files, "
                                   f"{f'{kb / 1e6:g} MB' if kb else 'any size'})  removed "
                                   f"{rec.get('removed', 0)}"))
    tele = s.get("telemetry") or {}
    if tele.get("live") or tele.get("metrics"):
        rows.append(("telemetry", "  ".join(
            f"{name} {url}" for name, url in (("live view", tele.get("live")),
                                              ("metrics", tele.get("metrics"))) if url)))
    denied = loop.get("realtime_denied") or []
    if denied:
        rows.append(("real time denied", "; ".join(str(d) for d in denied)))
    est = s.get("estimation", {})
    steady = est.get("steady_slip")
    if steady:
        rows.append(("steady slip", f"{_fmt(steady.get('mean'), '', 4)} +- "
                                    f"{_fmt(steady.get('sigma'), '', 4)}  wheels "
                                    f"{_fmt(steady.get('wheels'), '', 4)}"
                                    + (f"  ({steady['note']})" if steady.get("note") else "")))
    if est.get("fixes_gated"):
        rows.append(("position fixes", f"used {est.get('fixes_used', 0)}  dropped "
                                       f"{est.get('fixes_dropped', 0)}  gated "
                                       f"{est.get('fixes_gated', 0)}"))
    loc = est.get("localisation") or {}
    if loc and loc.get("state") != "consistent":
        rows.append(("localisation", f"{loc.get('message', loc.get('state'))}  re-localised "
                                     f"{loc.get('relocalisations', 0)} times"))
    faults = s.get("faults_recent") or []
    if faults:
        rows.append(("recent faults", f"{len(faults)} (slipctl faults); last: "
                                      f"{faults[-1].get('code')} {faults[-1].get('name', '')}"))
    warnings = s.get("warnings") or []
    dropped = s.get("warnings_dropped") or 0
    for i, wr in enumerate(warnings[-3:]):
        label = "warnings" if i == 0 else ""
        age = wr.get("age_s")
        ago = f"{_age_text(age)} ago: " if isinstance(age, (int, float)) else ""
        rows.append((label, ago + str(wr.get("message", ""))[:160]))
    more = max(0, len(warnings) - 3) + dropped
    if more:
        rows.append(("", f"... {more} more (status --json)"))
    tr = s.get("traction")
    if tr:
        gov = tr.get("governor", {})
        line = f"mu_hat {_fmt(tr.get('mu_hat'))}  confidence {_fmt(tr.get('confidence'))}"
        if gov.get("active"):
            line += (f"  bound {_fmt(gov.get('mu_lcb'))}  probes {gov.get('probes', 0)}"
                     f"{'  PROBING' if gov.get('probing') else ''}")
        rows.append(("grip", line))
        tm = tr.get("traction_map")
        if tm:
            rows.append(("traction map", f"{tm.get('trusted_cells', 0)} of {tm.get('cells', 0)} "
                                         f"cells trusted ({_fmt(tm.get('cell_m'), 'm', 2)})  "
                                         f"least mu {_fmt(tm.get('mu_min'))}"))
    w = max(len(r[0]) for r in rows)
    return [f"{k:<{w}}  {v}" for k, v in rows]


def _client(args: argparse.Namespace, control: bool = False) -> ControlClient:
    """``control``: a mutating command; through the control socket if this
    user may open it (slipd.control.client.control_socket_path)."""
    return ControlClient(args.socket, timeout_s=args.timeout, control=control)


def cmd_status(args: argparse.Namespace) -> int:
    with _client(args) as c:
        s = c.call("status")
    if args.json:
        print(json.dumps(s, indent=2, default=str))
    else:
        print("\n".join(status_lines(s)))
    return EXIT_OK


def cmd_watch(args: argparse.Namespace) -> int:
    tty = sys.stdout.isatty()
    n = 0
    with _client(args) as c:
        try:
            while args.count is None or n < args.count:
                lines = status_lines(c.call("status"))
                if tty:  # redraw in place
                    sys.stdout.write("\x1b[H\x1b[2J")
                sys.stdout.write(f"slipd @ {c.path}   {time.strftime('%H:%M:%S')}\n")
                sys.stdout.write("\n".join(lines) + "\n")
                sys.stdout.flush()
                n += 1
                if args.count is None or n < args.count:
                    time.sleep(args.interval)
        except KeyboardInterrupt:
            pass
    return EXIT_OK


def _limits(args: argparse.Namespace) -> dict[str, float]:
    out = {}
    for flag, key in (("speed", "v_max_mps"), ("accel", "a_max_mps2"), ("decel", "d_max_mps2"),
                      ("jerk", "j_max_mps3")):
        v = getattr(args, flag, None)
        if v is not None:
            out[key] = v
    return out


def _points(text: str) -> list[list[float]]:
    pts = []
    for item in text.split():
        x, _, y = item.partition(",")
        pts.append([float(x), float(y)])
    return pts


def cmd_start(args: argparse.Namespace) -> int:
    spec: dict[str, Any] = {"type": args.shape.replace("-", "_"), **_limits(args)}
    if args.heading is not None:
        spec["heading_rad"] = args.heading
    if args.shape == "line":
        spec["length_m"] = args.length
    elif args.shape == "circle":
        spec.update(radius_m=args.radius, turns=args.turns, direction=args.direction)
    elif args.shape == "figure-eight":
        spec.update(size_m=args.size, direction=args.direction)
    else:
        try:
            spec["points"] = _points(args.points)
        except ValueError:
            print(f"slipctl: --points must be 'x,y x,y ...', got {args.points!r}",
                  file=sys.stderr)
            return EXIT_USAGE
    with _client(args, control=True) as c:
        r = c.call("start", trajectory=spec)
    print(f"started {args.shape}: {_fmt(r.get('duration_s'), 's', 2)}, state {r.get('state')}")
    return EXIT_OK


def cmd_velocity(args: argparse.Namespace) -> int:
    call_args: dict[str, Any] = {"v_mps": args.v, "w_radps": args.w}
    if args.timeout_cmd is not None:
        call_args["timeout_s"] = args.timeout_cmd
    with _client(args, control=True) as c:
        r = c.call("velocity", **call_args)
    print(f"velocity v {r.get('v_mps')} m/s w {r.get('w_radps')} rad/s "
          f"(timeout {r.get('timeout_s')} s), state {r.get('state')}")
    return EXIT_OK


def _simple(name: str) -> Any:
    def run(args: argparse.Namespace) -> int:
        try:
            with _client(args, control=True) as c:
                r = c.call(name)
        except (ControlError, DaemonUnreachable) as exc:
            busy = isinstance(exc, DaemonUnreachable) or exc.code == P.BUSY
            if name not in P.URGENT_COMMANDS or not busy:
                raise
            # Every connection slot taken (or the sockets unreachable): the
            # stop socket holds no connections, so a stop still gets through.
            from slipd.control.client import send_stop_datagram

            try:
                r = send_stop_datagram(args.socket or default_socket_path(), name,
                                       min(args.timeout, 2.0))
            except DaemonUnreachable:
                raise exc from None
            print(f"{name} (through the stop socket): state {r.get('state', '?')}")
            return EXIT_OK
        print(f"{name}: state {r.get('state', '?')}")
        return EXIT_OK
    return run


def cmd_gains(args: argparse.Namespace) -> int:
    from slipd.gains import parse_values

    if args.action == "set" and not args.assignments:
        print("slipctl: gains set needs at least one name=value, e.g. kv=60", file=sys.stderr)
        return EXIT_USAGE
    with _client(args, control=args.action == "set") as c:
        old = c.call("gains_get")
        if args.action == "get":
            if args.json:
                print(json.dumps(old, indent=2))
            else:
                for k, v in old.items():
                    print(f"{k:<18} {_fmt(v, '', 6)}")
            return EXIT_OK
        try:
            values = parse_values(args.assignments)
        except ValueError as exc:
            print(f"slipctl: {exc}", file=sys.stderr)
            return EXIT_USAGE
        new = c.call("gains_set", values=values)
    for k in new:
        mark = "  (changed)" if new[k] != old.get(k) else ""
        if mark or k in values:
            print(f"{k:<18} {_fmt(old.get(k), '', 6)} -> {_fmt(new[k], '', 6)}{mark}")
    return EXIT_OK


def cmd_weights(args: argparse.Namespace) -> int:
    call_args = {"name": args.name} if args.name else {}
    with _client(args, control=True) as c:
        r = c.call(f"weights_{args.action}", **call_args)
    print(f"weights {args.action}d: {r.get('path')} (||W|| {_fmt(r.get('weight_norm'))})")
    return EXIT_OK


def cmd_record(args: argparse.Namespace) -> int:
    dest = Path(args.file)
    with _client(args, control=True) as c:
        r = c.call("record_start", seconds=args.seconds)
        src = Path(r["path"])
        deadline = time.monotonic() + args.seconds + max(5.0, args.timeout)
        while not src.exists():
            if time.monotonic() > deadline:
                print(f"slipctl: the recording {src} did not appear", file=sys.stderr)
                return EXIT_INTERNAL
            time.sleep(0.1)
    try:
        shutil.copyfile(src, dest)
    except OSError as exc:
        print(f"slipctl: recorded to {src} but cannot copy it to {dest}: {exc.strerror}",
              file=sys.stderr)
        return EXIT_REFUSED
    print(f"recorded {args.seconds:g} s to {dest} (MCAP: slipd plot, or open it in Foxglove)")
    if args.ros2:
        from slipd.ros2.bag_command import record_rosbag

        rc = record_rosbag(args, dest)
        if rc:
            return rc
    if dest.suffix != ".mcap":
        print(f"slipctl: note: {dest} is an MCAP file; name it .mcap so that Foxglove "
              "and other tools recognise it", file=sys.stderr)
    return EXIT_OK


def cmd_faults(args: argparse.Namespace) -> int:
    with _client(args) as c:
        s = c.call("status")
    faults = s.get("faults_recent") or []
    if not faults:
        print("no faults since slipd started")
    for f in faults:
        print(f"t {_fmt(f.get('t_s'), 's', 3)}  fault {f.get('code')} {f.get('name')}: "
              f"{f.get('reason')}")
    cur = s.get("fault")
    print(f"now: state {s.get('state')}" + (f", fault {cur.get('code')} latched (reset)"
                                            if cur else ""))
    return EXIT_OK


def cmd_clear_errors(args: argparse.Namespace) -> int:
    with _client(args, control=True) as c:
        r = c.call("clear_errors")
    cleared = r.get("cleared") or {}
    what = ", ".join(f"{k} 0x{v:08X}" for k, v in cleared.items()) or "none were latched"
    print(f"drive errors cleared ({what}); state {r.get('state')}")
    return EXIT_OK


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("slipd")
    except PackageNotFoundError:
        return "unknown"


def cmd_fix(args: argparse.Namespace) -> int:
    with _client(args, control=True) as c:
        r = c.call("fix", x_m=args.x, y_m=args.y)
    pose = r.get("pose") or {}
    where = (f"pose now ({_fmt(pose.get('x_m'))}, {_fmt(pose.get('y_m'))}) m, sigma "
             f"{_fmt(pose.get('sigma_m'))} m")
    outcome = r.get("outcome")
    if outcome in ("used", "relocalised"):
        how = "fused" if outcome == "used" else "taken as the pose"
        print(f"position fix ({args.x}, {args.y}) m {how}; {where}")
        return EXIT_OK
    print(f"position fix ({args.x}, {args.y}) m {outcome}: {r.get('reason', '')}; {where}",
          file=sys.stderr)
    return EXIT_REFUSED


def cmd_pose_set(args: argparse.Namespace) -> int:
    with _client(args, control=True) as c:
        r = c.call("pose_set", **{"x_m": args.x, "y_m": args.y,
                                  **({} if args.theta is None else {"theta_rad": args.theta})})
    pose = r.get("pose") or {}
    print(f"pose set to ({_fmt(pose.get('x_m'))}, {_fmt(pose.get('y_m'))}) m, heading "
          f"{_fmt(pose.get('theta_rad'))} rad (moved {_fmt(r.get('jump_m'))} m)")
    return EXIT_OK


def cmd_relocalise(args: argparse.Namespace) -> int:
    with _client(args, control=True) as c:
        c.call("relocalise")
    print("the next position fix will set the pose, whatever the gate says")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="slipctl", description="control a running slipd",
                                epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--socket", default=None,
                   help=f"control socket (default ${{SLIPD_SOCKET}} or {default_socket_path()}; "
                        "see the description)")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a reply")
    p.add_argument("--version", action="version", version=f"slipctl {_version()}")
    # The same options after the subcommand (slipctl status --timeout 2);
    # SUPPRESS keeps a value given before it.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--socket", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    common.add_argument("--timeout", type=float, default=argparse.SUPPRESS,
                        help=argparse.SUPPRESS)
    sub = p.add_subparsers(dest="command", required=True)
    _add = sub.add_parser

    def add_parser(name: str, **kw: Any) -> argparse.ArgumentParser:
        return _add(name, parents=[common], **kw)

    sub.add_parser = add_parser  # type: ignore[method-assign]

    s = sub.add_parser("status", help="state, pose, errors, torques, loop timing")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_status)
    w = sub.add_parser("watch", help="live view, refreshing in place")
    w.add_argument("--interval", type=float, default=0.2, help="refresh period [s]")
    w.add_argument("--count", type=int, default=None, help="stop after N refreshes")
    w.set_defaults(func=cmd_watch)

    st = sub.add_parser("start", help="drive a trajectory from the current pose")
    shapes = st.add_subparsers(dest="shape", required=True)
    _add_shape = shapes.add_parser
    shapes.add_parser = lambda name, **kw: _add_shape(name, parents=[common], **kw)  # type: ignore[method-assign]
    for name, extra in (("line", [("--length", "length_m", True)]),
                        ("circle", [("--radius", "radius_m", True)]),
                        ("figure-eight", [("--size", "lobe size [m]", True)]),
                        ("waypoints", [])):
        sp = shapes.add_parser(name)
        for flag, helptext, req in extra:
            sp.add_argument(flag, type=float, required=req, help=helptext)
        if name == "waypoints":
            sp.add_argument("--points", required=True, help="'x,y x,y ...' [m], robot frame")
        if name in ("circle",):
            sp.add_argument("--turns", type=float, default=1.0)
        if name in ("circle", "figure-eight"):
            sp.add_argument("--direction", type=int, choices=(1, -1), default=1)
        sp.add_argument("--speed", type=float, help="top speed [m/s]")
        sp.add_argument("--accel", type=float, help="acceleration limit [m/s^2]")
        sp.add_argument("--decel", type=float, help="deceleration limit [m/s^2]")
        sp.add_argument("--jerk", type=float, help="jerk limit [m/s^3]")
        sp.add_argument("--heading", type=float, help="path heading relative to the robot [rad]")
        sp.set_defaults(func=cmd_start)

    v = sub.add_parser("velocity", help="velocity-command mode")
    v.add_argument("v", type=float, help="[m/s]")
    v.add_argument("w", type=float, help="[rad/s]")
    v.add_argument("--command-timeout", dest="timeout_cmd", type=float, default=None,
                   help="ramp to rest without a new command within this [s]; 0 = never")
    v.set_defaults(func=cmd_velocity)
    for name, helptext in (("stop", "decelerate along the path to rest"),
                           ("estop", "emergency stop: drives Estop, latched"),
                           ("reset", "leave FAULT or ESTOP")):
        sub.add_parser(name, help=helptext).set_defaults(func=_simple(name))

    g = sub.add_parser("gains", help="get or set controller gains")
    g.add_argument("action", choices=("get", "set"))
    g.add_argument("assignments", nargs="*", help="name=value, e.g. kv=60 lambda=5")
    g.add_argument("--json", action="store_true")
    g.set_defaults(func=cmd_gains)
    wt = sub.add_parser("weights", help="save or load the learned weights")
    wt.add_argument("action", choices=("save", "load"))
    wt.add_argument("name", nargs="?", help="a file name in the daemon's state directory "
                    "(default: its checkpoint, weights.msgpack); not a path")
    wt.set_defaults(func=cmd_weights)
    r = sub.add_parser("record", help="record the next N seconds of every cycle to an MCAP "
                       "file")
    r.add_argument("file", help="where the recording goes, e.g. run.mcap")
    r.add_argument("--seconds", type=float, default=10.0)
    r.add_argument("--ros2", metavar="DIR", help="also write it as a rosbag2 directory (MCAP, "
                   "CDR: odom, tf, joint_states, diagnostics; pip install 'slipd[ros2]')")
    r.set_defaults(func=cmd_record)
    sub.add_parser("faults", help="the recent fault history").set_defaults(func=cmd_faults)
    sub.add_parser("clear-errors", help="clear the drives' latched errors (not while "
                   "driving)").set_defaults(func=cmd_clear_errors)
    f = sub.add_parser("fix", help="send an absolute position fix and say what it did "
                       "(exit 1 when gated)")
    f.add_argument("x", type=float, help="[m]")
    f.add_argument("y", type=float, help="[m]")
    f.set_defaults(func=cmd_fix)
    ps = sub.add_parser("pose", help="set the pose (IDLE only): slipctl pose set X Y [THETA]")
    ps.add_argument("action", choices=("set",))
    ps.add_argument("x", type=float, help="[m]")
    ps.add_argument("y", type=float, help="[m]")
    ps.add_argument("theta", type=float, nargs="?", default=None,
                    help="heading [rad] (default: the next IMU yaw)")
    ps.set_defaults(func=cmd_pose_set)
    sub.add_parser("relocalise", help="the next position fix sets the pose, whatever the "
                   "gate says").set_defaults(func=cmd_relocalise)
    return p


_CODE_EXIT = {P.FORBIDDEN: EXIT_FORBIDDEN, P.INTERNAL: EXIT_INTERNAL,
              P.BUSY: EXIT_UNREACHABLE}


def main(argv: Sequence[str] | None = None) -> int:
    from slipd.pipes import quiet_on_broken_pipe

    return quiet_on_broken_pipe(lambda: _run(build_parser().parse_args(argv)))


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args))
    except DaemonUnreachable as exc:
        print(f"slipctl: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    except ControlError as exc:
        print(f"slipctl: {exc.code}: {exc}", file=sys.stderr)
        return _CODE_EXIT.get(exc.code, EXIT_REFUSED)


if __name__ == "__main__":
    sys.exit(main())
