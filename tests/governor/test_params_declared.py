"""Each governor and traction parameter: one Python dataclass field per core
struct field (slipd.params.to_core copies them by name), the same default on
both sides, and where the daemon's configuration sets it, one key in one
section (unit, range and doc there, named in etc/slipd.toml) with that
default. The rest are fixed on purpose, each listed here with why."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

import slipd_core as _core
from slipd import config
from slipd.governor import GovernorParams
from slipd.params import core_fields, to_core
from slipd.traction import TractionEstimatorParams

EXAMPLE = (Path(__file__).resolve().parents[2] / "etc" / "slipd.toml").read_text()

# Not configuration keys: what the daemon does not let a robot change.
DERIVED = {"drag_per_mass_1ps": "[robot] body_drag_ns_per_m / mass_kg"}
PHYSICAL = {"gravity_mps2"}
# The estimator's one tuning, chosen on bench/estimator.py's survey of floors,
# profiles and fix rates (tests/governor/test_estimator_params.py), and the
# governor's clamps of mu_hat.
TUNING = {
    "mu_floor", "mu_cap", "body_force_weight", "position_bandwidth_radps",
    "yaw_rate_bandwidth_radps", "wheel_bandwidth_radps", "bias_tau_s", "force_filter_tau_s",
    "slip_speed_floor_mps", "slide_min_mu", "slide_confirm_s", "slide_noise_sigmas",
    "fix_noise_tau_s", "wheel_accel_filter_tau_s", "grip_filter_tau_s", "sliding_tau_s",
    "peak_hold_tau_s", "raise_tau_s", "raise_ratio", "recover_ratio", "recover_slip",
    "recover_tau_s", "confidence_tau_s", "confidence_rise_tau_s", "coulomb_smoothing_radps",
    "grip_gain_tau_s", "grip_gain_noise_m", "grip_gain_max",
}

CASES = [
    (GovernorParams, _core.GovernorParams, ("governor",)),
    (TractionEstimatorParams, _core.TractionEstimatorParams, ("robot", "governor")),
]


def _section(name: str) -> str:
    m = re.search(rf"^\[{name}\]", EXAMPLE, re.MULTILINE)
    assert m is not None
    nxt = re.search(r"^\[", EXAMPLE[m.end():], re.MULTILINE)
    return EXAMPLE[m.start():m.end() + (nxt.start() if nxt else len(EXAMPLE))]


@pytest.mark.parametrize("py, core, sections", CASES, ids=["governor", "traction"])
def test_every_core_field_is_declared_once(py, core, sections):
    names = [f.name for f in dataclasses.fields(py)]
    assert sorted(names) == list(core_fields(core))  # to_core would refuse a drift too
    py_default, core_default = py(), core()
    cfg = config.Config()
    for f in dataclasses.fields(py):
        want = getattr(py_default, f.name)
        assert getattr(core_default, f.name) == want, f.name
        assert f.type in ("float", "bool"), (f.name, f.type)
        keys = [s for s in sections
                if f.name in {g.name for g in dataclasses.fields(getattr(cfg, s))}]
        if f.name in DERIVED or f.name in PHYSICAL or f.name in TUNING:
            assert keys == [], f"{f.name} is fixed here but a key of {keys}"
            continue
        assert len(keys) == 1, f"{py.__name__}.{f.name}: config keys in {keys}"
        (sec,) = keys
        meta = next(g for g in dataclasses.fields(getattr(cfg, sec)) if g.name == f.name)
        assert getattr(getattr(cfg, sec), f.name) == want, f"{sec}.{f.name} default"
        if f.type == "float":
            assert meta.metadata["lo"] is not None and meta.metadata["hi"] is not None, f.name
            suffix_unit = {"_m": "m", "_s": "s", "_kg": "kg", "_mps": "m/s", "_mps2": "m/s^2",
                           "_mps3": "m/s^3", "_1ps": "1/s"}
            for suffix, unit in suffix_unit.items():
                if f.name.endswith(suffix) and "_per_" not in f.name:
                    assert meta.metadata["unit"] == unit, (f.name, meta.metadata["unit"])
        assert re.search(rf"^#? ?{f.name} = ", _section(sec), re.MULTILINE), \
            f"etc/slipd.toml [{sec}] does not name {f.name}"


def test_the_config_builds_each_struct_by_name():
    cfg = config.from_dict({"robot": {"mass_kg": 80.0},
                            "governor": {"margin": 0.7, "slip_threshold": 0.2}})
    gp = cfg.governor_params()
    assert gp.margin == 0.7 and gp.drag_per_mass_1ps == pytest.approx(2.0 / 80.0)
    tp = cfg.traction_params()
    assert isinstance(tp, _core.TractionEstimatorParams)
    assert tp.mass_kg == 80.0 and tp.slip_threshold == 0.2
    assert tp.position_bandwidth_radps == TractionEstimatorParams().position_bandwidth_radps


def test_a_drifted_struct_is_refused_by_the_copier():
    @dataclasses.dataclass(frozen=True)
    class Short:
        margin: float = 0.85

    with pytest.raises(AttributeError, match="only in the core"):
        to_core(Short(), _core.GovernorParams)
