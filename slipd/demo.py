"""The demo: the daemon drives the virtual robot where the wheels slip.

Two experiments, each run twice:

* **ice strip** (``ice-patch``: dry floor, ice at x in [2, 3] m), a 5 m line
  at 1 m/s: the paper's adaptive controller (``nn``) against the ``pd``
  baseline;
* **ice rush** (``floor-c``: ice everywhere, peak mu 0.05), a 3 m line
  planned at 1 m/s and 1 m/s^2, which that floor cannot give (about
  0.4 m/s^2): the reference governor off, then on.

Real code paths throughout: CAN frames between the daemon's ODrive clients
and two virtual ODrives on python-can's ``virtual`` bus, IMU bytes through a
pseudo-terminal, the supervisor's loop, estimator, governor and safety,
position fixes from the virtual ceiling-marker sensor.

By default the daemon and the robot run in **lockstep** (hil.lockstep):
one simulated clock, so every run prints the same numbers on any machine,
busy or idle, in a few seconds of wall time. ``realtime=True`` runs the
daemon's RateTimer loop against the robot's physics thread on the wall
clock instead (figures then vary with the machine's load).

Every error the tables and plots show is the **true** one: the virtual
robot's ground-truth pose against the reference the loop tracked, sampled
every 2 ms (lockstep) or every 20 ms (realtime). The estimator's own
error (its pose estimate against the truth) is reported separately.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from slipd.metrics import GOAL_SPEED_MPS, GOAL_TOLERANCE_M, max_slip

ICE_STRIP_FLOOR = "ice-patch"
ICE_STRIP_X_M = (2.0, 3.0)  # where the ice-patch floor is icy (slipd.scenarios)
ICE_STRIP_LINE = {"type": "line", "length_m": 5.0, "v_max_mps": 1.0, "a_max_mps2": 1.0,
                  "d_max_mps2": 1.0}
ICE_RUSH_FLOOR = "floor-c"
ICE_RUSH_LINE = {"type": "line", "length_m": 3.0, "v_max_mps": 1.0, "a_max_mps2": 1.0,
                 "d_max_mps2": 1.0}

TABLE_METRICS = (
    ("rms_position_error", "m"), ("max_position_error", "m"), ("final_position_error", "m"),
    ("overshoot", "m"), ("rms_estimate_error", "m"), ("final_estimate_error", "m"),
    ("final_true_speed", "m/s"), ("max_slip", "-"), ("rms_torque", "N m"),
    ("torque_total_variation", "N m"), ("final_weight_norm", "-"), ("mu_hat_min", "-"),
    ("mu_hat_final", "-"), ("time_to_goal", "s"),
)
_TIMEOUT_S = 40.0
# After the daemon's stop the run goes on until the true robot is at rest:
# body speed below REST_SPEED_MPS (and its wheels' rims too) for REST_HOLD_S,
# within REST_TIMEOUT_S of simulated time.
REST_SPEED_MPS = 0.03
REST_HOLD_S = 0.2
REST_TIMEOUT_S = 15.0
_REALTIME_SAMPLE_S = 0.02
_LOCKSTEP_SAMPLE_STEPS = 2  # true pose sampled every 2 ms
# Encoder estimates at 500 Hz per drive, as in bench/loop.py and the
# governor's HIL tests (the traction estimator runs at 500 Hz).
_ROBOT = {"encoder_period_s": 0.002}


@dataclass
class DemoRun:
    """One run: its label, figures and the sampled traces (true pose, the
    loop's reference, wheel slips, torques; one row per sample), how the
    daemon's stop ended (``stop_outcome``, its fault if any) and the true
    speed when it said so (``speed_at_stop_end_mps``)."""

    label: str
    metrics: dict[str, float]
    trace: dict[str, np.ndarray] = field(default_factory=dict)
    stop_outcome: str = ""
    fault: str = ""
    speed_at_stop_end_mps: float = math.nan


@dataclass(frozen=True)
class Experiment:
    name: str
    floor: str
    spec: Mapping[str, Any]
    runs: tuple[tuple[str, Mapping[str, Mapping[str, Any]]], ...]  # (label, config sections)
    summary: str
    # Runs whose fault is the point of the experiment (the demo exits 0 when
    # they fault, 1 when any other run does).
    expected_faults: frozenset[str] = frozenset()


def experiments(kinds: tuple[str, ...] = ("nn", "pd")) -> tuple[Experiment, ...]:
    strip = Experiment(
        "ice-strip", ICE_STRIP_FLOOR, ICE_STRIP_LINE,
        tuple((k, {"controller": {"kind": k}}) for k in kinds),
        f"'{ICE_STRIP_FLOOR}' (dry, ice at x in [{ICE_STRIP_X_M[0]:g}, {ICE_STRIP_X_M[1]:g}] m),"
        f" {ICE_STRIP_LINE['length_m']:g} m line at {ICE_STRIP_LINE['v_max_mps']:g} m/s: "
        + " vs ".join(kinds))
    # Both with the daemon's own limits: the ungoverned reference runs away
    # from a robot the ice holds back, and the tracking fault that follows is
    # part of what the experiment shows.
    rush = Experiment(
        "ice-rush", ICE_RUSH_FLOOR, ICE_RUSH_LINE,
        (("governor off", {"governor": {"enabled": False}}),
         ("governor on", {"governor": {"enabled": True}})),
        f"'{ICE_RUSH_FLOOR}' (ice, peak mu 0.05), {ICE_RUSH_LINE['length_m']:g} m line planned "
        f"at {ICE_RUSH_LINE['a_max_mps2']:g} m/s^2 (the floor gives ~0.4): governor off vs on",
        expected_faults=frozenset({"governor off"}))
    return strip, rush


def unexpected_faults(results: Mapping[str, list[DemoRun]]) -> list[str]:
    """``experiment/label`` of every run that faulted where its experiment
    does not expect it to."""
    expected = {e.name: e.expected_faults for e in experiments()}
    return [f"{name}/{r.label}" for name, runs in results.items() for r in runs
            if r.metrics["faulted"] and r.label not in expected.get(name, frozenset())]


def _sections(extra: Mapping[str, Mapping[str, Any]], seconds: float) -> dict[str, Any]:
    out: dict[str, dict[str, Any]] = {
        "state": {"restore_weights": False, "checkpoint_period_s": 0.0},
        "telemetry": {"recorder_s": seconds},
        "socket": {"enabled": False},
    }
    for k, v in extra.items():
        out.setdefault(k, {}).update(v)
    return out


class _Progress:
    """A bar redrawn in place on a terminal; on a pipe or log, a line per 20 %."""

    def __init__(self, out: TextIO, label: str) -> None:
        self.out, self.label = out, label
        self.tty = hasattr(out, "isatty") and out.isatty()
        self._next_line = 0.0
        self._last_draw = -math.inf

    def update(self, frac: float, extra: str) -> None:
        frac = min(max(frac, 0.0), 1.0)
        if self.tty:
            now = time.monotonic()  # only the redraw rate; never a figure
            if now - self._last_draw < 0.1:
                return
            self._last_draw = now
            n = 30
            filled = int(round(n * frac))
            self.out.write(f"\r  {self.label:<13} [{'#' * filled}{'.' * (n - filled)}] "
                           f"{100 * frac:5.1f} %  {extra}")
            self.out.flush()
        elif frac >= self._next_line:
            self._next_line = frac + 0.2
            self.out.write(f"  {self.label:<13} {100 * frac:5.1f} %  {extra}\n")
            self.out.flush()

    def done(self) -> None:
        if self.tty:
            self.out.write("\n")


@dataclass
class _Rig:
    robot: Any
    sup: Any
    clock: Callable[[], float]
    advance: Callable[[], None]  # one sample period


@contextmanager
def _rig(floor: str, sections: Mapping[str, Any], seed: int, realtime: bool,
         drives: str = "odrive") -> Iterator[_Rig]:
    if not realtime:
        from hil.lockstep import lockstep_rig

        with lockstep_rig(floor, seed=seed, sections=sections, robot_kwargs=_ROBOT,
                          protocol=drives) as ls:
            yield _Rig(ls.robot, ls.sup, ls.clock, lambda: ls.step(_LOCKSTEP_SAMPLE_STEPS))
        return
    from hil.robot import VirtualRobot
    from slipd import config
    from slipd.supervisor import Supervisor

    channel = f"demo-{uuid.uuid4().hex[:10]}"
    doc: dict[str, dict[str, Any]] = {
        "can": {"interface": "virtual", "channel": channel},
        # The robot's physics thread shares this interpreter: on a busy
        # machine its frames can be late by more than a real drive's would.
        "drives": {"heartbeat_timeout_s": 0.5, "encoder_timeout_s": 0.15},
        "imu": {"baudrate": 921600, "stale_timeout_s": 0.25},
        # No real-time privileges asked for; a stall rides through.
        "loop": {"realtime_priority": 0, "lock_memory": False, "cpu_affinity": [],
                 "overrun_streak_limit": 1000, "stall_fault_s": 0.0},
    }
    from hil.lockstep import protocol_sections

    with tempfile.TemporaryDirectory(prefix="slipd-demo-") as state_dir, \
            VirtualRobot(floor=floor, can_interface="virtual", can_channel=channel,
                         seed=seed, drives=drives, **_ROBOT) as robot:
        for k, v in protocol_sections(robot, sections).items():
            doc.setdefault(k, {}).update(v)
        doc["imu"]["port"] = robot.imu_path
        doc.setdefault("state", {})["directory"] = state_dir
        with Supervisor(config.from_dict(doc, source="<demo>")) as sup:
            robot.on_position_fix = lambda t, x, y: sup.position_fix(x, y, t)
            yield _Rig(robot, sup, time.monotonic, lambda: time.sleep(_REALTIME_SAMPLE_S))


def _start(rig: _Rig, spec: Mapping[str, Any]) -> dict[str, Any]:
    t_end = rig.clock() + 10.0
    while True:  # the drives answer within a heartbeat or two
        try:
            return rig.sup.start(dict(spec))  # type: ignore[no-any-return]
        except Exception:  # noqa: BLE001 - not ready yet; retried until the deadline
            if rig.clock() > t_end:
                raise
            rig.advance()


def _topic_prefix(experiment: str, label: str) -> str:
    """``/ice-rush/governor-off``: a run's topics in a demo's MCAP file."""
    def slug(text: str) -> str:
        return "-".join("".join(c if c.isalnum() else " " for c in text).split()).lower()

    return f"/{slug(experiment)}/{slug(label)}"


def rosbag_name(experiment: str, label: str) -> str:
    """``ice-rush_governor-off``: a run's rosbag2 directory under ``--rosbag``."""
    return "_".join(_topic_prefix(experiment, label).strip("/").split("/"))


# The rig's throwaway names (a random CAN channel, pty and state directory):
# left out of a lockstep run's metadata so that two runs write the same file.
_RIG_KEYS = (("can", "channel"), ("imu", "port"), ("state", "directory"))


def _config_meta(cfg: Any, realtime: bool) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(json.dumps(cfg.as_dict(), default=str))
    if not realtime:
        for section, key in _RIG_KEYS:
            if key in doc.get(section, {}):
                doc[section][key] = "<temporary: lockstep rig>"
    return doc


def drive_once(floor: str, spec: Mapping[str, Any], label: str,
               sections: Mapping[str, Any], out: TextIO = sys.stdout, seed: int = 1,
               realtime: bool = False, timeout_s: float = _TIMEOUT_S,
               mcap: Any | None = None, experiment: str = "",
               drives: str = "odrive", rosbag_dir: Path | None = None) -> DemoRun:
    """Drive ``spec`` on ``floor`` to rest; the figures of :data:`TABLE_METRICS`.
    ``drives``: the virtual robot's drives (``odrive`` or ``cia402``). With
    ``mcap`` (a slipd.telemetry.mcap_writer.McapRecording) the run's flight
    record, from the rig's start to rest, is added to it as channels of their
    own (``/<experiment>/<label>/...``). With ``rosbag_dir`` the same record
    is also written as the rosbag2 directory ``rosbag_dir/<experiment>_<label>``
    (slipd.ros2.rosbag: odom, tf, joint_states, diagnostics)."""
    from slipd.safety import State

    goal = float(spec["length_m"])
    with _rig(floor, _sections(sections, timeout_s + REST_TIMEOUT_S + 5.0), seed, realtime,
              drives) as rig:
        sup, robot = rig.sup, rig.robot
        r_w, half_track = robot.wheel_radius_m, 0.5 * robot.track_m
        plan = _start(rig, spec)
        t0 = rig.clock()
        bar = _Progress(out, label)
        rows: list[tuple[float, ...]] = []
        reached: float | None = None
        ended_at: float | None = None   # when the daemon's stop ended
        rest_since: float | None = None
        outcome, speed_at_end = "", math.nan
        while True:
            rig.advance()
            st = sup.state
            tr = robot.truth()
            tel = sup.loop.telemetry
            now = rig.clock() - t0
            slip_l, slip_r = float(tr["slip"][0]), float(tr["slip"][1])
            om = tr["wheel_omega_radps"]
            v, w = float(tr["v_mps"]), float(tr["w_radps"])
            rows.append((now, tr["x_m"], tr["y_m"], v, tel.ref_x_m, tel.ref_y_m,
                         tel.x_m, tel.y_m, slip_l, slip_r, tel.tau_l_nm, tel.tau_r_nm,
                         float(om[0]) * r_w, float(om[1]) * r_w, v - w * half_track,
                         v + w * half_track, min(tel.mu_hat_l, tel.mu_hat_r)))
            if reached is None and math.hypot(tr["x_m"] - goal, tr["y_m"]) < GOAL_TOLERANCE_M \
                    and abs(v) < GOAL_SPEED_MPS:
                reached = now
            bar.update(tr["x_m"] / goal, f"x {tr['x_m']:5.2f} m  slip "
                                         f"{max(abs(slip_l), abs(slip_r)):4.2f}  {st.value:<8}")
            if ended_at is None:
                if st in (State.IDLE, State.FAULT, State.ESTOP) and now > 0.5:
                    ended_at = now
                    stop = sup.status()["stop"] or {}
                    outcome = str(stop.get("outcome") or st.value)
                    speed_at_end = abs(v)
                elif now > timeout_s:
                    break
            if ended_at is not None:
                # the truth at rest: body and both rims below REST_SPEED_MPS
                still = max(abs(v), abs(float(om[0]) * r_w), abs(float(om[1]) * r_w)) \
                    < REST_SPEED_MPS
                rest_since = (rest_since if rest_since is not None else now) if still else None
                if rest_since is not None and now - rest_since >= REST_HOLD_S:
                    break
                if now - ended_at > REST_TIMEOUT_S:
                    break
        bar.done()
        fault = sup.fault
        final = robot.truth()
        status = sup.status()
        est = (sup.estimator.x_m, sup.estimator.y_m)
        record = sup.recorder.snapshot() \
            if mcap is not None or rosbag_dir is not None else None
    a = np.asarray(rows)
    names = ("t_s", "x_m", "y_m", "v_mps", "ref_x_m", "ref_y_m", "est_x_m", "est_y_m",
             "slip_l", "slip_r", "tau_l_nm", "tau_r_nm", "nu_l_mps", "nu_r_mps", "u_l_mps",
             "u_r_mps", "mu_hat")
    trace = {n: a[:, i].copy() for i, n in enumerate(names)}
    pos_err = np.hypot(trace["x_m"] - trace["ref_x_m"], trace["y_m"] - trace["ref_y_m"])
    est_err = np.hypot(trace["x_m"] - trace["est_x_m"], trace["y_m"] - trace["est_y_m"])
    tau = np.stack([trace["tau_l_nm"], trace["tau_r_nm"]], axis=1)
    mu_hat = status["traction"]["mu_hat"]
    came_to_rest = rest_since is not None and rows[-1][0] - rest_since >= REST_HOLD_S
    metrics = {
        "rms_position_error": float(np.sqrt(np.mean(pos_err**2))),
        "max_position_error": float(pos_err.max()),
        "final_position_error": float(math.hypot(final["x_m"] - goal, final["y_m"])),
        "overshoot": float(max(0.0, float(trace["x_m"].max()) - goal)),
        "rms_estimate_error": float(np.sqrt(np.mean(est_err**2))),
        "final_estimate_error": float(math.hypot(final["x_m"] - est[0], final["y_m"] - est[1])),
        "final_true_speed": float(abs(final["v_mps"])),
        "came_to_rest": float(came_to_rest),
        "max_slip": max_slip(np.stack([trace["slip_l"], trace["slip_r"]]),
                             np.stack([trace["nu_l_mps"], trace["nu_r_mps"]]),
                             np.stack([trace["u_l_mps"], trace["u_r_mps"]])),
        "rms_torque": float(np.sqrt(np.mean(tau**2))),
        "torque_total_variation": float(np.sum(np.abs(np.diff(tau, axis=0)))),
        "final_weight_norm": float(status["network"]["weight_norm"]),
        "mu_hat_min": float(np.min(trace["mu_hat"])),
        "mu_hat_final": float(min(mu_hat)),
        "time_to_goal": float(reached) if reached is not None else math.nan,
        "plan_duration_s": float(plan["duration_s"]),
        "faulted": float(fault is not None),
        "relocalisations": float(status["estimation"]["localisation"]["relocalisations"]),
    }
    if ended_at is None:
        out.write(f"  {label}: the daemon's stop did not end within {timeout_s:g} s\n")
    elif not came_to_rest:
        out.write(f"  {label}: the robot never came to rest within {REST_TIMEOUT_S:g} s of the "
                  f"stop's end (still at {abs(final['v_mps']):.3f} m/s)\n")
    if fault is not None:
        out.write(f"  {label}: ended in FAULT {int(fault.code)}: {fault.reason}\n")
    if mcap is not None and record is not None:
        # Written here, between runs: never while a loop runs.
        mcap.add_run(record, float(sup.cfg.loop.rate_hz), reason=f"demo {experiment}: {label}",
                     prefix=_topic_prefix(experiment, label),
                     meta={"experiment": experiment, "label": label, "floor": floor,
                           "spec": dict(spec), "metrics": metrics,
                           "config": _config_meta(sup.cfg, realtime)},
                     faults=status["faults_recent"],
                     time_offset_s=time.time() - time.monotonic() if realtime else 0.0)
    if rosbag_dir is not None and record is not None:
        from slipd.ros2.rosbag import write_rosbag_columns

        # stamped so that the run's last row falls now, when it is written
        write_rosbag_columns(record, float(sup.cfg.loop.rate_hz),
                             rosbag_dir / rosbag_name(experiment, label), sup.cfg,
                             time.time() - float(record["t_s"][-1]))
    return DemoRun(label, metrics, trace, stop_outcome=outcome,
                   fault="" if fault is None else f"{int(fault.code)} {fault.code.name}",
                   speed_at_stop_end_mps=speed_at_end)


def changed_settings(sections: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Every configuration value a run sets, with the daemon's default beside
    it: ``[limits] tracking_error_max_m = 5 (default 0.5)``."""
    from slipd import config

    defaults = config.from_dict({}, source="<defaults>")
    lines = []
    for section, values in sections.items():
        for key, value in values.items():
            default = getattr(getattr(defaults, section), key)
            if value != default:
                lines.append(f"[{section}] {key} = {value!r} (default {default!r})")
    return lines


def describe_limits(exp: Experiment) -> list[str]:
    """What the demo changes of the daemon's configuration, run by run, and
    the plan's own limits (each within the configured [limits])."""
    lines = []
    for label, sections in exp.runs:
        changed = changed_settings(sections)
        limits = [c for c in changed if c.startswith("[limits]")]
        lines.append(f"  {label}: " + ("; ".join(changed) if changed else "the defaults")
                     + ("" if limits else "; limits: the daemon's defaults, none changed"))
    plan = {k: v for k, v in exp.spec.items() if k.endswith(("_mps", "_mps2"))}
    lines.append("  plan limits: " + ", ".join(f"{k} {v:g}" for k, v in plan.items()))
    return lines


def verdict(exp: Experiment, runs: list[DemoRun]) -> list[str]:
    """One line per comparison of the experiment's first run with each of
    the others: the one without a fault and with the robot at rest, then the
    one that tracked better (rms position error, then final), with the
    figures that decide it; and what mu_hat showed of the floor."""
    lines = []
    base = runs[0]

    def score(r: DemoRun) -> tuple[float, float, float]:
        m = r.metrics
        return (m["faulted"] + (1.0 - m["came_to_rest"]), m["rms_position_error"],
                m["final_position_error"])

    def said(r: DemoRun) -> str:
        m = r.metrics
        bits = [f"final position error {m['final_position_error']:.3f} m",
                f"rms {m['rms_position_error']:.3f} m", f"overshoot {m['overshoot']:.3f} m"]
        if r.fault:
            bits.append(f"FAULT {r.fault}")
        if not m["came_to_rest"]:
            bits.append(f"never at rest ({m['final_true_speed']:.3f} m/s)")
        return f"{r.label}: " + ", ".join(bits)

    for other in runs[1:]:
        a, b = score(base), score(other)
        best, worse = (base, other) if a <= b else (other, base)
        lines.append(f"verdict {exp.name}: {best.label} better than {worse.label} ("
                     f"{said(best)}; {said(worse)})")
    mu_min = min(r.metrics["mu_hat_min"] for r in runs)
    mu_end = min(r.metrics["mu_hat_final"] for r in runs)
    found = mu_min < 0.5
    lines.append(f"verdict {exp.name}: mu_hat " + (
        f"fell to {mu_min:.3f} (final {mu_end:.3f}): the slippery floor was found"
        if found else f"never fell below {mu_min:.3f}: no slide showed the floor's grip, so the "
        "estimator kept its prior"))
    return lines


def run_experiment(exp: Experiment, out: TextIO = sys.stdout, realtime: bool = False,
                   seed: int = 1, mcap: Any | None = None,
                   drives: str = "odrive", rosbag_dir: Path | None = None) -> list[DemoRun]:
    out.write(f"\n{exp.name}: {exp.summary}\n")
    out.write("\n".join(describe_limits(exp)) + "\n")
    return [drive_once(exp.floor, exp.spec, label, sections, out, seed=seed, realtime=realtime,
                       mcap=mcap, experiment=exp.name, drives=drives, rosbag_dir=rosbag_dir)
            for label, sections in exp.runs]


def run_demo(out_dir: str | Path = ".", kinds: tuple[str, ...] = ("nn", "pd"),
             out: TextIO = sys.stdout, plot: bool = True, realtime: bool = False,
             mcap_path: str | Path | None = None, compression: str = "zstd",
             drives: str = "odrive",
             rosbag_dir: str | Path | None = None) -> dict[str, list[DemoRun]]:
    """Both experiments; prints their tables and writes slipd-demo.png to
    ``out_dir`` (checked before anything runs). With ``mcap_path`` every run
    goes into one MCAP file, each with its own channels and metadata record;
    with ``rosbag_dir`` (created if missing) every run is also a rosbag2
    directory in it. Returns runs by experiment."""
    from slipd import metrics as metrics_mod
    from slipd.report import format_table

    out_path = Path(out_dir)
    if plot and not out_path.is_dir():
        raise FileNotFoundError(f"output directory {out_path} does not exist")
    clock = "wall clock (realtime)" if realtime else "lockstep (simulated time, reproducible)"
    kind = "virtual ODrives" if drives == "odrive" else "virtual CiA 402 drives (CANopen)"
    out.write(f"slipd demo: the daemon drives the virtual robot ({kind}); {clock}.\n"
              "Errors are true ones: the robot's ground-truth pose against the loop's "
              "reference (rms_estimate_error: the estimator's pose against the truth).\n")
    units = dict(TABLE_METRICS)
    metrics_mod.METRIC_UNITS.update({k: v for k, v in units.items()
                                     if k not in metrics_mod.METRIC_UNITS})
    names = tuple(m for m, _ in TABLE_METRICS)
    results: dict[str, list[DemoRun]] = {}
    mcap = None
    if mcap_path is not None:
        from slipd.telemetry.mcap_writer import McapRecording

        mcap = McapRecording(mcap_path, compression)
    bags = None
    if rosbag_dir is not None:
        bags = Path(rosbag_dir)
        bags.mkdir(parents=True, exist_ok=True)
    for exp in experiments(kinds):
        runs = run_experiment(exp, out, realtime, mcap=mcap, drives=drives, rosbag_dir=bags)
        results[exp.name] = runs
        out.write("\n" + format_table({r.label: r.metrics for r in runs}, names) + "\n")
        for r in runs:
            m = r.metrics
            out.write(f"  {r.label}: the daemon's stop ended '{r.stop_outcome}' with the robot "
                      f"at {r.speed_at_stop_end_mps:.3f} m/s; at the end "
                      f"{m['final_true_speed']:.3f} m/s, the estimate "
                      f"{m['final_estimate_error']:.3f} m off\n")
        out.write("\n".join(verdict(exp, runs)) + "\n")
    if mcap is not None:
        mcap.close()
        out.write(f"wrote {mcap.path} ({len(mcap.counts)} channels, "
                  f"{sum(mcap.counts.values())} messages)\n")
    if bags is not None:
        n_bags = sum(len(runs) for runs in results.values())
        out.write(f"wrote {n_bags} rosbag2 directories in {bags} (MCAP, CDR; /odom, /tf, "
                  "/joint_states, /diagnostics)\n")
    if plot:
        from slipd.plotting import PlotUnavailable, plot_demo

        path = out_path / "slipd-demo.png"
        try:
            plot_demo(results, str(path), ice_x_m=ICE_STRIP_X_M,
                      goals_m={"ice-strip": float(ICE_STRIP_LINE["length_m"]),
                               "ice-rush": float(ICE_RUSH_LINE["length_m"])})
            out.write(f"wrote {path}\n")
        except PlotUnavailable as exc:
            out.write(f"no plot: {exc}\n")
    return results


def results_json(results: Mapping[str, list[DemoRun]], realtime: bool) -> dict[str, Any]:
    """What ``slipd demo --json`` writes: figures by experiment and run."""
    return {"clock": "realtime" if realtime else "lockstep",
            **{name: {r.label: {**r.metrics, "stop_outcome": r.stop_outcome, "fault": r.fault,
                                "speed_at_stop_end": r.speed_at_stop_end_mps}
                      for r in runs} for name, runs in results.items()}}
