"""One parameter set for the traction estimator (issue 13, item 5): the
simulation (slipd.traction.TractionEstimatorParams, the core's struct) and
the daemon ([governor] keys, Config.traction_params) start from the same
values, and that set meets the estimator's targets across floors, profiles
and fix rates (bench/estimator.py's survey; the tests run a subset of it).

The survey (100 cases: dry, wet, snow, ice x jerk-limited and trapezoid
profiles at 0.5-3 m/s^2 x fixes at 10, 20 and 50 Hz with 5 mm noise, plus
10 mm fixes at 20 Hz), governor off, measured: no false slide on a dry or
wet floor (mu_hat never below the true peak there); after 1 s of sliding
(37 cases, snow and ice) mu_hat within 0.90-1.19 of the true peak; at
standstill never below 0.54 of it. The daemon's former set (the same slip
thresholds, no slide confirmation, no noise-scaled threshold, the load
observer driving the body observer) read dry floors as 0.03-0.53 of their
peak on this test's cases.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
from pathlib import Path

import pytest

import slipd_core as _core
from slipd import config, scenarios, simulation
from slipd.traction import TractionEstimatorParams

_BENCH = Path(__file__).resolve().parents[2] / "bench" / "estimator.py"


def _survey_module():
    spec = importlib.util.spec_from_file_location("bench_estimator", _BENCH)
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def test_simulation_core_and_daemon_share_one_parameter_set():
    lib = TractionEstimatorParams()
    core = _core.TractionEstimatorParams()
    daemon = config.Config().traction_params()
    sim = simulation.estimator_params_for(scenarios.build("floor-a"))
    for f in dataclasses.fields(TractionEstimatorParams):
        want = getattr(lib, f.name)
        assert getattr(core, f.name) == pytest.approx(want, rel=0, abs=0), f.name
        assert getattr(daemon, f.name) == pytest.approx(want, rel=1e-12), f.name
        assert getattr(sim, f.name) == pytest.approx(want, rel=1e-12), f.name


def test_the_parameter_set_meets_the_estimator_targets():
    mod = _survey_module()
    res = mod.survey(mod.all_cases(), TractionEstimatorParams())
    for name, r in res.items():
        floor = name.split("/")[0]
        if floor in ("dry", "wet"):
            assert r["false_slides"] == 0, (name, r)
            assert r["mu_min_rolling"] >= 1.0, (name, r)  # never below the true peak
        if not math.isnan(r["mu_after_1s"]):
            assert abs(r["mu_after_1s"] - 1.0) <= 0.2, (name, r)
        assert r["mu_min_standstill"] >= 0.5, (name, r)
    assert all(mod.verdicts(res).values())
    # The slides really happened where the floor cannot give the profile.
    slid = [r for r in res.values() if not math.isnan(r["mu_after_1s"])]
    assert len(slid) >= 30
    assert res["ice/jerk-0.5/50Hz-5mm"]["true_slide_s"] > 1.0
