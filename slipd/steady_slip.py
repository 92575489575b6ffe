"""The learnt steady slip, kept across restarts like the weights and the
traction map.

The estimator's steady-slip channel (csrc/include/core/slipd/estimator.hpp) learns
the slip that stays: a wheel radius that is not the configured one, a
floor's constant creep. A daemon that forgot it at every restart would run
its first line with the lag the kinematic compensation exists to remove
(lockstep, a 3 % radius error: 2.48 mm RMS on a daemon's first line, 1.95 mm
on later ones). The supervisor writes it with every checkpoint and starts
the channel from it (``Estimator.restore_steady_slip``).

A learnt slip belongs to the geometry it was learnt against: a file saved
with another ``robot.wheel_radius_m`` or ``robot.track_m`` than the
configuration's (the user measured the wheels again) is not used.

On disk (the state directory): a checksummed msgpack document
(slipd.docfile), written atomically; a file that is torn, corrupt, foreign,
too large or holds absurd values is refused with one line
(:class:`SteadySlipError`) and the estimator starts from its prior.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

from slipd.docfile import read_sealed_doc, write_sealed_doc

__all__ = ["MAX_FILE_BYTES", "MEAN_MAX", "SIGMA_MAX", "SteadySlip", "SteadySlipError",
           "read_steady_slip", "save_steady_slip"]

FORMAT = "slipd-steady-slip"
VERSION = 1
MAX_FILE_BYTES = 4096
MEAN_MAX = 0.5    # |mean slip| the estimator accepts (Estimator::kSteadySlipRestoreMax)
SIGMA_MAX = 1.0   # its 1-sigma (Estimator::kSteadySlipSigmaMax; the filter caps it there)
GEOMETRY_REL_TOL = 1e-9  # the same configured radius and track, written as floats


class SteadySlipError(ValueError):
    """A steady-slip file that cannot be used (one-line message)."""


@dataclass(frozen=True)
class SteadySlip:
    """The steady channel's mean slip ratio [-] and its 1-sigma [-], with the
    configured geometry it was learnt against [m]."""

    mean: float
    sigma: float
    wheel_radius_m: float
    track_m: float

    def check(self) -> None:
        """SteadySlipError unless the values are ones the estimator takes."""
        if not (math.isfinite(self.mean) and abs(self.mean) <= MEAN_MAX):
            raise SteadySlipError(f"mean slip {self.mean!r} is not within +-{MEAN_MAX:g}")
        if not (math.isfinite(self.sigma) and 0.0 < self.sigma <= SIGMA_MAX):
            raise SteadySlipError(f"slip sigma {self.sigma!r} is not in (0, {SIGMA_MAX:g}]")
        for name, v in (("wheel_radius_m", self.wheel_radius_m), ("track_m", self.track_m)):
            if not (math.isfinite(v) and v > 0.0):
                raise SteadySlipError(f"{name} {v!r} is not a length")


def save_steady_slip(path: str | os.PathLike[str], slip: SteadySlip) -> None:
    """Write ``slip`` atomically (SteadySlipError first if it is absurd)."""
    slip.check()
    write_sealed_doc(path, FORMAT, VERSION, {
        "mean": slip.mean, "sigma": slip.sigma, "wheel_radius_m": slip.wheel_radius_m,
        "track_m": slip.track_m, "saved_unix_s": time.time(),
    })


def read_steady_slip(path: str | os.PathLike[str], wheel_radius_m: float,
                     track_m: float) -> SteadySlip:
    """The slip in ``path`` if it was learnt with this wheel radius and
    track [m]; SteadySlipError with one line otherwise."""
    fields = read_sealed_doc(path, FORMAT, VERSION, SteadySlipError, "steady-slip file",
                             MAX_FILE_BYTES)
    values = [fields.get(k) for k in ("mean", "sigma", "wheel_radius_m", "track_m")]
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        raise SteadySlipError(f"{path}: malformed steady-slip file (mean, sigma, "
                              "wheel_radius_m and track_m must be numbers)")
    slip = SteadySlip(*(float(v) for v in values))  # type: ignore[arg-type]
    try:
        slip.check()
    except SteadySlipError as exc:
        raise SteadySlipError(f"{path}: {exc}") from None
    for name, saved, now in (("robot.wheel_radius_m", slip.wheel_radius_m, wheel_radius_m),
                             ("robot.track_m", slip.track_m, track_m)):
        if not math.isclose(saved, now, rel_tol=GEOMETRY_REL_TOL):
            raise SteadySlipError(f"{path} was learnt with {name} = {saved:g}, the "
                                  f"configuration says {now:g}: not used")
    return slip
