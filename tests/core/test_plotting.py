"""plot_runs on every kind of history, with a stand-in for matplotlib (the
figure's content is matplotlib's business; which keys it reads is ours)."""

from unittest import mock

import numpy as np

from slipd import governed, plotting, scenarios, simulation


def _plot(runs):
    plt = mock.MagicMock()
    axes = [mock.MagicMock() for _ in range(4)]
    plt.subplots.return_value = (mock.MagicMock(), axes)
    with mock.patch.object(plotting, "_pyplot", return_value=plt):
        plotting.plot_runs(runs, "unused.png", title="t")
    return axes


def test_governed_run_plots_without_a_true_g():
    # `slipd sim --governor on --plot` used to fail with KeyError 'g_hat'.
    h = governed.run(scenarios.build("floor-c-rush"), "nn", governor=True,
                     duration_s=1.0).history
    assert "g_true" not in h and np.any(h["g_hat"])
    axes = _plot({"nn+governor": h})
    assert axes[2].plot.call_count == 1   # g_hat only


def test_plain_run_plots_g_hat_and_true_g():
    h = simulation.run(scenarios.build("paper"), "nn").history
    axes = _plot({"nn": h})
    assert axes[2].plot.call_count == 2


def test_history_without_either_plots_the_rest():
    h = simulation.run(scenarios.build("paper"), "pd").history
    h = {k: v for k, v in h.items() if k not in ("g_hat", "g_true")}
    axes = _plot({"pd": h})
    assert axes[2].plot.call_count == 0 and axes[0].plot.call_count == 4
