"""The kinematic loop's slip compensation (csrc/include/core/slipd/compensation.hpp)
in plain Python: the same equations in the same order, for the differential
test of the core's KinematicCompensator.

Paper Eq. 10 extended with integrals z_x = int x_e dt, z_y = int y_e dt:
v_c = v_r cos th_e + k1 x_e + k_ix z_x and w_c = w_r + k2 v_r y_e +
k3 v_r sin th_e + k_iy v_r z_y (Eq. 11's derivatives extended alike); then
|v_c| <= v_max (1 + margin); then Eq. 12 with the slip correction of Eq. 7,
nu_c,i = u_c,i / (1 - s_i), s_i the steady slip (low-passed while the
reference moves).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reference.controller_ref import kinematic_step


@dataclass
class RefCompensationParams:
    ki_along_1ps2: float = 1.0
    ki_cross_1pm2s: float = 2.0
    integral_max_mps: float = 0.1
    integral_max_radps: float = 0.2
    v_max_mps: float = 1.0
    v_margin: float = 0.1
    slip: bool = True
    slip_max: float = 0.05
    slip_filter_tau_s: float = 0.25


def _clamp(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


class ReferenceCompensator:
    def __init__(self, p: RefCompensationParams) -> None:
        self.p = p
        self.z_along = 0.0
        self.z_cross = 0.0
        self.slip_l = 0.0
        self.slip_r = 0.0
        self.v_limited = False
        self.slip_time = 0.0

    def step(self, ref, pose, nu, k1, k2, k3, track_m, slip_l, slip_r, sliding_l, sliding_r,
             dt, hold):
        p = self.p
        k = kinematic_step(ref, pose, nu, k1, k2, k3, track_m)
        xe, ye = float(k["pose_error"][0]), float(k["pose_error"][1])
        vr, dvr = ref[3], ref[5]
        v_int = p.ki_along_1ps2 * self.z_along
        dv_int = p.ki_along_1ps2 * xe
        if abs(v_int) >= p.integral_max_mps:
            v_int, dv_int = _clamp(v_int, p.integral_max_mps), 0.0
        w_int = p.ki_cross_1pm2s * vr * self.z_cross
        dw_int = p.ki_cross_1pm2s * (dvr * self.z_cross + vr * ye)
        if abs(w_int) >= p.integral_max_radps:
            w_int, dw_int = _clamp(w_int, p.integral_max_radps), 0.0
        v_c, dv_c = k["v_c"] + v_int, k["dv_c"] + dv_int
        w_c, dw_c = k["w_c"] + w_int, k["dw_c"] + dw_int
        limited = False
        if p.v_max_mps > 0:
            lim = p.v_max_mps * (1.0 + p.v_margin)
            if abs(v_c) > lim:
                v_c, dv_c, limited = _clamp(v_c, lim), 0.0, True
        if not hold and not limited:          # anti-windup
            self.z_along += xe * dt
            self.z_cross += ye * dt
        half = 0.5 * track_m
        gl = gr = 1.0
        if p.slip:
            if abs(vr) >= 0.05:               # averaged while the reference moves
                self.slip_time += dt
                span = p.slip_filter_tau_s
                a = dt / span if dt < span else 1.0
                if not sliding_l and np.isfinite(slip_l):
                    self.slip_l += a * (_clamp(slip_l, p.slip_max) - self.slip_l)
                if not sliding_r and np.isfinite(slip_r):
                    self.slip_r += a * (_clamp(slip_r, p.slip_max) - self.slip_r)
            gl, gr = 1.0 / (1.0 - self.slip_l), 1.0 / (1.0 - self.slip_r)
        self.v_limited = limited
        return {
            "pose_error": k["pose_error"],
            "v_c": v_c, "w_c": w_c, "dv_c": dv_c, "dw_c": dw_c,
            "nu_c": np.array([gl * (v_c - w_c * half), gr * (v_c + w_c * half)]),
            "dnu_c": np.array([gl * (dv_c - dw_c * half), gr * (dv_c + dw_c * half)]),
        }
