"""ReferenceGovernor.stop(): the reference brakes to rest along the path from
where it is (the governed position, not the planned one), within the
deceleration asked for and the friction budget, and holds there."""

import math

import numpy as np
import pytest
from reference.governor_ref import ReferenceGovernor

from slipd import trajectory
from slipd.governor import GovernorParams

DT = 1e-3
LINE = trajectory.line(5.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0))


def _run(gov, mu, n, stop_at=None, decel=1.0):
    refs = []
    for k in range(n):
        if k == stop_at:
            gov.stop(decel)
        o = gov.update(DT, gov.output.ref[0], gov.output.ref[1], gov.output.ref[3], mu, 1.0)
        refs.append(list(o.ref) + [o.s_ref_m, float(o.done)])
    return np.array(refs)


def test_stop_on_dry_floor_brakes_at_the_given_deceleration():
    gov = ReferenceGovernor(LINE, DT)
    refs = _run(gov, 1.2, 6000, stop_at=2000, decel=1.0)
    v0, s0 = refs[1999, 3], refs[1999, 7]
    assert v0 > 0.9
    stopped = int(np.argmax(refs[:, 8] > 0))
    assert gov.output.done and refs[-1, 3] == 0.0
    # rest within the braking distance v0^2 / 2d (plus one step), never moving back
    assert refs[-1, 7] == pytest.approx(s0 + v0 * v0 / 2.0, abs=0.01)
    assert np.all(np.diff(refs[:, 7]) >= -1e-12)
    fast = refs[2000:stopped, 3] > 0.05  # (the braking curve is sampled per step)
    assert refs[2000:stopped, 5][fast].min() >= -1.02
    assert (stopped - 2000) * DT == pytest.approx(v0 / 1.0, abs=0.05)
    # held there
    assert np.all(refs[stopped:, 7] == refs[-1, 7])


def test_stop_on_ice_uses_the_friction_budget():
    p = GovernorParams()
    mu = 0.05
    gov = ReferenceGovernor(LINE, DT)
    refs = _run(gov, mu, 12000, stop_at=1000, decel=1.0)
    a_dec = p.brake_margin * mu * p.gravity_mps2 * p.driven_load_share
    v0, s0 = refs[999, 3], refs[999, 7]
    assert 0.2 < v0 < 0.6
    moving = refs[1000:, 3] > 0.05
    assert refs[1000:, 5][moving].min() >= -a_dec - 3e-3
    assert refs[-1, 7] == pytest.approx(s0 + v0 * v0 / (2 * a_dec), abs=0.02)
    assert refs[-1, 7] < LINE.path.length_m and gov.output.done


def test_stop_never_passes_the_goal_and_bad_decel_is_safe():
    gov = ReferenceGovernor(LINE, DT)
    refs = _run(gov, 1.2, 9000, stop_at=5000, decel=math.nan)  # near the end, NaN decel
    assert refs[-1, 7] <= LINE.path.length_m + 1e-9
    assert np.all(np.isfinite(refs)) and gov.output.done
    gov.reset()
    assert not gov.stopping and not gov.output.done
