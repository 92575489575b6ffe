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
                                       "max_connections": 10, "idle_timeout_s": 7.0,
                                       "max_control_connections": 5}})
    server = _start_socket(cfg, object(), argparse.Namespace(no_socket=False, socket=None))
    try:
        assert server.limits.max_connections == 10 and server.limits.idle_timeout_s == 7.0
        assert server.limits.max_control_connections == 5
        assert oct(os.stat(tmp_path / "slipd.sock").st_mode & 0o777) == "0o660"
        assert oct(os.stat(tmp_path / "slipd-control.sock").st_mode & 0o777) == "0o600"
        assert oct(os.stat(tmp_path / "slipd-stop.sock").st_mode & 0o777) == "0o600"
    finally:
        server.stop()


def _hold(path: Path, n: int) -> tuple[list[socket.socket], int]:
    """Open ``n`` connections as this process; (those kept, how many were
    refused busy)."""
    held, refused = [], 0
    for _ in range(n):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(str(path))
        try:
            s.sendall(P.request_frame("ping"))
        except BrokenPipeError:
            pass
        reply = _read_one(s)
        if reply["ok"]:
            held.append(s)
        else:
            refused += reply["error"]["code"] == P.BUSY
            s.close()
    return held, refused


def test_control_users_have_a_cap_and_the_control_socket_its_own_slots(tmp_path):
    """A user who may control (here root) filling the public socket takes
    no slot of the control socket: it is capped per uid like anyone, and the
    control socket's table is its own."""
    path = tmp_path / "slipd.sock"
    limits = ServerLimits(max_connections=6, reserved_control_connections=2,
                          max_connections_per_uid=4, max_control_connections=3)
    with ControlServer(path, Slow(), limits=limits,
                       control_path=control_socket_path(path)) as srv:
        held, refused = _hold(path, 10)
        assert (len(held), refused) == (4, 6)
        # The control socket: its own 3 slots, capped per uid as well.
        c_held, c_refused = _hold(Path(control_socket_path(path)), 5)
        assert (len(c_held), c_refused) == (3, 2)
        for s in c_held[:1]:
            s.close()
        wait_until(lambda: srv.connection_count == 4 + 2, 5.0, what="closed")
        with ControlClient(str(path), control=True) as c:
            assert c.call("estop") == {"cmd": "estop"}
            assert c.path == control_socket_path(path)
        for s in held + c_held[1:]:
            s.close()


def test_an_estop_that_finds_no_slot_goes_through_the_stop_socket(tmp_path, capsys):
    from slipd import ctl
    from slipd.control.client import send_stop_datagram, stop_socket_path

    path = tmp_path / "slipd.sock"
    limits = ServerLimits(max_connections=4, reserved_control_connections=1,
                          max_connections_per_uid=2, max_control_connections=2)
    with ControlServer(path, Slow(), limits=limits,
                       control_path=control_socket_path(path)) as srv:
        assert oct(os.stat(stop_socket_path(path)).st_mode & 0o777) == "0o600"
        held, _ = _hold(path, 2)
        c_held, _ = _hold(Path(control_socket_path(path)), 2)
        with pytest.raises(ControlError) as e:
            with ControlClient(str(path), control=True) as c:
                c.call("estop")
        assert e.value.code == P.BUSY
        assert send_stop_datagram(path, "estop") == {"cmd": "estop"}
        # slipctl falls back to it by itself
        assert ctl.main(["--socket", str(path), "estop"]) == 0
        assert "through the stop socket" in capsys.readouterr().out
        assert ctl.main(["--socket", str(path), "stop"]) == 0
        assert srv.counters["stop_datagrams"] == 3
        # only stop and estop: anything else is refused and changes nothing
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
        s.bind("")
        s.settimeout(5)
        s.sendto(P.request_frame("start", {"trajectory": {}}, 4), stop_socket_path(path))
        reply = msgpack.unpackb(P.FrameReader().feed(s.recv(70000))[0], raw=False)
        s.close()
        assert reply["error"]["code"] == P.FORBIDDEN and "only estop, stop" in \
            reply["error"]["message"]
        assert srv.counters["stop_datagrams_refused"] == 1
        for x in held + c_held:
            x.close()
    assert not Path(stop_socket_path(path)).exists()


def test_the_stop_socket_refuses_a_uid_that_may_not_control(tmp_path):
    if os.getuid() != 0:
        pytest.skip("needs root to send as another uid")
    from slipd.control.client import send_stop_datagram

    d = Path(tempfile.mkdtemp(prefix="slipd-stopsock-"))
    os.chmod(d, 0o755)
    path = d / "slipd.sock"
    # mode 0666: the file lets anyone write; the server's own check refuses
    with ControlServer(path, Slow(), control_path=control_socket_path(path),
                       control_mode=0o666) as srv:
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            try:
                os.setgroups([])
                os.setgid(65534)
                os.setuid(65534)
                try:
                    send_stop_datagram(path, "estop")
                    os.write(w, b"ok")
                except ControlError as exc:
                    os.write(w, exc.code.encode())
            finally:
                os._exit(0)
        os.close(w)
        got = os.read(r, 64).decode()
        os.close(r)
        os.waitpid(pid, 0)
        assert got == P.FORBIDDEN and srv.counters["stop_datagrams_refused"] == 1


@pytest.mark.parametrize("flood", ["zeros", "pings"])
def test_a_status_peer_flood_does_not_hold_a_control_peer(tmp_path, flood):
    """Rate limits are per uid and the busy-time budget is split: while a
    status-only uid floods (64 KiB of zero-length frames at a time, or
    pipelined pings), a control peer's ordinary requests on the control
    socket are served within 100 ms."""
    if os.getuid() != 0:
        pytest.skip("needs root to run the flood as another uid")
    import subprocess
    import sys

    clients = Path(__file__).with_name("flood_clients.py")
    d = Path(tempfile.mkdtemp(prefix="slipd-rate-"))
    os.chmod(d, 0o755)
    path = d / "slipd.sock"
    # the daemon's default rate (socket.max_requests_per_s)
    with ControlServer(path, Slow(), mode=0o666, max_requests_per_s=500.0,
                       control_path=control_socket_path(path)) as srv:
        p = subprocess.Popen([sys.executable, str(clients), "--as", "65534:65534", flood,
                              str(path)], stderr=subprocess.PIPE)
        try:
            counter = "errors" if flood == "zeros" else "requests"
            wait_until(lambda: srv.counters[counter] >= 2000, 30.0, what="flood running")
            lat = []
            with ControlClient(str(path), control=True) as c:
                assert c.path == control_socket_path(path)
                for _ in range(50):
                    t0 = time.monotonic()
                    assert c.call("status") == {"cmd": "status"}
                    lat.append(time.monotonic() - t0)
                    time.sleep(0.01)
            flooded = srv.counters[counter]
        finally:
            p.kill()
            p.wait()
    print(f"{flood}: control status latency max {max(lat) * 1e3:.1f} ms, "
          f"p50 {sorted(lat)[25] * 1e3:.1f} ms; flood {flooded:.0f} {counter}")
    assert flooded > 2000
    assert max(lat) < 0.100, lat


def test_the_serving_thread_runs_at_sched_fifo_below_the_loop(tmp_path):
    """[socket] realtime: the serving thread at SCHED_FIFO one below the loop
    (a request holding the interpreter lock is not preempted by other work
    while the loop waits for it); the slow worker stays in the normal class;
    a priority the kernel refuses leaves it serving, with the reason."""
    from slipd.config import SocketConfig

    assert SocketConfig().realtime_priority(50) == 49
    assert SocketConfig().realtime_priority(1) == 0  # nothing below the loop
    assert SocketConfig().realtime_priority(0) == 0  # the loop is not real-time either
    assert SocketConfig(realtime=False).realtime_priority(50) == 0
    server = ControlServer(tmp_path / "s.sock", Slow(), realtime_priority=5).start()
    try:
        with ControlClient(str(tmp_path / "s.sock"), timeout_s=5.0) as c:
            assert c.call("ping") == {"cmd": "ping"}  # served either way
        tid = server._thread.native_id
        if server.realtime_denied is None:
            assert os.sched_getscheduler(tid) == os.SCHED_FIFO
            assert os.sched_getparam(tid).sched_priority == 5
        else:
            assert server.realtime_denied.startswith("SCHED_FIFO priority 5 (")
            assert os.sched_getscheduler(tid) == os.SCHED_OTHER
        assert os.sched_getscheduler(server._worker._thread.native_id) == os.SCHED_OTHER
    finally:
        server.stop()
    normal = ControlServer(tmp_path / "n.sock", Slow()).start()
    try:
        with ControlClient(str(tmp_path / "n.sock"), timeout_s=5.0) as c:
            c.call("ping")
        assert os.sched_getscheduler(normal._thread.native_id) == os.SCHED_OTHER
        assert normal.realtime_denied is None
    finally:
        normal.stop()
