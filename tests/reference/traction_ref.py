"""The Python reference of the per-wheel peak-friction estimator: the readable
form of the law that ``slipd.traction`` describes and
``slipd.traction.CoreTractionEstimator`` (csrc/src/traction.cpp, the same
arithmetic in the same order) computes for the daemon. The differential tests
hold the core to it (tests/governor/test_traction_core.py), and bench/core.py
uses it as the baseline. Not part of the runtime package: change both
together.

:meth:`TractionEstimator.update` is scalar float arithmetic (no NumPy, no I/O,
no allocation beyond Python floats).
"""

from __future__ import annotations

import math

from slipd.traction import TractionEstimate, TractionEstimatorParams

__all__ = ["TractionEstimator"]


# Largest bandwidth * fix interval of the along-track correction (its gains
# are 3 w h, 3 w^2 h, w^3 h: at w h = 0.25 the first is 0.75, still < 1).
_FIX_GAP_BANDWIDTH = 0.25
# Along-track speed noise per (RMS innovation x w sqrt(w h)) of that observer
# with white fix noise (csrc/src/traction.cpp kSpeedNoisePerInnovation).
_SPEED_NOISE_PER_INNOVATION = 1.36
# An innovation counts at most this much into the noise estimate [m].
_INNOVATION_CLIP_M = 0.05
# The gain is learnt only this long after either wheel last met the slide
# condition [s]: the observer's catching up after a slide is not model error.
_GAIN_QUIET_S = 0.5


class TractionEstimator:
    """Per-wheel peak-friction estimator; see the docstring of slipd.traction.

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
        # The along-track observer's error per unit of model error (wheel
        # inertia, mass): distance, speed and force bias of each sensitivity.
        self._sens_s = [0.0, 0.0]
        self._sens_v = [0.0, 0.0]
        self._sens_b = [0.0, 0.0]
        self._model_err = 0.0  # body speed error the model's uncertainty allows [m/s]
        # The force balance's gain error learnt from the fixes while grip holds
        # (least squares of the innovations on the mass sensitivity's distance,
        # exponentially forgotten): its sums and the clipped estimate.
        self._gain_p = self._gain_q = self._gain = 0.0
        # ... whose regressor is the observer's error per unit gain error of
        # the torque balance's force (distance, speed, force bias).
        self._gsens_s = self._gsens_v = self._gsens_b = 0.0
        # Time since either wheel last met the slide condition [s] (none yet:
        # learning may start with the first motion).
        self._quiet_s = _GAIN_QUIET_S
        self._innov_var = 0.0    # mean square fix innovation [m^2]
        self._speed_noise = 0.0  # 1-sigma of the speed estimate from fix noise [m/s]
        self._slide_t = [0.0, 0.0]  # time each wheel's slide condition has held [s]
        self._meas_prev = [0.0, 0.0]  # last wheel speeds [rad/s]
        self._alpha = [0.0, 0.0]      # filtered wheel accelerations [rad/s^2]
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
        e.mu_shown[:] = [0.0, 0.0]
        e.slip[:] = [0.0, 0.0]
        e.sliding[:] = [False, False]
        e.force_n[:] = [0.0, 0.0]
        e.body_speed_mps = 0.0
        e.body_accel_mps2 = 0.0
        e.speed_noise_mps = 0.0
        e.model_speed_error_mps = 0.0
        e.grip_gain = 0.0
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
        """Advance one control period; arguments and result as
        ``slipd.traction.CoreTractionEstimator.update`` (period [s], torques
        applied over it [N m], wheel speeds [rad/s], position fix [m], IMU yaw
        [rad] and yaw rate [rad/s], whether the fix is new)."""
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
            self._meas_prev[0], self._meas_prev[1] = omega_l_radps, omega_r_radps
            self._wheel_init = True

        # --- wheel load observers: I_w dOmega = tau - losses - d, d = r F + unmodelled
        r = p.wheel_radius_m
        ww = p.wheel_bandwidth_radps
        k1w, k2w = 2.0 * ww * dt, ww * ww * dt * p.wheel_inertia_kg_m2
        inertia = p.wheel_inertia_kg_m2
        taus = (tau_l_nm, tau_r_nm)
        meas = (omega_l_radps, omega_r_radps)
        f_wheel = [0.0, 0.0]
        f_body = [0.0, 0.0]
        k_a = dt / (p.wheel_accel_filter_tau_s + dt)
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
            # Torque balance with the measured acceleration: no observer lag.
            acc_raw = (meas[i] - self._meas_prev[i]) / dt
            self._meas_prev[i] = meas[i]
            self._alpha[i] += k_a * (acc_raw - self._alpha[i])
            f_body[i] = ((taus[i] - loss - inertia * self._alpha[i]) / r if inertia > 0.0
                         else f_wheel[i])

        # --- along-track observer from the position fixes, driven by the wheel
        # forces; its bias state absorbs what the wheel side gets wrong.
        wb = p.body_force_weight
        m = p.mass_kg
        a_in = (f_body[0] + f_body[1] + self._bias_sum
                - p.body_drag_ns_per_m * self._v) / m
        sig = self._sig + self._v * dt + 0.5 * a_in * dt * dt
        v = self._v + a_in * dt
        gap = self._fix_gap + dt
        # The same observer's error when the model is off, per unit of
        # relative error: a wheel inertia short of the configured one by a
        # share e puts e I_w (dOmega_l + dOmega_r)/dt / r of force into the
        # body side that is not there, a mass short by e reads e m a_in of
        # it. Both are linear in e, so the observer's response to them is the
        # speed error any e within the tolerance can make (times e).
        sens_in = (inertia * (self._alpha[0] + self._alpha[1]) / r, m * a_in)
        sens_s, sens_v, sens_b = self._sens_s, self._sens_v, self._sens_b
        for j in (0, 1):
            a_j = (sens_in[j] + sens_b[j] - p.body_drag_ns_per_m * sens_v[j]) / m
            sens_s[j] = sens_s[j] + sens_v[j] * dt + 0.5 * a_j * dt * dt
            sens_v[j] = sens_v[j] + a_j * dt
        # ... and per unit gain error of the torque balance's force (1 + k
        # times f_body is the floor's force, relative to the configured mass):
        # the learnt gain's regressor.
        g_in = f_body[0] + f_body[1]
        a_g = (g_in + self._gsens_b - p.body_drag_ns_per_m * self._gsens_v) / m
        self._gsens_s = self._gsens_s + self._gsens_v * dt + 0.5 * a_g * dt * dt
        self._gsens_v = self._gsens_v + a_g * dt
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
            r_c = (_INNOVATION_CLIP_M if r_s > _INNOVATION_CLIP_M
                   else (-_INNOVATION_CLIP_M if r_s < -_INNOVATION_CLIP_M else r_s))
            self._innov_var += gap / (p.fix_noise_tau_s + gap) * (r_c * r_c - self._innov_var)
            self._speed_noise = (_SPEED_NOISE_PER_INNOVATION * math.sqrt(self._innov_var) * wp
                                 * math.sqrt(wp * gap))
            if self._quiet_s >= _GAIN_QUIET_S:
                # The innovation is what the model missed: r_s = k gsens_s +
                # noise for a force balance off by a gain (1 + k), whatever mix
                # of wheel inertia, mass or radius error makes it (on a line
                # all of them scale with the acceleration).
                s_m = self._gsens_s
                k_gain = gap / (p.grip_gain_tau_s + gap)
                self._gain_p += s_m * s_m - k_gain * self._gain_p
                self._gain_q += s_m * r_s - k_gain * self._gain_q
                noise = p.grip_gain_noise_m
                g = self._gain_q / (self._gain_p + noise * noise)
                lim = p.grip_gain_max
                self._gain = lim if g > lim else (-lim if g < -lim else g)
            sig += 3.0 * wp * gap * r_s
            v += 3.0 * wp * wp * gap * r_s
            self._bias_sum += wb * m * wp * wp * wp * gap * r_s
            for j in (0, 1):  # a fix sees the sensitivity's distance as error
                r_j = -sens_s[j]
                sens_s[j] += 3.0 * wp * gap * r_j
                sens_v[j] += 3.0 * wp * wp * gap * r_j
                sens_b[j] += wb * m * wp * wp * wp * gap * r_j
            r_g = -self._gsens_s
            self._gsens_s += 3.0 * wp * gap * r_g
            self._gsens_v += 3.0 * wp * wp * gap * r_g
            self._gsens_b += wb * m * wp * wp * wp * gap * r_g
            gap = 0.0
        self._fix_gap = gap
        self._sig = sig
        self._v = v

        # --- yaw-rate observer, driven by the wheel force difference ----------
        half = 0.5 * p.track_m
        wy = p.yaw_rate_bandwidth_radps
        ic = p.yaw_inertia_kg_m2
        dw_in = (half * (f_body[1] - f_body[0] + self._bias_diff)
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
        k_g = dt / (p.grip_filter_tau_s + dt)
        slip_th = p.slip_threshold
        # A slide's slip speed must clear the fixes' speed noise too.
        speed_th = p.slide_noise_sigmas * self._speed_noise
        if p.slip_speed_threshold_mps > speed_th:
            speed_th = p.slip_speed_threshold_mps
        # ... and what the model's error can make of the body speed: a wheel
        # or a robot lighter than configured leaves u behind the ground while
        # the robot accelerates (ahead while it brakes), which reads as a
        # pushing slip. The two errors, and this bound with the thresholds
        # above, combine as independent errors (root sum of squares): each
        # alone is covered, both at their extremes at once are not.
        err_i = p.slide_inertia_error * sens_v[0]
        err_m = p.slide_mass_error / (1.0 - p.slide_mass_error) * sens_v[1]
        self._model_err = math.sqrt(err_i * err_i + err_m * err_m)
        speed_th = math.sqrt(speed_th * speed_th + self._model_err * self._model_err)
        raise_ratio, recover_ratio = p.raise_ratio, p.recover_ratio
        mu_floor, mu_prior = p.mu_floor, p.mu_prior
        mu_obs_s, peak_s, mu_s, conf_s = self._mu_obs, self._peak, self._mu, self._conf
        # The grip shown: the learnt gain on the part of the model's force the
        # bias has not absorbed yet (sens_b is minus the absorbed share), read
        # from the body's acceleration (a locked wheel on ice decelerates its
        # rim, not the body, so ice stays ice).
        shown_corr = 0.5 * self._gain * (g_in + self._gsens_b)
        quiet = True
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
            # A slide pushes (force and slip speed of one sign), transmits
            # at least slide_min_mu and lasts slide_confirm_s: fix noise and a
            # torque step's spin-up transient do not do all three.
            slide_now = (abs(slip) > slip_th and abs(slip_speed) > speed_th
                         and slip_speed * f > 0.0 and mu_obs >= p.slide_min_mu)
            held = self._slide_t[i] + dt if slide_now else 0.0
            self._slide_t[i] = held
            # A wheel whose slip the model does not explain shows its force
            # as it reads it.
            f_shown = f if slide_now else f_body[i] + bias[i] + shown_corr
            e.mu_shown[i] += k_g * (abs(f_shown) / n_force - e.mu_shown[i])
            if slide_now:
                quiet = False
            sliding = slide_now and held >= p.slide_confirm_s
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
        self._quiet_s = self._quiet_s + dt if quiet else 0.0
        e.grip_gain = self._gain
        e.body_accel_mps2 = a_in
        e.body_speed_mps = v
        e.speed_noise_mps = self._speed_noise
        e.model_speed_error_mps = self._model_err
        return e


def _smooth_sign(x: float) -> float:
    return x / math.sqrt(1.0 + x * x)
