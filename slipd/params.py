"""Parameter dataclasses into the core's parameter structs, one way for all.

A section's parameters are declared once, as a frozen dataclass in Python
(``slipd.governor.GovernorParams``, ``slipd.traction.TractionEstimatorParams``);
:func:`to_core` copies every field by name into the matching pybind11 struct
(``slipd_core.GovernorParams``, ...). The two must hold the same fields: a
field either side lacks raises, so a parameter added to one and not the
other is found at the first copy, not in a run.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")


def core_fields(core_type: type) -> tuple[str, ...]:
    """The writable data fields of a core struct (its ``def_readwrite``s)."""
    return tuple(sorted(n for n, v in vars(core_type).items()
                        if isinstance(v, property) and v.fset is not None))


def to_core(params: Any, core_type: type[T]) -> T:
    """A ``core_type()`` with every field of the dataclass ``params`` (bools as
    bools, numbers as floats). AttributeError names the fields only one side
    has."""
    names = {f.name for f in dataclasses.fields(params)}
    theirs = set(core_fields(core_type))
    if names != theirs:
        raise AttributeError(
            f"{type(params).__name__} and {core_type.__module__}.{core_type.__name__} differ: "
            f"only in Python {sorted(names - theirs)}, only in the core {sorted(theirs - names)}")
    core = core_type()
    for name in names:
        v = getattr(params, name)
        setattr(core, name, v if isinstance(v, bool) else float(v))
    return core


__all__ = ["core_fields", "to_core"]
