"""WIT serial IMU client: pyserial reader thread (or polled), snapshot, reconnect loop.

``WitImuClient(port_path, baudrate).open()`` opens the port (a missing port
raises :class:`ImuOpenError` at once) and starts a daemon reader thread that
feeds the core's WIT stream parser (``slipd_core.WitStream``: the rules
and counters of :class:`~firmware_io.imu.wit.WitParser`, held to it by
tests/firmware_io/test_wit_stream.py, without a Python object per packet),
which keeps the latest yaw, yaw rate, attitude, acceleration and quaternion
with their receive times on the client's clock (``time.monotonic()`` unless
given one).

Disconnects: when a read fails (``SerialException``/``OSError``, including
the "ready to read but no data" EOF of a hung-up pty or unplugged USB
adapter), the client closes the port, counts a disconnect, logs a warning
and calls ``on_disconnect(reason)``; it then retries ``port_path`` every
``reconnect_interval_s`` and calls ``on_connect(device_path)`` once it is
back. Open a stable path (``/dev/serial/by-id/...`` or the symlink a
:class:`~hil.imu.VirtualWitImu` publishes): it is resolved
again on every reopen, so a device that comes back under a new ``/dev/tty*``
or ``/dev/pts/N`` is followed.

Polled mode (``polled=True``, the daemon's ``[imu] receive = "loop"``): the
control loop calls :meth:`WitImuClient.poll` every cycle, one non-blocking
read of the descriptor, and the thread only reconnects and watches the
descriptor for a hang-up; a thread woken for every burst (200 a second)
cost more CPU than the read in a loop that is awake anyway.
"""

from __future__ import annotations

import logging
import math
import os
import select
import threading
import time
from collections.abc import Callable
from types import MappingProxyType
from typing import Any

import serial

from firmware_io.clock import Clock
from firmware_io.imu.base import IMU_KINDS, Imu, ImuOpenError, ImuState
from firmware_io.imu.wit import (
    WitAccel,
    WitAngle,
    WitGyro,
    WitParser,
    WitParserStats,
    WitQuaternion,
)

# The stream's kinds: (index, client kind, packet class)
_STREAM_KINDS = ((0, "accel", WitAccel), (1, "gyro", WitGyro), (2, "angle", WitAngle),
                 (3, "quaternion", WitQuaternion))
_INDEX_OF = {cls: k for k, _kind, cls in _STREAM_KINDS}


class _PythonStream:
    """slipd_core.WitStream's interface on the Python parser, for
    firmware_io without slipd's core built."""

    def __init__(self) -> None:
        self._parser = WitParser()
        self._raw: list[tuple[int, int, int, int] | None] = [None] * 4
        self._at: list[float | None] = [None] * 4

    def feed(self, data: bytes, now_s: float) -> int:
        packets = self._parser.feed(data)
        for p in packets:
            k = _INDEX_OF[type(p)]
            self._raw[k], self._at[k] = p.raw, now_s
        return len(packets)

    def reset(self) -> None:
        self._parser.reset()

    def words(self, kind: int) -> tuple[int, int, int, int] | None:
        return self._raw[kind]

    def received_at(self, kind: int) -> float | None:
        return self._at[kind]

    def latest_yaw(self, now_s: float) -> tuple[float, float, float]:
        a, g = self._raw[2], self._raw[1]
        at_a, at_g = self._at[2], self._at[1]
        if a is None or g is None or at_a is None or at_g is None:
            return math.nan, math.nan, math.inf
        return (WitAngle.from_raw(a).yaw_rad, WitGyro.from_raw(g).rate_rad_s[2],
                now_s - min(at_a, at_g))

    def __getattr__(self, name: str) -> int:
        if name in ("packets", "bad_checksums", "dropped_bytes", "unknown_types",
                    "bytes_fed"):
            return int(getattr(self._parser, name))
        raise AttributeError(name)


def _new_stream() -> Any:
    # The compiled core's WIT stream parser (C++), imported when a client is
    # built; the Python parser behind the same interface without it.
    try:
        from slipd_core import WitStream
    except ImportError:
        return _PythonStream()
    return WitStream()

log = logging.getLogger("firmware_io.imu")

_NAN3 = (math.nan, math.nan, math.nan)
_READ_CHUNK = 4096  # bytes per read: a 200 Hz burst of four packets is 44


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


class WitImuClient(Imu):
    """WIT standard-protocol IMU on a serial port."""

    def __init__(
        self,
        port_path: str,
        baudrate: int = 9600,
        *,
        reconnect: bool = True,
        reconnect_interval_s: float = 0.25,
        read_timeout_s: float = 0.02,
        on_disconnect: Callable[[str], None] | None = None,
        on_connect: Callable[[str], None] | None = None,
        exclusive: bool = True,
        polled: bool = False,
        clock: Clock = time.monotonic,
    ) -> None:
        if not isinstance(baudrate, int) or baudrate <= 0:
            raise ValueError(f"baudrate must be a positive int, got {baudrate!r}")
        self.port_path = os.fspath(port_path)
        self.baudrate = baudrate
        self.reconnect = reconnect
        self.reconnect_interval_s = float(reconnect_interval_s)
        self.read_timeout_s = float(read_timeout_s)
        self.on_disconnect = on_disconnect
        self.on_connect = on_connect
        self.exclusive = exclusive
        # polled: the owner calls poll() (the control loop, every cycle) and
        # the thread only handles disconnects and reconnects.
        self.polled = polled
        self._clock = clock
        # Threadless (lockstep runs): poll() also does the keeper thread's
        # work (report a lost device, retry the port every
        # reconnect_interval_s on the clock), so nothing happens between polls.
        self._threadless = False
        self._retry_at = -math.inf
        self._hup_waiter: select.poll | None = None
        self._hup_fd: int | None = None
        # Held around every use of the port's descriptor and the parser by
        # poll() and around closing the port, so that the descriptor is never
        # read after close (or reused by another file). Taken before _lock.
        self._io_lock = threading.Lock()
        self._lost_reason = ""  # set by poll() when a read fails; the thread reports it
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._serial: serial.Serial | None = None
        self._stream = _new_stream()
        self._connected = False
        self._device_path: str | None = None
        self._disconnects = 0
        self._reconnects = 0
        self._last_error = ""
        self._angle: WitAngle | None = None
        self._gyro: WitGyro | None = None
        self._accel: WitAccel | None = None
        self._quat: WitQuaternion | None = None
        self._received_at: dict[str, float | None] = {k: None for k in IMU_KINDS}

    # -- open / close ------------------------------------------------------
    def _open_port(self) -> serial.Serial:
        path = self.port_path
        if not os.path.exists(path):  # also catches a dangling by-id symlink
            raise ImuOpenError(f"IMU serial port {path} does not exist")
        try:
            port = serial.Serial(
                path,
                self.baudrate,
                timeout=self.read_timeout_s,
                exclusive=self.exclusive,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise ImuOpenError(
                f"cannot open IMU serial port {path} at {self.baudrate} baud: {_one_line(exc)}"
            ) from exc
        with self._lock:
            self._device_path = os.path.realpath(path)
        return port

    def open(self, *, require_present: bool = True, wait_s: float = 0.0,
             threaded: bool = True) -> WitImuClient:
        """Open the port and start the reader thread.

        A port that is missing or cannot be opened is retried every 0.1 s for
        up to ``wait_s`` (a device still enumerating, a virtual robot still
        starting); after that, :class:`ImuOpenError`. With
        ``require_present=False`` a missing device is not an error: the
        reader starts disconnected and connects when the device appears.
        ``threaded=False`` (polled mode only; lockstep runs) starts no thread:
        :meth:`poll` then also handles disconnects and reconnects.
        """
        if self._thread is not None or self._threadless:
            return self
        if not threaded and not self.polled:
            raise ValueError("a WitImuClient without a thread must be polled (polled=True)")
        port: serial.Serial | None
        deadline = time.monotonic() + max(0.0, wait_s)
        while True:
            try:
                port = self._open_port()
                break
            except ImuOpenError as exc:
                left = deadline - time.monotonic()
                if require_present and left > 0:
                    time.sleep(min(0.1, left))
                    continue
                if require_present:
                    if wait_s > 0:
                        raise ImuOpenError(f"{exc} (waited {wait_s:g} s)") from exc.__cause__
                    raise
                port = None
                with self._lock:
                    self._last_error = str(exc)
                break
        with self._lock:
            self._serial = port
            self._connected = port is not None
        self._stop.clear()
        if not threaded:
            self._threadless = True
            self._retry_at = self._clock() + self.reconnect_interval_s
            return self
        if self.polled:
            self._thread = threading.Thread(target=self._keep, name="wit-imu-keeper",
                                            daemon=True)
        else:
            self._thread = threading.Thread(target=self._run, name="wit-imu-reader",
                                            daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._threadless = False
        with self._io_lock:
            with self._lock:
                port, self._serial = self._serial, None
                self._connected = False
            if port is not None:
                try:
                    port.close()
                except (serial.SerialException, OSError):
                    pass

    @property
    def connected(self) -> bool:
        with self._lock:
            return self._connected

    # -- reader thread -----------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                port = self._serial
            if port is None:
                if not self._try_reconnect():
                    if not self.reconnect:
                        return
                    self._stop.wait(self.reconnect_interval_s)
                continue
            try:
                data = self._read_burst(port)
            except (serial.SerialException, OSError, TypeError, ValueError) as exc:
                # TypeError/ValueError: pyserial internals after the fd went away.
                self._disconnected(_one_line(exc))
                if not self.reconnect:
                    return
                continue
            if data:
                self._ingest(data, self._clock())

    # -- polled mode ---------------------------------------------------------
    def poll(self) -> int:
        """Polled mode: take what the device has sent since the last call,
        without blocking; returns the number of bytes. A failed read is
        handed to the thread (which logs, calls on_disconnect and reconnects)
        and never raises here. Threadless, it first does the thread's work
        (see _keep_inline)."""
        if self._threadless:
            self._keep_inline()
        with self._io_lock:
            port = self._serial
            if port is None or self._lost_reason:
                return 0
            try:
                # pyserial's descriptor is O_NONBLOCK, and a tty in raw mode
                # with VMIN = 0 returns b'' when nothing is there.
                data = os.read(port.fd, _READ_CHUNK)
            except BlockingIOError:
                return 0
            except (OSError, TypeError, ValueError) as exc:  # EIO: the device went away
                self._lost_reason = _one_line(exc) or "read failed"
                return 0
            if data:
                self._ingest(data, self._clock())
            return len(data)

    def _keep_inline(self) -> None:
        # The keeper thread's work, done by the poller itself (threadless).
        reason = self._lost_reason
        port = self._serial
        fd = getattr(port, "fd", None) if port is not None else None
        if not reason and isinstance(fd, int):
            # A hung-up pty or adapter reads as b'' (as does a quiet one):
            # ask for POLLHUP without waiting, as the keeper thread does. One
            # poll object per descriptor, not one per call.
            if self._hup_fd != fd:
                self._hup_waiter = select.poll()
                self._hup_waiter.register(fd, 0)
                self._hup_fd = fd
            if self._hup_waiter.poll(0):
                reason = "device hung up (disconnected)"
        if reason:
            self._disconnected(reason)
            self._retry_at = self._clock() + self.reconnect_interval_s
            return
        if self._serial is None and self.reconnect and self._clock() >= self._retry_at:
            if not self._try_reconnect():
                self._retry_at = self._clock() + self.reconnect_interval_s

    def _keep(self) -> None:
        # Polled mode's thread: (re)connects; notices a hang-up (POLLHUP on
        # the descriptor: an unplugged adapter, a closed pty) and a read that
        # poll() saw fail, and reports them as the reader thread would.
        waiter = select.poll()
        registered: int | None = None
        while not self._stop.is_set():
            with self._lock:
                port = self._serial
            if port is None:
                if registered is not None:
                    waiter.unregister(registered)
                    registered = None
                if not self._try_reconnect():
                    if not self.reconnect:
                        return
                    self._stop.wait(self.reconnect_interval_s)
                continue
            if registered is None:
                registered = port.fd
                waiter.register(registered, 0)  # no events asked: hang-up and errors only
            hung_up = waiter.poll(self.reconnect_interval_s * 1e3)
            if self._stop.is_set():
                return
            reason = self._lost_reason
            if not reason and hung_up:
                reason = "device hung up (disconnected)"
            if not reason:
                continue
            waiter.unregister(registered)
            registered = None
            self._disconnected(reason)
            if not self.reconnect:
                return

    def _read_burst(self, port: serial.Serial) -> bytes:
        """What the device has sent, after waiting up to read_timeout_s for the
        first byte (b'' if nothing came).

        One select() and one read() on the descriptor per burst: pyserial's
        read(1) + in_waiting + read(n) costs three times the system calls and
        Python for the same bytes, ~100 us per burst at 200 bursts/s.
        """
        fd = getattr(port, "fd", None)
        if not isinstance(fd, int):  # not a POSIX port: pyserial's way
            data = port.read(1)
            waiting = port.in_waiting if data else 0
            return data + port.read(waiting) if waiting else data
        if not select.select((fd,), (), (), self.read_timeout_s)[0]:
            return b""
        data = os.read(fd, _READ_CHUNK)
        if not data:  # readable but empty: the device went away (as pyserial says)
            raise serial.SerialException("device reports readiness to read but returned no "
                                         "data (device disconnected or multiple access on "
                                         "port?)")
        return data

    def _ingest(self, data: bytes, now: float) -> None:
        # The stream keeps the packets (one call, the GIL held: readers in
        # other threads see whole packets); waiters are woken if any came.
        if self._stream.feed(data, now):
            with self._cond:
                self._cond.notify_all()

    def _sync_locked(self) -> None:
        # The stream's latest packets as packet objects (built only when one
        # is newer than what is held). Called with self._lock held.
        stream, at = self._stream, self._received_at
        for k, kind, cls in _STREAM_KINDS:
            t = stream.received_at(k)
            if t is not None and t != at[kind]:
                at[kind] = t
                p = cls.from_raw(stream.words(k))
                if kind == "accel":
                    self._accel = p
                elif kind == "gyro":
                    self._gyro = p
                elif kind == "angle":
                    self._angle = p
                else:
                    self._quat = p

    def parser_stats(self) -> WitParserStats:
        """The stream's counters (packets, bad checksums, dropped bytes,
        unknown types, bytes fed)."""
        s = self._stream
        return WitParserStats(int(s.packets), int(s.bad_checksums), int(s.dropped_bytes),
                              int(s.unknown_types), int(s.bytes_fed))

    def _disconnected(self, reason: str) -> None:
        with self._io_lock:
            with self._lock:
                port, self._serial = self._serial, None
                self._connected = False
                self._disconnects += 1
                self._last_error = reason
            self._stream.reset()
            if port is not None:
                try:
                    port.close()
                except (serial.SerialException, OSError):
                    pass
            self._lost_reason = ""
        log.warning("IMU %s disconnected: %s", self.port_path, reason)
        self._callback(self.on_disconnect, reason)

    def _try_reconnect(self) -> bool:
        try:
            port = self._open_port()
        except ImuOpenError as exc:
            with self._lock:
                self._last_error = str(exc)
            return False
        with self._lock:
            first = self._disconnects == 0 and self._reconnects == 0 and not self._connected
            self._serial = port
            self._connected = True
            if not first:
                self._reconnects += 1
            device = self._device_path or self.port_path
        log.info("IMU %s connected (%s)", self.port_path, device)
        self._callback(self.on_connect, device)
        return True

    def _callback(self, fn: Callable[[str], None] | None, arg: str) -> None:
        if fn is None:
            return
        try:
            fn(arg)
        except Exception:
            log.exception("IMU callback %r failed", fn)

    # -- state -------------------------------------------------------------
    def wait_for(self, kind: str, timeout_s: float, *, newer_than: float | None = None) -> bool:
        """Block until a ``kind`` packet newer than ``newer_than`` (start-up/tests)."""
        if kind not in IMU_KINDS:
            raise ValueError(f"unknown IMU kind {kind!r}")
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                self._sync_locked()
                at = self._received_at[kind]
                if at is not None and (newer_than is None or at > newer_than):
                    return True
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(remaining)

    def latest_yaw(self) -> tuple[float, float, float]:
        """``(yaw_rad, yaw_rate_rad_s, age_s)`` for a control loop that reads
        every cycle: the latest yaw and z rate, and the age of the older of the
        two packets [s]; ``(nan, nan, inf)`` while disconnected or before both
        have arrived. One lock, no snapshot object (``snapshot()`` also copies
        the parser statistics)."""
        with self._lock:
            connected = self._connected
        if not connected:
            return math.nan, math.nan, math.inf
        return self._stream.latest_yaw(self._clock())  # type: ignore[no-any-return]

    def snapshot(self) -> ImuState:
        with self._lock:
            self._sync_locked()
            angle, gyro, accel, quat = self._angle, self._gyro, self._accel, self._quat
            stats = self.parser_stats()
            temperature = (
                gyro.temperature_c
                if gyro is not None
                else (accel.temperature_c if accel is not None else math.nan)
            )
            return ImuState(
                stamp=self._clock(),
                connected=self._connected,
                yaw_rad=angle.yaw_rad if angle is not None else math.nan,
                yaw_rate_rad_s=gyro.rate_rad_s[2] if gyro is not None else math.nan,
                roll_rad=angle.roll_rad if angle is not None else math.nan,
                pitch_rad=angle.pitch_rad if angle is not None else math.nan,
                rate_rad_s=gyro.rate_rad_s if gyro is not None else _NAN3,
                accel_m_s2=accel.accel_m_s2 if accel is not None else _NAN3,
                temperature_c=temperature,
                quaternion=quat.q if quat is not None else None,
                received_at=MappingProxyType(dict(self._received_at)),
                port_path=self.port_path,
                device_path=self._device_path,
                disconnects=self._disconnects,
                reconnects=self._reconnects,
                packets=stats.packets,
                bad_checksums=stats.bad_checksums,
                dropped_bytes=stats.dropped_bytes,
                unknown_types=stats.unknown_types,
                last_error=self._last_error,
            )

    def __repr__(self) -> str:
        return f"WitImuClient({self.port_path!r}, baudrate={self.baudrate})"


__all__ = ["WitImuClient"]
