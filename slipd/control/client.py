"""A blocking client of the control socket, for slipctl and scripts."""

from __future__ import annotations

import itertools
import os
import socket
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


class ControlError(RuntimeError):
    """The daemon answered with an error; `code` is a protocol error code."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class DaemonUnreachable(ConnectionError):
    """No daemon answers on the socket."""


class ControlClient:
    def __init__(self, path: str | None = None, timeout_s: float = 5.0) -> None:
        self.path = path or default_socket_path()
        self.timeout_s = timeout_s
        self._sock: socket.socket | None = None
        self._reader = P.FrameReader()
        self._ids = itertools.count(1)

    def connect(self) -> ControlClient:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(self.timeout_s)
        try:
            s.connect(self.path)
        except FileNotFoundError:
            s.close()
            raise DaemonUnreachable(f"no slipd socket at {self.path} (is the daemon running? "
                                    f"--socket or ${SOCKET_ENV} point elsewhere)") from None
        except PermissionError:
            s.close()
            raise DaemonUnreachable(f"permission denied on {self.path} (join the slipd "
                                    "group)") from None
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
            self._sock.sendall(P.request_frame(cmd, args, rid))
            reply = self._receive()
        except TimeoutError:
            raise DaemonUnreachable(f"slipd did not answer {cmd!r} within "
                                    f"{self.timeout_s:g} s") from None
        except OSError as exc:
            raise DaemonUnreachable(f"connection to {self.path} failed: {exc}") from None
        if not reply.get("ok"):
            err = reply.get("error") or {}
            raise ControlError(str(err.get("code", P.INTERNAL)), str(err.get("message", "")))
        return reply.get("result")

    def _receive(self) -> dict[str, Any]:
        import msgpack

        assert self._sock is not None
        while True:
            data = self._sock.recv(65536)
            if not data:
                raise DaemonUnreachable("slipd closed the connection")
            frames = self._reader.feed(data)
            if frames:
                return msgpack.unpackb(frames[0], raw=False)
