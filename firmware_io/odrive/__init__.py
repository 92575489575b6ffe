"""ODrive CAN Simple (firmware 0.6): strict codec and host-side axis client."""

from firmware_io.odrive.client import DriveSendError, ODriveAxis, ODriveSnapshot
from firmware_io.odrive.codec import (
    AxisState,
    ControlMode,
    InputMode,
    ODriveError,
    ProcedureResult,
    decode,
)

__all__ = [
    "AxisState",
    "ControlMode",
    "DriveSendError",
    "InputMode",
    "ODriveAxis",
    "ODriveError",
    "ODriveSnapshot",
    "ProcedureResult",
    "decode",
]
