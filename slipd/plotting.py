"""Figures like the paper's Fig. 3 from a simulated or recorded run.
matplotlib is an optional extra: `pip install 'slipd[plot]'`."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

INSTALL_HINT = "plotting needs matplotlib: pip install 'slipd[plot]' (or pip install matplotlib)"


class PlotUnavailable(RuntimeError):
    pass


def _pyplot():  # noqa: ANN202 - matplotlib is optional, so no type for it here
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise PlotUnavailable(INSTALL_HINT) from None
    return plt


def plot_runs(runs: Mapping[str, Mapping[str, np.ndarray]], path: str, title: str = "",
              g_true_label: str = "true g", position_label: str = "position error") -> None:
    """Four panels per the paper's Fig. 3: wheel-speed tracking, torques, the
    network's output against the true unknown function, pose errors.
    `runs` maps a label (controller name) to a history dict. A recording from
    a robot has no true unknown function or true pose: the labels say what
    stands in for them."""
    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(10, 12), sharex=True)
    for i, (label, h) in enumerate(runs.items()):
        t = h["t"]
        style = "-" if i == 0 else "--"
        if i == 0:
            axes[0].plot(t, h["nu_c"][:, 0], "k:", lw=1.5, label="nu_c left (ref)")
            axes[0].plot(t, h["nu_c"][:, 1], "0.5", ls=":", lw=1.5, label="nu_c right (ref)")
        axes[0].plot(t, h["nu"][:, 0], style, lw=1, label=f"{label} left")
        axes[0].plot(t, h["nu"][:, 1], style, lw=1, label=f"{label} right")
        axes[1].plot(t, h["tau"][:, 0], style, lw=0.8, label=f"{label} left")
        axes[1].plot(t, h["tau"][:, 1], style, lw=0.8, label=f"{label} right")
        # A governed run (slipd.simulation.run_cycle) has g_hat but no true g;
        # a recording may have neither.
        g_hat = h.get("g_hat")
        if g_hat is not None and np.any(g_hat):
            axes[2].plot(t, g_hat[:, 0], style, lw=1, label=f"{label} g_hat left")
        g_true = h.get("g_true")
        if i == 0 and g_true is not None:
            axes[2].plot(t, g_true[:, 0], "k", lw=0.6, alpha=0.6, label=f"{g_true_label} left")
        pos_err = np.hypot(h["pose"][:, 0] - h["ref_pose"][:, 0],
                           h["pose"][:, 1] - h["ref_pose"][:, 1])
        axes[3].plot(t, pos_err, style, lw=1, label=f"{label} |{position_label}|")
    axes[0].set_ylabel("wheel rim speed [m/s]")
    axes[1].set_ylabel("torque [N m]")
    axes[2].set_ylabel("unknown function [N m]")
    axes[3].set_ylabel("position error [m]")
    axes[3].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=2)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
