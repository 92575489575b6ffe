"""IMU access: protocol-neutral interface and the WIT standard serial protocol."""

from firmware_io.imu.base import Imu, ImuOpenError, ImuState
from firmware_io.imu.client import WitImuClient
from firmware_io.imu.wit import WitParser, decode_packet

__all__ = ["Imu", "ImuOpenError", "ImuState", "WitImuClient", "WitParser", "decode_packet"]
