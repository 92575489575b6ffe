"""C++ core against the plain NumPy reference (tests/reference): the same
equations must give the same numbers, to 1e-9, on random states and along
whole runs (every kind, nn-residual too; see also the tighter 1e-12 check of
nn-residual below)."""

import numpy as np
import pytest
from reference.controller_ref import ReferenceController, RefGains, kinematic_step, rbf_activations

import slipd
from slipd import rbf, scenarios, simulation

TOL = 1e-9
KINDS = ("nn", "pd", "nn-norobust", "ct", "nn-residual")


def robot_dict(r):
    return {"mass_kg": r.mass_kg, "yaw_inertia_kg_m2": r.yaw_inertia_kg_m2,
            "wheel_radius_m": r.wheel_radius_m, "track_m": r.track_m,
            "wheel_inertia_kg_m2": r.wheel_inertia_kg_m2}


def ref_gains(g: slipd.Gains) -> RefGains:
    return RefGains(k1=g.k1, k2=g.k2, k3=g.k3, lambda_=np.array(g.lambda_), kv=np.array(g.kv),
                    ks=g.ks, phi=g.phi, adapt_gain=g.adapt_gain, kappa=g.kappa, w_max=g.w_max,
                    r0=g.r0, tau_max=g.tau_max, e_max=g.e_max,
                    coulomb_nominal_n=g.coulomb_nominal_n)


def layouts():
    scale = rbf.InputScale(0.02, 0.1, 1.0, 1.0)
    return {
        "grid2": rbf.grid_layout(scale, levels=2),
        "grid3": rbf.grid_layout(scale, levels=3),
        "random": rbf.random_layout(scale, 40, seed=3),
    }


def make_pair(kind, layout, gains, robot=None):
    robot = robot or scenarios.paper_robot(0.05)
    c = slipd.Controller(kind, robot, gains, layout.centres, layout.widths, layout.input_scale)
    r = ReferenceController(kind, robot_dict(robot), ref_gains(gains), layout.centres,
                            layout.widths, layout.input_scale)
    return c, r


def gain_variants():
    base = slipd.Gains()
    sgn = slipd.Gains()
    sgn.phi = 0.0
    tight = slipd.Gains()
    tight.tau_max = 1.5   # saturates often: freeze of integration and adaptation
    tight.w_max = 0.3     # projection active
    tight.r0 = 0.05       # dead zone active
    tight.lambda_ = np.array([[4.0, 0.5], [0.5, 3.0]])
    return {"default": base, "sgn": sgn, "tight": tight}


def compare(out, ref, keys=("tau", "tau_unsat", "r", "e", "de", "g_hat", "robust", "nu_c",
                            "dnu_c")):
    for k in keys:
        np.testing.assert_allclose(np.asarray(getattr(out, k)), ref[k], rtol=0, atol=TOL,
                                   err_msg=k)
    assert abs(out.weight_norm - ref["weight_norm"]) < TOL
    assert tuple(out.saturated) == ref["saturated"]
    assert out.adapted == ref["adapted"]


def test_kinematic_step_matches_reference_on_random_states():
    rng = np.random.default_rng(0)
    for _ in range(500):
        ref = rng.normal(size=7) * [2, 2, 3, 1, 1, 1, 1]
        pose = rng.normal(size=3) * [2, 2, 3]
        nu = rng.normal(size=2)
        k = rng.uniform(0.1, 5, size=3)
        a = slipd.kinematic_step(ref, pose, nu, *k, 0.412)
        b = kinematic_step(ref, pose, nu, *k, 0.412)
        for key in ("v_c", "w_c", "dv_c", "dw_c"):
            assert abs(a[key] - b[key]) < TOL, key
        for key in ("pose_error", "nu_c", "dnu_c"):
            np.testing.assert_allclose(a[key], b[key], rtol=0, atol=TOL)


def test_dv_c_is_the_analytic_derivative_along_the_error_dynamics():
    # Integrate the kinematics of an ideal robot driven at (v, w) and compare
    # finite differences of v_c, w_c with the analytic dv_c, dw_c (Eq. 11).
    k1, k2, k3, d = 2.0, 4.0, 4.0, 0.412
    dt = 1e-6
    x, y, th = 0.1, -0.05, 0.2
    v, w = 0.8, 0.3
    xr, yr, thr, vr, wr, dvr, dwr = 0.3, 0.1, 0.35, 1.0, 0.2, 0.4, 0.1
    nu = np.array([v - w * d / 2, v + w * d / 2])
    a = slipd.kinematic_step([xr, yr, thr, vr, wr, dvr, dwr], [x, y, th], nu, k1, k2, k3, d)
    # Advance robot and reference by dt (reference moves with its own v_r, w_r).
    x2, y2, th2 = x + v * np.cos(th) * dt, y + v * np.sin(th) * dt, th + w * dt
    xr2, yr2, thr2 = xr + vr * np.cos(thr) * dt, yr + vr * np.sin(thr) * dt, thr + wr * dt
    b = slipd.kinematic_step([xr2, yr2, thr2, vr + dvr * dt, wr + dwr * dt, dvr, dwr],
                             [x2, y2, th2], nu, k1, k2, k3, d)
    assert (b["v_c"] - a["v_c"]) / dt == pytest.approx(a["dv_c"], abs=1e-4)
    assert (b["w_c"] - a["w_c"]) / dt == pytest.approx(a["dw_c"], abs=1e-4)


@pytest.mark.parametrize("layout_name", ["grid2", "grid3", "random"])
def test_activations_match_reference(layout_name):
    lay = layouts()[layout_name]
    c = slipd.Controller("nn", scenarios.paper_robot(), slipd.Gains(), lay.centres, lay.widths,
                         lay.input_scale)
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = rng.normal(size=8) * 1.5
        np.testing.assert_allclose(c.activations(x), rbf_activations(lay.centres, lay.widths, x),
                                   rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("layout_name", ["grid2", "random"])
@pytest.mark.parametrize("gains_name", ["default", "sgn", "tight"])
def test_step_matches_reference_on_random_inputs(kind, layout_name, gains_name):
    c, r = make_pair(kind, layouts()[layout_name], gain_variants()[gains_name])
    rng = np.random.default_rng(hash((kind, layout_name, gains_name)) % 2**32)
    for i in range(300):
        pose = rng.normal(size=3) * [0.05, 0.05, 0.1]
        nu = rng.normal(size=2) * 0.5 + 0.5
        ref = np.array([0.0, 0.0, 0.0, 1.0, 0.1, 0.5, 0.2]) + rng.normal(size=7) * 0.1
        dt = 1e-3 if i % 7 else 2e-3
        if i % 3 == 0:
            out = c.step_wheel(nu, ref[3:5], ref[5:7], dt)
            exp = r.step_wheel(nu, ref[3:5], ref[5:7], dt)
        else:
            out = c.step(pose, nu, ref, dt)
            exp = r.step(pose, nu, ref, dt)
            np.testing.assert_allclose(out.pose_error, exp["pose_error"], rtol=0, atol=TOL)
        compare(out, exp)
    np.testing.assert_allclose(c.get_weights(), r.w, rtol=0, atol=TOL)
    np.testing.assert_allclose(c.integral_error, r.e, rtol=0, atol=TOL)


@pytest.mark.parametrize("kind", ["nn", "nn-residual"])
@pytest.mark.parametrize("name", ["floor-a", "ice-patch", "payload"])
def test_whole_run_matches_reference(name, kind):
    """Replay a closed-loop run's measurements through both controllers."""
    sc = scenarios.build(name)
    res = simulation.run(sc, kind)
    h = res.history
    c, r = make_pair(kind, sc.layout, sc.gains, sc.robot)
    worst = 0.0
    for k in range(0, h["t"].shape[0]):
        pose, nu, ref = h["pose_meas"][k], h["nu_meas"][k], sc.reference[k]
        out = c.step(pose, nu, ref, sc.dt_s)
        exp = r.step(pose, nu, ref, sc.dt_s)
        worst = max(worst, float(np.max(np.abs(np.asarray(out.tau) - exp["tau"]))))
        # And the simulator's own controller saw the same torques.
        assert np.max(np.abs(np.asarray(out.tau) - h["tau"][k])) < TOL
    assert worst < TOL
    np.testing.assert_allclose(c.get_weights(), r.w, rtol=0, atol=TOL)


@pytest.mark.parametrize("kind", ["nn", "nn-residual"])
def test_paper_run_matches_reference_in_wheel_mode(kind):
    sc = scenarios.build("paper")
    sc.reference = sc.reference[:10000]
    h = simulation.run(sc, kind).history
    c, r = make_pair(kind, sc.layout, sc.gains, sc.robot)
    for k in range(h["t"].shape[0]):
        nu, q = h["nu_meas"][k], sc.reference[k]
        out = c.step_wheel(nu, q[:2], q[2:], sc.dt_s)
        exp = r.step_wheel(nu, q[:2], q[2:], sc.dt_s)
        assert np.max(np.abs(np.asarray(out.tau) - exp["tau"])) < TOL
        assert np.max(np.abs(np.asarray(out.tau) - h["tau"][k])) < TOL


@pytest.mark.parametrize("layout_name", ["grid2", "random"])
@pytest.mark.parametrize("gains_name", ["default", "tight"])
def test_nn_residual_matches_reference_to_1e12(layout_name, gains_name):
    """nn-residual = ct's nominal model + the paper's network on the residual:
    the core and tests/reference/controller_ref.py agree to ~1e-12."""
    c, r = make_pair("nn-residual", layouts()[layout_name], gain_variants()[gains_name],
                     scenarios.paper_robot(0.05))
    rng = np.random.default_rng(4)
    for _ in range(1000):
        pose = rng.normal(size=3) * [0.05, 0.05, 0.1]
        nu = rng.normal(size=2) * 0.5 + 0.5
        ref = np.array([0.0, 0.0, 0.0, 1.0, 0.1, 0.5, 0.2]) + rng.normal(size=7) * 0.1
        out = c.step(pose, nu, ref, 1e-3)
        exp = r.step(pose, nu, ref, 1e-3)
        for k in ("tau", "g_hat", "r", "e"):
            np.testing.assert_allclose(np.asarray(getattr(out, k)), exp[k], rtol=0, atol=1e-12,
                                       err_msg=k)
    np.testing.assert_allclose(c.get_weights(), r.w, rtol=0, atol=1e-12)


def test_nn_residual_is_ct_plus_the_network():
    """With the weights at zero and no adaptation, nn-residual's torque is
    ct's plus the sliding term; the paper's nn is untouched (its own tests
    above stay exact)."""
    lay = layouts()["grid2"]
    g = slipd.Gains()
    g.adapt_gain = 0.0
    res, ct = (slipd.Controller(k, scenarios.paper_robot(0.05), g, lay.centres, lay.widths,
                                lay.input_scale) for k in ("nn-residual", "ct"))
    for i in range(50):
        nu = [0.6 - 0.001 * i, 0.49]   # errors small: no torque saturates
        a = res.step_wheel(nu, [0.6, 0.5], [0.3, 0.2], 1e-3)
        b = ct.step_wheel(nu, [0.6, 0.5], [0.3, 0.2], 1e-3)
        assert not any(a.saturated) and not any(b.saturated)
        np.testing.assert_allclose(np.asarray(a.tau) - np.asarray(a.robust), b.tau, atol=1e-12)
        np.testing.assert_allclose(a.g_hat, b.g_hat, atol=1e-12)
