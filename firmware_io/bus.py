"""Opening python-can buses, frame conversion, and CAN frame bit counts.

``open_bus("socketcan", "can0", 1_000_000)`` on a robot;
``open_bus("virtual", "test-xyz")`` in tests (no SocketCAN on CI machines).
Failures raise :class:`BusOpenError` with a one-line message naming the
interface, channel and bitrate.
"""

from __future__ import annotations

import functools
import select
import socket
import struct
import threading
import weakref
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import can
from msgpack import unpackb as _unpackb

if TYPE_CHECKING:  # no runtime import: the codec's package imports this module
    from firmware_io.odrive.codec import RemoteRequest, _Frame

# Interfaces whose bitrate is set outside python-can (ip link / virtual).
_NO_BITRATE = frozenset({"socketcan", "virtual", "udp_multicast"})


class BusOpenError(RuntimeError):
    """A CAN bus could not be opened. The message is one line."""


def open_bus(
    interface: str,
    channel: str | int,
    bitrate: int | None = None,
    **kwargs: Any,
) -> can.BusABC:
    """Open a python-can bus.

    ``bitrate`` is passed to interfaces that configure it themselves (pcan,
    slcan, kvaser, ...). For ``socketcan`` the bitrate is a property of the
    kernel device (``ip link set can0 type can bitrate 1000000``) and is only
    checked for sanity here; ``virtual`` and ``udp_multicast`` ignore it.
    """
    where = f"{interface}:{channel}" + (f" at {bitrate} bit/s" if bitrate else "")
    if not isinstance(interface, str) or interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise BusOpenError(f"cannot open CAN bus {where}: unknown interface (known: {known})")
    if bitrate is not None and (
        isinstance(bitrate, bool) or not isinstance(bitrate, int) or not 0 < bitrate <= 1_000_000
    ):
        raise BusOpenError(
            f"cannot open CAN bus {where}: bitrate must be 1..1000000 bit/s, got {bitrate!r}"
        )
    options = dict(kwargs)
    if bitrate is not None and interface not in _NO_BITRATE:
        options["bitrate"] = bitrate
    try:
        if interface == "udp_multicast" and not options.get("receive_own_messages"):
            options.pop("receive_own_messages", None)
            return _udp_multicast_without_echo(channel, options)
        return can.Bus(interface=interface, channel=channel, **options)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise BusOpenError(f"cannot open CAN bus {where}: {reason}") from exc


# -- udp_multicast without its own echo ------------------------------------------
# python-can's udp_multicast bus sends from the socket it receives on, and the
# kernel loops every multicast datagram back to all local members of the
# group, the sender included: each bus object receives (and unpacks, in
# Python, in its Notifier thread) every frame it sent itself, although
# python-can's default is receive_own_messages=False and SocketCAN does not
# deliver a socket's own frames. For a daemon that sends two frames per 1 kHz
# cycle that is 2000 useless frames per second, each also a GIL hand-off at
# the moment of the send. open_bus() therefore sends from a second socket
# (an ephemeral port, same group, hop limit and loopback) and attaches a
# classic BPF filter to the receive socket that drops datagrams from that
# port, in the kernel. Other processes and other bus objects (other ports)
# still receive everything.

_SO_ATTACH_FILTER = 26  # Linux <asm-generic/socket.h>
_SO_TIMESTAMPNS = 35    # ditto (SO_TIMESTAMPNS_OLD), what python-can asks for
_TIMESPEC = struct.Struct("@ll")


def _attach_drop_source_port(sock: socket.socket, port: int) -> None:
    """Classic BPF on a UDP socket (the program sees the datagram from its UDP
    header): drop when the source port is ``port``, accept otherwise."""
    import ctypes

    ld_h_abs, jeq_k, ret_k = 0x28, 0x15, 0x06
    prog = ((ld_h_abs, 0, 0, 0),          # A = source port (UDP header offset 0)
            (jeq_k, 1, 0, port),          # A == port ? drop : accept
            (ret_k, 0, 0, 0xFFFFFFFF),    # accept the whole datagram
            (ret_k, 0, 0, 0))             # drop
    code = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *i) for i in prog))
    fprog = struct.pack("HL", len(prog), ctypes.addressof(code))
    sock.setsockopt(socket.SOL_SOCKET, _SO_ATTACH_FILTER, fprog)  # the kernel copies it


@functools.cache
def _no_echo_bus_class() -> type:
    from can.interfaces.udp_multicast import UdpMulticastBus
    from can.interfaces.udp_multicast.utils import pack_message

    class NoEchoUdpMulticastBus(UdpMulticastBus):  # type: ignore[misc, valid-type]
        """UdpMulticastBus that does not receive the frames it sent (see above)."""

        _tx: socket.socket | None = None  # non-blocking

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            if self._tx is None:
                super().send(msg, timeout)
                return
            if msg.is_fd and self._can_protocol is not can.CanProtocol.CAN_FD:
                raise can.CanOperationError("cannot send FD message over bus with CAN FD "
                                            "disabled")
            self._sendto(pack_message(msg), timeout)

        def data_frame_sender(self, arbitration_id: int, dlc: int,
                              timeout: float | None) -> Callable[[bytes], None] | None:
            """A function that sends classic data frames with this id and
            payload length without building a can.Message: the datagram
            send() would make (a packed template with the payload spliced
            in), with the template, socket and destination bound once, for a
            frame sent every cycle. None where the template cannot be made
            (then send() it is)."""
            t = _frame_template(arbitration_id, dlc)
            tx = self._tx
            if t is None or tx is None:
                return None
            prefix, suffix = t
            dest = self._multicast._send_destination
            slow = self._sendto

            def send(data: bytes) -> None:
                datagram = prefix + data + suffix
                try:
                    if tx.sendto(datagram, dest) == len(datagram):
                        return
                except BlockingIOError:
                    pass
                except OSError as exc:
                    raise can.CanOperationError("failed to send via socket") from exc
                slow(datagram, timeout)  # buffer full: wait up to timeout

            return send

        def _sendto(self, data: bytes, timeout: float | None) -> None:
            tx = self._tx
            assert tx is not None
            dest = self._multicast._send_destination
            # Non-blocking first: a socket with a timeout would poll() before
            # every datagram; wait (up to timeout) only if the buffer is full.
            try:
                try:
                    sent = tx.sendto(data, dest)
                except BlockingIOError:
                    if timeout is not None and timeout <= 0:
                        sent = -1
                    elif not select.select([], [tx], [], timeout)[1]:
                        sent = -1
                    else:
                        sent = tx.sendto(data, dest)
            except BlockingIOError:
                sent = -1
            except OSError as exc:
                raise can.CanOperationError("failed to send via socket") from exc
            if sent < len(data):
                raise can.CanTimeoutError()

        def recv(self, timeout: float | None = None) -> can.Message | None:
            # BusABC.recv adds software filtering and a log call per frame;
            # without filters a frame is returned as it comes.
            if self._filters:
                return super().recv(timeout)  # type: ignore[no-any-return]
            return self._recv_internal(timeout)[0]  # type: ignore[no-any-return]

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            mc = self._multicast
            if not mc.timestamp_nanosecond:
                return super()._recv_internal(timeout)  # type: ignore[no-any-return]
            sock = mc._socket
            try:
                if not select.select((sock,), (), (), timeout)[0]:
                    return None, False
                data, anc, _flags, _addr = sock.recvmsg(mc.max_buffer,
                                                        mc.received_ancillary_buffer_size)
            except OSError as exc:
                raise can.CanOperationError(f"Failed to receive from IP/UDP socket: {exc}") \
                    from exc
            if len(anc) != 1 or anc[0][0] != socket.SOL_SOCKET or anc[0][1] != _SO_TIMESTAMPNS:
                raise can.CanOperationError("received control message type that was not "
                                            "requested")
            sec, nsec = _TIMESPEC.unpack(anc[0][2])
            try:
                fields = _unpackb(data, raw=False)
                fields["timestamp"] = sec + nsec * 1.0e-9
                msg = can.Message(check=True, **fields)
            except Exception as exc:  # noqa: BLE001 - as python-can: any bad datagram
                raise can.CanOperationError("could not unpack received message") from exc
            if msg.is_fd and self._can_protocol is not can.CanProtocol.CAN_FD:
                return None, False
            return msg, False

        def recv_raw_nowait(self) -> tuple[int, bytes, bool, bool, bool] | None:
            """The next buffered frame as ``(arbitration_id, data,
            is_extended_id, is_remote_frame, is_error_frame)``, or None at
            once: for firmware_io.poller, which routes frames by id without
            building a can.Message. The datagram is checked as can.Message
            (check=True) would check a classic frame; a bad one raises
            CanOperationError (and is consumed)."""
            if self._filters:  # python-can filters in software: its recv() it is
                msg = self.recv(0.0)
                return None if msg is None else (msg.arbitration_id, bytes(msg.data),
                                                 msg.is_extended_id, msg.is_remote_frame,
                                                 msg.is_error_frame)
            sock = self._multicast._socket
            size = self._multicast.max_buffer
            while True:
                try:
                    # No ancillary buffer: the kernel's time stamp is not used here.
                    datagram = sock.recv(size, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    return None
                except OSError as exc:
                    raise can.CanOperationError(
                        f"Failed to receive from IP/UDP socket: {exc}") from exc
                frame = _classic_frame(datagram, self._can_protocol is can.CanProtocol.CAN_FD)
                if frame is not None:
                    return frame

        def shutdown(self) -> None:
            tx, self._tx = self._tx, None
            if tx is not None:
                tx.close()
            super().shutdown()

    return NoEchoUdpMulticastBus


def _classic_frame(datagram: bytes, fd_bus: bool) -> tuple[int, bytes, bool, bool, bool] | None:
    """A python-can udp_multicast datagram as (arbitration_id, data, extended,
    remote, error), with can.Message's checks for a classic frame; None for
    an FD frame on a bus without FD (python-can drops those too)."""
    try:
        f = _unpackb(datagram, raw=False)
        arb, data, dlc = f["arbitration_id"], f["data"], f["dlc"]
        ext, rtr, err, fd = (f["is_extended_id"], f["is_remote_frame"], f["is_error_frame"],
                             f["is_fd"])
    except Exception as exc:  # noqa: BLE001 - as python-can: any bad datagram
        raise can.CanOperationError("could not unpack received message") from exc
    if fd:
        if not fd_bus:
            return None
        raise can.CanOperationError("could not unpack received message: CAN FD frame")
    if type(arb) is not int or type(dlc) is not int or not isinstance(data, bytes):
        raise can.CanOperationError("could not unpack received message: bad field types")
    if not 0 <= arb < (0x20000000 if ext else 0x800) or not 0 <= dlc <= 8 or \
            (rtr and (err or data)) or (not rtr and dlc != len(data)) or \
            f.get("bitrate_switch") or f.get("error_state_indicator"):
        raise can.CanOperationError("could not unpack received message: invalid classic frame")
    return arb, data, bool(ext), bool(rtr), bool(err)


def _frame_template(arbitration_id: int, dlc: int) -> tuple[bytes, bytes] | None:
    """(prefix, suffix) of the udp_multicast datagram of a data frame with
    this id and payload length, around the payload; None if the packing does
    not show the payload exactly once (then the caller packs each frame)."""
    from can.interfaces.udp_multicast.utils import pack_message

    marker = bytes(range(0xA5, 0xA5 + dlc))
    packed = pack_message(can.Message(arbitration_id=arbitration_id, is_extended_id=False,
                                      data=marker))
    needle = bytes((0xC4, dlc)) + marker  # msgpack bin 8
    i = packed.find(needle)
    if dlc == 0 or i < 0 or packed.find(needle, i + 1) >= 0:
        return None
    return packed[:i + 2], packed[i + 2 + dlc:]


def _udp_multicast_without_echo(channel: str | int, options: dict[str, Any]) -> can.BusABC:
    bus = _no_echo_bus_class()(channel=channel, **options)
    mc = bus._multicast
    rx: socket.socket = mc._socket
    tx = socket.socket(rx.family, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    try:
        hops = struct.pack("@I", mc.hop_limit)
        if rx.family == socket.AF_INET:
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, hops)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        else:
            tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, hops)
            tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 1)
        tx.bind(("", 0))
        tx.setblocking(False)
        _attach_drop_source_port(rx, tx.getsockname()[1])
    except (OSError, ValueError, AttributeError):
        tx.close()  # no filter here (not Linux?): the plain bus, echo and all
        return bus
    bus._tx = tx
    return bus


def to_can_message(frame: _Frame | RemoteRequest) -> can.Message:
    """Convert a codec frame to a python-can message (RTR for RemoteRequest)."""
    arb_id, data = frame.encode()
    if frame.IS_REMOTE:
        return can.Message(
            arbitration_id=arb_id,
            is_extended_id=False,
            is_remote_frame=True,
            dlc=frame.dlc,
        )
    return can.Message(arbitration_id=arb_id, is_extended_id=False, data=data)


def can_frame_bits(data_bytes: int, *, extended: bool = False, stuffing: bool = True) -> int:
    """Bits on the wire for one classic CAN data frame, including 3-bit intermission.

    Worst-case bit stuffing (Davis, Burns, Bril, Lukkien 2007):
    ``8n + g + 13 + floor((g + 8n - 1) / 4)`` with ``g = 34`` (11-bit id) or
    ``54`` (29-bit id). Without stuffing: ``8n + g + 13``.
    For n = 8, standard id: 135 bits (111 unstuffed).
    """
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"classic CAN payload is 0..8 bytes, got {data_bytes}")
    g = 54 if extended else 34
    bits = 8 * data_bytes + g + 13
    if stuffing:
        bits += (g + 8 * data_bytes - 1) // 4
    return bits


# Notifiers created by attach_listener (stopped when their last listener detaches).
_auto_notifiers: weakref.WeakSet[can.Notifier] = weakref.WeakSet()
_auto_lock = threading.Lock()


class ListenerAttachment:
    """A listener attached to a bus through a (possibly shared) Notifier.

    python-can allows only one active Notifier per bus object, so every
    consumer of a bus (several ODrive axes, a virtual drive) adds its listener
    to the same Notifier: the one passed in, or the active one already
    attached to the bus, or a new one created here. A Notifier created here is
    stopped when its last listener detaches; one passed in is never stopped.
    """

    def __init__(
        self,
        bus: can.BusABC,
        listener: can.Listener,
        notifier: Any = None,
        *,
        timeout_s: float = 0.05,
    ) -> None:
        self.bus = bus
        self.listener = listener
        self._detached = False
        if notifier is not None:
            notifier.add_listener(listener)
            self.notifier = notifier
            return
        with _auto_lock:
            find = getattr(can.Notifier, "find_instances", None)
            existing = [n for n in (find(bus) if find else ()) if not n.stopped]
            if existing:
                existing[0].add_listener(listener)
                self.notifier = existing[0]
            else:
                self.notifier = can.Notifier(bus, [listener], timeout=timeout_s)
                _auto_notifiers.add(self.notifier)

    def detach(self) -> None:
        if self._detached:
            return
        self._detached = True
        with _auto_lock:
            try:
                self.notifier.remove_listener(self.listener)
            except ValueError:
                pass
            if self.notifier in _auto_notifiers and not self.notifier.listeners:
                self.notifier.stop(timeout=1.0)


__all__ = [
    "BusOpenError",
    "ListenerAttachment",
    "can_frame_bits",
    "open_bus",
    "to_can_message",
]
