"""Reading a slipd recording back into the flight recorder's columns.

Recordings are MCAP files (:mod:`slipd.telemetry.mcap_writer` writes them,
:mod:`slipd.telemetry.mcap_reader` reads them). Files in the msgpack format
slipd wrote before MCAP (:data:`FORMAT`, :data:`VERSION`) are still read,
with :data:`LEGACY_NOTE` for the user; :func:`write_msgpack_recording`
writes one (for tests of that path: the daemon writes MCAP only).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from slipd.docfile import read_doc, write_doc
from slipd.telemetry.mcap_reader import RecordingError, is_mcap, read_mcap
from slipd.telemetry.mcap_writer import RECORDING_MODE

FORMAT = "slipd-recording"
VERSION = 1

LEGACY_NOTE = ("msgpack recordings are deprecated: slipd 0.1 still reads them, 0.2 will not; "
               "recordings are MCAP files now")


def read_recording(path: str | os.PathLike[str]) -> dict[str, Any]:
    """{'rate_hz', 'reason', 'meta', 'columns': {field: ndarray}, 'format'}
    of an MCAP recording (its first run; all of them under 'runs') or of the
    deprecated msgpack format ('format': 'msgpack'); RecordingError on
    anything that is not a slipd recording."""
    if is_mcap(path):
        return read_mcap(path)
    doc = read_doc(path, FORMAT, VERSION, RecordingError, "recording")
    n = doc.get("n")
    cols = {}
    for k, b in (doc.get("data") or {}).items():
        a = np.frombuffer(b, dtype="<f8")
        if a.shape[0] != n:
            raise RecordingError(f"{path}: column {k} has {a.shape[0]} rows, expected {n}")
        cols[k] = a
    run = {"rate_hz": doc["rate_hz"], "reason": doc.get("reason", ""),
           "meta": doc.get("meta", {}), "columns": cols}
    return {**run, "runs": {"": run}, "format": "msgpack"}


def write_msgpack_recording(path: str | os.PathLike[str], columns: Mapping[str, np.ndarray],
                            rate_hz: float, reason: str,
                            meta: Mapping[str, Any] | None = None) -> None:
    """A recording in the deprecated msgpack format (columns as
    little-endian float64 bytes; ``rate_hz`` [Hz])."""
    write_doc(path, FORMAT, VERSION, {
        "rate_hz": float(rate_hz),
        "reason": reason,
        "written_unix_s": time.time(),
        "meta": dict(meta or {}),
        "fields": list(columns),
        "n": int(len(next(iter(columns.values())))) if columns else 0,
        "data": {k: np.asarray(v, dtype="<f8").tobytes() for k, v in columns.items()},
    }, mode=RECORDING_MODE)


__all__ = ["FORMAT", "LEGACY_NOTE", "VERSION", "RecordingError", "read_recording",
           "write_msgpack_recording"]
