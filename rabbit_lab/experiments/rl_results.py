"""The paper's RL results (section 4.3, figures 2-4, the eigenvalue table), reproduced; writes docs/rl_results.json
and renders docs/rl_results.md from it (:mod:`rabbit_lab.pages`).

Run: ``python scripts/rl_experiments.py [--runs runs/rabbit] [--out docs/rl_results.md] [--no-sweep] [--render]``

1. The training gait: a speed sweep of minimum-torque gaits (``bezier_gaits optimize``)
   with the original IO controller at scales 1.5 and 3 and at 45 N m, and the oracle at
   1.5 / 105 N m and 3 / 155 N m; the chosen speed is the one where all the paper's
   baseline statements hold (see the text written with the table).
2. Scales 1.5 and 3: the original IO controller, the RL-enhanced controller (shipped
   policies ``scale1.5``, ``scale3``, trained without saturation), the same with 105 /
   155 N m at test time, and the oracle: steps walked (of 200), RMS ||y|| over 10 and
   200 steps, peak torque, and the dominant Poincare |lambda| next to the paper's.
3. Scale 1 at 45 N m: the original and the ``sat45`` policy (trained with the limit).
4. Untrained trajectories: the ``scale3`` policy on ``rl_trajectory2`` and ``rl_trajectory3``.
5. The learned alpha, beta against the exact correction along the orbit.
6. With ``--runs``: training time to the first 200-step checkpoint over seeds, and the
   training curves (``docs/rl_training.png``).
7. Perturbed starts: each shipped policy from 10 perturbed post-impact states.
8. ``python -m rl quality`` of each shipped policy (``docs/rl_quality.json``) beside the v1 policies.
9. The ablation (``docs/rl_ablation.json``, ``python scripts/rl_ablation.py``).
10. Past the paper's limitation (issue 27): the smallest torque limit at scale 1 at which a policy
   walks 200 steps (the experiment policy ``sat40`` beside ``sat45``, the IO controller and the oracle),
   and the largest uniform scale: the curriculum recipe ``scale8`` over seeds (``docs/rl_runs/curriculum/scale8``,
   its ``scale3`` parents beside it), the method from scratch at scale 8 (``docs/rl_runs/curriculum/scale3-at8``)
   and ``scale3``'s actor with the box of larger scales.
11. One correction for a family of plants (issue 27): the family measure of ``docs/family_quality.json``
   (``python scripts/family_quality_report.py``), its tables and figures; the seeds of recipe ``family``
   (``docs/rl_runs/family/family/seedS``: each run's state and evaluations and ``test.json``, its
   ``--seed-test``), the sweep of its penalty on beta and its ``--lag-check`` (``docs/rl_runs/family``).

Nothing here trains; the numbers are those of the shipped policies and the run directories.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rabbit_hzd import RabbitModel
from rabbit_hzd.controllers import named_controller
from rabbit_hzd.files import save_figure, write_text
from rabbit_hzd.gait import load_gait
from rabbit_hzd.states import perturb_post_impact
from rabbit_hzd.walking import WalkConfig, walk
from rabbit_lab.experiments import command_line
from rabbit_lab.pages import Page, rerender
from rabbit_lab.paper import PAPER_DOMINANT_EIGENVALUE as PAPER_EIG
from rabbit_lab.paper import Case, table_row
from rl.policy import load_policy, shipped_policies

SWEEP_SPEEDS = (1.1, 1.2, 1.25, 1.26, 1.27, 1.28, 1.3, 1.4)
SWEEP_STEPS = 50
STEPS = 200


def fmt(v, spec=".3g"):
    return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def run_row(gait, scale, limit, controller, policy=None, poincare=True, steps=STEPS, x0=None):
    """One table row (:func:`rabbit_lab.paper.table_row`, the figures' runs)."""
    case = Case("", gait.name, scale, limit, controller, policy.name if policy else None)
    return table_row(case, steps, poincare=poincare, x0=x0,
                     policies={policy.name: policy} if policy else None)


def gait_sweep(lines):
    lines.section("1. The training gait")
    lines += ["",
              "The shipped 0.75 m/s nominal gait (peak 19.7 N m) does not reproduce the paper's",
              "setting: there the original controller walks indefinitely at scale 1.5, and the",
              "paper's 45 / 105 / 155 N m limits never bind (docs/results.md). The sweep below",
              "optimizes a minimum-torque gait at each speed (`python -m bezier_gaits optimize",
              f"--speed V`) and walks {SWEEP_STEPS} steps with epsilon = 0.1 (a + f (reason): a steps",
              "walked, then a fall a fraction f into the next step).", ""]
    table = lines.table(["speed [m/s]", "peak torque [N m]", "max hip [m]", "original 1.5", "original 3",
                         "original 1 / 45 N m", "oracle 1.5 / 105 N m", "oracle 3 / 155 N m"])
    with tempfile.TemporaryDirectory() as tmp:
        for v in SWEEP_SPEEDS:
            path = Path(tmp) / f"g{v}.json"
            subprocess.run([sys.executable, "-m", "bezier_gaits", "optimize", "--speed", str(v),
                            "--quiet", "-o", str(path)], check=True, capture_output=True)
            g = load_gait(path)
            cells, runs = [], []
            for scale, lim, ctl in ((1.5, None, "io"), (3.0, None, "io"), (1.0, 45.0, "io"),
                                    (1.5, 105.0, "oracle"), (3.0, 155.0, "oracle")):
                r = walk(g, WalkConfig(scale=scale, controller=named_controller(ctl, torque_limit=lim),
                                       steps=SWEEP_STEPS)).result
                last = r.impact_times[-1] if len(r.impact_times) else 0.0
                frac = (r.t[-1] - last) / g.duration
                cells.append(f"{r.steps_completed}" if r.steps_completed == SWEEP_STEPS else
                             f"{r.steps_completed} + {frac:.2f} ({r.stop_reason})")
                runs.append({"scale": scale, "torque_limit": lim, "controller": ctl,
                             "steps_completed": r.steps_completed, "fraction_of_next_step": frac,
                             "stop_reason": r.stop_reason})
            table.row([str(v), f"{g.peak_torque:.1f}", f"{g.max_hip_height:.3f}", *cells],
                      {"speed": v, "peak_torque": g.peak_torque, "max_hip_height": g.max_hip_height,
                       "runs": runs})
            print(v, cells, flush=True)
    lines += ["",
              "Chosen: 1.26 m/s (`rl_trajectory1`, peak 59.9 N m), the slowest speed of the sweep",
              "at which all of the paper's baseline statements hold at once: the original",
              "controller falls at scale 1.5 (at 96 % of the first step: it works for most of a",
              "step, the paper's stated condition for training) and at scale 3 (about half-way",
              "through the first step), it falls at 45 N m on the nominal plant after at most two",
              "completed steps, and the oracle walks at 1.5 / 105 N m and 3 / 155 N m (155 N m",
              "binds: unsaturated the oracle needs more at scale 3, table 2; 105 N m binds for the",
              "RL-enhanced controller at 1.5). At 1.25 m/s the original still walks 5 steps at 45 N m; from 1.28",
              f"m/s the oracle falls within {SWEEP_STEPS} steps at 3 / 155 N m. Trajectories 2 and 3 keep the speed",
              "and lower the maximum hip height by 0.014 m and 0.059 m, as the nominal library's",
              "trajectory2 and trajectory3 do for the 0.75 m/s gait. epsilon stays 0.1.", ""]


class ResultsPage(Page):
    """The page under construction, with what its later sections read of the earlier ones."""

    def __init__(self, title: str):
        super().__init__(title)
        self.measured: dict = {}
        """Rows measured by the tables, for the comparison with the paper (key: setting tuple)."""
        self.quality: dict = {}
        """The ``rl quality`` result of each shipped policy (filled by :func:`quality_table`)."""


def _row_data(r: dict) -> dict:
    """The scalar measures of a :func:`rabbit_lab.paper.table_row` (the per-step lists left out)."""
    return {k: v for k, v in r.items() if v is None or isinstance(v, (bool, int, float, str, np.floating,
                                                                     np.integer))}


def main_table(lines, policies):
    gait = load_gait("rl_trajectory1")
    lines.section("2. Model-plant mismatch (paper figure 2 and the eigenvalue table)")
    lines += ["",
              f"Gait `rl_trajectory1`, epsilon 0.1, a 0.9, {STEPS} steps from x+, RK4 1 ms; the",
              "RL-enhanced controller holds alpha, beta for its agent period (10 ms). Torque limits",
              "of the RL rows are applied at test time only (the policies were trained without).",
              "Poincare |lambda|: dominant eigenvalue magnitude of the return map on the",
              "post-impact surface (only where the run completed every step).", ""]
    table = lines.table(["scale", "controller", "torque limit [N m]", "steps / 200", "stop",
                         "RMS ||y|| 10 steps", "RMS ||y|| 200 steps", "peak |u| [N m]", "dominant |λ|",
                         "paper |λ|"])
    for scale, lim in ((1.5, 105.0), (3.0, 155.0)):
        name = "scale1.5" if scale == 1.5 else "scale3"
        pol = policies.get(name)
        cases = [("original IO", "io", None, None), ("RL-enhanced", "rl", None, pol),
                 ("RL-enhanced", "rl", lim, pol), ("oracle", "oracle", None, None),
                 ("oracle", "oracle", lim, None)]
        for label, ctl, limit, p in cases:
            if ctl == "rl" and p is None:
                table.row([str(scale), label, str(limit or 'none'), "(no shipped policy)"])
                continue
            r = run_row(gait, scale, limit, ctl, policy=p)
            lines.measured[(ctl, scale, limit)] = r
            paper = PAPER_EIG.get((scale, limit)) if ctl == "rl" else None
            table.row([str(scale), label, str(limit or 'none'), str(r['steps_completed']), r['stop_reason'],
                       fmt(r['rms_tracking_error_10_steps']), fmt(r['rms_tracking_error_200_steps']),
                       fmt(r['peak_torque'], '.1f'), fmt(r['dominant'], '.3f'), fmt(paper, '.2f')],
                      {**_row_data(r), "scale": scale, "torque_limit": limit, "controller": ctl,
                       "policy": p.name if p else None, "paper_dominant": paper})
            print(table.rows[-1]["cells"], flush=True)
    lines.append("")


def saturation_table(lines, policies):
    gait = load_gait("rl_trajectory1")
    lines.section("3. Torque saturation without mismatch (paper figure 3)")
    lines += ["",
              "Nominal plant, 45 N m limit (0.75 x the gait's peak torque of 59.9 N m); the `sat45`",
              "policy was trained with the limit.", ""]
    table = lines.table(["controller", "steps / 200", "stop", "RMS ||y|| 10 steps", "peak |u| [N m]",
                         "dominant |λ|"])
    for label, ctl, p in (("original IO", "io", None), ("RL-enhanced (sat45)", "rl", policies.get("sat45"))):
        if ctl == "rl" and p is None:
            table.row([label, "(no shipped policy)"])
            continue
        r = run_row(gait, 1.0, 45.0, ctl, policy=p)
        lines.measured[(ctl, 1.0, 45.0)] = r
        table.row([label, str(r['steps_completed']), r['stop_reason'], fmt(r['rms_tracking_error_10_steps']),
                   fmt(r['peak_torque'], '.1f'), fmt(r['dominant'], '.3f')],
                  {**_row_data(r), "scale": 1.0, "torque_limit": 45.0, "controller": ctl,
                   "policy": p.name if p else None})
        print(table.rows[-1]["cells"], flush=True)
    lines.append("")


def untrained_table(lines, policies):
    pol = policies.get("scale3")
    lines.section("4. Untrained trajectories (paper figure 4)")
    lines += ["",
              "The `scale3` policy (trained on `rl_trajectory1`, its action map kept) on scale 3",
              "following gaits it was not trained on; the original and the oracle for reference.", ""]
    table = lines.table(["gait", "max hip [m]", "controller", "steps / 200", "stop", "RMS ||y|| 10 steps",
                         "peak |u| [N m]"])
    for name in ("rl_trajectory1", "rl_trajectory2", "rl_trajectory3"):
        g = load_gait(name)
        for label, ctl, p in (("original IO", "io", None), ("RL-enhanced (scale3)", "rl", pol),
                              ("oracle", "oracle", None)):
            if ctl == "rl" and p is None:
                continue
            r = run_row(g, 3.0, None, ctl, policy=p, poincare=False)
            lines.measured[("untrained", ctl, name)] = r
            table.row([name, f"{g.max_hip_height:.3f}", label, str(r['steps_completed']), r['stop_reason'],
                       fmt(r['rms_tracking_error_10_steps']), fmt(r['peak_torque'], '.1f')],
                      {**_row_data(r), "gait": name, "max_hip_height": g.max_hip_height, "scale": 3.0,
                       "controller": ctl, "policy": p.name if p else None})
            print(table.rows[-1]["cells"], flush=True)
    lines.append("")


def correction_table(lines, policies):
    from rabbit_hzd import IOController
    from rl.rabbit_env import exact_correction

    gait = load_gait("rl_trajectory1")
    ctl = IOController(gait)
    lines.section("5. Learned against exact correction")
    lines += ["",
              "Along the gait's nodes: relative error ||alpha - alpha*||_F / ||alpha*||_F and",
              "||beta - beta*|| / ||beta*|| of the learned terms against the exact correction of the",
              "plant's scale (alpha* = (s-1)(LgLf y)^-1, beta* = -(s-1)(LgLf y)^-1 Lf^2 y), medians over",
              "the nodes (on the orbit v = 0, so beta is the whole torque the learned term adds there).", ""]
    table = lines.table(["policy", "median rel. error alpha", "median rel. error beta"])
    for name, scale in (("scale1.5", 1.5), ("scale3", 3.0)):
        pol = policies.get(name)
        if pol is None:
            continue
        ea, eb = [], []
        for x in gait.nodes_x:
            al, be = pol.correction(x)
            als, bes = exact_correction(ctl, x, scale)
            ea.append(np.linalg.norm(al - als) / np.linalg.norm(als))
            eb.append(np.linalg.norm(be - bes) / np.linalg.norm(bes))
        table.row([name, f"{np.median(ea):.2f}", f"{np.median(eb):.2f}"],
                  {"policy": name, "scale": scale, "alpha_rel_error": float(np.median(ea)),
                   "beta_rel_error": float(np.median(eb))})
    lines.append("")


def differences(lines):
    """Where the measurements agree with the paper and where they do not (from the tables)."""
    def walked(key):
        r = lines.measured.get(key)
        return None if r is None else (r["steps_completed"], r["stop_reason"], r.get("dominant"),
                                       r["peak_torque"])

    lines.section("Against the paper")
    lines += [""]
    for (scale, limit), paper in PAPER_EIG.items():
        w = walked(("rl", scale, limit))
        if w is None:
            continue
        n, why, lam, _ = w
        what = f"RL-enhanced, scale {scale:g}" + (f", {limit:g} N m at test time" if limit else "")
        if n == STEPS:
            lines.append(f"- {what}: walks {STEPS} steps, dominant |lambda| {lam:.3f} "
                         f"(paper {paper}): {'agrees' if lam is not None and lam < 1 else 'differs'}"
                         " in kind (stable walking), not in value.")
        else:
            lines.append(f"- {what}: **does not reproduce** the paper's stable walking (|lambda| "
                         f"{paper}): falls after {n} steps ({why}).")
    rl3, or3 = walked(("rl", 3.0, None)), walked(("oracle", 3.0, None))
    rl3lim = walked(("rl", 3.0, 155.0))
    io15, io3 = walked(("io", 1.5, None)), walked(("io", 3.0, None))
    ordinal = {1: "first", 2: "second", 3: "third", 4: "fourth", 5: "fifth"}
    rl15, or15 = walked(("rl", 1.5, None)), walked(("oracle", 1.5, None))
    if rl3 and or3 and rl15 and or15:
        lines.append(f"- Torques: the paper's RL-enhanced controller needs no more torque than the original; "
                     f"here it peaks at {rl15[3]:.0f} N m at scale 1.5 and {rl3[3]:.0f} N m at scale 3, "
                     f"against the oracle's {or15[3]:.0f} and {or3[3]:.0f} N m"
                     + (" (the original falls in the first step, so its torques are not comparable)"
                        if io15 and io3 and io15[0] == io3[0] == 0 else "")
                     + ". The peaks come right after the impacts (`docs/figures/fig2_scale3.png`; "
                     "`make demo` plots them in `demo_output/walking.png`)"
                     + (f"; limited to 155 N m at test time, the scale-3 policy falls in its "
                        f"{ordinal.get(rl3lim[0] + 1, f'step {rl3lim[0] + 1}')} step ({rl3lim[1]})."
                        if rl3lim and rl3lim[0] < STEPS else "."))
    sat = walked(("rl", 1.0, 45.0))
    if sat:
        lines.append(f"- Saturation at 45 N m without mismatch: the RL-enhanced controller walks {sat[0]} "
                     f"of {STEPS} steps (paper: 10 shown); the original falls after "
                     f"{walked(('io', 1.0, 45.0))[0]} completed steps.")
    t2, t3 = walked(("untrained", "rl", "rl_trajectory2")), walked(("untrained", "rl", "rl_trajectory3"))
    if t2 and t3:
        verdict = "agrees" if t2[0] == STEPS and t3[0] < STEPS else "**does not reproduce** the paper"
        lines.append(f"- Untrained trajectories (paper: trajectory 2 tracked indefinitely, 3 not): the "
                     f"scale-3 policy walks {t2[0]} steps on trajectory 2 and {t3[0]} on trajectory 3: "
                     f"{verdict}.")
    q = lines.quality
    if q.get("scale3") and q.get("scale1.5"):
        lines.append(f"- The learned correction against the exact one (section 8): the torque it adds is "
                     f"{q['scale1.5']['added_torque_rel_error']:.2f} / {q['scale3']['added_torque_rel_error']:.2f} "
                     "(scale 1.5 / 3, median relative error along the policy's own walk) from the exact "
                     "correction's; alpha and beta alone are not identified by the loss and differ more "
                     f"({q['scale3']['alpha_rel_error']:.2f} and {q['scale3']['beta_rel_error']:.2f} at scale 3).")
    lines.append("")


def perturbed_table(lines, policies):
    lines.section("7. Perturbed starts")
    lines += ["",
              "Each shipped policy from 10 perturbed post-impact states (Gaussian noise of std",
              "0.01 rad on the joint angles and 0.05 rad/s on the rates, projected onto the",
              "post-impact surface; `simulate --perturb` uses the same helper), 200 steps each.", ""]
    table = lines.table(["policy", "setting", "steps walked (10 starts)"])
    for name, pol in policies.items():
        kw = pol.env_kwargs
        gait = load_gait(kw["gait"])
        lim = kw.get("torque_limit")
        lim = None if lim is None else float(np.max(lim))
        walked = []
        for seed in range(10):
            x0 = perturb_post_impact(RabbitModel(gait.params), gait.x_plus, (0.01, 0.05),
                                     np.random.default_rng(seed))
            r = run_row(gait, kw["scale"], lim, "rl", policy=pol, poincare=False, x0=x0)
            walked.append(r["steps_completed"])
        table.row([name, f"scale {kw['scale']}, limit {lim or 'none'}", str(walked)],
                  {"policy": name, "scale": kw["scale"], "torque_limit": lim, "seeds": list(range(10)),
                   "steps_completed": walked})
        print(table.rows[-1]["cells"], flush=True)
    lines.append("")


LIMIT_LADDER = (45.0, 42.0, 40.0, 38.0, 36.0, 35.0)
"""Section 8: the torque limits [N m] tried at scale 1 (200 steps from x+)."""


def limits_section(lines, policies) -> None:
    """Section 8: past the paper's limitation (issue 27's goal 2)."""
    from rabbit_lab.controllers import resolve
    from rl.policy import experiment_policies, load_policy

    gait = load_gait("rl_trajectory1")
    lines.section("10. Past the paper's limitation")
    lines += ["", "The paper's conclusion: training needs \"the original IO controller to work for a significant part "
              "of a walking step\". Two ways past it (issue 27):", "",
              f"**The smallest torque limit** at scale 1 on `rl_trajectory1` at which a policy walks {STEPS} steps "
              "from "
              "x+ (the goal: 40 N m or less). `sat40` is an experiment policy (`rl/policies/experiments`): `sat45`'s "
              "recipe at 40 N m (`python -m rl train --recipe sat40 --seed 1`; seed 0's selected checkpoint walks "
              "the same 200 steps from x+ but only 2 of its 4 perturbed starts).", ""]
    names = [n for n in ("sat45", "sat40") if n in policies or n in experiment_policies()]
    table = lines.table(["controller"] + [f"{lim:g} N m" for lim in LIMIT_LADDER] + ["smallest walking"])
    smallest = {}
    for label in ["io", "oracle"] + [f"rl:{n}" for n in names]:
        cells = []
        for lim in LIMIT_LADDER:
            spec = (named_controller(label, torque_limit=lim) if label in ("io", "oracle")
                    else resolve(label, torque_limit=lim, policies={label[3:]: policies.get(label[3:]) or
                                                                     load_policy(label[3:])}).spec)
            r = walk(gait, WalkConfig(controller=spec, steps=STEPS)).result
            cells.append(r.steps_completed)
        ok = [lim for lim, n in zip(LIMIT_LADDER, cells) if n >= STEPS]
        smallest[label] = min(ok) if ok else None
        table.row([label, *[str(c) for c in cells], fmt(smallest[label], "g")],
                  {"controller": label, "limits": list(LIMIT_LADDER), "steps_completed": cells,
                   "smallest": smallest[label]})
        print(table.rows[-1]["cells"], flush=True)
    from rabbit_hzd.controllers import PolicyCorrection, parse

    best = min((v for k, v in smallest.items() if isinstance(parse(k).correction, PolicyCorrection) and v is not None),
               default=None)
    lines += ["", f"Smallest limit a policy walks {STEPS} steps at: {fmt(best, 'g')} N m "
              f"({'met' if best is not None and best <= 40 else 'missed'}: the goal is 40 N m or less).", ""]
    lines.data["smallest_torque_limit"] = best


REBOX_SCALES = (3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 30.0, 100.0)
"""Section 10: the uniform scales at which scale3's actor is tried with the box of each scale."""


def reboxed(policy, scale: float):
    """``policy`` (a uniform-scale specialist) with the default action box of another uniform ``scale``:
    the same actions, read as (s - 1) / (s_train - 1) times its corrections."""
    from rl.policy import Policy
    from rl.rabbit_env import RabbitIOEnv

    kw = {k: v for k, v in policy.env_kwargs.items() if k not in ("action_scale", "loss_scale")}
    env = RabbitIOEnv(**dict(kw, scale=float(scale)))
    card = dict(policy.card, env_kwargs=env.resolved_kwargs())
    return Policy(policy.layers, policy.obs_mean, policy.obs_std, card, name=f"{policy.name}@{scale:g}")


def scale_section(lines, policies, cur: Path) -> None:
    """Section 10, continued: the largest uniform scale (issue 27's goal 2), the curriculum recipe ``scale8``
    over seeds (its run directories under ``cur/scale8``, the ``scale3`` parents under ``cur/scale3``, the
    method from scratch at scale 8 under ``cur/scale3-at8``; the repository's are ``docs/rl_runs/curriculum``)
    and scale3's actor re-boxed at larger scales."""
    from rl.quality import core_measures
    from rl.recipes import get_recipe
    from rl.selection import _hold_of
    from rl.walk_eval import walk_score

    rec = get_recipe("scale8")
    lines += [f"**The largest scale** at which a recipe (a curriculum over the scale allowed) gets {STEPS}-step "
              "walkers meeting the 20-step quality goals in 3 of 3 seeds (the goal: 8 or more). The method's box "
              "is sized by the plant's scale: 1.5 times the exact correction's largest entries, and the exact "
              "correction of a uniform scale s is (s - 1) times the model's terms (alpha* = (s - 1) A^-1, beta* = "
              "-(s - 1) A^-1 b). In the normalized action the exact correction is therefore the same at every "
              "uniform scale (tested), and a plant whose masses are s times the model's moves under u as the "
              "model under u / s. The curriculum recipe `scale8` (`rl.recipes.EXPERIMENTS`) starts from `scale3`'s "
              f"selected agent of the same seed and trains {rec.steps} steps at scale 8, where the original IO "
              "controller falls 34 % into its first step: `python scripts/train_rabbit_policies.py run scale8 "
              "--seed S` (which trains `scale3` first).", ""]
    t = lines.table(["seed", "scale3 stage [min]", "scale8 stage [min]", "first goals at 8: steps",
                     "selected step", "starts walked", "loss / exact", "saturated", "mean / oracle", "peak / oracle",
                     "du error", "goals"])
    met = 0
    seeds = sorted((cur / "scale8").glob("seed*/state.json"))
    for st_path in seeds:
        st = json.loads(st_path.read_text())
        parent = st_path.parent.parent.parent / "scale3" / st_path.parent.name / "state.json"
        pst = json.loads(parent.read_text()) if parent.exists() else {}
        best = st.get("best") or {}
        m = best.get("measures") or {}
        fg = st.get("first_core_goals")
        ok = bool(best.get("success") and m.get("core_goals_met"))
        met += ok
        pw = pst.get("wall_s")
        t.row([str(st["seed"]), fmt(pw / 60 if pw is not None else None, ".1f"), fmt(st["wall_s"] / 60, ".1f"),
               str(fg["step"]) if fg else "none", str(best.get("step", "—")),
               f"{sum(n >= STEPS for n in best.get('walked', []))}/{len(best.get('walked', []))}",
               *[fmt(m.get(k), ".2f") for k in ("loss_ratio_exact", "saturated_fraction", "mean_torque_ratio_oracle",
                                                "peak_torque_ratio_oracle", "added_torque_rel_error")],
               "met" if ok else "missed"],
              {"recipe": "scale8", "seed": st["seed"], "selected_step": best.get("step"), "walked": best.get("walked"),
               "measures": m, "first_core_goals": fg, "wall_s": st["wall_s"], "parent_wall_s": pst.get("wall_s"),
               "goals_met": ok})
    scratch = sorted((cur / "scale3-at8").glob("seed*/state.json"))
    scale = rec.env.scale
    if seeds:
        lines += ["", f"Seeds meeting the goals at scale {scale:g}: {met} of {len(seeds)} "
                  f"({'met' if met == len(seeds) and len(seeds) >= 3 else 'missed'}: 3 of 3 is the goal)."]
    else:
        lines += ["", f"Not measured: no run directories under `{cur / 'scale8'}`."]
    for st_path in scratch:  # the ablation: the method from scratch at scale 8 (no curriculum)
        st = json.loads(st_path.read_text())
        best, fw = st.get("best") or {}, st.get("first_walker")
        m = best.get("measures") or {}
        lines += [f" Without the curriculum (`scale3`'s recipe at scale 8 from scratch, `--env '{{\"scale\": 8}}' "
                  f"--tag=-at8`, seed {st['seed']}, {st.get('steps')} steps): first walker "
                  f"{fw['step'] if fw else 'none'}, first evaluation meeting the goals "
                  f"{(st.get('first_core_goals') or {}).get('step', 'none')}; the selected checkpoint walks "
                  f"{best.get('walked')}, loss / exact "
                  f"{fmt(m.get('loss_ratio_exact'), '.2f')}, goals {'met' if m.get('core_goals_met') else 'missed'}."]
        lines.data.setdefault("scale8_scratch", []).append({"seed": st["seed"], "first_walker": fw, "best": best})
    lines += ["", f"`scale3` itself, its box that of each scale (no training at that scale): {STEPS} steps from x+ "
              "and 2 perturbed starts, and the 20-step measures from x+ (the original IO controller beside it).", ""]
    pol = policies.get("scale3")
    largest = None
    if pol is not None:
        t2 = lines.table(["scale", "io: steps from x+", "starts walked", "loss / exact", "peak / oracle",
                          "du error", "goals"])
        for sc in REBOX_SCALES:
            p = reboxed(pol, sc)
            kw = p.env_kwargs
            score = walk_score(p.act, kw, 2)
            cm = core_measures(_hold_of(p.act, kw), p.act, kw)
            io = walk(load_gait(kw["gait"]), WalkConfig(scale=sc, controller="io",
                                                        steps=STEPS)).result.steps_completed
            ok = bool(score["success"] and cm["core_goals_met"])
            largest = sc if ok else largest
            t2.row([f"{sc:g}", str(io), f"{sum(n >= STEPS for n in score['walked'])}/{len(score['walked'])}",
                    fmt(cm["loss_ratio_exact"], ".2f"), fmt(cm["peak_torque_ratio_oracle"], ".2f"),
                    fmt(cm["added_torque_rel_error"], ".2f"), "met" if ok else "missed"],
                   {"scale": sc, "io_steps": io, "walked": score["walked"],
                    **{k: cm[k] for k in ("loss_ratio_exact", "peak_torque_ratio_oracle", "added_torque_rel_error",
                                          "core_goals_met")}})
            print(t2.rows[-1]["cells"], flush=True)
        lines += ["", "Largest scale tried at which the re-boxed `scale3` walks and meets the goals: "
                      f"{fmt(largest, 'g')}"
                  " (the scales beyond 8 were not trained; the plant's scale is known to the box, as it is to every "
                  "specialist recipe, and a family of unknown scales is section 11's).", ""]
    lines.data["largest_scale"] = {"reboxed_largest": largest, **({"curriculum_seeds_met": met, "curriculum_seeds":
                                                                   len(seeds), "scale": scale} if seeds else {})}


def family_section(lines, docs: Path) -> None:
    """Section 9: one correction for a family of plants, from ``docs/family_quality.json``."""
    lines.section("11. One correction for a family of plants")
    path = docs / "family_quality.json"
    if not path.exists():
        lines += ["", f"(`{path}` is missing: run `python scripts/family_quality_report.py`.)", ""]
        return
    data = json.loads(path.read_text())["data"]
    verdicts = []
    lines += ["", "The uncertain robot of issue 27: uniform scale 1-4 x torso, femur, tibia 0.7-1.3 x torso COM "
              "+-5 cm x payload 0-5 kg x joint damping 0-2 N m s/rad x motor lag 0-10 ms, 100 plants of a seed no "
              "training used (2027), each walked 200 steps from x+ and 2 perturbed starts (`python -m rl quality "
              "POLICY --plants 100 --plant-seed 2027`; the full page is `docs/family_quality.md`). Walk rates over "
              "all plants and where the oracle (the IO controller on the plant's own rigid-body model) walks; "
              "peak torque against the oracle's (p90).", ""]
    for key, title in (("lag", "with the motor lag"), ("rigid", "the same family without the lag")):
        d = data.get(key)
        if not d:
            continue
        n_or = d["plants_where_oracle_walks"]
        t = lines.table([f"{title}: controller", "walk rate", f"where the oracle walks ({n_or})",
                         "peak / oracle (p90)"])
        from rabbit_lab.experiments.family_quality import ADAPTIVE_LABELS

        entries = [(d["policy"], d)] + list((d.get("against") or {}).items())
        entries += [(label, d[k]) for k, label in ADAPTIVE_LABELS if d.get(k)]
        if key == "lag" and data.get("family_policy"):  # a page of before issue 27's family policy
            fp = data["family_policy"]
            entries.append((f"{fp['policy']} (domain randomization)", fp))
        for name, e in entries:
            rate, p90 = e["walk_rate_where_oracle_walks"], e.get("peak_torque_ratio_oracle_p90")
            verdicts.append((key, name, rate, p90, rate >= 0.95 and p90 is not None and p90 <= 1.2))
            t.row([name, f"{100 * e['walk_rate']:.0f} %", f"{100 * e['walk_rate_where_oracle_walks']:.0f} %",
                   fmt(e.get("peak_torque_ratio_oracle_p90"), ".2f")], {"family": key, "controller": name})
        for ref in ("oracle", "io", "clf_qp"):
            t.row([ref.replace("_", "-"), f"{100 * d[f'{ref}_walk_rate']:.0f} %", "", ""],
                  {"family": key, "controller": ref})
        lines.append("")
    met = [f"{name} ({key})" for key, name, _, _, ok in verdicts if ok]
    best = {key: max(v[2] for v in verdicts if v[0] == key) for key in {v[0] for v in verdicts}}
    top = {key: [v for v in verdicts if v[0] == key and v[2] == rate] for key, rate in best.items()}  # ties all
    lines += ["Goals (issue 27) on the plants where the oracle walks: >= 95 % walking, peak p90 <= 1.2 x the "
              "oracle's. Met by: " + (", ".join(met) or "none") + ". The most walkers where the oracle walks: "
              + "; ".join(f"{k}: " + ", ".join(f"{v[1]} ({100 * v[2]:.0f} %, peak p90 {fmt(v[3], '.2f')})" for v in vs)
                          for k, vs in sorted(top.items()))
              + ".", "",
              "![walk rate against each plant field, with the lag](family_quality/lag.png)", "",
              "![the same without the lag](family_quality/rigid.png)", ""]
    family_recipe_section(lines, docs / "rl_runs" / "family")
    goals = data.get("goals") or {}
    if goals:
        from rabbit_lab.experiments.family_quality import GOAL_ROWS

        lines += ["Each controller against the family goals of issue 27 (`docs/family_quality.md` section 3: walk "
                  "rate where the oracle walks, peak p90 and saturation with the lag; the loss without it):", ""]
        t = lines.table(["controller", *[text for _, text, _, _, _ in GOAL_ROWS], "met"])
        for name, v in goals.items():
            t.row([name, *[("n/a" if v["goals"][k]["value"] is None else f"{v['goals'][k]['value']:.3g}")
                           + (" (met)" if v["goals"][k]["met"] else " (missed)") for k, *_ in GOAL_ROWS],
                   f"{v['met']} of {len(GOAL_ROWS)}"], {"controller": name, **v})
        lines.append("")


FAMILY_SWEEP = (("family-adaptive-inertial-s2-obs", 0.0), ("family-adaptive-inertial-s2-obs-bp1", 1.0),
                ("family-box100", 10.0))
"""Section 11's sweep of the penalty on beta, seed 0: (run directory under ``docs/rl_runs/family``, beta_penalty);
``family-box100`` (recipe ``family`` in its full action box) is the last."""

FAMILY_BOXES = (("family-box100", 1.0), ("family-box50", 0.5), ("family", 0.25))
"""Section 11's sweep of the action box at beta_penalty 10, seed 0: (run directory under ``docs/rl_runs/family``,
box_fraction); recipe ``family`` is the last."""

FAMILY_SEED_TABLES = ("family", "family-box100")
"""Section 11's seed tables: recipe ``family``, then the recipe it came from (its full action box)."""


def _family_evals(d: Path) -> tuple[dict, list[dict]]:
    st = json.loads((d / "state.json").read_text())
    evs = [json.loads(x) for x in (d / "evals.jsonl").read_text().splitlines() if x.strip()]
    return st, evs


def _family_seed_table(lines, runs: Path, name: str) -> int | None:
    """One row per seed of recipe ``name`` (``runs/NAME/seedS``) with its validation and test measures; the
    number of seeds meeting every family goal and the paper's settings (None: no finished seed)."""
    from rabbit_lab.experiments.family_quality import GOAL_ROWS

    seeds = sorted(runs.glob(f"{name}/seed*/state.json"), key=lambda q: int(q.parent.name.removeprefix("seed")))
    seeds = [q for q in seeds if (json.loads(q.read_text()).get("best") or None) is not None]
    if not seeds:
        return None
    lines += [f"Recipe `{name}`, seed by seed:", ""]
    t = lines.table(["seed", "training [min]", "first validation goals: step", "selected step",
                     "validation loss / exact", "validation peak max", *[text for _, text, _, _, _ in GOAL_ROWS],
                     "paper's settings", "family goals"])
    met_seeds = 0
    for path in seeds:
        d = path.parent
        st = json.loads(path.read_text())
        best = st["best"]
        m = best.get("measures") or {}
        test = json.loads((d / "test.json").read_text()) if (d / "test.json").exists() else None
        cells, met = [], 0
        for key, _, fam, bound, sign in GOAL_ROWS:
            v = None if test is None else (test.get(fam) or {}).get(key)
            ok = v is not None and (v >= bound if sign > 0 else v <= bound)
            met += ok
            cells.append("—" if v is None else (f"{100 * v:.0f} %" if key.startswith("walk") else fmt(v, ".3g"))
                         + (" (met)" if ok else " (missed)"))
        paper = None if test is None else (test.get("paper") or {}).get("all_met")
        all_met = test is not None and met == len(GOAL_ROWS) and bool(paper)
        met_seeds += all_met
        first = st.get("first_core_goals") or {}
        t.row([d.name.removeprefix("seed"), f"{st['wall_s'] / 60:.1f}", fmt(first.get("step"), "d"), best["step"],
               fmt(m.get("loss_ratio_exact"), ".2f"), fmt(m.get("peak_torque_ratio_oracle_max"), ".3f"), *cells,
               "—" if paper is None else ("met" if paper else "missed"),
               "—" if test is None else ("met" if all_met else f"{met} of {len(GOAL_ROWS)}")],
              {"recipe": name, "seed": d.name, "selected_step": best["step"], "validation": m, "test": test,
               "all_met": all_met})
    lines += ["", f"Seeds of `{name}` meeting the four family goals and the paper's settings on the test plants: "
              f"{met_seeds} of {len(seeds)}.", ""]
    lines.data.setdefault("family_recipes", {})[name] = {"seeds": len(seeds), "seeds_met": met_seeds}
    return met_seeds


def family_recipe_section(lines, runs: Path) -> None:
    """Section 11's recipe ``family`` over seeds (``runs/family/seedS``: the run's state and evaluations, and
    ``test.json``, its measurement on the page's 100 test plants as an ``--add-against`` policy and the paper's
    settings), the same for the recipe it came from (:data:`FAMILY_SEED_TABLES`), the sweeps of its penalty on
    beta (:data:`FAMILY_SWEEP`) and of its action box (:data:`FAMILY_BOXES`), and the lag check."""
    from rl.selection import FAMILY_GOALS

    seeds = sorted(runs.glob("family/seed*/state.json"), key=lambda q: int(q.parent.name.removeprefix("seed")))
    seeds = [q for q in seeds if (json.loads(q.read_text()).get("best") or None) is not None]
    if not seeds:
        return
    from rl.recipes import get_recipe
    from rl.selection import VALIDATION_PLANTS, VALIDATION_SEED

    rec = get_recipe("family")
    ev0 = json.loads((seeds[0].parent / "evals.jsonl").read_text().splitlines()[0])
    ow = ev0.get("oracle_walked") or []
    where = (f" ({ev0['measures'].get('oracle_plants')} plants, {sum(o >= 200 for o in ow)} starts: the goals are "
             "stated there)") if ow else ""
    lines += ["**The recipe `family`** (`rl.recipes.EXPERIMENTS`, seed 0 shipped in `rl/policies/experiments`): "
              f"the residual inside `{rec.env.base}` (the controller `adaptive-io-inertial-s2`, its estimate "
              f"observed), a penalty of {rec.env.beta_penalty:g} on the normalized beta, the action box "
              f"{rec.env.box_fraction:g} x the default (`box_fraction`; `family-box100` is the same recipe in the "
              f"full box), fine-tuning rates, "
              f"{rec.steps} steps evaluated every {rec.eval_every} on the {rec.perturbed + 1} validation starts and "
              f"{VALIDATION_PLANTS} validation plants of seed {VALIDATION_SEED}, selected on those where the oracle "
              f"walks{where}. `python scripts/train_rabbit_policies.py run family --seed S`; "
              "the test columns are the 100 plants of seed 2027 of the tables above, each seed measured as one "
              "more policy on their plants and starts (`rl.family_quality.add_against`), and the paper's settings "
              "of `docs/family_quality.md` section 4. Validation: loss against the held exact correction (median, "
              f"<= {FAMILY_GOALS['loss_ratio_exact']:g}) and the largest peak against the oracle's (<= "
              f"{FAMILY_GOALS['peak_torque_ratio_oracle']:g}).", ""]
    for name in FAMILY_SEED_TABLES:
        met = _family_seed_table(lines, runs, name)
        if name == "family":
            lines.data["family_recipe"] = {"seeds": len(seeds), "seeds_met": met}
    for head, sweep, field in (("beta_penalty (seed 0)", FAMILY_SWEEP, "beta_penalty"),
                               ("box_fraction (seed 0, beta_penalty 10)", FAMILY_BOXES, "box_fraction")):
        _family_sweep_table(lines, runs, head, sweep, field)
    if all((runs / name / "seed0" / "state.json").exists() for name, _ in FAMILY_BOXES):
        lines += ["The box's 0.5 and 0.25 rows are seed-0 runs trained again on one machine (0.25: the shipped "
                  "`family`); the box was chosen on earlier seed-0 runs on another, whose runs are not kept (a run "
                  "repeats on one machine, not across them; their figures are in "
                  "`docs/rl_runs/recipe_notes.json`).", ""]
    path = runs / "lag_check.json"
    if path.exists():  # python scripts/family_quality_report.py --lag-check OUT POLICY ...
        lc = json.loads(path.read_text())
        c = lc["config"]
        lines += ["", "The peak on the lagging plants, where `family-box100` misses the peak goal: "
                  f"{len(lc['plants'])} plants of the validation stream (seed "
                  f"{VALIDATION_SEED}, past the selection's {c['skip']}) of a lag over {1e3 * c['min_lag']:g} ms, "
                  f"{lc['steps']} steps from x+ (no test plant; `python scripts/family_quality_report.py --lag-check "
                  "OUT POLICY ...`); `zero` is the zero correction on the first policy's card, its base alone. "
                  "Peak torque against the oracle's over the plants each walks.", ""]
        t = lines.table(["policy (seed 0)", "walks (of the oracle's)", "peak / oracle, median", "largest"])
        for name, r in lc["policies"].items():
            t.row([name, f"{r['walks']} of {r['oracle_walks']}", fmt(r["peak_median"], ".2f"), fmt(r["peak_max"],
                                                                                                   ".2f")],
                  {"policy": name, **r})
        lines.append("")


def _family_sweep_table(lines, runs: Path, head: str, sweep, field: str) -> None:
    """One row per run of ``sweep`` ((run directory, value) pairs, seed 0) with its validation measures."""
    t = lines.table([head, "evaluations meeting the validation goals", "selected step", "validation loss / exact",
                     "validation peak max"])
    for name, value in sweep:
        d = runs / name / "seed0"
        if not (d / "state.json").exists() or not (d / "evals.jsonl").exists():
            continue
        st, evs = _family_evals(d)
        if not st.get("best"):
            continue
        m = st["best"].get("measures") or {}
        n = sum(bool((e.get("measures") or {}).get("core_goals_met")) and e["success"] for e in evs)
        t.row([f"{value:g}", f"{n} of {len(evs)}", st["best"]["step"], fmt(m.get("loss_ratio_exact"), ".2f"),
               fmt(m.get("peak_torque_ratio_oracle_max"), ".3f")], {field: value, "run": name})
    lines.append("")


def training_table(lines, runs: Path, docs: Path):
    """Section 6: every seed of every recipe in ``runs/RECIPE/seedS`` (``rl train --recipe --seeds``)."""
    from rl.recipes import RECIPES

    lines.section("6. Training time over seeds")
    lines += ["",
              f"`python -m rl train --recipe NAME --seeds 0-2 --workers 2 --out {runs}/NAME` on this",
              "2-core machine (two seeds at a time, one per core). Every 5000 environment steps the",
              "deterministic policy walks 200 steps from x+ and from 4 perturbed starts (a *walker*",
              "walks them all) and 20 steps from x+, where its measures of section 8 are taken",
              "(*goals*: a walker whose 20-step loss ratio, saturated fraction, torque ratios and",
              "added-torque error all meet their goals; reported, not used to select). The selected",
              "policy (the walker with the smallest training loss on the 20-step walk) is the one",
              "shipped for seed 0. Wall time includes the evaluations; env steps/s is the training",
              "rate without them (one DDPG update per environment step).", ""]
    table = lines.table(["recipe", "seed", "first walker: steps", "[min]", "first goals: steps", "[min]",
                         "selected step", "env steps/s", "loss / exact", "saturated", "peak / oracle",
                         "du error"])
    curves = {}
    for name in RECIPES:
        for st_path in sorted((runs / name).glob("seed*/state.json")):
            d = st_path.parent
            st = json.loads(st_path.read_text())
            evs = [json.loads(x) for x in (d / "evals.jsonl").read_text().splitlines() if x.strip()]
            fw, fg, best = st.get("first_walker"), st.get("first_core_goals"), st.get("best") or {}
            sel = next((e for e in evs if e["step"] == best.get("step")), {})
            m = sel.get("measures", {})
            train_wall = st["wall_s"] - sum(e.get("eval_wall_s", 0.0) for e in evs)
            rate = st.get("steps", 0) / train_wall if train_wall > 0 else float("nan")

            def when(f, st=st):
                return [str(f['step']), f"{f['wall_s'] / 60:.1f}"] if f else [f"none in {st.get('steps')}", "—"]

            table.row([name, str(st['seed']), *when(fw), *when(fg), str(best.get('step', '—')), f"{rate:.0f}",
                       fmt(m.get('loss_ratio_exact'), '.2f'), fmt(m.get('saturated_fraction'), '.2f'),
                       fmt(m.get('peak_torque_ratio_oracle'), '.2f'), fmt(m.get('added_torque_rel_error'), '.2f')],
                      {"recipe": name, "seed": st["seed"], "first_walker": fw, "first_core_goals": fg,
                       "selected_step": best.get("step"), "env_steps_per_s": rate, "measures": m})
            curves[f"{name} seed {st['seed']}"] = evs
    lines.append("")
    if curves:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for k, (name, evs) in enumerate(curves.items()):
            wall = np.array([e["wall_s"] / 60 for e in evs])
            ax.plot(wall, [min(e["walked"]) for e in evs], marker=".", lw=0.8, label=name, color=f"C{k % 10}")
            ax2.semilogy(wall, [e["measures"].get("added_torque_rel_error") or np.nan for e in evs],
                         marker=".", lw=0.8, color=f"C{k % 10}")
        ax.set_ylabel("fewest steps walked (5 starts)")
        ax2.set_ylabel("added-torque error (20 steps)")
        ax2.axhline(0.2, color="k", ls=":", lw=0.8)
        ax2.set_xlabel("training wall time [min]")
        ax.legend(fontsize=6, ncol=3)
        for a_ in (ax, ax2):
            a_.grid(alpha=0.3)
        fig.tight_layout()
        save_figure(fig, docs / "rl_training.png", dpi=80)
        lines += ["Training curves (top: the walking evaluation; bottom: the added-torque error of the",
                  "20-step walk, goal 0.2 dotted):", "", "![training curves](rl_training.png)", ""]


QUALITY_ROWS = (("loss_ratio_exact", "loss / held exact correction's", "<= 1", ".2f"),
                ("saturated_fraction", "action components at the bound", "<= 0.1", ".2f"),
                ("mean_torque_ratio_oracle", "mean |u| / oracle's", "<= 1.05", ".2f"),
                ("peak_torque_ratio_oracle", "peak |u| / oracle's", "<= 1.1", ".2f"),
                ("min_torque_limit", "smallest limit walking 50 steps [N m]", "<= 1.1 x oracle's", ".0f"),
                ("oracle_min_torque_limit", "(the oracle's)", "", ".0f"),
                ("added_torque_rel_error", "added-torque error", "<= 0.2", ".2f"),
                ("alpha_rel_error", "alpha error (information)", "", ".2f"),
                ("beta_rel_error", "beta error (information)", "", ".2f"))


def _band(q):
    b = q["scale_band"]
    return "none" if b["low"] is None else f"[{b['low']:g}, {b['high']:g}]" + ("" if b["contiguous"] else " (gaps)")


def quality_table(lines, policies, old: Path | None, docs: Path):
    """Section 8: ``python -m rl quality`` of each shipped policy, next to the policies shipped before."""
    from rl.quality import quality

    before = json.loads(old.read_text()) if old is not None and old.exists() else {}
    lines.section("8. What the learned correction does on the plant (`python -m rl quality`)")
    lines += ["",
              "Each shipped policy on its own setting (20-step walks from x+ for the loss, action and",
              "torque rows; test-time torque limits every 10 N m from 10 to 400; plant scales every",
              "0.25 from 0.5 to 5; untrained gaits 200 steps), next to the policies shipped before",
              "issue 19 (`v1`, measured with the same command on the files of git history"
              + (f", `{old.name}`" if before else "") + "). The held exact correction and the oracle",
              "are walked on the same plant.", ""]
    table = lines.table(["measure", "goal"] + [c for n in policies for c in (n, f"{n} v1")])
    QUALITY = lines.quality
    for name, pol in policies.items():
        QUALITY[name] = quality(pol)
    for key, label, goal, spec in QUALITY_ROWS:
        cells = []
        for name in policies:
            cells += [fmt(QUALITY[name].get(key), spec), fmt((before.get(name) or {}).get(key), spec)]
        table.row([label, goal, *cells], {"measure": key})
    cells = []
    for name in policies:
        cells += [_band(QUALITY[name]), _band(before[name]) if name in before else "—"]
    table.row(["plant scales walked 50 steps", "scale1.5: [1, 3]; scale3: [1.5, 4]", *cells], {"measure": "scale_band"})
    for g in ("rl_trajectory2", "rl_trajectory3"):
        cells = []
        for name in policies:
            for q in (QUALITY[name], before.get(name)):
                u = (q or {}).get("untrained", {}).get(g)
                cells.append("—" if not u else f"{u['steps']}/200, peak {fmt(u['peak_torque_ratio_oracle'], '.2f')} x")
        goal = "scale3: 200, <= 1.2 x" if g == "rl_trajectory2" else "(reported)"
        table.row([f"untrained {g}", goal, *cells], {"measure": f"untrained/{g}"})
    cells = []
    for name in policies:
        for q in (QUALITY[name], before.get(name)):
            w = (q or {}).get("walking")
            cells.append("—" if not w else f"{sum(n >= 200 for n in w['walked'])}/{len(w['walked'])}")
    table.row(["starts walked 200 steps (x+ and 4 perturbed)", "all", *cells], {"measure": "walking"})
    lines.append("")
    missed = [f"{name}: {k} ({g['value']}; goal {g['bound']})" for name, q in QUALITY.items()
              for k, g in q["goals"].items() if g["met"] is False]
    lines += [("**Goals missed:** " + "; ".join(missed) + ".") if missed else "Every goal of the table is met.", ""]
    if missed:
        lines += ["What is known of why: a policy that has learned its own plant's exact correction adds",
                  "s_train u_IO where another plant needs s u_IO, so away from its training scale it is",
                  "a mismatched IO controller again (the scale-1.5 policy holds 1.25-1.75; why the",
                  "scale-3 policy holds a wider band, 1.25-5, was not studied); the policies shipped",
                  "before held wider bands while over-correcting, at 1.4-2.8 x the oracle's peak torque. On the",
                  "untrained trajectory 2 the scale-3 policy walks but its corrections on states it never",
                  "saw add torque spikes after the impacts; across seeds and recipe variants (section 9)",
                  "walking trajectory 2 at all is a coin toss (e.g. without the alpha penalty both seeds",
                  "walk it, with the environment's start noise one of two), so no change tried here",
                  "makes it reliable, and selecting on it would train on the test.", ""]
    if Path(docs).is_dir():
        write_text(docs / "rl_quality.json", json.dumps(QUALITY, indent=1) + "\n")


def ablation_table(lines, path: Path):
    """Section 9: the ablation rows of ``scripts/rl_ablation.py`` (``docs/rl_ablation.json``)."""
    if not path.exists():
        return
    rows = json.loads(path.read_text())
    lines.section("9. Ablation: each change from the paper undone")
    lines += ["",
              "`python scripts/rl_ablation.py --seeds 0 1` (the recipe with one change undone, the",
              "same budget, seeds 0 and 1). Per seed: the first walker and the first evaluation meeting",
              "the 20-step goals (environment steps, `—`: none in the budget), and the selected",
              "policy's loss / exact, saturated fraction, peak torque / oracle's, added-torque error,",
              "steps walked at the paper's test-time limit (of 50; 45 N m for sat45) and on trajectory",
              "2 (of 200). Each row selects by its own training loss (so the output-metric rows also",
              "select by the output metric).", ""]
    table = lines.table(["row", "undoes", "seed", "walker", "goals", "loss / exact", "saturated",
                         "peak / oracle", "du error", "at the limit", "trajectory 2"])
    for r in rows:
        for s_ in r["seeds"]:
            m = s_.get("measures", {})
            fw, fg = s_.get("first_walker"), s_.get("first_core_goals")
            table.row([r['row'], r['undoes'], str(s_['seed']), str(fw['step'] if fw else '—'),
                       str(fg['step'] if fg else '—'), fmt(m.get('loss_ratio_exact'), '.2f'),
                       fmt(m.get('saturated_fraction'), '.2f'), fmt(m.get('peak_torque_ratio_oracle'), '.2f'),
                       fmt(m.get('added_torque_rel_error'), '.2f'), str(s_.get('walks_50_at_test_limit', '—')),
                       str(s_.get('trajectory2_steps', '—'))], {"row": r["row"], "seed": s_["seed"]})
    lines.append("")


def recipe_text(page: Page) -> None:
    """The section on the recipes, written from :mod:`rl.recipes` (the presets themselves)."""
    from rl.recipes import LEARNER, RECIPES

    page.section("How the policies are trained (and where that departs from the paper)")
    out = ["",
           "Each shipped policy is made by a named recipe, `rl.recipes.RECIPES[NAME]` (library API;",
           "`python -m rl train --recipe NAME --seed S` and `scripts/train_rabbit_policies.py run NAME`",
           "run the same function, `rl.recipes.train_recipe`; the card `rl/policies/NAME.json` holds",
           "the recipe and the command).", "",
           "- **Learner (the paper's):** DDPG, actor and critic 400-300 ReLU, the 14 states in, the 20",
           f"  entries of alpha, beta out; batch {LEARNER.batch_size}, actor learning rate "
           f"{LEARNER.actor_lr:g} (critic {LEARNER.critic_lr:g}), tau {LEARNER.tau:g}, "
           f"Gaussian exploration noise of {LEARNER.noise_sigma:g} of the action half-range, one",
           "  update per environment step (none of these is stated in the paper).",
           "- **Start of training:** the actor's last layer is zero-initialised (the original IO",
           "  controller) and the 1000 warm-up steps act with that actor plus noise; observations are",
           "  normalized by the mean and std of those steps (stored with the policy).",
           "- **Action box:** 1.5 times the largest entries of the exact correction of the training",
           "  plant along the gait (for the saturation policy, of scale 1.5).",
           "- **Checkpoint selection:** every 5000 environment steps the deterministic policy walks 200",
           "  steps from x+ and from 4 perturbed starts; among the evaluations that walk them all, the",
           "  one with the smallest training loss on a 20-step walk from x+ is kept.", ""]
    for name, rec in RECIPES.items():
        env = ", ".join(f"{k} {v}" for k, v in rec.env_changes().items())
        out += [f"**{name}** ({rec.setting}; budget {rec.steps} steps; discount {rec.ddpg.gamma}; "
                f"env: {env}). Changes from the paper:", ""]
        out += [f"- {c}" for c in rec.changes] + [""]
    page += out


@command_line
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default=None, help="run directories of train_rabbit_policies.py")
    ap.add_argument("--docs", default="docs", help="the results directory (default: ./docs; the scripts/ wrapper "
                                                   "passes the repository's)")
    ap.add_argument("--out", default=None, help="the Markdown page (default: DOCS/rl_results.md; its data goes "
                    "next to it as .json)")
    ap.add_argument("--render", action="store_true",
                    help="re-render the Markdown page from its JSON without running anything")
    ap.add_argument("--no-sweep", action="store_true", help="skip the gait sweep (about a minute)")
    ap.add_argument("--quality-v1", default=None,
                    help="rl quality --json of the policies shipped before issue 19 (one object per name)")
    ap.add_argument("--ablation", default=None)
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    out = Path(args.out) if args.out is not None else docs / "rl_results.md"
    data_path = out.with_suffix(".json")
    if args.render:
        return rerender(data_path, out, "rl_experiments")
    if args.quality_v1 is None:
        args.quality_v1 = str(docs / "rl_quality_v1.json")
    if args.ablation is None:
        args.ablation = str(docs / "rl_ablation.json")
    t0 = time.perf_counter()
    policies = {name: load_policy(name) for name in shipped_policies()}
    page = ResultsPage("RL-enhanced IO controller: the paper's results as measured here")
    page += ["Generated by `python scripts/rl_experiments.py" + (f" --runs {args.runs}" if args.runs else "")
             + "` from the shipped policies (" + (", ".join(policies) or "none") + ").", ""]
    if not args.no_sweep:
        gait_sweep(page)
    recipe_text(page)
    main_table(page, policies)
    saturation_table(page, policies)
    untrained_table(page, policies)
    correction_table(page, policies)
    if args.runs:
        training_table(page, Path(args.runs), docs)
    perturbed_table(page, policies)
    quality_table(page, policies, Path(args.quality_v1), docs)
    ablation_table(page, Path(args.ablation))
    limits_section(page, policies)
    scale_section(page, policies, docs / "rl_runs" / "curriculum")
    family_section(page, docs)
    differences(page)
    page.finish(data_path, out, time.perf_counter() - t0, policies=list(policies), runs=args.runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
