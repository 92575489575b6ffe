"""The GIL hog of the issue's benchmarks: a thread of the measured process
that, every 100 ms, holds the GIL for 50 ms in one C call (libc usleep
through ctypes.PyDLL, which keeps the GIL) and spends the rest of the
100 ms in a pure-Python busy loop. bench/loop.py runs it beside the Python
daemon's loop and beside RtLoop's thread (bench/rt_thread.py)."""

from __future__ import annotations

import ctypes
import threading
import time
from types import TracebackType


class GilHog:
    """``with GilHog() as hog:`` runs the hog; ``hog.holds``: the 50 ms GIL
    holds so far."""

    def __init__(self, hold_s: float = 0.05, every_s: float = 0.1) -> None:
        self._usleep = ctypes.PyDLL(None).usleep
        self._usleep.argtypes = [ctypes.c_uint]
        self._hold_us = int(hold_s * 1e6)
        self._every_s = every_s
        self._stop = threading.Event()
        self.holds = 0
        self._thread = threading.Thread(target=self._run, name="bench-gil-hog", daemon=True)

    def _run(self) -> None:
        x = 0
        while not self._stop.is_set():
            t0 = time.perf_counter()
            self._usleep(self._hold_us)
            self.holds += 1
            while time.perf_counter() < t0 + self._every_s:
                x += 1

    def __enter__(self) -> GilHog:
        self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        self._thread.join()
