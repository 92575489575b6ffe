"""Flight recorder: the last N seconds of per-cycle records in a ring buffer,
dumped to a file on every fault and on demand.

Recording a cycle is one attribute gather and one row store into memory
allocated at start, cheap enough for the 1 kHz loop. Files are written by the
supervisor's recording worker, never by the loop, and the live view and the
metrics endpoint (slipd.telemetry) read the buffer from threads of their own.

Recordings are MCAP files (slipd.telemetry.mcap_writer). The msgpack format
this module wrote before (FORMAT, VERSION) is still read by
:func:`read_recording` for one release (slipd 0.2 will drop it).
"""

from __future__ import annotations

import operator
import os
import struct
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from slipd.docfile import read_doc, write_doc

FORMAT = "slipd-recording"
VERSION = 1


class RecordingError(ValueError):
    """A recording file that cannot be read."""


class FlightRecorder:
    def __init__(self, fields: Sequence[str], rate_hz: float, seconds: float) -> None:
        if not fields:
            raise ValueError("a recorder needs at least one field")
        if not (rate_hz > 0 and seconds > 0):
            raise ValueError("rate_hz and seconds must be > 0")
        self.fields = tuple(fields)
        self.rate_hz = float(rate_hz)
        self.capacity = max(1, int(round(rate_hz * seconds)))
        self._get = operator.attrgetter(*self.fields)
        self._buf = np.zeros((self.capacity, len(self.fields)), dtype=np.float64)
        # One row packed straight into the buffer: a NumPy row assignment from
        # a tuple first discovers the tuple's dtype and shape, which costs
        # more than the copy itself.
        self._row = struct.Struct(f"={len(self.fields)}d")
        self._n = 0  # records written since start (monotonic)

    def record(self, source: object) -> None:
        """Store one cycle: every field read as an attribute of `source`."""
        row = self._get(source)
        at = (self._n % self.capacity) * self._row.size
        if len(self.fields) > 1:
            self._row.pack_into(self._buf, at, *row)
        else:
            self._row.pack_into(self._buf, at, row)
        self._n += 1

    def __len__(self) -> int:
        return min(self._n, self.capacity)

    @property
    def written(self) -> int:
        """Rows recorded since start (a reader's cursor: see rows_since)."""
        return self._n

    def rows_since(self, start: int) -> tuple[int, np.ndarray]:
        """(index of the first row returned, rows from it to the newest) as a
        copy, columns in ``fields`` order: the rows recorded since row
        ``start`` that the buffer still holds. For readers that follow the
        loop (slipd.telemetry); like snapshot(), the newest row may be half
        written, and the loop never waits."""
        n_end = self._n
        first = max(int(start), n_end - self.capacity, 0)
        idx = np.arange(first, n_end) % self.capacity
        return first, self._buf[idx].copy()

    def snapshot(self, seconds: float | None = None) -> dict[str, np.ndarray]:
        """The last `seconds` (default: all held) in time order, as columns.
        Taken while the loop records, the newest row may be half written: the
        loop is never made to wait for a reader."""
        n_end = self._n
        count = min(n_end, self.capacity)
        if seconds is not None:
            count = min(count, int(round(seconds * self.rate_hz)))
        idx = np.arange(n_end - count, n_end) % self.capacity
        data = self._buf[idx]  # fancy indexing copies: the one copy a dump takes
        return {f: data[:, i] for i, f in enumerate(self.fields)}

    def dump(self, path: str | os.PathLike[str], reason: str,
             seconds: float | None = None, meta: Mapping[str, Any] | None = None) -> Path:
        cols = self.snapshot(seconds)
        write_recording(path, cols, self.rate_hz, reason, meta)
        return Path(path)


# Readable by the daemon's group (slipctl record copies it out as the
# operator); the unit's UMask=0027 keeps everyone else out.
RECORDING_MODE = 0o640


def write_recording(path: str | os.PathLike[str], columns: Mapping[str, np.ndarray],
                    rate_hz: float, reason: str, meta: Mapping[str, Any] | None = None) -> None:
    write_doc(path, FORMAT, VERSION, {
        "rate_hz": float(rate_hz),
        "reason": reason,
        "written_unix_s": time.time(),
        "meta": dict(meta or {}),
        "fields": list(columns),
        "n": int(len(next(iter(columns.values())))) if columns else 0,
        # Columns as little-endian float64 bytes: compact and exact.
        "data": {k: np.asarray(v, dtype="<f8").tobytes() for k, v in columns.items()},
    }, mode=RECORDING_MODE)


LEGACY_NOTE = ("msgpack recordings are deprecated: slipd 0.1 still reads them, 0.2 will not; "
               "recordings are MCAP files now")


def read_recording(path: str | os.PathLike[str]) -> dict[str, Any]:
    """{'rate_hz', 'reason', 'meta', 'columns': {field: ndarray}, 'format'}
    of an MCAP recording (its first run; all of them under 'runs') or of the
    deprecated msgpack format ('format': 'msgpack'); RecordingError on
    anything that is not a slipd recording."""
    from slipd.telemetry.mcap_reader import is_mcap, read_mcap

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
