"""The main job, ``make demo``: the paper's headline with the shipped policies, then the nominal gait.

:func:`walking_demo` walks the RL gait on the x3, x1.5 and 45 N m plants under the original,
RL-enhanced and oracle controllers and the nominal gait under the original and the oracle,
and writes the figures, an animation and a Markdown summary; :func:`pd_fall_demo` holds the
standing posture with joint PD.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from rabbit_hzd.cli import HEADLINE_STEPS_SHOWN
from rabbit_hzd.cli import load_gait_or_exit as _load_gait
from rabbit_hzd.feedback import JointPD
from rabbit_hzd.files import write_text
from rabbit_hzd.model import RabbitModel
from rabbit_hzd.params import RabbitParams
from rabbit_hzd.simulator import simulate
from rabbit_hzd.states import standing_state

__all__ = ["walking_demo", "pd_fall_demo", "DEMO_HEADER"]


def pd_fall_demo(out: Path) -> str:
    """Hold the standing posture with joint PD until the swing foot strikes or RABBIT falls."""
    model = RabbitModel(RabbitParams())
    x0 = standing_state(model)
    t0 = time.perf_counter()
    res = simulate(model, JointPD(x0[2:6], kp=300.0, kd=30.0), x0, max_steps=1)
    wall = time.perf_counter() - t0
    from rabbit_hzd.plotting import plot_stick_strip

    idx = np.linspace(0, len(res.t) - 1, 8).astype(int)
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_stick_strip(model, [res.x[i] for i in idx], path=out,
                     title=f"joint PD from standing: {res.stop_reason}")
    what = (f"swing foot struck at t = {res.impact_times[0]:.4f} s" if res.steps_completed
            else f"stopped: {res.stop_reason} ({res.stop_detail})")
    return (f"PD demo: {what}; peak torque {np.abs(res.u).max():.1f} N m; "
            f"{res.stats['rk4_steps']} RK4 steps in {wall * 1e3:.1f} ms; plot {out}")


def _demo_row(label: str, ctl: str, rep, wall: float) -> str:
    r = rep.result
    return (f"{label:<26} {ctl:<12} {r.steps_completed:>5} {r.stop_reason:<22} "
            f"{rep.max_tracking_error:>10.2e} {rep.peak_torque:>9.1f} {wall:>7.2f}")


DEMO_HEADER = (f"{'plant':<26} {'controller':<12} {'steps':>5} {'stop reason':<22} "
                f"{'max ||y||':>10} {'peak |u|':>9} {'wall s':>7}")


def walking_demo(out: Path, steps: int = 20, animation: bool = True,
                 steps_shown: int = HEADLINE_STEPS_SHOWN) -> str:
    """The main job: the paper's headline with the shipped policies, then the nominal gait.

    1. Gait ``rl_trajectory1`` on the plant with masses and inertias x 3: the original IO
       controller (nominal model) falls, the RL-enhanced controller (shipped policy
       ``scale3``) walks, the torque-bounded CLF-QP (nominal model) and the oracle (the
       plant's own model) beside them. Written to
       ``out`` (figure), ``<stem>_scale3.gif`` (animation) and ``<stem>_summary.md`` (table).
    2. The other shipped policies (scale 1.5, 45 N m) against the original: ``<stem>_rl.png``.
    3. The 0.75 m/s ``nominal`` gait on the nominal and the x1.5 plant: ``<stem>_nominal.png``,
       ``<stem>_stick.png``.
    """
    from rabbit_hzd.plotting import Trace, plot_stick_strip, plot_tracking
    from rabbit_hzd.walking import WalkConfig, walk

    out.parent.mkdir(parents=True, exist_ok=True)
    shown = max(1, min(steps_shown, steps))
    lines, md = _rl_demo(steps, out, shown, animation)

    gait = _load_gait("nominal")
    lines += ["", f"gait 'nominal': {gait.speed:.3f} m/s, step {gait.step_length:.3f} m, "
              f"{gait.duration:.3f} s, peak torque {gait.peak_torque:.1f} N m", DEMO_HEADER]
    traces = []
    reports = []
    for scale, controller in ((1.0, "io"), (1.5, "io"), (1.5, "oracle")):
        t0 = time.perf_counter()
        rep = walk(gait, WalkConfig(scale=scale, steps=steps, controller=controller))
        wall = time.perf_counter() - t0
        reports.append(rep)
        label = "nominal model" if scale == 1.0 else f"mass/inertia x {scale}"
        lines.append(_demo_row(label, controller, rep, wall))
        traces.append(Trace.from_report(rep, f"{label}, {controller}",
                                        **({"ls": "--"} if controller == "oracle" else {})))
    nominal_png = out.with_name(out.stem + "_nominal.png")
    plot_tracking(traces, steps_shown=shown, path=nominal_png,
                  title="nominal gait (0.75 m/s): original IO and oracle")
    strip = out.with_name(out.stem + "_stick.png")
    r0 = reports[0].result
    idx = np.linspace(0, np.searchsorted(r0.t, min(r0.t[-1], 3 * gait.duration)) - 1, 12).astype(int)
    plot_stick_strip(reports[0].extra["plant"], [r0.x[i] for i in idx], path=strip,
                     title="nominal gait, first three steps")
    written = [out, out.with_name(out.stem + "_rl.png"), nominal_png, strip]
    if animation:
        written.insert(1, out.with_name(out.stem + "_scale3.gif"))
    summary = out.with_name(out.stem + "_summary.md")
    write_text(summary, "\n".join(md + ["", "```", *lines, "```", ""]))
    written.append(summary)
    lines.append("wrote " + ", ".join(str(p) for p in written if p.exists()))
    return "\n".join(lines)


def _rl_demo(steps: int, out: Path, shown: int, animation: bool) -> tuple[list[str], list[str]]:
    """The paper's result with the shipped policies: where the original falls, RL-enhanced walks."""
    from rabbit_hzd.plotting import Trace, plot_tracking
    from rabbit_hzd.walking import WalkConfig, walk
    from rl.policy import shipped_policies

    from .controllers import resolve
    from .plots import animate

    gait = _load_gait("rl_trajectory1")
    lines = [f"gait 'rl_trajectory1': {gait.speed:.3f} m/s, peak torque {gait.peak_torque:.1f} N m "
             "(the RL experiments' trajectory 1; docs/rl_results.md)", DEMO_HEADER]
    md = ["# `make demo`: the RL-enhanced IO controller on RABBIT", "",
          f"Gait `rl_trajectory1` ({gait.speed:.2f} m/s), {steps} steps from x+, epsilon 0.1.", "",
          "| plant | controller | steps | stop reason | max \\|\\|y\\|\\| [rad] | peak \\|u\\| [N m] |",
          "|---|---|---|---|---|---|"]
    available = shipped_policies()
    cases = [(3.0, None, "scale3", ("io", "rl", "clf-qp", "oracle")),
             (1.5, None, "scale1.5", ("io", "rl", "clf-qp")), (1.0, 45.0, "sat45", ("io", "rl", "clf-qp"))]
    headline, others, reports3 = [], [], {}
    for scale, limit, name, controllers in cases:
        if name not in available:
            lines.append(f"(shipped policy {name!r} missing: its rows are skipped)")
            continue
        policies: dict = {}
        epsilon = resolve("rl:" + name, policies=policies).spec.epsilon
        for controller in controllers:
            spec = resolve("rl:" + name if controller == "rl" else controller, epsilon=epsilon,
                           torque_limit=limit, policies=policies).spec
            cfg = WalkConfig(scale=scale, steps=steps, controller=spec)
            t0 = time.perf_counter()
            rep = walk(gait, cfg)
            wall = time.perf_counter() - t0
            r = rep.result
            label = f"mass/inertia x {scale}" + (f", {limit:g} N m" if limit else "")
            ctl = "rl:" + name if controller == "rl" else controller
            lines.append(_demo_row(label, ctl, rep, wall))
            md.append(f"| {label} | {ctl} | {r.steps_completed} | {r.stop_reason} | "
                      f"{rep.max_tracking_error:.3g} | {rep.peak_torque:.1f} |")
            nice = {"io": "original IO", "rl": f"RL-enhanced ({name})", "oracle": "oracle",
                    "clf-qp": "CLF-QP"}[controller]
            style = ({"ls": "--", "color": "0.35"} if controller == "oracle" else
                     {"ls": ":", "color": "C2"} if controller == "clf-qp" else {})
            tr = Trace.from_report(rep, nice if scale == 3.0 else f"{label}: {nice}", **style)
            (headline if scale == 3.0 else others).append(tr)
            if scale == 3.0:
                reports3[controller] = rep
    if headline:
        plot_tracking(headline, steps_shown=shown, path=out,
                      title="masses and inertias x 3 (paper Fig. 2, right): original IO falls, "
                      "RL-enhanced walks")
        md += ["", f"![tracking error and torques]({out.name})"]
    if others:
        plot_tracking(others, steps_shown=shown, path=out.with_name(out.stem + "_rl.png"),
                      title="scale 1.5 and 45 N m (paper Figs. 2 left, 3): original IO and RL-enhanced")
    if animation and "rl" in reports3:
        gif = out.with_name(out.stem + "_scale3.gif")
        t_max = min(3.0, float(reports3["rl"].result.t[-1]))
        animate({"RL-enhanced (scale3 policy)": reports3["rl"],
                 "original IO controller": reports3["io"]}, t_max=t_max, fps=20, dpi=60, path=gif,
                title="masses and inertias x 3")
        md += ["", f"![animation]({gif.name})"]
    return lines, md
