"""The scripted, bounded torque excitation ``slipd identify`` drives.

While an :class:`Excitation` is the loop's plan (``ControlLoop.post``), the
control loop still reads the drives, the IMU and the fixes, estimates and
runs every safety check, but the torque it sends comes from here instead of
the controller: a speed target per wheel (ramped square waves of several
amplitudes and periods, both directions, with a pseudo-random torque dither
on top) followed by a stiff proportional speed loop. Every cycle is recorded
(:data:`COLUMNS`) for :mod:`slipd.identify`'s regression.

Two stages:

* ``wheels``: the robot stands on blocks, its wheels in the air (no contact
  force): the wheels' inertia, viscous and Coulomb friction alone. The IMU
  must see no rotation.
* ``body``: on the floor; forward/back and turn-on-the-spot square waves
  whose mean is zero, with a position hold on the odometry so the robot
  stays within ``distance_max_m`` of where it started.

Bounds (all from the configuration, :meth:`ExcitationLimits.from_config`):
rim speed within ``v_max_mps``, turn rate within ``w_max_radps``, wheel
torque within ``tau_max_nm``, distance from the start within
``distance_max_m``. A breach ends the excitation with its reason and the
loop brakes to rest (:meth:`Excitation.brake`), as does any stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["COLUMNS", "STAGES", "Excitation", "ExcitationLimits"]

STAGES = ("wheels", "body")
# One row per control cycle: time [s], wheel torque sent [N m] (left,
# right), rim speeds [m/s] (left, right), IMU yaw rate [rad/s] (NaN when
# stale), estimated pose x, y [m].
COLUMNS = ("t_s", "tau_l_nm", "tau_r_nm", "nu_l_mps", "nu_r_mps", "imu_rate_radps",
           "x_m", "y_m")
_AT_REST_MPS = 0.01
_DITHER_SEED = 20261225


@dataclass(frozen=True)
class ExcitationLimits:
    """What an excitation may do (SI units)."""

    v_max_mps: float       # rim speed bound; the targets use 60 % of it
    w_max_radps: float     # turn rate bound (body stage)
    a_max_mps2: float      # ramp of the speed targets
    tau_max_nm: float      # wheel torque bound
    distance_max_m: float  # from the start (body stage)

    @classmethod
    def from_config(cls, cfg: Any, distance_max_m: float = 0.5,
                    speed_fraction: float = 0.5) -> ExcitationLimits:
        """The configuration's limits: ``speed_fraction`` of limits.v_max_mps
        and limits.w_max_radps, limits.a_max_mps2, the controller's tau_max
        (wheel torque), and ``distance_max_m``."""
        lim = cfg.limits
        if not (math.isfinite(distance_max_m) and 0.05 <= distance_max_m <= 10.0):
            raise ValueError(f"distance_max_m must be in [0.05, 10] m, got {distance_max_m!r}")
        if not (0.05 <= speed_fraction <= 1.0):
            raise ValueError(f"speed_fraction must be in [0.05, 1], got {speed_fraction!r}")
        tau = float(cfg.gains().tau_max)
        return cls(lim.v_max_mps * speed_fraction, lim.w_max_radps * speed_fraction,
                   lim.a_max_mps2, tau, float(distance_max_m))


def _square_waves(amplitudes: list[float], periods: list[float], cycles: int,
                  ramp_s: float) -> list[tuple[float, float, float]]:
    """Segments (duration, from, to): for each amplitude and period,
    ``cycles`` periods of +a / -a with ramps of ``ramp_s``; zero mean."""
    out: list[tuple[float, float, float]] = []
    level = 0.0
    for a in amplitudes:
        for p in periods:
            half = 0.5 * p
            for _ in range(cycles):
                for target in (a, -a):
                    r = min(ramp_s * abs(target - level) / max(a, 1e-9), half)
                    out.append((r, level, target))
                    out.append((half - r, target, target))
                    level = target
    out.append((ramp_s, level, 0.0))
    out.append((0.5, 0.0, 0.0))
    return out


class _Profile:
    def __init__(self, segments: list[tuple[float, float, float]]) -> None:
        self.ends = np.cumsum([s[0] for s in segments])
        self.segments = segments
        self.duration_s = float(self.ends[-1]) if len(segments) else 0.0

    def at(self, t: float) -> float:
        i = int(np.searchsorted(self.ends, t, side="right"))
        if i >= len(self.segments):
            return 0.0
        d, a, b = self.segments[i]
        t0 = self.ends[i] - d
        return a + (b - a) * ((t - t0) / d if d > 0 else 1.0)


class Excitation:
    """A scripted excitation for ``stage`` (``wheels`` or ``body``) of a
    robot whose configured model is ``robot`` (slipd_core.RobotParams: it
    only sets the speed loop's gain), within ``limits``, at ``rate_hz``;
    ``repeats`` cycles of each wave (the record's length scales with it).

    The loop calls :meth:`step` every RUNNING cycle and :meth:`brake` every
    braking cycle; ``samples()`` is the record so far."""

    def __init__(self, stage: str, robot: Any, limits: ExcitationLimits, rate_hz: float,
                 repeats: int = 2) -> None:
        if stage not in STAGES:
            raise ValueError(f"stage must be one of {', '.join(STAGES)}, got {stage!r}")
        if not 1 <= int(repeats) <= 20:
            raise ValueError(f"repeats must be in [1, 20], got {repeats!r}")
        self.stage = stage
        self.lifted = stage == "wheels"
        self.limits = limits
        self.r_m = float(robot.wheel_radius_m)
        self.half_track_m = 0.5 * float(robot.track_m)
        lim = limits
        v = 0.6 * lim.v_max_mps
        if self.lifted:
            # Per wheel: rim inertia only; a 20 ms speed loop.
            j = float(robot.wheel_inertia_kg_m2)
            self.kp = j / (self.r_m * 0.02)
            ramp = max(v / max(lim.a_max_mps2 * 4.0, 1e-6), 0.02)
            # Short periods: the friction terms then vary much faster than a
            # slow load torque does, and the fit's band-pass keeps them apart.
            self._v = _Profile(_square_waves([0.3 * v, 0.6 * v, v], [0.2, 0.4, 0.6],
                                             3 * repeats, ramp))
            self._w = _Profile([])
            self.dither_nm = 0.1 * j / self.r_m * lim.a_max_mps2 * 4.0
        else:
            # Per wheel: its share of the body's mass and inertia; 60 ms.
            j = float(robot.wheel_inertia_kg_m2) + 0.5 * float(robot.mass_kg) * self.r_m ** 2
            self.kp = j / (self.r_m * 0.06)
            ramp = max(v / max(lim.a_max_mps2, 1e-6), 0.05)
            # Half-period distance 0.5 v p/2 stays well inside distance_max_m.
            p_max = max(0.4, min(2.0, 2.0 * lim.distance_max_m / max(v, 1e-6)))
            periods = [0.4 * p_max, p_max]
            lin = _square_waves([0.5 * v, v], periods, repeats, ramp)
            w = min(0.6 * lim.w_max_radps, 0.6 * lim.v_max_mps / self.half_track_m)
            turn = _square_waves([0.5 * w, w], periods, repeats,
                                 max(w / max(lim.a_max_mps2 / self.half_track_m, 1e-6), 0.05))
            t_lin = _Profile(lin).duration_s
            # Straight lines first, then turns on the spot.
            self._v = _Profile(lin + [(_Profile(turn).duration_s, 0.0, 0.0)])
            self._w = _Profile([(t_lin, 0.0, 0.0)] + turn)
            self.dither_nm = 0.05 * j / self.r_m * lim.a_max_mps2
        self.duration_s = max(self._v.duration_s, self._w.duration_s)
        self.rate_hz = float(rate_hz)
        n = int(math.ceil((self.duration_s + 5.0) * self.rate_hz))
        self._rows = np.full((n, len(COLUMNS)), math.nan)
        self._n = 0
        self._t0: float | None = None
        self._s = 0.0      # odometry: distance [m] and heading [rad] since the start
        self._th = 0.0
        self._x0: tuple[float, float] | None = None
        rng = np.random.default_rng(_DITHER_SEED)
        # Dither: +-1 levels held 10..60 ms, independently per wheel.
        hold = rng.integers(10, 61, size=(2, 4096)) * 1e-3
        self._dither_t = np.cumsum(hold, axis=1)
        self._dither_v = rng.choice([-1.0, 1.0], size=(2, 4096))
        self.reason = ""
        self.done = False

    # -- the loop's side ----------------------------------------------------------
    def samples(self) -> np.ndarray:
        """The recorded rows so far (a copy), columns :data:`COLUMNS`."""
        return self._rows[:self._n].copy()

    def _record(self, t: float, tl: float, tr: float, nu_l: float, nu_r: float, rate: float,
                x: float, y: float) -> None:
        if self._n < self._rows.shape[0]:
            self._rows[self._n] = (t, tl, tr, nu_l, nu_r, rate, x, y)
            self._n += 1

    def _dither(self, i: int, t: float) -> float:
        k = int(np.searchsorted(self._dither_t[i], t % self._dither_t[i, -1], side="right"))
        return float(self._dither_v[i, min(k, self._dither_v.shape[1] - 1)])

    def step(self, now: float, dt: float, nu_l: float, nu_r: float, rate: float, x: float,
             y: float) -> tuple[float, float]:
        """One RUNNING cycle: the torques to send (left, right) [N m]. Sets
        ``done`` at the script's end and ``reason`` on a breached bound."""
        if self._t0 is None:
            self._t0 = now
            self._x0 = (x, y)
        t = now - self._t0
        lim = self.limits
        self._s += 0.5 * (nu_l + nu_r) * dt
        self._th += (nu_r - nu_l) / (2.0 * self.half_track_m) * dt
        if max(abs(nu_l), abs(nu_r)) > lim.v_max_mps:
            self.reason = (f"rim speed {max(abs(nu_l), abs(nu_r)):.2f} m/s beyond the "
                           f"excitation's {lim.v_max_mps:g} m/s")
        elif not self.lifted:
            x0 = self._x0 or (x, y)
            moved = max(math.hypot(x - x0[0], y - x0[1]), abs(self._s))
            if moved > lim.distance_max_m:
                self.reason = (f"moved {moved:.2f} m from the start, beyond the excitation's "
                               f"{lim.distance_max_m:g} m")
            w_wheels = (nu_r - nu_l) / (2.0 * self.half_track_m)
            if abs(w_wheels) > lim.w_max_radps * 1.5:
                self.reason = f"turn rate {w_wheels:.2f} rad/s beyond {lim.w_max_radps:g} rad/s"
        elif math.isfinite(rate) and abs(rate) > 0.3:
            self.reason = (f"the IMU sees the robot turn ({rate:+.2f} rad/s) during the "
                           "wheels stage: lift the wheels off the floor")
        if self.reason or t >= self.duration_s:
            self.done = True
            return 0.0, 0.0
        v = self._v.at(t)
        w = self._w.at(t)
        if not self.lifted:
            # Hold the start: the targets lean against the odometry's drift.
            v -= 1.0 * self._s
            w -= 1.0 * self._th
        targets = (v - w * self.half_track_m, v + w * self.half_track_m)
        if self.lifted:
            # Left and right run the same waves 0.1 s apart.
            targets = (v, self._v.at(max(0.0, t - 0.1)))
        tau = []
        for i, (target, nu) in enumerate(zip(targets, (nu_l, nu_r), strict=True)):
            u = self.kp * (target - nu) + self.dither_nm * self._dither(i, t)
            tau.append(min(max(u, -lim.tau_max_nm), lim.tau_max_nm))
        self._record(now, tau[0], tau[1], nu_l, nu_r, rate, x, y)
        return tau[0], tau[1]

    def brake(self, nu_l: float, nu_r: float) -> tuple[float, float, bool]:
        """One braking cycle: torques towards rest and whether both wheels are
        at rest."""
        lim = self.limits
        out = [min(max(-self.kp * nu, -lim.tau_max_nm), lim.tau_max_nm) for nu in (nu_l, nu_r)]
        rest = abs(nu_l) < _AT_REST_MPS and abs(nu_r) < _AT_REST_MPS
        return out[0], out[1], rest
