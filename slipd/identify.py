"""Identifying a robot: per-wheel inertia, viscous and Coulomb friction, the
body's mass and drag, its yaw inertia and drag (BRIEF section 8).

Two stages, each a scripted excitation (:mod:`slipd.excitation`) the daemon's
control loop drives through the drives while every check of a run stays on:

1. ``wheels``, the robot on blocks: per wheel ``I_w dOmega/dt = tau - b Omega
   - F_c sgn(Omega)``: least squares in (I_w, b, F_c).
2. ``body``, on the floor: the contact force of each wheel from the wheels'
   fit, ``r F = tau - I_w dOmega/dt - b Omega - F_c sgn(Omega)``; then
   ``m a = F_l + F_r - c_v v`` (a, v from the encoders: no slip at these
   accelerations) and ``I_z dw/dt = (d/2)(F_r - F_l) - c_w w`` (w from the
   IMU): least squares in (m, c_v) and (I_z, c_w).

Every signal (torques, wheel speeds, yaw rate, and the sign of the wheel
speed) goes through the same band-pass (:func:`band_pass`) before the
regression, so every regressor carries the same filter delay, slow
disturbances (a load torque that changes over seconds) fall out, and
derivatives come from central differences of the filtered signals. The
torque's dead time (the loop's period and the drives' latency) is found by
trying whole periods and keeping the smallest residual.

A fit is refused (:class:`IdentifyRefused`, one line) when the regressors are
nearly collinear (condition number of the column-scaled regressor matrix
beyond :data:`MAX_CONDITION`), when the residual is a large part of what it
explains (:data:`MAX_REL_RESIDUAL`), when an inertia or the mass is not
positive or its 95 % interval wider than :data:`MAX_REL_CI` of it, or when
the wheels and the IMU disagree on the turn rate (slip, a wrong track
width). Intervals are 95 % from the residual covariance over samples
decimated to one per filter time constant (the filtered residual is
correlated over about that long).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slipd.excitation import COLUMNS, Excitation, ExcitationLimits

__all__ = ["IdentifyRefused", "IdentifyResult", "Parameter", "band_pass", "fit_body",
           "fit_wheels", "identify_lockstep", "lifted_floor", "run_stage"]

MAX_CONDITION = 1e3
MAX_REL_RESIDUAL = 0.35
MAX_REL_CI = 0.25
MAX_TURN_RATE_MISMATCH = 0.1
# A parameter whose 95 % interval is wider than this part of its value is not
# written: the configuration's value stays (drags are small beside the
# inertial forces of a short excitation).
KEEP_REL_CI = 0.25
LOW_PASS_TAU_S = 0.01     # ~16 Hz
# The wheels' friction torques are small beside a slow load torque: a
# higher corner there; the body's inertial forces are large.
WHEELS_HIGH_PASS_TAU_S = 0.03  # ~5 Hz
HIGH_PASS_TAU_S = 0.1     # ~1.6 Hz: a load torque at 0.3 Hz falls out
_SIGN_SMOOTHING_RADPS = 0.05
_MAX_DELAY_STEPS = 8
_MIN_SAMPLES_S = 2.0
_C = {name: i for i, name in enumerate(COLUMNS)}


class IdentifyRefused(ValueError):
    """The excitation was too small or the fit inconsistent; the message says why."""


@dataclass(frozen=True)
class Parameter:
    """One identified parameter: its value, 95 % half-interval, unit and the
    ``[robot]`` key it fills ('' when it has none)."""

    name: str
    value: float
    ci95: float
    unit: str
    key: str = ""

    @property
    def rel_ci(self) -> float:
        return self.ci95 / abs(self.value) if self.value else math.inf


@dataclass
class IdentifyResult:
    """The identified parameters and how well the fits went."""

    parameters: list[Parameter]
    fits: dict[str, dict[str, float]] = field(default_factory=dict)

    def get(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    def robot_values(self) -> dict[str, float]:
        """``[robot]`` key -> value; per-wheel parameters as the mean of the
        two wheels (the configuration has one value for both)."""
        out: dict[str, list[Parameter]] = {}
        for p in self.parameters:
            if p.key:
                out.setdefault(p.key, []).append(p)
        return {k: float(np.mean([p.value for p in ps])) for k, ps in out.items()
                if all(p.rel_ci <= KEEP_REL_CI for p in ps)}

    def kept_from_config(self) -> list[str]:
        """``[robot]`` keys identified too loosely to be written."""
        keys = {p.key for p in self.parameters if p.key}
        return sorted(keys - set(self.robot_values()))

    def table(self) -> str:
        """A plain-text table: parameter, value, 95 % interval, unit."""
        lines = [f"{'parameter':<28} {'value':>11} {'+-95%':>10}  unit"]
        for p in self.parameters:
            lines.append(f"{p.name:<28} {p.value:>11.5g} {p.ci95:>10.3g}  {p.unit}")
        for stage, f in self.fits.items():
            text = ", ".join(f"{k} {v:.3g}" for k, v in f.items())
            lines.append(f"fit {stage}: {text}")
        return "\n".join(lines)

    def toml_fragment(self, cfg: Any) -> str:
        """The ``[robot]`` section: the identified keys replaced, the others
        (geometry, gear ratio) as the configuration has them."""
        values = dict(cfg.robot.__dict__)
        values.update(self.robot_values())
        found = self.robot_values()
        lines = ["[robot]  # identified by slipd identify"]
        for key, value in values.items():
            note = "  # identified" if key in found else ""
            lines.append(f"{key} = {float(value):.6g}{note}")
        return "\n".join(lines) + "\n"


# -- signal processing ------------------------------------------------------------

def _first_order(x: np.ndarray, alpha: float) -> np.ndarray:
    y = np.empty_like(x)
    acc = x[0]
    for k in range(x.shape[0]):
        acc = acc + alpha * (x[k] - acc)
        y[k] = acc
    return y


def band_pass(x: np.ndarray, dt_s: float, low_pass_tau_s: float | None = None,
              high_pass_tau_s: float | None = None) -> np.ndarray:
    """Two first-order low-passes of ``low_pass_tau_s``, minus two more of
    ``high_pass_tau_s`` of that: linear and time-invariant, so an equation
    linear in the signals holds for the filtered signals too. ``x`` may be
    (n,) or (n, k) (columns filtered alike)."""
    x = np.asarray(x, dtype=float)
    low_pass_tau_s = LOW_PASS_TAU_S if low_pass_tau_s is None else low_pass_tau_s
    high_pass_tau_s = HIGH_PASS_TAU_S if high_pass_tau_s is None else high_pass_tau_s
    a_lp = dt_s / (low_pass_tau_s + dt_s)
    a_hp = dt_s / (high_pass_tau_s + dt_s)
    lp = _first_order(_first_order(x, a_lp), a_lp)
    slow = _first_order(_first_order(lp, a_hp), a_hp)
    return lp - slow


def _smooth_sign(omega: np.ndarray) -> np.ndarray:
    z = omega / _SIGN_SMOOTHING_RADPS
    return z / np.sqrt(1.0 + z * z)


def _lstsq(X: np.ndarray, y: np.ndarray, decimate: int, what: str
           ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """theta, 95 % half-intervals, condition number, relative residual."""
    Xd, yd = X[::decimate], y[::decimate]
    scale = np.sqrt(np.mean(Xd * Xd, axis=0))
    if np.any(scale <= 0) or not np.all(np.isfinite(scale)):
        raise IdentifyRefused(f"{what}: excitation too small (a regressor is zero)")
    Xs = Xd / scale
    cond = float(np.linalg.cond(Xs))
    theta_s, *_ = np.linalg.lstsq(Xs, yd, rcond=None)
    resid = yd - Xs @ theta_s
    n, p = Xs.shape
    rms_y = float(np.sqrt(np.mean(yd * yd)))
    rel = float(np.sqrt(np.mean(resid * resid)) / rms_y) if rms_y > 0 else math.inf
    sigma2 = float(resid @ resid) / max(n - p, 1)
    cov = sigma2 * np.linalg.inv(Xs.T @ Xs)
    theta = theta_s / scale
    ci = 1.96 * np.sqrt(np.diag(cov)) / scale
    return theta, ci, cond, rel


def _check(what: str, cond: float, rel: float) -> None:
    if cond > MAX_CONDITION:
        raise IdentifyRefused(f"{what}: excitation too small (regressors nearly collinear, "
                              f"condition number {cond:.3g} > {MAX_CONDITION:g})")
    if rel > MAX_REL_RESIDUAL:
        raise IdentifyRefused(f"{what}: fit inconsistent (residual {rel:.0%} of the signal, "
                              f"more than {MAX_REL_RESIDUAL:.0%})")


def _need_positive(what: str, name: str, value: float, ci: float) -> None:
    if not value > 0:
        raise IdentifyRefused(f"{what}: fit inconsistent ({name} = {value:.4g}, not > 0)")
    if ci > MAX_REL_CI * value:
        raise IdentifyRefused(f"{what}: excitation too small ({name} = {value:.4g} +- "
                              f"{ci / value:.0%}, more than {MAX_REL_CI:.0%})")


def _shift(x: np.ndarray, d: float) -> np.ndarray:
    """x delayed by d samples, d >= 0 and fractional (linear interpolation;
    the first samples repeat the first value)."""
    if d == 0:
        return x
    k = np.arange(x.shape[0], dtype=float) - d
    return np.interp(k, np.arange(x.shape[0], dtype=float), x)


def _delays() -> list[float]:
    """The dead times tried, in samples: a fraction of a period matters (a
    tenth of a millisecond of delay error moves inertia torque into the
    viscous term)."""
    return [i / 10.0 for i in range(10 * _MAX_DELAY_STEPS + 1)]


def _rows(samples: np.ndarray, rate_hz: float, what: str) -> np.ndarray:
    s = np.asarray(samples, dtype=float)
    if s.ndim != 2 or s.shape[1] != len(COLUMNS):
        raise ValueError(f"{what}: samples must have the columns {', '.join(COLUMNS)}")
    if s.shape[0] < _MIN_SAMPLES_S * rate_hz:
        raise IdentifyRefused(f"{what}: excitation too short ({s.shape[0] / rate_hz:.2f} s of "
                              f"samples, at least {_MIN_SAMPLES_S:g} s)")
    return s


def _decimation(dt_s: float) -> int:
    return max(1, int(round(LOW_PASS_TAU_S / dt_s)))


# -- the two fits ---------------------------------------------------------------

def fit_wheels(samples: np.ndarray, wheel_radius_m: float, rate_hz: float
               ) -> tuple[list[Parameter], dict[str, float], dict[str, np.ndarray]]:
    """The wheels stage (wheels in the air): per wheel (I_w, b, F_c). Returns
    the parameters, the fit figures and, per wheel, theta = (I_w, b, F_c)."""
    what = "wheels stage"
    s = _rows(samples, rate_hz, what)
    dt = 1.0 / rate_hz
    dec = _decimation(dt)
    params: list[Parameter] = []
    figures: dict[str, float] = {}
    thetas: dict[str, np.ndarray] = {}
    for side, tcol, ncol in (("left", "tau_l_nm", "nu_l_mps"), ("right", "tau_r_nm", "nu_r_mps")):
        omega = s[:, _C[ncol]] / wheel_radius_m
        hp = WHEELS_HIGH_PASS_TAU_S
        fo = band_pass(np.column_stack([omega, _smooth_sign(omega)]), dt, high_pass_tau_s=hp)
        X = np.column_stack([np.gradient(fo[:, 0], dt), fo[:, 0], fo[:, 1]])
        best = None
        # Shifting and filtering commute (both linear, time-invariant):
        # the torque is filtered once.
        tau_f = band_pass(s[:, _C[tcol]], dt, high_pass_tau_s=hp)
        for d in _delays():
            y = _shift(tau_f, d)
            fit = _lstsq(X, y, dec, f"{what}, {side} wheel")
            if best is None or fit[3] < best[1][3]:
                best = (d, fit)
        assert best is not None
        d, (theta, ci, cond, rel) = best
        w = f"{what}, {side} wheel"
        _check(w, cond, rel)
        _need_positive(w, "inertia", theta[0], ci[0])
        params += [
            Parameter(f"wheel_inertia_{side}", theta[0], ci[0], "kg m^2", "wheel_inertia_kg_m2"),
            Parameter(f"wheel_viscous_{side}", theta[1], ci[1], "N m s/rad", "wheel_viscous_nms"),
            Parameter(f"wheel_coulomb_{side}", theta[2], ci[2], "N m", "wheel_coulomb_nm"),
        ]
        figures.update({f"{side}_condition": cond, f"{side}_rel_residual": rel,
                        f"{side}_delay_steps": float(d)})
        thetas[side] = theta
    return params, figures, thetas


def fit_body(samples: np.ndarray, wheels: Mapping[str, np.ndarray], wheel_radius_m: float,
             track_m: float, rate_hz: float) -> tuple[list[Parameter], dict[str, float]]:
    """The body stage (on the floor) given the wheels' (I_w, b, F_c): (m, c_v)
    and (I_z, c_w)."""
    what = "body stage"
    s = _rows(samples, rate_hz, what)
    dt = 1.0 / rate_hz
    dec = _decimation(dt)
    r = wheel_radius_m
    om_l = s[:, _C["nu_l_mps"]] / r
    om_r = s[:, _C["nu_r_mps"]] / r
    rate = s[:, _C["imu_rate_radps"]]
    if not np.all(np.isfinite(rate)):
        raise IdentifyRefused(f"{what}: the IMU's yaw rate was missing during the excitation")
    best = None
    # The wheels' terms do not depend on the torque's delay: filtered once.
    losses = []
    for i, om in enumerate((om_l, om_r)):
        th = wheels["left" if i == 0 else "right"]
        fo = band_pass(np.column_stack([om, _smooth_sign(om)]), dt)
        losses.append(th[0] * np.gradient(fo[:, 0], dt) + th[1] * fo[:, 0] + th[2] * fo[:, 1])
    v = band_pass(0.5 * r * (om_l + om_r), dt)
    Xl = np.column_stack([np.gradient(v, dt), v])
    tau_f = band_pass(s[:, [_C["tau_l_nm"], _C["tau_r_nm"]]], dt)
    for d in _delays():
        tau = np.column_stack([_shift(tau_f[:, 0], d), _shift(tau_f[:, 1], d)])
        f_l = (tau[:, 0] - losses[0]) / r
        f_r = (tau[:, 1] - losses[1]) / r
        lin = _lstsq(Xl, f_l + f_r, dec, f"{what}, mass")
        if best is None or lin[3] < best[1][3]:
            best = (d, lin, f_l, f_r)
    assert best is not None
    d, (th_m, ci_m, cond_m, rel_m), f_l, f_r = best
    _check(f"{what}, mass", cond_m, rel_m)
    _need_positive(f"{what}, mass", "mass", th_m[0], ci_m[0])
    # Yaw: the IMU's rate (its own latency: the delay is searched again).
    y_yaw = 0.5 * track_m * (f_r - f_l)
    w_wheels = band_pass((om_r - om_l) * r / track_m, dt)
    best_y = None
    rate_f = band_pass(rate, dt)
    for dy in _delays():
        w = _shift(rate_f[::-1], dy)[::-1]  # the IMU's own latency taken out
        Xy = np.column_stack([np.gradient(w, dt), w])
        fit = _lstsq(Xy, y_yaw, dec, f"{what}, yaw inertia")
        if best_y is None or fit[3] < best_y[1][3]:
            best_y = (dy, fit, w)
    assert best_y is not None
    dy, (th_z, ci_z, cond_z, rel_z), w_imu = best_y
    _check(f"{what}, yaw inertia", cond_z, rel_z)
    _need_positive(f"{what}, yaw inertia", "yaw inertia", th_z[0], ci_z[0])
    # The IMU's turn rate against the wheels': slip or a wrong track width
    # would make every yaw figure above wrong.
    ratio = float(np.dot(w_imu, w_wheels) / max(np.dot(w_wheels, w_wheels), 1e-12))
    if abs(ratio - 1.0) > MAX_TURN_RATE_MISMATCH:
        raise IdentifyRefused(f"{what}: fit inconsistent (the IMU turns {ratio:.2f} x what the "
                              "wheels say: slip, a wrong track_m or wheel_radius_m, or the "
                              "IMU's axis)")
    params = [
        Parameter("mass", th_m[0], ci_m[0], "kg", "mass_kg"),
        Parameter("body_drag", th_m[1], ci_m[1], "N s/m", "body_drag_ns_per_m"),
        Parameter("yaw_inertia", th_z[0], ci_z[0], "kg m^2", "yaw_inertia_kg_m2"),
        Parameter("yaw_drag", th_z[1], ci_z[1], "N m s/rad", "yaw_drag_nms"),
    ]
    figures = {"mass_condition": cond_m, "mass_rel_residual": rel_m, "delay_steps": float(d),
               "yaw_condition": cond_z, "yaw_rel_residual": rel_z,
               "imu_delay_steps": float(dy), "imu_over_wheel_turn_rate": ratio}
    return params, figures


# -- running a stage through the daemon ---------------------------------------------

def run_stage(sup: Any, stage: str, limits: ExcitationLimits,
              wait_idle: Callable[[float], Any], repeats: int = 2) -> np.ndarray:
    """Drive one stage's excitation through the supervisor ``sup`` (refused
    unless IDLE and arm-able) and return its samples. ``wait_idle(timeout_s)``
    waits until the loop is IDLE or FAULT again (lockstep: stepping the rig;
    a real robot: the wall clock). IdentifyRefused if it faulted or breached
    a bound."""
    from slipd.safety import State

    cfg = sup.cfg
    ex = Excitation(stage, cfg.robot_params(), limits, cfg.loop.rate_hz, repeats)
    sup.excite(ex)
    wait_idle(ex.duration_s + 10.0)
    if sup.state is not State.IDLE:
        fault = sup.fault
        raise IdentifyRefused(f"the {stage} stage ended in {sup.state.value}"
                              + (f": {fault}" if fault is not None else ""))
    if ex.reason:
        raise IdentifyRefused(f"the {stage} stage stopped early: {ex.reason}")
    return ex.samples()


def fit_stages(cfg: Any, wheels: np.ndarray, body: np.ndarray) -> IdentifyResult:
    """Both fits from the two stages' samples and the configuration's
    geometry (wheel radius, track) and loop rate."""
    r, d, rate = cfg.robot.wheel_radius_m, cfg.robot.track_m, cfg.loop.rate_hz
    wp, wf, thetas = fit_wheels(wheels, r, rate)
    bp, bf = fit_body(body, thetas, r, d, rate)
    return IdentifyResult(wp + bp, {"wheels": wf, "body": bf})


def lifted_floor() -> Any:
    """A floor without grip: the virtual robot's wheels turn in the air."""
    from slipd import Floor, Surface

    return Floor(Surface(0.0, 1.0, 0.0))


def identify_lockstep(plant: Iterable[str] | Any = None, *, floor: str = "floor-a",
                      seed: int = 1, sections: Mapping[str, Mapping[str, Any]] | None = None,
                      distance_max_m: float = 0.5, speed_fraction: float = 0.5,
                      protocol: str = "odrive", repeats: int = 2
                      ) -> tuple[IdentifyResult, Any]:
    """Both stages against the lockstep virtual robot with plant overrides
    ``plant`` (slipd.plant_overrides): the wheels stage with the robot
    lifted (a floor without grip), the body stage on ``floor``; ``repeats``
    as :class:`~slipd.excitation.Excitation`. Returns the result and the
    daemon's configuration."""
    from hil.lockstep import lockstep_rig
    from slipd.plant_overrides import PlantOverrides, parse_plant_overrides

    over = plant if isinstance(plant, PlantOverrides) else parse_plant_overrides(plant)
    samples: dict[str, np.ndarray] = {}
    cfg = None
    for stage, fl in (("wheels", lifted_floor()), ("body", floor)):
        with lockstep_rig(fl, seed=seed, sections=sections, plant=over,
                          protocol=protocol) as ls:
            cfg = ls.sup.cfg
            limits = ExcitationLimits.from_config(cfg, distance_max_m, speed_fraction)
            ls.wait_ready()
            samples[stage] = run_stage(ls.sup, stage, limits, lambda t, ls=ls: _idle(ls, t),
                                       repeats)
    assert cfg is not None
    return fit_stages(cfg, samples["wheels"], samples["body"]), cfg


def _idle(ls: Any, timeout_s: float) -> None:
    from slipd.safety import State

    # The excitation arms first (IDLE -> ARMING): wait to leave IDLE, then to
    # be back in IDLE (or a fault).
    ls.run_until(lambda: ls.sup.state is not State.IDLE, 2.0, "arming")
    ls.run_until(lambda: ls.sup.state in (State.IDLE, State.FAULT, State.ESTOP), timeout_s,
                 "end of the excitation")
