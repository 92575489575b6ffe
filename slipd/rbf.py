"""RBF network layouts: where the centres sit and how wide the nodes are.

The network input (paper Eq. 16) is x = [e(2), de(2), nu_c(2), dnu_c(2)], each
entry divided by a scale so that the operating range maps to about [-1, 1].
With widths much larger than the spread of the inputs every phi_j is near 1 and
the network collapses into an adaptive bias, so centres are spread over the
normalised range and widths follow the centre spacing.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

INPUT_NAMES = ("e_l", "e_r", "de_l", "de_r", "nu_c_l", "nu_c_r", "dnu_c_l", "dnu_c_r")
INPUT_DIM = len(INPUT_NAMES)


@dataclass(frozen=True)
class InputScale:
    """Operating ranges that normalise the network input (SI units)."""

    path_error_m: float = 0.05     # e
    speed_error_mps: float = 0.2   # de
    speed_mps: float = 1.0         # nu_c
    accel_mps2: float = 1.0        # dnu_c

    def as_array(self) -> np.ndarray:
        s = [self.path_error_m] * 2 + [self.speed_error_mps] * 2
        s += [self.speed_mps] * 2 + [self.accel_mps2] * 2
        a = np.array(s, dtype=float)
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ValueError(f"input scales must be finite and > 0, got {a.tolist()}")
        return a


@dataclass(frozen=True)
class RbfLayout:
    centres: np.ndarray   # (N, 8), normalised input space
    widths: np.ndarray    # (N,)
    input_scale: np.ndarray  # (8,)

    @property
    def n_nodes(self) -> int:
        return int(self.centres.shape[0])


def grid_layout(
    scale: InputScale,
    levels: int = 3,
    dims: tuple[int, ...] = (4, 5, 6, 7),
    width_factor: float = 1.0,
) -> RbfLayout:
    """Centres on a regular grid over `dims` of the normalised input ([-1, 1]),
    zero in the other dimensions; width = width_factor x grid spacing."""
    if levels < 2:
        raise ValueError(f"levels must be >= 2, got {levels}")
    if not dims or any(d < 0 or d >= INPUT_DIM for d in dims) or len(set(dims)) != len(dims):
        raise ValueError(f"dims must be distinct indices in [0, {INPUT_DIM}), got {dims}")
    if not (np.isfinite(width_factor) and width_factor > 0):
        raise ValueError(f"width_factor must be finite and > 0, got {width_factor}")
    axis = np.linspace(-1.0, 1.0, levels)
    points = np.array(list(itertools.product(axis, repeat=len(dims))))
    centres = np.zeros((points.shape[0], INPUT_DIM))
    centres[:, list(dims)] = points
    spacing = 2.0 / (levels - 1)
    widths = np.full(points.shape[0], width_factor * spacing)
    return RbfLayout(centres, widths, scale.as_array())


def random_layout(
    scale: InputScale, n_nodes: int, seed: int = 0, width_factor: float = 1.0
) -> RbfLayout:
    """Latin-hypercube centres over [-1, 1]^8; width = width_factor x the mean
    nearest-neighbour distance."""
    if n_nodes < 1:
        raise ValueError(f"n_nodes must be >= 1, got {n_nodes}")
    rng = np.random.default_rng(seed)
    u = (np.argsort(rng.random((INPUT_DIM, n_nodes)), axis=1).T + rng.random((n_nodes, INPUT_DIM)))
    centres = 2.0 * u / n_nodes - 1.0
    if n_nodes > 1:
        d = np.linalg.norm(centres[:, None, :] - centres[None, :, :], axis=2)
        np.fill_diagonal(d, np.inf)
        spacing = float(np.mean(d.min(axis=1)))
    else:
        spacing = 1.0
    return RbfLayout(centres, np.full(n_nodes, width_factor * spacing), scale.as_array())
