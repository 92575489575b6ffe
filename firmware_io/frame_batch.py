"""Batch CAN frame I/O through the core: many frames per system call.

The control loop drains the bus and sends two torque frames every period.
Through python-can each received frame is a system call, a message unpack and
a handful of Python objects, and the read that finds the buffer empty raises
an exception; each sent frame is a system call of its own. On the 2-core
bench machine that was 60 us a period to drain ~1.2 frames and 48 us for the
two sends, a third of the loop's CPU. :class:`slipd_core.FrameIo` does a
drain in one ``recvmmsg()`` and both sends in one ``sendmmsg()``, decoding
and encoding in C++ (``csrc/src/core/frame_io.cpp``).

It works on the descriptors of two kinds of bus:

* python-can ``socketcan`` (a robot's ``can0``): the ``CAN_RAW`` socket, wire
  format ``struct can_frame``. python-can filters in the kernel there, so
  the bus's filters still apply;
* firmware_io.bus's ``udp_multicast`` without echo (hardware-in-the-loop
  between processes): the receiving socket (its kernel filter drops this
  process's own datagrams) and the non-blocking sending socket, wire format
  python-can's msgpack datagram. With software filters set on the bus
  (``can_filters``) there is no batch path: python-can's ``recv`` applies
  them.

Every other bus (``virtual``, the vendor interfaces) has no descriptor that
carries frames, and :func:`batch_io` returns None: the caller keeps the
python-can path.
"""

from __future__ import annotations

from typing import Any

import can

WIRE_SOCKETCAN = "socketcan"
WIRE_PYTHON_CAN_UDP = "python-can-udp"


def batch_io(bus: can.BusABC) -> Any | None:
    """A :class:`slipd_core.FrameIo` on ``bus``'s descriptors, or None if
    the bus has none that carries frames (see the module docstring)."""
    try:
        from slipd_core import FrameIo
    except ImportError:  # firmware_io without the core built: python-can it is
        return None
    from can.interfaces.socketcan import SocketcanBus

    if isinstance(bus, SocketcanBus):
        fd = bus.socket.fileno()
        return FrameIo(WIRE_SOCKETCAN, fd, fd) if fd >= 0 else None
    tx = getattr(bus, "_tx", None)
    mc = getattr(bus, "_multicast", None)
    if tx is None or mc is None or getattr(bus, "_filters", None):
        return None
    rx_fd, tx_fd = mc._socket.fileno(), tx.fileno()
    if rx_fd < 0 or tx_fd < 0:
        return None
    return FrameIo(WIRE_PYTHON_CAN_UDP, rx_fd, tx_fd, tuple(mc._send_destination))


__all__ = ["WIRE_PYTHON_CAN_UDP", "WIRE_SOCKETCAN", "batch_io"]
