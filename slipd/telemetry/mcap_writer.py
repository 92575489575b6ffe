"""Recordings as MCAP files (https://mcap.dev), written with the ``mcap``
package: one channel per topic of :mod:`slipd.telemetry.channels`, JSON
messages with JSON schemas (Foxglove's well-known schemas for poses,
transforms and logs), Zstd chunks by default, the configuration and the
software version as metadata.

Writing is done by whichever thread calls it -- the supervisor's recording
worker or housekeeping, the demo between runs -- from a snapshot of the
ring buffer; never by the loop thread. A file appears atomically (written to
a temporary ``.<name>.<random>.tmp`` beside it, fsynced, then renamed, as
slipd.docfile.atomic_write does) and its content depends only on the
columns given: log times are the loop's clock plus ``time_offset_s`` (0 for
lockstep runs, so two runs of one scenario give the same bytes).

Memory stays bounded whatever the length of the run: messages are encoded
ENCODE_BLOCK rows at a time and go straight into the file's chunks (a 30 s
fault dump of every topic encoded at once held ~100 MB of message objects,
and the whole file once more in memory).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from slipd.telemetry import channels as ch

COMPRESSIONS: dict[str, CompressionType] = {
    "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
# Readable by the daemon's group (slipctl record copies it out as the
# operator).
RECORDING_MODE = 0o640
METADATA_NAME = "slipd"
FORMAT_VERSION = "1"  # of the topic set; a reader refuses another
ENCODE_BLOCK = 1000   # rows encoded at a time


def metadata_value(v: Any) -> str:
    """A metadata value as a recording stores it: a str as it is, anything
    else as JSON."""
    return v if isinstance(v, str) else json.dumps(v, sort_keys=True, default=str)


def _software_version() -> str:
    from slipd import __version__

    return str(__version__)


class McapRecording:
    """An MCAP file under construction holding one or more runs. A run's
    topics carry ``prefix`` (the demo: ``/ice-strip/nn``); its metadata
    record is ``slipd`` (no prefix) or ``slipd:<prefix>``."""

    def __init__(self, path: str | os.PathLike[str], compression: str = "zstd") -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression {compression!r} is not one of "
                             f"{', '.join(COMPRESSIONS)}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                   suffix=".tmp")
        self._tmp = Path(tmp)
        self._file = os.fdopen(fd, "wb")
        self._writer = Writer(self._file, compression=COMPRESSIONS[compression])
        self._writer.start(profile="", library=f"slipd {_software_version()}")
        self._schemas: dict[str, int] = {}
        self._topics: set[str] = set()
        self.counts: dict[str, int] = {}

    def _schema(self, name: str, schema: Mapping[str, Any]) -> int:
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(
                name=name, encoding=ch.JSON_SCHEMA, data=ch.schema_bytes(schema))
        return self._schemas[name]

    def _channel(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> int:
        if topic in self._topics:
            raise ValueError(f"topic {topic} is already in {self.path}; give runs a prefix")
        self._topics.add(topic)
        self.counts[topic] = 0
        return self._writer.register_channel(topic=topic, message_encoding=ch.JSON,
                                             schema_id=self._schema(schema_name, schema))

    def add_run(self, columns: Mapping[str, np.ndarray], rate_hz: float, *, reason: str = "",
                prefix: str = "", meta: Mapping[str, Any] | None = None,
                faults: Iterable[Mapping[str, Any]] = (), time_offset_s: float = 0.0,
                ) -> dict[str, int]:
        """Write one run of recorder columns (``t_s`` among them); returns its
        message count by topic."""
        if "t_s" not in columns:
            raise ValueError("a recording needs the t_s column")
        prefix = prefix.rstrip("/")
        t_s = np.asarray(columns["t_s"], dtype=np.float64)
        n = int(t_s.shape[0])
        ns = ch.stamps_ns(t_s, time_offset_s)
        fields = [f for f in columns if f != "t_s"]
        # (channel, topic, encoder of rows [i0, i1))
        streams: list[tuple[int, str, Any]] = []
        for topic in ch.topics_for(fields):
            cid = self._channel(prefix + topic.name, topic.schema_name, ch.topic_schema(topic))
            cols = {f: columns[f] for f in ("t_s", *topic.fields)}
            streams.append((cid, prefix + topic.name,
                            lambda i0, i1, topic=topic, cols=cols: ch.encode_topic(
                                topic, {k: v[i0:i1] for k, v in cols.items()})))
        for topic_name, schema_name, src in ch.FOXGLOVE_TOPICS:
            if all(f in columns for f in src):
                cid = self._channel(prefix + topic_name, schema_name,
                                    ch.FOXGLOVE_SCHEMAS[schema_name])
                cols = {f: columns[f] for f in src}
                streams.append((cid, prefix + topic_name,
                                lambda i0, i1, sn=schema_name, cols=cols, src=src:
                                ch.encode_foxglove(sn, {k: v[i0:i1] for k, v in cols.items()},
                                                   src, ns[i0:i1])))
        events = self._events(columns, t_s, ns, faults)
        ev_cid = self._channel(prefix + ch.EVENTS_TOPIC, "foxglove.Log",
                               ch.FOXGLOVE_SCHEMAS["foxglove.Log"])
        add = self._writer.add_message
        # Interleaved in time, so that a chunk holds every topic of its span.
        ev = 0
        for i0 in range(0, n, ENCODE_BLOCK):
            i1 = min(n, i0 + ENCODE_BLOCK)
            block = [(cid, enc(i0, i1)) for cid, _, enc in streams]
            for i in range(i0, i1):
                t = int(ns[i])
                while ev < len(events) and events[ev][0] <= i:
                    add(ev_cid, log_time=int(events[ev][1]), data=events[ev][2],
                        publish_time=int(events[ev][1]), sequence=ev)
                    ev += 1
                for cid, msgs in block:
                    add(cid, log_time=t, data=msgs[i - i0], publish_time=t, sequence=i)
                # A running loop waiting for the GIL gets it now, not at the end
                # of the switch interval (a recording takes seconds of Python).
                time.sleep(0)
        for _, t_ev, data in events[ev:]:
            add(ev_cid, log_time=int(t_ev), data=data, publish_time=int(t_ev), sequence=ev)
            ev += 1
        counts = {name: n for _, name, _ in streams}
        counts[prefix + ch.EVENTS_TOPIC] = len(events)
        self.counts.update(counts)
        self._writer.add_metadata(
            METADATA_NAME if not prefix else f"{METADATA_NAME}:{prefix}",
            self._metadata(rate_hz, reason, prefix, n, fields, meta, time_offset_s))
        return counts

    @staticmethod
    def _events(columns: Mapping[str, np.ndarray], t_s: np.ndarray, ns: np.ndarray,
                faults: Iterable[Mapping[str, Any]]) -> list[tuple[int, int, bytes]]:
        """(row, log time [ns], foxglove.Log) for state changes and faults, in
        time order; a fault goes at the first row at or after its time."""
        out: list[tuple[int, int, bytes]] = []
        n = int(t_s.shape[0])
        if n == 0:
            return out
        if "state_code" in columns:
            for i, msg in ch.state_events(t_s, columns["state_code"]):
                out.append((i, int(ns[i]), ch.encode_log(int(ns[i]), ch.event_level(msg), msg)))
        for t_f, msg in ch.fault_events(faults):
            i = int(np.searchsorted(t_s, t_f)) if math.isfinite(t_f) else n - 1
            i = min(max(i, 0), n - 1)
            out.append((i, int(ns[i]), ch.encode_log(int(ns[i]), ch.LOG_ERROR, msg)))
        out.sort(key=lambda e: (e[0], e[1]))
        return out

    @staticmethod
    def _metadata(rate_hz: float, reason: str, prefix: str, n: int, fields: list[str],
                  meta: Mapping[str, Any] | None, time_offset_s: float) -> dict[str, str]:
        out = {"format_version": FORMAT_VERSION, "software": f"slipd {_software_version()}",
               "reason": reason, "rate_hz": repr(float(rate_hz)), "rows": str(n),
               "prefix": prefix, "fields": json.dumps(["t_s", *fields]),
               "time_offset_s": repr(float(time_offset_s))}
        for k, v in (meta or {}).items():
            out[str(k)] = metadata_value(v)
        return out

    def close(self) -> Path:
        """Finish the file and put it in place (atomically, RECORDING_MODE)."""
        try:
            self._writer.finish()
            os.fchmod(self._file.fileno(), RECORDING_MODE)
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self._tmp, self.path)
            dir_fd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dir_fd)
            finally:
                os.close(dir_fd)
        except BaseException:
            self.abort()
            raise
        return self.path

    def abort(self) -> None:
        """Drop the file under construction (nothing appears)."""
        self._file.close()
        try:
            self._tmp.unlink()
        except FileNotFoundError:
            pass

    def __enter__(self) -> McapRecording:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_mcap(path: str | os.PathLike[str], columns: Mapping[str, np.ndarray],
               rate_hz: float, reason: str, meta: Mapping[str, Any] | None = None, *,
               compression: str = "zstd", faults: Iterable[Mapping[str, Any]] = (),
               time_offset_s: float = 0.0) -> dict[str, int]:
    """One run to one file; returns its message count by topic."""
    with McapRecording(path, compression) as rec:
        return rec.add_run(columns, rate_hz, reason=reason, meta=meta, faults=faults,
                           time_offset_s=time_offset_s)


__all__ = ["COMPRESSIONS", "METADATA_NAME", "McapRecording", "RECORDING_MODE", "metadata_value",
           "write_mcap"]
