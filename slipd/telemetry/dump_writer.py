"""Recordings written by a child process, so that the daemon's process spends
only the ring's snapshot and the hand-over on one.

The pure-Python ``mcap`` writer takes seconds of CPU for a 30 s ring buffer
and holds the GIL while it runs: in the daemon's process it starves the
control loop (the controlled stop that the fault dump records could be late
enough to be escalated). Here the supervisor's recording worker thread starts
``python -m slipd.telemetry.dump_writer`` and hands it, through its stdin,

1. one line of JSON: the file's path and everything
   :func:`slipd.telemetry.mcap_writer.write_mcap` takes besides the columns
   (metadata values already encoded as the writer stores them, so the child
   writes the same bytes as a call in this process would);
2. the columns as raw little-endian float64: a snapshot's table as it is
   (row after row, no copy), other columns one after the other.

The worker thread then only waits (in ``os.write`` and ``waitpid``, neither
holding the GIL). The child writes the file as write_mcap always does (a
temporary beside it, renamed into place), reports the message counts as one
line of JSON on its stdout and exits. A child that fails, dies or overruns
:data:`WRITE_TIMEOUT_S` leaves no file under the final name: its temporary is
removed and :class:`WriterError` says why in one line.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from slipd.telemetry.mcap_writer import metadata_value

# Generous: a 30 s dump at 1 kHz takes ~5 s of one core; a child still
# running after this is stuck, and is killed.
WRITE_TIMEOUT_S = 300.0
# Not niced: what protects the loop is that the child does not share its
# GIL (and SCHED_FIFO where allowed). At nice 10 a loaded 2-core host's other
# work stretched a 30 s dump to two minutes and fault dumps queued up.
CHILD_NICE = 0
_CHUNK_BYTES = 1 << 20
_PACKAGE_ROOT = Path(__file__).resolve().parents[2]


class WriterError(OSError):
    """A recording the child process did not write (its one-line reason)."""


def _table_of(columns: Mapping[str, np.ndarray], fields: list[str]) -> np.ndarray | None:
    """The C-ordered (rows, fields) float64 table whose columns ``columns``
    are, in ``fields`` order (FlightRecorder.snapshot's), or None."""
    first = columns[fields[0]]
    base = first.base if isinstance(first, np.ndarray) else None
    k = len(fields)
    if not (isinstance(base, np.ndarray) and base.ndim == 2 and base.shape[1] == k
            and base.dtype == np.dtype("<f8") and base.flags.c_contiguous):
        return None
    addr = base.__array_interface__["data"][0]
    for i, f in enumerate(fields):
        c = columns[f]
        if not (isinstance(c, np.ndarray) and c.base is base and c.shape == base.shape[:1]
                and c.strides == (8 * k,) and c.__array_interface__["data"][0] == addr + 8 * i):
            return None
    return base


def _header(path: Path, fields: list[str], rows: int, layout: str, rate_hz: float,
            reason: str, meta: Mapping[str, Any] | None, compression: str,
            faults: Iterable[Mapping[str, Any]], time_offset_s: float) -> bytes:
    doc = {"path": str(path), "fields": fields, "rows": rows, "layout": layout,
           "rate_hz": float(rate_hz),
           "reason": reason, "compression": compression,
           "meta": {str(k): metadata_value(v) for k, v in (meta or {}).items()},
           "faults": [dict(f) for f in faults], "time_offset_s": float(time_offset_s)}
    return json.dumps(doc, default=str).encode() + b"\n"


def _write_all(fd: int, data: memoryview, deadline: float) -> None:
    """Write ``data`` to the non-blocking ``fd`` by ``deadline`` (monotonic
    [s]); waiting in poll(), without the GIL."""
    poller = select.poll()
    poller.register(fd, select.POLLOUT)
    while data:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        if not poller.poll(left * 1e3):
            continue
        try:
            n = os.write(fd, data[:_CHUNK_BYTES])
        except BlockingIOError:
            continue
        data = data[n:]


def _remove_temporaries(path: Path) -> None:
    """The writer's ``.<name>.<random>.tmp`` beside ``path`` (a killed child's)."""
    try:
        for p in path.parent.glob(f".{path.name}.*.tmp"):
            p.unlink(missing_ok=True)
    except OSError:
        pass


def write_in_child(path: str | os.PathLike[str], columns: Mapping[str, np.ndarray],
                   rate_hz: float, reason: str, meta: Mapping[str, Any] | None = None, *,
                   compression: str = "zstd", faults: Iterable[Mapping[str, Any]] = (),
                   time_offset_s: float = 0.0, timeout_s: float = WRITE_TIMEOUT_S,
                   python: str | None = None) -> dict[str, int]:
    """What :func:`slipd.telemetry.mcap_writer.write_mcap` does, the same
    bytes, done by a child process; returns its message count by topic.
    Blocks the calling thread until the file is in place, without holding
    the GIL while it waits. WriterError if the child did not write it."""
    path = Path(path)
    if "t_s" not in columns:
        raise ValueError("a recording needs the t_s column")
    fields = list(columns)
    table = _table_of(columns, fields)
    if table is not None:
        # A snapshot's columns are views of one table: handed over as it is.
        blocks, rows, layout = [table], int(table.shape[0]), "rows"
    else:
        blocks = [np.ascontiguousarray(columns[f], dtype="<f8") for f in fields]
        rows, layout = int(blocks[0].shape[0]), "columns"
        if any(c.shape != (rows,) for c in blocks):
            raise ValueError("recording columns must be 1-D and of one length")
    header = _header(path, fields, rows, layout, rate_hz, reason, meta, compression, faults,
                     time_offset_s)
    cmd = [python or sys.executable, "-m", "slipd.telemetry.dump_writer"]
    try:
        # Run from beside this slipd, so that ``-m`` imports the same one
        # (not a source tree that happens to be the working directory).
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, close_fds=True, cwd=_PACKAGE_ROOT)
    except OSError as exc:
        raise WriterError(f"cannot start the recording writer: {exc.strerror or exc}") from None
    assert proc.stdin is not None
    deadline = time.monotonic() + timeout_s
    try:
        try:
            fd = proc.stdin.fileno()
            os.set_blocking(fd, False)
            _write_all(fd, memoryview(header), deadline)
            for b in blocks:
                _write_all(fd, memoryview(b).cast("B"), deadline)
        except BrokenPipeError:
            pass  # the child ended early: its exit status and stderr say why
        finally:
            proc.stdin.close()
            proc.stdin = None  # written and closed: communicate() only reads
        out, err = proc.communicate(timeout=max(0.0, deadline - time.monotonic()))
    except (TimeoutError, subprocess.TimeoutExpired):
        proc.kill()
        proc.communicate()
        _remove_temporaries(path)
        raise WriterError(f"the recording writer took more than {timeout_s:g} s; "
                          "killed") from None
    except BaseException:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        _remove_temporaries(path)
        raise
    if proc.returncode != 0:
        _remove_temporaries(path)
        lines = err.decode(errors="replace").strip().splitlines()
        why = lines[-1] if lines else ""
        how = (f"was killed by signal {-proc.returncode}" if proc.returncode < 0
               else f"exited with status {proc.returncode}")
        raise WriterError(f"the recording writer {how}" + (f": {why}" if why else ""))
    try:
        counts = json.loads(out.decode())
    except ValueError:
        raise WriterError("the recording writer did not report its counts") from None
    return {str(k): int(v) for k, v in counts.items()}


def _read_exactly(f: Any, n: int) -> bytes:
    data = f.read(n)
    if len(data) != n:
        raise WriterError(f"input ended after {len(data)} of {n} bytes")
    return data


def _serve(stdin: Any) -> dict[str, int]:
    from slipd.telemetry.mcap_writer import write_mcap

    line = stdin.readline()
    if not line.endswith(b"\n"):
        raise WriterError("no job header on stdin")
    job = json.loads(line)
    fields, rows = list(job["fields"]), int(job["rows"])
    raw = _read_exactly(stdin, 8 * rows * len(fields))
    if job["layout"] == "rows":
        table = np.frombuffer(raw, dtype="<f8").reshape(rows, len(fields))
        columns = {f: table[:, i] for i, f in enumerate(fields)}
    else:
        table = np.frombuffer(raw, dtype="<f8").reshape(len(fields), rows)
        columns = {f: table[i] for i, f in enumerate(fields)}
    return write_mcap(job["path"], columns, job["rate_hz"], job["reason"], job["meta"],
                      compression=job["compression"], faults=job["faults"],
                      time_offset_s=job["time_offset_s"])


def main() -> int:
    if CHILD_NICE:
        try:
            os.nice(CHILD_NICE)
        except OSError:
            pass
    try:
        counts = _serve(sys.stdin.buffer)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"slipd recording writer: {exc}", file=sys.stderr)
        return 1
    sys.stdout.write(json.dumps(counts) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["CHILD_NICE", "WRITE_TIMEOUT_S", "WriterError", "write_in_child"]
