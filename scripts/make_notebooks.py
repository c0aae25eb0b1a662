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
from bezier_gaits import load_gait, available_gaits
from bezier_gaits.optimizer import GaitSpec, optimize_gait
from bezier_gaits.check import check_gait
from bezier_gaits.cli import plot_gait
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
    X = g.nodes_x
    th = X[:, 6] + X[:, 2] + 0.5 * X[:, 4]
    dth = X[:, 13] + X[:, 9] + 0.5 * X[:, 11]
    ax.plot(th, dth, "o-", ms=3, label=f"{name} (max hip {g.max_hip_height:.3f} m)")
ax.set_xlabel("θ [rad]"); ax.set_ylabel("dθ/dt [rad/s]"); ax.legend(); ax.set_title("phase portraits");"""),
]

BASELINE = [
    ("md", """# The original IO controller under model-plant mismatch and torque saturation

Reproduces the baseline half of the paper's section 4.3 with the library: the *original IO
controller* (equation 7, nominal model) against the *oracle* (the plant's true model) on plants
whose link masses and inertias are scaled by 1.5 and 3, with and without torque saturation, and
the Poincaré analysis of the resulting periodic gaits.  The full table is produced by
`scripts/baseline_experiments.py` into `docs/results.md`."""),
    ("code", """import numpy as np
import matplotlib.pyplot as plt
from bezier_gaits import load_gait
from rabbit_hzd.walking import WalkConfig, walk
from poincare.cli import analyze_gait
nominal = load_gait("nominal")
demanding = load_gait("demanding")"""),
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
    "oracle, scale 3, 155 N m": WalkConfig(scale=3.0, steps=10, controller="oracle", torque_limit=155.0),
}, title="nominal gait")"""),
    ("md", """## Severe saturation, 45 N m, on the demanding gait (style of the paper's Fig. 3)

The minimum-torque nominal gait never asks for 45 N m, so the saturation experiment is run on the
shipped `demanding` gait (1.4 m/s, nominal peak 83 N m)."""),
    ("code", """show(demanding, {
    "original IO, no limit": WalkConfig(steps=10),
    "original IO, 45 N m": WalkConfig(steps=10, torque_limit=45.0),
}, title="demanding gait, scale 1")"""),
    ("md", "## Poincaré analysis: dominant eigenvalue where a periodic orbit exists"),
    ("code", """rows = []
for ctl, scale, limit in [("io", 1.0, None), ("io", 1.5, None), ("io", 1.5, 105.0),
                          ("oracle", 1.5, None), ("oracle", 3.0, None), ("oracle", 3.0, 155.0)]:
    an, info = analyze_gait(nominal, scale=scale, torque_limit=limit, controller=ctl)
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
        rep = walk(nominal, WalkConfig(scale=scale, steps=50, epsilon=e, record_every=10))
        out.append(f"ε={e:g}: {rep.steps_completed}")
    print(f"scale {scale}: " + ", ".join(out))"""),
]


def build(cells):
    nb = new_notebook()
    nb.cells = [new_markdown_cell(src) if kind == "md" else new_code_cell(src) for kind, src in cells]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return nb


NOTEBOOKS = {"01_gaits.ipynb": GAITS, "02_io_controller_baseline.ipynb": BASELINE}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--execute", action="store_true", help="run the notebooks and keep the outputs")
    args = ap.parse_args()
    out = ROOT / "notebooks"
    out.mkdir(exist_ok=True)
    for name, cells in NOTEBOOKS.items():
        nb = build(cells)
        if args.execute:
            from nbclient import NotebookClient
            NotebookClient(nb, timeout=600, kernel_name="python3",
                           resources={"metadata": {"path": str(out)}}).execute()
        nbformat.write(nb, out / name)
        print(f"wrote notebooks/{name}")


if __name__ == "__main__":
    main()
