"""The core's batch CAN frame I/O (slipd_core.FrameIo, firmware_io.frame_batch)
against python-can's own packers (the outside reference for both wire
formats), on real descriptors, and in the loop's two users: BusPoller's
batch drain and the torque pair sender (over udp_multicast in a private
network namespace, checked against ODrive's DBC)."""

from __future__ import annotations

import json
import math
import os
import random
import socket
import sys
from pathlib import Path

import can
import pytest
from can.interfaces.socketcan.socketcan import build_can_frame, dissect_can_frame
from can.interfaces.udp_multicast.utils import pack_message

import slipd_core as _core
from firmware_io.bus import _classic_frame
from firmware_io.netns import run_isolated, unshare_available

UDP, SCAN = "python-can-udp", "socketcan"


def _frames() -> list[can.Message]:
    rng = random.Random(7)
    out = []
    for n in range(9):
        out.append(can.Message(arbitration_id=rng.randrange(0x800), is_extended_id=False,
                               data=bytes(rng.randrange(256) for _ in range(n))))
        out.append(can.Message(arbitration_id=rng.randrange(0x20000000), is_extended_id=True,
                               data=bytes(rng.randrange(256) for _ in range(n))))
        out.append(can.Message(arbitration_id=rng.randrange(0x800), is_extended_id=False,
                               is_remote_frame=True, dlc=n))
    out.append(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b""))
    out.append(can.Message(arbitration_id=0x1FFFFFFF, is_extended_id=True, data=bytes(8)))
    return out


def _encode(wire: str, m: can.Message, ts: float = 0.0) -> bytes:
    return _core.encode_datagram(wire, m.arbitration_id, b"" if m.is_remote_frame else
                                 bytes(m.data), extended=m.is_extended_id,
                                 remote=m.is_remote_frame, error=m.is_error_frame, dlc=m.dlc,
                                 timestamp_s=ts)


@pytest.mark.parametrize("ts", [0.0, 1234.5678])
def test_udp_datagrams_are_python_cans_pack_message(ts: float) -> None:
    for m in _frames():
        m.timestamp = ts
        assert _encode(UDP, m, ts) == pack_message(m), m


def test_socketcan_frames_are_python_cans_build_can_frame() -> None:
    for m in _frames():
        if m.is_remote_frame:
            continue  # python-can pads an RTR's len from its (empty) data
        assert _encode(SCAN, m) == build_can_frame(m), m


def test_decoding_matches_python_can_on_both_wires() -> None:
    for m in _frames():
        arb, data, ext, rtr, err, dlc = _core.decode_datagram(UDP, pack_message(m))
        assert (arb, data, ext, rtr, err, dlc) == (
            m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_remote_frame,
            m.is_error_frame, m.dlc)
        raw = _encode(SCAN, m)
        can_id, kdlc, _flags, kdata = dissect_can_frame(raw)
        arb, data, ext, rtr, err, dlc = _core.decode_datagram(SCAN, raw)
        assert arb == can_id & 0x1FFFFFFF and dlc == kdlc
        assert ext == bool(can_id & 0x80000000) and rtr == bool(can_id & 0x40000000)
        assert data == (b"" if rtr else bytes(kdata[:kdlc]))


def test_fd_frames_are_skipped_and_bad_ones_named() -> None:
    fd = can.Message(arbitration_id=1, is_extended_id=False, is_fd=True, data=bytes(12))
    assert _core.decode_datagram(UDP, pack_message(fd)) is None
    assert _core.decode_datagram(SCAN, bytes(72)) is None  # a struct canfd_frame
    for wire, bad, what in [
        (SCAN, bytes(15), "wrong datagram length"),
        (SCAN, b"\x01\x00\x00\x00\x09" + bytes(11), "invalid classic frame"),
        (UDP, b"\x91\x01", "not a msgpack map"),
        (UDP, pack_message(can.Message(arbitration_id=0x800, is_extended_id=False)),
         "invalid classic frame"),
        (UDP, pack_message(can.Message(arbitration_id=1, is_extended_id=False,
                                       data=b"\x01"))[:-5], "truncated"),
    ]:
        with pytest.raises(ValueError, match=what):
            _core.decode_datagram(wire, bad)


def test_mutated_datagrams_are_judged_as_the_python_decoder_judges_them() -> None:
    """Differential: byte flips, truncations and extensions of real datagrams.
    What the C++ decoder accepts, firmware_io.bus's Python decoder accepts
    with the same frame; it refuses a little more (a field python-can's
    can.Message(**fields) would refuse, which the Python decoder ignores)."""
    rng = random.Random(11)
    base = [pack_message(m) for m in _frames()]
    agree = accepted = 0
    for _ in range(6000):
        d = bytearray(rng.choice(base))
        op = rng.randrange(3)
        if op == 0:
            d[rng.randrange(len(d))] = rng.randrange(256)
        elif op == 1:
            del d[rng.randrange(len(d)):]
        else:
            d += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 4)))
        try:
            want: object = _classic_frame(bytes(d), False)
        except Exception:  # noqa: BLE001 - CanOperationError: refused
            want = "refused"
        try:
            got: object = _core.decode_datagram(UDP, bytes(d))
            got = None if got is None else got[:5]  # type: ignore[index]
        except ValueError:
            got = "refused"
        if got != "refused":
            assert got == want, bytes(d).hex()
            accepted += 1
        agree += got == want
    assert accepted > 150  # the mutations left enough datagrams valid
    # The rest: mutated key names, which the Python decoder ignores and
    # can.Message(**fields) refuses, as the C++ decoder does.
    assert agree >= 0.9 * 6000


def _socketpair() -> tuple[socket.socket, socket.socket]:
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    a.setblocking(False)
    b.setblocking(False)
    return a, b


def test_drain_and_send_on_a_datagram_socket() -> None:
    peer, mine = _socketpair()
    io = _core.FrameIo(SCAN, mine.fileno(), mine.fileno())
    assert io.drain() == []
    for i in range(100):
        peer.send(build_can_frame(can.Message(arbitration_id=i, is_extended_id=False,
                                              data=bytes([i]))))
    peer.send(b"junk")  # a bad datagram: counted, the frames behind it kept
    peer.send(build_can_frame(can.Message(arbitration_id=0x7FF, is_extended_id=False)))
    first = io.drain(64)
    rest = io.drain(64)
    assert [f[0] for f in first + rest] == [*range(100), 0x7FF]
    assert first[5] == (5, b"\x05", False, False, False)
    assert io.bad_datagrams == 1 and io.last_error == "wrong datagram length"
    assert io.send([(0x2E, b"\x00\x00\x80\x3f\x00\x00\x00\x00"), (0x29, 8, False, True)]) == 2
    a, b = peer.recv(64), peer.recv(64)
    assert dissect_can_frame(a)[0] == 0x2E
    assert dissect_can_frame(a)[3] == b"\x00\x00\x80\x3f" + bytes(4)
    assert dissect_can_frame(b)[0] == 0x29 | 0x40000000 and dissect_can_frame(b)[1] == 8
    peer.close()
    mine.close()


def test_bad_send_arguments_are_refused_before_anything_goes_out() -> None:
    peer, mine = _socketpair()
    io = _core.FrameIo(SCAN, mine.fileno(), mine.fileno())
    for frames, exc in [([(0x800, b"")], ValueError), ([(1, bytes(9))], ValueError),
                        ([(1, "ab")], TypeError), ([(1,)], ValueError),
                        ([(1, b"")] * 65, ValueError)]:
        with pytest.raises(exc):
            io.send(frames)
    with pytest.raises(BlockingIOError):
        peer.recv(64)
    with pytest.raises(ValueError, match="wire"):
        _core.FrameIo("can-fd", mine.fileno(), mine.fileno())
    peer.close()
    mine.close()


def test_descriptors_are_its_own_copies() -> None:
    """Closing the bus's sockets leaves FrameIo on its duplicates (never on
    a descriptor number the process reuses); dropping it closes them."""
    before = len(os.listdir("/proc/self/fd"))
    peer, mine = _socketpair()
    io = _core.FrameIo(SCAN, mine.fileno(), mine.fileno())
    mine.close()
    other_peer, reused = _socketpair()  # likely gets mine's old number
    peer.send(build_can_frame(can.Message(arbitration_id=3, is_extended_id=False)))
    other_peer.send(b"not for FrameIo")
    assert [f[0] for f in io.drain()] == [3]
    assert reused.recv(64) == b"not for FrameIo"
    del io
    for s in (peer, other_peer, reused):
        s.close()
    assert len(os.listdir("/proc/self/fd")) == before


_INNER = r"""
import json, struct, time, can, cantools
from firmware_io.bus import open_bus
from firmware_io.poller import BusPoller
from firmware_io.odrive.client import ODriveAxis
from firmware_io.odrive.link import OdriveWheelLink, feedback_columns
COL = feedback_columns()
import numpy as np
group = "239.74.163.10"
daemon = open_bus("udp_multicast", group)
drive = open_bus("udp_multicast", group)
out = {}
seen = {True: [], False: []}
class Route:
    def __init__(self, key): self.key = key
    def frame_route(self):
        return 0, lambda arb, data, rtr: seen[self.key].append([arb, data.hex(), rtr])
    def __call__(self, msg): seen[self.key].append(["msg", msg.arbitration_id, msg.is_error_frame])
batched = BusPoller(daemon, [Route(True)])
out["batched"] = batched.batched
frames = [can.Message(arbitration_id=0x09, is_extended_id=False, data=struct.pack("<ff", i, -i))
          for i in range(70)]
frames += [can.Message(arbitration_id=0x01, is_extended_id=False, data=bytes(8)),
           can.Message(arbitration_id=0x03, is_extended_id=False, is_remote_frame=True, dlc=8),
           can.Message(arbitration_id=0x123, is_extended_id=True, data=b"\x01")]
for m in frames:
    drive.send(m)
drive._tx.sendto(b"\xc1 not msgpack", drive._multicast._send_destination)
drive.send(can.Message(arbitration_id=0x09, is_extended_id=False, data=bytes(8)))
time.sleep(0.2)
out["polls"] = [batched.poll(), batched.poll(), batched.poll()]
out["errors"] = batched.errors
out["backlog"] = batched.backlog_polls
# The same frames through python-can's path (use_batch=False) on a fresh bus
daemon2 = open_bus("udp_multicast", group)
plain = BusPoller(daemon2, [Route(False)], use_batch=False)
out["plain_batched"] = plain.batched
for m in frames:
    drive.send(m)
drive._tx.sendto(b"\xc1 not msgpack", drive._multicast._send_destination)
drive.send(can.Message(arbitration_id=0x09, is_extended_id=False, data=bytes(8)))
time.sleep(0.2)
while plain.poll():
    pass
while batched.poll():  # daemon's copy of the second round
    pass
out["same"] = seen[True][:len(seen[False])] == seen[False]
out["n_batched"], out["n_plain"] = len(seen[True]), len(seen[False])
# the drive link: both torque frames in one call, as ODriveAxis sends them, per ODrive's DBC
poller = BusPoller(daemon)
left = ODriveAxis(daemon, 0, 20.0, 0.0625, direction=1, notifier=poller)
right = ODriveAxis(daemon, 1, 20.0, 0.0625, direction=-1, notifier=poller)
link = OdriveWheelLink(left, right)
out["pair"] = link.io is not None
while drive.recv(0.05) is not None:
    pass
link.write(3.0, 5.0)
a, b = drive.recv(0.5), drive.recv(0.5)
db = cantools.database.load_file(DBC, strict=True)
decoded = []
for m in (a, b):
    msg = db.get_message_by_frame_id(m.arbitration_id)
    signals = db.decode_message(m.arbitration_id, m.data)
    decoded.append([m.arbitration_id, m.dlc, msg.length, signals])
out["decoded"] = decoded
left.set_wheel_torque(3.0)
right.set_wheel_torque(5.0)
c, d = drive.recv(0.5), drive.recv(0.5)
out["same_bytes"] = [bytes(a.data), bytes(b.data)] == [bytes(c.data), bytes(d.data)]
out["fed"] = left.since_last_input() < 0.5 and right.since_last_input() < 0.5
out["only_two"] = drive.recv(0.1) is None
# the link drained through the poller: cyclic frames kept in C++, the rest to the axes
poller.attach_link(link.core, time.monotonic)
while poller.poll():
    pass
for arb, data in ((0x09, struct.pack("<ff", 2.0, 4.0)), (0x21, struct.pack("<IBBBx", 0, 8, 0, 1)),
                  (0x05, struct.pack("<BHBI", 0, 7, 0, 42))):
    drive.send(can.Message(arbitration_id=arb, is_extended_id=False, data=data))
time.sleep(0.2)
out["link_polled"] = poller.poll()
# the rest wait in the link's queue for the supervisor's drain, not the poll
out["dispatched"] = poller.dispatch_queued()
fb = np.zeros((2, len(COL)))
link.core.read(time.monotonic(), fb)
out["link_rim"] = [fb[0, COL["rim_mps"]], fb[1, COL["axis_state"]]]
out["link_cyclic"] = link.core.cyclic_frames
out["sdo_to_axis"] = left.sdo_answer(7) is not None and left.sdo_answer(7)[0] == 42
out["axis_sees_link"] = left.latest("encoder")[0].vel_rev_s == 4.0
print(json.dumps(out))
"""


def test_batch_poll_and_torque_pair_over_udp_multicast(tmp_path: Path) -> None:
    ok, reason = unshare_available()
    if not ok:
        pytest.skip(f"no private network namespace here: {reason}")
    dbc = Path(__file__).resolve().parents[2] / "firmware_io" / "dbc" / \
        "odrive-cansimple-0.6.10.dbc"
    code = f"DBC = {str(dbc)!r}\n" + _INNER
    res = run_isolated([sys.executable, "-c", code], 120, cwd=tmp_path)  # the installed slipd
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["batched"] and not out["plain_batched"]
    # 74 frames (70 + heartbeat + RTR + extended + 1 after the bad datagram) for
    # node 0 routes; max_frames 64 per poll: a backlog poll, then the rest.
    assert out["polls"][0] == 64 and sum(out["polls"]) == 74 and out["backlog"] == 1
    assert out["errors"] == 1
    assert out["same"] and out["n_plain"] == 74 and out["n_batched"] == 148
    assert out["pair"]
    (id_l, dlc_l, len_l, sig_l), (id_r, dlc_r, len_r, sig_r) = out["decoded"]
    assert (id_l, id_r) == (0x0E, 0x2E) and dlc_l == len_l == 8 and dlc_r == len_r == 8
    assert sig_l["Input_Torque"] == pytest.approx(3.0 / 20.0)
    assert sig_r["Input_Torque"] == pytest.approx(-5.0 / 20.0)
    assert out["same_bytes"] and out["fed"] and out["only_two"]
    assert out["link_polled"] == 3 and out["link_cyclic"] == 2
    assert out["link_rim"][0] == pytest.approx(4.0 * 2 * math.pi / 20.0 * 0.0625, rel=1e-15)
    assert out["link_rim"][1] == 8.0  # right axis (node 1) in closed loop
    assert out["dispatched"] >= 1 and out["sdo_to_axis"] and out["axis_sees_link"]
