"""The traction map: the floor's peak friction remembered by
position, so the next pass over a floor plans its braking from what the last
one measured instead of finding the ice again.

The floor is cut into square cells of ``cell_m``. A cell is written only
from evidence: the smallest mu_hat the traction estimator reported there
while a wheel slid (:meth:`TractionMap.observe`: mu_hat is then a measured
peak, not the prior, nor the fading memory of a slide some metres back), or
the grip the wheels showed there without sliding
(:meth:`TractionMap.show_grip`: the floor gives at least that, so a cell
remembering less is raised to it, and one remembering less than
1 / :data:`FORGET_RATIO` of it is forgotten: that is not the floor the slide
measured). Its confidence decays as ``exp(-age / memory_s)`` (floors change:
wet patches dry, ice melts). :meth:`TractionMap.prior_along` gives the governor the remembered
grip at points of a path (``inf`` where nothing is remembered or the memory
has faded below ``min_confidence``); ``slipd.governor`` plans its braking on
the least of it between the robot and the goal.

On disk (the state directory, beside the weights): a msgpack document with
its SHA-256, written atomically; a read is bounded to :data:`MAX_FILE_BYTES`
and a file that is too large, torn, corrupt or of another format is refused
with one line (:class:`TractionMapError`), leaving the map as it was.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slipd.docfile import read_sealed_doc, write_sealed_doc

__all__ = ["FORGET_RATIO", "MAX_FILE_BYTES", "TractionMap", "TractionMapError"]

FORMAT = "slipd-traction-map"
VERSION = 1
MAX_FILE_BYTES = 1 << 20  # 1 MiB: ~20,000 cells
MAX_CELLS = 20_000
# Grip shown this many times what a cell remembers: the cell is forgotten.
# (Raised, it would still hold the next pass's braking to a fraction of a
# floor that has shown more; a rolling wheel's friction reads up to ~20 %
# high on ice, so a smaller ratio would forget real ice.)
FORGET_RATIO = 2.0


class TractionMapError(ValueError):
    """A traction map file that cannot be used (one-line message)."""


@dataclass
class _Cell:
    mu: float       # smallest confident mu_hat seen in the cell [-]
    t_s: float      # when [s, the caller's clock]


class TractionMap:
    """mu_hat by floor position in ``cell_m`` [m] cells; confidence decays
    with ``memory_s`` [s]; cells below ``min_confidence`` count as unknown."""

    def __init__(self, cell_m: float = 0.25, memory_s: float = 3600.0,
                 min_confidence: float = 0.5) -> None:
        for name, v in (("cell_m", cell_m), ("memory_s", memory_s)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"TractionMap.{name} must be finite and > 0, got {v!r}")
        if not (0.0 < min_confidence < 1.0):
            raise ValueError(
                f"TractionMap.min_confidence must be in (0, 1), got {min_confidence!r}")
        self.cell_m = float(cell_m)
        self.memory_s = float(memory_s)
        self.min_confidence = float(min_confidence)
        self._cells: dict[tuple[int, int], _Cell] = {}

    def __len__(self) -> int:
        return len(self._cells)

    def _key(self, x_m: float, y_m: float) -> tuple[int, int]:
        return (math.floor(x_m / self.cell_m), math.floor(y_m / self.cell_m))

    def observe(self, x_m: float, y_m: float, mu: float, t_s: float) -> bool:
        """Remember a measured peak ``mu`` at (x_m, y_m) [m] at time t_s [s].
        A cell keeps its smallest value while that is still trusted (a slide
        measured less there), else takes the new one. False (and no change)
        for non-finite input or a full map."""
        if not (math.isfinite(x_m) and math.isfinite(y_m) and math.isfinite(t_s)
                and math.isfinite(mu) and mu > 0.0):
            return False
        k = self._key(x_m, y_m)
        c = self._cells.get(k)
        if c is None:
            if len(self._cells) >= MAX_CELLS:
                return False
            self._cells[k] = _Cell(mu, t_s)
        elif mu <= c.mu or self.confidence(c, t_s) < self.min_confidence:
            c.mu, c.t_s = mu, t_s
        else:
            c.t_s = t_s  # seen again, still the smaller value
        return True

    def show_grip(self, x_m: float, y_m: float, mu: float, t_s: float) -> bool:
        """The wheels transmitted friction ``mu`` at (x_m, y_m) [m] at t_s [s]
        without sliding: the floor there gives at least that. A cell
        remembering less is raised to ``mu`` (and refreshed), or forgotten when
        ``mu`` is :data:`FORGET_RATIO` times its value or more; nothing else
        changes (grip shown where no slide measured the floor writes no cell).
        True if a cell changed."""
        if not (math.isfinite(x_m) and math.isfinite(y_m) and math.isfinite(t_s)
                and math.isfinite(mu) and mu > 0.0):
            return False
        k = self._key(x_m, y_m)
        c = self._cells.get(k)
        if c is None or mu <= c.mu:
            return False
        if mu >= FORGET_RATIO * c.mu:
            del self._cells[k]
        else:
            c.mu, c.t_s = mu, t_s
        return True

    def confidence(self, c: _Cell, t_s: float) -> float:
        return math.exp(-max(0.0, t_s - c.t_s) / self.memory_s)

    def prior(self, x_m: float, y_m: float, t_s: float) -> tuple[float, float]:
        """(mu, confidence) remembered at (x_m, y_m) [m] at t_s [s]; (inf, 0)
        if nothing is."""
        c = self._cells.get(self._key(x_m, y_m))
        if c is None:
            return math.inf, 0.0
        return c.mu, self.confidence(c, t_s)

    def prior_along(self, x_m: np.ndarray, y_m: np.ndarray, t_s: float,
                    carry_m: float = 0.0) -> np.ndarray:
        """The remembered mu at each point, inf where unknown or faded below
        ``min_confidence`` (what ``slipd.governor.CoreGovernor`` takes as
        ``mu_prior``). With ``carry_m`` > 0 the points are a path in order and
        a remembered value also holds for the next ``carry_m`` [m] along it
        (the least of those in reach): the map holds only what was measured,
        but a floor that slid is planned on as continuing a little beyond the
        last place it slid, until the path has left it behind."""
        out = np.full(np.shape(x_m), np.inf)
        for i, (x, y) in enumerate(zip(np.ravel(x_m), np.ravel(y_m), strict=True)):
            mu, conf = self.prior(float(x), float(y), t_s)
            if conf >= self.min_confidence:
                out.flat[i] = mu
        if carry_m > 0.0 and out.size > 1:
            flat = out.ravel()
            xy = np.stack([np.ravel(x_m), np.ravel(y_m)], axis=1).astype(float)
            s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
            carried = flat.copy()
            for k in np.flatnonzero(np.isfinite(flat)):
                reach = (s > s[k]) & (s <= s[k] + carry_m)
                np.minimum(carried, np.where(reach, flat[k], np.inf), out=carried)
            out = carried.reshape(np.shape(x_m))
        return out

    def cells(self, t_s: float) -> list[tuple[float, float, float, float]]:
        """Every remembered cell as (x_min_m, y_min_m, mu, confidence at t_s),
        sorted by position (for ``slipd traction-map`` and its plot)."""
        return [(k[0] * self.cell_m, k[1] * self.cell_m, c.mu, self.confidence(c, t_s))
                for k, c in sorted(self._cells.items())]

    def summary(self, t_s: float) -> dict[str, float | int | None]:
        """For status: cells remembered, trusted, and the least trusted mu."""
        trusted = [c.mu for c in self._cells.values()
                   if self.confidence(c, t_s) >= self.min_confidence]
        return {"cells": len(self._cells), "trusted_cells": len(trusted),
                "cell_m": self.cell_m, "mu_min": min(trusted) if trusted else None}

    # ------------------------------------------------------------- files
    def save(self, path: str | os.PathLike[str], t_s: float) -> None:
        """Write the map atomically; ages are stored relative to ``t_s`` (the
        caller's clock need not survive a restart)."""
        write_sealed_doc(path, FORMAT, VERSION, {
            "cell_m": self.cell_m, "memory_s": self.memory_s,
            "cells": [[k[0], k[1], c.mu, t_s - c.t_s] for k, c in self._cells.items()],
        })

    @classmethod
    def read(cls, path: str | os.PathLike[str], t_s: float) -> TractionMap:
        """The map in ``path`` with its own cell size and memory (ages
        relative to ``t_s``); :class:`TractionMapError` with one line."""
        cell_m, memory_s, cells = _parse(Path(path), t_s)
        m = cls(cell_m, memory_s)
        m._cells = cells
        return m

    def load(self, path: str | os.PathLike[str], t_s: float) -> None:
        """Replace the cells with those in ``path`` (ages relative to ``t_s``),
        or raise :class:`TractionMapError` with one line and change nothing."""
        p = Path(path)
        cell_m, _, cells = _parse(p, t_s)
        if cell_m != self.cell_m:
            raise TractionMapError(f"{p} has {cell_m:g} m cells; this map uses "
                                   f"{self.cell_m:g} m")
        self._cells = cells


def _parse(p: Path, t_s: float) -> tuple[float, float, dict[tuple[int, int], _Cell]]:
    """(cell_m, memory_s, cells) of the map file ``p``, ages relative to t_s."""
    body = read_sealed_doc(p, FORMAT, VERSION, TractionMapError, "traction map",
                           MAX_FILE_BYTES)
    try:
        cells = {}
        for ix, iy, mu, age in body["cells"]:
            if not (isinstance(ix, int) and isinstance(iy, int) and float(mu) > 0.0
                    and math.isfinite(float(mu)) and math.isfinite(float(age))):
                raise ValueError("bad cell")
            cells[(ix, iy)] = _Cell(float(mu), t_s - max(0.0, float(age)))
        cell_m = float(body["cell_m"])
        memory_s = float(body.get("memory_s", 3600.0))
        if not (math.isfinite(cell_m) and cell_m > 0.0 and math.isfinite(memory_s)
                and memory_s > 0.0):
            raise ValueError("bad cell size or memory")
    except Exception as exc:  # noqa: BLE001 - any malformed body is one error
        raise TractionMapError(f"{p}: malformed traction map ({exc})") from None
    return cell_m, memory_s, cells
