"""The control socket server: a Unix stream socket, one thread, msgpack frames.

It runs beside the control loop, never in it. Mutating commands are served
only to peers the configuration allows (SO_PEERCRED uid/gid, including the
peer's supplementary groups); status is served to anyone who can connect,
which the socket's mode (0660) and group limit to the service group. A flood
of requests is throttled twice: a token bucket on the request rate, and a
duty-cycle bound on the time the server spends handling requests (it shares
the interpreter with the control loop), so the loop keeps its deadlines.
"""

from __future__ import annotations

import grp
import logging
import os
import selectors
import socket
import stat
import struct
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from slipd.control import protocol as P

log = logging.getLogger("slipd.control")

Handler = Callable[[P.Request], Any]
_PEERCRED = struct.Struct("3i")


class HandlerRejection(Exception):
    """Raised by a handler for a request it refuses (reported as 'rejected')."""


@dataclass(frozen=True)
class PeerCredentials:
    pid: int
    uid: int
    gid: int
    groups: frozenset[int] = field(default_factory=frozenset)


def peer_credentials(sock: socket.socket) -> PeerCredentials:
    raw = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _PEERCRED.size)
    pid, uid, gid = _PEERCRED.unpack(raw)
    groups: set[int] = {gid}
    try:  # supplementary groups of the peer process
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("Groups:"):
                groups.update(int(g) for g in line.split()[1:])
    except (OSError, ValueError):
        pass
    return PeerCredentials(pid, uid, gid, frozenset(groups))


@dataclass(frozen=True)
class AccessPolicy:
    """Who may send mutating commands: root, the daemon's own user, and the
    listed uids and gids."""

    control_uids: frozenset[int] = frozenset()
    control_gids: frozenset[int] = frozenset()

    def may_control(self, peer: PeerCredentials) -> bool:
        return (peer.uid == 0 or peer.uid == os.getuid() or peer.uid in self.control_uids
                or bool(peer.groups & self.control_gids))


def resolve_group(group: str | int | None) -> int | None:
    if group is None or group == "":
        return None
    if isinstance(group, int):
        return group
    try:
        return grp.getgrnam(group).gr_gid
    except KeyError:
        raise ValueError(f"socket group {group!r} does not exist") from None


class _Conn:
    __slots__ = ("sock", "reader", "out", "peer", "closing")

    def __init__(self, sock: socket.socket, peer: PeerCredentials) -> None:
        self.sock = sock
        self.reader = P.FrameReader()
        self.out = bytearray()
        self.peer = peer
        self.closing = False


class ControlServer:
    """Serve `handler` on a Unix socket at `path` until stop()."""

    MAX_CONNECTIONS = 32
    MAX_PENDING_OUT = 1 << 20  # a client that never reads is dropped past this

    def __init__(
        self,
        path: str | os.PathLike[str],
        handler: Handler,
        *,
        mode: int = 0o660,
        group: str | int | None = None,
        policy: AccessPolicy | None = None,
        max_requests_per_s: float = 2000.0,
        max_busy_share: float = 0.1,
    ) -> None:
        self.path = Path(path)
        self.handler = handler
        self.mode = mode
        self.gid = resolve_group(group)
        self.policy = policy or AccessPolicy()
        self.rate = max_requests_per_s
        self._tokens = max_requests_per_s / 10.0
        self._last_refill = time.monotonic()
        # Busy-time bucket [s]: refills at max_busy_share seconds per second.
        self.busy_share = max_busy_share
        self._busy_budget = 0.02
        self._busy_refill = time.monotonic()
        self._sel = selectors.DefaultSelector()
        self._listener: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self.counters = {"requests": 0, "errors": 0, "forbidden": 0, "connections": 0,
                         "throttled_s": 0.0}

    # -- lifecycle ------------------------------------------------------------
    def start(self) -> ControlServer:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._remove_stale()
        ls = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o777 & ~self.mode)
        try:
            ls.bind(str(self.path))
        finally:
            os.umask(old)
        os.chmod(self.path, self.mode)
        if self.gid is not None:
            os.chown(self.path, -1, self.gid)
        ls.listen(16)
        ls.setblocking(False)
        self._listener = ls
        self._sel.register(ls, selectors.EVENT_READ, None)
        self._sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        self._thread = threading.Thread(target=self._serve, name="slipd-control", daemon=True)
        self._thread.start()
        return self

    def _remove_stale(self) -> None:
        try:
            st = os.lstat(self.path)
        except FileNotFoundError:
            return
        if not stat.S_ISSOCK(st.st_mode):
            raise OSError(f"{self.path} exists and is not a socket; refusing to replace it")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(str(self.path))
        except OSError:
            self.path.unlink()  # nobody listens: a leftover of a crash
        else:
            raise OSError(f"another daemon is listening on {self.path}")
        finally:
            probe.close()

    def stop(self) -> None:
        self._stop.set()
        os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for key in list(self._sel.get_map().values()):
            if isinstance(key.data, _Conn):
                key.data.sock.close()
        if self._listener is not None:
            self._listener.close()
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass
        self._sel.close()
        os.close(self._wake_r)
        os.close(self._wake_w)

    def __enter__(self) -> ControlServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- serving ----------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            for key, events in self._sel.select(timeout=0.5):
                if key.data == "wake":
                    os.read(self._wake_r, 64)
                elif key.data is None:
                    self._accept()
                else:
                    conn: _Conn = key.data
                    if events & selectors.EVENT_READ:
                        self._read(conn)
                    if events & selectors.EVENT_WRITE and conn.sock.fileno() != -1:
                        self._flush(conn)

    def _accept(self) -> None:
        assert self._listener is not None
        try:
            sock, _ = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        if len(self._sel.get_map()) - 2 >= self.MAX_CONNECTIONS:
            sock.close()
            return
        sock.setblocking(False)
        conn = _Conn(sock, peer_credentials(sock))
        self.counters["connections"] += 1
        self._sel.register(sock, selectors.EVENT_READ, conn)

    def _close(self, conn: _Conn) -> None:
        try:
            self._sel.unregister(conn.sock)
        except (KeyError, ValueError):
            pass
        conn.sock.close()

    def _read(self, conn: _Conn) -> None:
        try:
            data = conn.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._close(conn)
            return
        if not data:
            self._close(conn)
            return
        try:
            frames = conn.reader.feed(data)
        except P.ProtocolError as exc:
            self.counters["errors"] += 1
            conn.closing = True  # a bad length cannot be skipped: reply, then close
            self._queue(conn, P.error_reply(None, exc.code, str(exc)))
            return
        for body in frames:
            self._throttle()
            t0 = time.monotonic()
            self._queue(conn, self._dispatch(conn.peer, body))
            self._charge(time.monotonic() - t0)

    def _throttle(self) -> None:
        """Token bucket: beyond `rate` requests/s the server sleeps (with the
        GIL released) instead of competing with the control loop."""
        now = time.monotonic()
        self._tokens = min(self.rate / 10.0, self._tokens + (now - self._last_refill) * self.rate)
        self._last_refill = now
        if self._tokens < 1.0:
            wait = (1.0 - self._tokens) / self.rate
            self.counters["throttled_s"] += wait
            time.sleep(wait)
            self._tokens = 1.0
            self._last_refill = time.monotonic()
        self._tokens -= 1.0

    def _charge(self, busy_s: float) -> None:
        """Duty-cycle bound: past max_busy_share of wall time, sleep (GIL
        released) until the budget has refilled."""
        now = time.monotonic()
        self._busy_budget = min(0.02, self._busy_budget
                                + (now - self._busy_refill) * self.busy_share) - busy_s
        self._busy_refill = now
        if self._busy_budget < 0.0:
            wait = -self._busy_budget / self.busy_share
            self.counters["throttled_s"] += wait
            time.sleep(wait)
            self._busy_budget = 0.0
            self._busy_refill = time.monotonic()

    def _dispatch(self, peer: PeerCredentials, body: bytes) -> dict[str, Any]:
        self.counters["requests"] += 1
        rid = None
        try:
            req = P.parse_request(body)
            rid = req.id
            if req.mutating and not self.policy.may_control(peer):
                self.counters["forbidden"] += 1
                return P.error_reply(rid, P.FORBIDDEN,
                                     f"uid {peer.uid} may not send {req.cmd}; allowed: root, "
                                     "the daemon's user and the configured control uids/gids")
            return P.ok_reply(rid, self.handler(req))
        except P.ProtocolError as exc:
            self.counters["errors"] += 1
            return P.error_reply(rid, exc.code, str(exc))
        except HandlerRejection as exc:
            self.counters["errors"] += 1
            return P.error_reply(rid, P.REJECTED, str(exc))
        except Exception as exc:  # a bug in a handler must not kill the server
            log.exception("control request failed")
            self.counters["errors"] += 1
            return P.error_reply(rid, P.INTERNAL, f"{type(exc).__name__}: {exc}")

    def _queue(self, conn: _Conn, reply: Mapping[str, Any]) -> None:
        try:
            conn.out += P.pack(reply)
        except P.ProtocolError as exc:  # the result itself is too large
            conn.out += P.pack(P.error_reply(reply.get("id"), exc.code, str(exc)))
        if len(conn.out) > self.MAX_PENDING_OUT:
            self._close(conn)
            return
        self._flush(conn)

    def _flush(self, conn: _Conn) -> None:
        try:
            n = conn.sock.send(conn.out)
            del conn.out[:n]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._close(conn)
            return
        if conn.out:
            self._sel.modify(conn.sock, selectors.EVENT_READ | selectors.EVENT_WRITE, conn)
        elif conn.closing:
            self._close(conn)
        else:
            self._sel.modify(conn.sock, selectors.EVENT_READ, conn)


def policy_from(uids: Iterable[int | str], gids: Iterable[int | str]) -> AccessPolicy:
    """Control uids/gids from names or numbers."""
    import pwd

    u: set[int] = set()
    for x in uids:
        try:
            u.add(x if isinstance(x, int) else pwd.getpwnam(x).pw_uid)
        except KeyError:
            raise ValueError(f"control user {x!r} does not exist") from None
    g = {resolve_group(x) for x in gids}
    return AccessPolicy(frozenset(u), frozenset(x for x in g if x is not None))
