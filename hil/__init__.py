"""Hardware in the loop: the virtual devices and the lockstep rig.

The top layer: it may import ``slipd`` (the daemon, its plant and scenarios)
and ``firmware_io`` (the protocols the virtual devices speak), and nothing
beneath imports it back. ``odrive``, ``cia402`` and ``imu`` emulate the
drives' and the IMU's firmware (virtual CAN bus, pty), ``faulty_bus`` a bus
that fails, ``robot`` the whole robot on the traction plant, ``lockstep`` the
daemon and the robot on one simulated clock.

``VirtualRobot`` (two drives + IMU + slipd's traction plant) is imported on
first use: it needs slipd's compiled core, the other emulators do not.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hil.imu import VirtualWitImu
from hil.odrive import VirtualODrive, VirtualODriveState

if TYPE_CHECKING:
    from hil.robot import VirtualRobot

__all__ = ["VirtualODrive", "VirtualODriveState", "VirtualRobot", "VirtualWitImu"]


def __getattr__(name: str) -> Any:
    if name == "VirtualRobot":
        from hil.robot import VirtualRobot

        return VirtualRobot
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
