"""The telemetry topics: which flight-recorder fields each carries, its JSON
schema, and the encoding of recorder rows into JSON messages.

One set of topics serves both the MCAP recordings and the live view, so a
layout made for one opens the other. Every recorder field belongs to exactly
one of the plain JSON topics (``/slipd/...``; ``t_s`` is in all of them), so
a recording gives the recorder's columns back exactly (JSON numbers are
written with Python's shortest round-trip repr). Three more topics use
Foxglove's well-known schemas so that Foxglove draws them without set-up:
``/slipd/pose`` and ``/slipd/reference/pose`` (foxglove.PoseInFrame),
``/tf`` (foxglove.FrameTransform, world -> base_link) and ``/slipd/events``
(foxglove.Log: state changes and faults).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from slipd.safety import State

WORLD_FRAME = "world"
ROBOT_FRAME = "base_link"
JSON_SCHEMA = "jsonschema"
JSON = "json"

# The state names by the recorder's state code (slipd.loop: the enum's order).
STATE_NAMES: tuple[str, ...] = tuple(s.value for s in State)


@dataclass(frozen=True)
class Topic:
    """A plain JSON topic: ``t_s`` and these recorder fields, one message per row."""

    name: str
    fields: tuple[str, ...]
    title: str

    @property
    def schema_name(self) -> str:
        return "slipd." + self.name.rsplit("/", 1)[-1].replace("-", "_")


# Units are the names' suffixes (SI: _m, _rad, _mps, _radps, _nm, _s, _us);
# flags are 0/1.
TOPICS: tuple[Topic, ...] = (
    Topic("/slipd/estimate", ("x_m", "y_m", "theta_rad", "v_mps", "w_radps"),
          "the state estimator's pose [m, rad] and body velocity [m/s, rad/s]"),
    Topic("/slipd/reference", ("index", "ref_x_m", "ref_y_m", "ref_theta_rad", "ref_v_mps",
                               "ref_w_radps"),
          "the reference the loop follows (grid row index, pose, velocity)"),
    Topic("/slipd/tracking", ("x_e_m", "y_e_m", "th_e_rad", "max_pose_error_m"),
          "pose error in the robot frame (paper Eq. 8) and its largest magnitude"),
    Topic("/slipd/wheels", ("nu_l_mps", "nu_r_mps", "nu_c_l_mps", "nu_c_r_mps", "slip_l",
                            "slip_r", "slip_mean"),
          "wheel rim speeds measured and commanded (nu_c) [m/s], estimated slip ratios"),
    Topic("/slipd/torque", ("tau_law_l_nm", "tau_law_r_nm", "tau_l_nm", "tau_r_nm",
                            "saturated", "torque_limited"),
          "torques commanded by the law and sent after the limiter [N m]; limit flags"),
    Topic("/slipd/localisation", ("fixes_gated_in_row", "relocalisations"),
          "position fixes gated in a row (localisation lost from 2) and the pose's jumps "
          "to the fixes so far (re-localisations)"),
    Topic("/slipd/traction", ("mu_hat_l", "mu_hat_r", "mu_conf_l", "mu_conf_r", "mu_obs_l",
                              "mu_obs_r", "slide_cycles"),
          "estimated peak friction coefficient per wheel and its confidence [0, 1]; the "
          "friction in use per wheel; cycles a wheel was judged sliding since start"),
    Topic("/slipd/governor", ("time_scale", "lead_m"),
          "the reference governor's time scale and the reference's lead along the path [m]"),
    Topic("/slipd/network", ("weight_norm", "g_hat_l_nm", "g_hat_r_nm"),
          "the RBF network: Frobenius norm of its weights, its output per wheel [N m]"),
    Topic("/slipd/loop", ("cycles", "overrun_streak", "overruns", "send_errors", "busy_max_us",
                          "busy_sum_s", "gc_young_max_us", "gc_full_max_us", "gc_collections",
                          "command_timed_out"),
          "loop timing: cycles, deadline overruns, busy time, garbage collections"),
    Topic("/slipd/drives", ("hb_age_l_s", "hb_age_r_s", "enc_age_l_s", "enc_age_r_s",
                            "imu_age_s", "imu_degraded", "bus_voltage_l_v", "bus_voltage_r_v",
                            "drive_temp_l_c", "drive_temp_r_c"),
          "drive and IMU health: ages of the last heartbeat, encoder estimate, IMU sample; "
          "the drives' bus voltage [V] and hotter of FET and motor temperature [C] as last "
          "polled (null: not known)"),
    Topic("/slipd/state", ("state_code",),
          "the supervisor's state: its code in the recorder and its name"),
)
OTHER_TOPIC = "/slipd/other"  # recorder fields no topic above names (added later)

POSE_TOPIC = "/slipd/pose"
REF_POSE_TOPIC = "/slipd/reference/pose"
TF_TOPIC = "/tf"
EVENTS_TOPIC = "/slipd/events"
# Derived topics: (topic, schema name, recorder fields they are drawn from).
FOXGLOVE_TOPICS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    (POSE_TOPIC, "foxglove.PoseInFrame", ("x_m", "y_m", "theta_rad")),
    (REF_POSE_TOPIC, "foxglove.PoseInFrame", ("ref_x_m", "ref_y_m", "ref_theta_rad")),
    (TF_TOPIC, "foxglove.FrameTransform", ("x_m", "y_m", "theta_rad")),
)


def topics_for(fields: Sequence[str]) -> tuple[Topic, ...]:
    """The plain topics for a recorder with these fields: those of TOPICS
    restricted to the fields present, plus OTHER_TOPIC for any field none
    names, so that every field is carried exactly once."""
    have = set(fields)
    out = [Topic(t.name, tuple(f for f in t.fields if f in have), t.title) for t in TOPICS]
    out = [t for t in out if t.fields]
    named = {f for t in out for f in t.fields}
    rest = tuple(f for f in fields if f not in named and f != "t_s")
    if rest:
        out.append(Topic(OTHER_TOPIC, rest, "recorder fields not in another topic"))
    return tuple(out)


# -- schemas ------------------------------------------------------------------

def _unit(field: str) -> str:
    for suffix, unit in (("_mps", "m/s"), ("_radps", "rad/s"), ("_nm", "N m"), ("_rad", "rad"),
                         ("_us", "us"), ("_m", "m"), ("_s", "s"), ("_v", "V"), ("_c", "C")):
        if field.endswith(suffix):
            return unit
    return "-"


def topic_schema(topic: Topic) -> dict[str, Any]:
    props: dict[str, Any] = {"t_s": {"type": "number", "description": "loop time [s]"}}
    for f in topic.fields:
        props[f] = {"type": ["number", "null"], "description": f"[{_unit(f)}]"}
    if topic.name == "/slipd/state":
        props["state"] = {"type": "string", "enum": list(STATE_NAMES)}
    return {"title": topic.schema_name, "description": topic.title, "type": "object",
            "properties": props}


_TIME = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0},
    "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC3 = {"type": "object", "title": "foxglove.Vector3", "properties": {
    k: {"type": "number"} for k in ("x", "y", "z")}}
_QUAT = {"type": "object", "title": "foxglove.Quaternion", "properties": {
    k: {"type": "number"} for k in ("x", "y", "z", "w")}}
# Foxglove's well-known schemas, as in foxglove-sdk's schemas/jsonschema.
FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame", "type": "object",
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"},
            "pose": {"type": "object", "title": "foxglove.Pose",
                     "properties": {"position": _VEC3, "orientation": _QUAT}}}},
    "foxglove.FrameTransform": {
        "title": "foxglove.FrameTransform", "type": "object",
        "description": "A transform between two reference frames in 3D space",
        "properties": {
            "timestamp": _TIME, "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT}},
    "foxglove.Log": {
        "title": "foxglove.Log", "type": "object", "description": "A log message",
        "properties": {
            "timestamp": _TIME,
            "level": {"title": "foxglove.LogLevel", "type": "integer", "oneOf": [
                {"title": n, "const": i} for i, n in enumerate(
                    ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))]},
            "message": {"type": "string"}, "name": {"type": "string"},
            "file": {"type": "string"}, "line": {"type": "integer", "minimum": 0}}},
}
LOG_INFO, LOG_WARNING, LOG_ERROR = 2, 3, 4


def schema_bytes(schema: Mapping[str, Any]) -> bytes:
    return json.dumps(schema, sort_keys=True, separators=(",", ":")).encode()


# -- encoding -----------------------------------------------------------------

def _num(v: float) -> str:
    # JSON has no NaN or infinity; null stands for them (read back as NaN).
    return repr(v) if math.isfinite(v) else "null"


def _format_rows(template: str, block: np.ndarray) -> list[bytes]:
    rows = block.tolist()
    if np.isfinite(block).all():
        return [(template % tuple(map(repr, r))).encode() for r in rows]
    return [(template % tuple(map(_num, r))).encode() for r in rows]


def encode_topic(topic: Topic, cols: Mapping[str, np.ndarray]) -> list[bytes]:
    """One JSON message per row: t_s and the topic's fields."""
    names = ("t_s", *topic.fields)
    template = "{" + ",".join(f'"{n}":%s' for n in names)
    block = np.stack([np.asarray(cols[n], dtype=np.float64) for n in names], axis=1)
    if topic.name == "/slipd/state":
        head = _format_rows(template + ',"state":"', block)
        return [m + _state_name(c).encode() + b'"}'
                for m, c in zip(head, block[:, 1].tolist(), strict=True)]
    return _format_rows(template + "}", block)


def _state_name(code: float) -> str:
    i = int(code) if math.isfinite(code) else -1
    return STATE_NAMES[i] if 0 <= i < len(STATE_NAMES) else "unknown"


def stamps_ns(t_s: np.ndarray, offset_s: float = 0.0) -> np.ndarray:
    """Loop times [s] (plus ``offset_s``) as integer nanoseconds, >= 0."""
    ns = np.rint((np.asarray(t_s, dtype=np.float64) + offset_s) * 1e9)
    return np.maximum(np.nan_to_num(ns, nan=0.0), 0.0).astype(np.int64)


def encode_foxglove(schema_name: str, cols: Mapping[str, np.ndarray],
                    fields: tuple[str, str, str], ns: np.ndarray) -> list[bytes]:
    """PoseInFrame (frame world) or FrameTransform (world -> base_link)
    messages from (x, y, theta) columns; z = 0, rotation about z."""
    x, y, th = (np.nan_to_num(np.asarray(cols[f], dtype=np.float64)) for f in fields)
    qz, qw = np.sin(th / 2), np.cos(th / 2)
    sec, nsec = np.divmod(ns, 1_000_000_000)
    block = np.stack([sec, nsec, x, y, qz, qw], axis=1)
    if schema_name == "foxglove.PoseInFrame":
        template = ('{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"' + WORLD_FRAME + '",'
                    '"pose":{"position":{"x":%r,"y":%r,"z":0.0},'
                    '"orientation":{"x":0.0,"y":0.0,"z":%r,"w":%r}}}')
    else:
        template = ('{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":"' + WORLD_FRAME
                    + '","child_frame_id":"' + ROBOT_FRAME + '",'
                    '"translation":{"x":%r,"y":%r,"z":0.0},'
                    '"rotation":{"x":0.0,"y":0.0,"z":%r,"w":%r}}')
    out = []
    for s, n, *rest in zip(sec.tolist(), nsec.tolist(), *(block[:, i].tolist()
                                                         for i in range(2, 6)), strict=True):
        out.append((template % (s, n, *rest)).encode())
    return out


def encode_log(t_ns: int, level: int, message: str, name: str = "slipd") -> bytes:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return json.dumps({"timestamp": {"sec": sec, "nsec": nsec}, "level": int(level),
                       "message": message, "name": name, "file": "", "line": 0},
                      separators=(",", ":")).encode()


def state_events(t_s: np.ndarray, state_code: np.ndarray) -> list[tuple[int, str]]:
    """(row, message) for the first row and every change of state."""
    out: list[tuple[int, str]] = []
    prev: float | None = None
    codes = np.asarray(state_code)
    if codes.size == 0:
        return out
    changes = [0, *(np.flatnonzero(np.diff(codes) != 0) + 1).tolist()]
    for i in changes:
        c = float(codes[i])
        name = _state_name(c)
        out.append((i, f"state {name}" if prev is None else
                    f"state {_state_name(prev)} -> {name}"))
        prev = c
    return out


def event_level(message: str) -> int:
    return LOG_ERROR if ("fault" in message or "estop" in message) else LOG_INFO


def fault_events(faults: Iterable[Mapping[str, Any]]) -> list[tuple[float, str]]:
    """(t_s, message) of fault dicts (slipd.safety.Fault.as_dict)."""
    out = []
    for f in faults:
        try:
            t = float(f.get("t_s", math.nan))
        except (TypeError, ValueError):
            t = math.nan
        out.append((t, f"fault {f.get('code')} {f.get('name', '')}: {f.get('reason', '')}"))
    return out


__all__ = [
    "EVENTS_TOPIC", "FOXGLOVE_SCHEMAS", "FOXGLOVE_TOPICS", "OTHER_TOPIC", "POSE_TOPIC",
    "REF_POSE_TOPIC", "STATE_NAMES", "TF_TOPIC", "TOPICS", "Topic", "encode_foxglove",
    "encode_log", "encode_topic", "event_level", "fault_events", "schema_bytes", "stamps_ns",
    "state_events", "topic_schema", "topics_for",
]
