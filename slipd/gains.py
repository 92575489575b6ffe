"""Controller gains by name: conversion to and from plain dicts, and parsing of
`name=value` assignments from the command line. Validation of values is the
core's (slipd._core.validate_gains); this module adds names and units."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from slipd._core import Gains, validate_gains

# name -> (unit, meaning, paper equation)
GAIN_DOCS: dict[str, tuple[str, str, str]] = {
    "k1": ("1/s", "longitudinal pose gain", "Eq. 10"),
    "k2": ("1/m^2", "lateral pose gain (critical damping: k3^2/4)", "Eq. 10"),
    "k3": ("1/m", "heading gain", "Eq. 10"),
    "lambda": ("1/s", "filtered-error weight Lambda, diagonal (l, r)", "Eq. 14"),
    "kv": ("N m s/m", "Kv, diagonal (l, r)", "Eq. 18"),
    "ks": ("N m", "robust gain k_s = eps_N + b_d", "Eq. 19"),
    "phi": ("m/s", "boundary layer of the robust term; 0 = sgn", "Eq. 19"),
    "adapt_gain": ("-", "adaptation gain F (F = adapt_gain * I)", "Eq. 20"),
    "kappa": ("-", "e-modification leakage", "Eq. 20"),
    "w_max": ("-", "Frobenius bound on W; 0 = no projection", "Eq. 20"),
    "r0": ("m/s", "adaptation dead zone on ||r||", "Eq. 20"),
    "tau_max": ("N m", "per-wheel torque limit", ""),
    "e_max": ("m", "clamp on the wheel path error integral", "Eq. 14"),
    "coulomb_nominal_n": ("N", "nominal Coulomb force of the ct baseline", ""),
}
_PAIRS = ("lambda", "kv")
ALIASES = {"lambda_": "lambda", "F": "adapt_gain", "f": "adapt_gain"}


def gains_to_dict(g: Gains) -> dict[str, float | list[float]]:
    out: dict[str, float | list[float]] = {}
    for name in GAIN_DOCS:
        if name == "lambda":
            lam = np.asarray(g.lambda_)
            out[name] = [float(lam[0, 0]), float(lam[1, 1])]
        elif name == "kv":
            out[name] = [float(v) for v in np.asarray(g.kv)]
        else:
            out[name] = float(getattr(g, name))
    return out


def _number(name: str, value: object) -> float:
    if isinstance(value, bool):  # float(True) is 1.0: a typo, not a gain
        raise ValueError(f"invalid gain {name}={value!r}: a boolean is not a number")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"invalid gain {name}={value!r}: not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"invalid gain {name}={value!r}: must be finite")
    return v


def _pair(name: str, value: object) -> tuple[float, float]:
    if isinstance(value, str):
        parts = [p for p in value.split(",") if p.strip()]
    elif isinstance(value, Iterable):
        parts = list(value)
    else:
        parts = [value]
    if len(parts) == 1:
        v = _number(name, parts[0])
        return v, v
    if len(parts) == 2:
        return _number(name, parts[0]), _number(name, parts[1])
    raise ValueError(f"invalid gain {name}={value!r}: give one value or two (left,right)")


def gains_from_dict(values: Mapping[str, object], base: Gains | None = None) -> Gains:
    """A new Gains: `base` (default: the core's defaults) with `values` applied.
    Unknown names, non-numbers and values the core refuses raise ValueError."""
    g = Gains()
    if base is not None:
        for name, v in gains_to_dict(base).items():
            _apply(g, name, v)
    for raw, v in values.items():
        name = ALIASES.get(raw, raw)
        if name not in GAIN_DOCS:
            known = ", ".join(GAIN_DOCS)
            raise ValueError(f"unknown gain {raw!r}; known gains: {known}")
        _apply(g, name, v)
    validate_gains(g)
    return g


def _apply(g: Gains, name: str, value: object) -> None:
    if name == "lambda":
        a, b = _pair(name, value)
        g.lambda_ = np.diag([a, b])
    elif name == "kv":
        g.kv = np.array(_pair(name, value))
    else:
        setattr(g, name, _number(name, value))


def parse_assignments(items: Iterable[str]) -> dict[str, str]:
    """['kv=60', 'lambda=5,6'] -> {'kv': '60', 'lambda': '5,6'}."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise ValueError(f"expected name=value, got {item!r}")
        out[name.strip()] = value.strip()
    return out
