"""Device I/O for slipd: ODrive CAN Simple, CiA 402, WIT serial IMU.

Python (python-can, pyserial, canopen) with the compiled core beneath it
(``slipd_core``: batched frame I/O, the drive link, the WIT stream parser),
imported where it is used and optional; never imports ``slipd``, the package
above (tests/core/test_layers.py). The virtual devices are in ``hil``.

Subpackages:
    firmware_io.odrive   CAN Simple codec and host-side axis client
    firmware_io.cia402   CiA 402 drives on canopen
    firmware_io.imu      WIT standard protocol codec, stream parser, serial client
"""

__all__ = ["__version__"]
__version__ = "0.1.0"
