"""A slipd recording as a rosbag2 directory a ROS user opens (``ros2 bag``,
rosbags' Reader, Foxglove): MCAP storage, CDR serialization, metadata.yaml.

From the recording's per-cycle rows: ``/odom`` (nav_msgs/msg/Odometry),
``/tf`` (odom -> base_link) and ``/joint_states`` at ``[ros2]
publish_rate_hz``, ``/diagnostics`` at ``diagnostics_rate_hz``, with the
names, frames and covariances the bridge uses. Time stamps: the daemon's
clock shifted so that the last row falls at the recording file's
modification time (the recorder writes the file when its window ends; for
columns taken straight from the recorder, as ``slipd demo --rosbag`` does,
the caller says the shift). The
recorder keeps no position sigma; odom's x, y variance is the configured
fix noise ``[estimation] position_fix_noise_m`` squared. Wheel angles are
the rim speeds integrated over every row.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from slipd.config import Config
from slipd.ros2 import messages as M
from slipd.ros2 import wire
from slipd.ros2.diagnostics import diagnostic_array
from slipd.ros2.types import RosTypes


class RosbagError(ValueError):
    """The rosbag2 directory cannot be written (one line)."""


def _col(cols: dict[str, np.ndarray], name: str, n: int) -> np.ndarray:
    c = cols.get(name)
    return np.full(n, np.nan) if c is None else np.asarray(c, dtype=float)


def _status_row(cols: dict[str, np.ndarray], i: int, rate_hz: float) -> dict[str, Any]:
    """The part of a daemon status the diagnostics need, from row ``i``."""
    from slipd.telemetry.channels import STATE_NAMES

    def v(name: str) -> float | None:
        c = cols.get(name)
        if c is None or not math.isfinite(float(c[i])):
            return None
        return float(c[i])

    code = v("state_code")
    state = STATE_NAMES[int(code)] if code is not None and 0 <= code < len(STATE_NAMES) \
        else "unknown"
    return {
        "state": state, "mode": None, "fault": None,
        "velocity_command_timed_out": bool(v("command_timed_out")),
        "drives": [], "health": {"bus_voltage_l_v": v("bus_voltage_l_v"),
                                 "bus_voltage_r_v": v("bus_voltage_r_v"),
                                 "drive_temp_l_c": v("drive_temp_l_c"),
                                 "drive_temp_r_c": v("drive_temp_r_c")},
        "imu": {"present": True, "age_s": v("imu_age_s"),
                "degraded": bool(v("imu_degraded"))},
        "loop": {"rate_hz": rate_hz, "alive": True, "overruns": v("overruns"),
                 "busy_max_us": v("busy_max_us")},
        "traction": {"mu_hat": [v("mu_hat_l"), v("mu_hat_r")],
                     "confidence": [v("mu_conf_l"), v("mu_conf_r")], "sliding": []},
        "wheels": {"slip": [v("slip_l"), v("slip_r")], "slip_mean": v("slip_mean")},
    }


def write_rosbag(recording: str | os.PathLike[str], out_dir: str | os.PathLike[str],
                 cfg: Config) -> dict[str, int]:
    """Write ``recording`` (a slipd MCAP recording) as the rosbag2 directory
    ``out_dir`` (which must not exist). Returns the message count per topic."""
    from slipd.telemetry.recordings import read_recording

    doc = read_recording(recording)
    t = np.asarray(doc["columns"]["t_s"], dtype=float)
    if len(t) == 0:
        raise RosbagError(f"{recording} has no rows")
    return write_rosbag_columns(doc["columns"], float(doc["rate_hz"]), out_dir, cfg,
                                os.path.getmtime(recording) - float(t[-1]))


def write_rosbag_columns(cols: dict[str, np.ndarray], rate: float,
                         out_dir: str | os.PathLike[str], cfg: Config,
                         shift_s: float) -> dict[str, int]:
    """The flight-record columns ``cols`` (one row per loop cycle at ``rate``
    [Hz], as slipd.recorder keeps them) as the rosbag2 directory ``out_dir``
    (which must not exist); a row at daemon time ``t_s`` is stamped ``t_s +
    shift_s`` [s since the epoch]. Returns the message count per topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.errors import WriterError

    t = np.asarray(cols["t_s"], dtype=float)
    n = len(t)
    if n == 0:
        raise RosbagError("the recording has no rows")
    out = Path(out_dir)
    if out.exists():
        raise RosbagError(f"{out} exists; rosbag2 writes a new directory")
    r = cfg.ros2
    types = RosTypes(r.distro)
    shift = shift_s
    radius = cfg.robot.wheel_radius_m
    nu_l, nu_r = _col(cols, "nu_l_mps", n), _col(cols, "nu_r_mps", n)
    dt = np.diff(t, prepend=t[0])
    ang_l = np.cumsum(np.nan_to_num(nu_l) * dt) / radius
    ang_r = np.cumsum(np.nan_to_num(nu_r) * dt) / radius
    every = max(1, int(round(rate / r.publish_rate_hz)))
    diag_every = max(1, int(round(rate / r.diagnostics_rate_hz)))
    x, y, th = _col(cols, "x_m", n), _col(cols, "y_m", n), _col(cols, "theta_rad", n)
    v, w = _col(cols, "v_mps", n), _col(cols, "w_radps", n)
    tau_l, tau_r = _col(cols, "tau_l_nm", n), _col(cols, "tau_r_nm", n)
    sigma = cfg.estimation.position_fix_noise_m
    names = {k: wire.resolve(getattr(r, f"{k}_topic"), r.namespace, r.node_name)
             for k in ("odom", "joint_states", "diagnostics")}
    counts = dict.fromkeys((names["odom"], "/tf", names["joint_states"],
                            names["diagnostics"]), 0)
    try:
        writer = Writer(out, version=8, storage_plugin=StoragePlugin.MCAP)
    except TypeError:  # an older rosbags without the MCAP writer
        raise RosbagError("this rosbags cannot write MCAP storage (pip install "
                          "'rosbags>=0.10')") from None
    try:
        with writer:
            conns = {
                names["odom"]: writer.add_connection(names["odom"], "nav_msgs/msg/Odometry",
                                                     typestore=types.store),
                "/tf": writer.add_connection("/tf", "tf2_msgs/msg/TFMessage",
                                             typestore=types.store),
                names["joint_states"]: writer.add_connection(
                    names["joint_states"], "sensor_msgs/msg/JointState",
                    typestore=types.store),
                names["diagnostics"]: writer.add_connection(
                    names["diagnostics"], "diagnostic_msgs/msg/DiagnosticArray",
                    typestore=types.store),
            }

            pending: list[tuple[float, int, str, Any]] = []

            def put(topic: str, msg: Any, stamp: float) -> None:
                pending.append((stamp, len(pending), topic, msg))

            for i in range(0, n, every):
                if not (math.isfinite(x[i]) and math.isfinite(y[i]) and math.isfinite(th[i])):
                    continue
                stamp = float(t[i]) + shift
                put(names["odom"], M.odometry(types, r, stamp, x[i], y[i], th[i],
                                              np.nan_to_num(v[i]), np.nan_to_num(w[i]),
                                              sigma), stamp)
                if r.enable_odom_tf:
                    put("/tf", M.odom_tf(types, r, stamp, x[i], y[i], th[i]), stamp)
                put(names["joint_states"], M.joint_state(
                    types, r, stamp, [ang_l[i], ang_r[i]],
                    [np.nan_to_num(nu_l[i]) / radius, np.nan_to_num(nu_r[i]) / radius],
                    [np.nan_to_num(tau_l[i]), np.nan_to_num(tau_r[i])]), stamp)
            for i in range(0, n, diag_every):
                stamp = float(t[i]) + shift
                put(names["diagnostics"], diagnostic_array(
                    types, _status_row(cols, i, rate), None, M.header(types, stamp, "")),
                    stamp)
            for stamp, _, topic, msg in sorted(pending, key=lambda p: (p[0], p[1])):
                data = types.store.serialize_cdr(msg, msg.__msgtype__)
                writer.write(conns[topic], int(round(stamp * 1e9)), bytes(data))
                counts[topic] += 1
    except WriterError as exc:
        raise RosbagError(f"cannot write {out}: {exc}") from None
    return counts


__all__ = ["RosbagError", "write_rosbag", "write_rosbag_columns"]
