"""The control server's limits against a fake handler: per-uid and reserved
connection slots, idle and read timeouts, the control socket, slow work off
the server thread with a deadline that makes late work change nothing, and
credentials from SO_PEERCRED / SO_PEERGROUPS."""

from __future__ import annotations

import os
import socket
import tempfile
import threading
import time
from pathlib import Path

import msgpack
import pytest
from polling import wait_until

from slipd.control import protocol as P
from slipd.control.client import ControlClient, ControlError, control_socket_path
from slipd.control.credentials import peer_credentials
from slipd.control.server import ControlServer, ServerLimits


class Slow:
    """Fast for everything but start, which blocks until released; start
    commits like the supervisor does, just before it takes effect."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.took_effect: list[int | None] = []

    def __call__(self, req: P.Request) -> dict:
        if req.cmd == "start":
            self.release.wait(10)
            if req.commit is not None and not req.commit():
                raise P.ProtocolError(P.REJECTED, "late; changed nothing")
            self.took_effect.append(req.id)
        return {"cmd": req.cmd}


def _read_one(s: socket.socket) -> dict:
    reader = P.FrameReader()
    while True:
        chunk = s.recv(65536)
        assert chunk, "closed without a reply"
        frames = reader.feed(chunk)
        if frames:
            return msgpack.unpackb(frames[0], raw=False)


def test_peer_groups_come_from_the_kernel():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    with a, b:
        cred = peer_credentials(a)
    assert (cred.pid, cred.uid, cred.gid) == (os.getpid(), os.getuid(), os.getgid())
    assert cred.groups == frozenset({os.getgid(), *os.getgroups()})


def test_supplementary_groups_are_those_at_connect_time(tmp_path):
    """A peer's groups are what it had when it connected (SO_PEERGROUPS),
    whatever its pid does afterwards."""
    if os.getuid() != 0:
        pytest.skip("needs root to change groups")
    srv_sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    srv_sock.bind(str(tmp_path / "g.sock"))
    srv_sock.listen(1)
    pid = os.fork()
    if pid == 0:
        try:
            os.setgroups([4242, 4343])
            c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            c.connect(str(tmp_path / "g.sock"))
            os.setgroups([])  # after connecting: must not matter
            c.recv(1)
        finally:
            os._exit(0)
    conn, _ = srv_sock.accept()
    time.sleep(0.2)  # let the child drop its groups first
    cred = peer_credentials(conn)
    conn.send(b"x")
    conn.close()
    os.waitpid(pid, 0)
    srv_sock.close()
    assert {4242, 4343} <= cred.groups


def test_slow_request_runs_off_the_server_thread_and_stop_is_not_delayed(tmp_path):
    h = Slow()
    with ControlServer(tmp_path / "s.sock", h) as srv:
        slow = ControlClient(str(srv.path), timeout_s=5)
        slow.connect()
        assert slow._sock is not None
        slow._sock.sendall(P.request_frame("start", {"trajectory": {}}, 7))
        t0 = time.monotonic()
        with ControlClient(str(srv.path)) as c:
            assert c.call("estop") == {"cmd": "estop"}
            assert c.call("status") == {"cmd": "status"}
        assert time.monotonic() - t0 < 1.0  # start still blocks in the worker
        h.release.set()
        reply = _read_one(slow._sock)
        slow.close()
    assert reply["ok"] and reply["id"] == 7 and h.took_effect == [7]


def test_slow_request_past_its_deadline_answers_timeout_and_changes_nothing(tmp_path):
    h = Slow()
    limits = ServerLimits(slow_timeout_s=0.3)
    with ControlServer(tmp_path / "s.sock", h, limits=limits) as srv:
        with ControlClient(str(srv.path)) as c:
            with pytest.raises(ControlError) as e:
                c.call("start", trajectory={})
            assert e.value.code == P.TIMEOUT and "changed nothing" in str(e.value)
            h.release.set()
            wait_until(lambda: srv._worker.busy_s_max > 0, 5.0, what="worker done")
            assert c.call("ping") == {"cmd": "ping"}
    assert h.took_effect == []


def test_idle_and_partial_frame_connections_are_closed(tmp_path):
    limits = ServerLimits(idle_timeout_s=0.3, read_timeout_s=0.3)
    with ControlServer(tmp_path / "s.sock", Slow(), limits=limits) as srv:
        idle = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        idle.connect(str(srv.path))
        partial = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        partial.connect(str(srv.path))
        partial.sendall(b"\x00\x00\x00\x10abc")  # 16 bytes announced, 3 sent
        for s in (idle, partial):
            s.settimeout(5)
            assert s.recv(10) == b""  # closed by the server
            s.close()
        assert srv.counters["idle_closed"] >= 1 and srv.counters["read_timeouts"] >= 1


def test_status_only_uid_is_limited_and_control_keeps_its_slots(tmp_path):
    if os.getuid() != 0:
        pytest.skip("needs root to connect as another uid")
    d = Path(tempfile.mkdtemp(prefix="slipd-limits-"))
    os.chmod(d, 0o755)  # the other uid must reach the socket
    limits = ServerLimits(max_connections=6, reserved_control_connections=2,
                          max_connections_per_uid=3)
    with ControlServer(d / "s.sock", Slow(), mode=0o666, limits=limits) as srv:
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:  # a status-only user tries to take every slot
            os.close(r)
            try:
                os.setgroups([])
                os.setgid(65534)
                os.setuid(65534)
                held, refused = [], 0
                for _ in range(10):
                    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                    s.connect(str(srv.path))
                    try:
                        s.sendall(P.request_frame("ping"))
                    except BrokenPipeError:
                        pass  # refused: the reason is already waiting to be read
                    reply = _read_one(s)
                    if reply["ok"]:
                        held.append(s)
                    else:
                        refused += reply["error"]["code"] == P.BUSY
                os.write(w, f"{len(held)} {refused}".encode())
                time.sleep(1.0)  # hold them while root connects
            except BaseException as exc:
                os.write(2, f"child: {exc!r}\n".encode())
            finally:
                os._exit(0)
        os.close(w)
        held, refused = (int(x) for x in os.read(r, 64).split())
        os.close(r)
        # Root still gets in, twice (the reserved slots and the free one).
        clients = [ControlClient(str(srv.path)).connect() for _ in range(3)]
        assert all(c.call("estop") == {"cmd": "estop"} for c in clients)
        for c in clients:
            c.close()
        os.waitpid(pid, 0)
    assert (held, refused) == (3, 7)


def test_control_socket_is_private_and_preferred(tmp_path):
    path = tmp_path / "slipd.sock"
    cpath = Path(control_socket_path(path))
    assert cpath.name == "slipd-control.sock"
    with ControlServer(path, Slow(), control_path=cpath) as srv:
        assert oct(os.stat(cpath).st_mode & 0o777) == "0o600"
        with ControlClient(str(path), control=True) as c:
            assert c.call("estop") == {"cmd": "estop"}
            assert c.path == str(cpath)
        with ControlClient(str(path)) as c:
            assert c.call("status") == {"cmd": "status"} and c.path == str(path)
        assert srv.counters["urgent"] == 1
    assert not cpath.exists() and not path.exists()


def test_slipd_run_serves_both_sockets(tmp_path):
    """`slipd run`'s socket set-up: the public socket at socket.path, the
    control socket beside it (mode 0600 without socket.control_group), the
    configured limits."""
    import argparse

    from slipd import config
    from slipd.commands.run import _start_socket

    cfg = config.from_dict({"socket": {"path": str(tmp_path / "slipd.sock"),
                                       "max_connections": 10, "idle_timeout_s": 7.0}})
    server = _start_socket(cfg, object(), argparse.Namespace(no_socket=False, socket=None))
    try:
        assert server.limits.max_connections == 10 and server.limits.idle_timeout_s == 7.0
        assert oct(os.stat(tmp_path / "slipd.sock").st_mode & 0o777) == "0o660"
        assert oct(os.stat(tmp_path / "slipd-control.sock").st_mode & 0o777) == "0o600"
    finally:
        server.stop()
