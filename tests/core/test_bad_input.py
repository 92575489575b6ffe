"""Bad input gets a clear one-line ValueError and changes nothing."""

import numpy as np
import pytest

import slipd
from slipd import rbf, scenarios

REF = [0.1, 0.0, 0.0, 1.0, 0.0, 0.5, 0.0]


@pytest.fixture
def ctrl():
    lay = rbf.grid_layout(rbf.InputScale(), levels=2)
    c = slipd.Controller("nn", scenarios.paper_robot(), slipd.Gains(), lay.centres, lay.widths,
                         lay.input_scale)
    for _ in range(50):  # some learned state to protect
        c.step([0, 0, 0], [0.5, 0.5], REF, 1e-3)
    return c


def snapshot(c):
    return c.get_weights().copy(), np.array(c.integral_error), c.gains.kv.copy()


def assert_unchanged(c, before):
    w, e, kv = before
    np.testing.assert_array_equal(c.get_weights(), w)
    np.testing.assert_array_equal(c.integral_error, e)
    np.testing.assert_array_equal(c.gains.kv, kv)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", ["pose", "nu", "ref"])
def test_non_finite_inputs_are_refused(ctrl, bad, where):
    args = {"pose": [0.0, 0.0, 0.0], "nu": [0.5, 0.5], "ref": list(REF)}
    args[where][1] = bad
    before = snapshot(ctrl)
    with pytest.raises(ValueError, match="NaN or infinite") as exc:
        ctrl.step(args["pose"], args["nu"], args["ref"], 1e-3)
    assert "\n" not in str(exc.value)
    assert_unchanged(ctrl, before)


def test_non_finite_wheel_step_is_refused(ctrl):
    before = snapshot(ctrl)
    with pytest.raises(ValueError, match="measurement"):
        ctrl.step_wheel([np.nan, 0], [0, 0], [0, 0], 1e-3)
    with pytest.raises(ValueError, match="reference"):
        ctrl.step_wheel([0, 0], [0, np.inf], [0, 0], 1e-3)
    assert_unchanged(ctrl, before)


@pytest.mark.parametrize("dt", [0.0, -1e-3, np.nan, np.inf])
def test_bad_dt_is_refused(ctrl, dt):
    before = snapshot(ctrl)
    with pytest.raises(ValueError, match="dt"):
        ctrl.step([0, 0, 0], [0.5, 0.5], REF, dt)
    assert_unchanged(ctrl, before)


@pytest.mark.parametrize("pose,nu,ref,msg", [
    ([0, 0], [0.5, 0.5], REF, r"pose must have shape \(3,\)"),
    ([0, 0, 0], [0.5, 0.5, 0.5], REF, r"nu must have shape \(2,\)"),
    ([0, 0, 0], [0.5, 0.5], REF[:6], r"ref must have shape \(7,\)"),
    ([[0, 0, 0]], [0.5, 0.5], REF, r"pose must have shape \(3,\), got \(1, 3\)"),
    ("abc", [0.5, 0.5], REF, "pose must be an array of numbers"),
])
def test_wrong_shapes_are_refused(ctrl, pose, nu, ref, msg):
    before = snapshot(ctrl)
    with pytest.raises(ValueError, match=msg):
        ctrl.step(pose, nu, ref, 1e-3)
    assert_unchanged(ctrl, before)


@pytest.mark.parametrize("name,value,msg", [
    ("k1", np.nan, "k1"), ("k2", -1.0, "k2"), ("k3", 0.0, "k3"), ("kv", [50, 0], "kv"),
    ("tau_max", np.inf, "tau_max"), ("e_max", -0.1, "e_max"), ("ks", -1.0, "ks"),
    ("phi", np.nan, "phi"), ("adapt_gain", -5.0, "adapt_gain"), ("kappa", -0.1, "kappa"),
    ("w_max", 1e9, "w_max"), ("r0", -1e-3, "r0"),
])
def test_invalid_gains_name_the_gain_and_keep_the_old_ones(ctrl, name, value, msg):
    g = ctrl.gains
    if name == "kv":
        g.kv = np.array(value, float)
    else:
        setattr(g, name, value)
    before = snapshot(ctrl)
    old = slipd.gains.gains_to_dict(ctrl.gains)
    with pytest.raises(ValueError, match=f"invalid gain {msg}"):
        ctrl.set_gains(g)
    assert slipd.gains.gains_to_dict(ctrl.gains) == old
    assert_unchanged(ctrl, before)


@pytest.mark.parametrize("lam,msg", [
    ([[1.0, 0.5], [0.0, 1.0]], "symmetric"),
    ([[1.0, 2.0], [2.0, 1.0]], "positive definite"),
    ([[-1.0, 0.0], [0.0, 1.0]], "positive definite"),
])
def test_lambda_must_be_symmetric_positive_definite(ctrl, lam, msg):
    g = ctrl.gains
    g.lambda_ = np.array(lam)
    with pytest.raises(ValueError, match=msg):
        ctrl.set_gains(g)


def test_valid_gains_take_effect_at_the_next_step(ctrl):
    g = ctrl.gains
    g.kv = np.array([80.0, 80.0])
    ctrl.set_gains(g)
    np.testing.assert_array_equal(ctrl.gains.kv, [80.0, 80.0])


def test_constructor_refuses_bad_layouts_and_kinds():
    lay = rbf.grid_layout(rbf.InputScale(), levels=2)
    robot = scenarios.paper_robot()
    with pytest.raises(ValueError, match="unknown controller 'fuzzy'"):
        slipd.Controller("fuzzy", robot, slipd.Gains(), lay.centres, lay.widths, lay.input_scale)
    with pytest.raises(ValueError, match=r"centres must have shape \(N, 8\)"):
        slipd.Controller("nn", robot, slipd.Gains(), lay.centres[:, :5], lay.widths,
                         lay.input_scale)
    with pytest.raises(ValueError, match="widths"):
        slipd.Controller("nn", robot, slipd.Gains(), lay.centres, -lay.widths, lay.input_scale)
    with pytest.raises(ValueError, match="n_nodes"):
        slipd.Controller("nn", robot, slipd.Gains(), np.zeros((0, 8)), [], lay.input_scale)
    with pytest.raises(ValueError, match="at most 128"):
        slipd.Controller("nn", robot, slipd.Gains(), np.zeros((129, 8)), np.ones(129),
                         lay.input_scale)
    bad_robot = scenarios.paper_robot()
    bad_robot.track_m = 0.0
    with pytest.raises(ValueError, match="track_m"):
        slipd.Controller("pd", bad_robot, slipd.Gains(), np.zeros((0, 8)), [], lay.input_scale)


def test_weights_with_wrong_shape_or_nan_are_refused(ctrl):
    before = snapshot(ctrl)
    with pytest.raises(ValueError, match=r"shape \(16, 2\)"):
        ctrl.set_weights(np.zeros((15, 2)))
    with pytest.raises(ValueError, match="NaN"):
        ctrl.set_weights(np.full((16, 2), np.nan))
    assert_unchanged(ctrl, before)


def test_plant_and_simulator_refuse_bad_input():
    sc = scenarios.build("floor-a")
    plant = sc.make_plant()
    with pytest.raises(ValueError, match="tau contains NaN"):
        plant.step([np.nan, 0.0], 1e-3)
    with pytest.raises(ValueError, match="dt"):
        plant.step([0.0, 0.0], 0.0)
    ref = sc.reference.copy()
    ref[10, 3] = np.nan
    c = slipd.Controller("pd", sc.robot, sc.gains, np.zeros((0, 8)), [], sc.layout.input_scale)
    with pytest.raises(ValueError, match="ref contains NaN"):
        slipd.simulate(c, plant, slipd.SensorModel(sc.sensors), "pose", ref, 1e-3)
    with pytest.raises(ValueError, match=r"ref must have shape \(N, 4\)"):
        slipd.simulate(c, plant, slipd.SensorModel(sc.sensors), "wheel", ref, 1e-3)


def test_torque_never_nan_under_extreme_but_finite_input(ctrl):
    out = ctrl.step([1e6, -1e6, 1e3], [1e4, -1e4], [0, 0, 0, 1e3, -1e3, 1e5, 1e5], 1e-3)
    assert np.all(np.isfinite(out.tau))
    assert np.all(np.abs(out.tau) <= ctrl.gains.tau_max)
