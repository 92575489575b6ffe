"""Device I/O for slipd: ODrive CAN Simple, WIT serial IMU, and virtual firmware.

Pure Python (python-can, pyserial); never imports slipd's compiled core.

Subpackages:
    firmware_io.odrive   CAN Simple codec and host-side axis client
    firmware_io.imu      WIT standard protocol codec, stream parser, serial client
    firmware_io.virtual  firmware-side emulators for hardware-in-the-loop tests
"""

__all__ = ["__version__"]
__version__ = "0.1.0"
