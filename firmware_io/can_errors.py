"""SocketCAN error frames (<linux/can/error.h>) as slipd reads them.

A CAN controller reports trouble on the bus as error frames: the error
classes are bits of the frame's id (``CAN_ERR_*``), details are in its 8
data bytes (data[1]: controller state; data[2..3]: protocol violation;
data[4]: transceiver; data[6], data[7]: TX and RX error counters when
``CAN_ERR_CNT`` is set). python-can's socketcan bus receives them by default
(``CAN_RAW_ERR_FILTER`` = all classes) as messages with ``is_error_frame``.

The constants below are the header's (tests/firmware_io/test_can_errors.py
compares them with /usr/include/linux/can/error.h where it is installed).
"""

from __future__ import annotations

from dataclasses import dataclass

# error classes: bits of the error frame's id
CAN_ERR_TX_TIMEOUT = 0x00000001
CAN_ERR_LOSTARB = 0x00000002
CAN_ERR_CRTL = 0x00000004
CAN_ERR_PROT = 0x00000008
CAN_ERR_TRX = 0x00000010
CAN_ERR_ACK = 0x00000020
CAN_ERR_BUSOFF = 0x00000040
CAN_ERR_BUSERROR = 0x00000080
CAN_ERR_RESTARTED = 0x00000100
CAN_ERR_CNT = 0x00000200

# data[1] with CAN_ERR_CRTL: controller state
CAN_ERR_CRTL_RX_OVERFLOW = 0x01
CAN_ERR_CRTL_TX_OVERFLOW = 0x02
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40

CLASS_NAMES: dict[int, str] = {
    CAN_ERR_TX_TIMEOUT: "tx-timeout", CAN_ERR_LOSTARB: "lost-arbitration",
    CAN_ERR_CRTL: "controller", CAN_ERR_PROT: "protocol", CAN_ERR_TRX: "transceiver",
    CAN_ERR_ACK: "no-ack", CAN_ERR_BUSOFF: "bus-off", CAN_ERR_BUSERROR: "bus-error",
    CAN_ERR_RESTARTED: "restarted", CAN_ERR_CNT: "counters",
}

# Bus states, as `ip -details link show` names them.
ERROR_ACTIVE = "error-active"
ERROR_WARNING = "error-warning"
ERROR_PASSIVE = "error-passive"
BUS_OFF = "bus-off"


@dataclass(frozen=True)
class CanErrorReport:
    """One error frame, decoded."""

    classes: tuple[str, ...]
    state: str | None          # the bus state it reports, None if it reports none
    tx_errors: int | None      # the controller's error counters (CAN_ERR_CNT)
    rx_errors: int | None

    def describe(self) -> str:
        parts = ["+".join(self.classes) or "unspecified"]
        if self.state is not None and self.state not in self.classes:
            parts.append(self.state)
        if self.tx_errors is not None:
            parts.append(f"tx errors {self.tx_errors}, rx errors {self.rx_errors}")
        return ", ".join(parts)


def decode_error_frame(can_id: int, data: bytes | bytearray) -> CanErrorReport:
    """An error frame's id (classes, without CAN_ERR_FLAG) and data as a report.
    Never raises: short data reads as zeros."""
    d = bytes(data).ljust(8, b"\0")
    classes = tuple(name for bit, name in CLASS_NAMES.items() if can_id & bit)
    state: str | None = None
    if can_id & CAN_ERR_BUSOFF:
        state = BUS_OFF
    elif can_id & CAN_ERR_CRTL:
        ctrl = d[1]
        if ctrl & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
            state = ERROR_PASSIVE
        elif ctrl & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING):
            state = ERROR_WARNING
        elif ctrl & CAN_ERR_CRTL_ACTIVE:
            state = ERROR_ACTIVE
    elif can_id & CAN_ERR_RESTARTED:
        state = ERROR_ACTIVE
    tx = rx = None
    if can_id & CAN_ERR_CNT:
        tx, rx = d[6], d[7]
    return CanErrorReport(classes, state, tx, rx)


def error_frame_id(*classes: int) -> int:
    """The id of an error frame of these classes (for tests and the virtual bus)."""
    out = 0
    for c in classes:
        out |= c
    return out


__all__ = [name for name in dir() if name.startswith(("CAN_ERR", "ERROR_"))] + [
    "BUS_OFF", "CLASS_NAMES", "CanErrorReport", "decode_error_frame", "error_frame_id"]
