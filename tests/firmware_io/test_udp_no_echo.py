"""open_bus("udp_multicast", ...) does not deliver a bus object's own frames
back to it (python-can's receive_own_messages=False, SocketCAN's default),
while other bus objects still receive them. Runs inside a private network
namespace with only loopback (skipped with the reason where not permitted)."""

from __future__ import annotations

import json
import sys

import pytest

from firmware_io.netns import run_isolated, unshare_available

_INNER = r"""
import json, can
from firmware_io.bus import open_bus
group = "239.74.163.9"
a = open_bus("udp_multicast", group)
b = open_bus("udp_multicast", group)
plain = can.Bus(interface="udp_multicast", channel=group)  # python-can as it is: echoes
out = {"filtered": a._tx is not None}
a.send(can.Message(arbitration_id=0x0E, is_extended_id=False, data=b"\x01\x02\x03\x04"))
out["a_own"] = a.recv(0.2) is not None
m = b.recv(0.5)
out["b_from_a"] = m is not None and m.arbitration_id == 0x0E and m.data == b"\x01\x02\x03\x04"
out["plain_from_a"] = plain.recv(0.5) is not None
b.send(can.Message(arbitration_id=0x29, is_extended_id=False, data=b"\x05"))
m = a.recv(0.5)
out["a_from_b"] = m is not None and m.arbitration_id == 0x29
out["b_own"] = b.recv(0.2) is not None
plain.recv(0.5)
plain.send(can.Message(arbitration_id=0x2A, is_extended_id=False, data=b""))
out["plain_own"] = plain.recv(0.5) is not None
out["a_from_plain"] = a.recv(0.5) is not None
# data_frame_sender: the same datagram as send(), without a can.Message
while b.recv(0.1) is not None:  # (plain's frame)
    pass
send_torque = a.data_frame_sender(0x2E, 4, 0.002)
send_torque(b"\x00\x00\x80\x3f")
m = b.recv(0.5)
out["fast_frame"] = m is not None and m.arbitration_id == 0x2E and m.data == b"\x00\x00\x80\x3f" \
    and not m.is_extended_id and m.dlc == 4
out["fast_own"] = a.recv(0.2) is not None
from can.interfaces.udp_multicast.utils import pack_message
from firmware_io.bus import _frame_template
pre, post = _frame_template(0x2E, 4)
out["same_datagram"] = pre + b"\x01\x02\x03\x04" + post == pack_message(
    can.Message(arbitration_id=0x2E, is_extended_id=False, data=b"\x01\x02\x03\x04"))
# recv_raw_nowait (firmware_io.poller): no wait, frames as (id, data, ext, rtr, err)
# tuples, and a bad datagram costs one error, not the frames behind it
import socket, time
while a.recv(0.1) is not None:
    pass
out["nowait_empty"] = a.recv_raw_nowait() is None
b.send(can.Message(arbitration_id=0x2B, is_extended_id=False, data=b"\x07"))
b.send(can.Message(arbitration_id=0x41, is_extended_id=False, is_remote_frame=True, dlc=8))
time.sleep(0.1)
out["nowait_frame"] = a.recv_raw_nowait() == (0x2B, b"\x07", False, False, False)
out["raw_remote"] = a.recv_raw_nowait() == (0x41, b"", False, True, False)
raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
raw.sendto(b"\xc1 not msgpack", a._multicast._send_destination)
raw.sendto(b"\x81\xa4data\xc0", a._multicast._send_destination)  # msgpack, not a frame
raw.close()
b.send(can.Message(arbitration_id=0x2C, is_extended_id=False, data=b""))
time.sleep(0.1)
rejected = []
for _ in range(2):
    try:
        a.recv_raw_nowait()
        rejected.append("accepted")
    except can.CanOperationError:
        rejected.append("rejected")
out["garbage"], out["raw_garbage"] = rejected
out["after_garbage"] = a.recv_raw_nowait() == (0x2C, b"", False, False, False)
out["raw_after"] = a.recv_raw_nowait() is None
for bus in (a, b, plain):
    bus.shutdown()
print(json.dumps(out))
"""


def test_udp_multicast_bus_does_not_receive_its_own_frames():
    ok, reason = unshare_available()
    if not ok:
        pytest.skip(f"needs a private network namespace: {reason}")
    proc = run_isolated([sys.executable, "-c", _INNER], 60)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out == {"filtered": True, "a_own": False, "b_from_a": True, "plain_from_a": True,
                   "a_from_b": True, "b_own": False, "plain_own": True, "a_from_plain": True,
                   "fast_frame": True, "fast_own": False, "same_datagram": True,
                   "nowait_empty": True, "nowait_frame": True, "garbage": "rejected",
                   "after_garbage": True, "raw_remote": True, "raw_garbage": "rejected",
                   "raw_after": True}, out
