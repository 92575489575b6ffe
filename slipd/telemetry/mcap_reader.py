"""MCAP recordings (slipd.telemetry.mcap_writer) back into the flight
recorder's columns, run by run; any file that is not one is refused with
:class:`RecordingError` and a one-line reason."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from slipd.telemetry import channels as ch
from slipd.telemetry.mcap_writer import FORMAT_VERSION, METADATA_NAME

MCAP_MAGIC = b"\x89MCAP0\r\n"


class RecordingError(ValueError):
    """A recording file that cannot be read."""


def is_mcap(path: str | os.PathLike[str]) -> bool:
    """Whether the file starts with MCAP's magic (False if unreadable)."""
    try:
        with open(path, "rb") as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


def read_mcap(path: str | os.PathLike[str]) -> dict[str, Any]:
    """{'runs': {prefix: run}, and the first run's 'rate_hz', 'reason',
    'meta', 'columns'}; a run is {'rate_hz', 'reason', 'meta', 'columns'}."""
    from mcap.reader import make_reader


    p = Path(path)
    try:
        f = open(p, "rb")  # noqa: SIM115 - closed below, errors become one line
    except OSError as exc:
        raise RecordingError(f"cannot read recording {p}: {exc.strerror}") from None
    with f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise RecordingError(f"{p} is not an MCAP file")
        f.seek(0)
        try:
            reader = make_reader(f, validate_crcs=True)  # a flipped bit in a chunk: refused
            metas = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            runs = {}
            for name, md in metas.items():
                if name != METADATA_NAME and not name.startswith(METADATA_NAME + ":"):
                    continue
                if md.get("format_version") != FORMAT_VERSION:
                    raise RecordingError(f"{p} has slipd topic format "
                                         f"{md.get('format_version')!r}; this slipd reads "
                                         f"{FORMAT_VERSION}")
                runs[md.get("prefix", "")] = md
            if not runs:
                raise RecordingError(f"{p} is an MCAP file but not a slipd recording "
                                     "(no slipd metadata)")
            out = {prefix: _read_run(reader, p, prefix, md) for prefix, md in runs.items()}
        except RecordingError:
            raise
        except Exception as exc:  # noqa: BLE001 - mcap raises many types on a damaged file
            msg = " ".join(str(exc).split()) or type(exc).__name__
            raise RecordingError(f"{p} is not a readable MCAP recording ({msg})") from None
    first = next(iter(out.values()))
    return {**first, "runs": out, "format": "mcap"}


def _read_run(reader: Any, p: Path, prefix: str, md: dict[str, str]) -> dict[str, Any]:

    fields: list[str] = json.loads(md["fields"])
    n = int(md["rows"])
    topics = {prefix + t.name: t for t in ch.topics_for([f for f in fields if f != "t_s"])}
    cols = {f: np.full(n, np.nan) for f in fields}
    seen = dict.fromkeys(topics, 0)
    for _, channel, message in reader.iter_messages(topics=list(topics), log_time_order=False):
        topic = topics[channel.topic]
        i = int(message.sequence)
        if not 0 <= i < n:
            raise RecordingError(f"{p}: {channel.topic} has message {i} of {n} rows")
        doc = json.loads(message.data)
        for f in topic.fields:
            v = doc.get(f)
            cols[f][i] = np.nan if v is None else float(v)
        cols["t_s"][i] = float(doc["t_s"])
        seen[channel.topic] += 1
    short = {t: k for t, k in seen.items() if k != n}
    if short:
        t, k = next(iter(short.items()))
        raise RecordingError(f"{p}: {t} has {k} messages, expected {n}")
    meta: dict[str, Any] = {}
    for k, v in md.items():
        if k in ("format_version", "rate_hz", "rows", "fields", "reason", "prefix"):
            continue
        try:
            meta[k] = json.loads(v)
        except ValueError:
            meta[k] = v
    return {"rate_hz": float(md["rate_hz"]), "reason": md.get("reason", ""), "meta": meta,
            "columns": cols, "prefix": prefix}


__all__ = ["MCAP_MAGIC", "RecordingError", "is_mcap", "read_mcap"]
