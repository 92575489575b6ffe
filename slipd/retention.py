"""Recordings kept within a budget: at most ``keep_files`` files and
``keep_bytes`` bytes in the recordings directory, the oldest removed first,
never the file just written (nor a temporary one being written: those are
dot files, slipd.docfile.atomic_write's). Only regular files named
``*.mcap`` or ``*.msgpack`` count and go; anything else there is left alone.
A fault dump is 16-21 MB, so the defaults (20 files, 500 MB) fit an SD card
and keep the last hour of faults at one every few minutes."""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path

SUFFIXES = (".mcap", ".msgpack")


@dataclass(frozen=True)
class Usage:
    """What the recordings directory holds."""

    files: int
    bytes: int


def _recordings(directory: Path) -> list[tuple[float, str, int, Path]]:
    """(mtime, name, size, path) of the recordings in ``directory``, oldest first."""
    out = []
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return []
    for e in entries:
        if e.name.startswith(".") or not e.name.endswith(SUFFIXES):
            continue
        try:
            st = e.stat(follow_symlinks=False)
        except OSError:
            continue
        if stat.S_ISREG(st.st_mode):
            out.append((st.st_mtime, e.name, st.st_size, Path(e.path)))
    out.sort()
    return out


def usage(directory: str | os.PathLike[str]) -> Usage:
    files = _recordings(Path(directory))
    return Usage(len(files), sum(f[2] for f in files))


def prune(directory: str | os.PathLike[str], keep_files: int, keep_bytes: int,
          protect: Path | None = None) -> tuple[list[Path], Usage]:
    """Remove the oldest recordings until at most ``keep_files`` files and
    ``keep_bytes`` bytes are left (0: no limit of that kind), never
    ``protect``. Returns (the removed files, what is left)."""
    files = _recordings(Path(directory))
    keep = [f for f in files if protect is None or f[3] != Path(protect)]
    n = len(files)
    total = sum(f[2] for f in files)
    removed: list[Path] = []
    for f in keep:  # oldest first
        over_files = keep_files > 0 and n > keep_files
        over_bytes = keep_bytes > 0 and total > keep_bytes
        if not (over_files or over_bytes):
            break
        try:
            f[3].unlink()
        except FileNotFoundError:
            pass
        except OSError:
            continue
        removed.append(f[3])
        n -= 1
        total -= f[2]
    return removed, Usage(n, total)


__all__ = ["SUFFIXES", "Usage", "prune", "usage"]
