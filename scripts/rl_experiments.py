"""The paper's RL results (section 4.3, figures 2-4, the eigenvalue table), reproduced; writes docs/rl_results.md.

Run:  python scripts/rl_experiments.py [--runs runs/rabbit] [--out docs/rl_results.md] [--no-sweep]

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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rabbit_hzd.gait import load_gait  # noqa: E402
from rabbit_hzd import RabbitModel  # noqa: E402
from rabbit_hzd.states import perturb_post_impact  # noqa: E402
from rabbit_hzd.walking import WalkConfig, walk  # noqa: E402
from rl.paper import PAPER_DOMINANT_EIGENVALUE as PAPER_EIG  # noqa: E402
from rl.paper import Case, analyze_case, run_case  # noqa: E402
from rl.policy import load_policy, shipped_policies  # noqa: E402

SWEEP_SPEEDS = (1.1, 1.2, 1.25, 1.26, 1.27, 1.28, 1.3, 1.4)
SWEEP_STEPS = 50
STEPS = 200


def fmt(v, spec=".3g"):
    return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def run_row(gait, scale, limit, controller, policy=None, poincare=True, steps=STEPS, x0=None):
    """One table row: :func:`rl.paper.run_case` (the figures' runs) and, where every step was
    walked, the dominant |lambda| of :func:`rl.paper.analyze_case`."""
    case = Case("", gait.name, scale, limit, controller, policy.name if policy else None)
    cache = {policy.name: policy} if policy else None
    rep = run_case(case, steps, x0=x0, policies=cache)
    row = rep.summary()
    row["dominant"] = None
    if poincare and rep.steps_completed == steps:
        an, _ = analyze_case(case, policies=cache)
        if an is not None:
            row["dominant"] = an.dominant
    return row


def gait_sweep(lines):
    lines += ["## 1. The training gait", "",
              "The shipped 0.75 m/s nominal gait (peak 19.7 N m) does not reproduce the paper's",
              "setting: there the original controller walks indefinitely at scale 1.5, and the",
              "paper's 45 / 105 / 155 N m limits never bind (docs/results.md). The sweep below",
              "optimizes a minimum-torque gait at each speed (`python -m bezier_gaits optimize",
              f"--speed V`) and walks {SWEEP_STEPS} steps with epsilon = 0.1 (a + f (reason): a steps",
              "walked, then a fall a fraction f into the next step).", "",
              "| speed [m/s] | peak torque [N m] | max hip [m] | original 1.5 | original 3 | "
              "original 1 / 45 N m | oracle 1.5 / 105 N m | oracle 3 / 155 N m |",
              "|---|---|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for v in SWEEP_SPEEDS:
            path = Path(tmp) / f"g{v}.json"
            subprocess.run([sys.executable, "-m", "bezier_gaits", "optimize", "--speed", str(v),
                            "--quiet", "-o", str(path)], check=True, capture_output=True, cwd=ROOT)
            g = load_gait(path)
            cells = []
            for scale, lim, ctl in ((1.5, None, "io"), (3.0, None, "io"), (1.0, 45.0, "io"),
                                    (1.5, 105.0, "oracle"), (3.0, 155.0, "oracle")):
                r = walk(g, WalkConfig(scale=scale, torque_limit=lim, controller=ctl,
                                       steps=SWEEP_STEPS)).result
                last = r.impact_times[-1] if len(r.impact_times) else 0.0
                frac = (r.t[-1] - last) / g.duration
                cells.append(f"{r.steps_completed}" if r.steps_completed == SWEEP_STEPS else
                             f"{r.steps_completed} + {frac:.2f} ({r.stop_reason})")
            lines.append(f"| {v} | {g.peak_torque:.1f} | {g.max_hip_height:.3f} | " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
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


MEASURED: dict = {}
"""Rows measured by the tables, for the comparison with the paper."""


def main_table(lines, policies):
    gait = load_gait("rl_trajectory1")
    lines += ["## 2. Model-plant mismatch (paper figure 2 and the eigenvalue table)", "",
              f"Gait `rl_trajectory1`, epsilon 0.1, a 0.9, {STEPS} steps from x+, RK4 1 ms; the",
              "RL-enhanced controller holds alpha, beta for its agent period (10 ms). Torque limits",
              "of the RL rows are applied at test time only (the policies were trained without).",
              "Poincare |lambda|: dominant eigenvalue magnitude of the return map on the",
              "post-impact surface (only where the run completed every step).", "",
              "| scale | controller | torque limit [N m] | steps / 200 | stop | RMS \\|\\|y\\|\\| 10 steps "
              "| RMS \\|\\|y\\|\\| 200 steps | peak \\|u\\| [N m] | dominant \\|λ\\| | paper \\|λ\\| |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for scale, lim in ((1.5, 105.0), (3.0, 155.0)):
        name = "scale1.5" if scale == 1.5 else "scale3"
        pol = policies.get(name)
        cases = [("original IO", "io", None, None), ("RL-enhanced", "rl", None, pol),
                 ("RL-enhanced", "rl", lim, pol), ("oracle", "oracle", None, None),
                 ("oracle", "oracle", lim, None)]
        for label, ctl, limit, p in cases:
            if ctl == "rl" and p is None:
                lines.append(f"| {scale} | {label} | {limit or 'none'} | (no shipped policy) |||||||")
                continue
            r = run_row(gait, scale, limit, ctl, policy=p)
            MEASURED[(ctl, scale, limit)] = r
            paper = PAPER_EIG.get((scale, limit)) if ctl == "rl" else None
            lines.append(f"| {scale} | {label} | {limit or 'none'} | {r['steps_completed']} | "
                         f"{r['stop_reason']} | {fmt(r['rms_tracking_error_10_steps'])} | "
                         f"{fmt(r['rms_tracking_error_200_steps'])} | {fmt(r['peak_torque'], '.1f')} | "
                         f"{fmt(r['dominant'], '.3f')} | {fmt(paper, '.2f')} |")
            print(lines[-1], flush=True)
    lines.append("")


def saturation_table(lines, policies):
    gait = load_gait("rl_trajectory1")
    lines += ["## 3. Torque saturation without mismatch (paper figure 3)", "",
              "Nominal plant, 45 N m limit (0.75 x the gait's peak torque of 59.9 N m); the `sat45`",
              "policy was trained with the limit.", "",
              "| controller | steps / 200 | stop | RMS \\|\\|y\\|\\| 10 steps | peak \\|u\\| [N m] | dominant \\|λ\\| |",
              "|---|---|---|---|---|---|"]
    for label, ctl, p in (("original IO", "io", None), ("RL-enhanced (sat45)", "rl", policies.get("sat45"))):
        if ctl == "rl" and p is None:
            lines.append(f"| {label} | (no shipped policy) |||||")
            continue
        r = run_row(gait, 1.0, 45.0, ctl, policy=p)
        MEASURED[(ctl, 1.0, 45.0)] = r
        lines.append(f"| {label} | {r['steps_completed']} | {r['stop_reason']} | "
                     f"{fmt(r['rms_tracking_error_10_steps'])} | {fmt(r['peak_torque'], '.1f')} | "
                     f"{fmt(r['dominant'], '.3f')} |")
        print(lines[-1], flush=True)
    lines.append("")


def untrained_table(lines, policies):
    pol = policies.get("scale3")
    lines += ["## 4. Untrained trajectories (paper figure 4)", "",
              "The `scale3` policy (trained on `rl_trajectory1`, its action map kept) on scale 3",
              "following gaits it was not trained on; the original and the oracle for reference.", "",
              "| gait | max hip [m] | controller | steps / 200 | stop | RMS \\|\\|y\\|\\| 10 steps | peak \\|u\\| [N m] |",
              "|---|---|---|---|---|---|---|"]
    for name in ("rl_trajectory1", "rl_trajectory2", "rl_trajectory3"):
        g = load_gait(name)
        for label, ctl, p in (("original IO", "io", None), ("RL-enhanced (scale3)", "rl", pol),
                              ("oracle", "oracle", None)):
            if ctl == "rl" and p is None:
                continue
            r = run_row(g, 3.0, None, ctl, policy=p, poincare=False)
            MEASURED[("untrained", ctl, name)] = r
            lines.append(f"| {name} | {g.max_hip_height:.3f} | {label} | {r['steps_completed']} | "
                         f"{r['stop_reason']} | {fmt(r['rms_tracking_error_10_steps'])} | "
                         f"{fmt(r['peak_torque'], '.1f')} |")
            print(lines[-1], flush=True)
    lines.append("")


def correction_table(lines, policies):
    from rl.rabbit_env import exact_correction
    from rabbit_hzd import IOController

    gait = load_gait("rl_trajectory1")
    ctl = IOController(gait)
    lines += ["## 5. Learned against exact correction", "",
              "Along the gait's nodes: relative error ||alpha - alpha*||_F / ||alpha*||_F and",
              "||beta - beta*|| / ||beta*|| of the learned terms against the exact correction of the",
              "plant's scale (alpha* = (s-1)(LgLf y)^-1, beta* = -(s-1)(LgLf y)^-1 Lf^2 y), medians over",
              "the nodes (on the orbit v = 0, so beta is the whole torque the learned term adds there).", "",
              "| policy | median rel. error alpha | median rel. error beta |",
              "|---|---|---|"]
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
        lines.append(f"| {name} | {np.median(ea):.2f} | {np.median(eb):.2f} |")
    lines.append("")


def differences(lines):
    """Where the measurements agree with the paper and where they do not (from the tables)."""
    def walked(key):
        r = MEASURED.get(key)
        return None if r is None else (r["steps_completed"], r["stop_reason"], r.get("dominant"),
                                       r["peak_torque"])

    lines += ["## Against the paper", ""]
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
    lines += ["- The learned alpha, beta do not resemble the exact correction (section 5): many",
              "  corrections walk (20 steps with 0.6 to 1.3 times the exact one at scale 3, 0.3 to 1.3 at",
              "  scale 1.5, held over 10 ms), and DDPG finds one far from it.",
              ""]


def perturbed_table(lines, policies):
    lines += ["## 7. Perturbed starts", "",
              "Each shipped policy from 10 perturbed post-impact states (Gaussian noise of std",
              "0.01 rad on the joint angles and 0.05 rad/s on the rates, projected onto the",
              "post-impact surface; `simulate --perturb` uses the same helper), 200 steps each.", "",
              "| policy | setting | steps walked (10 starts) |", "|---|---|---|"]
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
        lines.append(f"| {name} | scale {kw['scale']}, limit {lim or 'none'} | {walked} |")
        print(lines[-1], flush=True)
    lines.append("")


def _recipe(state: dict) -> str:
    kw = state.get("env_kwargs", {})
    parts = [f"contact {kw.get('contact_weight', 0.0):g}"]
    init = (state.get("ddpg") or {}).get("init_from", "")
    if init:
        parts.append(f"from {Path(init).parent.name}/{Path(init).name}")
    return ", ".join(parts)


def training_table(lines, runs: Path):
    lines += ["## 6. Training time and the ablation of the recipe", "",
              "`python scripts/train_rabbit_policies.py run SETTING --seed S` on this 2-core machine",
              "(two runs at a time, one per core, while other work ran too: the wall times are upper",
              "bounds). Time to the first checkpoint that walks 200 steps from x+ and from 4",
              "perturbed starts (walking evaluation every 5000 environment steps; the wall time is",
              "read when an evaluation starts, so it includes the earlier evaluations but not that",
              "one's own few seconds); runs without one were stopped at the step count shown. The",
              "wall time of a curriculum stage includes the stages before it. Peak torque here is",
              "the largest |u| at the ends of the 10 ms agent periods of the walk from x+ (the",
              "tables above give the true peak over the recorded integration steps). Recipe: the",
              "reward's contact weight, and the networks a run started from (fine-tuning,",
              "curriculum stages at intermediate scales: `stageK-scaleS`; `init15.pt` is the",
              "checkpoint of scale1.5-s0 at 35 000 steps, a 200-step walker at scale 1.5). The",
              "run summaries (`state.json`, `evals.jsonl`, `evals.csv`) are kept in `docs/rl_runs/`;",
              "scale3-s1-c1 and the scale3-s0-c1 polish were restarted from their checkpoints once",
              "(the wall time lost after the last checkpoint is not counted).", "",
              "| run | setting | recipe | seed | first 200-step walker: env steps | wall [min] | best: steps | "
              "best RMS \\|\\|y\\|\\| | best peak \\|u\\| at period ends [N m] |",
              "|---|---|---|---|---|---|---|---|---|"]
    curves = {}
    dirs = sorted(list(runs.glob("*-s*/state.json")) + list(runs.glob("*-s*/stage*/state.json")))
    for st in dirs:
        d = st.parent
        s = json.loads(st.read_text())
        first = s.get("first_success")
        best = s.get("best") or {}
        name = d.name if d.parent == runs else f"{d.parent.name}/{d.name}"
        scale = s.get("env_kwargs", {}).get("scale")
        evs = [json.loads(line) for line in (d / "evals.jsonl").read_text().splitlines() if line] \
            if (d / "evals.jsonl").exists() else []
        last = s.get("last_eval_step", evs[-1]["step"] if evs else 0)
        if first:
            found = f"{first['step']} | {first['wall_s'] / 60:.1f}"
        else:
            found = f"none within {last} | {s.get('wall_now', evs[-1]['wall_s'] if evs else 0) / 60:.1f}"
        lines.append(f"| {name} | {s['setting']} (scale {scale:g}) | {_recipe(s)} | {s['seed']} | {found} | "
                     f"{best.get('step', '—')} | {fmt(best.get('rms_y'))} | "
                     f"{fmt(best.get('peak_torque'), '.0f')} |")
        if evs and d.parent == runs:
            curves[name] = evs
    lines.append("")
    if curves:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        import csv

        fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for name, evs in curves.items():
            wall = np.array([e["wall_s"] / 60 for e in evs])
            steps = np.array([e["step"] for e in evs])
            line, = ax.plot(wall, [e["walked"][0] for e in evs], marker=".", lw=0.8, label=name)
            ret_file = runs / name / "evals.csv"
            if ret_file.exists():
                with open(ret_file) as fh:
                    rows = [(int(r["step"]), float(r["mean_return"])) for r in csv.DictReader(fh)]
                if rows:
                    st, ret = np.array(rows).T
                    ax2.plot(np.interp(st, steps, wall), ret, lw=0.8, color=line.get_color())
        ax.set_ylabel("steps walked from x+ (of 200)")
        ax2.set_ylabel("training-env return (3 episodes)")
        ax2.set_xlabel("training wall time [min]")
        ax.legend(fontsize=6, ncol=2)
        for a in (ax, ax2):
            a.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(ROOT / "docs" / "rl_training.png", dpi=80)
        lines += ["Training curves (top: walking evaluation from x+; bottom: the return of 3",
                  "one-step training episodes, which does not predict walking):", "",
                  "![steps walked and return against wall time](rl_training.png)", ""]


RECIPE = """## How the policies are trained (and where that departs from the paper)

`python scripts/train_rabbit_policies.py run SETTING --seed S` (the exact command of each
shipped policy is in its card, `rl/policies/NAME.json`).

- **Learner (the paper's):** DDPG, actor and critic 400-300 ReLU, the 14 states in, the 20
  entries of alpha, beta out. Not stated in the paper and chosen here: batch 64, actor
  learning rate 1e-4 (critic 1e-3), tau 0.005, Gaussian exploration noise of 0.1 of the
  action half-range, discount 0.9 (a horizon of about 10 agent periods, 0.1 s: the loss
  term is a per-period quantity whose greedy optimum is the exact correction), one update
  per environment step.
- **Start of training:** the actor's last layer is zero-initialised and the 1000 warm-up
  steps act with that actor plus noise instead of uniformly at random, so training starts
  from the original IO controller (uniform random corrections make RABBIT fall at once);
  observations are normalized by the mean and standard deviation of those 1000 warm-up
  observations (fixed afterwards, stored with the policy).
- **Episodes and start states (the paper's):** one walking step or a fall, from the
  gait's x+ perturbed by 0.01 rad / 0.05 rad/s on the joint angles / rates, projected onto
  the post-impact surface (draws with an infeasible stance force are redrawn).
- **Reward:** the paper's -||v - ydd||^2 (ydd exact from the plant's dynamics), scaled by
  the original controller's mean loss and clipped, +1 per period alive, -20 on a fall.
  For scale 3 (and for the shipped saturation policy) a contact term is added
  (`contact_weight` 1, `contact_margin` 0.8): the falls seen in training were contact
  failures (stance force outside the friction cone, stance foot pulling, inadmissible
  impact), which the linearization loss does not see coming. Without it no scale-3 run
  found a walker (the ablation below); the saturation setting learns without it too. The
  paper's simulation may not have checked contact forces at all; this package's does
  (friction coefficient 0.6, unilateral contact, impulse in the cone).
- **Action box:** 1.5 times the largest entries of the exact correction of the training
  plant along the gait (for the saturation policy, of scale 1.5). The first, exploratory
  runs (a scratch copy of the training loop on the same environment, not kept in the
  repository) used the scale-3 box at scales 1.5 and 3, with discount 0.99, 0.9 and 0.5,
  actor learning rates 1e-3 and 1e-4, with and without the observation normalization,
  for 20 000 to 90 000 steps each: none of the seven walked a single step from x+. A
  diagnostic run showed why: DDPG drove every action to the bounds of the box within
  5000 steps (the critic, fit near the explored actions, extrapolates linearly beyond
  them) while its values ranked the exact correction below the zero action. With the
  box sized for the training plant the bounds are at most 1.5 times the exact
  correction, which still walks, and the first scale-1.5 run walked after 5000 steps.
- **Checkpoint selection:** every 5000 environment steps the deterministic policy walks up
  to 200 steps from x+ and from 4 perturbed starts; the first checkpoint that walks 200
  steps from all 5 is the run's success (time reported below), the best so far (most steps
  walked, then smallest RMS ||y|| from x+) is what is shipped. Training returns of the
  one-step episodes did not predict walking.
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default=None, help="run directories of train_rabbit_policies.py")
    ap.add_argument("--out", default=str(ROOT / "docs" / "rl_results.md"))
    ap.add_argument("--no-sweep", action="store_true", help="skip the gait sweep (about a minute)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    policies = {name: load_policy(name) for name in shipped_policies()}
    lines = ["# RL-enhanced IO controller: the paper's results as measured here", "",
             "Generated by `python scripts/rl_experiments.py" + (f" --runs {args.runs}" if args.runs else "")
             + "` from the shipped policies (" + (", ".join(policies) or "none") + ").", ""]
    if not args.no_sweep:
        gait_sweep(lines)
    lines += RECIPE.splitlines() + [""]
    main_table(lines, policies)
    saturation_table(lines, policies)
    untrained_table(lines, policies)
    correction_table(lines, policies)
    if args.runs:
        training_table(lines, Path(args.runs))
    perturbed_table(lines, policies)
    differences(lines)
    lines.append(f"Generated in {time.perf_counter() - t0:.0f} s.")
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
