"""A WIT-protocol IMU on a pseudo-terminal, for hardware-in-the-loop tests.

``VirtualWitImu`` owns a pty pair (``os.openpty``; slave in raw mode). The
slave's ``/dev/pts/N`` is what a USB-serial adapter's ``/dev/ttyUSB0`` is to
pyserial. Because a pty cannot be "replugged" under the same name, the
device is also published as a symlink at a stable path (``link_path``,
default ``<private temp dir>/imu0``), the way udev publishes
``/dev/serial/by-id/...``: ``unplug()`` closes the pty and removes the link,
``replug()`` creates a new pty and points the link at it. A client that
opens ``link_path`` and re-resolves it on reconnect follows the device.

Packets (0x51 accel, 0x52 gyro, 0x53 angles by default; 0x59 optional) are
written as one burst per period at ``rate_hz``. Values come from
``set_state(...)`` or from a ``source`` callback returning
``(yaw_rad, yaw_rate_rad_s)``. Baud-rate pacing is not emulated (a pty moves
bytes instantly); writes are non-blocking and bytes the pty cannot take are
counted as dropped.

Fault injection: ``pause()`` / ``resume()``, ``inject_garbage(...)``,
``corrupt_next(n)`` (bad checksums), ``unplug()`` / ``replug()``.
"""

from __future__ import annotations

import logging
import math
import os
import random
import shutil
import tempfile
import threading
import time
import tty
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from firmware_io.clock import Clock
from firmware_io.imu.wit import (
    STANDARD_GRAVITY,
    TYPE_ACCEL,
    TYPE_ANGLE,
    TYPE_GYRO,
    TYPE_QUATERNION,
    WitAccel,
    WitAngle,
    WitGyro,
    WitQuaternion,
)

log = logging.getLogger("hil.imu")

YawSource = Callable[[], tuple[float, float]]


@dataclass(frozen=True)
class VirtualImuCounters:
    packets_sent: int
    bytes_sent: int
    bytes_dropped: int
    bad_checksums_sent: int
    garbage_bytes_sent: int
    plugs: int  # ptys created (1 + replugs)


class VirtualWitImu:
    """Emulated WIT IMU writing to a pty. See the module docstring."""

    def __init__(
        self,
        rate_hz: float = 100.0,
        *,
        types: Iterable[int] = (TYPE_ACCEL, TYPE_GYRO, TYPE_ANGLE),
        link_path: str | os.PathLike[str] | None = None,
        source: YawSource | None = None,
        version: int = 0x1234,
        seed: int | None = None,
        clock: Clock = time.monotonic,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        self.types = tuple(types)
        for t in self.types:
            if t not in (TYPE_ACCEL, TYPE_GYRO, TYPE_ANGLE, TYPE_QUATERNION):
                raise ValueError(f"unsupported WIT packet type 0x{t:02X}")
        self.rate_hz = float(rate_hz)
        self.version = version
        self._rng = random.Random(seed)
        self._clock = clock
        self._next_t: float | None = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._own_dir: str | None = None
        if link_path is None:
            self._own_dir = tempfile.mkdtemp(prefix="virtual-imu-")
            link_path = os.path.join(self._own_dir, "imu0")
        self.link_path = os.fspath(link_path)
        self._master: int | None = None
        self._slave: int | None = None
        self._path: str | None = None
        self._source = source
        self._yaw = 0.0
        self._yaw_rate = 0.0
        self._roll = 0.0
        self._pitch = 0.0
        self._accel = (0.0, 0.0, STANDARD_GRAVITY)
        self._temperature = 25.0
        self._paused = False
        self._corrupt = 0
        self._packets = 0
        self._bytes = 0
        self._dropped = 0
        self._bad_sent = 0
        self._garbage = 0
        self._plugs = 0
        self._plug()

    # -- pty management ----------------------------------------------------
    def _plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        path = os.ttyname(slave)
        tmp = f"{self.link_path}.{os.getpid()}.tmp"
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        os.symlink(path, tmp)
        os.replace(tmp, self.link_path)  # atomic, like udev updating a by-id link
        with self._lock:
            self._master, self._slave, self._path = master, slave, path
            self._plugs += 1
        log.debug("virtual IMU plugged at %s -> %s", self.link_path, path)

    @property
    def path(self) -> str | None:
        """Current ``/dev/pts/N`` (None while unplugged)."""
        with self._lock:
            return self._path

    @property
    def plugged(self) -> bool:
        with self._lock:
            return self._master is not None

    def unplug(self) -> None:
        """Close both pty ends and remove the link: the reader gets EIO/EOF."""
        with self._lock:
            master, slave = self._master, self._slave
            self._master = self._slave = self._path = None
        try:
            os.unlink(self.link_path)
        except FileNotFoundError:
            pass
        for fd in (master, slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass

    def replug(self) -> str:
        """New pty, link updated. Returns the new ``/dev/pts/N``."""
        if self.plugged:
            self.unplug()
        self._plug()
        return self._path or ""

    # -- lifecycle ---------------------------------------------------------
    def start(self) -> VirtualWitImu:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="virtual-wit-imu", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop writing, close the pty and remove the link (and its temp dir)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.unplug()
        if self._own_dir is not None:
            shutil.rmtree(self._own_dir, ignore_errors=True)
            self._own_dir = None

    def __enter__(self) -> VirtualWitImu:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- motion ------------------------------------------------------------
    def set_state(
        self,
        yaw_rad: float | None = None,
        yaw_rate_rad_s: float | None = None,
        *,
        roll_rad: float | None = None,
        pitch_rad: float | None = None,
        accel_m_s2: tuple[float, float, float] | None = None,
        temperature_c: float | None = None,
    ) -> None:
        """Set the values sent from the next packet on (None = unchanged)."""
        with self._lock:
            if yaw_rad is not None:
                self._yaw = float(yaw_rad)
            if yaw_rate_rad_s is not None:
                self._yaw_rate = float(yaw_rate_rad_s)
            if roll_rad is not None:
                self._roll = float(roll_rad)
            if pitch_rad is not None:
                self._pitch = float(pitch_rad)
            if accel_m_s2 is not None:
                self._accel = tuple(float(a) for a in accel_m_s2)  # type: ignore[assignment]
            if temperature_c is not None:
                self._temperature = float(temperature_c)

    def set_source(self, source: YawSource | None) -> None:
        """``source() -> (yaw_rad, yaw_rate_rad_s)`` is called once per period."""
        with self._lock:
            self._source = source

    # -- fault injection ---------------------------------------------------
    def pause(self) -> None:
        """Stop sending (device alive but silent)."""
        with self._lock:
            self._paused = True

    def resume(self) -> None:
        with self._lock:
            self._paused = False

    def corrupt_next(self, count: int = 1) -> None:
        """Send the next ``count`` packets with a wrong checksum."""
        with self._lock:
            self._corrupt += int(count)

    def inject_garbage(self, data: bytes | int = 16) -> bytes:
        """Write garbage now: the given bytes, or that many random bytes.

        Random garbage contains no 0x55 so that the expected parser counts
        are deterministic; pass explicit bytes to test false-sync cases.
        """
        if isinstance(data, int):
            data = bytes(
                self._rng.choice([b for b in range(256) if b != 0x55]) for _ in range(data)
            )
        written = self._write(bytes(data))
        with self._lock:
            self._garbage += written
        return bytes(data)

    def counters(self) -> VirtualImuCounters:
        with self._lock:
            return VirtualImuCounters(
                self._packets,
                self._bytes,
                self._dropped,
                self._bad_sent,
                self._garbage,
                self._plugs,
            )

    # -- writer ------------------------------------------------------------
    def burst(self) -> bytes:
        """The bytes of one period's packets (advances the corrupt counter)."""
        with self._lock:
            source = self._source
        if source is not None:
            try:
                yaw, rate = source()
                self.set_state(yaw, rate)
            except Exception:
                log.exception("virtual IMU source failed")
        out = bytearray()
        with self._lock:
            for t in self.types:
                if t == TYPE_ACCEL:
                    pkt = WitAccel.from_si(self._accel, self._temperature).encode()
                elif t == TYPE_GYRO:
                    pkt = WitGyro.from_si((0.0, 0.0, self._yaw_rate), self._temperature).encode()
                elif t == TYPE_ANGLE:
                    pkt = WitAngle.from_si(
                        self._roll, self._pitch, self._yaw, self.version
                    ).encode()
                else:
                    pkt = WitQuaternion.from_si(_yaw_quaternion(self._yaw)).encode()
                if self._corrupt > 0:
                    self._corrupt -= 1
                    self._bad_sent += 1
                    pkt = pkt[:10] + bytes(((pkt[10] + 1) & 0xFF,))
                out += pkt
        return bytes(out)

    def _write(self, data: bytes) -> int:
        with self._lock:
            fd = self._master
            if fd is None:
                self._dropped += len(data)
                return 0
            try:
                n = os.write(fd, data)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError:
                n = 0
            self._bytes += n
            self._dropped += len(data) - n
            self._drain_locked(fd)
            return n

    def _drain_locked(self, fd: int) -> None:
        # Discard anything the host wrote (configuration commands).
        try:
            while os.read(fd, 4096):
                pass
        except OSError:
            pass

    def tick(self, now: float) -> bool:
        """Send one burst if one is due at ``now`` [s on the device's clock]
        (lockstep runs call this every step instead of starting the writer
        thread). Returns whether a burst was written."""
        period = 1.0 / self.rate_hz
        if self._next_t is None:
            self._next_t = now
        if now < self._next_t:
            return False
        self._next_t += period
        if self._next_t < now:  # fell behind: don't burst
            self._next_t = now + period
        with self._lock:
            paused = self._paused
        if paused:
            return False
        data = self.burst()
        if self._write(data) == len(data):
            with self._lock:
                self._packets += len(self.types)
        return True

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.tick(self._clock())
            except Exception:  # pragma: no cover - keep the device running
                log.exception("virtual IMU write failed")
            assert self._next_t is not None
            self._stop.wait(max(0.0, self._next_t - self._clock()))


def _yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0))


__all__ = ["VirtualImuCounters", "VirtualWitImu", "YawSource"]
