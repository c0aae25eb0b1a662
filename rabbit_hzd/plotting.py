"""Matplotlib figures and animations of walking runs.

* :func:`plot_tracking` — the paper's Figs. 2-4 layout: ||y|| over the first steps (and
  optionally over the whole run) and the four joint torques over the first steps, with
  the step boundaries and the falls marked.
* :func:`plot_eigenvalues` — Poincare eigenvalues in the complex plane with the unit circle.
* :func:`plot_phase_portraits` — (theta, dtheta/dt) of periodic orbits.
* :func:`plot_stick_strip` — overlaid stick figures of RABBIT.
* :func:`plot_gait` — one gait: virtual constraints, phase portrait, stick figures.
* :func:`animate` — a stick-figure animation of one or several recorded runs (GIF / MP4,
  or inline in a notebook with ``anim.to_jshtml()``).

Matplotlib is imported inside the functions (no import-time work); the figures use
the model card's conventions: stance leg solid, swing leg dashed, torso thick.
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .gait import Gait
from .kinematics import stance_leg_angle, stance_leg_rate
from .model import RabbitModel
from .params import RabbitParams

__all__ = ["Trace", "stick_figure", "plot_stick_strip", "plot_tracking", "plot_tracking_and_torques",
           "plot_eigenvalues", "plot_phase_portraits", "AnimatedRun", "animate", "save_animation",
           "TORQUE_NAMES", "STICK_LEGEND", "plot_gait"]

TORQUE_NAMES = ("u1 stance hip", "u2 swing hip", "u3 stance knee", "u4 swing knee")
"""Labels of the four joint torques (model card order)."""

STICK_LEGEND = ("solid: stance leg, dashed: swing leg, thick: torso; "
                "colour: the physical leg (it alternates as stance leg at each impact)")
"""What the stick figure's line styles and colours mean (used as caption / legend text)."""

_LEG_COLOURS = ("C0", "C3")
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
    def from_report(cls, report: Any, label: str, **style: Any) -> "Trace":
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
                 lw: float = 2.0, swing_color=None, *, alpha: float | None = None) -> list:
    """Draw RABBIT at state ``x`` (world frame) on ``ax``; returns the three Line2D artists.

    Stance leg solid, swing leg dashed (in ``swing_color`` when given), torso thicker.
    ``opacity`` in [0, 1] (``alpha=`` is its older name: in this package "alpha" means the
    Bezier coefficients).
    """
    if alpha is not None:
        if opacity != 1.0:
            raise TypeError("stick_figure: pass opacity or its older name alpha, not both")
        opacity = alpha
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
            fig.savefig(path, dpi=120)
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
        fig.savefig(path, dpi=110)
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
        fig.savefig(path, dpi=dpi)
    return fig


def plot_tracking_and_torques(runs: Mapping[str, Any], path=None, max_steps: int | None = None,
                              steps_shown: int = 10, title: str = ""):
    """Compatibility wrapper of :func:`plot_tracking` (``max_steps`` is the old name of ``steps_shown``).

    ``runs`` maps a label to ``(t, y_norm, u, impact_times)`` or to a WalkReport.
    """
    return plot_tracking(runs, steps_shown=max_steps or steps_shown, path=path, title=title)


def plot_eigenvalues(eigenvalues: Mapping[str, np.ndarray], ax=None, title: str = "", path=None):
    """Poincare-map eigenvalues in the complex plane, with the unit circle (stability boundary).

    Parameters
    ----------
    eigenvalues : mapping
        ``label -> complex array`` (e.g. ``PoincareAnalysis.eigenvalues``).
    """
    import matplotlib.pyplot as plt

    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(9, 5.2), layout="constrained")
    else:
        fig = ax.figure
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="k", lw=0.8, label="unit circle")
    markers = "osD^v<>p*h"
    for k, (label, ev) in enumerate(eigenvalues.items()):
        ev = np.asarray(ev, complex)
        dom = float(np.max(np.abs(ev))) if len(ev) else float("nan")
        ax.plot(ev.real, ev.imag, ls="none", marker=markers[k % len(markers)], ms=7,
                mfc="none", mew=1.4, color=f"C{k}", label=f"{label} (max |λ| {dom:.3f})")
    ax.axhline(0, color="0.7", lw=0.5)
    ax.axvline(0, color="0.7", lw=0.5)
    ax.set_aspect("equal")
    ax.set_xlim(-1.15, 1.15)
    ax.set_ylim(-1.15, 1.15)
    ax.set_xlabel("Re λ")
    ax.set_ylabel("Im λ")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    if title:
        ax.set_title(title, fontsize=10)
    if own and path is not None:
        fig.savefig(path, dpi=110)
    return fig


def plot_phase_portraits(orbits: Mapping[str, np.ndarray], ax=None, title: str = ""):
    """Phase portraits (theta, dtheta/dt) of periodic orbits; theta = q5 + q1 + q3/2.

    Parameters
    ----------
    orbits : mapping
        ``label -> states (N x 14)`` along one step of each orbit (e.g. ``gait.nodes_x``).
    """
    import matplotlib.pyplot as plt

    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6, 4.5))
    else:
        fig = ax.figure
    for k, (label, X) in enumerate(orbits.items()):
        X = np.asarray(X, float)
        th = stance_leg_angle(X[:, :7].T)
        dth = stance_leg_rate(X.T)
        ax.plot(th, dth, "-", color=f"C{k}", lw=1.6, label=label)
        ax.plot(th[[0, -1]], dth[[0, -1]], ls="none", marker="o", ms=4, color=f"C{k}")
    ax.set_xlabel("θ = q5 + q1 + q3/2 [rad]")
    ax.set_ylabel("dθ/dt [rad/s]")
    ax.grid(alpha=0.25)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return fig


# --------------------------------------------------------------------------- animation

@dataclass(frozen=True)
class AnimatedRun:
    """What :func:`animate` needs of a run: the recorded states and where the steps end."""

    label: str
    """Panel title."""
    t: np.ndarray
    """Sample times (N) [s]."""
    x: np.ndarray
    """States (N x 14), hip x in world coordinates."""
    phase: np.ndarray
    """Step index of each sample (N)."""
    stop_reason: str = ""
    """Why the run stopped."""
    fell: bool = False
    """Whether it ended in a fall."""

    @classmethod
    def of(cls, run: Any, label: str = "") -> "AnimatedRun":
        """From a SimulationResult, a WalkReport, an AnimatedRun or a mapping (e.g. ``np.load(npz)``)."""
        if isinstance(run, AnimatedRun):
            return run
        if hasattr(run, "result"):
            run = run.result
        if hasattr(run, "x") and hasattr(run, "phase"):
            return cls(label, np.asarray(run.t), np.asarray(run.x), np.asarray(run.phase),
                       str(run.stop_reason), bool(run.fell))
        for key in ("t", "x", "phase"):
            if key not in run:
                raise ValueError(f"animate: the run has no {key!r} (a .npz written by "
                                 "`python -m rabbit_hzd simulate -o RUN.npz` has t, x and phase)")
        reason = str(np.asarray(run["stop_reason"])) if "stop_reason" in run else ""
        fell = bool(np.asarray(run["fell"])) if "fell" in run else False
        return cls(label, np.asarray(run["t"], float), np.asarray(run["x"], float),
                   np.asarray(run["phase"], int), reason, fell)


MAX_FRAMES = 20_000
"""Most frames :func:`animate` renders (about 13 minutes at 25 fps)."""


def animate(runs: Any, model: RabbitModel | None = None, *, speed: float = 1.0, fps: int = 25,
            t_max: float | None = None, width: float = 2.4, dpi: int = 80, path=None,
            title: str = ""):
    """Stick-figure animation of recorded runs, one panel per run, in real time by default.

    Parameters
    ----------
    runs : run or mapping or sequence
        One run (SimulationResult, WalkReport, mapping with ``t``, ``x``, ``phase``), a
        mapping ``label -> run`` or a sequence of :class:`AnimatedRun`. Panels are stacked
        and share the clock.
    model : RabbitModel, optional
        Kinematics for drawing (default: nominal RABBIT; a mass/inertia scale does not
        change the link lengths).
    speed : float
        Playback speed relative to real time (1: real time).
    fps : int
        Frames per second of the animation.
    t_max : float, optional
        Stop the animation at this simulated time [s] (default: the longest run).
    width : float
        Width of the window that follows the hip [m].
    path : path-like, optional
        Save it (``.gif`` with Pillow, ``.mp4`` with ffmpeg): see :func:`save_animation`.

    Returns
    -------
    matplotlib.animation.FuncAnimation
        In a notebook: ``IPython.display.HTML(anim.to_jshtml())``.

    Notes
    -----
    Stance leg solid, swing leg dashed; the colour follows the physical leg, which
    alternates as stance leg at every impact. Each panel shows the time, the step
    counter and, once the run has stopped, why.
    """
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation
    from matplotlib.lines import Line2D

    if not (np.isfinite(speed) and speed > 0):
        raise ValueError(f"animate: speed must be positive, got {speed}")
    if t_max is not None and not (np.isfinite(t_max) and t_max > 0):
        raise ValueError(f"animate: t_max must be a positive time [s], got {t_max}")
    if not (isinstance(fps, (int, np.integer)) and fps >= 1):
        raise ValueError(f"animate: fps must be a positive integer, got {fps!r}")
    if isinstance(runs, Mapping) and not ("t" in runs and "x" in runs):
        items = [AnimatedRun.of(v, label) for label, v in runs.items()]
    elif isinstance(runs, (list, tuple)):
        items = [AnimatedRun.of(v, getattr(v, "label", "")) for v in runs]
    else:
        items = [AnimatedRun.of(runs)]
    if not items:
        raise ValueError("animate: no runs")
    for it in items:
        if (len(it.t) < 1 or it.x.ndim != 2 or it.x.shape[1] != 14 or len(it.x) != len(it.t)
                or len(it.phase) != len(it.t)):
            raise ValueError(f"animate: run {it.label!r} needs t (N), x (N x 14) and phase (N), N >= 1")
        if not np.all(np.isfinite(it.x)):
            raise ValueError(f"animate: run {it.label!r} has non-finite states")
        t = np.asarray(it.t, float)
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
            raise ValueError(f"animate: run {it.label!r}: its times are not finite and non-decreasing "
                             "(not a recorded run)")
    model = model or RabbitModel(RabbitParams())
    t_end = max(float(it.t[-1]) for it in items) if t_max is None else float(t_max)
    n_frames = max(int(np.floor(t_end / speed * fps)) + 1, 1)
    if n_frames > MAX_FRAMES:
        raise ValueError(f"animate: {n_frames} frames ({t_end:.3g} s at speed {speed:g} and {fps} fps), more "
                         f"than {MAX_FRAMES}: raise the speed, lower fps or set t_max")
    frame_t = np.minimum(np.arange(n_frames) * speed / fps, t_end)

    height = 1.58 / width * 6.2 + 0.9  # the panel's box: equal aspect, a fixed window
    fig, axes = plt.subplots(len(items), 1, figsize=(7, height * len(items) + 0.5), squeeze=False)
    axes = axes[:, 0]
    artists = []
    for ax, it in zip(axes, items):
        ax.set_aspect("equal")
        hip0 = model.points(it.x[0, :7])[0, 0]
        ax.set_xlim(hip0 - 0.5 * width, hip0 + 0.5 * width)
        ax.set_ylim(-0.08, 1.5)
        ax.set_yticks([0, 0.5, 1.0, 1.5])
        ax.set_ylabel("y [m]")
        ax.set_title(it.label, fontsize=9)
        ground_x = np.arange(np.floor(it.x[:, 0].min()) - 2, np.ceil(it.x[:, 0].max()) + 3, 0.25)
        ax.plot([ground_x[0], ground_x[-1]], [0, 0], color="k", lw=1)
        for gx in ground_x:
            ax.plot([gx, gx - 0.06], [0, -0.05], color="0.5", lw=0.6)
        lines = stick_figure(ax, model, it.x[0], color=_LEG_COLOURS[0], swing_color=_LEG_COLOURS[1])
        text = ax.text(0.01, 0.95, "", transform=ax.transAxes, va="top", fontsize=8,
                       family="monospace")
        artists.append((ax, it, lines, text))
    axes[-1].set_xlabel("x [m]")
    fig.legend(handles=[Line2D([], [], color="0.3", lw=2, label="stance leg"),
                        Line2D([], [], color="0.3", lw=2, ls="--", label="swing leg"),
                        Line2D([], [], color=_LEG_COLOURS[0], lw=2, label="leg A"),
                        Line2D([], [], color=_LEG_COLOURS[1], lw=2, label="leg B")],
               loc="lower center", ncol=4, fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.95 if title else 1))

    def draw(i):
        out = []
        for ax, it, lines, text in artists:
            tf = frame_t[i]
            k = int(np.clip(np.searchsorted(it.t, tf, side="right") - 1, 0, len(it.t) - 1))
            x = it.x[k]
            pts = model.points(x[:7])
            hip, head, k1, f1, k2, f2 = pts.T
            step = int(it.phase[k])
            stance_c, swing_c = (_LEG_COLOURS[step % 2], _LEG_COLOURS[(step + 1) % 2])
            lines[0].set_data([hip[0], head[0]], [hip[1], head[1]])
            lines[1].set_data([hip[0], k1[0], f1[0]], [hip[1], k1[1], f1[1]])
            lines[1].set_color(stance_c)
            lines[2].set_data([hip[0], k2[0], f2[0]], [hip[1], k2[1], f2[1]])
            lines[2].set_color(swing_c)
            ax.set_xlim(hip[0] - 0.5 * width, hip[0] + 0.5 * width)
            status = f"t = {tf:5.2f} s  step {step + 1}"
            if tf >= it.t[-1] and it.stop_reason:
                status += f"\n{'fell' if it.fell else 'stopped'}: {it.stop_reason}"
            text.set_text(status)
            out += lines + [text]
        return out

    anim = FuncAnimation(fig, draw, frames=n_frames, interval=1000.0 / fps, blit=False)
    anim.n_frames = n_frames  # for callers and tests
    if path is not None:
        save_animation(anim, path, fps=fps, dpi=dpi)
    return anim


def save_animation(anim, path, fps: int = 25, dpi: int = 80) -> None:
    """Write an animation: ``.gif`` with Pillow, ``.mp4`` with ffmpeg (a clear error without it)."""
    from pathlib import Path

    from matplotlib.animation import FFMpegWriter, PillowWriter

    path = Path(path)
    if path.suffix.lower() == ".gif":
        writer = PillowWriter(fps=fps)
    elif path.suffix.lower() == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise RuntimeError("writing .mp4 needs ffmpeg on the PATH (e.g. `apt install ffmpeg`); "
                               "write a .gif instead")
        writer = FFMpegWriter(fps=fps)
    else:
        raise ValueError(f"animation path {str(path)!r}: use a .gif or .mp4 file name")
    anim.save(str(path), writer=writer, dpi=dpi)
