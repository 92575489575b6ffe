"""Wire protocol of the control socket (version 1).

A frame is a 4-byte big-endian length followed by that many bytes of msgpack.
A request is a map ``{"v": 1, "id": <int>, "cmd": <str>, "args": <map>}``; the
reply echoes the id: ``{"v": 1, "id": ..., "ok": true, "result": ...}`` or
``{"v": 1, "id": ..., "ok": false, "error": {"code": <str>, "message": <str>}}``.
Frames larger than MAX_FRAME_BYTES are refused (and, since a stream cannot be
resynchronised past a bad length, the connection is closed after the reply).
Replies to SLOW_COMMANDS come when the work is done (or "timeout" at its
deadline), possibly after replies to later requests: match replies by id. A
reply with id nil is the server refusing the connection ("busy").
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import msgpack

PROTOCOL_VERSION = 1
MAX_FRAME_BYTES = 64 * 1024
_HEADER = struct.Struct(">I")

# Error codes a reply can carry; scripts may rely on them.
BAD_FRAME = "bad_frame"            # not msgpack, not a map, missing fields
TOO_LARGE = "too_large"            # frame over MAX_FRAME_BYTES
BAD_VERSION = "bad_version"        # "v" is not PROTOCOL_VERSION
UNKNOWN_COMMAND = "unknown_command"
BAD_ARGS = "bad_args"              # wrong, missing or extra arguments
FORBIDDEN = "forbidden"            # peer not allowed to send mutating commands
REJECTED = "rejected"              # the daemon refused (wrong state, invalid gain, ...)
INTERNAL = "internal"              # a bug: the daemon logged it
BUSY = "busy"                      # no room now (connections, slow work): try again later
TIMEOUT = "timeout"                # slow work ran past its deadline and was abandoned

# name -> (mutating, {arg: (types, required)})
_NUM = (int, float)
COMMANDS: dict[str, tuple[bool, dict[str, tuple[tuple[type, ...], bool]]]] = {
    "status": (False, {}),
    "ping": (False, {}),
    "odometry": (False, {}),  # the few status fields a base controller publishes often
    "start": (True, {"trajectory": ((dict,), True)}),
    "velocity": (True, {"v_mps": (_NUM, True), "w_radps": (_NUM, True),
                        "timeout_s": (_NUM, False)}),
    "stop": (True, {}),
    "estop": (True, {}),
    "reset": (True, {}),
    "clear_errors": (True, {}),
    "gains_get": (False, {}),
    "gains_set": (True, {"values": ((dict,), True)}),
    # Files are named, never pathed: they live in the daemon's state and
    # recordings directories (slipd.safeio.file_in).
    "weights_save": (True, {"name": ((str,), False)}),
    "weights_load": (True, {"name": ((str,), False)}),
    "record_start": (True, {"name": ((str,), False), "seconds": (_NUM, False)}),
    "record_stop": (True, {}),
    "position_fix": (True, {"x_m": (_NUM, True), "y_m": (_NUM, True),
                            "t_s": (_NUM, False), "sigma_m": (_NUM, False)}),
    # An operator's fix, answered with what it did to the pose.
    "fix": (True, {"x_m": (_NUM, True), "y_m": (_NUM, True), "sigma_m": (_NUM, False)}),
    "pose_set": (True, {"x_m": (_NUM, True), "y_m": (_NUM, True),
                        "theta_rad": (_NUM, False)}),
    "relocalise": (True, {}),
}


# Served before anything else, never throttled, never queued behind slow
# work (for peers that may send them): a stop always gets through.
URGENT_COMMANDS = frozenset({"stop", "estop"})
# Run off the server thread (planning, weight files, writing a recording),
# bounded in time; their reply comes later, matched by its id.
SLOW_COMMANDS = frozenset({"start", "weights_save", "weights_load", "record_stop", "fix"})


class ProtocolError(ValueError):
    """A request that cannot be served; ``code`` is one of the codes above."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class Request:
    id: int | None
    cmd: str
    args: dict[str, Any]
    # Slow work only: called by the handler just before the request takes
    # effect; False means the server has already answered "timeout", so the
    # request must change nothing.
    commit: Callable[[], bool] | None = field(default=None, compare=False)

    @property
    def mutating(self) -> bool:
        return COMMANDS[self.cmd][0]


def _builtin(obj: Any) -> Any:
    """msgpack fallback for NumPy scalars and arrays, enums and paths."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if hasattr(obj, "value"):
        return obj.value
    if hasattr(obj, "__fspath__"):
        return str(obj)
    raise TypeError(f"cannot send a {type(obj).__name__} over the control socket")


def pack(obj: Mapping[str, Any]) -> bytes:
    body = msgpack.packb(obj, use_bin_type=True, default=_builtin)
    if len(body) > MAX_FRAME_BYTES:
        raise ProtocolError(TOO_LARGE, f"message of {len(body)} bytes exceeds "
                                       f"{MAX_FRAME_BYTES}")
    return _HEADER.pack(len(body)) + body


def request_frame(cmd: str, args: Mapping[str, Any] | None = None, id: int = 0) -> bytes:
    return pack({"v": PROTOCOL_VERSION, "id": id, "cmd": cmd, "args": dict(args or {})})


def ok_reply(id: int | None, result: Any) -> dict[str, Any]:
    return {"v": PROTOCOL_VERSION, "id": id, "ok": True, "result": result}


def error_reply(id: int | None, code: str, message: str) -> dict[str, Any]:
    return {"v": PROTOCOL_VERSION, "id": id, "ok": False,
            "error": {"code": code, "message": message}}


class FrameReader:
    """Incremental splitter of a byte stream into frames, bounded in size."""

    def __init__(self) -> None:
        self._buf = bytearray()

    @property
    def buffered_bytes(self) -> int:
        """Bytes received and not yet returned as frames."""
        return len(self._buf)

    def feed(self, data: bytes, limit: int | None = None) -> list[bytes]:
        """Append ``data``; return the complete frames, at most ``limit`` of
        them (the rest stay buffered for the next call)."""
        self._buf += data
        frames: list[bytes] = []
        while len(self._buf) >= _HEADER.size and (limit is None or len(frames) < limit):
            (n,) = _HEADER.unpack_from(self._buf)
            if n > MAX_FRAME_BYTES:
                raise ProtocolError(TOO_LARGE, f"frame of {n} bytes exceeds {MAX_FRAME_BYTES}")
            if len(self._buf) < _HEADER.size + n:
                break
            frames.append(bytes(self._buf[_HEADER.size:_HEADER.size + n]))
            del self._buf[:_HEADER.size + n]
        return frames


def parse_request(body: bytes) -> Request:
    """Decode and validate one request body; raises ProtocolError."""
    try:
        msg = msgpack.unpackb(body, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types
        raise ProtocolError(BAD_FRAME, f"not a msgpack message ({type(exc).__name__})") \
            from None
    if not isinstance(msg, dict):
        raise ProtocolError(BAD_FRAME, "a request must be a map")
    rid = msg.get("id")
    if rid is not None and (not isinstance(rid, int) or isinstance(rid, bool)):
        raise ProtocolError(BAD_FRAME, "id must be an integer")
    if msg.get("v") != PROTOCOL_VERSION:
        raise ProtocolError(BAD_VERSION, f"protocol version {msg.get('v')!r} is not supported;"
                                         f" this daemon speaks {PROTOCOL_VERSION}")
    cmd = msg.get("cmd")
    if not isinstance(cmd, str):
        raise ProtocolError(BAD_FRAME, "cmd must be a string")
    if cmd not in COMMANDS:
        raise ProtocolError(UNKNOWN_COMMAND, f"unknown command {cmd!r}; known: "
                                             f"{', '.join(COMMANDS)}")
    args = msg.get("args", {})
    if not isinstance(args, dict):
        raise ProtocolError(BAD_ARGS, "args must be a map")
    schema = COMMANDS[cmd][1]
    extra = set(args) - set(schema)
    if extra:
        raise ProtocolError(BAD_ARGS, f"{cmd}: unknown argument(s) {', '.join(sorted(extra))}")
    for name, (types, required) in schema.items():
        if name not in args:
            if required:
                raise ProtocolError(BAD_ARGS, f"{cmd}: missing argument {name}")
            continue
        v = args[name]
        if isinstance(v, bool) or not isinstance(v, types):
            raise ProtocolError(BAD_ARGS, f"{cmd}: {name} has the wrong type "
                                          f"({type(v).__name__})")
    return Request(rid, cmd, args)
