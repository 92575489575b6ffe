"""The control socket server: a Unix stream socket, msgpack frames, one
thread that never sleeps while it has work and never waits for slow work.

Who may do what: mutating commands are served only to peers the
configuration allows (SO_PEERCRED uid and gid, SO_PEERGROUPS supplementary
groups, both as the kernel recorded them at connect time:
slipd.control.credentials); status to anyone who can connect, which the
socket's mode (0660) and group limit to the service group.

Why a stop always gets through:

- connection slots: the public socket's table (``max_connections``) and
  the control socket's (``max_control_connections``) are separate, so no
  connection on the public socket takes a slot of the control socket; of
  the public table ``reserved_control_connections`` are kept for peers that
  may control; every uid, control users too, holds at most
  ``max_connections_per_uid`` on each socket; a refused connection gets a
  one-line "busy" reply and is closed at once, so the listen backlog never
  fills;
- a stop or an estop that finds no slot still gets through: the stop
  socket beside the control socket (``slipd-stop.sock``, a datagram
  socket with the control socket's mode and group) takes one request
  frame per datagram, stop and estop only, and holds no connection that
  anyone could fill; the sender's uid and gid come from the kernel
  (SCM_CREDENTIALS); slipctl stop/estop fall back to it when the stream
  sockets refuse them;
- idle connections are closed after ``idle_timeout_s``, a partial frame
  after ``read_timeout_s``, a client that does not read its replies past
  ``MAX_PENDING_OUT`` bytes;
- stop and estop from a peer that may control are parsed as soon as they
  arrive and served before anything else: never throttled, never queued;
- everything else is rate-limited per uid (a token bucket each: one peer's
  flood spends only its own tokens) and duty-cycle-limited (the server
  shares the interpreter with the control loop), with one busy-time budget
  for peers that may control and another for the rest, by deferring:
  requests wait in their connection's bounded inbox and the socket is not
  read while it is full, so a flood costs its sender, not the server; the
  thread never sleeps with work it has read;
- slow requests (slipd.control.protocol.SLOW_COMMANDS: planning, weight
  files, writing a recording) run on a worker thread
  (slipd.control.worker) with a deadline; their reply comes later.

Replies carry the request's id; a slow request's reply may come after
replies to requests sent after it on the same connection.
"""

from __future__ import annotations

import collections
import dataclasses
import errno
import grp
import itertools
import logging
import os
import selectors
import socket
import stat
import struct
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slipd.control import protocol as P
from slipd.control.credentials import PeerCredentials, peer_credentials
from slipd.control.worker import Job, SlowWorker

log = logging.getLogger("slipd.control")

Handler = Callable[[P.Request], Any]


class HandlerRejection(Exception):
    """Raised by a handler for a request it refuses (reported as 'rejected')."""


@dataclass(frozen=True)
class AccessPolicy:
    """Who may send mutating commands: root, the daemon's own user, and the
    listed uids and gids."""

    control_uids: frozenset[int] = frozenset()
    control_gids: frozenset[int] = frozenset()

    def may_control(self, peer: PeerCredentials) -> bool:
        return (peer.uid == 0 or peer.uid == os.getuid() or peer.uid in self.control_uids
                or bool(peer.groups & self.control_gids))


@dataclass(frozen=True)
class ServerLimits:
    """Connection and time limits of the control socket (socket.* in the
    configuration)."""

    max_connections: int = 64
    reserved_control_connections: int = 8
    max_connections_per_uid: int = 16
    idle_timeout_s: float = 60.0
    read_timeout_s: float = 5.0
    slow_timeout_s: float = 4.0  # below slipctl's 5 s default timeout
    max_control_connections: int = 16

    def __post_init__(self) -> None:
        if not 0 <= self.reserved_control_connections < self.max_connections:
            raise ValueError("reserved_control_connections must be below max_connections")
        if self.max_control_connections < 1 or self.max_connections_per_uid < 1:
            raise ValueError("max_control_connections and max_connections_per_uid must be >= 1")
        for name in ("idle_timeout_s", "read_timeout_s", "slow_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")


def resolve_group(group: str | int | None) -> int | None:
    if group is None or group == "":
        return None
    if isinstance(group, int):
        return group
    try:
        return grp.getgrnam(group).gr_gid
    except KeyError:
        raise ValueError(f"socket group {group!r} does not exist") from None


def stop_socket_path(control_path: str | os.PathLike[str]) -> str:
    """The stop socket (datagrams, stop and estop only) beside the control
    socket: ``slipd-control.sock`` -> ``slipd-stop.sock``."""
    p = os.fspath(control_path)
    head, tail = os.path.split(p)
    return os.path.join(head, tail.replace("-control", "-stop", 1) if "-control" in tail
                        else f"{tail}-stop")


class _Bucket:
    """A token bucket: ``rate`` per second, at most a tenth of a second's
    worth banked."""

    __slots__ = ("tokens", "last_s")

    def __init__(self, rate: float, now: float) -> None:
        self.tokens = rate / 10.0
        self.last_s = now


class _Conn:
    __slots__ = ("key", "sock", "reader", "out", "peer", "control", "inbox", "closing",
                 "last_active_s", "partial_since_s", "events", "via_control")

    def __init__(self, key: int, sock: socket.socket, peer: PeerCredentials, control: bool,
                 now: float, via_control: bool = False) -> None:
        self.key = key
        self.via_control = via_control
        self.sock = sock
        self.reader = P.FrameReader()
        self.out = bytearray()
        self.peer = peer
        self.control = control
        # Parsed requests (or the ProtocolError a frame gave) awaiting service.
        self.inbox: collections.deque[P.Request | P.ProtocolError] = collections.deque()
        self.closing = False
        self.last_active_s = now
        self.partial_since_s: float | None = None
        self.events = 0


class ControlServer:
    """Serve `handler` on a Unix socket at `path` until stop()."""

    MAX_PENDING_OUT = 1 << 20   # a client that never reads is dropped past this
    MAX_INBOX = 64              # parsed requests per connection before it is not read
    MAX_BUFFERED_IN = 1 << 16   # unparsed bytes per connection before it is not read
    OUT_HIGH_WATER = 1 << 16    # stop reading a client that does not read its replies
    PER_CONN_BATCH = 8          # requests served per connection per round (fairness)
    ACCEPT_BATCH = 128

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
        limits: ServerLimits | None = None,
        control_path: str | os.PathLike[str] | None = None,
        control_mode: int = 0o600,
        control_group: str | int | None = None,
        switch_interval_s: float | None = 0.0005,
        realtime_priority: int = 0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(path)
        # The control socket: only peers that may control can open it (its
        # mode and group) and only they are served on it; its backlog is
        # theirs, so a connect storm on the public socket never queues in
        # front of a stop.
        self.control_path = Path(control_path) if control_path is not None else None
        self.control_mode = control_mode
        self.control_gid = resolve_group(control_group)
        self.switch_interval_s = switch_interval_s
        self._old_switch_interval: float | None = None
        # SCHED_FIFO for the serving thread (0: the normal class); what the
        # kernel refused, if anything, once the thread runs
        self.realtime_priority = realtime_priority
        self.realtime_denied: str | None = None
        self.handler = handler
        self.mode = mode
        self.gid = resolve_group(group)
        self.policy = policy or AccessPolicy()
        self.limits = limits or ServerLimits()
        self._clock = clock
        self.rate = max_requests_per_s
        self._buckets: dict[int, _Bucket] = {}  # per uid
        # Busy-time buckets [s], one for peers that may control and one for
        # the rest: each refills at max_busy_share seconds per second.
        self.busy_share = max_busy_share
        self._busy_budget = {True: 0.02, False: 0.02}
        self._busy_refill = {True: clock(), False: clock()}
        self._sel = selectors.DefaultSelector()
        self._listener: socket.socket | None = None
        self._control_listener: socket.socket | None = None
        self._stop_sock: socket.socket | None = None
        self.stop_path = (Path(stop_socket_path(self.control_path))
                          if self.control_path is not None else None)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_w, False)
        self._conns: dict[int, _Conn] = {}
        # connections per (uid, via the control socket)
        self._per_uid: collections.Counter[tuple[int, bool]] = collections.Counter()
        self._keys = itertools.count(1)
        self._jobs: dict[int, Job] = {}  # id(job) -> job awaiting its reply
        self._worker = SlowWorker(self._run_job, self._wake)
        self._next_sweep_s = 0.0
        self.counters: dict[str, float] = {
            "requests": 0, "errors": 0, "forbidden": 0, "connections": 0, "refused": 0,
            "idle_closed": 0, "read_timeouts": 0, "slow_jobs": 0, "slow_timeouts": 0,
            "urgent": 0, "deferred_s": 0.0, "stop_datagrams": 0, "stop_datagrams_refused": 0}

    # -- lifecycle ------------------------------------------------------------
    def start(self) -> ControlServer:
        self._listener = self._listen(self.path, self.mode, self.gid)
        self._sel.register(self._listener, selectors.EVENT_READ, "public")
        if self.control_path is not None:
            self._control_listener = self._listen(self.control_path, self.control_mode,
                                                  self.control_gid)
            self._sel.register(self._control_listener, selectors.EVENT_READ, "control")
            assert self.stop_path is not None
            self._stop_sock = self._bind_datagram(self.stop_path, self.control_mode,
                                                  self.control_gid)
            self._sel.register(self._stop_sock, selectors.EVENT_READ, "stop")
        self._sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        if self.switch_interval_s is not None:
            # The server thread gives the interpreter up at every system call;
            # a CPU-bound thread (planning) then holds it for up to the switch
            # interval before the server gets it back. 5 ms (Python's default)
            # times the calls of one request is too long for a stop.
            import sys

            self._old_switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(min(self.switch_interval_s, self._old_switch_interval))
        self._worker.start()
        self._thread = threading.Thread(target=self._serve, name="slipd-control", daemon=True)
        self._thread.start()
        return self

    @staticmethod
    def _listen(path: Path, mode: int, gid: int | None) -> socket.socket:
        path.parent.mkdir(parents=True, exist_ok=True)
        ControlServer._remove_stale(path)
        ls = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o777 & ~mode)
        try:
            ls.bind(str(path))
        finally:
            os.umask(old)
        os.chmod(path, mode)
        if gid is not None:
            os.chown(path, -1, gid)
        ls.listen(128)
        ls.setblocking(False)
        return ls

    @staticmethod
    def _bind_datagram(path: Path, mode: int, gid: int | None) -> socket.socket:
        path.parent.mkdir(parents=True, exist_ok=True)
        ControlServer._remove_stale(path, socket.SOCK_DGRAM)
        ds = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        old = os.umask(0o777 & ~mode)
        try:
            ds.bind(str(path))
        finally:
            os.umask(old)
        os.chmod(path, mode)
        if gid is not None:
            os.chown(path, -1, gid)
        ds.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
        ds.setblocking(False)
        return ds

    @staticmethod
    def _remove_stale(path: Path, kind: int = socket.SOCK_STREAM) -> None:
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            return
        if not stat.S_ISSOCK(st.st_mode):
            raise OSError(f"{path} exists and is not a socket; refusing to replace it")
        probe = socket.socket(socket.AF_UNIX, kind)
        try:
            probe.connect(str(path))
        except OSError:
            path.unlink()  # nobody listens: a leftover of a crash
        else:
            raise OSError(f"another daemon is listening on {path}")
        finally:
            probe.close()

    def stop(self) -> None:
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._worker.stop()
        for conn in list(self._conns.values()):
            conn.sock.close()
        self._conns.clear()
        for ls, path in ((self._listener, self.path),
                         (self._control_listener, self.control_path),
                         (self._stop_sock, self.stop_path)):
            if ls is not None and path is not None:
                ls.close()
                try:
                    path.unlink()
                except FileNotFoundError:
                    pass
        if self._old_switch_interval is not None:
            import sys

            sys.setswitchinterval(self._old_switch_interval)
        self._sel.close()
        os.close(self._wake_r)
        os.close(self._wake_w)

    def __enter__(self) -> ControlServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b"x")
        except (BlockingIOError, OSError):
            pass  # a wake-up is already pending (or the server is gone)

    @property
    def connection_count(self) -> int:
        return len(self._conns)

    # -- the loop ----------------------------------------------------------------
    ROUND_BUDGET_S = 0.003  # public work per round before control gets another look

    def _priority(self, data: Any) -> bool:
        return data in ("wake", "control", "stop") or (isinstance(data, _Conn) and data.control)

    def _serve(self) -> None:
        if self.realtime_priority > 0:
            # A request holds the interpreter lock while it is served; in the
            # normal class the kernel may preempt this thread for any other
            # process meanwhile, and the real-time loop then waits for the
            # lock until this thread runs again. At SCHED_FIFO (below the
            # loop) it finishes what it holds; the busy-share budget bounds
            # what it takes.
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO,
                                      os.sched_param(self.realtime_priority))
            except OSError as exc:
                self.realtime_denied = (f"SCHED_FIFO priority {self.realtime_priority} "
                                        f"({exc.strerror or exc})")
                log.warning("control socket: %s not granted; serving in the normal class",
                            self.realtime_denied)
        timeout: float | None = 0.5
        while not self._stop.is_set():
            ready = self._sel.select(timeout=timeout)
            # Control first; public work only within the round's budget (the
            # selector is level-triggered: what is left is reported again).
            ready.sort(key=lambda kv: not self._priority(kv[0].data))
            t_end = self._clock() + self.ROUND_BUDGET_S
            more = False
            for key, events in ready:
                data = key.data
                if not self._priority(data) and self._clock() > t_end:
                    more = True
                    break
                if data == "wake":
                    try:
                        os.read(self._wake_r, 4096)
                    except BlockingIOError:
                        pass
                elif data == "stop":
                    self._serve_stop_datagrams()
                elif data in ("public", "control"):
                    more |= self._accept(data == "control", t_end)
                elif data.key in self._conns:
                    if events & selectors.EVENT_WRITE:
                        self._flush(data)
                    if events & selectors.EVENT_READ and data.key in self._conns:
                        self._read(data)
                if self._priority(data):
                    self._serve_urgent()
            now = self._clock()
            self._collect_jobs(now)
            self._serve_urgent()
            wait = self._serve_inboxes(t_end)
            if now >= self._next_sweep_s:
                self._next_sweep_s = now + 0.1
                self._sweep(now)
            timeout = 0.0 if more or wait == 0.0 else 0.1 if wait is None else min(wait, 0.1)
            for conn in list(self._conns.values()):
                self._update_interest(conn)

    # -- connections ---------------------------------------------------------------
    def _admit(self, peer: PeerCredentials, control: bool, via_control: bool) -> str | None:
        """None if the peer may have one more connection on that socket,
        else why not. The two sockets have tables of their own."""
        lim = self.limits
        if self._per_uid[(peer.uid, via_control)] >= lim.max_connections_per_uid:
            return (f"uid {peer.uid} already has {lim.max_connections_per_uid} connections "
                    f"on this socket (socket.max_connections_per_uid)")
        if via_control:
            held = sum(1 for c in self._conns.values() if c.via_control)
            if held >= lim.max_control_connections:
                return (f"control socket table full ({lim.max_control_connections}); "
                        "stop and estop still get through the stop socket")
            return None
        public = [c for c in self._conns.values() if not c.via_control]
        if len(public) >= lim.max_connections:
            return f"connection table full ({lim.max_connections})"
        if control:
            return None
        others = sum(1 for c in public if not c.control)
        if others >= lim.max_connections - lim.reserved_control_connections:
            return (f"connection table full for status-only peers "
                    f"({lim.max_connections - lim.reserved_control_connections}; "
                    f"{lim.reserved_control_connections} kept for control)")
        return None

    def _accept(self, via_control: bool, t_end: float) -> bool:
        """Accept what waits on one listener (the public one within the
        round's budget); True if the budget ran out first."""
        ls = self._control_listener if via_control else self._listener
        assert ls is not None
        for _ in range(self.ACCEPT_BATCH):
            if not via_control and self._clock() > t_end:
                return True
            try:
                sock, _ = ls.accept()
            except (BlockingIOError, InterruptedError):
                return False
            except OSError as exc:  # EMFILE and friends: try again next round
                if exc.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM):
                    log.warning("control socket: cannot accept: %s", exc.strerror)
                    return False
                raise
            sock.setblocking(False)
            try:
                peer = peer_credentials(sock)
            except OSError:
                sock.close()
                continue
            control = self.policy.may_control(peer)
            why = self._admit(peer, control, via_control)
            if via_control and not control:
                why = f"uid {peer.uid} may not use the control socket"
            if why is not None:
                self.counters["refused"] += 1
                try:  # one best-effort line, then close: never block on it
                    sock.send(P.pack(P.error_reply(None, P.BUSY, f"slipd is busy: {why}")))
                except OSError:
                    pass
                sock.close()
                continue
            conn = _Conn(next(self._keys), sock, peer, control, self._clock(), via_control)
            self._conns[conn.key] = conn
            self._per_uid[(peer.uid, via_control)] += 1
            self.counters["connections"] += 1
            self._update_interest(conn)
            if via_control:
                # slipctl sends its request right after connecting: it is
                # usually here already, so serve it now, not a round later.
                self._read(conn)
                self._serve_urgent()
        return not via_control

    def _close(self, conn: _Conn) -> None:
        if self._conns.pop(conn.key, None) is None:
            return
        slot = (conn.peer.uid, conn.via_control)
        self._per_uid[slot] -= 1
        if self._per_uid[slot] <= 0:
            del self._per_uid[slot]
            if not any(u == conn.peer.uid for u, _ in self._per_uid):
                self._buckets.pop(conn.peer.uid, None)
        if conn.events:
            try:
                self._sel.unregister(conn.sock)
            except (KeyError, ValueError):
                pass
        conn.sock.close()

    def _update_interest(self, conn: _Conn) -> None:
        """Read only while the connection's buffers have room (backpressure);
        write while replies wait."""
        if conn.key not in self._conns:
            return
        want = 0
        if (not conn.closing and len(conn.inbox) < self.MAX_INBOX
                and conn.reader.buffered_bytes < self.MAX_BUFFERED_IN
                and len(conn.out) < self.OUT_HIGH_WATER):
            want |= selectors.EVENT_READ
        if conn.out:
            want |= selectors.EVENT_WRITE
        if want == conn.events:
            return
        if conn.events and want:
            self._sel.modify(conn.sock, want, conn)
        elif want:
            self._sel.register(conn.sock, want, conn)
        else:
            self._sel.unregister(conn.sock)
        conn.events = want

    def _sweep(self, now: float) -> None:
        """Idle connections, partial frames and late slow work."""
        lim = self.limits
        for conn in list(self._conns.values()):
            waiting = any(j.owner == conn.key for j in self._jobs.values())
            if conn.partial_since_s is not None and \
                    now - conn.partial_since_s > lim.read_timeout_s:
                self.counters["read_timeouts"] += 1
                self._close(conn)
            elif not conn.inbox and not conn.out and not waiting and \
                    now - conn.last_active_s > lim.idle_timeout_s:
                self.counters["idle_closed"] += 1
                self._close(conn)
        for jid, job in list(self._jobs.items()):
            if now >= job.deadline_s and job.expire():
                del self._jobs[jid]
                self.counters["slow_timeouts"] += 1
                req: P.Request = job.payload
                conn = self._conns.get(job.owner)
                if conn is not None:
                    self._queue(conn, P.error_reply(
                        req.id, P.TIMEOUT, f"{req.cmd} did not finish within "
                        f"{lim.slow_timeout_s:g} s (socket.slow_timeout_s); it changed nothing"))

    # -- reading -------------------------------------------------------------------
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
        self._parse(conn, data)

    def _parse(self, conn: _Conn, data: bytes = b"") -> None:
        """Split what arrived into requests, up to the inbox's room; stop and
        estop from a control peer jump the queue."""
        now = self._clock()
        room = self.MAX_INBOX - len(conn.inbox)
        try:
            frames = conn.reader.feed(data, limit=max(0, room))
        except P.ProtocolError as exc:
            self.counters["errors"] += 1
            conn.closing = True  # a bad length cannot be skipped: reply, then close
            self._queue(conn, P.error_reply(None, exc.code, str(exc)))
            return
        for body in frames:
            try:
                conn.inbox.append(P.parse_request(body))
            except P.ProtocolError as exc:
                conn.inbox.append(exc)
        if frames:
            conn.last_active_s = now
        conn.partial_since_s = (None if conn.reader.buffered_bytes == 0 else
                                conn.partial_since_s if conn.partial_since_s is not None
                                and not frames else now)

    # -- serving -----------------------------------------------------------------------
    def _serve_urgent(self) -> None:
        for conn in list(self._conns.values()):
            if not conn.control or not conn.inbox:
                continue
            keep: collections.deque[P.Request | P.ProtocolError] = collections.deque()
            for item in conn.inbox:
                if isinstance(item, P.Request) and item.cmd in P.URGENT_COMMANDS:
                    self.counters["urgent"] += 1
                    self._queue(conn, self._call(conn, item))
                else:
                    keep.append(item)
            conn.inbox = keep

    def _serve_inboxes(self, t_end: float) -> float | None:
        """Round-robin over the inboxes, control peers' first, each within
        its uid's rate, its class's duty cycle and the round's time. Returns
        the seconds until a budget allows more (0: the round's time ran
        out), if work is left; None otherwise."""
        wait_min: float | None = None
        deferred: set[int] = set()
        while True:
            served = False
            conns = sorted(self._conns.values(), key=lambda c: not c.control)
            for conn in conns:
                if conn.key in deferred:
                    continue
                for _ in range(self.PER_CONN_BATCH):
                    if not conn.inbox or conn.key not in self._conns:
                        break
                    if self._clock() > t_end:
                        return 0.0
                    wait = self._budget_wait(conn)
                    if wait > 0:  # this peer waits; the others go on
                        self.counters["deferred_s"] += wait
                        deferred.add(conn.key)
                        wait_min = wait if wait_min is None else min(wait_min, wait)
                        break
                    item = conn.inbox.popleft()
                    t0 = self._clock()
                    self._serve_one(conn, item)
                    self._charge(conn, self._clock() - t0)
                    served = True
                if conn.key in self._conns and conn.reader.buffered_bytes and \
                        len(conn.inbox) < self.MAX_INBOX:
                    self._parse(conn)  # frames that were held back for lack of room
            if not served:
                return wait_min

    def _budget_wait(self, conn: _Conn) -> float:
        """0 if a request of ``conn`` may be served now (and its token is
        taken), else the seconds until one may: its uid's token bucket and
        its class's (control or not) busy-time budget."""
        now = self._clock()
        b = self._buckets.get(conn.peer.uid)
        if b is None:
            b = self._buckets[conn.peer.uid] = _Bucket(self.rate, now)
        b.tokens = min(self.rate / 10.0, b.tokens + (now - b.last_s) * self.rate)
        b.last_s = now
        cls = conn.control
        self._busy_budget[cls] = min(0.02, self._busy_budget[cls]
                                     + (now - self._busy_refill[cls]) * self.busy_share)
        self._busy_refill[cls] = now
        wait = 0.0
        if b.tokens < 1.0:
            wait = (1.0 - b.tokens) / self.rate
        if self._busy_budget[cls] < 0.0:
            wait = max(wait, -self._busy_budget[cls] / self.busy_share)
        if wait <= 0.0:
            b.tokens -= 1.0
        return wait

    def _charge(self, conn: _Conn, busy_s: float) -> None:
        self._busy_budget[conn.control] -= busy_s

    # -- the stop socket ---------------------------------------------------------------
    STOP_DATAGRAM_BATCH = 64

    def _serve_stop_datagrams(self) -> None:
        """Stop and estop, one request frame per datagram, from peers that may
        control; the reply goes back to the sender if it has an address."""
        ds = self._stop_sock
        assert ds is not None
        cred_size = socket.CMSG_SPACE(struct.calcsize("3i"))
        for _ in range(self.STOP_DATAGRAM_BATCH):
            try:
                data, anc, _flags, addr = ds.recvmsg(P.MAX_FRAME_BYTES + 4, cred_size)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            peer = None
            for level, kind, cdata in anc:
                if level == socket.SOL_SOCKET and kind == socket.SCM_CREDENTIALS:
                    pid, uid, gid = struct.unpack("3i", cdata[:struct.calcsize("3i")])
                    peer = PeerCredentials(pid, uid, gid, frozenset({gid}))
            reply = self._stop_datagram_reply(peer, data)
            if addr:
                try:
                    ds.sendto(P.pack(reply), addr)
                except OSError:
                    pass  # the sender is gone or not reading: the stop was done

    def _stop_datagram_reply(self, peer: PeerCredentials | None,
                             data: bytes) -> dict[str, Any]:
        why = None
        req = None
        try:
            frames = P.FrameReader().feed(data)
            if len(frames) != 1:
                raise P.ProtocolError(P.BAD_FRAME, "one request frame per datagram")
            req = P.parse_request(frames[0])
        except P.ProtocolError as exc:
            why = (exc.code, str(exc))
        if why is None and peer is None:
            why = (P.FORBIDDEN, "no credentials came with the datagram")
        if why is None and req is not None and req.cmd not in P.URGENT_COMMANDS:
            why = (P.FORBIDDEN, f"the stop socket takes only "
                   f"{', '.join(sorted(P.URGENT_COMMANDS))}, not {req.cmd}")
        if why is None and peer is not None and not self._may_stop(peer):
            why = (P.FORBIDDEN, f"uid {peer.uid} may not send stop or estop")
        if why is not None or req is None:
            self.counters["stop_datagrams_refused"] += 1
            code, message = why or (P.BAD_FRAME, "no request")
            return P.error_reply(req.id if req is not None else None, code, message)
        self.counters["stop_datagrams"] += 1
        self.counters["urgent"] += 1
        return self._call(None, req)

    def _may_stop(self, peer: PeerCredentials) -> bool:
        """Datagrams carry the sender's uid and primary gid, not its other
        groups: a peer that may control by uid or primary gid may stop, and
        when the stop socket's group is set (socket.control_group), the
        kernel let only that group's members write it at all."""
        return self.policy.may_control(peer) or self.control_gid is not None

    def _serve_one(self, conn: _Conn, item: P.Request | P.ProtocolError) -> None:
        if isinstance(item, P.ProtocolError):
            self.counters["requests"] += 1
            self.counters["errors"] += 1
            self._queue(conn, P.error_reply(None, item.code, str(item)))
            return
        if item.cmd in P.SLOW_COMMANDS and conn.control:
            self.counters["requests"] += 1
            job = Job(conn.key, item, self._clock() + self.limits.slow_timeout_s)
            if not self._worker.submit(job):
                self.counters["errors"] += 1
                self._queue(conn, P.error_reply(item.id, P.BUSY,
                                                f"{item.cmd}: other slow requests are "
                                                "running; try again"))
                return
            self.counters["slow_jobs"] += 1
            self._jobs[id(job)] = job
            return
        self._queue(conn, self._call(conn, item))

    def _run_job(self, job: Job) -> dict[str, Any]:
        """In the worker thread."""
        return self._call(None, dataclasses.replace(job.payload, commit=job.commit))

    def _collect_jobs(self, now: float) -> None:
        done = self._worker.done
        while done:
            job = done.popleft()
            self._jobs.pop(id(job), None)
            conn = self._conns.get(job.owner)
            if conn is not None:
                conn.last_active_s = now
                self._queue(conn, job.reply)

    def _call(self, conn: _Conn | None, req: P.Request) -> dict[str, Any]:
        """Authorise (by ``conn``'s peer; None: already authorised) and run
        one request; always a reply, never an exception."""
        if conn is not None:
            self.counters["requests"] += 1
            if req.mutating and not conn.control:
                self.counters["forbidden"] += 1
                return P.error_reply(req.id, P.FORBIDDEN,
                                     f"uid {conn.peer.uid} may not send {req.cmd}; allowed: "
                                     "root, the daemon's user and the configured control "
                                     "uids/gids")
        try:
            return P.ok_reply(req.id, self.handler(req))
        except P.ProtocolError as exc:
            self.counters["errors"] += 1
            return P.error_reply(req.id, exc.code, str(exc))
        except HandlerRejection as exc:
            self.counters["errors"] += 1
            return P.error_reply(req.id, P.REJECTED, str(exc))
        except Exception as exc:  # a bug in a handler must not kill the server
            log.exception("control request failed")
            self.counters["errors"] += 1
            return P.error_reply(req.id, P.INTERNAL, f"{type(exc).__name__}: {exc}")

    # -- writing -----------------------------------------------------------------------
    def _queue(self, conn: _Conn, reply: Mapping[str, Any]) -> None:
        if conn.key not in self._conns:
            return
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
        if not conn.out and conn.closing:
            self._close(conn)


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


__all__ = ["AccessPolicy", "ControlServer", "HandlerRejection", "PeerCredentials",
           "ServerLimits", "peer_credentials", "policy_from", "resolve_group",
           "stop_socket_path"]
