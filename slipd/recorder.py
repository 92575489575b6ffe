"""Flight recorder: the last N seconds of per-cycle records in a ring buffer,
written to a file on every fault and on demand.

Recording a cycle is one attribute gather and one row store into memory
allocated at start, cheap enough for the 1 kHz loop. Files are written by the
supervisor's recording worker, never by the loop, and the live view and the
metrics endpoint (slipd.telemetry) read the buffer from threads of their own.

Recordings are MCAP files (slipd.telemetry.mcap_writer); reading them back
is slipd.telemetry.recordings' job.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Sequence

import numpy as np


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
