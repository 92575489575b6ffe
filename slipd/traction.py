"""Online estimate of the friction the floor can deliver under each driven wheel.

The traction estimator turns what the controller already has each control
period -- the torque applied over the last period, encoder wheel speeds, the
position fix, IMU yaw and yaw rate -- into ``mu_hat`` per wheel (an estimate of
the *peak* friction coefficient of the floor under that wheel) with a
confidence in ``[0, 1]``, with a per-step update of scalar arithmetic and no
allocation.

Force observation (per wheel ``i``, N = normal load per driven wheel
``0.5 * load_share * m * g``)::

    wheel side:  F_w,i = (tau_i - I_w dOmega_i - b Omega_i - F_c sgn(Omega_i)) / r
    body side:   F_l + F_r = m a + c_v v,   F_r - F_l = (2/d) (Ic dw + c_w w)
    F_i = F_w,i + bias_i,   bias_i = low-pass(F_b,i - F_w,i)      (complementary)
    mu_obs,i = |F_i| / N

The wheel side is fast but carries every unmodelled wheel load (gear friction,
disturbance torques) as a bias; the body side (accelerations of the position
fix and yaw rate, from fixed-gain kinematic observers) carries none of them but
lags; the complementary blend keeps the fast part of the first and the mean of
the second. ``body_force_weight`` = 0 uses the wheel side alone (no position
sensor), 1 the full blend.

The body observers themselves are driven by the torque balance with the
*measured* wheel acceleration, ``(tau_i - losses - I_w dOmega_i/dt) / r``
(``dOmega/dt`` differenced and low-passed with ``wheel_accel_filter_tau_s``):
the wheel-side load observer lags a torque step by ~50 ms, and a body
observer driven by it trailed a 3 m/s^2 trapezoid by 0.1-0.2 m/s, which
read as a slide on a dry floor.

The model need not be exact. A reflected wheel inertia or a mass below the
configured one puts force into the body side that is not there: the speed
estimate trails the robot while it accelerates and leads it while it brakes,
and the difference reads as a pushing slip (0.02 kg m^2 against a configured
0.05 trailed a 3 m/s^2 trapezoid by 0.12 m/s: a slide on a dry floor, mu_hat
0.35-0.6 on a floor whose peak is 1.17). Both errors are linear in the force, so the
estimator runs the along-track observer a second time on each of them alone
(input ``I_w (dOmega_l + dOmega_r)/dt / r`` and ``m a``, the same gains, the
fixes seeing only its distance). ``slide_inertia_error`` and
``slide_mass_error / (1 - slide_mass_error)`` times those responses, as root
sum of squares, are the speed error the model's tolerance can make
(``TractionEstimate.model_speed_error_mps``); the slip speed threshold is the
root sum of squares of it and the thresholds above (each error alone is
covered, both at their extremes at once are not). The bound
is what the model's tolerance can explain, not a fixed margin: it is zero at
constant speed and falls as the fixes correct the estimate, so a wheel that
spins up on ice (whose rim speed runs away from that bound) is still caught.

The grip shown to the governor's probe (``mu_shown``) is read through the
force balance's gain: a model whose force balance is off by a gain ``1 + k``
(a plant lighter or heavier than configured, or its wheel; on a line every
such error scales with the acceleration) reads the grip in use ``1 + k``
short until the bias has absorbed it, and the probe would hold back. A third
run of the along-track observer, on the torque balance's force alone, is the
observer's error per unit ``k``; ``k`` is the least-squares fit of the fix
innovations on it (forgotten over ``grip_gain_tau_s``, shrunk to 0 while
that response stays under ``grip_gain_noise_m``, bounded by
``grip_gain_max``), learnt only while no wheel has met the slide condition
for 0.5 s. ``mu_shown`` is the torque balance's force (measured wheel
acceleration: no observer lag) plus bias plus ``k`` times the part of the
force the bias has not absorbed yet, over N, filtered with
``grip_filter_tau_s``; a wheel meeting the slide condition shows its force
as read, and a wheel slipping on ice shows the small force its torque
balance leaves (the torque goes into the wheel's own deceleration), never
its rim's deceleration as grip. ``mu_obs``, ``mu_hat`` and the slide test
do not use ``k``.

Peak logic: a rolling wheel's ``mu_obs`` is only a lower bound of the peak. A
wheel counts as *sliding* when its slip ``s = (r Omega - u) / max(|r Omega|,
|u|, eps)`` (``u`` its ground-contact speed from the body observer) exceeds
``slip_threshold`` *and* its slip speed exceeds both
``slip_speed_threshold_mps`` and ``slide_noise_sigmas`` standard deviations of
the speed estimate's noise (learnt from the RMS of the fixes' innovations over
``fix_noise_tau_s``: 10 Hz and 50 Hz fixes, 2 mm and 10 mm of noise, one
setting) plus the speed error the model's own error can make (below), *and*
it pushes (force and slip speed of one sign, ``mu_obs`` at
least ``slide_min_mu``), all for ``slide_confirm_s``; it then works at (or
past) the peak of its friction curve, so ``mu_hat`` tracks quickly the *held
peak* of ``mu_obs`` (its maximum, decaying with ``peak_hold_tau_s``: past the
peak the force of a spinning wheel falls, e.g. to 70 % of the peak on snow at
full spin) and the confidence rises to 1. While the wheel rolls,
``mu_hat`` is raised (never lowered) toward any ``mu_obs`` larger than
``raise_ratio * mu_hat`` (the ratio keeps noise from ratcheting it up) and the
confidence decays with ``confidence_tau_s``. When a rolling wheel works at
``recover_ratio * mu_hat`` or more with a slip below ``recover_slip`` -- grip is
back, e.g. off an icy strip -- ``mu_hat`` relaxes toward the prior upper bound
``mu_prior`` (slowly: the governor's acceleration probe provides that evidence).
Before the first slide ``mu_hat`` is the prior (confidence 0).

Bad inputs (NaN/inf, dt <= 0) leave the state unchanged and are counted in
``TractionEstimate.rejected``; the outputs are always finite and within
``[mu_floor, mu_prior]``.

:class:`CoreTractionEstimator` runs it in the C++ core
(``csrc/src/traction.cpp``), for the daemon's loop and the simulations. The
reference implementation, in Python, is ``TractionEstimator`` in
``tests/reference/traction_ref.py`` (not part of the package; the same
arithmetic in the same order, and the core agrees with it to rounding, see
``tests/governor/test_traction_core.py``): change both together. This module
holds what the package needs: the parameters, the estimate type and the core
wrapper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from slipd import _core
from slipd.params import to_core

__all__ = [
    "CoreTractionEstimator",
    "TractionEstimate",
    "TractionEstimatorParams",
    "core_params",
]


@dataclass(frozen=True)
class TractionEstimatorParams:
    """Model and tuning of the traction estimator (SI units).

    The model defaults are the traction plant's (paper Table 1 plus a
    0.05 kg m^2 reflected wheel inertia, 80 % of the weight on the driven
    wheels).
    """

    wheel_radius_m: float = 0.0625
    track_m: float = 0.412
    mass_kg: float = 69.263
    yaw_inertia_kg_m2: float = 4.729
    wheel_inertia_kg_m2: float = 0.05
    driven_load_share: float = 0.8
    gravity_mps2: float = 9.80665
    # Nominal resistances (the body side subtracts them; errors bias mu_obs by
    # error / N, e.g. 1 N of drag error is 0.003 in mu).
    body_drag_ns_per_m: float = 2.0
    yaw_drag_nms: float = 0.5
    wheel_viscous_nms: float = 0.01
    wheel_coulomb_nm: float = 0.05
    coulomb_smoothing_radps: float = 0.05
    # Prior / upper bound of the peak (dry asphalt's is 1.17) and a floor.
    mu_prior: float = 1.2
    mu_floor: float = 0.005
    # Force observation.
    body_force_weight: float = 1.0     # 0: wheel side only, 1: complementary blend
    position_bandwidth_radps: float = 5.0    # triple pole of the position observer
    yaw_rate_bandwidth_radps: float = 20.0   # double pole of the yaw-rate observer
    wheel_bandwidth_radps: float = 40.0      # double pole of the wheel-speed observer
    bias_tau_s: float = 0.25           # complementary crossover
    force_filter_tau_s: float = 0.07   # low-pass on mu_obs
    # Sliding detection.
    slip_threshold: float = 0.1
    slip_speed_threshold_mps: float = 0.12
    slip_speed_floor_mps: float = 0.05  # eps in the slip denominator
    # A slide must push (force and slip speed of one sign), transmit at least
    # slide_min_mu and hold for slide_confirm_s.
    slide_min_mu: float = 0.02
    slide_confirm_s: float = 0.04
    slide_noise_sigmas: float = 4.0     # ... and clear this many sigma of the speed noise
    # ... and the body speed error a model off by these shares can make: the
    # real wheel inertia (reflected) as low as (1 - slide_inertia_error) and
    # the real mass as low as (1 - slide_mass_error) of the configured ones
    # (a heavier real robot or wheel moves the speed estimate the other way,
    # which never reads as a pushing slide).
    slide_inertia_error: float = 0.6
    slide_mass_error: float = 0.3
    fix_noise_tau_s: float = 2.0        # RMS of the fix innovations over this time
    # The body observers use tau - losses - I_w dOmega/dt (dOmega/dt measured,
    # low-passed with this time constant), not the lagging load observer.
    wheel_accel_filter_tau_s: float = 0.01
    grip_filter_tau_s: float = 0.04     # low-pass of mu_shown (the governor's shown grip)
    # The force balance's gain error learnt from the fixes while grip holds,
    # applied to mu_shown only: forgotten over grip_gain_tau_s, shrunk to 0
    # until the model's effect on the track clears grip_gain_noise_m, and
    # bounded by +-grip_gain_max.
    grip_gain_tau_s: float = 30.0
    grip_gain_noise_m: float = 0.01
    grip_gain_max: float = 0.5
    # Peak tracking.
    sliding_tau_s: float = 0.03        # mu_hat -> mu_obs while sliding
    peak_hold_tau_s: float = 0.15      # decay of the held peak of mu_obs
    raise_tau_s: float = 0.3           # mu_hat -> larger mu_obs while rolling
    raise_ratio: float = 1.1           # ... once mu_obs exceeds this share of mu_hat
    recover_ratio: float = 0.95        # rolling at >= this share of mu_hat = grip back
    recover_slip: float = 0.01         # ... with |slip| below this
    recover_tau_s: float = 3.0         # mu_hat -> mu_prior while grip is back
    confidence_tau_s: float = 3.0      # confidence decay while rolling
    confidence_rise_tau_s: float = 0.05

    def __post_init__(self) -> None:
        positive = (
            "wheel_radius_m", "track_m", "mass_kg", "yaw_inertia_kg_m2", "driven_load_share",
            "gravity_mps2", "mu_prior", "mu_floor", "position_bandwidth_radps",
            "yaw_rate_bandwidth_radps", "wheel_bandwidth_radps", "bias_tau_s",
            "force_filter_tau_s", "slip_threshold", "slip_speed_threshold_mps",
            "slip_speed_floor_mps", "sliding_tau_s", "raise_tau_s", "recover_tau_s",
            "confidence_tau_s", "confidence_rise_tau_s", "coulomb_smoothing_radps",
            "recover_slip", "peak_hold_tau_s", "fix_noise_tau_s", "wheel_accel_filter_tau_s",
            "grip_filter_tau_s", "grip_gain_tau_s", "grip_gain_noise_m",
        )
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"TractionEstimatorParams.{name} must be finite and > 0, "
                                 f"got {v!r}")
        for name in ("wheel_inertia_kg_m2", "body_drag_ns_per_m", "yaw_drag_nms",
                     "wheel_viscous_nms", "wheel_coulomb_nm", "slide_min_mu", "slide_confirm_s",
                     "slide_noise_sigmas", "slide_inertia_error", "slide_mass_error",
                     "grip_gain_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"TractionEstimatorParams.{name} must be finite and >= 0, "
                                 f"got {v!r}")
        if not self.slide_inertia_error <= 1.0:
            raise ValueError("TractionEstimatorParams.slide_inertia_error must be <= 1")
        if not self.slide_mass_error < 1.0:
            raise ValueError("TractionEstimatorParams.slide_mass_error must be < 1")
        if not 0.0 <= self.body_force_weight <= 1.0:
            raise ValueError("TractionEstimatorParams.body_force_weight must be in [0, 1]")
        if not self.driven_load_share <= 1.0:
            raise ValueError("TractionEstimatorParams.driven_load_share must be <= 1")
        if not self.mu_floor < self.mu_prior:
            raise ValueError("TractionEstimatorParams.mu_floor must be < mu_prior")
        if not self.raise_ratio >= 1.0:
            raise ValueError("TractionEstimatorParams.raise_ratio must be >= 1")
        if not 0.0 < self.recover_ratio <= 1.0:
            raise ValueError("TractionEstimatorParams.recover_ratio must be in (0, 1]")

    @property
    def normal_force_n(self) -> float:
        """Normal load on each driven wheel [N]."""
        return 0.5 * self.driven_load_share * self.mass_kg * self.gravity_mps2


@dataclass
class TractionEstimate:
    """Output of one traction estimator update (:meth:`CoreTractionEstimator.update`);
    the same object is updated in place every step (copy it to keep a history)."""

    mu_hat: list[float] = field(default_factory=lambda: [0.0, 0.0])      # per wheel (l, r)
    confidence: list[float] = field(default_factory=lambda: [0.0, 0.0])  # [0, 1]
    mu_obs: list[float] = field(default_factory=lambda: [0.0, 0.0])      # filtered |F|/N
    # The same |F|/N filtered with grip_filter_tau_s: the grip shown to the
    # governor's probing.
    mu_shown: list[float] = field(default_factory=lambda: [0.0, 0.0])
    slip: list[float] = field(default_factory=lambda: [0.0, 0.0])        # estimated slip
    sliding: list[bool] = field(default_factory=lambda: [False, False])
    force_n: list[float] = field(default_factory=lambda: [0.0, 0.0])     # fused F_i [N]
    body_speed_mps: float = 0.0
    body_accel_mps2: float = 0.0
    speed_noise_mps: float = 0.0   # 1-sigma of body_speed_mps from the fixes' noise
    # The error of body_speed_mps the model's tolerated error can make [m/s]
    # (added to the slide test's slip speed threshold).
    model_speed_error_mps: float = 0.0
    # The force balance's learnt gain error k (its force reads 1 + k of the
    # floor's, relative to the configured normal load): applied to mu_shown.
    grip_gain: float = 0.0
    rejected: int = 0              # updates refused for bad input

    @property
    def mu_hat_min(self) -> float:
        """The smaller wheel estimate: what both wheels can deliver."""
        return min(self.mu_hat[0], self.mu_hat[1])

    @property
    def confidence_min(self) -> float:
        return min(self.confidence[0], self.confidence[1])


def core_params(
    params: TractionEstimatorParams | _core.TractionEstimatorParams,
) -> _core.TractionEstimatorParams:
    """The core's parameter struct with every field of ``params``
    (:func:`slipd.params.to_core`). A core struct (e.g.
    ``Config.traction_params()``) is returned as it is."""
    if isinstance(params, _core.TractionEstimatorParams):
        return params
    return to_core(params, _core.TractionEstimatorParams)


class CoreTractionEstimator:
    """The traction estimator computed by the C++ core, with the API of the
    Python reference (tests/reference/traction_ref.py ``TractionEstimator``).

    :meth:`update` and :meth:`reset` refresh the one :class:`TractionEstimate`
    object (as the reference does). A real-time loop calls the bare core's
    ``update_scalars`` instead (:attr:`core`), which returns the five numbers
    a loop needs and fills no object; reading :attr:`estimate` refreshes it
    from the core, so it is current after either.
    """

    def __init__(self, params: TractionEstimatorParams | None = None) -> None:
        self._params = params if params is not None else TractionEstimatorParams()
        self._core = _core.TractionEstimator(core_params(self._params))
        self._estimate = TractionEstimate()
        self._fill(self._core.estimate)

    @property
    def params(self) -> TractionEstimatorParams:
        """The parameters (fixed: the core holds its own validated copy)."""
        return self._params

    @property
    def core(self) -> _core.TractionEstimator:
        """The core estimator itself. Its ``update_scalars(dt_s, tau_l_nm,
        tau_r_nm, omega_l_radps, omega_r_radps, x_m, y_m, yaw_rad,
        yaw_rate_radps, fix_fresh=True)`` is :meth:`update` for a real-time
        loop (bind it once: one core call with the GIL held, about a
        microsecond) and returns ``(mu_hat_l, mu_hat_r, confidence_l,
        confidence_r, body_speed_mps)`` after the update (the previous values
        when the input was rejected)."""
        return self._core

    @property
    def estimate(self) -> TractionEstimate:
        """The current estimate, refreshed from the core on each read (the
        same object every time)."""
        return self._fill(self._core.estimate)

    def reset(self, x_m: float | None = None, y_m: float | None = None,
              yaw_rad: float | None = None) -> None:
        """Back to the prior (confidence 0). The observers start at rest at the
        given pose (x_m, y_m [m], yaw_rad [rad]; all three, else it is taken
        from the first update)."""
        self._core.reset(x_m, y_m, yaw_rad)
        self._fill(self._core.estimate)

    def update(
        self,
        dt_s: float,
        tau_l_nm: float,
        tau_r_nm: float,
        omega_l_radps: float,
        omega_r_radps: float,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        yaw_rate_radps: float,
        fix_fresh: bool = True,
    ) -> TractionEstimate:
        """Advance one control period, with the torque applied over the period
        that just ended and the measurements at its end.

        Args:
            dt_s: period length [s] (> 0).
            tau_l_nm, tau_r_nm: wheel torques applied over the period [N m].
            omega_l_radps, omega_r_radps: measured wheel angular speeds [rad/s].
            x_m, y_m: position fix [m]; yaw_rad: IMU heading [rad];
            yaw_rate_radps: IMU yaw rate [rad/s].
            fix_fresh: whether (x_m, y_m) is a new fix since the last update.
                A held fix repeated between updates of a slower position
                sensor would look like a stopped robot: pass False and the
                along-track observer only predicts (from the wheel forces);
                the next fresh fix corrects it over the whole gap, with the
                bandwidth reduced to what that fix rate supports
                (``min(position_bandwidth_radps, 0.25 / gap)``).

        Returns the (reused) :class:`TractionEstimate`; bad input (NaN/inf,
        dt <= 0) leaves the state unchanged and is counted in its
        ``rejected``."""
        return self._fill(self._core.update(dt_s, tau_l_nm, tau_r_nm, omega_l_radps,
                                            omega_r_radps, x_m, y_m, yaw_rad, yaw_rate_radps,
                                            fix_fresh))

    def _fill(self, c: _core.TractionEstimate) -> TractionEstimate:
        e = self._estimate
        e.mu_hat[:] = c.mu_hat
        e.confidence[:] = c.confidence
        e.mu_obs[:] = c.mu_obs
        e.mu_shown[:] = c.mu_shown
        e.slip[:] = c.slip
        e.sliding[:] = c.sliding
        e.force_n[:] = c.force_n
        e.body_speed_mps = c.body_speed_mps
        e.body_accel_mps2 = c.body_accel_mps2
        e.speed_noise_mps = c.speed_noise_mps
        e.model_speed_error_mps = c.model_speed_error_mps
        e.grip_gain = c.grip_gain
        e.rejected = c.rejected
        return e
