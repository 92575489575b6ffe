"""The hardware boundary of a wheel pair, whatever the drives' protocol: the
core's drive link for two ODrive axes (firmware_io.odrive.link) or two
CiA 402 axes (firmware_io.cia402.link)."""

from __future__ import annotations

from typing import Any

from firmware_io.cia402.client import Cia402Axis
from firmware_io.cia402.link import Cia402WheelLink
from firmware_io.cia402.link import link_for as _cia402_link_for
from firmware_io.odrive.link import OdriveWheelLink
from firmware_io.odrive.link import link_for as _odrive_link_for

WheelLink = OdriveWheelLink | Cia402WheelLink


def link_for(left: Any, right: Any) -> WheelLink | None:
    """The link of two drives of one protocol on one bus (None: drives of
    two kinds, other drives, no core, or a pair the link cannot hold)."""
    if isinstance(left, Cia402Axis):
        return _cia402_link_for(left, right)
    return _odrive_link_for(left, right)


__all__ = ["WheelLink", "link_for"]
