"""Telemetry where robot engineers already look.

Every module here reads the flight recorder's ring buffer
(:class:`slipd.recorder.FlightRecorder`) from a thread of its own; the loop
thread only ever writes its one row per cycle, as before.

==========================  ===================================================
``channels``                topics, their fields and JSON schemas (Foxglove
                            well-known schemas for poses, transforms, logs)
``mcap_writer``             recordings as MCAP files (Zstd chunks, metadata)
``mcap_reader``             MCAP recordings back into recorder columns
``recordings``              read_recording: MCAP, or the older msgpack format
``ring``                    a reader's cursor over the ring buffer
``live``                    the Foxglove WebSocket live view (``[telemetry]``
                            extra: foxglove-sdk)
``metrics_server``          the Prometheus endpoint (``[telemetry]`` extra:
                            prometheus-client)
==========================  ===================================================
"""

from __future__ import annotations

import ipaddress


def is_loopback(address: str) -> bool:
    """True for an address that only this machine can reach (127.0.0.0/8,
    ::1, "localhost")."""
    if address == "localhost":
        return True
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


__all__ = ["is_loopback"]
