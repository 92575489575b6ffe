"""Versioned msgpack documents on disk, written atomically (write, fsync,
rename): the learned weights, the traction map, the learnt steady slip and
the flight recordings use it."""

from __future__ import annotations

import hashlib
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


def write_sealed_doc(path: str | os.PathLike[str], fmt: str, version: int,
                     fields: dict[str, Any], mode: int = 0o600) -> None:
    """A `fmt` document whose fields travel as one msgpack payload with its
    SHA-256 (hex) beside it: a file damaged on disk is told from a torn or
    foreign one (the traction map and the learnt steady slip use it)."""
    payload = msgpack.packb(fields, use_bin_type=True)
    write_doc(path, fmt, version,
              {"sha256": hashlib.sha256(payload).hexdigest(), "payload": payload}, mode)


def read_sealed_doc(path: str | os.PathLike[str], fmt: str, version: int,
                    error: type[Exception], what: str,
                    max_bytes: int | None = None) -> dict[str, Any]:
    """The fields of a document :func:`write_sealed_doc` wrote, or `error`
    with one line: unreadable, too large, foreign, of another version, a
    checksum that does not match, or a payload that is not a map."""
    doc = read_doc(path, fmt, version, error, what, max_bytes)
    payload = doc.get("payload")
    if not isinstance(payload, bytes) or \
            hashlib.sha256(payload).hexdigest() != doc.get("sha256"):
        raise error(f"{path}: {what} checksum mismatch (corrupt file)")
    try:
        fields = msgpack.unpackb(payload, raw=False)
    except Exception:  # noqa: BLE001 - a checksummed payload that does not parse
        fields = None
    if not isinstance(fields, dict):
        raise error(f"{path}: malformed {what} (its payload is not a map)")
    return fields
