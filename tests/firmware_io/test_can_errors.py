"""firmware_io.can_errors against the kernel's own header where installed,
and the decoding of the reports the daemon acts on."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from firmware_io import can_errors as ce

HEADER = Path("/usr/include/linux/can/error.h")


@pytest.mark.skipif(not HEADER.exists(), reason="no <linux/can/error.h> here")
def test_constants_are_the_kernel_headers() -> None:
    defs = dict(re.findall(r"#define\s+(CAN_ERR_\w+)\s+(0x[0-9A-Fa-f]+)U?", HEADER.read_text()))
    ours = {n: getattr(ce, n) for n in dir(ce) if n.startswith("CAN_ERR_")}
    assert ours
    for name, value in ours.items():
        assert int(defs[name], 16) == value, name


def test_reports() -> None:
    r = ce.decode_error_frame(ce.CAN_ERR_BUSOFF, b"")
    assert r.state == ce.BUS_OFF and r.classes == ("bus-off",)
    r = ce.decode_error_frame(ce.CAN_ERR_CRTL | ce.CAN_ERR_CNT,
                              bytes([0, ce.CAN_ERR_CRTL_RX_WARNING, 0, 0, 0, 0, 96, 97]))
    assert r.state == ce.ERROR_WARNING and (r.tx_errors, r.rx_errors) == (96, 97)
    assert ce.decode_error_frame(ce.CAN_ERR_RESTARTED, bytes(8)).state == ce.ERROR_ACTIVE
    r = ce.decode_error_frame(ce.CAN_ERR_ACK | ce.CAN_ERR_PROT, bytes(8))
    assert r.state is None and r.describe() == "protocol+no-ack"
