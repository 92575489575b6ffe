"""Controller gains by name: conversion to and from plain dicts, and parsing of
`name=value` assignments from the command line. Validation of values is the
core's (slipd_core.validate_gains) and this module's ranges (GAIN_RANGES:
what any configuration may allow; ``[controller] gain_ranges`` narrows them
for the gains a running daemon accepts); this module adds names and units."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from slipd_core import Gains, validate_gains

# name -> (unit, meaning, paper equation)
GAIN_DOCS: dict[str, tuple[str, str, str]] = {
    "k1": ("1/s", "longitudinal pose gain", "Eq. 10"),
    "k2": ("1/m^2", "lateral pose gain (critical damping: k3^2/4)", "Eq. 10"),
    "k3": ("1/m", "heading gain", "Eq. 10"),
    "lambda": ("1/s", "filtered-error weight Lambda, diagonal (l, r)", "Eq. 14"),
    "kv": ("N m s/m", "Kv, diagonal (l, r)", "Eq. 18"),
    "ks": ("N m", "robust gain k_s = eps_N + b_d", "Eq. 19"),
    "phi": ("m/s", "boundary layer of the robust term", "Eq. 19"),
    "adapt_gain": ("-", "adaptation gain F (F = adapt_gain * I)", "Eq. 20"),
    "kappa": ("-", "e-modification leakage", "Eq. 20"),
    "w_max": ("-", "Frobenius bound on W; 0 = no projection", "Eq. 20"),
    "r0": ("m/s", "adaptation dead zone on ||r||", "Eq. 20"),
    "tau_max": ("N m", "per-wheel torque limit", ""),
    "e_max": ("m", "clamp on the wheel path error integral", "Eq. 14"),
    "coulomb_nominal_n": ("N", "nominal Coulomb force of the ct baseline", ""),
}
_PAIRS = ("lambda", "kv")

# name -> (lo, hi, lo_open): every value outside is refused, in the
# configuration and at run time. Wide enough for any robot this controller
# drives (the defaults sit well inside), narrow enough that a typo (1e6, 0,
# 1e-300) cannot reach the loop: phi = 0 would make the robust term a
# chattering sign function, e_max near 0 switches the integral off.
GAIN_RANGES: dict[str, tuple[float, float, bool]] = {
    "k1": (0.0, 100.0, False),
    "k2": (0.0, 1e4, False),
    "k3": (0.0, 100.0, False),
    "lambda": (0.0, 100.0, True),
    "kv": (0.0, 1000.0, True),
    "ks": (0.0, 100.0, False),
    "phi": (1e-4, 10.0, False),
    "adapt_gain": (0.0, 1e5, False),
    "kappa": (0.0, 10.0, False),
    "w_max": (0.0, 1e5, False),
    "r0": (0.0, 10.0, False),
    "tau_max": (0.0, 1000.0, True),
    "e_max": (1e-3, 100.0, False),
    "coulomb_nominal_n": (0.0, 1e4, False),
}
Ranges = Mapping[str, tuple[float, float, bool]]


def describe_range(name: str, rng: tuple[float, float, bool]) -> str:
    lo, hi, lo_open = rng
    unit = GAIN_DOCS[name][0]
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}]" + (f" {unit}" if unit != "-" else "")


def _in_range(v: float, rng: tuple[float, float, bool]) -> bool:
    lo, hi, lo_open = rng
    return (v > lo if lo_open else v >= lo) and v <= hi


def narrowed_ranges(table: Mapping[str, object]) -> dict[str, tuple[float, float, bool]]:
    """GAIN_RANGES with some narrowed by ``{name: [lo, hi]}``; ValueError if a
    name is unknown or a range is not within GAIN_RANGES' own."""
    out = dict(GAIN_RANGES)
    for raw, value in table.items():
        name = ALIASES.get(raw, raw)
        if name not in GAIN_RANGES:
            raise ValueError(f"unknown gain {raw!r}; known gains: {', '.join(GAIN_DOCS)}")
        if not isinstance(value, list) or len(value) != 2 or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) for x in value):
            raise ValueError(f"{raw} = {value!r} must be [lo, hi], two numbers")
        lo, hi = float(value[0]), float(value[1])
        hard = GAIN_RANGES[name]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi and _in_range(lo, hard)
                and _in_range(hi, hard)):
            raise ValueError(f"{raw} = {value!r} must be lo <= hi within "
                             f"{describe_range(name, hard)}")
        out[name] = (lo, hi, False)
    return out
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


def _number(name: str, value: object, numbers_only: bool = False) -> float:
    if isinstance(value, bool):  # float(True) is 1.0: a typo, not a gain
        raise ValueError(f"invalid gain {name}={value!r}: a boolean is not a number")
    if numbers_only and not isinstance(value, (int, float)):
        raise ValueError(f"invalid gain {name}={value!r}: must be a number, not "
                         f"a {type(value).__name__}")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"invalid gain {name}={value!r}: not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"invalid gain {name}={value!r}: must be finite")
    return v


def _pair(name: str, value: object, numbers_only: bool = False) -> tuple[float, float]:
    if isinstance(value, str) and not numbers_only:
        parts = [p for p in value.split(",") if p.strip()]
    elif isinstance(value, str):
        parts = [value]
    elif isinstance(value, Iterable):
        parts = list(value)
    else:
        parts = [value]
    if len(parts) == 1:
        v = _number(name, parts[0], numbers_only)
        return v, v
    if len(parts) == 2:
        return _number(name, parts[0], numbers_only), _number(name, parts[1], numbers_only)
    raise ValueError(f"invalid gain {name}={value!r}: give one value or two (left,right)")


def gains_from_dict(values: Mapping[str, object], base: Gains | None = None, *,
                    numbers_only: bool = False, ranges: Ranges | None = None) -> Gains:
    """A new Gains: `base` (default: the core's defaults) with `values` applied.
    Unknown names, non-numbers (with ``numbers_only``, strings too: the
    configuration and the socket take numbers, "60" is a typo), values outside
    ``ranges`` (default GAIN_RANGES) and values the core refuses raise
    ValueError."""
    g = Gains()
    if base is not None:
        for name, v in gains_to_dict(base).items():
            _apply(g, name, v)
    rng = GAIN_RANGES if ranges is None else ranges
    for raw, v in values.items():
        name = ALIASES.get(raw, raw)
        if name not in GAIN_DOCS:
            known = ", ".join(GAIN_DOCS)
            raise ValueError(f"unknown gain {raw!r}; known gains: {known}")
        for x in _apply(g, name, v, numbers_only):
            if not _in_range(x, rng[name]):
                raise ValueError(f"invalid gain {raw}={v!r}: must be in "
                                 f"{describe_range(name, rng[name])}"
                                 + ("" if ranges is None else " (controller.gain_ranges)"))
    validate_gains(g)
    return g


def _apply(g: Gains, name: str, value: object, numbers_only: bool = False) -> tuple[float, ...]:
    """Set one gain; returns the numbers it took."""
    if name == "lambda":
        a, b = _pair(name, value, numbers_only)
        g.lambda_ = np.diag([a, b])
        return a, b
    if name == "kv":
        a, b = _pair(name, value, numbers_only)
        g.kv = np.array([a, b])
        return a, b
    v = _number(name, value, numbers_only)
    setattr(g, name, v)
    return (v,)


def parse_values(items: Iterable[str]) -> dict[str, float | list[float]]:
    """['kv=60', 'lambda=5,6'] -> {'kv': 60.0, 'lambda': [5.0, 6.0]}: what
    slipctl sends (the daemon takes numbers only); ValueError on a value
    that is not one number or two."""
    out: dict[str, float | list[float]] = {}
    for name, text in parse_assignments(items).items():
        parts = [p.strip() for p in text.split(",")]
        if not 1 <= len(parts) <= 2 or not all(parts):
            raise ValueError(f"invalid gain {name}={text!r}: give one number or two "
                             "(left,right)")
        try:
            nums = [float(p) for p in parts]
        except ValueError:
            raise ValueError(f"invalid gain {name}={text!r}: not a number") from None
        out[name] = nums[0] if len(nums) == 1 else nums
    return out


def parse_assignments(items: Iterable[str]) -> dict[str, str]:
    """['kv=60', 'lambda=5,6'] -> {'kv': '60', 'lambda': '5,6'}."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise ValueError(f"expected name=value, got {item!r}")
        out[name.strip()] = value.strip()
    return out
