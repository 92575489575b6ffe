"""Versioned msgpack documents on disk, written atomically (write, fsync,
rename): the learned weights and the flight recordings both use it."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import msgpack


def atomic_write(path: str | os.PathLike[str], data: bytes, mode: int = 0o600) -> None:
    """Replace `path` with `data` so that a crash leaves the old file or the new
    one, never a torn one. The file gets `mode` (mkstemp's 0600 otherwise)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        if mode != 0o600:
            os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_doc(path: str | os.PathLike[str], fmt: str, version: int,
              fields: dict[str, Any], mode: int = 0o600) -> None:
    atomic_write(path, msgpack.packb({"format": fmt, "version": version, **fields},
                                     use_bin_type=True), mode)


def read_doc(path: str | os.PathLike[str], fmt: str, version: int, error: type[Exception],
             what: str, max_bytes: int | None = None) -> dict[str, Any]:
    """The document at `path` if it is a `fmt` of `version`; otherwise `error`
    with a one-line message (`what` names the kind of file). With `max_bytes`
    no more than that is read, and a larger file is refused."""
    try:
        with Path(path).open("rb") as f:
            raw = f.read() if max_bytes is None else f.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror}") from None
    if max_bytes is not None and len(raw) > max_bytes:
        raise error(f"{path} is larger than {max_bytes} bytes: not a {what}")
    try:
        doc = msgpack.unpackb(raw, raw=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise error(f"{path} is not a slipd {what} ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise error(f"{path} is not a slipd {what}")
    if doc.get("version") != version:
        raise error(f"{path} has {what} format version {doc.get('version')}; "
                    f"this slipd reads {version}")
    return doc
