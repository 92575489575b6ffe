"""Reading files the daemon did not necessarily write (its configuration,
weight files) without being blocked or exhausted by them, and checking the
names clients give for files in the daemon's own directories.

A read opens with O_NONBLOCK (a FIFO or a device cannot block the open),
takes regular files only (no /dev/zero, FIFO, socket or directory), refuses
anything larger than a bound before reading it, and reads at most that bound
plus one byte (a file growing meanwhile is caught too).
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

# A client names a file; the daemon decides where it lives.
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")


class UnsafeFileError(ValueError):
    """A file that is not read: not regular, too large, or unreadable; the
    message is one line."""


def read_bounded(path: str | os.PathLike[str], max_bytes: int, what: str, *,
                 follow_symlinks: bool = True) -> bytes:
    """The bytes of regular file ``path`` if at most ``max_bytes``; else
    UnsafeFileError naming ``what`` and why."""
    flags = os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC
    if not follow_symlinks:
        flags |= os.O_NOFOLLOW
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        reason = "it is a symbolic link" if exc.errno == 40 else exc.strerror  # ELOOP
        raise UnsafeFileError(f"cannot read {what} {path}: {reason}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UnsafeFileError(f"{what} {path} is not a regular file "
                                  f"({_kind(st.st_mode)}); refusing to read it")
        if st.st_size > max_bytes:
            raise UnsafeFileError(f"{what} {path} is {st.st_size} bytes; at most "
                                  f"{max_bytes} are read")
        chunks, n = [], 0
        while n <= max_bytes:
            b = os.read(fd, min(1 << 20, max_bytes + 1 - n))
            if not b:
                break
            chunks.append(b)
            n += len(b)
        if n > max_bytes:
            raise UnsafeFileError(f"{what} {path} grew past {max_bytes} bytes while read")
        return b"".join(chunks)
    except OSError as exc:
        raise UnsafeFileError(f"cannot read {what} {path}: {exc.strerror}") from None
    finally:
        os.close(fd)


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def file_in(directory: str | os.PathLike[str], name: object, what: str) -> Path:
    """``directory / name`` for a client-given ``name`` that is a plain file
    name (letters, digits, '.', '_', '-'; not starting with '.' or '-'; at
    most 128 characters): no path, no NUL, nothing hidden. ValueError
    otherwise."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or ".." in name:
        shown = repr(name)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        raise ValueError(f"{what} name {shown} must be a plain file name (letters, digits, "
                         f"'.', '_', '-', at most 128, no path); it lives in {directory}")
    return Path(directory) / name


__all__ = ["UnsafeFileError", "file_in", "read_bounded"]
