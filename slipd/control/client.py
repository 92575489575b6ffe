"""A blocking client of the control socket, for slipctl and scripts."""

from __future__ import annotations

import itertools
import os
import socket
import stat
import struct
from collections.abc import Mapping
from typing import Any

from slipd.control import protocol as P

DEFAULT_SOCKET = "/run/slipd/slipd.sock"
SOCKET_ENV = "SLIPD_SOCKET"
USER_SOCKET_NAME = "slipd.sock"  # in the per-user runtime directory (etc/virtual.toml)


def default_socket_path(env: Mapping[str, str] | None = None, uid: int | None = None) -> str:
    """``$SLIPD_SOCKET``, else ``<runtime dir>/slipd.sock`` if it exists (the
    user's own daemon: slipd.config.runtime_dir, what etc/virtual.toml's
    ``${SLIPD_RUNTIME_DIR}/slipd.sock`` names; a private directory, so
    nobody else's socket), else the system daemon's socket."""
    from slipd.config import runtime_dir

    env = os.environ if env is None else env
    if env.get(SOCKET_ENV):
        return env[SOCKET_ENV]
    user = runtime_dir(env, uid) / USER_SOCKET_NAME
    return str(user) if os.path.exists(user) else DEFAULT_SOCKET


def connect_unix(s: socket.socket, path: str, timeout_s: float) -> None:
    """Connect a Unix stream socket, waiting up to ``timeout_s`` for room in
    the listener's backlog. (With a Python timeout the socket is
    non-blocking and a full backlog fails at once with EAGAIN; a blocking
    AF_UNIX connect waits for room, bounded by SO_SNDTIMEO, see unix(7).)
    The socket keeps ``timeout_s`` for what follows."""
    s.settimeout(None)
    sec = int(timeout_s)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO,
                 struct.pack("ll", sec, int((timeout_s - sec) * 1e6)))
    s.connect(path)
    s.settimeout(timeout_s)


def _is_socket(path: str) -> bool:
    try:
        return stat.S_ISSOCK(os.stat(path).st_mode)
    except OSError:
        return False


def _file_kind(path: str) -> str:
    """What ``path`` is, for a message: "a regular file", "a directory", ..."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        return exc.strerror or "not readable"
    for test, name in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a directory"),
                       (stat.S_ISFIFO, "a named pipe"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a socket"


class ControlError(RuntimeError):
    """The daemon answered with an error; `code` is a protocol error code."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class DaemonUnreachable(ConnectionError):
    """No daemon answers on the socket."""


def control_socket_path(path: str | os.PathLike[str]) -> str:
    """The daemon's control socket beside ``path``: ``slipd.sock`` ->
    ``slipd-control.sock`` (only peers that may control can open it; its
    backlog is theirs, so nobody else's connections queue before a stop)."""
    p = os.fspath(path)
    head, tail = os.path.split(p)
    stem, dot, ext = tail.rpartition(".")
    name = f"{stem}-control.{ext}" if dot and stem else f"{tail}-control"
    return os.path.join(head, name)


def stop_socket_path(path: str | os.PathLike[str]) -> str:
    """The daemon's stop socket (datagrams: stop and estop only) beside the
    public socket ``path``: ``slipd.sock`` -> ``slipd-stop.sock``."""
    from slipd.control.server import stop_socket_path as beside_control

    return beside_control(control_socket_path(path))


def send_stop_datagram(path: str | os.PathLike[str], cmd: str,
                       timeout_s: float = 2.0) -> Any:
    """Send ``cmd`` (stop or estop) as one datagram to the stop socket beside
    the public socket ``path`` and return its result: the way through when
    every connection slot is taken. ControlError on an error reply,
    DaemonUnreachable if nothing answers."""
    import msgpack

    if cmd not in P.URGENT_COMMANDS:
        raise ValueError(f"the stop socket takes only stop and estop, not {cmd!r}")
    target = stop_socket_path(path)
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        # An abstract address of our own (Linux autobind), for the reply;
        # SO_PASSCRED makes the kernel attach our credentials.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
        s.bind("")
        s.settimeout(timeout_s)
        try:
            s.sendto(P.request_frame(cmd, {}, 1), target)
            data = s.recv(P.MAX_FRAME_BYTES + 4)
        except TimeoutError:
            raise DaemonUnreachable(f"slipd did not answer {cmd} on {target} within "
                                    f"{timeout_s:g} s") from None
        except OSError as exc:
            raise DaemonUnreachable(f"cannot send {cmd} to {target}: {exc.strerror}") from None
    finally:
        s.close()
    frames = P.FrameReader().feed(data)
    reply = msgpack.unpackb(frames[0], raw=False) if frames else {}
    if not isinstance(reply, dict) or not reply.get("ok"):
        err = (reply.get("error") if isinstance(reply, dict) else None) or {}
        raise ControlError(str(err.get("code", P.INTERNAL)), str(err.get("message", "")))
    return reply.get("result")


class ControlClient:
    """``control=True``: use the control socket when this user may open it,
    the public one otherwise (what slipctl does for mutating commands)."""

    def __init__(self, path: str | None = None, timeout_s: float = 5.0,
                 control: bool = False) -> None:
        self.path = path or default_socket_path()
        self.public_path = self.path
        self.timeout_s = timeout_s
        self.control = control
        self._sock: socket.socket | None = None
        self._reader = P.FrameReader()
        self._ids = itertools.count(1)

    def connect(self) -> ControlClient:
        if self.control:
            cpath = control_socket_path(self.public_path)
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                connect_unix(s, cpath, self.timeout_s)
            except OSError:
                s.close()  # not there, not ours, or not listening: the public socket
            else:
                self.path = cpath
                self._sock = s
                return self
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            connect_unix(s, self.path, self.timeout_s)
        except FileNotFoundError:
            s.close()
            raise DaemonUnreachable(f"no slipd socket at {self.path} (is the daemon running? "
                                    f"--socket or ${SOCKET_ENV} point elsewhere)") from None
        except PermissionError:
            s.close()
            raise DaemonUnreachable(f"permission denied on {self.path} (join the slipd "
                                    "group)") from None
        except BlockingIOError:
            s.close()
            raise DaemonUnreachable(f"slipd at {self.path} accepts no connection within "
                                    f"{self.timeout_s:g} s (its backlog is full: is slipd "
                                    "running, and not stuck?)") from None
        except ConnectionRefusedError:
            s.close()
            if not _is_socket(self.path):
                raise DaemonUnreachable(f"{self.path} is not a socket ({_file_kind(self.path)}): "
                                        f"--socket or ${SOCKET_ENV} point elsewhere") from None
            raise DaemonUnreachable(f"nothing listens on {self.path}: a stale socket "
                                    "(is slipd running?)") from None
        except OSError as exc:
            s.close()
            raise DaemonUnreachable(f"cannot connect to {self.path}: {exc.strerror}") from None
        self._sock = s
        return self

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> ControlClient:
        return self.connect() if self._sock is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def call(self, cmd: str, **args: Any) -> Any:
        """Send one request and return its result; ControlError on an error reply."""
        if self._sock is None:
            self.connect()
        assert self._sock is not None
        rid = next(self._ids)
        try:
            try:
                self._sock.sendall(P.request_frame(cmd, args, rid))
            except (BrokenPipeError, ConnectionResetError):
                pass  # refused before we sent: its one-line reason waits to be read
            reply = self._receive(rid)
        except TimeoutError:
            raise DaemonUnreachable(f"slipd did not answer {cmd!r} within "
                                    f"{self.timeout_s:g} s") from None
        except OSError as exc:
            raise DaemonUnreachable(f"connection to {self.path} failed: {exc}") from None
        if not reply.get("ok"):
            err = reply.get("error") or {}
            raise ControlError(str(err.get("code", P.INTERNAL)), str(err.get("message", "")))
        return reply.get("result")

    def _receive(self, rid: int) -> dict[str, Any]:
        """The reply to request ``rid`` (or an id-less one: the server
        refusing the connection); replies to earlier requests that arrive
        late (slow work) are skipped."""
        import msgpack

        assert self._sock is not None
        while True:
            data = self._sock.recv(65536)
            if not data:
                raise DaemonUnreachable("slipd closed the connection")
            for body in self._reader.feed(data):
                reply = msgpack.unpackb(body, raw=False)
                if not isinstance(reply, dict):
                    continue
                if reply.get("id") in (rid, None):
                    return reply
