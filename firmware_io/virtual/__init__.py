"""Firmware-side emulators for hardware-in-the-loop runs (virtual CAN bus, pty).

``VirtualRobot`` (two drives + IMU + slipd's traction plant) is imported on
first use: it needs slipd's compiled core, the other emulators do not.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from firmware_io.virtual.imu import VirtualWitImu
from firmware_io.virtual.odrive import VirtualODrive, VirtualODriveState

if TYPE_CHECKING:
    from firmware_io.virtual.robot import VirtualRobot

__all__ = ["VirtualODrive", "VirtualODriveState", "VirtualRobot", "VirtualWitImu"]


def __getattr__(name: str) -> Any:
    if name == "VirtualRobot":
        from firmware_io.virtual.robot import VirtualRobot

        return VirtualRobot
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
