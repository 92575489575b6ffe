"""Closed-loop tracking: the adaptive law against the baselines."""

import numpy as np
import pytest

from slipd import scenarios, simulation


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name in ("paper", "floor-a", "floor-c", "ice-patch"):
        sc = scenarios.build(name)
        out[name] = {k: simulation.run(sc, k).metrics for k in scenarios.CONTROLLERS}
    return out


def test_paper_nn_beats_pd_on_wheel_speed_error(runs):
    m = runs["paper"]
    assert m["nn"]["rms_wheel_speed_error"] < 0.5 * m["pd"]["rms_wheel_speed_error"]
    assert m["nn"]["max_wheel_speed_error"] < m["pd"]["max_wheel_speed_error"]


@pytest.mark.parametrize("name", ["floor-c", "ice-patch"])
def test_nn_keeps_position_error_below_pd(runs, name):
    m = runs[name]
    assert m["nn"]["rms_position_error"] < m["pd"]["rms_position_error"]
    assert m["nn"]["max_position_error"] < m["pd"]["max_position_error"]


@pytest.mark.parametrize("name", ["floor-a", "floor-c", "ice-patch"])
def test_every_controller_reaches_the_goal_on_feasible_references(runs, name):
    for kind, m in runs[name].items():
        assert m["final_position_error"] < 0.01, kind
        assert m["max_position_error"] < 0.02, kind


def test_only_network_controllers_learn(runs):
    for name, by_kind in runs.items():
        assert by_kind["nn"]["final_weight_norm"] > 0, name
        assert by_kind["pd"]["final_weight_norm"] == 0, name
        assert by_kind["ct"]["final_weight_norm"] == 0, name


def test_metrics_are_finite(runs):
    for by_kind in runs.values():
        for m in by_kind.values():
            assert all(np.isfinite(v) for v in m.values())


def test_simulation_is_reproducible():
    sc = scenarios.build("ice-patch")
    a = simulation.run(sc, "nn").history["tau"]
    b = simulation.run(scenarios.build("ice-patch"), "nn").history["tau"]
    np.testing.assert_array_equal(a, b)


def test_unknown_function_is_learned_on_the_paper_scenario():
    """Late in the run g_hat follows the plant's true unknown function."""
    h = simulation.run(scenarios.build("paper"), "nn").history
    late = h["t"] > 40
    err = h["g_hat"][late] - h["g_true"][late]
    amplitude = np.max(np.abs(h["g_true"][late]))
    assert np.sqrt(np.mean(err**2)) < 0.1 * amplitude
