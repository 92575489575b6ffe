"""With kappa = 0, Phi = 0, r_0 = 0 and no projection the controller is
exactly the paper's law (Eq. 18-20): tau = W^T phi + Kv r + k_s sgn(r),
dW/dt = F phi r^T. Checked against the law written out here by hand."""

import numpy as np

import slipd
from slipd import rbf, scenarios


def test_paper_special_case_is_the_paper_law():
    g = slipd.Gains()
    g.kappa, g.phi, g.r0, g.w_max = 0.0, 0.0, 0.0, 0.0
    g.tau_max = 1e6  # never saturates: the paper has no torque limit
    lay = rbf.grid_layout(rbf.InputScale(0.01, 0.01, 0.1, 0.1), levels=3)
    c = slipd.Controller("nn", scenarios.paper_robot(), g, lay.centres, lay.widths,
                         lay.input_scale)
    lam, kv, ks, F = np.array(g.lambda_), np.array(g.kv), g.ks, g.adapt_gain
    W = np.zeros((lay.n_nodes, 2))
    e = np.zeros(2)
    dt = 1e-3
    for k in range(3000):
        t = k * dt
        nu_c = np.array([0.1 * np.sin(t), 0.1 * np.sin(t)])
        dnu_c = np.array([0.1 * np.cos(t), 0.1 * np.cos(t)])
        nu = nu_c * 0.97 + 0.001 * np.sin(7 * t)
        de = nu_c - nu                                   # Eq. 13
        r = de + lam @ e                                 # Eq. 14
        x = np.concatenate([e, de, nu_c, dnu_c]) / lay.input_scale
        phi = np.exp(-np.sum((lay.centres - x) ** 2, axis=1) / lay.widths**2)  # Eq. 17
        tau = W.T @ phi + kv * r + ks * np.sign(r)       # Eq. 18-19
        W = W + dt * F * np.outer(phi, r)                # Eq. 20
        e = e + dt * de
        out = c.step_wheel(nu, nu_c, dnu_c, dt)
        np.testing.assert_allclose(out.tau, tau, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c.get_weights(), W, rtol=0, atol=1e-9)
    assert np.linalg.norm(W) > 0.01  # it did learn


def test_modifications_bound_the_weights_under_noise():
    """Pure noise in the error: the plain law drifts, e-modification plus
    projection keeps ||W|| bounded (the reason for the modifications)."""
    lay = rbf.grid_layout(rbf.InputScale(0.01, 0.01, 0.1, 0.1), levels=2)
    plain = slipd.Gains()
    plain.kappa, plain.phi, plain.r0, plain.w_max = 0.0, 0.0, 0.0, 0.0
    plain.tau_max = 1e6
    robust = slipd.Gains()
    robust.kappa, robust.w_max, robust.tau_max = 0.5, 5.0, 1e6
    rng = np.random.default_rng(0)
    noise = rng.normal(size=(20000, 2)) * 0.02 + 0.01   # biased noise: drift-prone
    norms = {}
    for name, g in (("plain", plain), ("modified", robust)):
        c = slipd.Controller("nn", scenarios.paper_robot(), g, lay.centres, lay.widths,
                             lay.input_scale)
        for n in noise:
            out = c.step_wheel(np.zeros(2) - n, np.zeros(2), np.zeros(2), 1e-3)
        norms[name] = out.weight_norm
    assert norms["modified"] <= 5.0 + 1e-9
    assert norms["plain"] > 2 * norms["modified"]
