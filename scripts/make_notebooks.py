"""Write (and optionally execute) the notebooks in notebooks/ from the cell sources below.

Run:  python scripts/make_notebooks.py [--execute]

The notebooks only call the library; this script keeps their source reviewable as
plain Python.  ``--execute`` runs them with nbclient and stores the outputs.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

ROOT = Path(__file__).resolve().parents[1]

GAITS = [
    ("md", """# Periodic HZD gaits for RABBIT without FROST

The paper (Castañeda et al., L4DC 2020, section 4.2) generated its walking gait with FROST.
Here the same kind of gait — Bézier virtual constraints in the stance-leg angle
θ = q5 + q1 + q3/2, a periodic orbit of the full hybrid model — comes from
`bezier_gaits.optimize_gait` (Hermite–Simpson collocation, CasADi + IPOPT), and is verified
independently by `bezier_gaits.check.check_gait`."""),
    ("code", """import time
import numpy as np
import matplotlib.pyplot as plt
from rabbit_hzd.gait import load_gait, available_gaits
from rabbit_hzd.kinematics import stance_leg_angle, stance_leg_rate
from rabbit_hzd.plotting import plot_gait
from bezier_gaits.optimizer import GaitSpec, optimize_gait
from bezier_gaits.check import check_gait
print(available_gaits())"""),
    ("md", "## Optimize a 0.75 m/s gait from the built-in initial guess"),
    ("code", """t0 = time.perf_counter()
gait = optimize_gait(GaitSpec(speed=0.75), name="notebook")
print(f"{time.perf_counter() - t0:.2f} s, IPOPT {gait.solver['status']} in {gait.solver['iterations']} iterations")
print(f"step {gait.step_length:.3f} m, duration {gait.duration:.3f} s, peak torque {gait.peak_torque:.1f} N m")
print(check_gait(gait).report())"""),
    ("code", """plot_gait(gait);"""),
    ("md", """## The paper's trajectories 1–3 (differing in maximum hip height)

Paper Fig. 4 (left) shows the phase portraits of three periodic orbits; trajectory 2 is close to
the training gait, trajectory 3 noticeably different."""),
    ("code", """fig, ax = plt.subplots(figsize=(6, 4))
for name in ("nominal", "trajectory2", "trajectory3"):
    g = load_gait(name)
    th, dth = stance_leg_angle(g.nodes_x.T), stance_leg_rate(g.nodes_x.T)
    ax.plot(th, dth, "o-", ms=3, label=f"{name} (max hip {g.max_hip_height:.3f} m)")
ax.set_xlabel("θ [rad]"); ax.set_ylabel("dθ/dt [rad/s]"); ax.legend(); ax.set_title("phase portraits");"""),
]

BASELINE = [
    ("md", """# The original IO controller under model-plant mismatch and torque saturation

Reproduces the baseline half of the paper's section 4.3 with the library: the *original IO
controller* (equation 7, nominal model) against the *oracle* (the plant's true model) on plants
whose link masses and inertias are scaled by 1.5 and 3, with and without torque saturation, and
the Poincaré analysis of the resulting periodic gaits.  The full table is produced by
`scripts/baseline_experiments.py` into `docs/results.md`.

`QUICK` (the environment variable `RABBIT_NOTEBOOK_QUICK=1`, set by the test suite) analyses two
of the six closed loops and sweeps ε over 10 steps instead of 50."""),
    ("code", """import os
import numpy as np
import matplotlib.pyplot as plt
from rabbit_hzd.gait import load_gait
from rabbit_hzd.controllers import named_controller
from rabbit_hzd.walking import WalkConfig, walk
from poincare import analyze_gait
nominal = load_gait("nominal")
demanding = load_gait("demanding")
QUICK = os.environ.get("RABBIT_NOTEBOOK_QUICK") == "1"
"""),
    ("md", "## Tracking error and torques over 10 steps (style of the paper's Fig. 2)"),
    ("code", """def show(gait, cases, steps=10, title=""):
    fig, axes = plt.subplots(5, 1, figsize=(9, 10), sharex=True)
    for k, (label, cfg) in enumerate(cases.items()):
        rep = walk(gait, cfg)
        r = rep.result
        axes[0].semilogy(r.t, np.maximum(rep.y_norm, 1e-12), color=f"C{k}",
                         label=f"{label}: {r.steps_completed} steps, {r.stop_reason}")
        for j in range(4):
            axes[j + 1].plot(r.t, r.u[:, j], color=f"C{k}", lw=1)
    axes[0].set_ylabel("||y|| [rad]"); axes[0].legend(fontsize=8); axes[0].set_title(title)
    for j, n in enumerate(["stance hip", "swing hip", "stance knee", "swing knee"]):
        axes[j + 1].set_ylabel(f"{n}\\n[N m]", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()

show(nominal, {
    "original IO, scale 1.5": WalkConfig(scale=1.5, steps=10),
    "oracle, scale 1.5": WalkConfig(scale=1.5, steps=10, controller="oracle"),
    "original IO, scale 3": WalkConfig(scale=3.0, steps=10),
    "oracle, scale 3, 155 N m": WalkConfig(scale=3.0, steps=10,
                                           controller="oracle@limit=155"),
}, title="nominal gait")"""),
    ("md", """## Severe saturation, 45 N m, on the demanding gait (style of the paper's Fig. 3)

The minimum-torque nominal gait never asks for 45 N m, so the saturation experiment is run on the
shipped `demanding` gait (1.4 m/s, nominal peak 83 N m)."""),
    ("code", """show(demanding, {
    "original IO, no limit": WalkConfig(steps=10),
    "original IO, 45 N m": WalkConfig(steps=10, controller="io@limit=45"),
}, title="demanding gait, scale 1")"""),
    ("md", "## Poincaré analysis: dominant eigenvalue where a periodic orbit exists"),
    ("code", """rows = []
loops = [("io", 1.0, None), ("io", 1.5, None), ("io", 1.5, 105.0),
         ("oracle", 1.5, None), ("oracle", 3.0, None), ("oracle", 3.0, 155.0)]
for ctl, scale, limit in (loops[1:2] + loops[-1:] if QUICK else loops):
    spec = named_controller(ctl, torque_limit=limit)
    an, info = analyze_gait(nominal, WalkConfig(scale=scale, controller=spec))
    dom = f"{an.dominant:.3f}" if an is not None else info.get("error", "")[:60]
    rows.append((ctl, scale, limit, dom))
    print(f"{ctl:7s} scale {scale:3g} limit {str(limit):6s} dominant |λ| = {dom}")"""),
    ("md", """## Where the original controller stops walking: a sweep over ε

The outcome hinges on the gain: small ε (stiff feedback) keeps the original controller walking
even at scale 3; the default ε = 0.1 falls at scale 3."""),
    ("code", """eps = (0.03, 0.05, 0.075, 0.1, 0.15, 0.2)
for scale in (1.5, 3.0):
    out = []
    for e in eps:
        rep = walk(nominal, WalkConfig(scale=scale, steps=10 if QUICK else 50,
                                       controller=named_controller("io", epsilon=e), record_every=10))
        out.append(f"ε={e:g}: {rep.steps_completed}")
    print(f"scale {scale}: " + ", ".join(out))"""),
]

MISMATCH = [
    ("md", """# The RL-enhanced IO controller under model-plant mismatch (paper Fig. 2 and the eigenvalue table)

Castañeda et al. (L4DC 2020), section 4.3: the original IO controller is built on the nominal model
and the plant's link masses and inertias are scaled by 1.5 or 3. The RL-enhanced controller adds the
learned terms, u = u_IO + α(x) v + β(x), held for 10 ms; the shipped policies `scale1.5` and `scale3`
were trained without torque limits, and the paper's 105 / 155 N m limits are applied at test time.
The oracle (the controller built on the plant's own model) is the dashed reference.

Everything comes from `rabbit_lab.paper` on the shipped gait and policies; nothing is trained here. Each
run's numbers are checked against `docs/rl_results.md` (written by `scripts/rl_experiments.py`).

`QUICK` (the environment variable `RABBIT_NOTEBOOK_QUICK=1`, set by the test suite) walks 20
steps instead of 200 and skips the comparison with the documented tables (checked once, by
`tests/test_paper.py`); leave it off to reproduce the documented numbers."""),
    ("code", """import os
from pathlib import Path
import numpy as np
import matplotlib.pyplot as plt
from rabbit_lab import paper
QUICK = os.environ.get("RABBIT_NOTEBOOK_QUICK") == "1"
STEPS = 20 if QUICK else paper.STEPS
results = paper.read_results(Path.cwd().parent / "docs" / "rl_results.json")

def check(reports):
    problems = [] if QUICK else [p for case, rep in reports for p in paper.compare_with_results(case, rep, results)]
    assert not problems, problems
    for case, rep in reports:
        r = rep.result
        print(f"{case.label:<24} {r.steps_completed:>3} steps ({r.stop_reason}), RMS ||y|| 10 steps "
              f"{rep.tracking_error_over(10):.3g} rad, peak |u| {rep.peak_torque:.1f} N m")"""),
    ("md", "## Masses and inertias × 1.5 (Fig. 2, left)"),
    ("code", """fig, reports15 = paper.figure2(1.5, steps=STEPS)
check(reports15)"""),
    ("md", "## Masses and inertias × 3 (Fig. 2, right)"),
    ("code", """fig, reports3 = paper.figure2(3.0, steps=STEPS)
check(reports3)"""),
    ("md", """## Dominant Poincaré eigenvalues beside the paper's

Return map on the post-impact surface in nine independent coordinates (`poincare`), fixed point by
Newton, Jacobian by central differences. The paper reports 0.67 / 0.78 (scale 1.5 without / with
105 N m) and 0.76 / 0.83 (scale 3 without / with 155 N m)."""),
    ("code", """rows = (paper.eigenvalue_rows(scales=(3.0,), saturation=False, limits=False) if QUICK
        else paper.eigenvalue_rows())
print(f"{'controller':<28} {'scale':>5} {'limit':>7} {'|λ| here':>9} {'paper':>6}")
for r in rows:
    lam = "no orbit" if r.dominant is None else f"{r.dominant:.3f}"
    lim = "none" if r.case.torque_limit is None else f"{r.case.torque_limit:g}"
    print(f"{r.case.label:<28} {r.case.scale:>5g} {lim:>7} {lam:>9} {'—' if r.paper is None else r.paper:>6}")
problems = [] if QUICK else [p for r in rows for p in paper.compare_with_results(
    r.case, None, results, r.dominant, check_dominant=True)]
assert not problems, problems
paper.plot_eigenvalue_rows(rows);"""),
    ("md", """## Against the paper

The cell below states, from the runs above, where the reproduction agrees with the paper and where it
does not (the same comparison closes `docs/rl_results.md`)."""),
    ("code", """for r in rows:
    if r.paper is None:
        continue
    what = f"RL-enhanced, scale {r.case.scale:g}" + (f", {r.case.torque_limit:g} N m" if r.case.torque_limit else "")
    if r.dominant is None:
        print(f"{what}: no periodic orbit here ({r.note[:80]}); the paper reports |λ| {r.paper}: does not reproduce")
    else:
        print(f"{what}: |λ| {r.dominant:.3f} against the paper's {r.paper}: "
              + ("stable in both (agrees in kind, not in value)" if r.dominant < 1 else "unstable here"))
peak = {c.label: rep.peak_torque for c, rep in reports3}
print(f"peak torque at scale 3: RL-enhanced {peak['RL-enhanced']:.0f} N m, oracle {peak['oracle']:.0f} N m")"""),
]

SATURATION = [
    ("md", """# Torque saturation without mismatch (paper Fig. 3)

The nominal plant with every torque limited to 45 N m (0.75 × the training gait's peak of 60 N m):
the original IO controller falls after a couple of steps (the cross marks where), the policy
`sat45`, trained with the limit, keeps walking. Checked against `docs/rl_results.md`.

`QUICK` (the environment variable `RABBIT_NOTEBOOK_QUICK=1`, set by the test suite) walks 20
steps instead of 200 and skips the comparison with the documented tables (checked once, by
`tests/test_paper.py`); leave it off to reproduce the documented numbers."""),
    ("code", """import os
from pathlib import Path
import numpy as np
from rabbit_lab import paper
QUICK = os.environ.get("RABBIT_NOTEBOOK_QUICK") == "1"
results = paper.read_results(Path.cwd().parent / "docs" / "rl_results.json")
fig, reports = paper.figure3(steps=20 if QUICK else paper.STEPS)
problems = [] if QUICK else [p for case, rep in reports for p in paper.compare_with_results(case, rep, results)]
assert not problems, problems"""),
    ("code", """for case, rep in reports:
    r = rep.result
    line = f"{case.label:<30} {r.steps_completed:>3} steps, stop {r.stop_reason}"
    if r.fell:
        last = r.impact_times[-1] if len(r.impact_times) else 0.0
        line += f" at t = {r.t[-1]:.3f} s ({r.t[-1] - last:.3f} s into step {r.steps_completed + 1})"
    print(line + f"; peak |u| {rep.peak_torque:.1f} N m")"""),
    ("md", """The saturated policy has the same dominant Poincaré eigenvalue test as the mismatch policies
(notebook 03's table, last row)."""),
]

UNTRAINED = [
    ("md", """# Untrained trajectories (paper Fig. 4)

Left: the phase portraits (θ, dθ/dt) of trajectories 1–3, θ = q5 + q1 + q3/2; trajectories 2 and 3
keep the speed of trajectory 1 (1.26 m/s) and lower the maximum hip height. Right: the `scale3`
policy, trained on trajectory 1 only, at scale 3 on trajectories 2 and 3 (its action map kept).
The paper tracks trajectory 2 indefinitely and loses trajectory 3; the runs below say what happens
here. Checked against `docs/rl_results.md`.

`QUICK` (the environment variable `RABBIT_NOTEBOOK_QUICK=1`, set by the test suite) walks 20
steps instead of 200 and skips the comparison with the documented tables (checked once, by
`tests/test_paper.py`); leave it off to reproduce the documented numbers."""),
    ("code", """import os
from pathlib import Path
from rabbit_lab import paper
QUICK = os.environ.get("RABBIT_NOTEBOOK_QUICK") == "1"
STEPS = 20 if QUICK else paper.STEPS
results = paper.read_results(Path.cwd().parent / "docs" / "rl_results.json")
fig, reports = paper.figure4(steps=STEPS)
problems = [] if QUICK else [p for case, rep in reports for p in paper.compare_with_results(case, rep, results)]
assert not problems, problems
for case, rep in reports:
    r = rep.result
    print(f"{case.label:<40} {r.steps_completed:>3} steps, stop {r.stop_reason} at t = {r.t[-1]:.3f} s")
paper_says = {"rl_trajectory2": "tracked indefinitely", "rl_trajectory3": "not tracked"}
for case, rep in reports:
    ok = (rep.steps_completed == STEPS) == (case.gait == "rl_trajectory2")
    print(f"{case.gait}: paper {paper_says[case.gait]}; here {rep.steps_completed} steps: "
          + ("agrees" if ok else "does not reproduce"))"""),
]

TRAINING = [
    ("md", """# Training a policy yourself

Each shipped policy is made by a named recipe, `rl.recipes.RECIPES[NAME]` (the setting, the
reward, the DDPG settings, the budget, the walking evaluation and the checkpoint selection), and
`rl.recipe_runs.train_recipe` trains it (`python -m rl train --recipe NAME --seed S` from a shell).
The cell below trains the scale-1.5 recipe for 10 000 environment steps (about a minute on one
core) when `RUN_TRAINING` is true; the test suite leaves it off and executes the rest. Set it (or
the environment variable `RABBIT_NOTEBOOK_TRAIN=1`) to run it."""),
    ("code", """import os, tempfile, time
from pathlib import Path
import numpy as np
from rabbit_lab import paper
from rl.policy import load_policy
from rl.quality import core_measures
from rl.recipes import RECIPES
from rl.recipe_runs import train_recipe
RUN_TRAINING = os.environ.get("RABBIT_NOTEBOOK_TRAIN") == "1"
ROOT = Path.cwd().parent
for line in RECIPES["scale1.5"].changes:
    print("-", line)"""),
    ("code", """if RUN_TRAINING:
    out = Path(tempfile.mkdtemp()) / "scale1.5-s0"
    t0 = time.perf_counter()
    state = train_recipe("scale1.5", 0, out, steps=10_000)
    print(f"trained in {(time.perf_counter() - t0) / 60:.1f} min; first walker {state['first_walker']}")
    mine = load_policy(out / "best.pt")
    m = core_measures(lambda x: mine.hold(0.0, x), mine.act, mine.env_kwargs)
    print({k: round(m[k], 3) for k in ("loss_ratio_exact", "saturated_fraction",
                                        "peak_torque_ratio_oracle", "added_torque_rel_error")})
else:
    print("training skipped (RUN_TRAINING is False)")"""),
    ("md", """## Training curves of the shipped policies

From their run logs in `docs/rl_runs/RECIPE/seedS/` (walking evaluation every 5000 environment
steps; the training return does not predict walking, which is why checkpoints are chosen by
walking)."""),
    ("code", """logs = {}
for name in ("scale1.5", "scale3", "sat45"):
    run = paper.run_dir_of(load_policy(name), ROOT / "docs" / "rl_runs")
    logs[f"{name} ({run.parent.name}/{run.name})"] = log = paper.read_run_log(run)
    first = np.flatnonzero(log["walked"] >= 200)
    when = (f"first 200-step walk at {int(log['step'][first[0]])} steps, {log['wall_min'][first[0]]:.1f} min"
            if len(first) else "no 200-step walk")
    print(f"{name}: {len(log['step'])} evaluations, {when}")
paper.plot_training_curves(logs);"""),
    ("md", """## Learned α, β against the exact correction along the orbit

For a plant whose masses and inertias are s × the model's, the correction that restores exact
linearization is α* = (s − 1)(L_g L_f y)⁻¹ and β* = −(s − 1)(L_g L_f y)⁻¹ L_f² y. The loss sees α
and β only through the torque they add, α v + β, so α and β alone are not identified (on the
orbit v ≈ 0); the added torque is (`python -m rl quality NAME`, key `added_torque_rel_error`)."""),
    ("code", """for name in ("scale1.5", "scale3"):
    corr = paper.correction_along_orbit(load_policy(name))
    ea = (np.linalg.norm(corr["gain"] - corr["gain_exact"], axis=(1, 2))
          / np.linalg.norm(corr["gain_exact"], axis=(1, 2)))
    eb = np.linalg.norm(corr["beta"] - corr["beta_exact"], axis=1) / np.linalg.norm(corr["beta_exact"], axis=1)
    print(f"{name}: median relative error α {np.median(ea):.2f}, β {np.median(eb):.2f}")
    paper.plot_learned_correction(corr, title=f"policy {name}")"""),
    ("md", """## Animation

`rabbit_lab.plots.animate` draws a recorded run as a stick figure (also `python -m rabbit_hzd
animate RUN.npz -o walk.gif`)."""),
    ("code", """from IPython.display import HTML
from rabbit_lab.plots import animate
rep = paper.run_case(paper.figure2_cases(3.0)[1], steps=4)
anim = animate({"RL-enhanced, scale 3": rep}, t_max=1.0, fps=10)
HTML(anim.to_jshtml())"""),
]

CONTROLLERS = [
    ("md", """# IO, CLF-QP, RL-enhanced and oracle controllers side by side

The paper argues for RL by a comparison it does not run: CLF-based QP controllers handle torque
saturation "but assume perfect model knowledge", while IO linearization ignores input bounds.
`rabbit_hzd.clf_qp` is that controller (a RES-CLF-QP on the same outputs and the same compiled
L_f²y, L_gL_f y as the IO controller, torque-bounded, solved every 1 ms and held), and
`rabbit_hzd.plant.PlantSpec` gives plants beyond the paper's uniform scale. The full tables are
`docs/controllers.md` (`python scripts/controllers_report.py`); this notebook walks the
headline settings and draws the figures.

`QUICK` (the environment variable `RABBIT_NOTEBOOK_QUICK=1`, set by the test suite) walks 3
steps instead of 200, the CLF-QP alone."""),
    ("code", """import os
from pathlib import Path
import matplotlib.pyplot as plt
from rabbit_hzd.gait import load_gait
from rabbit_hzd.plotting import Trace, plot_tracking
from rabbit_hzd.walking import WalkConfig, walk
from rabbit_lab.controllers import controller_spec
QUICK = os.environ.get("RABBIT_NOTEBOOK_QUICK") == "1"
STEPS = 3 if QUICK else 200
gait = load_gait("rl_trajectory1")
SETTINGS = {"scale 3, 155 N m": (3.0, 155.0, ("io", "rl:scale3", "oracle", "clf-qp-oracle", "clf-qp")),
            "scale 1, 45 N m": (1.0, 45.0, ("io", "rl:sat45", "clf-qp"))}
if QUICK:
    SETTINGS = {"scale 3, 155 N m": (3.0, 155.0, ("clf-qp-oracle",))}
reports = {}
for title, (scale, limit, names) in SETTINGS.items():
    for name in names:
        rep = walk(gait, WalkConfig(scale=scale, steps=STEPS, controller=controller_spec(name, torque_limit=limit)))
        reports[(title, name)] = rep
        s = rep.summary()
        qp = f", QP failed {s['qp_failed']} of {s['qp_solves']}" if "qp_solves" in s else ""
        print(f"{title:<18} {name:<14} {rep.steps_completed:>3} steps ({rep.result.stop_reason}), "
              f"RMS ||y|| {rep.tracking_error_over(STEPS):.3g}, peak |u| {rep.peak_torque:.1f} N m{qp}")"""),
    ("md", """Compare, at scale 3 and 155 N m, the clipped oracle IO controller with the CLF-QP on the same
(true) model, which respects the bound inside its QP, and both with the CLF-QP on the nominal
model (`clf-qp`): the first two are the paper's "handles saturation with perfect model
knowledge", the last its "assumes perfect model knowledge" (`docs/controllers.md` sections 2-4
and its closing list say where each holds)."""),
    ("code", """for title in SETTINGS:
    traces = [Trace.from_report(rep, name) for (t, name), rep in reports.items() if t == title]
    plot_tracking(traces, steps_shown=min(STEPS, 5), title=f"rl_trajectory1, {title}")"""),
    ("md", """## Robustness maps: IO and CLF-QP over plant scale x torque limit

The sweep of `docs/controllers.md` section 4 (`python -m rabbit_hzd sweep ... --controllers
io,clf-qp,oracle,clf-qp-oracle`, 50 steps, 3 perturbed starts per cell), read from its CSV."""),
    ("code", """from rabbit_lab.plots import plot_sweep
from rabbit_lab.sweep import read_rows
sweep = Path.cwd().parent / "docs" / "controllers" / "sweep.csv"
if sweep.exists():
    plot_sweep(read_rows(sweep, repair=False), title="steps walked of 50: IO and CLF-QP, nominal and true model")
else:
    print(f"{sweep} is not there yet: python scripts/controllers_report.py writes it")"""),
    ("md", """## Bring your own controller

Any controller the package can run, yours included, is a factory `factory(gait, params)` at an import path
`module:attribute`. It gets the Gait and the nominal `RabbitParams`, and returns one of two things:
- a `FeedbackLaw`, a CasADi law that is compiled into the C loop like the built-in controllers;
- a plain callable `u = c(t, x)` (14 states to 4 torques), which runs every control period and is held
  in between.

The same name then works everywhere: `walk`, `simulate --controller`, `sweep --controllers`, the Poincaré
analysis and the family measure. Sweeps in worker processes import the controller by its path, so it
lives in a module. In your project that is a file of your package. Here the notebook writes one into a
scratch folder on `sys.path`.

The example controller is the IO controller with a linear output feedback in place of the finite-time
ψ_a: v = -k_p y - k_d ẏ, with a double pole at -1/ε (k_p = 1/ε², k_d = 2/ε, ε = 0.1 as for ψ_a)."""),
    ("code", '''import sys, tempfile
import numpy as np
MY_LAWS = """
import casadi as ca
from rabbit_hzd import IOController
from rabbit_hzd.feedback import FeedbackLaw

class LinearIO(FeedbackLaw):
    # IO linearization with v = -kp y - kd dy (a double pole at -1/epsilon) in place of psi_a
    def __init__(self, gait, params, epsilon=0.1):
        self.io = IOController(gait, model_params=params)  # the outputs and their Lie derivatives
        self.kp, self.kd = 1.0 / epsilon**2, 2.0 / epsilon
        self.n_params = self.io.n_params
    def structure_key(self):
        return f"linear-io-{self.kp:g}-{self.kd:g}/{self.io.structure_key()}"
    def parameters(self):
        return self.io.parameters()
    def model_slice(self):
        return self.io.model_slice()
    def output_terms(self, x, p, w=None):
        y, dy, *_ = self.io.terms(x, p)
        return y, dy, -self.kp * y - self.kd * dy
    def expression(self, x, p, w):
        y, dy, Lf2y, LgLfy, _, _ = self.io.terms(x, p)
        return ca.solve(LgLfy, -Lf2y - self.kp * y - self.kd * dy)

def linear_io(gait, params):
    return LinearIO(gait, params)
"""
home = Path(tempfile.mkdtemp(prefix="my_laws-"))
(home / "my_laws.py").write_text(MY_LAWS)
sys.path.insert(0, str(home))
for name in ("io", "my_laws:linear_io"):
    rep = walk(gait, WalkConfig(scale=1.2, steps=STEPS, controller=name))
    print(f"{name:<18} scale 1.2: {rep.steps_completed} steps ({rep.result.stop_reason}), "
          f"RMS ||y|| {rep.tracking_error_over(STEPS):.3g} rad, peak |u| {rep.peak_torque:.1f} N m")'''),
    ("md", """### Measured against `io` by a sweep

Both controllers walk the same grid of plants: mass and inertia scaled by 0.8 to 1.4 (the paper's IO
controller falls at 1.5), 30 steps from five perturbed starts each (σ = 0.02 rad and rad/s). The sweep runs on
two worker processes, which import `my_laws:linear_io` by its path. Read off where each controller stops
walking: both have the same ε, so the difference is the feedback's form, not its speed."""),
    ("code", """from rabbit_lab.sweep import make_grid, run_sweep, walk_rates
SCALES = [1.0, 1.2] if QUICK else [0.8, 1.0, 1.1, 1.2, 1.3, 1.4]
SEEDS, SWEEP_STEPS = (1, 2) if QUICK else (5, 30)
NAMES = ["io", "my_laws:linear_io"]
tasks = make_grid("rl_trajectory1", NAMES, SCALES, [None], [0.1], seeds=SEEDS, steps=SWEEP_STEPS, perturb=0.02)
rows = run_sweep(tasks, workers=1 if QUICK else 2)
for name, rate in walk_rates(rows).items():
    print(f"{name:<18} walked {rate['walked']} of {rate['runs']} runs "
          f"(95 % interval {rate['low']:.2f}-{rate['high']:.2f})")
for s in SCALES:
    walked = {c: sum(int(r["steps_walked"]) == SWEEP_STEPS for r in rows
                     if float(r["scale"]) == s and r["controller"] == c) for c in NAMES}
    print(f"scale {s:g}: " + ", ".join(f"{c} walked {k} of {SEEDS} starts" for c, k in walked.items()))"""),
    ("md", """### Measured against `io` by the Poincaré map

On the nominal plant, both controllers track the same periodic orbit. What differs is how fast they return
to it after a perturbation: the spectrum of the Poincaré map's Jacobian at its fixed point, on the
post-impact section. Both controllers enforce the same virtual constraints, so the eigenvalue of the hybrid
zero dynamics (the dominant one) should be the same for both. The others belong to the transverse dynamics:
ψ_a converges in finite time, and a linear law only exponentially."""),
    ("code", """from poincare.rabbit import analyze_gait
for name in ("io", "my_laws:linear_io"):
    an, info = analyze_gait(gait, WalkConfig(controller=name), warmup_steps=2 if QUICK else 30)
    if an is None:
        print(f"{name}: no periodic orbit found ({info})")
        continue
    mags = np.sort(an.eigenvalue_magnitudes)[::-1]
    print(f"{name:<18} |lambda| {', '.join(f'{m:.3g}' for m in mags[:4])} ... "
          f"(dominant {an.dominant:.4f}, {'stable' if an.stable else 'unstable'})")"""),
]


def build(cells):
    nb = new_notebook()
    nb.cells = [new_markdown_cell(src) if kind == "md" else new_code_cell(src) for kind, src in cells]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return nb


TRANSFER = [
    ("md", """# Does it transfer? The rigid engine and MuJoCo side by side

Every controller of the package is designed, trained and judged on the package's own rigid model: a point
foot, an instantaneous impact map, the controller evaluated continuously or held at exact samples. The step
legged-locomotion practice takes before hardware is an independent engine: here MuJoCo, with a compliant
contact, a spherical foot, and the controller reading the state every millisecond
(`rabbit_hzd.mujoco_plant`, `rabbit_hzd.mujoco_sim`). The same `walk` and `WalkConfig` run both; only
`engine="mujoco"` changes.

This notebook shows the two engines on the same walk (joint trajectories, the floor's force, the impact's
first milliseconds), then the table of every controller in both (`docs/sim_to_sim.md`, written by
`python scripts/sim_to_sim_report.py`). `QUICK` (`RABBIT_NOTEBOOK_QUICK=1`, the test suite) walks 2 steps
instead of 10."""),
    ("code", """import json, os
from pathlib import Path
import numpy as np
import matplotlib.pyplot as plt
from rabbit_hzd.gait import load_gait
from rabbit_hzd.mujoco_sim import MujocoSensing
from rabbit_hzd.walking import WalkConfig, walk
QUICK = os.environ.get("RABBIT_NOTEBOOK_QUICK") == "1"
STEPS = 2 if QUICK else 10
gait = load_gait("rl_trajectory1")
rigid = walk(gait, WalkConfig(steps=STEPS))
soft = walk(gait, WalkConfig(steps=STEPS, engine="mujoco"))
for name, rep in (("rigid", rigid), ("mujoco", soft)):
    r = rep.result
    steps = np.diff(np.r_[0.0, r.impact_times])
    print(f"{name:<7} {rep.steps_completed} steps ({r.stop_reason}), mean step {steps.mean():.4f} s, "
          f"RMS ||y|| {rep.tracking_error_over(STEPS):.4f} rad, peak |u| {rep.peak_torque:.1f} N m")"""),
    ("md", """## Joint trajectories

The same gait tracked in both engines: the joint angles against time. MuJoCo's steps last slightly longer
(the foot's sphere rolls a few millimetres and the contact gives 0.75 mm), so the curves drift apart
step by step while keeping their shape."""),
    ("code", """fig, axes = plt.subplots(2, 2, figsize=(10, 5), sharex=True)
labels = ["q1 stance hip", "q2 swing hip", "q3 stance knee", "q4 swing knee"]
for i, ax in enumerate(axes.flat):
    for name, rep, style in (("rigid", rigid, "-"), ("mujoco", soft, "--")):
        ax.plot(rep.result.t, rep.result.x[:, 2 + i], style, label=name)
    ax.set_title(labels[i]); ax.set_ylabel("rad")
axes[1, 0].set_xlabel("t [s]"); axes[1, 1].set_xlabel("t [s]"); axes[0, 0].legend()
fig.tight_layout()"""),
    ("md", """## The floor's force on the stance foot

The rigid engine's stance force is the constraint force of the pinned foot; MuJoCo's is its soft contact's.
Through the stance they agree; at touchdown the rigid engine has an impulse (not drawn) where MuJoCo has a
few milliseconds of large force."""),
    ("code", """fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
for name, rep, style in (("rigid", rigid, "-"), ("mujoco", soft, "--")):
    r = rep.result
    axes[0].plot(r.t, r.lam[:, 1], style, label=name)
    axes[1].plot(r.t, r.lam[:, 0] / np.maximum(r.lam[:, 1], 1.0), style, label=name)
axes[0].set_ylabel("normal force [N]"); axes[1].set_ylabel("tangential / normal")
axes[1].axhline(gait.params.mu, color="k", lw=0.5); axes[1].axhline(-gait.params.mu, color="k", lw=0.5)
axes[0].set_ylim(0, 1500); axes[1].set_ylim(-1, 1)
for ax in axes: ax.set_xlabel("t [s]")
axes[0].legend(); fig.tight_layout()"""),
    ("md", """## The impact's first milliseconds

At touchdown the IO controller sees the contact's transient: the state's rates jump over a few physics
steps instead of instantly. Commanding from those samples gives torque spikes; the MuJoCo loop therefore
holds the torque commanded before the touchdown for `MujocoSensing.touchdown_hold` (1 ms). With the hold
off (`touchdown_hold=0`) the spike is there."""),
    ("code", """spiky = walk(gait, WalkConfig(steps=STEPS, engine="mujoco", sensing=MujocoSensing(touchdown_hold=0.0)))
td = soft.result.impact_times[0]
fig, ax = plt.subplots(figsize=(8, 3.5))
for name, rep, style in (("rigid", rigid, "-"), ("mujoco, 1 ms hold", soft, "--"), ("mujoco, no hold", spiky, ":")):
    r = rep.result
    near = (r.t > td - 0.01) & (r.t < td + 0.02)
    ax.plot(r.t[near] - td, np.abs(r.u[near]).max(axis=1), style, label=name)
ax.set_xlabel("t - first touchdown [s]"); ax.set_ylabel("max |u_i| [N m]"); ax.legend()
print(f"peak |u| with the hold {soft.peak_torque:.1f} N m, without {spiky.peak_torque:.1f} N m "
      f"(rigid {rigid.peak_torque:.1f})")"""),
    ("md", """## Every controller in both engines

The table of `docs/sim_to_sim.md` (its data, `docs/sim_to_sim.json`): per controller and setting the runs
walked in each engine. The family is 40 plants of issue 27's family; the single plants walk 50 steps."""),
    ("code", """data = json.loads((Path("..") / "docs" / "sim_to_sim.json").read_text())["data"]
res = {(r["controller"], r["setting"], r["engine"]): r for r in data["results"]}
names = list(dict.fromkeys(r["controller"] for r in data["results"]))
settings = list(dict.fromkeys(r["setting"] for r in data["results"]))
print(f"{'controller':<34}" + "".join(f"{s:>22}" for s in settings))
for n in names:
    cells = []
    for s in settings:
        a, b = res.get((n, s, "rigid")), res.get((n, s, "mujoco"))
        cells.append("—" if a is None else f"{a['walked']}/{a['runs']} -> {b['walked']}/{b['runs']}")
    print(f"{n:<34}" + "".join(f"{c:>22}" for c in cells))
print("(rigid -> MuJoCo, runs walked)")"""),
]

NOTEBOOKS = {"01_gaits.ipynb": GAITS, "02_io_controller_baseline.ipynb": BASELINE,
             "03_rl_enhanced_mismatch.ipynb": MISMATCH, "04_torque_saturation.ipynb": SATURATION,
             "05_untrained_trajectories.ipynb": UNTRAINED, "06_training.ipynb": TRAINING,
             "07_controllers.ipynb": CONTROLLERS, "08_transfer.ipynb": TRANSFER}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--execute", action="store_true", help="run the notebooks and keep the outputs")
    ap.add_argument("--only", action="append", default=None, metavar="NAME",
                    help="only this notebook (e.g. 07_controllers.ipynb; repeatable)")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="write the notebooks here instead of notebooks/ (a trial run)")
    args = ap.parse_args(argv)
    out = ROOT / "notebooks" if args.out is None else Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    unknown = sorted(set(args.only or ()) - set(NOTEBOOKS))
    if unknown:
        ap.error(f"--only {', '.join(unknown)}: not one of {', '.join(NOTEBOOKS)}")
    for name, cells in NOTEBOOKS.items():
        if args.only and name not in args.only:
            continue
        nb = build(cells)
        if args.execute:
            from nbclient import NotebookClient
            NotebookClient(nb, timeout=600, kernel_name="python3",
                           resources={"metadata": {"path": str(out)}}).execute()
        nbformat.write(nb, out / name)
        print(f"wrote {out / name}")


if __name__ == "__main__":
    main()
