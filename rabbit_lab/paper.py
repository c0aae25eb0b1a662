"""The paper's experiments on the shipped policies: the runs behind Figures 2-4 and the eigenvalue table.

Castaneda et al. (L4DC 2020), section 4.3, as reproduced here (``docs/rl_results.md``):

==========  ================================================================  ============
paper       experiment                                                        here
==========  ================================================================  ============
Fig. 2      masses/inertias x 1.5 and x 3: original IO, RL-enhanced, the      :func:`figure2`
            RL-enhanced with 105 / 155 N m at test time; 10 and 200 steps
table       dominant Poincare |lambda| of those runs (0.67 / 0.78 / 0.76 /    :func:`eigenvalue_rows`
            0.83 in the paper)
Fig. 3      nominal plant at 45 N m: original IO and the policy trained with  :func:`figure3`
            the limit
Fig. 4      phase portraits of trajectories 1-3; the scale-3 policy on the    :func:`figure4`
            untrained trajectories 2 and 3
==========  ================================================================  ============

Everything here runs the shipped policies (:func:`rl.policy.load_policy`); nothing trains.
``scripts/rl_experiments.py`` writes the tables, ``scripts/make_figures.py`` the figures, and the
notebooks ``03``-``06`` show both; :func:`read_results` reads the tables back so that a
figure's numbers can be checked against them.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rabbit_hzd.files import save_figure

__all__ = ["PAPER_DOMINANT_EIGENVALUE", "TRAINING_GAIT", "UNTRAINED_GAITS", "TEST_TORQUE_LIMIT",
           "MISMATCH_POLICY", "SATURATION_POLICY", "SATURATION_LIMIT", "STEPS", "Case", "run_case", "case_spec",
           "table_row",
           "analyze_case", "figure2_cases", "figure3_cases", "figure4_cases", "EigenRow",
           "eigenvalue_rows", "figure2", "figure3", "figure4", "plot_eigenvalue_rows",
           "read_results", "documented_row", "compare_with_results",
           "run_dir_of", "read_run_log", "plot_training_curves", "correction_along_orbit",
           "plot_learned_correction"]

PAPER_DOMINANT_EIGENVALUE = {(1.5, None): 0.67, (1.5, 105.0): 0.78, (3.0, None): 0.76,
                             (3.0, 155.0): 0.83}
"""The paper's dominant |lambda| of the RL-enhanced controller: (scale, test-time torque limit) -> value."""
TRAINING_GAIT = "rl_trajectory1"
"""The gait the policies were trained on (trajectory 1; chosen by the speed sweep of docs/rl_results.md)."""
UNTRAINED_GAITS = ("rl_trajectory2", "rl_trajectory3")
"""The paper's trajectories 2 and 3 (lower maximum hip height), never seen in training."""
TEST_TORQUE_LIMIT = {1.5: 105.0, 3.0: 155.0}
"""Torque limits applied at test time only, per mismatch scale [N m]."""
MISMATCH_POLICY = {1.5: "scale1.5", 3.0: "scale3"}
"""Shipped policy trained at each mismatch scale."""
SATURATION_POLICY = "sat45"
"""Shipped policy trained on the nominal plant with the 45 N m limit."""
SATURATION_LIMIT = 45.0
"""The paper's severe saturation [N m]."""
STEPS = 200
"""Steps walked by each run (the paper's long panel)."""


@dataclass(frozen=True)
class Case:
    """One closed-loop run of the paper's section 4.3."""

    label: str
    """Legend label."""
    gait: str
    """Shipped gait name."""
    scale: float
    """Plant mass/inertia scale."""
    torque_limit: float | None
    """Torque saturation [N m] (None: none)."""
    controller: str
    """'io' (original), 'rl' (RL-enhanced) or 'oracle'."""
    policy: str | None = None
    """Shipped policy name for controller 'rl'."""
    table_label: str = ""
    """The controller's name in docs/rl_results.md."""
    epsilon: float | None = None
    """psi_a epsilon [s]; None: 0.1, or the policy's for controller 'rl'."""

    @property
    def style(self) -> dict:
        """Line style: the oracle is the dashed reference."""
        return {"ls": "--", "color": "0.35"} if self.controller == "oracle" else {}


def case_spec(case: Case, policies: dict | None = None):
    """The :class:`~rabbit_hzd.walking.ControllerSpec` of ``case`` (:func:`rabbit_lab.controllers.resolve`):
    the RL-enhanced controller holds the learned terms for the policy's agent period and uses
    the policy's epsilon (0.1 for the shipped ones); the others use epsilon 0.1."""
    from .controllers import resolve

    name = f"rl:{case.policy}" if case.controller == "rl" else case.controller
    return resolve(name, epsilon=case.epsilon, torque_limit=case.torque_limit, policies=policies).spec


def run_case(case: Case, steps: int = STEPS, x0=None, record_every: int = 1,
             policies: dict | None = None):
    """Walk ``case`` for at most ``steps`` steps from x+ (or ``x0``); returns the WalkReport."""
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.walking import WalkConfig, walk

    cfg = WalkConfig(scale=case.scale, controller=case_spec(case, policies), steps=steps,
                     record_every=record_every)
    return walk(load_gait(case.gait), cfg, x0=x0)


def table_row(case: Case, steps: int = STEPS, *, poincare: bool = True, x0=None, record_every: int = 1,
              policies: dict | None = None) -> dict:
    """One row of a results table: :func:`run_case` (``WalkReport.summary()``) and, where every
    step was walked and ``poincare``, the dominant |lambda| and the fixed-point residual of
    :func:`analyze_case` (``dominant``, ``fixed_point_residual``: None otherwise)."""
    rep = run_case(case, steps, x0=x0, record_every=record_every, policies=policies)
    row = rep.summary()
    row["dominant"] = row["fixed_point_residual"] = None
    if poincare and rep.steps_completed == steps:
        an, _ = analyze_case(case, policies)
        if an is not None:
            row["dominant"] = an.dominant
            row["fixed_point_residual"] = an.fixed_point_residual
    return row


def analyze_case(case: Case, policies: dict | None = None):
    """Poincare analysis of ``case`` (:func:`poincare.analyze_gait`): ``(analysis or None, info)``."""
    from poincare import analyze_gait
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.walking import WalkConfig

    return analyze_gait(load_gait(case.gait), WalkConfig(scale=case.scale,
                                                         controller=case_spec(case, policies)))


def figure2_cases(scale: float) -> list[Case]:
    """Fig. 2 at ``scale`` (1.5 or 3): original, RL-enhanced, RL-enhanced with the test-time limit, oracle."""
    if scale not in MISMATCH_POLICY:
        raise ValueError(f"figure2_cases: scale must be one of {sorted(MISMATCH_POLICY)}, got {scale}")
    pol, lim = MISMATCH_POLICY[scale], TEST_TORQUE_LIMIT[scale]
    g = TRAINING_GAIT
    return [Case("original IO", g, scale, None, "io", table_label="original IO"),
            Case("RL-enhanced", g, scale, None, "rl", pol, "RL-enhanced"),
            Case(f"RL-enhanced, {lim:g} N m", g, scale, lim, "rl", pol, "RL-enhanced"),
            Case("oracle", g, scale, None, "oracle", table_label="oracle")]


def figure3_cases() -> list[Case]:
    """Fig. 3: the nominal plant at 45 N m, the original IO and the policy trained with the limit."""
    g, lim = TRAINING_GAIT, SATURATION_LIMIT
    return [Case(f"original IO, {lim:g} N m", g, 1.0, lim, "io", table_label="original IO"),
            Case(f"RL-enhanced ({SATURATION_POLICY}), {lim:g} N m", g, 1.0, lim, "rl",
                 SATURATION_POLICY, f"RL-enhanced ({SATURATION_POLICY})")]


def figure4_cases() -> list[Case]:
    """Fig. 4 (right): the scale-3 policy on the untrained trajectories 2 and 3, at scale 3."""
    pol = MISMATCH_POLICY[3.0]
    return [Case(f"RL-enhanced ({pol}) on {g}", g, 3.0, None, "rl", pol, f"RL-enhanced ({pol})")
            for g in UNTRAINED_GAITS]


@dataclass(frozen=True)
class EigenRow:
    """One row of the eigenvalue table."""

    case: Case
    """The run analysed."""
    eigenvalues: np.ndarray
    """Poincare eigenvalues, largest |lambda| first (empty when no periodic orbit was found)."""
    paper: float | None
    """The paper's dominant |lambda| (RL-enhanced rows only)."""
    note: str = ""
    """Why there is no orbit, when there is none."""

    @property
    def dominant(self) -> float | None:
        """Largest |lambda|, or None."""
        return float(np.abs(self.eigenvalues[0])) if len(self.eigenvalues) else None


def eigenvalue_rows(policies: dict | None = None, scales: Sequence[float] = (1.5, 3.0),
                    saturation: bool = True, limits: bool = True) -> list[EigenRow]:
    """Dominant Poincare |lambda| of the RL-enhanced controller (with and without the test-time
    limits), the saturation policy and the oracle, beside the paper's values.

    ``scales`` (of 1.5 and 3), ``limits`` (the rows with the test-time limits) and
    ``saturation`` (the 45 N m row) choose the rows."""
    policies = {} if policies is None else policies
    cases = []
    for scale in scales:
        c = figure2_cases(scale)
        cases += [c[1], c[2], c[3], replace(c[3], label=f"oracle, {TEST_TORQUE_LIMIT[scale]:g} N m",
                                            torque_limit=TEST_TORQUE_LIMIT[scale])] if limits else [c[1], c[3]]
    if saturation:
        cases.append(figure3_cases()[1])
    rows = []
    for case in cases:
        an, info = analyze_case(case, policies)
        paper = (PAPER_DOMINANT_EIGENVALUE.get((case.scale, case.torque_limit))
                 if case.controller == "rl" else None)
        rows.append(EigenRow(case, np.zeros(0, complex) if an is None else an.eigenvalues, paper,
                             "" if an is not None else info.get("error", "")))
    return rows


def _traces(reports: Sequence[tuple[Case, Any]]):
    from rabbit_hzd.plotting import Trace

    return [Trace.from_report(rep, case.label, **case.style) for case, rep in reports]


def figure2(scale: float, steps: int = STEPS, steps_shown: int = 10, reports=None, path=None):
    """The paper's Fig. 2 at ``scale``: ||y|| over 10 and over ``steps`` steps, torques over 10.

    ``reports`` (from an earlier call, ``[(case, WalkReport), ...]``) avoids re-running.
    Returns ``(figure, reports)``.
    """
    from rabbit_hzd.plotting import plot_tracking

    if reports is None:
        reports = [(c, run_case(c, steps)) for c in figure2_cases(scale)]
    fig = plot_tracking(_traces(reports), steps_shown=steps_shown, long_view=True, path=path,
                        title=f"paper Fig. 2, masses and inertias x {scale:g}: tracking error "
                        f"||y|| and joint torques (gait {TRAINING_GAIT})")
    return fig, reports


def figure3(steps: int = STEPS, steps_shown: int = 10, reports=None, path=None):
    """The paper's Fig. 3: nominal plant at 45 N m; where the original controller fell is marked."""
    from rabbit_hzd.plotting import plot_tracking

    if reports is None:
        reports = [(c, run_case(c, steps)) for c in figure3_cases()]
    fig = plot_tracking(_traces(reports), steps_shown=steps_shown, long_view=False, path=path,
                        title=f"paper Fig. 3, nominal plant, torques limited to {SATURATION_LIMIT:g} "
                        "N m: ||y|| and joint torques over 10 steps")
    return fig, reports


def figure4(steps: int = STEPS, steps_shown: int = 10, reports=None, path=None):
    """The paper's Fig. 4: phase portraits of trajectories 1-3 (left); the scale-3 policy on the
    untrained trajectories 2 and 3, ||y|| and torques over 10 steps (right)."""
    import matplotlib.pyplot as plt

    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.plotting import plot_tracking

    from .plots import plot_phase_portraits

    if reports is None:
        reports = [(c, run_case(c, steps)) for c in figure4_cases()]
    fig = plt.figure(figsize=(15, 8.5), layout="constrained")
    left, right = fig.subfigures(1, 2, width_ratios=(1, 2.1))
    ax = left.add_subplot(1, 1, 1)
    orbits = {}
    for k, name in enumerate((TRAINING_GAIT,) + UNTRAINED_GAITS):
        g = load_gait(name)
        orbits[f"trajectory {k + 1} ({name}, max hip {g.max_hip_height:.3f} m)"] = g.nodes_x
    plot_phase_portraits(orbits, ax=ax, title="phase portraits of the periodic orbits")
    plot_tracking(_traces(reports), steps_shown=steps_shown, long_view=False, fig=right,
                  title="scale-3 policy at scale 3 on the untrained trajectories")
    fig.suptitle("paper Fig. 4: untrained trajectories", fontsize=12)
    if path is not None:
        save_figure(fig, path, dpi=100)
    return fig, reports


def plot_eigenvalue_rows(rows: Sequence[EigenRow], path=None):
    """The eigenvalue table's spectra in the complex plane, with the unit circle."""
    from .plots import plot_eigenvalues

    ev = {f"{r.case.label}, scale {r.case.scale:g}": r.eigenvalues for r in rows if len(r.eigenvalues)}
    none = [f"{r.case.label}, scale {r.case.scale:g}" for r in rows if not len(r.eigenvalues)]
    paper = ", ".join(f"{v} (x{s:g}" + (f", {lim:g} N m)" if lim else ")")
                      for (s, lim), v in PAPER_DOMINANT_EIGENVALUE.items())
    fig = plot_eigenvalues(ev, title=f"Poincare eigenvalues of the return map\npaper's dominant |λ|: "
                           f"{paper}")
    if none:
        fig.axes[0].text(0.02, 0.98, "no periodic orbit (fell): " + "; ".join(none),
                         transform=fig.axes[0].transAxes, va="top", fontsize=7, color="C3")
    if path is not None:
        save_figure(fig, path, dpi=110)
    return fig


def read_results(path: str | Path) -> dict[str, list[dict[str, str]]]:
    """The tables of the RL results page's data (``docs/rl_results.json`` in the repository,
    written by ``scripts/rl_experiments.py``): section heading -> rows (column header -> the
    cell as printed). Used to check that a figure's numbers are the documented ones.

    Raises ``ValueError`` (naming the file) if it is not a results page of
    :mod:`rabbit_lab.pages`.
    """
    from rabbit_lab.pages import read_tables

    return read_tables(path)


def _section(results: dict, number: str) -> list[dict[str, str]]:
    for title, rows in results.items():
        if title.startswith(number + "."):
            return rows
    raise KeyError(f"docs/rl_results.md has no section {number} (regenerate it with "
                   "`python scripts/rl_experiments.py --runs docs/rl_runs`)")


def documented_row(results: dict, case: Case) -> dict[str, str] | None:
    """The row of ``read_results()`` that documents ``case`` (None if the tables have none)."""
    lim = "none" if case.torque_limit is None else str(case.torque_limit)
    if case.gait != TRAINING_GAIT:
        rows = [r for r in _section(results, "4") if r.get("gait") == case.gait
                and r.get("controller") == case.table_label]
    elif case.scale == 1.0 and case.torque_limit == SATURATION_LIMIT:
        rows = [r for r in _section(results, "3") if r.get("controller") == case.table_label]
    else:
        rows = [r for r in _section(results, "2") if r.get("scale") == str(float(case.scale))
                and r.get("controller") == case.table_label
                and r.get("torque limit [N m]") == lim]
    return rows[0] if rows else None


def compare_with_results(case: Case, report, results: dict, dominant: float | None = None,
                         check_dominant: bool = False) -> list[str]:
    """Where a run's numbers differ from docs/rl_results.md, as printed there (empty: they agree).

    Compared: steps walked, stop reason, RMS ||y|| over 10 steps (3 significant digits),
    peak |u| (0.1 N m) and, with ``check_dominant``, the dominant |lambda| (3 decimals; None
    for no periodic orbit, printed as a dash). ``report`` None compares the eigenvalue only.
    """
    row = documented_row(results, case)
    if row is None:
        return [f"{case.label} (scale {case.scale:g}, {case.gait}): not in docs/rl_results.md"]

    def fmt(v, spec):
        return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)

    measured = {}
    if report is not None:
        s = report.summary()
        measured = {"steps / 200": str(s["steps_completed"]), "stop": s["stop_reason"],
                    "RMS ||y|| 10 steps": fmt(s["rms_tracking_error_10_steps"], ".3g"),
                    "peak |u| [N m]": fmt(s["peak_torque"], ".1f")}
    if check_dominant:
        if "dominant |λ|" not in row:
            return [f"{case.label}: docs/rl_results.md gives no dominant |λ| for it"]
        measured["dominant |λ|"] = fmt(dominant, ".3f")
    if not measured:
        raise ValueError("compare_with_results: nothing to compare (give a report or check_dominant)")
    where = f"{case.label} (scale {case.scale:g}, {case.gait})"
    missing = [f"{where}: docs/rl_results.md has no column {k!r}" for k in measured if k not in row]
    return missing + [f"{where}: {k} is {v}, docs/rl_results.md says {row[k]}"
                      for k, v in measured.items() if k in row and row[k] != v]


def run_dir_of(policy, runs: str | Path) -> Path:
    """The run directory a shipped policy came from.

    A policy trained by a recipe (:mod:`rl.recipes`; its card holds ``recipe`` and ``seed``)
    comes from ``RECIPE/seedS`` (the layout of ``python -m rl train --recipe NAME --seeds ...``);
    an older card's ``scripts/train_rabbit_policies.py run SETTING --seed S [--tag=T]`` command
    from ``SETTING-sS T``.
    """
    import shlex

    if isinstance(policy.card.get("recipe"), dict):
        return Path(runs) / str(policy.card["recipe"]["name"]) / f"seed{int(policy.card.get('seed', 0))}"

    argv = shlex.split(policy.card.get("command", ""))
    if "run" not in argv:
        raise ValueError(f"policy {policy.name!r}: its card's command is not a "
                         "train_rabbit_policies.py run (no run directory to read)")
    setting = argv[argv.index("run") + 1]
    seed = argv[argv.index("--seed") + 1] if "--seed" in argv else "0"
    tag = next((a.split("=", 1)[1] for a in argv if a.startswith("--tag=")), "")
    if "--tag" in argv:
        tag = argv[argv.index("--tag") + 1]
    return Path(runs) / f"{setting}-s{seed}{tag}"


def read_run_log(run_dir: str | Path) -> dict[str, np.ndarray]:
    """A training run's log: the walking evaluations and the training-episode returns.

    Returns arrays ``step``, ``wall_min`` (training wall time [min]), ``walked`` (steps walked
    from x+ of 200), ``rms_y`` (RMS ||y|| of that walk [rad]) and, from ``evals.csv``,
    ``return_step`` and ``mean_return`` (mean return of 3 one-step training episodes).
    """
    import csv
    import json

    run_dir = Path(run_dir)
    path = run_dir / "evals.jsonl"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no walking evaluations (is {run_dir} a run directory of "
                                "scripts/train_rabbit_policies.py?)")
    evs = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    out = {"step": np.array([e["step"] for e in evs], float),
           "wall_min": np.array([e["wall_s"] / 60.0 for e in evs]),
           "walked": np.array([e["walked"][0] for e in evs], float),
           "rms_y": np.array([e.get("rms_y", np.nan) for e in evs], float)}
    ret = run_dir / "evals.csv"
    rows = []
    if ret.exists():
        with open(ret) as fh:
            rows = [(float(r["step"]), float(r["mean_return"])) for r in csv.DictReader(fh)]
    out["return_step"] = np.array([r[0] for r in rows])
    out["mean_return"] = np.array([r[1] for r in rows])
    return out


def plot_training_curves(logs: dict[str, dict[str, np.ndarray]], path=None):
    """Steps walked from x+ and the training return against environment steps, one line per run."""
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, layout="constrained")
    for k, (name, log) in enumerate(logs.items()):
        c = f"C{k}"
        ax.plot(log["step"] / 1e3, log["walked"], marker=".", lw=1, color=c,
                label=f"{name} ({log['wall_min'][-1]:.1f} min in all)")
        if len(log["return_step"]):
            ax2.plot(log["return_step"] / 1e3, log["mean_return"], lw=1, color=c, label=name)
    ax.set_ylabel("steps walked from x+ (of 200)")
    ax.set_title("walking evaluation of each checkpoint (every 5000 environment steps)", fontsize=9)
    ax2.set_ylabel("training return (3 one-step episodes)")
    ax2.set_xlabel("environment steps [thousands] (one step = one 10 ms agent period)")
    ax.legend(fontsize=8)
    for a in (ax, ax2):
        a.grid(alpha=0.3)
    fig.suptitle("training curves of the shipped policies", fontsize=11)
    if path is not None:
        save_figure(fig, path, dpi=100)
    return fig


def correction_along_orbit(policy, gait_name: str = TRAINING_GAIT, scale: float | None = None):
    """Learned and exact correction along the gait's nodes.

    The exact correction of a plant with masses and inertias x s is
    alpha* = (s - 1) (L_g L_f y)^-1 (nominal model) and beta* = -(s - 1) (L_g L_f y)^-1 L_f^2 y
    (:func:`rl.rabbit_env.exact_correction`). Returns arrays ``theta`` (N) [rad],
    ``gain``, ``gain_exact`` (the gain alpha(x), N x 4 x 4) [N m s^2/rad] and ``beta``,
    ``beta_exact`` (N x 4) [N m].
    """
    from rabbit_hzd import IOController
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.kinematics import stance_leg_angle
    from rl.rabbit_env import exact_correction

    gait = load_gait(gait_name)
    scale = float(policy.env_kwargs.get("scale", 1.0)) if scale is None else scale
    ctl = IOController(gait)
    gains, be, gains_exact, bes = [], [], [], []
    for x in gait.nodes_x:
        gain, beta = policy.correction(x)
        gain_s, beta_s = exact_correction(ctl, x, scale)
        gains.append(gain), be.append(beta), gains_exact.append(gain_s), bes.append(beta_s)
    return {"theta": np.array([stance_leg_angle(x[:7]) for x in gait.nodes_x]),
            "gain": np.array(gains), "gain_exact": np.array(gains_exact),
            "beta": np.array(be), "beta_exact": np.array(bes), "scale": scale}


def plot_learned_correction(corr: dict, title: str = "", path=None):
    """beta (4 panels) and ||alpha||_F along the orbit: learned (solid) against exact (dashed)."""
    import matplotlib.pyplot as plt

    from rabbit_hzd.plotting import TORQUE_NAMES

    fig, axes = plt.subplots(1, 5, figsize=(15, 3.2), layout="constrained")
    th = corr["theta"]
    for j in range(4):
        ax = axes[j]
        ax.plot(th, corr["beta"][:, j], "-", color="C0", label="learned β")
        ax.plot(th, corr["beta_exact"][:, j], "--", color="k", label="exact β*")
        ax.set_title(f"β for {TORQUE_NAMES[j]}", fontsize=9)
        ax.set_ylabel("[N m]")
    ax = axes[4]
    ax.plot(th, np.linalg.norm(corr["gain"], axis=(1, 2)), "-", color="C1", label="learned ||α||_F")
    ax.plot(th, np.linalg.norm(corr["gain_exact"], axis=(1, 2)), "--", color="k",
            label="exact ||α*||_F")
    ax.set_title("||α||_F", fontsize=9)
    ax.set_ylabel("[N m s²/rad]")
    for ax in axes:
        ax.set_xlabel("θ [rad]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title or f"learned against exact correction along the orbit (scale {corr['scale']:g})",
                 fontsize=11)
    if path is not None:
        save_figure(fig, path, dpi=100)
    return fig
