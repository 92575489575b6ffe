"""The daemon's memory: freed memory goes back to the system, and the
resident set is read for status and the soak test.

glibc's malloc serves a large block (a plan's reference arrays, a
recording's snapshot) from mmap only until the first one is freed; then it
raises its mmap threshold (up to 32 MiB) and serves the next ones from the
heap, where freed memory stays resident: planning a 290 m line three times
left 150 MB of RSS. A fixed threshold (M_MMAP_THRESHOLD, which also stops
the dynamic adjustment) keeps every large block on mmap, returned to the
system by its free."""

from __future__ import annotations

import ctypes
import ctypes.util
import os

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 128 * 1024  # glibc's initial value, kept fixed
_applied = False


def return_freed_memory() -> bool:
    """Fix glibc's mmap and trim thresholds at their initial 128 KiB, once
    per process; False where the C library is not glibc."""
    global _applied
    if _applied:
        return True
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    ok = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and \
        bool(mallopt(M_TRIM_THRESHOLD, MMAP_THRESHOLD_BYTES))
    _applied = ok
    return ok


def rss_bytes() -> int:
    """The process's resident set size [bytes] (/proc/self/statm)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


__all__ = ["return_freed_memory", "rss_bytes"]
