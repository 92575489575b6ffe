"""Protocol-neutral IMU interface and snapshot."""

from __future__ import annotations

import abc
import math
from collections.abc import Mapping
from dataclasses import dataclass

IMU_KINDS: tuple[str, ...] = ("angle", "gyro", "accel", "quaternion")


class ImuOpenError(RuntimeError):
    """The IMU's serial port could not be opened. The message is one line."""


@dataclass(frozen=True)
class ImuState:
    """Latest IMU values in SI units with monotonic receive times (None = never)."""

    stamp: float
    connected: bool
    yaw_rad: float  # nan until the first angle packet; wrapped to [-pi, pi)
    yaw_rate_rad_s: float  # z angular rate
    roll_rad: float
    pitch_rad: float
    rate_rad_s: tuple[float, float, float]
    accel_m_s2: tuple[float, float, float]
    temperature_c: float
    quaternion: tuple[float, float, float, float] | None
    received_at: Mapping[str, float | None]
    port_path: str
    device_path: str | None  # what port_path resolved to when last opened
    disconnects: int
    reconnects: int
    packets: int
    bad_checksums: int
    dropped_bytes: int
    unknown_types: int
    last_error: str

    def age(self, kind: str) -> float:
        if kind not in IMU_KINDS:
            raise ValueError(f"unknown IMU kind {kind!r} (one of {', '.join(IMU_KINDS)})")
        at = self.received_at.get(kind)
        return math.inf if at is None else max(0.0, self.stamp - at)


class Imu(abc.ABC):
    """An IMU read off the control path by a background reader.

    ``open()`` raises :class:`ImuOpenError` if the device is absent; after a
    successful open, a disconnect is reported (counter, callback, log) and
    the implementation keeps retrying until the device is back. A device
    that is connected but silent is not a disconnect: it shows as growing
    ages in ``snapshot()``.
    """

    @abc.abstractmethod
    def open(self) -> Imu:
        """Open the device and start the reader."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop the reader and close the device."""

    @abc.abstractmethod
    def snapshot(self) -> ImuState:
        """Thread-safe copy of the latest state."""

    def age(self, kind: str) -> float:
        return self.snapshot().age(kind)

    def is_stale(self, kind: str, timeout_s: float) -> bool:
        return self.age(kind) > timeout_s

    def __enter__(self) -> Imu:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["IMU_KINDS", "Imu", "ImuOpenError", "ImuState"]
