"""The Cycle's torque limiter (csrc/src/core/cycle.cpp), written out in Python.

The same clamps in the same order as the core's, to test it against
(tests/core/test_cycle.py composes it with the other reference parts).
"""

from __future__ import annotations

import math


class TorqueLimiter:
    """Clamp each wheel torque to +-tau_max and its change to rate_max * dt per
    cycle, so that a controller output step (a gain change, a restored weight
    set, a reference jump) reaches the gearbox as a ramp.

    Works on two floats in place; allocates nothing per call.
    """

    __slots__ = ("tau_max_nm", "step_nm", "left_nm", "right_nm", "limited")

    def __init__(self, tau_max_nm: float, rate_max_nm_per_s: float, dt_s: float) -> None:
        if not (math.isfinite(tau_max_nm) and tau_max_nm > 0):
            raise ValueError(f"tau_max_nm must be finite and > 0, got {tau_max_nm!r}")
        if not (math.isfinite(rate_max_nm_per_s) and rate_max_nm_per_s > 0):
            raise ValueError(f"rate_max_nm_per_s must be finite and > 0, got {rate_max_nm_per_s!r}")
        self.tau_max_nm = float(tau_max_nm)
        self.step_nm = float(rate_max_nm_per_s) * float(dt_s)
        self.left_nm = 0.0
        self.right_nm = 0.0
        self.limited = False

    def reset(self) -> None:
        self.left_nm = 0.0
        self.right_nm = 0.0
        self.limited = False

    def apply(self, left_nm: float, right_nm: float) -> tuple[float, float]:
        m, s = self.tau_max_nm, self.step_nm
        lo = self.left_nm
        tl = min(max(left_nm, -m), m)
        tl = min(max(tl, lo - s), lo + s)
        ro = self.right_nm
        tr = min(max(right_nm, -m), m)
        tr = min(max(tr, ro - s), ro + s)
        self.limited = tl != left_nm or tr != right_nm
        self.left_nm, self.right_nm = tl, tr
        return tl, tr
