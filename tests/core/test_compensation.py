"""The kinematic loop's slip compensation (csrc/include/core/slipd/compensation.hpp):
the core against its Python reference, what each term does, and the Cycle
with it on and off."""

import numpy as np
import pytest
from reference.compensation_ref import RefCompensationParams, ReferenceCompensator

import slipd
import slipd_core as _core
from slipd import config, scenarios, simulation

TOL = 1e-12
TRACK = 0.412


def core_params(r: RefCompensationParams) -> _core.CompensationParams:
    p = _core.CompensationParams()
    p.enabled = True
    for name in ("ki_along_1ps2", "ki_cross_1pm2s", "integral_max_mps", "integral_max_radps",
                 "v_max_mps", "v_margin", "slip", "slip_max", "slip_filter_tau_s"):
        setattr(p, name, getattr(r, name))
    return p


VARIANTS = {
    "default": RefCompensationParams(),
    # Small bounds: the integral clamps and the velocity limit fire often.
    "tight": RefCompensationParams(ki_along_1ps2=20.0, ki_cross_1pm2s=30.0,
                                   integral_max_mps=0.02, integral_max_radps=0.03,
                                   v_max_mps=0.9, v_margin=0.0, slip_max=0.2,
                                   slip_filter_tau_s=0.004),
    "no-slip-no-limit": RefCompensationParams(slip=False, v_max_mps=0.0),
}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_core_matches_reference_on_random_sequences(name):
    rp = VARIANTS[name]
    core = _core.KinematicCompensator(core_params(rp))
    ref = ReferenceCompensator(rp)
    rng = np.random.default_rng(13)
    for i in range(2000):
        q = np.array([0.0, 0.0, 0.0, 1.0, 0.1, 0.5, 0.2]) + rng.normal(size=7) * [
            0.05, 0.05, 0.1, 0.3, 0.2, 0.5, 0.3]
        pose = rng.normal(size=3) * [0.03, 0.03, 0.05]
        nu = rng.normal(size=2) * 0.2 + 0.9
        sl, sr = rng.normal(size=2) * 0.08
        args = (q.tolist(), pose.tolist(), nu.tolist(), 2.0, 4.0, 4.0, TRACK, sl, sr,
                bool(i % 11 == 0), bool(i % 13 == 0), 1e-3 if i % 5 else 2e-3, bool(i % 17 == 0))
        a = core.step(*args)
        b = ref.step(*args)
        for key in ("v_c", "w_c", "dv_c", "dw_c"):
            assert abs(a[key] - b[key]) < TOL, (i, key)
        for key in ("nu_c", "dnu_c", "pose_error"):
            np.testing.assert_allclose(a[key], b[key], rtol=0, atol=TOL, err_msg=key)
    s = core.state
    assert s.z_along_ms == pytest.approx(ref.z_along, abs=TOL)
    assert s.z_cross_ms == pytest.approx(ref.z_cross, abs=TOL)
    assert s.slip_l == pytest.approx(ref.slip_l, abs=TOL)
    assert s.v_limited == ref.v_limited


def test_each_term_alone():
    base = RefCompensationParams(ki_along_1ps2=0.0, ki_cross_1pm2s=0.0, slip=False,
                                 v_max_mps=0.0)
    ref = [0.1, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    nu = [1.0, 1.0]
    plain = slipd.kinematic_step(ref, [0, 0, 0], nu, 2.0, 4.0, 4.0, TRACK)
    # All terms off: the paper's Eq. 10-12 exactly.
    off = _core.KinematicCompensator(core_params(base)).step(
        ref, [0, 0, 0], nu, 2.0, 4.0, 4.0, TRACK, 0.03, 0.03, False, False, 1e-3, False)
    np.testing.assert_array_equal(off["nu_c"], plain["nu_c"])
    # Velocity limit: v_c = 1 + 2 * 0.1 = 1.2 is cut to 1.0 * 1.1 with no derivative.
    lim = _core.KinematicCompensator(core_params(
        RefCompensationParams(ki_along_1ps2=0.0, ki_cross_1pm2s=0.0, slip=False)))
    out = lim.step(ref, [0, 0, 0], nu, 2.0, 4.0, 4.0, TRACK, 0, 0, False, False, 1e-3, False)
    assert out["v_c"] == pytest.approx(1.1) and out["dv_c"] == 0.0 and lim.state.v_limited
    # Slip: a steady 3 % slip converges to nu_c / 0.97 (tau 0.25 s: 5 s is 20 tau).
    sc = _core.KinematicCompensator(core_params(
        RefCompensationParams(ki_along_1ps2=0.0, ki_cross_1pm2s=0.0, v_max_mps=0.0)))
    for _ in range(5000):
        out = sc.step(ref, [0, 0, 0], nu, 2.0, 4.0, 4.0, TRACK, 0.03, 0.03, False, False,
                      1e-3, False)
    np.testing.assert_allclose(out["nu_c"], plain["nu_c"] / 0.97, rtol=1e-4)
    # ... held while the wheel slides, and clamped to slip_max.
    before = sc.state.slip_l
    sc.step(ref, [0, 0, 0], nu, 2.0, 4.0, 4.0, TRACK, 0.4, 0.4, True, False, 1e-3, False)
    assert sc.state.slip_l == before and sc.state.slip_r > before
    # Integral: z_x grows by x_e dt, and not while held (anti-windup).
    it = _core.KinematicCompensator(core_params(
        RefCompensationParams(slip=False, v_max_mps=0.0)))
    it.step(ref, [0, 0, 0], nu, 2.0, 4.0, 4.0, TRACK, 0, 0, False, False, 1e-3, False)
    assert it.state.z_along_ms == pytest.approx(1e-4)
    it.step(ref, [0, 0, 0], nu, 2.0, 4.0, 4.0, TRACK, 0, 0, False, False, 1e-3, True)
    assert it.state.z_along_ms == pytest.approx(1e-4)


def test_cycle_with_compensation_off_is_the_paper_law():
    sc = scenarios.build("floor-a")
    a = simulation.run_cycle(sc, "nn", governor=False)
    b = simulation.run_cycle(sc, "nn", governor=False,
                             compensation=simulation.compensation_for(sc, enabled=False))
    np.testing.assert_array_equal(a.history["tau"], b.history["tau"])


def test_config_section_is_validated_and_reaches_the_core():
    cfg = config.from_dict({"compensation": {"enabled": True, "slip_max": 0.08},
                            "limits": {"v_max_mps": 0.8}})
    p = cfg.compensation_params()
    assert p.enabled and p.slip_max == 0.08 and p.v_max_mps == 0.8
    assert config.from_dict({"compensation": {"velocity_limit": False}}
                            ).compensation_params().v_max_mps == 0.0
    assert not config.from_dict({}).compensation_params().enabled  # opt-in
    for doc, words in (({"slip_max": 0.9}, ["compensation.slip_max", "0.9", "[0, 0.5]"]),
                       ({"ki_along_1ps2": -1}, ["compensation.ki_along_1ps2", "-1"]),
                       ({"slip_filter_tau_s": 0}, ["compensation.slip_filter_tau_s", "(0, 100]"]),
                       ({"enabled": "yes"}, ["compensation.enabled", "true or false"]),
                       ({"gain": 1}, ["compensation.gain", "unknown key"])):
        with pytest.raises(config.ConfigError) as exc:
            config.from_dict({"compensation": doc})
        for w in words:
            assert w in str(exc.value)


def test_core_refuses_bad_params_naming_them():
    p = _core.CompensationParams()
    p.v_margin = 2.0
    with pytest.raises(ValueError, match="v_margin"):
        _core.validate_compensation_params(p)
    cp = _core.CycleParams()
    cp.compensation.slip_max = -0.1
    assert cp.compensation.slip_max == -0.1   # a reference to the nested struct
    sc = scenarios.build("floor-a")
    with pytest.raises(ValueError, match="slip_max"):
        simulation.make_cycle(sc, simulation.make_controller("nn", sc),
                              simulation.estimator_params_for(sc), cp.compensation)


def test_check_config_reports_and_refuses_the_section(tmp_path, capsys):
    from slipd.cli import main

    good = tmp_path / "good.toml"
    good.write_text('[can]\ninterface = "virtual"\nchannel = "x"\n'
                    "[compensation]\nenabled = true\n")
    assert main(["check-config", str(good)]) == 0
    assert "compensation: on (integral gains 1 along, 2 cross; |v_c| <= 1.1 m/s; slip on)" \
        in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text("[compensation]\nv_margin = 3\n")
    assert main(["check-config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "compensation.v_margin" in err and "3" in err and "[0, 1]" in err
