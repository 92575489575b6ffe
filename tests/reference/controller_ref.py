"""The controller of Wang et al. (CJME 2019), written out in plain NumPy.

Same equations and the same order of operations as csrc/src/core/kinematics.cpp and
csrc/src/core/controller.cpp, with none of their machinery: this is what the C++ core
is tested against, and the baseline it is benchmarked against.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi] [rad]."""
    w = np.fmod(a + np.pi, 2.0 * np.pi)
    if w < 0:
        w += 2.0 * np.pi
    w -= np.pi
    return np.pi if w == -np.pi else float(w)


@dataclass
class RefGains:
    k1: float = 2.0
    k2: float = 4.0
    k3: float = 4.0
    lambda_: np.ndarray = field(default_factory=lambda: np.eye(2) * 5.0)
    kv: np.ndarray = field(default_factory=lambda: np.array([50.0, 50.0]))
    ks: float = 0.5
    phi: float = 0.02
    adapt_gain: float = 100.0
    kappa: float = 0.01
    w_max: float = 200.0
    r0: float = 0.0
    tau_max: float = 20.0
    e_max: float = 0.5
    coulomb_nominal_n: float = 0.0


def kinematic_step(ref, pose, nu, k1, k2, k3, track_m):
    """Paper Eq. 8-12 (corrected): returns a dict like slipd.kinematic_step."""
    x_r, y_r, th_r, v_r, w_r, dv_r, dw_r = ref
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    dx, dy = x_r - x, y_r - y
    xe = c * dx + s * dy
    ye = -s * dx + c * dy
    the = wrap_angle(th_r - th)
    v = 0.5 * (nu[0] + nu[1])
    w = (nu[1] - nu[0]) / track_m
    cth, sth = np.cos(the), np.sin(the)
    dxe = w * ye - v + v_r * cth
    dye = -w * xe + v_r * sth
    dthe = w_r - w
    v_c = v_r * cth + k1 * xe
    w_c = w_r + k2 * v_r * ye + k3 * v_r * sth
    dv_c = dv_r * cth - v_r * sth * dthe + k1 * dxe
    dw_c = dw_r + k2 * (dv_r * ye + v_r * dye) + k3 * (dv_r * sth + v_r * cth * dthe)
    half = 0.5 * track_m
    return {
        "pose_error": np.array([xe, ye, the]),
        "v_c": v_c,
        "w_c": w_c,
        "dv_c": dv_c,
        "dw_c": dw_c,
        "nu_c": np.array([v_c - w_c * half, v_c + w_c * half]),
        "dnu_c": np.array([dv_c - dw_c * half, dv_c + dw_c * half]),
    }


def rbf_activations(centres, widths, x):
    """phi_j(x) = exp(-||x - c_j||^2 / b_j^2), paper Eq. 17."""
    d2 = np.sum((centres - x[None, :]) ** 2, axis=1)
    return np.exp(-d2 / widths**2)


class ReferenceController:
    """NumPy twin of slipd.Controller (kinds nn, pd, nn-norobust, ct, nn-residual)."""

    def __init__(self, kind, robot, gains: RefGains, centres, widths, input_scale):
        self.kind = kind
        self.mass, self.ic = robot["mass_kg"], robot["yaw_inertia_kg_m2"]
        self.radius, self.track = robot["wheel_radius_m"], robot["track_m"]
        self.iw = robot.get("wheel_inertia_kg_m2", 0.0)
        self.gains = gains
        self.centres = np.asarray(centres, float)
        self.widths = np.asarray(widths, float)
        self.scale = np.asarray(input_scale, float)
        n = self.centres.shape[0]
        self.w = np.zeros((n, 2))
        self.e = np.zeros(2)
        m4 = self.mass / 4.0
        id2 = self.ic / self.track**2
        iw = self.iw / self.radius**2
        self.m_nom = np.array([[m4 + id2 + iw, m4 - id2], [m4 - id2, m4 + id2 + iw]])

    @property
    def network(self):
        return self.kind in ("nn", "nn-norobust", "nn-residual")

    def step(self, pose, nu, ref, dt):
        g = self.gains
        k = kinematic_step(ref, pose, nu, g.k1, g.k2, g.k3, self.track)
        out = self.step_wheel(nu, k["nu_c"], k["dnu_c"], dt)
        out["pose_error"] = k["pose_error"]
        return out

    def step_wheel(self, nu, nu_c, dnu_c, dt):
        g = self.gains
        nu = np.asarray(nu, float)
        nu_c = np.asarray(nu_c, float)
        dnu_c = np.asarray(dnu_c, float)
        de = nu_c - nu                       # Eq. 13
        r = de + g.lambda_ @ self.e          # Eq. 14
        tau = g.kv * r
        g_hat = np.zeros(2)
        robust = np.zeros(2)
        phi = None
        if self.network:
            x = np.concatenate([self.e, de, nu_c, dnu_c]) / self.scale   # Eq. 16
            phi = rbf_activations(self.centres, self.widths, x)
            g_hat = self.w.T @ phi                                        # Eq. 18
            tau = tau + g_hat
        if self.kind in ("nn", "nn-residual"):                            # Eq. 19
            robust = g.ks * (np.clip(r / g.phi, -1, 1) if g.phi > 0 else np.sign(r))
            tau = tau + robust
        if self.kind in ("ct", "nn-residual"):
            # Nominal model g_0; nn-residual's network learns g - g_0 only.
            g0 = self.radius * (
                self.m_nom @ (dnu_c + g.lambda_ @ de) + g.coulomb_nominal_n * np.sign(nu)
            )
            g_hat = g_hat + g0
            tau = tau + g0
        tau_unsat = tau.copy()
        saturated = np.abs(tau) >= g.tau_max
        tau = np.clip(tau, -g.tau_max, g.tau_max)
        adapted = False
        if not saturated.any():
            self.e = np.clip(self.e + dt * de, -g.e_max, g.e_max)
            rn = np.linalg.norm(r)
            if self.network and rn >= g.r0 and g.adapt_gain > 0:
                # Eq. 20 with e-modification, then Frobenius projection.
                self.w = self.w + dt * g.adapt_gain * (np.outer(phi, r) - g.kappa * rn * self.w)
                wn = np.linalg.norm(self.w)
                if g.w_max > 0 and wn > g.w_max:
                    self.w = self.w * (g.w_max / wn)
                adapted = True
        return {
            "tau": tau,
            "tau_unsat": tau_unsat,
            "r": r,
            "e": self.e.copy(),
            "de": de,
            "g_hat": g_hat,
            "robust": robust,
            "nu_c": nu_c,
            "dnu_c": dnu_c,
            "weight_norm": float(np.linalg.norm(self.w)),
            "saturated": tuple(bool(s) for s in saturated),
            "adapted": adapted,
        }
