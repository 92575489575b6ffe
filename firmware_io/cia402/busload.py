"""CAN bus load of the CiA 402 cyclic traffic slipd sets up.

A classic (CAN 2.0A, 11-bit id) data frame with n data bytes is 47 + 8 n
bits on the wire (start of frame, arbitration, control, CRC, ACK, end of
frame, the 3-bit intermission); bit stuffing adds at most
floor((34 + 8 n - 1) / 4) bits (the 34 + 8 n bits from start of frame to
the CRC are stuffed, one bit after five equal ones, worst case every
fourth). At 1 Mbit/s an 8-byte frame is 111 bits nominal, 135 worst case
(111-135 us), as CiA and the brief say.

Per control cycle and per wheel axis slipd's mapping sends one RPDO
(controlword + target torque: 4 bytes, 6 with torque offset) and two TPDOs
(statusword + velocity + torque: 8 bytes; position + mode display:
5 bytes), plus one SYNC (0 bytes) per cycle when slipd produces it;
heartbeats (1 byte) of the drives every 0.1 s and of slipd every 0.05 s.
The DC link voltage 0x6079 adds, per node with a TPDO for it, one 4-byte
TPDO every ``dc_link_every`` SYNCs, and per node read over SDO instead an
8-byte request and its 8-byte answer every ``dc_link_sdo_period_s``: at
1 kHz with one per 0.1 s, 0.16 % of 1 Mbit/s for two one-axis nodes.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_io.bus import can_frame_bits

MAX_LOAD = 0.90  # a configuration needing more of the bus than this is refused


def frame_bits(n_bytes: int, *, worst: bool = True) -> int:
    """Bits one classic 11-bit-id data frame of ``n_bytes`` occupies
    (firmware_io.bus.can_frame_bits, the one formula slipd uses)."""
    return can_frame_bits(n_bytes, stuffing=worst)


@dataclass(frozen=True)
class BusLoad:
    nominal: float      # share of the bus without stuffing (0..)
    worst: float        # with worst-case stuffing
    frames_per_s: float


def cyclic_load(rate_hz: float, bitrate: int, torque_offset: bool = False, *,
                axes: int = 2, sync: bool = True, nodes: int = 2,
                drive_heartbeat_s: float = 0.1, master_heartbeat_s: float = 0.05,
                dc_link_tpdo_nodes: int = 0, dc_link_every: int = 100,
                dc_link_sdo_nodes: int = 0, dc_link_sdo_period_s: float = 0.1) -> BusLoad:
    """The bus share of slipd's CiA 402 traffic at ``rate_hz`` on a bus of
    ``bitrate`` bit/s."""
    per_cycle = [6 if torque_offset else 4, 8, 5] * axes + ([0] if sync else [])
    per_s = [(n, rate_hz) for n in per_cycle]
    if dc_link_tpdo_nodes:
        per_s.append((4, dc_link_tpdo_nodes * rate_hz / dc_link_every))
    if dc_link_sdo_nodes and dc_link_sdo_period_s > 0:
        per_s.append((8, 2 * dc_link_sdo_nodes / dc_link_sdo_period_s))
    per_s += [(1, nodes / drive_heartbeat_s)]
    if master_heartbeat_s > 0:
        per_s.append((1, 1.0 / master_heartbeat_s))
    nominal = sum(frame_bits(n, worst=False) * f for n, f in per_s) / bitrate
    worst = sum(frame_bits(n) * f for n, f in per_s) / bitrate
    return BusLoad(nominal, worst, sum(f for _, f in per_s))


def dc_link_every(health_poll_period_s: float, rate_hz: float) -> int:
    """SYNCs per DC link TPDO: one per health poll period, within 1-240 (CiA
    301's synchronous transmission types); 0 when health reporting is off."""
    if health_poll_period_s <= 0:
        return 0
    return max(1, min(240, round(health_poll_period_s * rate_hz)))


def measured_load(frames: list[tuple[int, int]], seconds: float, bitrate: int) -> BusLoad:
    """The load of frames seen on a bus, ``(can_id, n_data_bytes)`` each,
    over ``seconds``."""
    nominal = sum(frame_bits(n, worst=False) for _, n in frames) / seconds / bitrate
    worst = sum(frame_bits(n) for _, n in frames) / seconds / bitrate
    return BusLoad(nominal, worst, len(frames) / seconds)


__all__ = ["MAX_LOAD", "BusLoad", "cyclic_load", "dc_link_every", "frame_bits",
           "measured_load"]
