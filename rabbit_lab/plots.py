"""Figures of the applications: Poincare eigenvalues, phase portraits, sweep heat maps, animations.

* :func:`plot_eigenvalues` — Poincare eigenvalues in the complex plane with the unit circle.
* :func:`plot_phase_portraits` — (theta, dtheta/dt) of periodic orbits.
* :func:`plot_sweep` — robustness maps of a sweep (:mod:`rabbit_lab.sweep`).
* :func:`animate` — a stick-figure animation of one or several recorded runs (GIF / MP4,
  or inline in a notebook with ``anim.to_jshtml()``).

One run's figures (tracking error and torques, stick figures, a gait) are the core's
(:mod:`rabbit_hzd.plotting`).  Matplotlib is imported inside the functions.
"""
from __future__ import annotations

import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rabbit_hzd.files import save_figure
from rabbit_hzd.kinematics import stance_leg_angle, stance_leg_rate
from rabbit_hzd.model import RabbitModel
from rabbit_hzd.params import RabbitParams
from rabbit_hzd.plotting import LEG_COLOURS, stick_figure

__all__ = ["plot_eigenvalues", "plot_phase_portraits", "plot_sweep", "plot_family_sweep", "AnimatedRun", "animate",
           "save_animation", "MAX_FRAMES", "PAPER_SETTINGS"]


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
        save_figure(fig, path, dpi=110)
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
    def of(cls, run: Any, label: str = "") -> AnimatedRun:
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
        # the camera follows the hip: the axes are fixed (x relative to the hip) and the ground moves, so a frame
        # redraws four artists, not the axes (see _write_gif)
        ax.set_aspect("equal")
        ax.set_xlim(-0.5 * width, 0.5 * width)
        ax.set_ylim(-0.08, 1.5)
        ax.set_yticks([0, 0.5, 1.0, 1.5])
        ax.set_ylabel("y [m]")
        ax.set_title(it.label, fontsize=9)
        ax.plot([-width, width], [0, 0], color="k", lw=1)
        hatch, = ax.plot([], [], color="0.5", lw=0.6)  # the ground's ticks (one NaN-broken line), moved per frame
        lines = stick_figure(ax, model, it.x[0], color=LEG_COLOURS[0], swing_color=LEG_COLOURS[1])
        text = ax.text(0.01, 0.95, "", transform=ax.transAxes, va="top", fontsize=8,
                       family="monospace")
        artists.append((ax, it, lines, text, hatch))
    axes[-1].set_xlabel("x - x_hip [m] (the window follows the hip)")
    fig.legend(handles=[Line2D([], [], color="0.3", lw=2, label="stance leg"),
                        Line2D([], [], color="0.3", lw=2, ls="--", label="swing leg"),
                        Line2D([], [], color=LEG_COLOURS[0], lw=2, label="leg A"),
                        Line2D([], [], color=LEG_COLOURS[1], lw=2, label="leg B")],
               loc="lower center", ncol=4, fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.95 if title else 1))
    tick = 0.25  # ground tick spacing [m]
    n_ticks = int(np.ceil(width / tick)) + 3

    def draw(i):
        out = []
        for _ax, it, lines, text, hatch in artists:
            tf = frame_t[i]
            k = int(np.clip(np.searchsorted(it.t, tf, side="right") - 1, 0, len(it.t) - 1))
            x = it.x[k]
            pts = model.points(x[:7])
            x_hip = float(pts[0, 0])
            pts = pts - np.array([[x_hip], [0.0]])
            hip, head, k1, f1, k2, f2 = pts.T
            step = int(it.phase[k])
            stance_c, swing_c = (LEG_COLOURS[step % 2], LEG_COLOURS[(step + 1) % 2])
            lines[0].set_data([hip[0], head[0]], [hip[1], head[1]])
            lines[1].set_data([hip[0], k1[0], f1[0]], [hip[1], k1[1], f1[1]])
            lines[1].set_color(stance_c)
            lines[2].set_data([hip[0], k2[0], f2[0]], [hip[1], k2[1], f2[1]])
            lines[2].set_color(swing_c)
            gx = (np.floor((x_hip - 0.5 * width) / tick) + np.arange(n_ticks)) * tick - x_hip
            seg = np.full((n_ticks, 3, 2), np.nan)
            seg[:, 0, 0], seg[:, 0, 1] = gx, 0.0
            seg[:, 1, 0], seg[:, 1, 1] = gx - 0.06, -0.05
            hatch.set_data(seg[:, :, 0].ravel(), seg[:, :, 1].ravel())
            status = f"t = {tf:5.2f} s  step {step + 1}  x_hip = {x_hip:5.2f} m"
            if tf >= it.t[-1] and it.stop_reason:
                status += f"\n{'fell' if it.fell else 'stopped'}: {it.stop_reason}"
            text.set_text(status)
            out += lines + [text, hatch]
        return out

    anim = FuncAnimation(fig, draw, frames=n_frames, interval=1000.0 / fps, blit=False)
    anim.n_frames = n_frames  # for callers and tests
    anim.frame_artists = [a for _, _, lines, text, hatch in artists for a in (*lines, text, hatch)]
    anim.draw_frame = draw
    if path is not None:
        save_animation(anim, path, fps=fps, dpi=dpi)
    return anim


def _write_gif(anim, path, fps: int, dpi: int) -> None:
    """Write an :func:`animate` animation as a GIF by blitting: the figure (axes, ticks, legend) is drawn once
    without the moving artists, and each frame restores it and draws only those (the axes never change)."""
    from PIL import Image

    fig, moving = anim._fig, anim.frame_artists
    old_dpi = fig.dpi
    fig.set_dpi(dpi)
    try:
        for a in moving:
            a.set_animated(True)
        canvas = fig.canvas
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        frames = []
        for i in range(anim.n_frames):
            canvas.restore_region(background)
            anim.draw_frame(i)
            for a in moving:
                fig.draw_artist(a)
            rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy())
            frames.append(rgb.quantize(colors=255, method=Image.Quantize.FASTOCTREE))  # GIF's palette, fast
    finally:
        for a in moving:
            a.set_animated(False)
        fig.set_dpi(old_dpi)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    anim._draw_was_started = True  # rendered (matplotlib warns when an animation is dropped unrendered)


def save_animation(anim, path, fps: int = 25, dpi: int = 80) -> None:
    """Write an animation: ``.gif`` with Pillow, ``.mp4`` with ffmpeg (a clear error without it)."""
    from pathlib import Path

    from matplotlib.animation import FFMpegWriter, PillowWriter

    path = Path(path)
    if path.suffix.lower() == ".gif" and hasattr(anim, "frame_artists"):  # one of animate's: blitted
        _write_gif(anim, path, fps=fps, dpi=dpi)
        return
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


PAPER_SETTINGS = ((1.5, None), (1.5, 105.0), (3.0, None), (3.0, 155.0), (1.0, 45.0))
"""The paper's (scale, torque limit) settings, outlined in :func:`plot_sweep`."""

_REASON_MARK = {"max_steps": "", "friction_cone": "F", "inadmissible_impact": "I",
                "swing_foot_scuff": "S", "stance_foot_pulling": "P", "hip_too_low": "H",
                "torso_limit": "T", "step_timeout": "O", "max_time": "M"}


def plot_sweep(rows: Sequence[dict], path=None, title: str = ""):
    """Heat maps, one per controller, epsilon and plant (a plant axis: one per value): scale x torque limit,
    colour = steps walked
    (mean over seeds) of the maximum; letters mark the most common stop reason of the cell
    (F friction cone, I inadmissible impact, S swing-foot scuff, P stance foot pulling, H hip
    too low, T torso limit, O step timeout, others (numerical failures) N); the paper's
    settings are outlined."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    if not rows:
        raise ValueError("plot_sweep: no rows")

    def f(v):
        return None if str(v).lower() == "none" else float(v)

    # one panel per controller, epsilon and plant (a --plant-axis is a panel per value, never averaged in a cell)
    panels = sorted({(r["controller"], f(r["epsilon"]), str(r.get("plant", ""))) for r in rows},
                    key=lambda p: (p[2], p[1], p[0]))
    several_plants = len({p[2] for p in panels}) > 1
    scales = sorted({f(r["scale"]) for r in rows})
    limits = sorted({f(r["torque_limit"]) for r in rows}, key=lambda v: (v is not None, v or 0))
    fig, axes = plt.subplots(1, len(panels), figsize=(1.2 + 0.55 * len(limits) * len(panels) + 1.5,
                                                     1.6 + 0.32 * len(scales)),
                             squeeze=False, layout="constrained")
    im = None
    for ax, (ctl, eps, plant) in zip(axes[0], panels):
        M = np.full((len(scales), len(limits)), np.nan)
        marks = [["" for _ in limits] for _ in scales]
        for i, s in enumerate(scales):
            for j, lim in enumerate(limits):
                cell = [r for r in rows if r["controller"] == ctl and f(r["epsilon"]) == eps
                        and f(r["scale"]) == s and f(r["torque_limit"]) == lim
                        and str(r.get("plant", "")) == plant]
                if not cell:
                    continue
                M[i, j] = np.mean([int(r["steps_walked"]) / int(r["steps"]) for r in cell])
                reasons = [r["stop_reason"] for r in cell if r["stop_reason"] != "max_steps"]
                if reasons:
                    top = max(set(reasons), key=reasons.count)
                    marks[i][j] = _REASON_MARK.get(top, "N")
        im = ax.imshow(M, origin="lower", aspect="auto", vmin=0, vmax=1, cmap="viridis",
                       extent=(-0.5, len(limits) - 0.5, -0.5, len(scales) - 0.5))
        for i in range(len(scales)):
            for j in range(len(limits)):
                if marks[i][j]:
                    ax.text(j, i, marks[i][j], ha="center", va="center", fontsize=7,
                            color="w" if (np.isnan(M[i, j]) or M[i, j] < 0.6) else "k")
        for s, lim in PAPER_SETTINGS:
            if s in scales and lim in limits:
                ax.add_patch(Rectangle((limits.index(lim) - 0.5, scales.index(s) - 0.5), 1, 1,
                                       fill=False, ec="r", lw=1.6))
        ax.set_xticks(range(len(limits)), ["none" if v is None else f"{v:g}" for v in limits])
        ax.set_yticks(range(len(scales)), [f"{v:g}" for v in scales])
        ax.set_xlabel("torque limit [N m]")
        ax.set_ylabel("mass/inertia scale")
        ax.set_title(f"{ctl}, ε = {eps:g} s" + (f"\n{plant or 'the model'}" if several_plants else ""), fontsize=9)
    fig.colorbar(im, ax=axes[0].tolist(), label="steps walked / steps")
    fig.suptitle(title or "where each controller keeps walking (red: the paper's settings; "
                 "letters: stop reason)", fontsize=10)
    if path is not None:
        save_figure(fig, path, dpi=110)
    return fig


def plot_family_sweep(rows: Sequence[dict], fields: Sequence[str], path=None, bins: int = 5, title: str = ""):
    """Walk rate over a plant family, one panel per varied field: the plants binned by that field's
    value (``bins`` equal-width bins; a field with few values, e.g. a set, one bin per value), a
    line per controller with its 95 % Wilson interval as a band."""
    import matplotlib.pyplot as plt

    from .sweep import wilson_interval

    if not rows:
        raise ValueError("plot_family_sweep: no rows")
    fields = list(fields) or ["scale"]
    ctls = sorted({r["controller"] for r in rows})
    fig, axes = plt.subplots(1, len(fields), figsize=(2.6 * len(fields) + 1.0, 2.8), squeeze=False,
                             layout="constrained", sharey=True)
    for ax, name in zip(axes[0], fields):
        vals = np.array([float(r[name]) for r in rows])
        distinct = np.unique(vals)
        if len(distinct) <= bins:
            centres, index = distinct, np.searchsorted(distinct, vals)
        else:
            edges = np.linspace(vals.min(), vals.max(), bins + 1)
            centres = 0.5 * (edges[1:] + edges[:-1])
            index = np.clip(np.searchsorted(edges, vals, side="right") - 1, 0, bins - 1)
        for ctl in ctls:
            rate, lo, hi = [], [], []
            for k in range(len(centres)):
                cell = [r for r, i in zip(rows, index) if i == k and r["controller"] == ctl]
                walked = sum(int(r["steps_walked"]) == int(r["steps"]) for r in cell)
                a, b = wilson_interval(walked, len(cell))
                rate.append(walked / len(cell) if cell else np.nan)
                lo.append(a if cell else np.nan)
                hi.append(b if cell else np.nan)
            (line,) = ax.plot(centres, rate, "o-", ms=3, label=ctl)
            ax.fill_between(centres, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
        ax.set_xlabel(name)
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("walk rate")
    axes[0][-1].legend(fontsize=7, loc="best")
    fig.suptitle(title or f"walk rate over the plant family ({len({r['plant'] + r['scale'] for r in rows})} "
                 "plants; bands: 95 % intervals)", fontsize=10)
    if path is not None:
        save_figure(fig, path, dpi=110)
    return fig
