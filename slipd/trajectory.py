"""Reference trajectories for the kinematic backstepping (Kanayama-style) controller.

A :class:`Trajectory` combines a geometric :class:`Path` parametrised by arc length
``s`` [m] with a rest-to-rest :class:`SpeedProfile` ``s(t)``.  At every control time
``t`` [s] it yields the reference pose ``(x_r [m], y_r [m], theta_r [rad])``, body speed
``v_r [m/s]``, yaw rate ``w_r [rad/s]`` and their time derivatives
``dv_r [m/s^2]``, ``dw_r [rad/s^2]``::

    v  = ds/dt                       dv = d2s/dt2
    w  = kappa(s) * v                dw = dkappa/ds(s) * v**2 + kappa(s) * dv

Conventions
-----------
* SI units everywhere; every public name carries its unit suffix.
* ``theta`` is unwrapped (continuous) along the path, so a full circle ends at
  ``heading + 2*pi*turns*direction`` rather than wrapping to ``(-pi, pi]``.
* Positive curvature [1/m] turns left (counter-clockwise).
* Arc lengths outside ``[0, L]`` are clipped; times outside ``[0, duration]`` hold the
  start/end state (at rest).
* Everything is vectorised: scalar in -> ``float`` out, array in -> array of the same
  shape out.

This module imports only NumPy and the standard library (no compiled extension).
"""

from __future__ import annotations

import abc
import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "REF_COLUMNS",
    "CirclePath",
    "FigureEightPath",
    "LinePath",
    "MotionLimits",
    "Path",
    "PathState",
    "ProfileState",
    "RefSample",
    "SpeedProfile",
    "Trajectory",
    "WaypointPath",
    "circle",
    "figure_eight",
    "line",
    "paper_wheel_reference",
    "waypoints",
]

FloatArray = NDArray[np.float64]
#: A ``float`` for scalar input, an ndarray (same shape as the input) for array input.
FloatOrArray = float | FloatArray

#: Column order of :meth:`Trajectory.sample_grid` (and :meth:`RefSample.as_array`).
REF_COLUMNS: tuple[str, ...] = (
    "x_m",
    "y_m",
    "theta_rad",
    "v_mps",
    "w_radps",
    "dv_mps2",
    "dw_radps2",
)


# --------------------------------------------------------------------------- helpers


def _real(owner: str, name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{owner}.{name} must be a real number, got {value!r}")
    return float(value)


def _positive(owner: str, name: str, value: object, unit: str, allow_inf: bool = False) -> float:
    """Return ``value`` as float if it is > 0 (and finite unless ``allow_inf``)."""
    x = _real(owner, name, value)
    ok = x > 0.0 and (math.isfinite(x) or (allow_inf and x == math.inf))
    if not ok:
        allowed = "> 0 or inf" if allow_inf else "finite and > 0"
        raise ValueError(f"{owner}.{name} must be {allowed} [{unit}], got {x!r}")
    return x


def _finite(owner: str, name: str, value: object, unit: str) -> float:
    x = _real(owner, name, value)
    if not math.isfinite(x):
        raise ValueError(f"{owner}.{name} must be finite [{unit}], got {x!r}")
    return x


def _point(owner: str, name: str, value: object) -> tuple[float, float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be an (x, y) pair [m], got {value!r}") from None
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} must be a finite (x, y) pair [m], got {value!r}")
    return float(arr[0]), float(arr[1])


def _direction(owner: str, value: object) -> int:
    if isinstance(value, bool) or value not in (1, -1):
        raise ValueError(f"{owner}.direction must be +1 (left/CCW) or -1 (right/CW), got {value!r}")
    return 1 if value == 1 else -1


def _as_query(owner: str, name: str, value: ArrayLike, unit: str) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}: {name} must be finite [{unit}], got non-finite values")
    return arr


def _out(arr: FloatArray, shape: tuple[int, ...]) -> FloatOrArray:
    """Reshape a flat result to the query shape; 0-d queries give a Python float."""
    if shape == ():
        return float(arr.reshape(-1)[0])
    return arr.reshape(shape)


def _clamp(a: NDArray, lo: float, hi: float) -> NDArray:
    """``np.clip`` without its per-call overhead (matters for scalar control-loop calls)."""
    return np.minimum(np.maximum(a, lo), hi)


def _wrap_pi(a: FloatArray) -> FloatArray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


# --------------------------------------------------------------------------- limits


@dataclass(frozen=True)
class MotionLimits:
    """Kinematic limits along the path.

    Attributes:
        v_max: maximum body speed [m/s] (finite, > 0).
        a_max: maximum tangential acceleration [m/s^2] (finite, > 0).
        d_max: maximum tangential deceleration magnitude [m/s^2] (finite, > 0).
        j_max: maximum tangential jerk [m/s^3] (> 0; ``inf`` = trapezoidal profile).
        a_lat_max: maximum lateral (centripetal) acceleration ``kappa*v^2`` [m/s^2]
            (> 0; ``inf`` = unlimited).
    """

    v_max: float
    a_max: float
    d_max: float
    j_max: float = math.inf
    a_lat_max: float = math.inf

    def __post_init__(self) -> None:
        spec = (
            ("v_max", "m/s", False),
            ("a_max", "m/s^2", False),
            ("d_max", "m/s^2", False),
            ("j_max", "m/s^3", True),
            ("a_lat_max", "m/s^2", True),
        )
        for name, unit, allow_inf in spec:
            value = _positive("MotionLimits", name, getattr(self, name), unit, allow_inf)
            object.__setattr__(self, name, value)


# --------------------------------------------------------------------------- paths


class PathState(NamedTuple):
    """Path geometry at arc length ``s``: unpacks as ``(x, y, heading, kappa, dkappa_ds)``."""

    x_m: FloatOrArray
    y_m: FloatOrArray
    heading_rad: FloatOrArray
    curvature_1pm: FloatOrArray
    dcurvature_ds_1pm2: FloatOrArray


class Path(abc.ABC):
    """A planar curve parametrised by arc length ``s`` in ``[0, length_m]``.

    Subclasses implement :meth:`_evaluate` on a flat, already clipped float array.
    """

    @property
    @abc.abstractmethod
    def length_m(self) -> float:
        """Total arc length ``L`` [m]."""

    @property
    @abc.abstractmethod
    def max_abs_curvature_1pm(self) -> float:
        """Upper bound of ``|kappa(s)|`` over ``[0, L]`` [1/m] (used for the speed cap)."""

    @abc.abstractmethod
    def _evaluate(self, s: FloatArray) -> tuple[FloatArray, ...]:
        """Return ``(x, y, heading, kappa, dkappa_ds)`` for a flat array ``s`` in [0, L]."""

    def evaluate(self, s_m: ArrayLike) -> PathState:
        """Evaluate the path at arc length(s) ``s_m`` [m] (clipped to ``[0, L]``).

        Returns a :class:`PathState` ``(x [m], y [m], heading [rad, unwrapped],
        curvature [1/m], dcurvature_ds [1/m^2])``; scalars for scalar input, arrays of
        the input's shape otherwise.
        """
        s = _as_query(type(self).__name__, "s_m", s_m, "m")
        flat = _clamp(s.reshape(-1), 0.0, self.length_m)
        res = self._evaluate(flat)
        return PathState(*(_out(np.asarray(r, dtype=float), s.shape) for r in res))


class LinePath(Path):
    """Straight segment of ``length_m`` [m] from ``start`` [m] along ``heading_rad`` [rad]."""

    def __init__(
        self,
        length_m: float,
        start: Sequence[float] = (0.0, 0.0),
        heading_rad: float = 0.0,
    ) -> None:
        self._length_m = _positive("LinePath", "length_m", length_m, "m")
        self.start = _point("LinePath", "start", start)
        self.heading_rad = _finite("LinePath", "heading_rad", heading_rad, "rad")

    @property
    def length_m(self) -> float:
        return self._length_m

    @property
    def max_abs_curvature_1pm(self) -> float:
        return 0.0

    def _evaluate(self, s: FloatArray) -> tuple[FloatArray, ...]:
        c, sn = math.cos(self.heading_rad), math.sin(self.heading_rad)
        zero = np.zeros_like(s)
        return (
            self.start[0] + c * s,
            self.start[1] + sn * s,
            zero + self.heading_rad,
            zero,
            zero.copy(),
        )


class CirclePath(Path):
    """Circular arc of radius ``radius_m`` [m] covering ``turns`` revolutions.

    Starts at ``start`` [m] with tangent ``heading_rad`` [rad]; ``direction=+1`` turns
    left (CCW, curvature ``+1/R``), ``-1`` turns right (CW, curvature ``-1/R``).
    Length ``2*pi*R*turns``; heading is ``heading_rad + direction*s/R`` (unwrapped).
    """

    def __init__(
        self,
        radius_m: float,
        start: Sequence[float] = (0.0, 0.0),
        heading_rad: float = 0.0,
        turns: float = 1.0,
        direction: int = 1,
    ) -> None:
        self.radius_m = _positive("CirclePath", "radius_m", radius_m, "m")
        self.start = _point("CirclePath", "start", start)
        self.heading_rad = _finite("CirclePath", "heading_rad", heading_rad, "rad")
        self.turns = _positive("CirclePath", "turns", turns, "revolutions")
        self.direction = _direction("CirclePath", direction)
        d, r, h = self.direction, self.radius_m, self.heading_rad
        self.center = (self.start[0] - d * r * math.sin(h), self.start[1] + d * r * math.cos(h))

    @property
    def length_m(self) -> float:
        return 2.0 * math.pi * self.radius_m * self.turns

    @property
    def max_abs_curvature_1pm(self) -> float:
        return 1.0 / self.radius_m

    def _evaluate(self, s: FloatArray) -> tuple[FloatArray, ...]:
        d, r = self.direction, self.radius_m
        heading = self.heading_rad + d * s / r
        x = self.center[0] + d * r * np.sin(heading)
        y = self.center[1] - d * r * np.cos(heading)
        zero = np.zeros_like(s)
        return x, y, heading, zero + d / r, zero


# Derivatives of a parametric curve: (p, p', p'', p''') w.r.t. its parameter u, each (2, n).
_Derivs = Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray, FloatArray]]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)


class _ParametricPath(Path):
    """Regular parametric curve ``p(u)`` reparametrised by arc length.

    At construction a dense table ``u_k -> s_k`` is built (6-point Gauss-Legendre per
    table interval, vectorised).  ``u(s)`` is then a cubic Hermite interpolant using the
    exact slopes ``du/ds = 1/|p'(u_k)|`` (C1, interpolation error ~1e-12 relative), and
    position, heading, curvature and ``dkappa/ds`` are evaluated *analytically* from the
    parametric derivatives at ``u(s)``, so they are mutually consistent:

        kappa     = (x'y'' - y'x'') / q^(3/2),          q = x'^2 + y'^2
        dkappa/ds = [ (x'y''' - y'x''') / q^(3/2) - 3 (x'y'' - y'x'')(x'x'' + y'y'') / q^(5/2) ]
                    / sqrt(q)
    """

    def _build_table(self, derivs: _Derivs, u_nodes: FloatArray, owner: str) -> None:
        self._derivs = derivs
        u0, u1 = u_nodes[:-1], u_nodes[1:]
        half = 0.5 * (u1 - u0)
        uq = 0.5 * (u0 + u1)[:, None] + half[:, None] * _GL_X[None, :]
        _, d1q, _, _ = derivs(uq.reshape(-1))
        speed_q = np.hypot(d1q[0], d1q[1]).reshape(uq.shape)
        _, d1, d2, d3 = derivs(u_nodes)
        speed = np.hypot(d1[0], d1[1])
        scale = float(np.max(speed))
        if min(float(np.min(speed_q)), float(np.min(speed))) <= 1e-6 * scale:
            raise ValueError(f"{owner}: curve has a cusp (zero tangent); cannot parametrise it")
        ds = half * (speed_q @ _GL_W)
        self._u = u_nodes
        self._s = np.concatenate(([0.0], np.cumsum(ds)))
        self._duds = 1.0 / speed
        self._heading = np.unwrap(np.arctan2(d1[1], d1[0]))
        kappa = self._kappa(d1, d2, d3)[0]
        self._kappa_nodes = kappa
        self._max_kappa = self._bound_abs(kappa)

    @staticmethod
    def _bound_abs(kappa: FloatArray) -> float:
        """Max of ``|kappa|`` over the table, refined by a parabola at the nodal maximum."""
        a = np.abs(kappa)
        k = int(np.argmax(a))
        best = float(a[k])
        if 0 < k < a.size - 1:
            y0, y1, y2 = a[k - 1], a[k], a[k + 1]
            denom = y0 - 2.0 * y1 + y2
            if denom < 0.0:
                best = max(best, float(y1 - 0.125 * (y2 - y0) ** 2 / denom))
        return best * (1.0 + 1e-9)

    @staticmethod
    def _kappa(d1: FloatArray, d2: FloatArray, d3: FloatArray) -> tuple[FloatArray, FloatArray]:
        q = d1[0] ** 2 + d1[1] ** 2
        cross = d1[0] * d2[1] - d1[1] * d2[0]
        dcross = d1[0] * d3[1] - d1[1] * d3[0]
        dq = 2.0 * (d1[0] * d2[0] + d1[1] * d2[1])
        kappa = cross / q**1.5
        dkappa_du = dcross / q**1.5 - 1.5 * cross * dq / q**2.5
        return kappa, dkappa_du / np.sqrt(q)

    @property
    def length_m(self) -> float:
        return float(self._s[-1])

    @property
    def max_abs_curvature_1pm(self) -> float:
        return self._max_kappa

    def _u_of_s(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        k = _clamp(np.searchsorted(self._s, s, side="right") - 1, 0, self._s.size - 2)
        s0, s1 = self._s[k], self._s[k + 1]
        h = s1 - s0
        t = (s - s0) / h
        t2, t3 = t * t, t * t * t
        u = (
            (2 * t3 - 3 * t2 + 1) * self._u[k]
            + (t3 - 2 * t2 + t) * h * self._duds[k]
            + (-2 * t3 + 3 * t2) * self._u[k + 1]
            + (t3 - t2) * h * self._duds[k + 1]
        )
        return u, k

    def _evaluate(self, s: FloatArray) -> tuple[FloatArray, ...]:
        u, k = self._u_of_s(s)
        p, d1, d2, d3 = self._derivs(u)
        ref = self._heading[k]
        heading = ref + _wrap_pi(np.arctan2(d1[1], d1[0]) - ref)
        kappa, dkappa_ds = self._kappa(d1, d2, d3)
        return p[0], p[1], heading, kappa, dkappa_ds


class FigureEightPath(_ParametricPath):
    """Figure eight: a lemniscate of Gerono, reparametrised by arc length.

    In its local frame the curve is ``p(u) = (2R sin u, -direction * R sin 2u)``,
    ``u in [0, 2*pi]`` with ``R = size_m`` the *lobe radius*: each lobe fits a
    ``2R x 2R`` square and the whole curve spans ``4R x 2R``.  It is rigidly moved so
    that it starts (and ends) at ``start`` [m] with tangent ``heading_rad`` [rad]; the
    crossing point is ``start``.  ``direction=+1`` makes the first lobe a left (CCW) turn.

    The curve is regular and C-infinity, so curvature and ``dkappa/ds`` are continuous
    (and periodic: the closed path is smooth across its start/end point).  Curvature is
    0 at the crossing and ``1/(2R)`` at the lobe tips, but the Gerono lobes are
    pear-shaped: ``max |kappa| ~= 2.395/R`` near the lobe "shoulders"
    (see :attr:`max_abs_curvature_1pm`), i.e. the tightest radius is ``~0.42 R``.
    Length ``~= 12.194 R``; net heading change over the loop is 0.
    """

    _N_TABLE = 4096

    def __init__(
        self,
        size_m: float,
        start: Sequence[float] = (0.0, 0.0),
        heading_rad: float = 0.0,
        direction: int = 1,
    ) -> None:
        self.size_m = _positive("FigureEightPath", "size_m", size_m, "m")
        self.start = _point("FigureEightPath", "start", start)
        self.heading_rad = _finite("FigureEightPath", "heading_rad", heading_rad, "rad")
        self.direction = _direction("FigureEightPath", direction)
        r, dr = self.size_m, -float(self.direction)
        rot = self.heading_rad - dr * math.pi / 4.0  # local start tangent is (1, dr) / sqrt 2

        c, sn = math.cos(rot), math.sin(rot)
        x0, y0 = self.start

        def derivs(u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
            su, cu, s2, c2 = np.sin(u), np.cos(u), np.sin(2 * u), np.cos(2 * u)
            local = (
                (2 * r * su, dr * r * s2),
                (2 * r * cu, 2 * dr * r * c2),
                (-2 * r * su, -4 * dr * r * s2),
                (-2 * r * cu, -8 * dr * r * c2),
            )
            out = []
            for lx, ly in local:  # rotate into the world frame
                d = np.empty((2,) + u.shape)
                d[0] = c * lx - sn * ly
                d[1] = sn * lx + c * ly
                out.append(d)
            out[0][0] += x0
            out[0][1] += y0
            return out[0], out[1], out[2], out[3]

        self._build_table(
            derivs, np.linspace(0.0, 2.0 * math.pi, self._N_TABLE + 1), "FigureEightPath"
        )


class WaypointPath(_ParametricPath):
    """C2 cubic spline through ``points`` [m], reparametrised by arc length.

    The spline ``p(tau)`` interpolates the waypoints at chord-length knots ``tau_i``
    (cumulative distance between waypoints).  End conditions: *natural*
    (``p'' = 0``) unless ``start_heading_rad`` / ``end_heading_rad`` [rad] are given, in
    which case the end tangent is clamped to that direction (unit length in ``tau``).

    Continuity: position, heading and curvature are continuous (C2 spline, regular
    curve); ``dkappa/ds`` is bounded and piecewise continuous, jumping at interior
    waypoints (the spline's third derivative is piecewise constant), so the reference
    ``dw`` can jump there too.  :attr:`knot_s_m` gives the arc length of each waypoint.

    Raises ``ValueError`` for fewer than 2 points, non-finite coordinates, consecutive
    duplicates (closer than 1e-9 m) or a spline that develops a cusp.
    """

    _N_TABLE = 4096
    _MIN_PER_SEGMENT = 32
    _MAX_PER_SEGMENT = 1 << 15
    _MAX_HEADING_STEP_RAD = 0.05
    _MIN_SPEED = 1e-6  # |dp/dtau| (~1 for a chord-length parameter) below this = cusp

    def __init__(
        self,
        points: ArrayLike,
        start_heading_rad: float | None = None,
        end_heading_rad: float | None = None,
    ) -> None:
        owner = "WaypointPath"
        try:
            pts = np.array(points, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                f"{owner}.points must be an (N, 2) array of [m], got {points!r}"
            ) from None
        if pts.size == 0 or (pts.ndim == 2 and pts.shape[0] < 2):
            raise ValueError(f"{owner}.points needs at least 2 waypoints, got {len(pts)}")
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"{owner}.points must have shape (N, 2) [m], got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            bad = int(np.argwhere(~np.all(np.isfinite(pts), axis=1))[0, 0])
            raise ValueError(
                f"{owner}.points must be finite [m], point {bad} is {pts[bad].tolist()}"
            )
        chord = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(chord < 1e-9):
            i = int(np.argmax(chord < 1e-9))
            raise ValueError(
                f"{owner}.points must not repeat consecutively: points {i} and {i + 1} are "
                f"both {pts[i].tolist()}"
            )
        h0 = (
            None
            if start_heading_rad is None
            else _finite(owner, "start_heading_rad", start_heading_rad, "rad")
        )
        h1 = (
            None
            if end_heading_rad is None
            else _finite(owner, "end_heading_rad", end_heading_rad, "rad")
        )
        self.points = pts
        self.start_heading_rad = h0
        self.end_heading_rad = h1
        knots = np.concatenate(([0.0], np.cumsum(chord)))
        self._knots = knots
        self._coef = self._spline_coefficients(pts, knots, h0, h1)

        # Table nodes: per spline segment, refined until the heading step is small.
        frac = chord / knots[-1]
        counts = np.maximum(self._MIN_PER_SEGMENT, np.ceil(self._N_TABLE * frac)).astype(int)
        for _ in range(6):
            nodes = self._nodes(knots, counts)
            _, d1, _, _ = self._spline_derivs(nodes)
            if float(np.min(np.hypot(d1[0], d1[1]))) < self._MIN_SPEED:
                raise ValueError(f"{owner}: spline through these points has a cusp (zero tangent)")
            step = np.abs(np.diff(np.unwrap(np.arctan2(d1[1], d1[0]))))
            seg = np.maximum(np.searchsorted(knots, 0.5 * (nodes[1:] + nodes[:-1])) - 1, 0)
            worst = np.zeros(counts.size)
            np.maximum.at(worst, seg, step)
            bad = (worst > self._MAX_HEADING_STEP_RAD) & (counts < self._MAX_PER_SEGMENT)
            if not np.any(bad):
                break
            grow = np.ceil(counts[bad] * np.minimum(8.0, worst[bad] / 0.02))
            counts[bad] = np.minimum(grow, self._MAX_PER_SEGMENT).astype(int)
        self._build_table(self._spline_derivs, nodes, owner)
        self._knot_s = self._s[np.concatenate(([0], np.cumsum(counts)))]

    @property
    def knot_s_m(self) -> FloatArray:
        """Arc length [m] at which the path passes through each waypoint."""
        return self._knot_s.copy()

    @staticmethod
    def _nodes(knots: FloatArray, counts: NDArray[np.int_]) -> FloatArray:
        parts = [
            np.linspace(knots[i], knots[i + 1], counts[i] + 1)[:-1] for i in range(counts.size)
        ]
        parts.append(knots[-1:])
        return np.concatenate(parts)

    @staticmethod
    def _spline_coefficients(
        pts: FloatArray, knots: FloatArray, h0: float | None, h1: float | None
    ) -> FloatArray:
        """Hermite-form cubic coefficients, shape (n-1, 4, 2): p = a + b t + c t^2 + d t^3."""
        n = pts.shape[0]
        h = np.diff(knots)
        delta = np.diff(pts, axis=0) / h[:, None]
        # Tridiagonal system for the knot tangents m_i (C2 continuity at interior knots).
        lower, diag, upper = np.zeros(n), np.zeros(n), np.zeros(n)
        rhs = np.zeros((n, 2))
        if h0 is None:
            diag[0], upper[0], rhs[0] = 2.0, 1.0, 3.0 * delta[0]
        else:
            diag[0], rhs[0] = 1.0, (math.cos(h0), math.sin(h0))
        if h1 is None:
            lower[-1], diag[-1], rhs[-1] = 1.0, 2.0, 3.0 * delta[-1]
        else:
            diag[-1], rhs[-1] = 1.0, (math.cos(h1), math.sin(h1))
        for i in range(1, n - 1):
            lower[i], diag[i], upper[i] = h[i], 2.0 * (h[i - 1] + h[i]), h[i - 1]
            rhs[i] = 3.0 * (h[i] * delta[i - 1] + h[i - 1] * delta[i])
        # Thomas algorithm (diagonally dominant -> stable without pivoting).
        c, d = np.zeros(n), np.zeros((n, 2))
        c[0], d[0] = upper[0] / diag[0], rhs[0] / diag[0]
        for i in range(1, n):
            den = diag[i] - lower[i] * c[i - 1]
            c[i] = upper[i] / den
            d[i] = (rhs[i] - lower[i] * d[i - 1]) / den
        m = np.zeros((n, 2))
        m[-1] = d[-1]
        for i in range(n - 2, -1, -1):
            m[i] = d[i] - c[i] * m[i + 1]
        hh = h[:, None]
        a = pts[:-1]
        b = m[:-1]
        cc = (3.0 * delta - 2.0 * m[:-1] - m[1:]) / hh
        dd = (m[:-1] + m[1:] - 2.0 * delta) / hh**2
        return np.stack((a, b, cc, dd), axis=1)

    def _spline_derivs(
        self, tau: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        i = _clamp(np.searchsorted(self._knots, tau, side="right") - 1, 0, self._coef.shape[0] - 1)
        t = (tau - self._knots[i])[:, None]
        a, b, c, d = (self._coef[i, j] for j in range(4))
        p = a + t * (b + t * (c + t * d))
        d1 = b + t * (2.0 * c + 3.0 * t * d)
        d2 = 2.0 * c + 6.0 * t * d
        d3 = 6.0 * d
        return p.T, d1.T, d2.T, d3.T


# --------------------------------------------------------------------------- speed profile


class ProfileState(NamedTuple):
    """Speed-profile state at time ``t``: unpacks as ``(s, ds/dt, d2s/dt2)``."""

    s_m: FloatOrArray
    ds_mps: FloatOrArray
    d2s_mps2: FloatOrArray


def _ramp_time(v_mps: float, a_mps2: float, j_mps3: float) -> tuple[float, float, float]:
    """Jerk-limited ramp 0 -> v: returns (jerk time, constant-accel time, peak accel)."""
    if math.isinf(j_mps3):
        return 0.0, v_mps / a_mps2, a_mps2
    if v_mps >= a_mps2 * a_mps2 / j_mps3:
        tj = a_mps2 / j_mps3
        return tj, v_mps / a_mps2 - tj, a_mps2
    tj = math.sqrt(v_mps / j_mps3)
    return tj, 0.0, j_mps3 * tj


def _ramp_distance(v_mps: float, a_mps2: float, j_mps3: float) -> float:
    """Distance of a symmetric jerk-limited ramp 0 -> v (= v * ramp duration / 2)."""
    tj, tc, _ = _ramp_time(v_mps, a_mps2, j_mps3)
    return 0.5 * v_mps * (2.0 * tj + tc)


class SpeedProfile:
    """Rest-to-rest speed profile ``s(t)`` over a path of length ``length_m`` [m].

    * ``limits.j_max`` finite: jerk-limited 7-segment S-curve (jerk +-j_max,
      acceleration up to ``a_max``, deceleration up to ``d_max``, cruise at the peak).
    * ``limits.j_max == inf``: trapezoidal profile (acceleration steps).
    * Short paths: if the cruise speed cannot be reached, the peak speed is reduced
      (bisection on the peak; the ramp distance is monotone in the peak speed) so the
      profile is an accelerate-then-decelerate move that ends exactly at ``L``.
    * Curvature limit (conservative): the cruise speed is capped globally at
      ``min(v_max, sqrt(a_lat_max / max_abs_curvature_1pm))`` so that
      ``|kappa(s)| * v^2 <= a_lat_max`` everywhere; no local speed-up on straighter
      parts of the path.

    ``evaluate(t)`` returns ``(s [m], ds/dt [m/s], d2s/dt2 [m/s^2])``; for ``t <= 0`` it
    holds the start (s = 0, at rest), for ``t >= duration_s`` it holds ``s = L`` at rest
    (acceleration reported as 0 there; a trapezoidal profile steps to ``a_max`` just
    after ``t = 0``).  Within each segment the jerk is constant, so ``s(t)`` is
    piecewise cubic and is evaluated in closed form.
    """

    def __init__(
        self, length_m: float, limits: MotionLimits, max_abs_curvature_1pm: float = 0.0
    ) -> None:
        self.length_m = _positive("SpeedProfile", "length_m", length_m, "m")
        if not isinstance(limits, MotionLimits):
            raise TypeError(f"SpeedProfile.limits must be a MotionLimits, got {limits!r}")
        kmax = _real("SpeedProfile", "max_abs_curvature_1pm", max_abs_curvature_1pm)
        if not (math.isfinite(kmax) and kmax >= 0.0):
            raise ValueError(
                f"SpeedProfile.max_abs_curvature_1pm must be finite and >= 0 [1/m], got {kmax!r}"
            )
        self.limits = limits
        self.max_abs_curvature_1pm = kmax
        cap = limits.v_max
        if kmax > 0.0 and math.isfinite(limits.a_lat_max):
            cap = min(cap, math.sqrt(limits.a_lat_max / kmax))
        #: Cruise-speed cap after the lateral-acceleration limit [m/s].
        self.speed_cap_mps = cap
        a, d, j, big_l = limits.a_max, limits.d_max, limits.j_max, self.length_m

        def dist(v: float) -> float:
            return _ramp_distance(v, a, j) + _ramp_distance(v, d, j)

        if dist(cap) <= big_l:
            v_peak = cap
        else:
            lo, hi = 0.0, cap
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if mid in (lo, hi):
                    break
                if dist(mid) <= big_l:
                    lo = mid
                else:
                    hi = mid
            v_peak = lo
        #: Peak (cruise) speed actually reached [m/s].
        self.peak_speed_mps = v_peak

        # Segments: (duration [s], start accel [m/s^2], jerk [m/s^3]); constant jerk each.
        tj_a, tc_a, ap = _ramp_time(v_peak, a, j)
        tj_d, tc_d, dp = _ramp_time(v_peak, d, j)
        jj = 0.0 if math.isinf(j) else j
        accel = [(tj_a, 0.0, jj), (tc_a, ap, 0.0), (tj_a, ap, -jj)]
        decel = [(tj_d, 0.0, -jj), (tc_d, -dp, 0.0), (tj_d, -dp, jj)]
        ramp_s = self._propagate(accel + decel)[0][-1]
        cruise_t = max(0.0, (big_l - ramp_s) / v_peak) if v_peak > 0 else 0.0
        segs = [sg for sg in accel + [(cruise_t, 0.0, 0.0)] + decel if sg[0] > 0.0]
        if not segs:  # pragma: no cover - only for degenerate (sub-ulp) lengths
            segs = [(0.0, 0.0, 0.0)]
        s0, v0 = self._propagate(segs)
        self._dur = np.array([sg[0] for sg in segs])
        self._a0 = np.array([sg[1] for sg in segs])
        self._jerk = np.array([sg[2] for sg in segs])
        self._t0 = np.concatenate(([0.0], np.cumsum(self._dur)))
        self._s0 = s0
        self._v0 = v0
        self.duration_s = float(self._t0[-1])

    @staticmethod
    def _propagate(segs: list[tuple[float, float, float]]) -> tuple[FloatArray, FloatArray]:
        """Start position/speed of every segment (plus the final state appended)."""
        s, v = [0.0], [0.0]
        for dur, a0, jerk in segs:
            s.append(s[-1] + v[-1] * dur + a0 * dur**2 / 2.0 + jerk * dur**3 / 6.0)
            v.append(v[-1] + a0 * dur + jerk * dur**2 / 2.0)
        return np.array(s), np.array(v)

    @property
    def breakpoints_s(self) -> FloatArray:
        """Segment boundary times [s] (jerk/acceleration switches), from 0 to duration."""
        return self._t0.copy()

    @classmethod
    def for_path(cls, path: Path, limits: MotionLimits) -> SpeedProfile:
        """Profile over ``path.length_m`` with the path's curvature speed cap."""
        return cls(path.length_m, limits, path.max_abs_curvature_1pm)

    def evaluate(self, t_s: ArrayLike) -> ProfileState:
        """``(s [m], ds/dt [m/s], d2s/dt2 [m/s^2])`` at time(s) ``t_s`` [s]."""
        t = _as_query("SpeedProfile", "t_s", t_s, "s")
        flat = t.reshape(-1)
        tc = _clamp(flat, 0.0, self.duration_s)
        i = _clamp(np.searchsorted(self._t0, tc, side="right") - 1, 0, self._dur.size - 1)
        tau = tc - self._t0[i]
        a0, jerk = self._a0[i], self._jerk[i]
        s = self._s0[i] + tau * (self._v0[i] + tau * (a0 / 2.0 + tau * jerk / 6.0))
        v = self._v0[i] + tau * (a0 + tau * jerk / 2.0)
        acc = a0 + tau * jerk
        done = flat >= self.duration_s
        before = flat <= 0.0
        s = np.where(done, self.length_m, _clamp(s, 0.0, self.length_m))
        v = np.where(done | before, 0.0, np.maximum(v, 0.0))
        acc = np.where(done | before, 0.0, acc)
        return ProfileState(_out(s, t.shape), _out(v, t.shape), _out(acc, t.shape))


# --------------------------------------------------------------------------- trajectory


@dataclass(frozen=True)
class RefSample:
    """Reference for the backstepping controller at one instant."""

    x_m: float
    y_m: float
    theta_rad: float
    v_mps: float
    w_radps: float
    dv_mps2: float
    dw_radps2: float
    s_m: float

    def as_array(self) -> FloatArray:
        """The seven controller quantities in :data:`REF_COLUMNS` order."""
        return np.array([getattr(self, c) for c in REF_COLUMNS])


class Trajectory:
    """Time-parametrised reference: ``path`` traversed with ``profile``.

    ``v = ds/dt``, ``w = kappa*v``, ``dv = d2s/dt2``, ``dw = dkappa/ds*v^2 + kappa*dv``;
    ``theta`` is the (unwrapped) path heading.
    """

    def __init__(self, path: Path, profile: SpeedProfile) -> None:
        if not isinstance(path, Path):
            raise TypeError(f"Trajectory.path must be a Path, got {path!r}")
        if not isinstance(profile, SpeedProfile):
            raise TypeError(f"Trajectory.profile must be a SpeedProfile, got {profile!r}")
        if not math.isclose(profile.length_m, path.length_m, rel_tol=1e-9, abs_tol=1e-12):
            raise ValueError(
                f"Trajectory.profile length_m {profile.length_m!r} must equal "
                f"path length_m {path.length_m!r}"
            )
        self.path = path
        self.profile = profile

    @classmethod
    def plan(cls, path: Path, limits: MotionLimits) -> Trajectory:
        """Trajectory over ``path`` with :meth:`SpeedProfile.for_path` under ``limits``."""
        return cls(path, SpeedProfile.for_path(path, limits))

    @property
    def duration_s(self) -> float:
        """Time to traverse the path [s]; afterwards the reference holds at rest."""
        return self.profile.duration_s

    def sample_array(self, t_s: ArrayLike) -> FloatArray:
        """References at times ``t_s`` [s]: shape ``t_s.shape + (7,)``, :data:`REF_COLUMNS`."""
        s, v, dv = self.profile.evaluate(np.asarray(t_s, dtype=float).reshape(-1))
        x, y, th, k, dk = self.path.evaluate(s)
        w = k * v
        dw = dk * v * v + k * dv
        out = np.stack((x, y, th, v, w, dv, dw), axis=-1)
        return out.reshape(np.shape(t_s) + (len(REF_COLUMNS),))

    def sample(self, t_s: float) -> RefSample:
        """Reference at a single time ``t_s`` [s]."""
        t = _finite("Trajectory", "t_s", t_s, "s")
        s, v, dv = self.profile.evaluate(t)
        x, y, th, k, dk = self.path.evaluate(s)
        return RefSample(
            x_m=float(x),
            y_m=float(y),
            theta_rad=float(th),
            v_mps=float(v),
            w_radps=float(k * v),
            dv_mps2=float(dv),
            dw_radps2=float(dk * v * v + k * dv),
            s_m=float(s),
        )

    def grid_times_s(self, dt_s: float, t_end_s: float | None = None) -> FloatArray:
        """Times ``k*dt_s`` [s], ``k = 0..N-1``, with ``N-1 = ceil(t_end_s/dt_s)``.

        ``t_end_s`` defaults to ``duration_s + 1`` (one second of rest); the last time
        is ``>= t_end_s`` (equal when ``t_end_s`` is a multiple of ``dt_s``).
        """
        dt = _positive("Trajectory", "dt_s", dt_s, "s")
        t_end = self.duration_s + 1.0 if t_end_s is None else t_end_s
        t_end = _real("Trajectory", "t_end_s", t_end)
        if not (math.isfinite(t_end) and t_end >= 0.0):
            raise ValueError(f"Trajectory.t_end_s must be finite and >= 0 [s], got {t_end!r}")
        n = math.ceil(t_end / dt - 1e-9) + 1
        return np.arange(n) * dt

    def sample_grid(self, dt_s: float, t_end_s: float | None = None) -> FloatArray:
        """References on the grid :meth:`grid_times_s`: array (N, 7), :data:`REF_COLUMNS`."""
        return self.sample_array(self.grid_times_s(dt_s, t_end_s))


# --------------------------------------------------------------------------- constructors


def line(
    length_m: float,
    limits: MotionLimits,
    start: Sequence[float] = (0.0, 0.0),
    heading_rad: float = 0.0,
) -> Trajectory:
    """Straight-line trajectory (see :class:`LinePath`)."""
    return Trajectory.plan(LinePath(length_m, start, heading_rad), limits)


def circle(
    radius_m: float,
    limits: MotionLimits,
    start: Sequence[float] = (0.0, 0.0),
    heading_rad: float = 0.0,
    turns: float = 1.0,
    direction: int = 1,
) -> Trajectory:
    """Circular trajectory (see :class:`CirclePath`)."""
    return Trajectory.plan(CirclePath(radius_m, start, heading_rad, turns, direction), limits)


def figure_eight(
    size_m: float,
    limits: MotionLimits,
    start: Sequence[float] = (0.0, 0.0),
    heading_rad: float = 0.0,
    direction: int = 1,
) -> Trajectory:
    """Figure-eight trajectory with lobe radius ``size_m`` (see :class:`FigureEightPath`)."""
    return Trajectory.plan(FigureEightPath(size_m, start, heading_rad, direction), limits)


def waypoints(
    points: ArrayLike,
    limits: MotionLimits,
    start_heading_rad: float | None = None,
    end_heading_rad: float | None = None,
) -> Trajectory:
    """Smooth trajectory through ``points`` [m] (see :class:`WaypointPath`)."""
    return Trajectory.plan(WaypointPath(points, start_heading_rad, end_heading_rad), limits)


# --------------------------------------------------------------------------- paper reference


def paper_wheel_reference(
    t_s: ArrayLike, amplitude_mps: float = 0.1, omega_radps: float = 1.0
) -> tuple[FloatArray, FloatArray]:
    """Wheel-speed reference of Wang et al. (2019), section 4.

    ``nu_c = (A sin(omega t), A sin(omega t))`` [m/s] and its derivative
    ``dnu_c = (A omega cos(omega t), A omega cos(omega t))`` [m/s^2], with the paper's
    ``A = 0.1 m/s`` and ``omega = 1 rad/s`` by default.  Returns two arrays of shape
    ``t_s.shape + (2,)`` (columns: left, right wheel).
    """
    t = np.asarray(t_s, dtype=float)
    nu = amplitude_mps * np.sin(omega_radps * t)
    dnu = amplitude_mps * omega_radps * np.cos(omega_radps * t)
    return np.stack((nu, nu), axis=-1), np.stack((dnu, dnu), axis=-1)
