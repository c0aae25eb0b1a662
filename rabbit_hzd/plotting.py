"""Matplotlib figures: stick-figure strips, tracking error and torques."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .model import RabbitModel

__all__ = ["stick_figure", "plot_stick_strip", "plot_tracking_and_torques"]


def stick_figure(ax, model: RabbitModel, x: np.ndarray, color="C0", alpha: float = 1.0,
                 lw: float = 2.0) -> None:
    """Draw RABBIT at state ``x`` (world frame) on ``ax``.

    Stance leg solid, swing leg dashed, torso thicker.
    """
    pts = model.points(np.asarray(x, float)[:7])
    hip, head, k1, f1, k2, f2 = pts.T
    ax.plot([hip[0], head[0]], [hip[1], head[1]], color=color, lw=lw * 1.6, alpha=alpha,
            solid_capstyle="round")
    ax.plot([hip[0], k1[0], f1[0]], [hip[1], k1[1], f1[1]], color=color, lw=lw, alpha=alpha)
    ax.plot([hip[0], k2[0], f2[0]], [hip[1], k2[1], f2[1]], color=color, lw=lw, alpha=alpha,
            ls="--")


def plot_stick_strip(model: RabbitModel, xs: Sequence[np.ndarray], path=None, title: str = "",
                     ax=None):
    """Overlay stick figures of the states ``xs`` (fading from light to dark).

    Returns the matplotlib Figure; saves a PNG when ``path`` is given.
    """
    import matplotlib.pyplot as plt

    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(8, 4))
    else:
        fig = ax.figure
    n = len(xs)
    for i, x in enumerate(xs):
        stick_figure(ax, model, x, color=plt.cm.viridis(i / max(n - 1, 1)),
                     alpha=0.35 + 0.65 * i / max(n - 1, 1))
    lo = min(model.points(np.asarray(x)[:7])[0].min() for x in xs) - 0.2
    hi = max(model.points(np.asarray(x)[:7])[0].max() for x in xs) + 0.2
    ax.plot([lo, hi], [0, 0], color="k", lw=1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title)
    if own:
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=120)
    return fig


def plot_tracking_and_torques(runs: dict, path=None, max_steps: int | None = None):
    """Figure in the style of the paper's Figs. 2-3: ||y|| over time and the four torques.

    Parameters
    ----------
    runs : dict
        ``label -> (t, y_norm, u, impact_times)`` arrays.
    path : path-like, optional
        Save the figure as PNG.
    """
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(5, 1, figsize=(8, 10), sharex=True)
    names = ["u1 stance hip", "u2 swing hip", "u3 stance knee", "u4 swing knee"]
    for k, (label, (t, ynorm, u, impacts)) in enumerate(runs.items()):
        c = f"C{k}"
        axes[0].semilogy(t, np.maximum(ynorm, 1e-12), color=c, label=label, lw=1)
        for j in range(4):
            axes[j + 1].plot(t, u[:, j], color=c, lw=1)
    axes[0].set_ylabel("||y|| [rad]")
    axes[0].legend(loc="upper right", fontsize=8)
    for j in range(4):
        axes[j + 1].set_ylabel(f"{names[j]}\n[N m]", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
