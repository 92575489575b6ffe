"""The traction estimator on every floor and profile: the survey its one
parameter set is chosen on.

Each case is a straight line run through the daemon's period in C++
(``slipd.simulation.run_cycle``) on a uniform floor (dry, wet, snow, ice),
with a jerk-limited or a trapezoid profile at 0.5-3 m/s^2, position fixes at
10, 20 or 50 Hz with 5 mm of noise (and one 10 mm case), the virtual robot's
other sensors, the governor off (the reference asks what it asks, so on snow
and ice the wheels really slide), and a standstill before and after the run.
For each case it reports, against the floor's true peak mu:

* ``false_slides``: cycles flagged sliding on a floor the profile never
  slides on (true slip below the 95 %-of-peak slip everywhere); must be 0;
* ``mu_min_rolling``: the least mu_hat / true peak where no wheel truly
  slides (a dry floor reading 0.2 would make the governor crawl);
* ``mu_after_1s``: mu_hat / true peak after 1 s of true sliding (the target:
  within 20 %);
* ``mu_min_standstill``: the least mu_hat / true peak at rest with noisy
  fixes (the target: never below one half).

``python bench/estimator.py [--json FILE] [--params daemon|library]`` prints
the table; tests/governor/test_estimator_params.py asserts its targets on a
subset. Deterministic: one seed per case, simulated time only.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from slipd import scenarios, trajectory
from slipd.simulation import run_cycle
from slipd_core import SURFACES, Floor

FLOORS = ("dry", "wet", "snow", "ice")  # keys of slipd_core.SURFACES
ACCELS_MPS2 = (0.5, 1.0, 2.0, 3.0)
FIX_RATES_HZ = (10.0, 20.0, 50.0)
LINE_M = 3.0
V_MAX_MPS = 1.0
REST_S = 2.0  # standstill before the start and after the end of the profile
SLIDE_EVAL_S = 1.0


@dataclass(frozen=True)
class Case:
    floor: str           # a key of slipd_core.SURFACES
    accel_mps2: float
    jerk_limited: bool
    fix_rate_hz: float
    fix_noise_m: float = 0.005
    seed: int = 1

    @property
    def name(self) -> str:
        prof = "jerk" if self.jerk_limited else "trap"
        return (f"{self.floor}/{prof}-{self.accel_mps2:g}/{self.fix_rate_hz:g}Hz-"
                f"{self.fix_noise_m * 1e3:g}mm")


def all_cases() -> list[Case]:
    """Every floor x acceleration x profile x fix rate (5 mm fixes), plus
    10 mm fixes at 20 Hz on each floor."""
    out = [Case(f, a, j, r, seed=i + 1)
           for i, (f, a, j, r) in enumerate(
               (f, a, j, r) for f in FLOORS for a in ACCELS_MPS2 for j in (True, False)
               for r in FIX_RATES_HZ)]
    out += [Case(f, 1.0, True, 20.0, 0.010, seed=500 + k) for k, f in enumerate(FLOORS)]
    return out


def quick_cases() -> list[Case]:
    """The cases the tests run: the trapezoid at 3 m/s^2 with 10 Hz fixes
    (the observer's hardest transient) on every floor, the gentlest profile
    with 50 Hz fixes, 10 mm fixes at 20 Hz, and a 2 m/s^2 profile."""
    return [Case("dry", 3.0, False, 10.0, seed=10), Case("dry", 0.5, True, 50.0, seed=20),
            Case("dry", 1.0, True, 20.0, 0.010, seed=40), Case("wet", 3.0, False, 10.0, seed=11),
            Case("wet", 2.0, True, 20.0, seed=31), Case("snow", 3.0, False, 10.0, seed=12),
            Case("snow", 2.0, True, 20.0, seed=32), Case("ice", 0.5, True, 50.0, seed=23),
            Case("ice", 1.0, True, 20.0, 0.010, seed=43)]


def _slide_slip(surface: str, share: float = 0.95) -> float:
    """The least slip ratio at which the surface transmits ``share`` of its
    peak (Burckhardt: mu(s) = c1 (1 - exp(-c2 s)) - c3 s)."""
    sf = SURFACES[surface]
    s = np.linspace(1e-5, max(sf.peak_slip, 1e-3), 20001)
    mu = sf.c1 * (1.0 - np.exp(-sf.c2 * s)) - sf.c3 * s
    return float(s[np.argmax(mu >= share * sf.peak_mu)])


def run_case(case: Case, estimator_params, governor_params=None) -> dict[str, float]:
    """One case's figures (see the module docstring)."""
    from slipd.scenarios import virtual_robot_sensor_params

    limits = trajectory.MotionLimits(V_MAX_MPS, case.accel_mps2, case.accel_mps2,
                                     4.0 * case.accel_mps2 if case.jerk_limited else math.inf)
    floor = Floor(SURFACES[case.floor])
    sc = scenarios._traction(case.name, case.name, floor, LINE_M, limits, seed=case.seed,
                             tail_s=REST_S)
    # Standstill first: the reference holds the start pose for REST_S.
    head = np.repeat(sc.reference[:1], int(round(REST_S / sc.dt_s)), axis=0)
    head[:, 3:] = 0.0
    s = virtual_robot_sensor_params()
    s.position_noise_m = case.fix_noise_m
    s.position_period_steps = max(1, round(1.0 / (case.fix_rate_hz * sc.dt_s)))
    s.delay_steps = 1
    s.seed = case.seed
    sc = dataclasses.replace(sc, reference=np.vstack([head, sc.reference]), sensors=s)
    res = run_cycle(sc, "nn", governor=False, estimator_params=estimator_params,
                    governor_params=governor_params)
    h = res.history
    peak = SURFACES[case.floor].peak_mu
    slip_true = np.abs(np.asarray(h["slip"]))          # (N, 2)
    rim = np.abs(np.asarray(h["nu"]))
    moving = rim.max(axis=1) > 0.02
    sliding_true = (slip_true > _slide_slip(case.floor)) & (rim > 0.05)
    flagged = np.asarray(h["sliding"]) > 0.5
    mu = np.asarray(h["mu_hat"]) / peak
    dt = sc.dt_s
    out: dict[str, float] = {"peak_mu": peak}
    any_slide = sliding_true.any(axis=1)
    out["true_slide_s"] = float(any_slide.sum() * dt)
    # A flag counts as false where neither wheel truly slid within 0.1 s.
    near = np.convolve(any_slide.astype(float), np.ones(int(round(0.1 / dt))), "full")
    near = near[:len(any_slide)] > 0
    out["false_slides"] = int((flagged.any(axis=1) & ~near).sum())
    rolling = ~any_slide
    out["mu_min_rolling"] = float(mu[rolling].min()) if rolling.any() else math.nan
    cum = np.cumsum(any_slide) * dt
    if cum[-1] >= SLIDE_EVAL_S:
        k = int(np.argmax(cum >= SLIDE_EVAL_S))
        out["mu_after_1s"] = float(mu[k].mean())
    else:
        out["mu_after_1s"] = math.nan
    rest = ~moving
    out["mu_min_standstill"] = float(mu[rest].min()) if rest.any() else math.nan
    out["mu_final"] = float(mu[-1].min())
    return out


def survey(cases: Iterable[Case], estimator_params, governor_params=None
           ) -> dict[str, dict[str, float]]:
    return {c.name: run_case(c, estimator_params, governor_params) for c in cases}


def verdicts(results: dict[str, dict[str, float]]) -> dict[str, bool]:
    """The issue's estimator targets over a survey's results."""
    vals = list(results.values())
    after = [r["mu_after_1s"] for r in vals if not math.isnan(r["mu_after_1s"])]
    still = [r["mu_min_standstill"] for r in vals if not math.isnan(r["mu_min_standstill"])]
    return {
        "no_false_slide_dry_wet": all(r["false_slides"] == 0 for n, r in results.items()
                                      if n.split("/")[0] in ("dry", "wet")),
        "within_20pct_after_1s_sliding": all(abs(a - 1.0) <= 0.2 for a in after),
        "standstill_at_least_half": all(s >= 0.5 for s in still),
    }


def params_named(which: str):
    from slipd.config import Config
    from slipd.traction import TractionEstimatorParams

    if which == "daemon":
        return Config().traction_params()
    if which == "library":
        return TractionEstimatorParams()
    raise ValueError(f"unknown parameter set {which!r}; choose daemon or library")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", default="daemon", choices=("daemon", "library"))
    ap.add_argument("--quick", action="store_true", help="the tests' subset")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override one estimator parameter (repeatable)")
    args = ap.parse_args(argv)
    cases = quick_cases() if args.quick else all_cases()
    params = params_named(args.params)
    for item in args.set:
        name, _, value = item.partition("=")
        if not hasattr(params, name):
            ap.error(f"no estimator parameter {name!r}")
        setattr(params, name, float(value))
    res = survey(cases, params)
    cols = ("true_slide_s", "false_slides", "mu_min_rolling", "mu_after_1s",
            "mu_min_standstill", "mu_final")
    print(f"{'case':34s} " + " ".join(f"{c:>17s}" for c in cols))
    for name, r in res.items():
        print(f"{name:34s} " + " ".join(f"{r[c]:17.3f}" for c in cols))
    v = verdicts(res)
    for k, ok in v.items():
        print(f"{k}: {'yes' if ok else 'NO'}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"params": args.params, "results": res, "verdicts": v}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
