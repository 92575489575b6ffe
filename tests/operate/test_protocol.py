"""Control-socket protocol and server, against a recording fake handler: the
wire format, malformed and oversized input, authorisation, throttling.
(The daemon-backed end-to-end tests are in test_slipctl.py.)"""

import os
import socket
import struct
import threading
import time
from pathlib import Path

import msgpack
import pytest

from slipd.control import protocol as P
from slipd.control.client import ControlClient, ControlError, DaemonUnreachable
from slipd.control.server import AccessPolicy, ControlServer, HandlerRejection


class Recorder:
    def __init__(self):
        self.calls = []

    def __call__(self, req):
        self.calls.append((req.cmd, req.args))
        if req.cmd == "stop":
            raise HandlerRejection("cannot stop: state is idle")
        if req.cmd == "reset":
            raise RuntimeError("boom")
        return {"cmd": req.cmd, "state": "idle"}


@pytest.fixture
def server(tmp_path):
    rec = Recorder()
    srv = ControlServer(tmp_path / "s.sock", rec).start()
    yield srv, rec
    srv.stop()


def raw(srv, data: bytes, read=True):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(3)
    s.connect(str(srv.path))
    s.sendall(data)
    if not read:
        return s
    reader = P.FrameReader()
    while True:
        chunk = s.recv(65536)
        assert chunk, "server closed without replying"
        frames = reader.feed(chunk)
        if frames:
            s.close()
            return msgpack.unpackb(frames[0], raw=False)


def test_socket_mode_is_0660(server):
    srv, _ = server
    assert oct(os.stat(srv.path).st_mode & 0o777) == "0o660"


def test_good_request_round_trip(server):
    srv, rec = server
    with ControlClient(str(srv.path)) as c:
        assert c.call("status") == {"cmd": "status", "state": "idle"}
        assert c.call("velocity", v_mps=0.5, w_radps=0.0, timeout_s=1.0)["cmd"] == "velocity"
    assert rec.calls[-1] == ("velocity", {"v_mps": 0.5, "w_radps": 0.0, "timeout_s": 1.0})


@pytest.mark.parametrize("body,code", [
    (b"\xc1\xc1\xc1", P.BAD_FRAME),
    (msgpack.packb([1, 2, 3]), P.BAD_FRAME),
    (msgpack.packb({"v": 2, "id": 1, "cmd": "status"}), P.BAD_VERSION),
    (msgpack.packb({"v": 1, "id": 1, "cmd": "launch"}), P.UNKNOWN_COMMAND),
    (msgpack.packb({"v": 1, "id": 1, "cmd": 7}), P.BAD_FRAME),
    (msgpack.packb({"v": 1, "id": "x", "cmd": "status"}), P.BAD_FRAME),
    (msgpack.packb({"v": 1, "id": 1, "cmd": "start", "args": {}}), P.BAD_ARGS),
    (msgpack.packb({"v": 1, "id": 1, "cmd": "velocity",
                    "args": {"v_mps": "fast", "w_radps": 0}}), P.BAD_ARGS),
    (msgpack.packb({"v": 1, "id": 1, "cmd": "stop", "args": {"now": True}}), P.BAD_ARGS),
    (msgpack.packb({"v": 1, "id": 1, "cmd": "status", "args": [1]}), P.BAD_ARGS),
])
def test_malformed_requests_get_an_error_and_change_nothing(server, body, code):
    srv, rec = server
    reply = raw(srv, struct.pack(">I", len(body)) + body)
    assert reply["ok"] is False and reply["error"]["code"] == code
    assert "\n" not in reply["error"]["message"]
    assert rec.calls == []


def test_oversized_frame_is_refused_and_the_connection_closed(server):
    srv, rec = server
    s = raw(srv, struct.pack(">I", P.MAX_FRAME_BYTES + 1), read=False)
    data = s.recv(65536)
    reply = msgpack.unpackb(data[4:], raw=False)
    assert reply["error"]["code"] == P.TOO_LARGE
    assert s.recv(10) == b""  # closed
    s.close()
    assert rec.calls == []


def test_rejections_and_internal_errors_are_replies(server):
    srv, _ = server
    with ControlClient(str(srv.path)) as c:
        with pytest.raises(ControlError) as e:
            c.call("stop")
        assert e.value.code == P.REJECTED and "state is idle" in str(e.value)
        with pytest.raises(ControlError) as e:
            c.call("reset")
        assert e.value.code == P.INTERNAL
        assert c.call("ping")["cmd"] == "ping"  # still serving


def test_unauthorised_peer_may_read_status_but_not_control():
    if os.getuid() != 0:
        pytest.skip("needs root to impersonate another uid")
    import tempfile
    d = tempfile.mkdtemp(prefix="slipd-sock-")
    os.chmod(d, 0o755)  # the unprivileged child must reach the socket
    rec = Recorder()
    # Group 65534 on the socket: the child (uid/gid 65534) may connect, as a
    # member of the service group would; the policy grants it no control.
    with ControlServer(Path(d) / "s.sock", rec, group=65534, policy=AccessPolicy()) as srv:
        pid = os.fork()
        if pid == 0:  # child: become an unprivileged user and try
            code = 0
            try:
                os.setgid(65534)
                os.setuid(65534)
                with ControlClient(str(srv.path)) as c:
                    c.call("status")
                    try:
                        c.call("estop")
                        code = 10
                    except ControlError as exc:
                        code = 0 if exc.code == P.FORBIDDEN else 11
            except PermissionError:
                code = 12
            except Exception as exc:
                os.write(2, f"child: {exc!r}\n".encode())
                code = 13
            os._exit(code)
        _, status = os.waitpid(pid, 0)
        code = os.waitstatus_to_exitcode(status)
    os.rmdir(d)
    assert code == 0
    assert [c for c, _ in rec.calls] == ["status"]


def test_policy_lets_listed_uids_and_groups_control(tmp_path):
    from slipd.control.server import PeerCredentials
    p = AccessPolicy(frozenset({1001}), frozenset({2000}))
    assert p.may_control(PeerCredentials(1, 1001, 100))
    assert p.may_control(PeerCredentials(1, 1234, 100, frozenset({100, 2000})))
    assert not p.may_control(PeerCredentials(1, 1234, 100, frozenset({100})))
    assert p.may_control(PeerCredentials(1, 0, 0))


def test_flood_is_throttled_and_served(tmp_path):
    rec = Recorder()
    with ControlServer(tmp_path / "s.sock", rec, max_requests_per_s=500) as srv:
        frame = P.request_frame("ping")
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(str(srv.path))
        t0 = time.monotonic()
        s.sendall(frame * 400)
        reader, got = P.FrameReader(), 0
        while got < 400:
            got += len(reader.feed(s.recv(65536)))
        elapsed = time.monotonic() - t0
        s.close()
    assert got == 400
    assert elapsed > 0.4  # 400 requests at <= 500/s after a 50-request burst
    assert srv.counters["deferred_s"] > 0  # deferred, never slept


def test_no_daemon_is_a_clear_error(tmp_path):
    with pytest.raises(DaemonUnreachable, match="no slipd socket at"):
        ControlClient(str(tmp_path / "none.sock")).connect()


def test_stale_socket_is_replaced_live_one_is_not(tmp_path):
    path = tmp_path / "s.sock"
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(path))
    stale.close()  # a leftover file nobody listens on
    with ControlServer(path, Recorder()):
        with pytest.raises(OSError, match="another daemon"):
            ControlServer(path, Recorder()).start()
    (tmp_path / "plain").write_text("x")
    with pytest.raises(OSError, match="not a socket"):
        ControlServer(tmp_path / "plain", Recorder()).start()


def test_many_clients_at_once(server):
    srv, _ = server
    errors = []

    def worker():
        try:
            with ControlClient(str(srv.path)) as c:
                for _ in range(50):
                    c.call("status")
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=worker) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
