"""The demo: the daemon drives the virtual robot across an icy strip, once
with the adaptive controller and once with the pd baseline.

Real code paths throughout: CAN frames between the daemon's ODrive clients
and two virtual ODrives on a python-can virtual bus, IMU bytes through a
pseudo-terminal, the supervisor's fixed-rate loop, estimator and safety, and
position fixes from the virtual ceiling-marker sensor.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

DEMO_FLOOR = "ice-patch"
DEMO_LINE = {"type": "line", "length_m": 5.0, "v_max_mps": 1.0, "a_max_mps2": 1.0,
             "d_max_mps2": 1.0}
TABLE_METRICS = (
    ("rms_position_error", "m"), ("max_position_error", "m"), ("final_position_error", "m"),
    ("rms_wheel_speed_error", "m/s"), ("max_slip", "-"), ("rms_torque", "N m"),
    ("torque_total_variation", "N m"), ("final_weight_norm", "-"), ("time_to_goal", "s"),
)


@dataclass
class DemoRun:
    controller: str
    metrics: dict[str, float]
    history: dict[str, np.ndarray]


def _config(kind: str, channel: str, imu_path: str, state_dir: str, seconds: float) -> Any:
    from slipd import config

    return config.from_dict({
        "can": {"interface": "virtual", "channel": channel},
        "controller": {"kind": kind},
        # The virtual robot runs in this process and shares its interpreter:
        # on a busy machine its frames can be late by more than a real
        # drive's would, so the staleness limits are wider than the defaults.
        "drives": {"heartbeat_timeout_s": 0.5, "encoder_timeout_s": 0.15},
        "imu": {"port": imu_path, "baudrate": 921600, "stale_timeout_s": 0.25},
        # A demo runs anywhere: no real-time privileges asked for.
        # Without SCHED_FIFO on a shared machine the loop can stall for tens of
        # milliseconds; a robot would fault (20 missed deadlines), the demo
        # rides it out and reports the overruns in its status instead.
        "loop": {"realtime_priority": 0, "lock_memory": False, "cpu_affinity": [],
                 "overrun_streak_limit": 1000},
        "state": {"directory": state_dir, "restore_weights": False,
                  "checkpoint_period_s": 0.0},
        "telemetry": {"recorder_s": seconds},
        "socket": {"enabled": False},
    }, source="<demo>")


class _Progress:
    """A bar redrawn in place on a terminal; on a pipe or log, a line per 20 %."""

    def __init__(self, out: TextIO, label: str) -> None:
        self.out, self.label = out, label
        self.tty = hasattr(out, "isatty") and out.isatty()
        self._next_line = 0.0
        self._last_draw = 0.0

    def update(self, frac: float, extra: str) -> None:
        frac = min(max(frac, 0.0), 1.0)
        now = time.monotonic()
        if self.tty:
            if now - self._last_draw < 0.1:
                return
            self._last_draw = now
            n = 30
            filled = int(round(n * frac))
            self.out.write(f"\r  {self.label:<4} [{'#' * filled}{'.' * (n - filled)}] "
                           f"{100 * frac:5.1f} %  {extra}")
            self.out.flush()
        elif frac >= self._next_line:
            self._next_line = frac + 0.2
            self.out.write(f"  {self.label:<4} {100 * frac:5.1f} %  {extra}\n")
            self.out.flush()

    def done(self) -> None:
        if self.tty:
            self.out.write("\n")


def drive_once(kind: str, out: TextIO = sys.stdout, seed: int = 1,
               timeout_s: float = 40.0) -> DemoRun:
    from firmware_io.virtual.robot import VirtualRobot
    from slipd.safety import State
    from slipd.supervisor import Supervisor

    channel = f"demo-{uuid.uuid4().hex[:10]}"
    goal = DEMO_LINE["length_m"]
    with tempfile.TemporaryDirectory(prefix="slipd-demo-") as state_dir, \
            VirtualRobot(floor=DEMO_FLOOR, can_interface="virtual", can_channel=channel,
                         seed=seed) as robot:
        cfg = _config(kind, channel, robot.imu_path, state_dir, timeout_s + 5.0)
        with Supervisor(cfg) as sup:
            robot.on_position_fix = lambda t, x, y: sup.position_fix(x, y, t)
            deadline = time.monotonic() + 10.0
            while True:  # the drives answer within a heartbeat or two
                try:
                    plan = sup.start(dict(DEMO_LINE))
                    break
                except Exception:  # noqa: BLE001 - not ready yet; retried until the deadline
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.05)
            t0 = time.monotonic()
            bar = _Progress(out, kind)
            truth, refs, times = [], [], []
            reached: float | None = None
            end = t0 + timeout_s
            while time.monotonic() < end:
                st = sup.state
                tr = robot.truth()
                tel = sup.loop.telemetry
                now = time.monotonic() - t0
                truth.append((tr["x_m"], tr["y_m"], tr["slip"][0], tr["slip"][1]))
                refs.append((tel.ref_x_m, tel.ref_y_m))
                times.append(now)
                if reached is None and math.hypot(tr["x_m"] - goal, tr["y_m"]) < 0.05 and \
                        abs(tr["v_mps"]) < 0.05:
                    reached = now
                slip = max(abs(tr["slip"][0]), abs(tr["slip"][1]))
                bar.update(tr["x_m"] / goal, f"x {tr['x_m']:5.2f} m  slip {slip:4.2f}  "
                                             f"{st.value:<8}")
                if st in (State.IDLE, State.FAULT, State.ESTOP) and now > 0.5:
                    break
                time.sleep(0.02)
            bar.done()
            elapsed = time.monotonic() - t0
            rec = sup.recorder.snapshot(elapsed + 0.5)
            fault = sup.fault
            final = robot.truth()
            weight_norm = float(sup.status()["network"]["weight_norm"])
    tr_a, ref_a = np.asarray(truth), np.asarray(refs)
    pos_err = np.hypot(tr_a[:, 0] - ref_a[:, 0], tr_a[:, 1] - ref_a[:, 1])
    moving = np.abs(rec["nu_c_l_mps"]) + np.abs(rec["nu_c_r_mps"]) > 0
    speed_err = np.concatenate([(rec["nu_c_l_mps"] - rec["nu_l_mps"])[moving],
                                (rec["nu_c_r_mps"] - rec["nu_r_mps"])[moving]])
    tau = np.stack([rec["tau_l_nm"], rec["tau_r_nm"]], axis=1)
    metrics = {
        "rms_position_error": float(np.sqrt(np.mean(pos_err**2))),
        "max_position_error": float(pos_err.max()),
        "final_position_error": float(math.hypot(final["x_m"] - goal, final["y_m"])),
        "rms_wheel_speed_error": float(np.sqrt(np.mean(speed_err**2))) if speed_err.size
        else math.nan,
        "max_slip": float(np.max(np.abs(tr_a[:, 2:4]))),
        "rms_torque": float(np.sqrt(np.mean(tau**2))),
        "torque_total_variation": float(np.sum(np.abs(np.diff(tau, axis=0)))),
        "final_weight_norm": weight_norm,
        "time_to_goal": float(reached) if reached is not None else math.nan,
        "plan_duration_s": float(plan["duration_s"]),
        "faulted": float(fault is not None),
    }
    if fault is not None:
        out.write(f"  {kind}: ended in FAULT {int(fault.code)}: {fault.reason}\n")
    return DemoRun(kind, metrics, rec)


def run_demo(out_dir: str | Path = ".", kinds: tuple[str, ...] = ("nn", "pd"),
             out: TextIO = sys.stdout, plot: bool = True) -> list[DemoRun]:
    from slipd.commands.plot import (
        RECORDED_G_LABEL,
        RECORDED_POSITION_LABEL,
        recording_history,
    )
    from slipd.plotting import PlotUnavailable, plot_runs
    from slipd.report import format_table

    out.write(f"slipd demo: virtual robot on '{DEMO_FLOOR}' (dry floor, ice at x in [2, 3] m),"
              f" {DEMO_LINE['length_m']:g} m line at {DEMO_LINE['v_max_mps']:g} m/s\n")
    runs = [drive_once(k, out, seed=1) for k in kinds]
    names = tuple(m for m, _ in TABLE_METRICS)
    units = dict(TABLE_METRICS)
    from slipd import metrics as metrics_mod
    metrics_mod.METRIC_UNITS.update({k: v for k, v in units.items()
                                     if k not in metrics_mod.METRIC_UNITS})
    out.write("\n" + format_table({r.controller: r.metrics for r in runs}, names) + "\n")
    if plot:
        path = Path(out_dir) / "slipd-demo.png"
        try:
            plot_runs({r.controller: recording_history(r.history) for r in runs}, str(path),
                      title=f"slipd demo: {DEMO_FLOOR}, "
                            f"{' vs '.join(r.controller for r in runs)}",
                      g_true_label=RECORDED_G_LABEL, position_label=RECORDED_POSITION_LABEL)
            out.write(f"wrote {path}\n")
        except PlotUnavailable as exc:
            out.write(f"no plot: {exc}\n")
    return runs
