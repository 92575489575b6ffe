"""Firmware-side emulators for hardware-in-the-loop runs (virtual CAN bus, pty)."""

from firmware_io.virtual.imu import VirtualWitImu
from firmware_io.virtual.odrive import VirtualODrive, VirtualODriveState

__all__ = ["VirtualODrive", "VirtualODriveState", "VirtualWitImu"]
