"""Issue 13, grip before slip: ice met while cruising (`ice-tail`,
`ice-tail-curve`), where only the stop at the goal needs the grip. Braking
is planned from a lower confidence bound on mu and a deceleration probe finds
the ice before the stop needs it (slipd.governor, csrc/src/core/governor.cpp).

Measured (nn, slipd sim, library estimator defaults):

scenario        governor            overshoot   max path error  time to goal
ice-tail        off / no probing    0.673 m     0.1 mm          never (within the run)
ice-tail        on (probing)        0.0 mm      0.2 mm          7.29 s
ice-tail-curve  off / no probing    0.232 m     55.6 mm         never
ice-tail-curve  on (probing)        2.0 mm      32.8 mm         7.07 s
floor-a         on, no probing      0.2 mm                      7.081 s
floor-a         on (probing)        0.1 mm                      7.112 s (+0.44 %, one probe)
dry-trapezoid   on, no probing      13.6 mm                     5.305 s
dry-trapezoid   on (probing)        9.9 mm                      5.417 s (+2.1 %, one probe)

With the daemon's configuration (slipd sim --daemon-config, the lockstep
twin): ice-tail overshoot 0.3 mm; floor-a 7.121 s against 7.091 s without
probing (+0.42 %); dry-trapezoid 5.432 s against 5.320 s (+2.1 %).
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from slipd import governed, scenarios
from slipd.governor import GovernorParams

SLIPD = str(Path(sys.executable).parent / "slipd")
KEYS = ("rms_position_error", "max_position_error", "overshoot", "max_path_error",
        "time_to_goal", "mu_hat_final")


def _run(name, probing=True, governor=True):
    """One governed run, and the number of probes its governor made."""
    sc = scenarios.build(name)
    if not governor:
        return governed.run(sc, "nn", governor=False).metrics, 0
    import slipd.governor as g

    gp = GovernorParams(probing=probing)
    made = []
    base = g.CoreGovernor

    class Counting(base):  # type: ignore[misc, valid-type]
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            made.append(self)

    # run_cycle builds its governor from slipd.governor: count that one's probes.
    g.CoreGovernor = Counting
    try:
        m = governed.run(sc, "nn", governor=True, governor_params=gp).metrics
    finally:
        g.CoreGovernor = base
    return m, made[0].output.probes


@pytest.fixture(scope="module")
def ice_tail():
    return {"on": _run("ice-tail"), "no-probe": _run("ice-tail", probing=False),
            "off": _run("ice-tail", governor=False)}


def test_ice_tail_governed_stops_at_the_goal(ice_tail):
    m, probes = ice_tail["on"]
    assert m["overshoot"] <= 0.02
    assert m["max_path_error"] <= 0.05
    assert probes >= 1
    assert m["time_to_goal"] == m["time_to_goal"]  # reached (not NaN)
    assert 0.025 <= m["mu_hat_final"] <= 0.1      # the ice was learned


def test_ice_tail_without_probing_overshoots_as_before(ice_tail):
    assert ice_tail["no-probe"][0]["overshoot"] > 0.5
    assert ice_tail["off"][0]["overshoot"] > 0.5


def test_ice_tail_curve_stays_on_the_path():
    m, probes = _run("ice-tail-curve")
    assert m["max_path_error"] <= 0.05
    assert m["overshoot"] <= 0.02
    assert probes >= 1
    assert _run("ice-tail-curve", probing=False)[0]["max_path_error"] > 0.05


def test_probing_costs_little_on_a_dry_line():
    on, probes = _run("floor-a")
    off, _ = _run("floor-a", probing=False)
    cost = on["time_to_goal"] / off["time_to_goal"] - 1.0
    print(f"\nfloor-a: probing costs {100 * cost:.2f} % of the time to goal, {probes} probe(s)")
    assert 0.0 <= cost <= 0.03
    assert probes <= 2
    assert on["overshoot"] <= 0.005


def test_probing_costs_under_3_percent_on_a_dry_trapezoid():
    """Issue 13's costly case: a 3 m/s^2 stop with no jerk limit. The probe
    reaches a_need / probe_accept at 10 a_need / probe_duration_s of jerk, not
    held at wait_decel_mps2 (2 m/s^2), so the grip shows within it: +2.1 %
    (+4.8 % before), one probe, no false slide (mu_hat stays the prior)."""
    on, probes = _run("dry-trapezoid")
    off, _ = _run("dry-trapezoid", probing=False)
    cost = on["time_to_goal"] / off["time_to_goal"] - 1.0
    print(f"\ndry-trapezoid: probing costs {100 * cost:.2f} % of the time to goal, "
          f"{probes} probe(s)")
    assert 0.0 <= cost <= 0.03
    assert probes == 1
    assert on["mu_hat_final"] >= 1.0
    assert on["overshoot"] <= off["overshoot"] + 0.001


@pytest.mark.parametrize("name", ["ice-tail", "ice-tail-curve"])
def test_slipd_sim_writes_the_issue_keys(tmp_path, name):
    out = tmp_path / "r.json"
    p = subprocess.run([SLIPD, "sim", "--scenario", name, "--governor", "on", "--json", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    m = doc["results"]["nn"]
    assert doc["governor"] is True and all(isinstance(m[k], float) for k in KEYS)
    if name == "ice-tail":
        assert m["overshoot"] <= 0.02
    else:
        assert m["max_path_error"] <= 0.05
