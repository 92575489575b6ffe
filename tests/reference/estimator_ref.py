"""The Python reference of the daemon's state estimator (pose, body velocity,
wheel slip): the readable form of the equations that ``slipd.estimation``
describes and ``slipd.estimation.CoreEstimator`` (csrc/src/core/estimator.cpp)
computes for the daemon. The differential tests hold the core to it
(tests/supervisor/test_estimator_core.py, to 1e-12), and bench/core.py uses it
as the baseline. Not part of the runtime package: change both together.

The per-cycle update is plain float arithmetic on attributes: no arrays, no
allocation beyond Python floats, no locks (fixes come in through a deque,
whose append/popleft are atomic).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

from slipd.config import EstimationConfig

TWO_PI = 2.0 * math.pi
SLIP_SPEED_FLOOR_MPS = 0.05
_HISTORY = 4096  # ring-buffer slots for lag compensation (4 s at 1 kHz)
# Physical bounds of a fix (the core's Estimator::kFixSigma*/kFixCoordinateMaxM).
FIX_SIGMA_MIN_M = 1e-3
FIX_SIGMA_MAX_M = 100.0
FIX_COORDINATE_MAX_M = 1e7
WHEEL_SPEED_MAX_MPS = 100.0
IMU_RATE_MAX_RADPS = 100.0
IMU_YAW_MAX_RAD = 1e6
DT_MAX_S = 1.0
_P_SLIP_MAX = 1.0
# Two gated fixes agree when their innovations differ by at most AGREE_SIGMAS
# times their combined sigma plus AGREE_MARGIN_M (the core's kAgree*).
AGREE_SIGMAS = 4.0
AGREE_MARGIN_M = 0.05
_OUTCOMES = 64


def wrap_pi(a: float) -> float:
    """Wrap to (-pi, pi]."""
    r = math.remainder(a, TWO_PI)
    return math.pi if r == -math.pi else r


@dataclass(frozen=True)
class PositionFix:
    x_m: float
    y_m: float
    t_s: float          # monotonic time the position was true
    sigma_m: float      # 1-sigma noise
    id: int = 0         # add_fix's number for it


class Estimator:
    """Pose / velocity / slip estimator. See the module docstring.

    Call :meth:`update` once per control cycle from the loop thread;
    :meth:`add_fix` from any thread.
    """

    def __init__(self, cfg: EstimationConfig, wheel_radius_m: float, track_m: float) -> None:
        self.cfg = cfg
        self.wheel_radius_m = float(wheel_radius_m)
        self.track_m = float(track_m)
        self._fixes: collections.deque[PositionFix] = collections.deque(maxlen=64)
        self._hist_t = [0.0] * _HISTORY
        self._hist_x = [0.0] * _HISTORY
        self._hist_y = [0.0] * _HISTORY
        self._hist_sx = [0.0] * _HISTORY  # the steady channel's
        self._hist_sy = [0.0] * _HISTORY
        self.fixes_used = 0
        self.fixes_dropped = 0
        self.fixes_gated = 0
        self.fix_now_x_m = 0.0
        self.fix_now_y_m = 0.0
        self.last_fix_id = 0
        self._outcomes: list[tuple[int, str, float]] = [(0, "unknown", 0.0)] * _OUTCOMES
        self.relocalisations = 0
        self.last_relocalise_kind = ""
        self.last_relocalise_jump_m = 0.0
        self.last_distance_sigma = 0.0
        self.reset()
        # nobody said where the robot is: the first fix does
        self.relocalise_pending = True

    def reset(self, x_m: float = 0.0, y_m: float = 0.0, theta_rad: float | None = None) -> None:
        """Restart at a pose; ``theta_rad=None`` takes the next IMU yaw."""
        self.x_m = float(x_m)
        self.y_m = float(y_m)
        self.theta_rad = 0.0 if theta_rad is None else float(theta_rad)
        self.heading_initialised = theta_rad is not None
        self.slip_mean = 0.0
        s = self.cfg.position_fix_noise_m
        # Without any fix the start pose is as good as the caller's word:
        # start with the variance of one fix.
        self._p = [s * s, 0.0, 0.0, s * s, 0.0, 0.01]  # p00 p01 p02 p11 p12 p22
        # The steady-slip channel: the same EKF with a slow random walk of
        # its slip (x, y, s_bar, P, corrections cx, cy).
        self._steady = _SlipEkf(self.x_m, self.y_m, 0.0, list(self._p))
        self.steady_slip_l = 0.0
        self.steady_slip_r = 0.0
        self.v_mps = 0.0
        self.w_radps = 0.0
        self.v_odo_mps = 0.0
        self.nu_l_mps = 0.0
        self.nu_r_mps = 0.0
        self.slip_l = 0.0
        self.slip_r = 0.0
        self.heading_source = "imu"
        self._cx = 0.0  # corrections applied so far (history coordinates)
        self._cy = 0.0
        self._hi = 0
        self._hn = 0
        self._t_s = -math.inf
        # The pose is the caller's word: the next fix goes through the gate.
        self.relocalise_pending = False
        self.gated_in_row = 0      # gated fixes since the last one used
        self._agree_run = 0        # of those, how many in a row agree
        self._agree_spread_m = 0.0
        self._agree = (0.0, 0.0, 0.0)  # the last gated fix's innovation and sigma

    def relocalise(self) -> None:
        """The next fix sets the pose whatever the gate says: fused if it
        agrees with the estimate, jumped to if the gate refuses it."""
        self.relocalise_pending = True

    def widen_for_slide(self, body_speed_mps: float, sliding: bool, threshold_mps: float,
                        dt_s: float) -> None:
        """What a slide can have moved the robot: while ``sliding`` or the
        body speed and the odometry speed differ by more than
        ``threshold_mps``, the position's 1-sigma (each axis, both channels)
        grows by that difference times ``dt_s``."""
        if not (math.isfinite(body_speed_mps) and abs(body_speed_mps) <= WHEEL_SPEED_MAX_MPS
                and threshold_mps >= 0.0 and 0.0 < dt_s <= DT_MAX_S):
            return
        dv = abs(self.v_odo_mps - body_speed_mps)
        if not (sliding or dv > threshold_mps):
            return
        d = dv * dt_s
        for p in (self._p, self._steady.p):
            a = math.sqrt(max(0.0, p[0])) + d
            b = math.sqrt(max(0.0, p[3])) + d
            p[0] = a * a
            p[3] = b * b

    def fix_outcome(self, fix_id: int) -> tuple[str, float]:
        """(outcome, distance_sigma) of fix ``fix_id`` (as the core's)."""
        if fix_id <= 0 or fix_id > self.last_fix_id:
            return "unknown", math.nan
        i, code, d = self._outcomes[fix_id % _OUTCOMES]
        if i == fix_id:
            return code, d
        if any(f.id == fix_id for f in self._fixes):
            return "pending", math.nan
        return "unknown", math.nan

    def _record(self, fix: PositionFix, code: str, d_sigma: float) -> None:
        self._outcomes[fix.id % _OUTCOMES] = (fix.id, code, d_sigma)

    def _jump_to(self, fix: PositionFix, j: int, ix: float, iy: float, spread_m: float,
                 kind: str) -> None:
        """Both channels moved by their innovations to the fix, the position
        variance r + spread^2, uncorrelated with the slip."""
        v = fix.sigma_m * fix.sigma_m + spread_m * spread_m
        self.x_m += ix
        self.y_m += iy
        self._cx += ix
        self._cy += iy
        self._p = [v, 0.0, 0.0, v, 0.0, self._p[5]]
        st = self._steady
        sx = fix.x_m - (self._hist_sx[j] + st.cx)
        sy = fix.y_m - (self._hist_sy[j] + st.cy)
        st.x += sx
        st.y += sy
        st.cx += sx
        st.cy += sy
        st.p = [v, 0.0, 0.0, v, 0.0, st.p[5]]
        self.fix_now_x_m = self.x_m
        self.fix_now_y_m = self.y_m
        self.relocalisations += 1
        self.last_relocalise_kind = kind
        self.last_relocalise_jump_m = math.sqrt(ix * ix + iy * iy)
        self.relocalise_pending = False
        self.gated_in_row = self._agree_run = 0
        self._agree_spread_m = 0.0

    # -- position fixes ------------------------------------------------------
    def add_fix(self, x_m: float, y_m: float, t_s: float, sigma_m: float | None = None) -> int:
        """Queue an absolute position fix; returns its id (:meth:`fix_outcome`).
        Raises ValueError on non-finite values so that a bad fix never
        reaches the filter."""
        sigma = self.cfg.position_fix_noise_m if sigma_m is None else float(sigma_m)
        for name, v in (("x_m", x_m), ("y_m", y_m), ("t_s", t_s), ("sigma_m", sigma)):
            if not math.isfinite(v):
                raise ValueError(f"position fix {name}={v!r} must be finite")
        for name, v in (("x_m", x_m), ("y_m", y_m)):
            if abs(v) > FIX_COORDINATE_MAX_M:
                raise ValueError(f"position fix {name}={v!r} is beyond 1e7 m")
        if not FIX_SIGMA_MIN_M <= sigma <= FIX_SIGMA_MAX_M:
            raise ValueError(f"position fix sigma_m={sigma!r} must be in [0.001, 100] m")
        self.last_fix_id += 1
        self._fixes.append(PositionFix(float(x_m), float(y_m), float(t_s), sigma,
                                       self.last_fix_id))
        return self.last_fix_id

    def _history_index(self, t_s: float) -> int | None:
        """The newest history slot at or before t_s, or None if older than
        the buffer or in the future."""
        n = self._hn
        if n == 0:
            return None
        i = (self._hi - 1) % _HISTORY
        if t_s >= self._hist_t[i]:
            return i
        # walk back: fixes are a few tens of ms old, so this is a short walk
        for _ in range(n - 1):
            j = (i - 1) % _HISTORY
            if self._hist_t[j] <= t_s:
                return j
            i = j
        return None

    def _apply_fix(self, fix: PositionFix) -> None:
        j = self._history_index(fix.t_s)
        if j is None or self._t_s - fix.t_s > self.cfg.fix_max_age_s:
            self.fixes_dropped += 1
            self._record(fix, "dropped", 0.0)
            return
        ix = fix.x_m - (self._hist_x[j] + self._cx)
        iy = fix.y_m - (self._hist_y[j] + self._cy)
        p00, p01, _, p11, _, _ = self._p
        r = fix.sigma_m * fix.sigma_m
        s00, s01, s11 = p00 + r, p01, p11 + r
        det = s00 * s11 - s01 * s01
        i00, i01, i11 = s11 / det, -s01 / det, s00 / det
        # Mahalanobis distance^2 of the innovation; an outlier changes nothing
        # (in either channel).
        d2 = ix * (i00 * ix + i01 * iy) + iy * (i01 * ix + i11 * iy)
        d_sigma = math.sqrt(max(0.0, d2))
        self.last_distance_sigma = d_sigma
        gate = self.cfg.fix_gate_sigma
        passes = not gate > 0.0 or d2 <= gate * gate
        if self.relocalise_pending and not passes:  # the first fix, or one asked for
            kind = ("first fix" if self.relocalisations == 0 and self.fixes_used == 0
                    else "requested")
            self._jump_to(fix, j, ix, iy, 0.0, kind)
            self.fixes_used += 1
            self._record(fix, "relocalised", d_sigma)
            return
        if not passes:
            self.fixes_gated += 1
            self.gated_in_row += 1
            # Does it agree with the gated fix before it? A run of
            # relocalise_fixes such fixes says the robot is there.
            aix, aiy, asig = self._agree
            dx, dy = ix - aix, iy - aiy
            dist = math.sqrt(dx * dx + dy * dy)
            tol = AGREE_SIGMAS * math.sqrt(r + asig * asig) + AGREE_MARGIN_M
            if self._agree_run > 0 and dist <= tol:
                self._agree_run += 1
                self._agree_spread_m = max(self._agree_spread_m, dist)
            else:
                self._agree_run = 1
                self._agree_spread_m = 0.0
            self._agree = (ix, iy, fix.sigma_m)
            n = self.cfg.relocalise_fixes
            if n > 0 and self._agree_run >= n:
                self._jump_to(fix, j, ix, iy, self._agree_spread_m, "consistent fixes")
                self.fixes_used += 1
                self._record(fix, "relocalised", d_sigma)
                return
            self._record(fix, "gated", d_sigma)
            return
        # A fix that agrees with the estimate is fused, the first one too.
        self.relocalise_pending = False
        self.gated_in_row = self._agree_run = 0
        self._agree_spread_m = 0.0
        # The fix carried to now by the dead reckoning since its time stamp
        # (for consumers that want the measured position without the filter).
        self.fix_now_x_m = self.x_m + ix
        self.fix_now_y_m = self.y_m + iy
        (self.x_m, self.y_m, self.slip_mean, self._cx, self._cy, self._p) = _ekf_correct(
            self.x_m, self.y_m, self.slip_mean, self._cx, self._cy, self._p, ix, iy, r)
        st = self._steady
        (st.x, st.y, st.slip, st.cx, st.cy, st.p) = _ekf_correct(
            st.x, st.y, st.slip, st.cx, st.cy, st.p, fix.x_m - (self._hist_sx[j] + st.cx),
            fix.y_m - (self._hist_sy[j] + st.cy), r)
        self.fixes_used += 1
        self._record(fix, "used", d_sigma)

    # -- the cycle -----------------------------------------------------------
    def update(
        self,
        t_s: float,
        dt_s: float,
        nu_l_mps: float,
        nu_r_mps: float,
        imu_yaw_rad: float,
        imu_rate_radps: float,
    ) -> None:
        """One cycle. ``imu_*`` are NaN when the IMU is stale or absent (the
        heading then follows odometry). Inputs must be finite otherwise; the
        loop checks before calling. Past the physical bounds (the core's
        Estimator::kWheelSpeedMaxMps ...) a wheel speed counts as 0, an IMU
        value as missing, and dt is clamped to [0, DT_MAX_S]."""
        if not abs(nu_l_mps) <= WHEEL_SPEED_MAX_MPS:
            nu_l_mps = 0.0
        if not abs(nu_r_mps) <= WHEEL_SPEED_MAX_MPS:
            nu_r_mps = 0.0
        if abs(imu_rate_radps) > IMU_RATE_MAX_RADPS:
            imu_rate_radps = imu_yaw_rad = math.nan
        if abs(imu_yaw_rad) > IMU_YAW_MAX_RAD:
            imu_yaw_rad = math.nan
        if not dt_s >= 0.0:
            dt_s = 0.0
        if dt_s > DT_MAX_S:
            dt_s = DT_MAX_S
        d = self.track_m
        self.nu_l_mps, self.nu_r_mps = nu_l_mps, nu_r_mps
        v_odo = 0.5 * (nu_l_mps + nu_r_mps)
        self.v_odo_mps = v_odo
        imu_ok = imu_rate_radps == imu_rate_radps  # not NaN
        w = imu_rate_radps if imu_ok else (nu_r_mps - nu_l_mps) / d
        self.w_radps = w
        # heading: integrate the rate, pull towards the IMU's absolute yaw
        th0 = self.theta_rad
        if imu_ok and imu_yaw_rad == imu_yaw_rad:
            yaw = imu_yaw_rad + self.cfg.imu_yaw_offset_rad
            if not self.heading_initialised:
                th0 = yaw
                self.heading_initialised = True
            err = math.remainder(yaw - (th0 + w * dt_s), TWO_PI)
            th1 = th0 + w * dt_s + min(1.0, self.cfg.heading_gain_per_s * dt_s) * err
            self.heading_source = "imu"
        else:
            th1 = th0 + w * dt_s
            self.heading_source = "odometry"
        self.theta_rad = th1
        # position: dead reckoning with the slip-corrected ground speed
        thm = 0.5 * (th0 + th1)
        c, sn = math.cos(thm), math.sin(thm)
        v_g = (1.0 - self.slip_mean) * v_odo
        self.v_mps = v_g
        q_xy = self.cfg.odometry_noise_m_per_sqrt_m ** 2 * abs(v_odo) * dt_s + 1e-12
        q_s = self.cfg.slip_process_noise_per_sqrt_s ** 2 * dt_s
        self.x_m, self.y_m, self._p = _ekf_predict(self.x_m, self.y_m, self._p, v_g, v_odo,
                                                   c, sn, dt_s, q_xy, q_s)
        st = self._steady
        q_ss = self.cfg.steady_slip_process_noise_per_sqrt_s ** 2 * dt_s
        st.x, st.y, st.p = _ekf_predict(st.x, st.y, st.p, (1.0 - st.slip) * v_odo, v_odo,
                                        c, sn, dt_s, q_xy, q_ss)
        # lag-compensation history, in uncorrected coordinates
        i = self._hi
        self._hist_t[i] = t_s
        self._hist_x[i] = self.x_m - self._cx
        self._hist_y[i] = self.y_m - self._cy
        self._hist_sx[i] = st.x - st.cx
        self._hist_sy[i] = st.y - st.cy
        self._hi = (i + 1) % _HISTORY
        if self._hn < _HISTORY:
            self._hn += 1
        self._t_s = t_s
        fixes = self._fixes
        while fixes:
            self._apply_fix(fixes.popleft())
        # per-wheel slip ratio from contact speeds
        half = 0.5 * w * d
        v_g = (1.0 - self.slip_mean) * v_odo
        alpha = min(1.0, dt_s / self.cfg.slip_filter_tau_s)
        self.slip_l += alpha * (_slip(nu_l_mps, v_g - half) - self.slip_l)
        self.slip_r += alpha * (_slip(nu_r_mps, v_g + half) - self.slip_r)
        v_gs = (1.0 - st.slip) * v_odo
        self.steady_slip_l += alpha * (_slip(nu_l_mps, v_gs - half) - self.steady_slip_l)
        self.steady_slip_r += alpha * (_slip(nu_r_mps, v_gs + half) - self.steady_slip_r)

    def update_scalars(self, t_s: float, dt_s: float, nu_l_mps: float, nu_r_mps: float,
                       imu_yaw_rad: float, imu_rate_radps: float
                       ) -> tuple[float, float, float, float, float, float, float, float]:
        """:meth:`update`, then ``(x_m, y_m, theta_rad, v_mps, w_radps, slip_l,
        slip_r, slip_mean)``: the call the control loop makes (as on
        ``slipd.estimation.CoreEstimator``)."""
        self.update(t_s, dt_s, nu_l_mps, nu_r_mps, imu_yaw_rad, imu_rate_radps)
        return (self.x_m, self.y_m, self.theta_rad, self.v_mps, self.w_radps, self.slip_l,
                self.slip_r, self.slip_mean)

    @property
    def position_sigma_m(self) -> float:
        return math.sqrt(max(0.0, 0.5 * (self._p[0] + self._p[3])))

    @property
    def slip_sigma(self) -> float:
        return math.sqrt(max(0.0, self._p[5]))

    @property
    def steady_slip_mean(self) -> float:
        return self._steady.slip

    @property
    def steady_slip_sigma(self) -> float:
        return math.sqrt(max(0.0, self._steady.p[5]))

    def restore_steady_slip(self, mean: float, sigma: float) -> bool:
        """Start the steady channel from a learnt slip (as the core's)."""
        if not (math.isfinite(mean) and math.isfinite(sigma) and abs(mean) <= 0.5
                and 0.0 < sigma <= 1.0):
            return False
        self._steady.slip = mean
        p = self._steady.p
        p[2] = p[4] = 0.0
        p[5] = sigma * sigma
        return True


@dataclass
class _SlipEkf:
    """The steady channel's EKF on (x, y, s_bar): position, covariance
    (p00 p01 p02 p11 p12 p22) and the corrections applied so far."""

    x: float
    y: float
    slip: float
    p: list[float]
    cx: float = 0.0
    cy: float = 0.0


def _ekf_predict(x: float, y: float, p: list[float], v_g: float, v_odo: float, c: float,
                 sn: float, dt_s: float, q_xy: float, q_s: float
                 ) -> tuple[float, float, list[float]]:
    """Dead reckoning of (x, y) at ground speed v_g along (c, sn), and the
    covariance prediction with F = [[1,0,a],[0,1,b],[0,0,1]]."""
    x += v_g * c * dt_s
    y += v_g * sn * dt_s
    a = -v_odo * c * dt_s
    b = -v_odo * sn * dt_s
    p00, p01, p02, p11, p12, p22 = p
    n02 = p02 + a * p22
    n12 = p12 + b * p22
    return x, y, [
        p00 + 2.0 * a * p02 + a * a * p22 + q_xy,
        p01 + a * p12 + b * n02,
        n02,
        p11 + 2.0 * b * p12 + b * b * p22 + q_xy,
        n12,
        min(p22 + q_s, _P_SLIP_MAX),
    ]


def _ekf_correct(x: float, y: float, slip: float, cx: float, cy: float, p: list[float],
                 ix: float, iy: float, r: float
                 ) -> tuple[float, float, float, float, float, list[float]]:
    """The Kalman update of (x, y, s_bar) by a position innovation (ix, iy)
    of variance r per axis; (cx, cy) accumulate the position corrections."""
    p00, p01, p02, p11, p12, p22 = p
    s00, s01, s11 = p00 + r, p01, p11 + r
    det = s00 * s11 - s01 * s01
    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    # K = P[:, :2] S^-1 (3 x 2)
    k00 = p00 * i00 + p01 * i01
    k01 = p00 * i01 + p01 * i11
    k10 = p01 * i00 + p11 * i01
    k11 = p01 * i01 + p11 * i11
    k20 = p02 * i00 + p12 * i01
    k21 = p02 * i01 + p12 * i11
    dx = k00 * ix + k01 * iy
    dy = k10 * ix + k11 * iy
    s = slip + k20 * ix + k21 * iy
    # P -= K P[:2, :]
    return x + dx, y + dy, min(max(s, -1.0), 1.0), cx + dx, cy + dy, [
        p00 - (k00 * p00 + k01 * p01),
        p01 - (k00 * p01 + k01 * p11),
        p02 - (k00 * p02 + k01 * p12),
        p11 - (k10 * p01 + k11 * p11),
        p12 - (k10 * p02 + k11 * p12),
        p22 - (k20 * p02 + k21 * p12),
    ]


def _slip(nu: float, u: float) -> float:
    m = max(abs(nu), abs(u))
    if m < SLIP_SPEED_FLOOR_MPS:
        return 0.0
    return (nu - u) / m


__all__ = ["SLIP_SPEED_FLOOR_MPS", "Estimator", "PositionFix", "wrap_pi"]
