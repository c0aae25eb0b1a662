"""Matplotlib figures of one gait or one walking run (the core's own outputs).

* :func:`plot_tracking` — the paper's Figs. 2-4 layout: ||y|| over the first steps (and
  optionally over the whole run) and the four joint torques over the first steps, with
  the step boundaries and the falls marked.
* :func:`plot_stick_strip` — overlaid stick figures of RABBIT (:func:`stick_figure`).
* :func:`plot_gait` — one gait: virtual constraints, phase portrait, stick figures.

Figures that compare experiments (Poincare eigenvalues, phase portraits of several orbits,
sweep heat maps) and animations are the applications' (:mod:`rabbit_lab.plots`).

Matplotlib is imported inside the functions (no import-time work); the figures use
the model card's conventions: stance leg solid, swing leg dashed, torso thick.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .files import save_figure
from .gait import Gait
from .kinematics import stance_leg_angle, stance_leg_rate
from .model import RabbitModel

__all__ = ["Trace", "stick_figure", "plot_stick_strip", "plot_tracking", "TORQUE_NAMES", "STICK_LEGEND",
           "plot_gait", "LEG_COLOURS"]

TORQUE_NAMES = ("u1 stance hip", "u2 swing hip", "u3 stance knee", "u4 swing knee")
"""Labels of the four joint torques (model card order)."""

STICK_LEGEND = ("solid: stance leg, dashed: swing leg, thick: torso; "
                "colour: the physical leg (it alternates as stance leg at each impact)")
"""What the stick figure's line styles and colours mean (used as caption / legend text)."""

LEG_COLOURS = ("C0", "C3")
"""Colours of the two physical legs (they alternate as stance leg at each impact)."""
_FALL_FLOOR = 1e-8  # ||y|| is drawn on a log axis: values below this are drawn at it


@dataclass(frozen=True)
class Trace:
    """One run as drawn by :func:`plot_tracking`."""

    label: str
    """Legend label."""
    t: np.ndarray
    """Sample times (N) [s]."""
    y_norm: np.ndarray
    """Tracking error ||y|| at each sample (N) [rad]."""
    u: np.ndarray
    """Torques that reached the plant (N x 4) [N m]."""
    impact_times: np.ndarray
    """Times of the impacts (K) [s]."""
    stop_reason: str = ""
    """Why the run stopped (e.g. 'max_steps', 'friction_cone')."""
    fell: bool = False
    """Whether the run ended in a fall (marked with a cross where it stopped)."""
    style: dict = field(default_factory=dict)
    """Matplotlib line keywords (color, ls, lw, ...)."""

    @classmethod
    def from_report(cls, report: Any, label: str, **style: Any) -> Trace:
        """The trace of a :class:`rabbit_hzd.walking.WalkReport` (label gets the outcome appended)."""
        r = report.result
        outcome = f"{r.steps_completed} steps" + (f", fell: {r.stop_reason}" if r.fell else "")
        return cls(label=f"{label} ({outcome})", t=r.t, y_norm=report.y_norm, u=r.u,
                   impact_times=r.impact_times, stop_reason=r.stop_reason, fell=r.fell, style=style)

    @property
    def steps(self) -> int:
        """Number of impacts in the trace."""
        return len(self.impact_times)

    def end_of_step(self, n: int) -> float:
        """Time of the n-th impact, or the end of the trace if it has fewer [s]."""
        return float(self.impact_times[n - 1]) if self.steps >= n else float(self.t[-1])


def _as_traces(runs: Mapping[str, Any] | Sequence[Trace]) -> list[Trace]:
    if isinstance(runs, Mapping):
        out = []
        for label, v in runs.items():
            if isinstance(v, Trace):
                out.append(v)
            elif hasattr(v, "result") and hasattr(v, "y_norm"):
                out.append(Trace.from_report(v, label))
            else:
                t, ynorm, u, impacts = v
                out.append(Trace(label=label, t=np.asarray(t), y_norm=np.asarray(ynorm),
                                 u=np.asarray(u), impact_times=np.asarray(impacts)))
        return out
    return list(runs)


def _coincide(a: Trace, b: Trace, rtol: float = 1e-6) -> bool:
    """Same samples and the same ||y|| to ``rtol`` (e.g. the oracle and the nominal model)."""
    return (a.t.shape == b.t.shape and np.allclose(a.t, b.t)
            and np.allclose(a.y_norm, b.y_norm, rtol=rtol, atol=1e-12))


def stick_figure(ax, model: RabbitModel, x: np.ndarray, color="C0", opacity: float = 1.0,
                 lw: float = 2.0, swing_color=None) -> list:
    """Draw RABBIT at state ``x`` (world frame) on ``ax``; returns the three Line2D artists.

    Stance leg solid, swing leg dashed (in ``swing_color`` when given), torso thicker,
    ``opacity`` in [0, 1].
    """
    pts = model.points(np.asarray(x, float)[:7])
    hip, head, k1, f1, k2, f2 = pts.T
    torso, = ax.plot([hip[0], head[0]], [hip[1], head[1]], color="0.25" if swing_color else color,
                     lw=lw * 1.6, alpha=opacity, solid_capstyle="round")
    stance, = ax.plot([hip[0], k1[0], f1[0]], [hip[1], k1[1], f1[1]], color=color, lw=lw,
                      alpha=opacity)
    swing, = ax.plot([hip[0], k2[0], f2[0]], [hip[1], k2[1], f2[1]], color=swing_color or color,
                     lw=lw, alpha=opacity, ls="--")
    return [torso, stance, swing]


def plot_stick_strip(model: RabbitModel, xs: Sequence[np.ndarray], path=None, title: str = "",
                     ax=None):
    """Overlay stick figures of the states ``xs`` (fading from light to dark in time).

    Returns the matplotlib Figure; saves a PNG when ``path`` is given. The legend
    says what the line styles and colours mean.
    """
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(8, 4))
    else:
        fig = ax.figure
    n = len(xs)
    for i, x in enumerate(xs):
        stick_figure(ax, model, x, color=plt.cm.viridis(i / max(n - 1, 1)),
                     opacity=0.35 + 0.65 * i / max(n - 1, 1))
    lo = min(model.points(np.asarray(x)[:7])[0].min() for x in xs) - 0.2
    hi = max(model.points(np.asarray(x)[:7])[0].max() for x in xs) + 0.2
    ax.plot([lo, hi], [0, 0], color="k", lw=1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    handles = [Line2D([], [], color="0.3", lw=3.2, label="torso"),
               Line2D([], [], color="0.3", lw=2, label="stance leg"),
               Line2D([], [], color="0.3", lw=2, ls="--", label="swing leg"),
               Line2D([], [], color=plt.cm.viridis(0.0), lw=2, label="earliest"),
               Line2D([], [], color=plt.cm.viridis(1.0), lw=2, label="latest")]
    ax.legend(handles=handles, fontsize=7, loc="upper left", ncol=5, frameon=False,
              bbox_to_anchor=(0.0, -0.18))
    if title:
        ax.set_title(title)
    if own:
        fig.tight_layout()
        if path is not None:
            save_figure(fig, path, dpi=120)
    return fig


def plot_gait(gait: Gait, path: Any = None) -> Any:
    r"""Figure of one gait: the virtual constraints, the phase portrait and a stick-figure strip.

    Top left: :math:`h_d(s)` (lines) and the joint angles at the collocation nodes
    (dots) against the normalized phase s; top right: the phase portrait
    :math:`(\theta, \dot\theta)` with the impact jump to :math:`x^+`; bottom: seven
    stick figures along the step.

    Parameters
    ----------
    gait : rabbit_hzd.gait.Gait
        The gait.
    path : str or path, optional
        Where to save the PNG (110 dpi).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    from .bezier import bezier

    model = RabbitModel(gait.params)
    X = gait.nodes_x
    th = stance_leg_angle(X.T)
    dth = stance_leg_rate(X.T)
    s_nodes = gait.phase(th)
    s = np.linspace(0, 1, 200)
    hd = bezier(gait.alpha, s)
    fig = plt.figure(figsize=(11, 8))
    ax1 = fig.add_subplot(2, 2, 1)
    for i, lbl in enumerate(["q1 stance hip", "q2 swing hip", "q3 stance knee", "q4 swing knee"]):
        ax1.plot(s, hd[i], color=f"C{i}", label=lbl)
        ax1.plot(s_nodes, X[:, 2 + i], "o", color=f"C{i}", ms=3)
    ax1.set_xlabel("s")
    ax1.set_ylabel("angle [rad]")
    ax1.set_title("virtual constraints h_d(s) (lines) and nodes")
    ax1.legend(fontsize=7)
    ax2 = fig.add_subplot(2, 2, 2)
    ax2.plot(th, dth, "o-", ms=3)
    xp = gait.x_plus
    ax2.plot([th[-1], stance_leg_angle(xp)], [dth[-1], stance_leg_rate(xp)], "r--", label="impact")
    ax2.set_xlabel("theta [rad]")
    ax2.set_ylabel("dtheta/dt [rad/s]")
    ax2.set_title("phase portrait")
    ax2.legend(fontsize=7)
    ax3 = fig.add_subplot(2, 1, 2)
    idx = np.linspace(0, len(X) - 1, 7).astype(int)
    plot_stick_strip(model, [X[i] for i in idx], ax=ax3,
                     title=f"{gait.name}: {gait.speed:.2f} m/s, step {gait.step_length:.3f} m, "
                           f"{gait.duration:.3f} s")
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path, dpi=110)
    return fig


def plot_tracking(runs: Mapping[str, Any] | Sequence[Trace], *, steps_shown: int = 10,
                  long_view: bool = True, title: str = "", path=None, dpi: int = 110, fig=None):
    """The paper's tracking figure: ||y|| and the four joint torques, step boundaries and falls marked.

    Parameters
    ----------
    runs : mapping or sequence
        :class:`Trace` objects, or ``label -> WalkReport`` / ``label -> (t, y_norm, u, impact_times)``.
    steps_shown : int
        The short view (||y|| and all torques) covers the first ``steps_shown`` steps of the
        longest run (the paper's choice is 10: a 200-step torque trace is a solid block).
    long_view : bool
        Add a panel of ||y|| over the whole run (the paper's 200-step panel).
    title : str
        Figure title (say which panel of the paper it corresponds to).
    path : path-like, optional
        Save the figure (PNG).
    fig : matplotlib Figure or SubFigure, optional
        Draw into it (e.g. one side of ``fig.subfigures``) instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure

    Notes
    -----
    Step boundaries (the impacts) are drawn as dotted vertical lines in each run's colour;
    a run that fell ends in a cross, labelled with the stop reason in the legend. A run
    whose ||y|| coincides with an earlier run's (the oracle and the nominal model, for
    instance) says so in its label, and is drawn dashed on top so both stay visible.
    """
    import matplotlib.pyplot as plt

    traces = _as_traces(runs)
    if not traces:
        raise ValueError("plot_tracking: runs is empty")
    if steps_shown < 1:
        raise ValueError(f"plot_tracking: steps_shown must be >= 1, got {steps_shown}")
    t_short = max(tr.end_of_step(steps_shown) for tr in traces)
    if fig is None:
        fig = plt.figure(figsize=(10, 9.5 if long_view else 8.5), layout="constrained")
    gs = fig.add_gridspec(3, 2, height_ratios=(1.25, 1, 1))
    if long_view:
        ax_short = fig.add_subplot(gs[0, 0])
        ax_long = fig.add_subplot(gs[0, 1])
        y_axes = [(ax_short, t_short), (ax_long, None)]
    else:
        ax_short = fig.add_subplot(gs[0, :])
        y_axes = [(ax_short, t_short)]
    tq = [fig.add_subplot(gs[1 + j // 2, j % 2], sharex=ax_short) for j in range(4)]
    labels = []
    for k, tr in enumerate(traces):
        style = {"color": f"C{k}", "lw": 1.1, **tr.style}
        label = tr.label
        for prev in traces[:k]:
            if _coincide(tr, prev):
                label += f" [coincides with '{prev.label.split(' (')[0]}']"
                style.setdefault("ls", "--")
                style["lw"] = max(style["lw"], 1.6)
                break
        labels.append(label)
        yn = np.maximum(tr.y_norm, _FALL_FLOOR)
        for ax, t_end in y_axes:
            m = slice(None) if t_end is None else tr.t <= t_end + 1e-12
            ax.semilogy(tr.t[m], yn[m], label=label, **style)
            shown = tr.impact_times if t_end is None else tr.impact_times[tr.impact_times <= t_end]
            if t_end is not None or len(shown) <= 40:
                for ti in shown:
                    ax.axvline(ti, color=style["color"], ls=":", lw=0.6, alpha=0.5)
            if tr.fell:
                ax.plot(tr.t[-1], yn[-1], marker="X", ms=9, color=style["color"], mec="k", ls="none")
        m = tr.t <= t_short + 1e-12
        for j, ax in enumerate(tq):
            ax.plot(tr.t[m], tr.u[m, j], **style)
            for ti in tr.impact_times[tr.impact_times <= t_short]:
                ax.axvline(ti, color=style["color"], ls=":", lw=0.6, alpha=0.5)
            if tr.fell and tr.t[-1] <= t_short:
                ax.plot(tr.t[-1], tr.u[-1, j], marker="X", ms=8, color=style["color"], mec="k",
                        ls="none")
    ax_short.set_xlim(0.0, t_short)
    ax_short.set_ylabel(f"||y|| [rad] (floor {_FALL_FLOOR:g})")
    ax_short.set_title(f"until the longest run's impact {steps_shown} (first {steps_shown} steps)",
                       fontsize=9)
    if long_view:
        n_long = max(tr.steps for tr in traces)
        ax_long.set_title(f"whole run ({n_long} steps)", fontsize=9)
        ax_long.set_xlabel("t [s]")
    for j, ax in enumerate(tq):
        ax.set_ylabel(f"{TORQUE_NAMES[j]} [N m]", fontsize=8)
        ax.grid(alpha=0.25)
        if j >= 2:
            ax.set_xlabel("t [s]")
    for ax, _ in y_axes:
        ax.grid(alpha=0.25, which="both")
    handles, _ = ax_short.get_legend_handles_labels()
    from matplotlib.lines import Line2D
    extra = [Line2D([], [], color="0.4", ls=":", lw=0.8, label="impact (step boundary)")]
    if any(tr.fell for tr in traces):
        extra.append(Line2D([], [], color="0.4", marker="X", mec="k", ls="none", label="fall"))
    fig.legend(handles=handles + extra, labels=labels + [h.get_label() for h in extra],
               loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=11)
    if path is not None:
        save_figure(fig, path, dpi=dpi)
    return fig
