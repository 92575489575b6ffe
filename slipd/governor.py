"""Traction-aware reference governor.

The governor replays a planned :class:`~slipd.trajectory.Trajectory`
through a *virtual time* ``tau`` that advances at ``dtau/dt = lambda`` in
``[0, 1]`` (time scaling: the path is never changed, only how fast it is
traversed). Each control period it picks the largest ``lambda`` such that the
reference speed ``v = lambda * ds/dtau``

* stays on the braking curve ``v <= sqrt(2 d (L - s))`` with
  ``d = margin * mu_hat * g * load_share`` (friction-ellipse reduced by the
  lateral acceleration ``kappa v^2``), so the robot can still stop at the goal;
* grows by at most ``a dt`` per period, ``a = margin * mu_hat * g * load_share
  * (1 + probe_gain * (1 - confidence)) - drag * v`` (the probe share lets a
  not-yet-confident estimate find out whether more grip is available; braking
  never probes);
* keeps the reference close to the robot (the *virtual vehicle* waits):
  ``v <= v_robot + lead_gain * (lead_target - lead)`` with ``lead = s_ref -
  s_robot`` the arc-length lead over the robot's projection on the path, and
  ``v = 0`` once ``lead >= lead_max``.

Grip before slip (``probing``, on by default). mu_hat falls only
while a wheel slides, and a wheel cruising at constant speed never does, so
the point estimate says nothing about the braking the stop at the goal will
need. Braking is therefore planned from a lower confidence bound

    mu_lcb = min(mu_hat, max(mu_assured, mu_shown))

(``d = min(brake_margin * a_tan(mu_hat), a_tan(mu_lcb))``, ``a_tan`` the
friction ellipse's tangential share), where ``mu_shown`` is the grip the floor
has shown: the largest ``hypot(mu_used, kappa v^2 / (g share))`` the wheels
have transmitted without sliding, trusted for ``grip_hold_m`` of travel and
then fading with ``grip_fade_m`` (floors change); a slide caps it at
``brake_margin`` of what the sliding wheel transmits for the next
``grip_hold_m``, a later slide within it lowering that cap, never raising
it (unless it transmits less than the grip just shown there: then the slide
is the estimator's, read as the force is released). When the
bound does not cover (within ``probe_accept``) the braking the path ahead
needs (the largest planned deceleration from here on, ``mu_need``), its
braking curve would bind within ``probe_lead_s`` and no
recent slide has measured the floor (confidence below
``probe_confidence_max``) and the plan itself is not braking, the reference
decelerates at that level over ``probe_accept`` for up to
``probe_duration_s`` (a *probe*, jerk-limited in and out by the larger of
``probe_jerk_mps3`` and 10 a_need / ``probe_duration_s``; the waiting
deceleration ``wait_decel_mps2`` does not hold it back). If the wheels
transmit it, the shown grip covers the stop; if a wheel slides, mu_hat
learns the floor as it always did and the slide caps the bound. Either way
the probe ends and the speed is restored along an S-curve at no more than
the probe's rate, up to what the braking curve (planned from the bound) and
the acceleration budget allow: a slide during a probe never holds the
reference at the probe's speed. A stop
(:meth:`CoreGovernor.stop`) brakes on the point estimate as before.

When no limit binds, ``lambda = 1`` and the output is the planned reference
sample for sample (to rounding), so feasible references are left untouched
(but for the probes, which touch them on purpose).
``tau`` never decreases and ``lambda >= 0``, so the reference never moves
backwards; bad inputs (NaN, negative or zero mu, NaN pose) fall back to safe
values and every output is finite.

:class:`CoreGovernor` runs the law in the C++ core (``csrc/src/core/governor.cpp``)
for the daemon's 1 kHz loop and the simulations, on the tables
:func:`_governor_tables` builds. Its reference implementation, a plain Python
per-step object, is ``ReferenceGovernor`` in ``tests/reference/governor_ref.py``
(not part of the package: its update costs too much of a 1 kHz period).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

import slipd_core as _core
from slipd.params import to_core
from slipd.trajectory import Trajectory

__all__ = ["CoreGovernor", "GovernorOutput", "GovernorParams", "MuPrior"]

# The floor's remembered peak friction at points (x [m], y [m]) -> mu, inf
# where nothing is known (slipd.traction_map.TractionMap.prior_along).
MuPrior = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class GovernorParams:
    """Tuning of the reference governor (SI units)."""

    margin: float = 0.85              # share of the estimated friction accelerating may use
    brake_margin: float = 0.8         # share braking may use (braking never probes)
    driven_load_share: float = 0.8    # share of the weight on the driven wheels
    gravity_mps2: float = 9.80665
    drag_per_mass_1ps: float = 2.0 / 69.263  # body drag / mass [1/s] (accel budget only)
    probe_gain: float = 0.5           # extra acceleration budget at zero confidence
    lead_target_m: float = 0.05       # lead the reference may keep over the robot
    lead_gain_1ps: float = 5.0        # speed per metre of lead error
    lead_max_m: float = 0.15          # the reference holds at this lead
    wait_decel_mps2: float = 2.0      # how hard the reference may slow to wait for the robot
    mu_floor: float = 0.005           # mu_hat is clamped to [mu_floor, mu_cap]
    mu_cap: float = 2.0
    # Grip before slip: braking is planned from a lower confidence
    # bound on mu, and a short deceleration probe finds out whether the floor
    # gives the braking the path ahead needs before it is needed.
    probing: bool = True              # plan braking from the bound and probe
    mu_assured: float = 0.04          # grip every floor is assumed to give: the bound's floor
    grip_hold_m: float = 1.5          # grip the floor has shown is trusted this far [m] ...
    grip_fade_m: float = 0.5          # ... then fades with this e-folding distance [m]
    probe_accept: float = 0.95        # grip shown within this share of the need covers it
    probe_lead_s: float = 0.25        # probe this long before the bound's braking curve binds [s]
    probe_duration_s: float = 0.3     # longest probe [s]
    probe_jerk_mps3: float = 10.0     # least jerk into and out of a probe [m/s^3]
    probe_min_speed_mps: float = 0.1  # no probe below this reference speed [m/s]
    probe_confidence_max: float = 0.25  # no probe while mu_hat's confidence is above this

    def __post_init__(self) -> None:
        for name in ("margin", "brake_margin", "driven_load_share", "gravity_mps2", "lead_target_m",
                     "lead_gain_1ps", "lead_max_m", "wait_decel_mps2", "mu_floor", "mu_cap"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"GovernorParams.{name} must be finite and > 0, got {v!r}")
        for name in ("drag_per_mass_1ps", "probe_gain"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"GovernorParams.{name} must be finite and >= 0, got {v!r}")
        for name in ("mu_assured", "grip_fade_m", "probe_duration_s", "probe_jerk_mps3"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"GovernorParams.{name} must be finite and > 0, got {v!r}")
        for name in ("grip_hold_m", "probe_lead_s", "probe_min_speed_mps"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"GovernorParams.{name} must be finite and >= 0, got {v!r}")
        if not (0.0 <= self.probe_confidence_max <= 1.0):
            raise ValueError("GovernorParams.probe_confidence_max must be in [0, 1], got "
                             f"{self.probe_confidence_max!r}")
        if not (0.0 < self.probe_accept <= 1.0):
            raise ValueError(
                f"GovernorParams.probe_accept must be in (0, 1], got {self.probe_accept!r}")
        if not isinstance(self.probing, bool):
            raise ValueError(f"GovernorParams.probing must be a bool, got {self.probing!r}")
        if self.lead_max_m <= self.lead_target_m:
            raise ValueError("GovernorParams.lead_max_m must exceed lead_target_m")
        if self.mu_floor >= self.mu_cap:
            raise ValueError("GovernorParams.mu_floor must be < mu_cap")


@dataclass
class GovernorOutput:
    """One period's reference; the same object is updated in place."""

    ref: list[float] = field(default_factory=lambda: [0.0] * 7)  # x, y, theta, v, w, dv, dw
    s_ref_m: float = 0.0           # reference arc length
    s_robot_m: float = 0.0         # robot's projection on the path (may pass L)
    lead_m: float = 0.0            # s_ref - s_robot
    time_scale: float = 1.0        # lambda = dtau/dt
    virtual_time_s: float = 0.0    # tau
    accel_limit_mps2: float = math.inf
    decel_limit_mps2: float = math.inf
    done: bool = False             # the reference has reached the goal
    rejected: int = 0              # updates refused (bad dt)
    mu_lcb: float = math.nan       # lower confidence bound on mu braking was planned from
    mu_shown: float = 0.0          # grip the floor has shown (held, then fading)
    probing: bool = False          # a deceleration probe is on
    probes: int = 0                # probes since reset
    mu_map_ahead: float = math.inf  # least remembered grip from here to the goal (inf: none)


@dataclass(frozen=True)
class _GovernorTables:
    """The tables both governors run on, built once from a trajectory."""

    # Per virtual time on the grid tau_k = k dt_s, k = 0..n ((n + 1,) each).
    s_m: np.ndarray            # arc length [m]
    v_mps: np.ndarray          # planned speed ds/dt [m/s]
    a_mps2: np.ndarray         # planned acceleration [m/s^2]
    x_m: np.ndarray
    y_m: np.ndarray
    theta_rad: np.ndarray
    kappa_1pm: np.ndarray      # curvature [1/m]
    dkappa_1pm2: np.ndarray    # its arc-length derivative [1/m^2]
    n: int
    # Uniform arc-length grid s_j = j grid_spacing_m for projecting the robot
    # on the path: position [m] and cosine/sine of the path heading.
    grid_x_m: np.ndarray
    grid_y_m: np.ndarray
    grid_cos: np.ndarray
    grid_sin: np.ndarray
    grid_mu_prior: np.ndarray  # the traction map's grip on the grid (inf: unknown)
    grid_spacing_m: float
    length_m: float            # path length L [m]
    duration_s: float          # planned duration [s]


def _governor_tables(trajectory: Trajectory, dt_s: float,
                     mu_prior: MuPrior | None = None) -> _GovernorTables:
    """Sample ``trajectory`` on the virtual-time grid of step ``dt_s`` [s]
    (one row past the end) and its path on a 1 cm arc-length grid, with the
    floor's remembered grip there (``mu_prior(x, y)``; inf where unknown)."""
    length_m = float(trajectory.path.length_m)
    duration_s = float(trajectory.duration_s)
    n = int(math.ceil(duration_s / dt_s - 1e-9)) + 1
    t = np.arange(n + 1) * dt_s
    s, v, a = trajectory.profile.evaluate(t)
    x, y, th, k, dk = trajectory.path.evaluate(s)
    m = max(2, int(math.ceil(length_m / 0.01)) + 1)
    sg = np.linspace(0.0, length_m, m)
    gx, gy, gh, _, _ = trajectory.path.evaluate(sg)
    gmu = (np.full(m, np.inf) if mu_prior is None
           else np.asarray(mu_prior(np.asarray(gx, dtype=float), np.asarray(gy, dtype=float)),
                           dtype=float))
    f64 = np.ascontiguousarray
    return _GovernorTables(
        s_m=f64(s, dtype=float), v_mps=f64(v, dtype=float), a_mps2=f64(a, dtype=float),
        x_m=f64(x, dtype=float), y_m=f64(y, dtype=float), theta_rad=f64(th, dtype=float),
        kappa_1pm=f64(k, dtype=float), dkappa_1pm2=f64(dk, dtype=float), n=n,
        grid_x_m=f64(gx, dtype=float), grid_y_m=f64(gy, dtype=float),
        grid_cos=f64(np.cos(gh), dtype=float), grid_sin=f64(np.sin(gh), dtype=float),
        grid_mu_prior=f64(gmu, dtype=float),
        grid_spacing_m=length_m / (m - 1), length_m=length_m, duration_s=duration_s)


class CoreGovernor:
    """The governor's law run by the C++ core (``slipd_core.Governor``,
    ``csrc/src/core/governor.cpp``). The reference implementation is
    ``ReferenceGovernor`` in tests/reference/governor_ref.py (the same tables,
    branches and floating-point operations, so the two agree to rounding; the
    core costs a fraction of it per period).

    The reference's constructor and public API. Differences: ``params`` is read-only (the
    core keeps its own validated copy), and ``output`` is a property that
    copies the core's last output into one reused :class:`GovernorOutput`
    (so it is current after :meth:`update_scalars` too).
    """

    def __init__(self, trajectory: Trajectory, dt_s: float,
                 params: GovernorParams | None = None, mu_prior: MuPrior | None = None) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"CoreGovernor.dt_s must be finite and > 0, got {dt_s!r}")
        self._params = params if params is not None else GovernorParams()
        self.trajectory = trajectory
        self.dt_s = float(dt_s)
        tb = _governor_tables(trajectory, dt_s, mu_prior)
        self.length_m = tb.length_m
        self.duration_s = tb.duration_s
        self._core = _core.Governor(
            tb.s_m, tb.v_mps, tb.a_mps2, tb.x_m, tb.y_m, tb.theta_rad, tb.kappa_1pm,
            tb.dkappa_1pm2, tb.grid_x_m, tb.grid_y_m, tb.grid_cos, tb.grid_sin,
            tb.grid_spacing_m, tb.length_m, tb.duration_s, self.dt_s,
            to_core(self._params, _core.GovernorParams), tb.grid_mu_prior)
        self._output = GovernorOutput()
        self._sync(self._core.output)

    @property
    def params(self) -> GovernorParams:
        """The tuning the core runs with (read-only)."""
        return self._params

    @property
    def output(self) -> GovernorOutput:
        """The last period's reference, copied from the core (the same object
        every time, updated in place)."""
        return self._sync(self._core.output)

    @property
    def stopping(self) -> bool:
        """:meth:`stop` was called since the last :meth:`reset`."""
        return bool(self._core.stopping)

    @property
    def core(self) -> _core.Governor:
        """The core governor itself (what ``slipd_core.Cycle.set_governor``
        takes)."""
        return self._core

    def _sync(self, c: _core.GovernorOutput) -> GovernorOutput:
        o = self._output
        o.ref[:] = c.ref
        o.s_ref_m = c.s_ref_m
        o.s_robot_m = c.s_robot_m
        o.lead_m = c.lead_m
        o.time_scale = c.time_scale
        o.virtual_time_s = c.virtual_time_s
        o.accel_limit_mps2 = c.accel_limit_mps2
        o.decel_limit_mps2 = c.decel_limit_mps2
        o.done = c.done
        o.rejected = c.rejected
        o.mu_lcb = c.mu_lcb
        o.mu_shown = c.mu_shown
        o.probing = c.probing
        o.probes = c.probes
        o.mu_map_ahead = c.mu_map_ahead
        return o

    def reset(self) -> None:
        """Back to the start of the trajectory (at rest, lambda = 1)."""
        self._core.reset()

    def stop(self, decel_mps2: float) -> None:
        """Bring the reference to rest along the path as soon as allowed: from
        the current reference speed at ``decel_mps2`` or less (the friction
        budget ``brake_margin * mu_hat ...`` if smaller), never past the goal.
        The reference keeps waiting for the robot (virtual vehicle) while it
        brakes; once at rest it holds there and ``output.done`` is True. A bad
        ``decel_mps2`` (NaN, <= 0) takes ``wait_decel_mps2``."""
        self._core.stop(decel_mps2)

    def update(self, dt_s: float, x_m: float, y_m: float, robot_speed_mps: float,
               mu_hat: float, confidence: float, mu_used: float = math.nan,
               sliding: bool = False) -> GovernorOutput:
        """Advance one control period.

        Args:
            dt_s: period [s] (> 0; otherwise the last reference is returned).
            x_m, y_m: measured robot position [m].
            robot_speed_mps: estimated robot speed along its heading [m/s].
            mu_hat: estimated available (peak) friction coefficient; the
                smaller wheel's is the safe choice.
            confidence: its confidence in [0, 1].
            mu_used: longitudinal friction the wheels transmit now without
                sliding (the smaller wheel's |F|/N, ``mu_obs``): grip the floor
                has shown. NaN: nothing shown.
            sliding: a wheel is sliding (the floor gives no more than mu_hat).

        Returns the (reused) :class:`GovernorOutput`; ``output.ref`` is the
        reference (x, y, theta, v, w, dv, dw) for this period.
        """
        return self._sync(self._core.update(dt_s, x_m, y_m, robot_speed_mps, mu_hat, confidence,
                                            mu_used, sliding))

    def update_scalars(self, dt_s: float, x_m: float, y_m: float, robot_speed_mps: float,
                       mu_hat: float, confidence: float, mu_used: float = math.nan,
                       sliding: bool = False) -> tuple[float, ...]:
        """:meth:`update` for the 1 kHz loop: one call into the core (GIL held)
        and no copy into ``output``. Returns ``(x [m], y [m], theta [rad],
        v [m/s], w [rad/s], dv [m/s^2], dw [rad/s^2], time_scale [-], lead_m [m],
        virtual_time_s [s], done)``."""
        return self._core.update_scalars(  # type: ignore[no-any-return]
            dt_s, x_m, y_m, robot_speed_mps, mu_hat, confidence, mu_used, sliding)
