"""Plant overrides: a virtual robot whose plant differs from the daemon's
configuration.

The daemon reads its robot model from ``[robot]``; the virtual robot's plant
is ``slipd.scenarios.traction_plant_params``. ``--plant NAME=VALUE`` (``slipd
virtual-robot``, ``slipd identify --lockstep``, ``slipd demo``,
:func:`hil.lockstep.lockstep_rig`'s ``plant=``) changes the plant only, so
that a run shows what the daemon does on a robot it does not know exactly.

``NAME`` is a ``TractionPlantParams`` field (``wheel_viscous_nms``), a
``RobotParams`` field (``mass_kg``) or an alias (``mass``, ``wheel_inertia``,
``coulomb``, ...; see :data:`ALIASES`). ``VALUE`` is a number in the field's
unit, or ``xF`` (``mass=x1.3``): F times the plant's default. Two names that
are not plain plant fields:

* ``tyre_stiffness=xF``: the tread's longitudinal stiffness times F; the
  tyre's relaxation length (slip stiffness over tread stiffness) is divided
  by F. A factor only.
* ``latency_s=S``: S seconds (whole periods) of extra delay on every sensor
  (encoders, IMU, fixes), on top of the virtual robot's own.

Every value is checked here (finite, in range) with a one-line error that
names it; nothing is changed until all of them are good.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["ALIASES", "PLANT_FIELDS", "ROBOT_FIELDS", "PlantOverrides", "parse_plant_overrides"]

# RobotParams fields (the plant's robot) and their units.
ROBOT_FIELDS: dict[str, str] = {
    "mass_kg": "kg", "yaw_inertia_kg_m2": "kg m^2", "wheel_radius_m": "m", "track_m": "m",
    "wheel_inertia_kg_m2": "kg m^2",
}
# TractionPlantParams scalar fields: (unit, lower bound, lower bound open).
PLANT_FIELDS: dict[str, tuple[str, float, bool]] = {
    "driven_load_share": ("", 0.0, True),
    "gravity_mps2": ("m/s^2", 0.0, True),
    "wheel_viscous_nms": ("N m s/rad", 0.0, False),
    "wheel_coulomb_nm": ("N m", 0.0, False),
    "coulomb_smoothing_radps": ("rad/s", 0.0, True),
    "body_drag_ns_per_m": ("N s/m", 0.0, False),
    "yaw_drag_nms": ("N m s/rad", 0.0, False),
    "disturbance_amplitude_nm": ("N m", 0.0, False),
    "disturbance_freq_radps": ("rad/s", 0.0, False),
    "slip_speed_floor_mps": ("m/s", 0.0, True),
    "relaxation_length_m": ("m", 0.0, True),
    "substep_s": ("s", 0.0, True),
}
_EXTRA = {"tyre_stiffness": "factor", "latency_s": "s"}
ALIASES: dict[str, str] = {
    "mass": "mass_kg", "yaw_inertia": "yaw_inertia_kg_m2", "wheel_radius": "wheel_radius_m",
    "radius": "wheel_radius_m", "track": "track_m", "wheel_inertia": "wheel_inertia_kg_m2",
    "viscous": "wheel_viscous_nms", "wheel_viscous": "wheel_viscous_nms",
    "coulomb": "wheel_coulomb_nm", "wheel_coulomb": "wheel_coulomb_nm",
    "body_drag": "body_drag_ns_per_m", "yaw_drag": "yaw_drag_nms",
    "load_share": "driven_load_share", "disturbance": "disturbance_amplitude_nm",
    "relaxation_length": "relaxation_length_m", "latency": "latency_s",
}
# A sanity bound on every value: no robot part is 1e6 times the default.
_MAX_FACTOR = 1e3


def _known() -> str:
    return ", ".join(sorted([*ROBOT_FIELDS, *PLANT_FIELDS, *_EXTRA, *ALIASES]))


@dataclass(frozen=True)
class PlantOverrides:
    """Parsed overrides: ``values`` (canonical name -> SI value) and
    ``factors`` (canonical name -> factor of the plant's default)."""

    values: Mapping[str, float]
    factors: Mapping[str, float]

    def __bool__(self) -> bool:
        return bool(self.values or self.factors)

    def describe(self) -> str:
        """``mass_kg x1.3, wheel_inertia_kg_m2 = 0.02`` (empty when none)."""
        parts = [f"{k} x{v:g}" for k, v in self.factors.items()]
        parts += [f"{k} = {v:g}" for k, v in self.values.items()]
        return ", ".join(parts)

    def plant_params(self, floor: Any = None) -> Any:
        """The virtual robot's ``TractionPlantParams`` with these overrides
        (``floor``: a ``slipd.Floor`` or a floor name; default floor-a)."""
        from slipd.scenarios import floor_by_name, traction_plant_params

        fl = floor_by_name(floor or "floor-a") if floor is None or isinstance(floor, str) \
            else floor
        p = traction_plant_params(fl)
        robot = p.robot
        for name in ROBOT_FIELDS:
            value = self._resolve(name, getattr(robot, name))
            setattr(robot, name, value)
        p.robot = robot
        for name in PLANT_FIELDS:
            setattr(p, name, self._resolve(name, getattr(p, name)))
        k = self.factors.get("tyre_stiffness")
        if k is not None:
            p.relaxation_length_m = p.relaxation_length_m / k
        return p

    def latency_steps(self, rate_hz: float) -> int:
        """Extra sensor delay in whole periods at ``rate_hz``."""
        s = self.values.get("latency_s", 0.0)
        return int(round(s * rate_hz))

    def robot_kwargs(self, floor: Any = None, rate_hz: float = 1000.0) -> dict[str, Any]:
        """Keyword arguments for ``VirtualRobot``: ``plant_params`` and, with
        a latency, ``sensor_params``. Empty when there is nothing to change."""
        if not self:
            return {}
        out: dict[str, Any] = {"plant_params": self.plant_params(floor)}
        n = self.latency_steps(rate_hz)
        if n:
            from slipd.scenarios import virtual_robot_sensor_params

            sp = virtual_robot_sensor_params()
            sp.delay_steps = sp.delay_steps + n
            out["sensor_params"] = sp
        return out

    def _resolve(self, name: str, default: float) -> float:
        if name in self.values:
            return self.values[name]
        if name in self.factors:
            return default * self.factors[name]
        return default


def _bad(item: str, why: str) -> ValueError:
    return ValueError(f"--plant {item}: {why}")


def parse_plant_overrides(items: Iterable[str] | Mapping[str, Any] | None) -> PlantOverrides:
    """``["wheel_inertia=0.02", "mass=x1.3"]`` (or a mapping name -> value,
    where a value may be the string ``"x1.3"``) as :class:`PlantOverrides`.
    ValueError (one line, naming the item) on an unknown name, a value that
    is not a finite number, out of range, or a name given twice."""
    values: dict[str, float] = {}
    factors: dict[str, float] = {}
    if items is None:
        return PlantOverrides(values, factors)
    pairs: list[tuple[str, str]] = []
    if isinstance(items, Mapping):
        pairs = [(str(k), str(v)) for k, v in items.items()]
    else:
        for item in items:
            name, sep, text = str(item).partition("=")
            if not sep:
                raise _bad(str(item), "expected NAME=VALUE or NAME=xFACTOR")
            pairs.append((name, text))
    seen: set[str] = set()
    for name_in, text_in in pairs:
        item = f"{name_in}={text_in}"
        raw = name_in.strip().lower().replace("-", "_")
        name = ALIASES.get(raw, raw)
        if name not in ROBOT_FIELDS and name not in PLANT_FIELDS and name not in _EXTRA:
            raise _bad(item, f"unknown plant parameter {name_in.strip()!r} (one of {_known()})")
        if name in seen:
            raise _bad(item, f"{name} given twice")
        seen.add(name)
        text = text_in.strip()
        factor = text[:1] in ("x", "*")
        try:
            value = float(text[1:] if factor else text)
        except ValueError:
            raise _bad(item, f"{text!r} is not a number (or xFACTOR)") from None
        if not math.isfinite(value):
            raise _bad(item, "must be finite")
        if name == "tyre_stiffness" and not factor:
            raise _bad(item, "tyre_stiffness is a factor: write tyre_stiffness=x0.5")
        if factor:
            if not (0 < value <= _MAX_FACTOR):
                raise _bad(item, f"factor must be in (0, {_MAX_FACTOR:g}]")
            if name == "latency_s":
                raise _bad(item, "latency_s takes seconds, not a factor")
            factors[name] = value
            continue
        if name in ROBOT_FIELDS:
            if not value > 0:
                raise _bad(item, f"{name} must be > 0 {ROBOT_FIELDS[name]}")
        elif name in PLANT_FIELDS:
            unit, lo, lo_open = PLANT_FIELDS[name]
            if value < lo or (lo_open and value == lo):
                rel = ">" if lo_open else ">="
                raise _bad(item, f"{name} must be {rel} {lo:g} {unit}".rstrip())
            if name == "driven_load_share" and value > 1:
                raise _bad(item, "driven_load_share must be in (0, 1]")
        elif name == "latency_s" and not (0 <= value <= 1.0):
            raise _bad(item, "latency_s must be in [0, 1] s")
        values[name] = value
    return PlantOverrides(values, factors)
