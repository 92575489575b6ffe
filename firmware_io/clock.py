"""The clock every device, client and loop reads: wall time or simulated time.

Production code reads ``time.monotonic`` (CLOCK_MONOTONIC). Lockstep
hardware-in-the-loop runs (``hil.lockstep``) give every component of the
rig the same :class:`SimClock` instead: time then advances only when the
lockstep driver says so, one control period at a time, so two runs of one
scenario see the same instants and produce the same numbers whatever the
machine's load.

A clock is any zero-argument callable returning seconds (``Clock``); the
components take it as a ``clock=`` keyword that defaults to
``time.monotonic``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

Clock = Callable[[], float]
"""Seconds on a monotonic time line (``time.monotonic`` or a :class:`SimClock`)."""

MONOTONIC: Clock = time.monotonic

_DEFAULT_START_S = 1000.0


class SimClock:
    """Simulated monotonic time, advanced explicitly in whole nanoseconds.

    Integer nanoseconds, so that a period added a million times lands exactly
    where it should (a float accumulator drifts by rounding). Calling the
    clock returns seconds as a float, like ``time.monotonic()``. It starts at
    ``start_s`` (default 1000 s) so that "never" sentinels and differences
    against 0 stay distinguishable from real instants.
    """

    __slots__ = ("_ns",)

    def __init__(self, start_s: float = _DEFAULT_START_S) -> None:
        if not (math.isfinite(start_s) and start_s >= 0):
            raise ValueError(f"clock start must be finite and >= 0 s, got {start_s!r}")
        self._ns = int(round(start_s * 1e9))

    def __call__(self) -> float:
        return self._ns * 1e-9

    @property
    def ns(self) -> int:
        """The present instant [ns]."""
        return self._ns

    def advance_ns(self, ns: int) -> None:
        """Move time forward by ``ns`` nanoseconds (> 0)."""
        if isinstance(ns, bool) or not isinstance(ns, int) or ns <= 0:
            raise ValueError(f"a clock advances by a positive whole number of ns, got {ns!r}")
        self._ns += ns

    def __repr__(self) -> str:
        return f"SimClock({self._ns * 1e-9:.9f} s)"


__all__ = ["MONOTONIC", "Clock", "SimClock"]
