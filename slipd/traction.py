"""Online estimate of the friction the floor can deliver under each driven wheel.

:class:`TractionEstimator` turns what the controller already has each control
period -- the torque applied over the last period, encoder wheel speeds, the
position fix, IMU yaw and yaw rate -- into ``mu_hat`` per wheel (an estimate of
the *peak* friction coefficient of the floor under that wheel) with a
confidence in ``[0, 1]``. It is a plain class with a per-step
:meth:`TractionEstimator.update` made of scalar float arithmetic (no NumPy, no
I/O, no allocation beyond Python floats), cheap enough for a 1 kHz loop.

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

Peak logic: a rolling wheel's ``mu_obs`` is only a lower bound of the peak. A
wheel counts as *sliding* when its slip ``s = (r Omega - u) / max(|r Omega|,
|u|, eps)`` (``u`` its ground-contact speed from the body observer) exceeds
``slip_threshold`` *and* its slip speed exceeds ``slip_speed_threshold_mps``;
it then works at (or past) the peak of its friction curve, so ``mu_hat``
tracks quickly the *held peak* of ``mu_obs`` (its maximum, decaying with
``peak_hold_tau_s``: past the peak the force of a spinning wheel falls, e.g.
to 70 % of the peak on snow at full spin) and the confidence rises to 1. While the wheel rolls,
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

:class:`CoreTractionEstimator` is the same estimator computed by the C++ core
(``csrc/src/traction.cpp``, the same arithmetic in the same order; it agrees
with :class:`TractionEstimator` to rounding, see
``tests/governor/test_traction_core.py``), for the daemon's loop. This module's
:class:`TractionEstimator` stays the reference implementation: change both
together.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from slipd import _core

__all__ = [
    "CoreTractionEstimator",
    "TractionEstimate",
    "TractionEstimator",
    "TractionEstimatorParams",
    "core_params",
]


# Largest bandwidth * fix interval of the along-track correction (its gains
# are 3 w h, 3 w^2 h, w^3 h: at w h = 0.25 the first is 0.75, still < 1).
_FIX_GAP_BANDWIDTH = 0.25


@dataclass(frozen=True)
class TractionEstimatorParams:
    """Model and tuning of :class:`TractionEstimator` (SI units).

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
    position_bandwidth_radps: float = 20.0   # triple pole of the position observer
    yaw_rate_bandwidth_radps: float = 20.0   # double pole of the yaw-rate observer
    wheel_bandwidth_radps: float = 40.0      # double pole of the wheel-speed observer
    bias_tau_s: float = 0.25           # complementary crossover
    force_filter_tau_s: float = 0.05   # low-pass on mu_obs
    # Sliding detection.
    slip_threshold: float = 0.05
    slip_speed_threshold_mps: float = 0.03
    slip_speed_floor_mps: float = 0.05  # eps in the slip denominator
    # Peak tracking.
    sliding_tau_s: float = 0.03        # mu_hat -> mu_obs while sliding
    peak_hold_tau_s: float = 0.3       # decay of the held peak of mu_obs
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
            "recover_slip", "peak_hold_tau_s",
        )
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"TractionEstimatorParams.{name} must be finite and > 0, "
                                 f"got {v!r}")
        for name in ("wheel_inertia_kg_m2", "body_drag_ns_per_m", "yaw_drag_nms",
                     "wheel_viscous_nms", "wheel_coulomb_nm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"TractionEstimatorParams.{name} must be finite and >= 0, "
                                 f"got {v!r}")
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
    """Output of one :meth:`TractionEstimator.update`; the same object is
    updated in place every step (copy it to keep a history)."""

    mu_hat: list[float] = field(default_factory=lambda: [0.0, 0.0])      # per wheel (l, r)
    confidence: list[float] = field(default_factory=lambda: [0.0, 0.0])  # [0, 1]
    mu_obs: list[float] = field(default_factory=lambda: [0.0, 0.0])      # filtered |F|/N
    slip: list[float] = field(default_factory=lambda: [0.0, 0.0])        # estimated slip
    sliding: list[bool] = field(default_factory=lambda: [False, False])
    force_n: list[float] = field(default_factory=lambda: [0.0, 0.0])     # fused F_i [N]
    body_speed_mps: float = 0.0
    body_accel_mps2: float = 0.0
    rejected: int = 0              # updates refused for bad input

    @property
    def mu_hat_min(self) -> float:
        """The smaller wheel estimate: what both wheels can deliver."""
        return min(self.mu_hat[0], self.mu_hat[1])

    @property
    def confidence_min(self) -> float:
        return min(self.confidence[0], self.confidence[1])


class TractionEstimator:
    """Per-wheel peak-friction estimator; see the module docstring.

    Call :meth:`update` once per control period with the torque that was
    applied over the period that just ended and the measurements at its end.
    """

    def __init__(self, params: TractionEstimatorParams | None = None) -> None:
        self.params = params if params is not None else TractionEstimatorParams()
        p = self.params
        self._normal_n = p.normal_force_n
        self.estimate = TractionEstimate()
        self.reset()
        del p

    # ------------------------------------------------------------------ state
    def reset(self, x_m: float | None = None, y_m: float | None = None,
              yaw_rad: float | None = None) -> None:
        """Back to the prior (confidence 0). The observers start at rest at the
        given pose, or at the first measurement if none is given."""
        p = self.params
        self._init = x_m is not None and y_m is not None and yaw_rad is not None
        # Along-track distance integrated from the position fixes, and its
        # observer: distance, speed, force bias (sum of both wheels).
        self._x_last = x_m if x_m is not None else 0.0
        self._y_last = y_m if y_m is not None else 0.0
        self._track = self._sig = self._v = self._bias_sum = 0.0
        self._fix_gap = 0.0  # time since the last fresh fix [s]
        self._k_dt = -1.0    # period the cached filter coefficients are for
        self._k: tuple[float, ...] = ()
        # Yaw-rate observer: rate and force-difference bias.
        self._w = self._bias_diff = 0.0
        # Wheel load observers: speed and load torque.
        self._om = [0.0, 0.0]
        self._load = [0.0, 0.0]
        self._wheel_init = False
        self._mu_obs = [0.0, 0.0]
        self._peak = [0.0, 0.0]
        self._mu = [p.mu_prior, p.mu_prior]
        self._conf = [0.0, 0.0]
        e = self.estimate
        e.mu_hat[:] = self._mu
        e.confidence[:] = self._conf
        e.mu_obs[:] = [0.0, 0.0]
        e.slip[:] = [0.0, 0.0]
        e.sliding[:] = [False, False]
        e.force_n[:] = [0.0, 0.0]
        e.body_speed_mps = 0.0
        e.body_accel_mps2 = 0.0
        e.rejected = 0

    # ------------------------------------------------------------------ step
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
        """Advance one control period.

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

        Returns the (reused) :class:`TractionEstimate`.
        """
        e = self.estimate
        # One finiteness test for all: a NaN or infinity anywhere makes the sum
        # non-finite (finite values cannot overflow it at these magnitudes).
        if not (math.isfinite(dt_s + tau_l_nm + tau_r_nm + omega_l_radps + omega_r_radps
                              + x_m + y_m + yaw_rad + yaw_rate_radps) and dt_s > 0.0):
            e.rejected += 1
            return e
        p = self.params
        dt = dt_s
        if not self._init:
            self._x_last, self._y_last = x_m, y_m
            self._init = True
        if not self._wheel_init:
            self._om[0], self._om[1] = omega_l_radps, omega_r_radps
            self._w = yaw_rate_radps
            self._wheel_init = True

        # --- wheel load observers: I_w dOmega = tau - losses - d, d = r F + unmodelled
        r = p.wheel_radius_m
        ww = p.wheel_bandwidth_radps
        k1w, k2w = 2.0 * ww * dt, ww * ww * dt * p.wheel_inertia_kg_m2
        inertia = p.wheel_inertia_kg_m2
        taus = (tau_l_nm, tau_r_nm)
        meas = (omega_l_radps, omega_r_radps)
        f_wheel = [0.0, 0.0]
        for i in (0, 1):
            om = self._om[i]
            loss = (p.wheel_viscous_nms * om
                    + p.wheel_coulomb_nm * _smooth_sign(om / p.coulomb_smoothing_radps))
            if inertia > 0.0:
                om += (taus[i] - loss - self._load[i]) / inertia * dt
                r_om = meas[i] - om
                self._om[i] = om + k1w * r_om
                self._load[i] -= k2w * r_om
            else:  # massless wheel: the torque balance is static
                self._om[i] = meas[i]
                self._load[i] = taus[i] - loss
            f_wheel[i] = self._load[i] / r

        # --- along-track observer from the position fixes, driven by the wheel
        # forces; its bias state absorbs what the wheel side gets wrong.
        wb = p.body_force_weight
        m = p.mass_kg
        a_in = (f_wheel[0] + f_wheel[1] + self._bias_sum
                - p.body_drag_ns_per_m * self._v) / m
        sig = self._sig + self._v * dt + 0.5 * a_in * dt * dt
        v = self._v + a_in * dt
        gap = self._fix_gap + dt
        if fix_fresh:
            c, s = math.cos(yaw_rad), math.sin(yaw_rad)
            self._track += (x_m - self._x_last) * c + (y_m - self._y_last) * s
            self._x_last, self._y_last = x_m, y_m
            # Correct over the time since the last fix (one period when every
            # update brings a fix: then exactly the per-step observer).
            wp = _FIX_GAP_BANDWIDTH / gap
            if p.position_bandwidth_radps < wp:
                wp = p.position_bandwidth_radps
            r_s = self._track - sig
            sig += 3.0 * wp * gap * r_s
            v += 3.0 * wp * wp * gap * r_s
            self._bias_sum += wb * m * wp * wp * wp * gap * r_s
            gap = 0.0
        self._fix_gap = gap
        self._sig = sig
        self._v = v

        # --- yaw-rate observer, driven by the wheel force difference ----------
        half = 0.5 * p.track_m
        wy = p.yaw_rate_bandwidth_radps
        ic = p.yaw_inertia_kg_m2
        dw_in = (half * (f_wheel[1] - f_wheel[0] + self._bias_diff)
                 - p.yaw_drag_nms * self._w) / ic
        w_pred = self._w + dw_in * dt
        r_w = yaw_rate_radps - w_pred
        self._w = w_pred + 2.0 * wy * dt * r_w
        self._bias_diff += wb * (ic / half) * wy * wy * dt * r_w
        w = self._w

        bias = (0.5 * (self._bias_sum - self._bias_diff), 0.5 * (self._bias_sum + self._bias_diff))
        u = (v - w * half, v + w * half)
        if dt != self._k_dt:  # filter coefficients for this period (usually constant)
            self._k_dt = dt
            self._k = (dt / (p.force_filter_tau_s + dt), dt / (p.sliding_tau_s + dt),
                       dt / (p.peak_hold_tau_s + dt), dt / (p.raise_tau_s + dt),
                       dt / (p.recover_tau_s + dt), dt / p.confidence_tau_s,
                       dt / (p.confidence_rise_tau_s + dt))
        k_f, k_sl, k_pk, k_up, k_rec, k_cd, k_cr = self._k
        n_force = self._normal_n
        floor_mps = p.slip_speed_floor_mps
        slip_th, speed_th = p.slip_threshold, p.slip_speed_threshold_mps
        raise_ratio, recover_ratio = p.raise_ratio, p.recover_ratio
        mu_floor, mu_prior = p.mu_floor, p.mu_prior
        mu_obs_s, peak_s, mu_s, conf_s = self._mu_obs, self._peak, self._mu, self._conf
        for i in (0, 1):
            f = f_wheel[i] + bias[i]
            mu_raw = abs(f) / n_force
            mu_obs = mu_obs_s[i] + k_f * (mu_raw - mu_obs_s[i])
            mu_obs_s[i] = mu_obs
            # Held peak: a wheel that slides has just passed the top of its curve.
            peak = peak_s[i]
            peak = mu_obs if mu_obs > peak else peak - k_pk * (peak - mu_obs)
            peak_s[i] = peak
            rim = r * self._om[i]
            ui = u[i]
            slip_speed = rim - ui
            denom = abs(rim)
            au = abs(ui)
            if au > denom:
                denom = au
            if floor_mps > denom:
                denom = floor_mps
            slip = slip_speed / denom
            sliding = abs(slip) > slip_th and abs(slip_speed) > speed_th
            mu = mu_s[i]
            conf = conf_s[i]
            if sliding:
                mu += k_sl * (peak - mu)
                conf += k_cr * (1.0 - conf)
            else:
                if mu_obs > raise_ratio * mu:
                    mu += k_up * (mu_obs / raise_ratio - mu)
                elif mu_obs >= recover_ratio * mu and abs(slip) < p.recover_slip:
                    mu += k_rec * (mu_prior - mu)
                conf -= k_cd * conf
            mu = mu_floor if mu < mu_floor else (mu_prior if mu > mu_prior else mu)
            conf = 0.0 if conf < 0.0 else (1.0 if conf > 1.0 else conf)
            mu_s[i] = mu
            conf_s[i] = conf
            e.mu_hat[i] = mu
            e.confidence[i] = conf
            e.mu_obs[i] = mu_obs
            e.slip[i] = slip
            e.sliding[i] = sliding
            e.force_n[i] = f
        e.body_accel_mps2 = a_in
        e.body_speed_mps = v
        return e


def _smooth_sign(x: float) -> float:
    return x / math.sqrt(1.0 + x * x)


def core_params(params: TractionEstimatorParams) -> _core.TractionEstimatorParams:
    """The core's parameter struct with every field of ``params`` (a field the
    core does not have raises AttributeError: the two definitions drifted)."""
    cp = _core.TractionEstimatorParams()
    for f in dataclasses.fields(params):
        setattr(cp, f.name, float(getattr(params, f.name)))
    return cp


class CoreTractionEstimator:
    """:class:`TractionEstimator` computed by the C++ core, with the same API.

    :meth:`update` and :meth:`reset` refresh the one :class:`TractionEstimate`
    object (as :class:`TractionEstimator` does); :meth:`update_scalars` is the
    real-time call, which returns the five numbers a loop needs and leaves that
    object alone. Reading :attr:`estimate` refreshes it from the core, so it is
    current after either kind of update.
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
        """The core estimator itself. Its ``update_scalars`` is
        :meth:`update_scalars` without this class's Python frame (which costs
        about as much as the update): bind it once in a loop."""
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
        from the first update), as :meth:`TractionEstimator.reset`."""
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
        """Advance one control period; arguments and result as
        :meth:`TractionEstimator.update` (period [s], torques applied over it
        [N m], wheel speeds [rad/s], position fix [m], IMU yaw [rad] and yaw
        rate [rad/s], whether the fix is new). Returns the (reused)
        :class:`TractionEstimate`; bad input is counted in its ``rejected``."""
        return self._fill(self._core.update(dt_s, tau_l_nm, tau_r_nm, omega_l_radps,
                                            omega_r_radps, x_m, y_m, yaw_rad, yaw_rate_radps,
                                            fix_fresh))

    def update_scalars(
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
    ) -> tuple[float, float, float, float, float]:
        """The same update as :meth:`update` for a real-time loop: one core
        call with the GIL held (about a microsecond), no estimate object.

        Returns ``(mu_hat_l, mu_hat_r, confidence_l, confidence_r,
        body_speed_mps)``: peak-friction estimates [-], their confidences in
        [0, 1] and the along-track body speed [m/s], after the update (the
        previous values when the input was rejected).
        """
        return self._core.update_scalars(  # type: ignore[no-any-return]
            dt_s, tau_l_nm, tau_r_nm, omega_l_radps, omega_r_radps, x_m, y_m, yaw_rad,
            yaw_rate_radps, fix_fresh)

    def _fill(self, c: _core.TractionEstimate) -> TractionEstimate:
        e = self._estimate
        e.mu_hat[:] = c.mu_hat
        e.confidence[:] = c.confidence
        e.mu_obs[:] = c.mu_obs
        e.slip[:] = c.slip
        e.sliding[:] = c.sliding
        e.force_n[:] = c.force_n
        e.body_speed_mps = c.body_speed_mps
        e.body_accel_mps2 = c.body_accel_mps2
        e.rejected = c.rejected
        return e
