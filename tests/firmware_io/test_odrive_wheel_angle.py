"""ODriveAxis.wheel_angle_rad (what the 50 Hz odometry request reads) gives
snapshot()'s angle to the bit, and NaN before the first encoder estimate."""

from __future__ import annotations

import math
import struct

import pytest

from firmware_io.odrive.client import ODriveAxis
from firmware_io.odrive.codec import EncoderEstimates
from firmware_io.poller import BusPoller

ENC = struct.Struct("<ff")


@pytest.mark.parametrize(("direction", "gear_ratio"), [(1, 1.0), (-1, 1.0), (1, 9.0), (-1, 3.5)])
def test_wheel_angle_accessor_equals_the_snapshot(make_bus, direction, gear_ratio):
    bus = make_bus()
    axis = ODriveAxis(bus, 5, notifier=BusPoller(bus), direction=direction,
                      gear_ratio=gear_ratio)
    try:
        assert math.isnan(axis.wheel_angle_rad()) and math.isnan(axis.snapshot().wheel_angle_rad)
        arb = 5 << 5 | EncoderEstimates.CMD_ID
        for pos in (0.0, 1.25, -3.7, 1234.5678):
            axis._on_frame(arb, ENC.pack(pos, 0.5), False)
            assert axis.wheel_angle_rad() == axis.snapshot().wheel_angle_rad
    finally:
        axis.close()


def test_wheel_angle_accessor_reads_the_link_when_one_is_attached(make_bus):
    """With the core's link attached the encoder frames stay in the link; the
    accessor still gives snapshot()'s angle, not a stale one."""
    from firmware_io.odrive.link import OdriveWheelLink

    bus = make_bus()
    left = ODriveAxis(bus, 1, 9.0, 0.08)
    right = ODriveAxis(bus, 2, 9.0, 0.08, direction=-1)
    link = OdriveWheelLink(left, right)
    try:
        for pos in (0.5, -2.25, 77.0):
            for axis in (left, right):
                arb = axis.node_id << 5 | EncoderEstimates.CMD_ID
                axis._on_frame(arb, ENC.pack(pos, 0.5), False)
                assert axis.wheel_angle_rad() == axis.snapshot().wheel_angle_rad
                assert axis.wheel_angle_rad() == pytest.approx(
                    pos * axis.direction * 2 * math.pi / 9.0, rel=1e-6)
    finally:
        link.close()
        left.close()
        right.close()
