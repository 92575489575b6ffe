"""The Python reference of the traction-aware reference governor: the readable
form of the law that ``slipd.governor`` describes and
``slipd.governor.CoreGovernor`` (csrc/src/core/governor.cpp: the same tables,
branches and operation order) runs for the daemon. The differential tests
hold the core to it (tests/governor/test_governor_core.py), and bench/core.py
uses it as the baseline. Not part of the runtime package: change both
together.

A plain per-step object: scalar float arithmetic on tables built at
construction (``slipd.governor._governor_tables``, the ones the core copies),
no I/O.
"""

from __future__ import annotations

import math

from slipd.governor import GovernorOutput, GovernorParams, MuPrior, _governor_tables
from slipd.trajectory import Trajectory

__all__ = ["ReferenceGovernor"]


class ReferenceGovernor:
    """Time-scales ``trajectory`` online from feedback; see the docstring of
    slipd.governor.

    ``dt_s`` is the control period the tables are built on (with ``lambda = 1``
    the virtual time stays on this grid and the reference is exact).
    """

    def __init__(self, trajectory: Trajectory, dt_s: float,
                 params: GovernorParams | None = None, mu_prior: MuPrior | None = None) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"ReferenceGovernor.dt_s must be finite and > 0, got {dt_s!r}")
        self.params = params if params is not None else GovernorParams()
        self.trajectory = trajectory
        self.dt_s = float(dt_s)
        tb = _governor_tables(trajectory, dt_s, mu_prior)
        self.length_m = tb.length_m
        self.duration_s = tb.duration_s
        # Per-tau tables as Python lists (fast scalar indexing).
        self._s, self._v, self._a = tb.s_m.tolist(), tb.v_mps.tolist(), tb.a_mps2.tolist()
        self._x, self._y, self._th = tb.x_m.tolist(), tb.y_m.tolist(), tb.theta_rad.tolist()
        self._k, self._dk = tb.kappa_1pm.tolist(), tb.dkappa_1pm2.tolist()
        self._n = tb.n
        # Braking the path ahead needs: the largest planned deceleration from
        # row k to the end (a suffix maximum, >= 0) [m/s^2].
        ahead = [0.0] * (self._n + 1)
        m = 0.0
        for k in range(self._n, -1, -1):
            d = -self._a[k]
            if d > m:
                m = d
            ahead[k] = m
        self._brake_ahead = ahead
        # Uniform arc-length table for projecting the robot on the path.
        self._gs = tb.grid_spacing_m
        self._gx, self._gy = tb.grid_x_m.tolist(), tb.grid_y_m.tolist()
        self._gc, self._gsn = tb.grid_cos.tolist(), tb.grid_sin.tolist()
        # The traction map's least grip from grid point j to the goal (suffix
        # minimum; inf where nothing is remembered): braking is planned on it.
        mins = tb.grid_mu_prior.tolist()
        m = math.inf
        for j in range(len(mins) - 1, -1, -1):
            if mins[j] < m:
                m = mins[j]
            mins[j] = m
        self._mu_map = mins
        self.output = GovernorOutput()
        # The point estimate's braking limit of the last update: stop() brakes
        # on it (a stop is a reaction, not a plan; see update). Like the
        # output's limits it survives reset().
        self._a_dec_pt = math.inf
        self.reset()

    def reset(self) -> None:
        """Back to the start of the trajectory (at rest, lambda = 1)."""
        self._tau = 0.0
        self._lam = 1.0
        self._vref = 0.0
        self._s_robot = 0.0
        self._mu = self.params.mu_cap
        self._goal_s = self.length_m    # where the reference comes to rest
        self._stop_decel = math.inf     # stop(): deceleration cap [m/s^2]
        self.stopping = False
        self._stopped = False
        # Grip before slip: grip shown, travel since it was shown, the probe.
        self._shown = 0.0
        self._shown_dist = 0.0
        self._cap = math.inf         # ceiling a slide put on the shown grip
        self._cap_dist = 0.0         # travel since that slide [m]
        self._probe_left = 0.0      # time left in the probe [s] (> 0: probing)
        self._probe_decel = 0.0     # its deceleration [m/s^2]
        self._probe_jerk = 0.0      # its jerk [m/s^3]
        self._probe_acc = 0.0       # the probe's jerk-limited acceleration [m/s^2]
        self._restoring = False     # a probe's speed is being restored (until lambda = 1)
        o = self.output
        o.mu_lcb = self._mu
        o.mu_shown = 0.0
        o.probing = False
        o.probes = 0
        o.mu_map_ahead = self._mu_map[0]
        self._fill(0.0, 0.0, 0.0, exact=True)
        # The first update advances to tau = 0: update k returns the planned
        # sample k, as a precomputed reference would.
        self._tau = -self.dt_s
        o.s_robot_m = 0.0
        o.lead_m = 0.0
        o.time_scale = 1.0
        o.virtual_time_s = 0.0
        o.done = False
        o.rejected = 0

    # ------------------------------------------------------------ tables
    def _row(self, tau: float) -> tuple[int, float]:
        """Table index and fraction for virtual time tau (snapped to the grid)."""
        q = (tau if tau > 0.0 else 0.0) / self.dt_s
        i = int(q)
        f = q - i
        if f > 1.0 - 1e-7:
            i, f = i + 1, 0.0
        elif f < 1e-7:
            f = 0.0
        if i >= self._n:
            return self._n, 0.0
        return i, f

    def _lerp(self, col: list[float], i: int, f: float) -> float:
        return col[i] if f == 0.0 else col[i] + f * (col[i + 1] - col[i])

    def _fill(self, tau: float, v: float, dv: float, exact: bool) -> None:
        i, f = self._row(tau)
        self._fill_at(i, f, v, dv, exact)

    def _fill_at(self, i: int, f: float, v: float, dv: float, exact: bool) -> None:
        o = self.output
        ref = o.ref
        if f == 0.0:  # on the grid (lambda = 1 keeps it there): plain samples
            k = self._k[i]
            if exact:  # lambda = 1 throughout: the planned sample itself
                v, dv = self._v[i], self._a[i]
            ref[0] = self._x[i]
            ref[1] = self._y[i]
            ref[2] = self._th[i]
            dk = self._dk[i]
            o.s_ref_m = self._s[i]
        else:
            lp = self._lerp
            k = lp(self._k, i, f)
            if exact:
                v, dv = lp(self._v, i, f), lp(self._a, i, f)
            ref[0] = lp(self._x, i, f)
            ref[1] = lp(self._y, i, f)
            ref[2] = lp(self._th, i, f)
            dk = lp(self._dk, i, f)
            o.s_ref_m = lp(self._s, i, f)
        ref[3] = v
        ref[4] = k * v
        ref[5] = dv
        ref[6] = dk * v * v + k * dv

    def _project(self, x: float, y: float) -> float:
        """Arc length of the point of the path nearest (x, y), searched locally
        from the last projection (extrapolated past the end)."""
        s = self._s_robot
        gs, last = self._gs, len(self._gx) - 1
        gx, gy, gc, gsn = self._gx, self._gy, self._gc, self._gsn
        for _ in range(3):
            j = int(s / gs)
            j = 0 if j < 0 else (last if j > last else j)
            ds = (x - gx[j]) * gc[j] + (y - gy[j]) * gsn[j]
            s_new = j * gs + ds
            if j == last and ds > 0.0:  # past the goal: keep the extrapolation
                return s_new
            if s_new < 0.0:
                s_new = 0.0
            d = s_new - s
            if -1e-9 < d < 1e-9:
                return s_new
            s = s_new
        return s

    # ------------------------------------------------------------ stop
    def stop(self, decel_mps2: float) -> None:
        """Bring the reference to rest along the path; as
        ``slipd.governor.CoreGovernor.stop`` (``decel_mps2`` [m/s^2])."""
        p = self.params
        d = decel_mps2 if math.isfinite(decel_mps2) and decel_mps2 > 0.0 else p.wait_decel_mps2
        o = self.output
        d_eff = min(d, self._a_dec_pt) if self._a_dec_pt > 0.0 else d
        v = self._vref
        self._stop_decel = d
        self._goal_s = min(self.length_m, o.s_ref_m + v * v / (2.0 * d_eff))
        self.stopping = True

    # ------------------------------------------------------------ step
    def update(self, dt_s: float, x_m: float, y_m: float, robot_speed_mps: float,
               mu_hat: float, confidence: float, mu_used: float = math.nan,
               sliding: bool = False) -> GovernorOutput:
        """Advance one control period; arguments and result as
        ``slipd.governor.CoreGovernor.update`` (dt_s [s], x_m, y_m [m],
        robot_speed_mps [m/s], mu_hat [-], confidence in [0, 1], mu_used [-],
        sliding)."""
        o = self.output
        p = self.params
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            o.rejected += 1
            return o
        dt = dt_s
        if math.isfinite(mu_hat):
            self._mu = p.mu_floor if mu_hat < p.mu_floor else (
                p.mu_cap if mu_hat > p.mu_cap else mu_hat)
        mu = self._mu
        if math.isfinite(confidence):
            conf = 0.0 if confidence < 0.0 else (1.0 if confidence > 1.0 else confidence)
        else:
            conf = 0.0
        if math.isfinite(x_m) and math.isfinite(y_m):
            self._s_robot = self._project(x_m, y_m)
        v_prev = self._vref
        v_rob = robot_speed_mps if math.isfinite(robot_speed_mps) else v_prev
        s_ref = o.s_ref_m
        lead = s_ref - self._s_robot
        o.s_robot_m = self._s_robot
        o.lead_m = lead

        if self._stopped:  # stop() brought the reference to rest: hold it
            o.time_scale = 0.0
            o.done = True
            return o

        if self._tau >= self.duration_s:
            self._tau = self.duration_s
            self._lam = 0.0
            self._vref = 0.0
            self._fill(self._tau, 0.0, 0.0, exact=True)
            o.time_scale = 0.0
            o.virtual_time_s = self._tau
            o.done = True
            return o

        # Friction budgets along the path (friction ellipse with the lateral part).
        row, lerp = self._row, self._lerp
        tab_v = self._v
        i, f = row(self._tau)
        kappa = self._k[i] if f == 0.0 else lerp(self._k, i, f)
        g_share = p.gravity_mps2 * p.driven_load_share
        a_mu = mu * g_share
        a_lat = abs(kappa) * v_prev * v_prev
        x = a_mu * a_mu - a_lat * a_lat
        a_tan = math.sqrt(x) if x > 0.0 else 0.0
        # The traction map (issue 13): braking is planned on the least grip
        # remembered from here to the goal, when it is below mu_hat.
        q = self._s_robot / self._gs
        last = len(self._mu_map) - 1
        jm = last if q >= last else (int(q) if q > 0.0 else 0)
        mu_map = self._mu_map[jm]
        o.mu_map_ahead = mu_map
        mu_b = mu
        a_tan_b = a_tan
        if mu_map < mu:
            mu_b = mu_map
            a_m = mu_map * g_share
            xm = a_m * a_m - a_lat * a_lat
            a_tan_b = math.sqrt(xm) if xm > 0.0 else 0.0
        a_dec = p.brake_margin * a_tan_b
        a_pt = a_dec
        if a_pt > self._stop_decel:
            a_pt = self._stop_decel
        if a_pt < 1e-3:
            a_pt = 1e-3
        self._a_dec_pt = a_pt
        lcb = mu
        mu_need = 0.0
        a_need = 0.0
        slid = sliding
        # A stop (stop()) brakes on the point estimate as it always did: it
        # must happen now, and a slide during it is learned as usual.
        if p.probing and not self.stopping:
            # Grip the floor has shown (issue 13): held for grip_hold_m of
            # travel, then fading; a slide caps it at what the floor gives.
            ds = (v_rob if v_rob > 0.0 else -v_rob) * dt
            shown = self._shown
            # A slide at less force than the grip the floor has just shown
            # (held) is not the floor's peak (the estimator reads one as the
            # force is released): it neither caps the bound nor ends a probe.
            slid = sliding and not (math.isfinite(mu_used) and mu_used < shown)
            if slid:
                # The floor gives what a sliding wheel transmits: for
                # grip_hold_m nothing raises the bound above brake_margin of it
                # (the observed force reads high right after a slide).
                peak = mu_used if math.isfinite(mu_used) else mu_b
                # A slide lowers the ceiling, never raises it while it holds:
                # the force a sliding wheel reads grows as the wheel spins up
                # or down apart from the body (wheel inertia off the model),
                # and the slide's first reading is the floor's.
                cap = p.brake_margin * peak
                if cap < self._cap:
                    self._cap = cap
                self._cap_dist = 0.0
                self._shown_dist = 0.0
            elif math.isfinite(mu_used):
                lat = abs(kappa) * v_rob * v_rob / g_share
                used = math.sqrt(mu_used * mu_used + lat * lat)
                if used >= shown:
                    shown = used
                    self._shown_dist = 0.0
            dist = self._shown_dist + ds
            self._shown_dist = dist
            if dist > p.grip_hold_m:
                shown -= shown * ds / (p.grip_fade_m + ds)
            cap_dist = self._cap_dist + ds
            self._cap_dist = cap_dist
            if cap_dist > p.grip_hold_m:
                self._cap = math.inf
            if shown > self._cap:
                shown = self._cap
            self._shown = shown
            # Lower confidence bound on mu; braking is planned from it.
            lcb = p.mu_assured
            if shown > lcb:
                lcb = shown
            if lcb > mu_b:
                lcb = mu_b
            a_b = lcb * g_share
            xb = a_b * a_b - a_lat * a_lat
            a_lcb = math.sqrt(xb) if xb > 0.0 else 0.0
            if a_lcb < a_dec:
                a_dec = a_lcb
            # The braking the path ahead needs (no more than the point
            # estimate allows), as friction with the lateral part.
            a_need = self._brake_ahead[i]
            if a_need > p.brake_margin * a_tan_b:
                a_need = p.brake_margin * a_tan_b
            mu_need = math.sqrt(a_need * a_need + a_lat * a_lat) / g_share
            if mu_need > mu_b:
                mu_need = mu_b
        o.mu_lcb = lcb
        o.mu_shown = self._shown
        if a_dec > self._stop_decel:
            a_dec = self._stop_decel
        if a_dec < 1e-3:
            a_dec = 1e-3
        a_acc = (p.margin * a_tan * (1.0 + p.probe_gain * (1.0 - conf))
                 - p.drag_per_mass_1ps * v_prev)
        if a_acc < 0.0:
            a_acc = 0.0
        o.accel_limit_mps2 = a_acc
        o.decel_limit_mps2 = a_dec

        # Speed caps for the next period.
        remaining = self._goal_s - s_ref
        v_brake = math.sqrt(2.0 * a_dec * remaining) if remaining > 0.0 else 0.0
        if lead >= p.lead_max_m:
            v_lead = 0.0
        else:
            v_lead = v_rob + p.lead_gain_1ps * (p.lead_target_m - lead)
            if v_lead < 0.0:
                v_lead = 0.0
        v_hi = v_prev + a_acc * dt
        wd = p.wait_decel_mps2
        v_lo = v_prev - (a_dec if a_dec > wd else wd) * dt
        if v_lo < 0.0:
            v_lo = 0.0
        v_target = v_brake if v_brake < v_lead else v_lead
        if v_hi < v_target:
            v_target = v_hi
        t_next = self._tau + dt
        j, g = row(t_next if t_next < self.duration_s else self.duration_s)
        v_orig_next = tab_v[j] if g == 0.0 else lerp(tab_v, j, g)
        if p.probing:
            if self._probe_left > 0.0:
                # A slide has measured the floor (and capped the bound), or the
                # floor showed the grip: either way the probe has its answer.
                # The speed comes back as after any probe (the restore below),
                # up to what the bound's braking curve and the acceleration
                # budget allow: a slide must not hold the probe's speed.
                if slid or lcb >= p.probe_accept * mu_need:
                    self._probe_left = 0.0
            # No probe while a recent slide has measured the floor (the
            # traction estimate is confident): mu_hat is then its peak.
            # ... nor where the map remembers the floor ahead.
            # ... nor while the plan itself brakes: that braking shows the
            # grip as a probe would.
            if (self._probe_left <= 0.0 and not self.stopping and not sliding
                    and mu_map == math.inf and conf < p.probe_confidence_max
                    and lcb < p.probe_accept * mu_need
                    and a_need > 1e-3 and lerp(self._a, i, f) >= 0.0
                    and v_prev > p.probe_min_speed_mps
                    and remaining - v_prev * v_prev / (2.0 * a_dec) <= v_prev * p.probe_lead_s):
                self._probe_left = p.probe_duration_s
                # Braking a_need leaves the wheels less than m a_need to
                # transmit (rolling resistance and drag brake too): over by
                # 1 / probe_accept.
                self._probe_decel = a_need / p.probe_accept
                # Steep enough to reach the need within a tenth of the probe.
                self._probe_jerk = 10.0 * a_need / p.probe_duration_s
                if self._probe_jerk < p.probe_jerk_mps3:
                    self._probe_jerk = p.probe_jerk_mps3
                if not self._restoring:
                    self._probe_acc = 0.0
                self._restoring = True
                o.probes += 1
            # The probe's acceleration is jerk-limited both ways: down to
            # -a_need while probing, then back up, easing into the planned
            # speed (an S-curve: a <= sqrt(2 j dv) arrives with a = 0).
            jerk_dt = self._probe_jerk * dt
            if self._probe_left > 0.0:
                pa = self._probe_acc - jerk_dt
                if pa < -self._probe_decel:
                    pa = -self._probe_decel
                self._probe_acc = pa
                self._probe_left -= dt
            elif self._restoring:
                pa = self._probe_acc + jerk_dt
                if pa > self._probe_decel:
                    pa = self._probe_decel
                dv_left = v_orig_next - v_prev
                ease = math.sqrt(2.0 * self._probe_jerk * dv_left) if dv_left > 0.0 else 0.0
                if pa > ease:
                    pa = ease
                self._probe_acc = pa
            if self._restoring:
                # The probe's own deceleration is planned, not a wait for
                # the robot: the floor under v_lo does not hold it back.
                v_p = v_prev + self._probe_acc * dt
                if v_p < 0.0:
                    v_p = 0.0
                if v_p < v_target:
                    v_target = v_p
                if v_p < v_lo:
                    v_lo = v_p
        o.probing = self._probe_left > 0.0
        if v_target < v_lo:
            v_target = v_lo

        # Largest lambda in [0, 1] whose speed lambda * ds/dtau(tau + lambda dt)
        # stays below v_target.
        if v_target >= v_orig_next - 1e-9:
            lam = 1.0
        else:
            sd = lerp(tab_v, i, f)
            sdd = lerp(self._a, i, f) * dt
            if sdd > 1e-12:
                lam = (-sd + math.sqrt(sd * sd + 4.0 * sdd * v_target)) / (2.0 * sdd)
            elif sd > 1e-12:
                lam = v_target / sd
            else:
                lam = 1.0
            lam = 0.0 if lam < 0.0 else (1.0 if lam > 1.0 else lam)
        if lam == 1.0 and self._probe_left <= 0.0:  # back on the plan
            self._restoring = False
            self._probe_acc = 0.0
        exact = lam == 1.0 and self._lam == 1.0
        tau = self._tau + lam * dt
        if tau > self.duration_s:
            tau = self.duration_s
        self._tau = tau
        i, f = row(tau)
        if exact:
            self._fill_at(i, f, 0.0, 0.0, True)
            v_new = o.ref[3]
        else:
            v_new = lam * (tab_v[i] if f == 0.0 else lerp(tab_v, i, f))
            self._fill_at(i, f, v_new, (v_new - v_prev) / dt, False)
        self._lam = lam
        self._vref = v_new
        o.time_scale = lam
        o.virtual_time_s = tau if tau > 0.0 else 0.0
        o.done = tau >= self.duration_s
        if self.stopping and v_new <= 1e-9:
            self._stopped = True
            o.ref[3] = o.ref[4] = o.ref[5] = o.ref[6] = 0.0
            o.time_scale = 0.0
            o.done = True
        return o
