"""Figures like the paper's Fig. 3 from a simulated or recorded run.
matplotlib is an optional extra: `pip install 'slipd[plot]'`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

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


def plot_demo(results: Mapping[str, Sequence[Any]], path: str,
              ice_x_m: tuple[float, float], goals_m: Mapping[str, float]) -> None:
    """The demo's figure (slipd.demo): for the icy strip, the true position
    error against time and against position with the ice shaded, and wheel
    slip against position; for the rush on ice, position against time and
    speed against position, governor off and on, with the goal marked.
    Every error is the true one (ground truth against the loop's
    reference)."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 2, figsize=(12, 11))
    strip = list(results.get("ice-strip", ()))
    rush = list(results.get("ice-rush", ()))
    styles = ("-", "--", ":", "-.")

    def ice(ax: Any) -> None:
        ax.axvspan(*ice_x_m, color="tab:cyan", alpha=0.18, label="ice")

    for i, run in enumerate(strip):
        tr = run.trace
        err = np.hypot(tr["x_m"] - tr["ref_x_m"], tr["y_m"] - tr["ref_y_m"]) * 1e3
        ls = styles[i % len(styles)]
        axes[0, 0].plot(tr["t_s"], err, ls, lw=1, label=run.label)
        axes[0, 1].plot(tr["x_m"], err, ls, lw=1, label=run.label)
        axes[1, 0].plot(tr["x_m"], tr["slip_l"], ls, lw=1, label=f"{run.label} left")
        axes[1, 0].plot(tr["x_m"], tr["slip_r"], ls, lw=1, label=f"{run.label} right")
        axes[1, 1].plot(tr["t_s"], tr["tau_l_nm"], ls, lw=0.8, label=f"{run.label} left")
    ice(axes[0, 1])
    ice(axes[1, 0])
    axes[0, 0].set(title="icy strip: true position error", xlabel="t [s]",
                   ylabel="|true - reference| [mm]")
    axes[0, 1].set(title="icy strip: true position error along the path", xlabel="x [m]",
                   ylabel="|true - reference| [mm]")
    axes[1, 0].set(title="icy strip: true wheel slip along the path", xlabel="x [m]",
                   ylabel="slip ratio [-]")
    axes[1, 1].set(title="icy strip: left wheel torque sent", xlabel="t [s]",
                   ylabel="torque [N m]")
    goal = goals_m.get("ice-rush")
    for i, run in enumerate(rush):
        tr = run.trace
        ls = styles[i % len(styles)]
        axes[2, 0].plot(tr["t_s"], tr["x_m"], ls, lw=1.2, label=f"{run.label}: true x")
        axes[2, 0].plot(tr["t_s"], tr["ref_x_m"], ls, lw=0.7, alpha=0.6,
                        label=f"{run.label}: reference x")
        axes[2, 1].plot(tr["x_m"], tr["v_mps"], ls, lw=1.2, label=run.label)
    if goal is not None:
        axes[2, 0].axhline(goal, color="k", lw=0.8, label="goal")
        axes[2, 1].axvline(goal, color="k", lw=0.8, label="goal")
    axes[2, 0].set(title="rush on ice (peak mu 0.05): position", xlabel="t [s]",
                   ylabel="x [m]")
    axes[2, 1].set(title="rush on ice: true speed along the path", xlabel="x [m]",
                   ylabel="v [m/s]")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle("slipd demo (lockstep HIL: daemon + virtual robot; errors are true ones)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def traction_map_colour_range(cells: Sequence[tuple[float, float, float, float]]
                              ) -> tuple[float, float]:
    """The colour scale of :func:`plot_traction_map`: the cells' own range of
    mu (a fixed 0-1.2 drew ice at 0.04 and at 0.09 in one colour), widened to
    at least 0.02 around a single value; (0, 1.2) without cells."""
    mus = [c[2] for c in cells]
    if not mus:
        return 0.0, 1.2
    lo, hi = min(mus), max(mus)
    if hi - lo < 0.02:
        mid = 0.5 * (lo + hi)
        lo, hi = max(0.0, mid - 0.01), mid + 0.01
    return lo, hi


def plot_traction_map(cells: Sequence[tuple[float, float, float, float]], cell_m: float,
                      path: str, title: str = "") -> None:
    """The traction map (slipd.traction_map): one square per remembered cell
    of ``cell_m`` [m], its colour the remembered peak mu, its opacity the
    confidence left (floors change, so memory fades). The colour scale spans
    the cells' own range, so that ice and a wet patch differ in colour."""
    plt = _pyplot()
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(8, 6))
    cmap = plt.get_cmap("viridis")
    lo, hi = traction_map_colour_range(cells)
    norm = Normalize(vmin=lo, vmax=hi)
    for x0, y0, mu, conf in cells:
        ax.add_patch(Rectangle((x0, y0), cell_m, cell_m, facecolor=cmap(norm(mu)),
                               alpha=max(0.15, conf), edgecolor="0.3", lw=0.3))
    if cells:
        xs = [c[0] for c in cells]
        ys = [c[1] for c in cells]
        ax.set_xlim(min(xs) - cell_m, max(xs) + 2 * cell_m)
        ax.set_ylim(min(ys) - cell_m, max(ys) + 2 * cell_m)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, label="remembered peak mu (opacity: confidence)")
    ax.grid(True, alpha=0.3)
    ax.set_title(title or f"traction map: {len(cells)} cells of {cell_m:g} m")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
