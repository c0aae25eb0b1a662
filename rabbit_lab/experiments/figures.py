"""The paper's figures from the shipped gaits and policies, written to docs/figures/.

Run: ``python scripts/make_figures.py [--out docs/figures] [--only fig2,fig3,...] [--no-check]``

==========================  ======================================================
file                        content
==========================  ======================================================
fig2_scale1.5.png           paper Fig. 2, left: masses/inertias x 1.5
fig2_scale3.png             paper Fig. 2, right: masses/inertias x 3
eigenvalues.png             the eigenvalue table's spectra, unit circle
fig3_saturation.png         paper Fig. 3: nominal plant at 45 N m
fig4_untrained.png          paper Fig. 4: phase portraits; untrained trajectories
training_curves.png         training curves of the shipped policies (docs/rl_runs)
learned_vs_exact_*.png      learned alpha, beta against the exact correction
walk_rl_scale3.gif          animation: RL-enhanced walking, original falling (x 3)
==========================  ======================================================

Every run's steps, stop reason, RMS ||y|| over 10 steps, peak torque and dominant
|lambda| are checked against docs/rl_results.md (``python scripts/rl_experiments.py``):
the script exits 1 when they differ, so figures and tables cannot drift apart.
Nothing here trains.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from rabbit_lab.experiments import command_line

FIGURES = ("fig2", "eigenvalues", "fig3", "fig4", "training", "correction", "gif")


@command_line
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="output directory")
    ap.add_argument("--docs", default="docs", help="the results directory (default: ./docs; the scripts/ wrapper "
                                                   "passes the repository's)")
    ap.add_argument("--only", default=",".join(FIGURES),
                    help=f"comma-separated subset of {','.join(FIGURES)}")
    ap.add_argument("--no-check", action="store_true",
                    help="do not compare the numbers with docs/rl_results.md")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    if args.out is None:
        args.out = str(docs / "figures")
    only = set(args.only.split(","))
    unknown = only - set(FIGURES)
    if unknown:
        ap.error(f"--only: unknown {sorted(unknown)}; choose from {','.join(FIGURES)}")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rabbit_lab import paper
    from rabbit_lab.plots import animate
    from rl.policy import load_policy

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = None if args.no_check else paper.read_results(docs / "rl_results.json")
    problems: list[str] = []
    t0 = time.perf_counter()

    def check(reports):
        if results is not None:
            for case, rep in reports:
                problems.extend(paper.compare_with_results(case, rep, results))

    def done(name):
        plt.close("all")
        print(f"wrote {out / name} ({time.perf_counter() - t0:.0f} s)", flush=True)

    fig2 = {}
    if "fig2" in only or "gif" in only:
        for scale in (1.5, 3.0):
            name = f"fig2_scale{scale:g}.png"
            _, fig2[scale] = paper.figure2(scale, path=out / name)
            check(fig2[scale])
            done(name)
    if "eigenvalues" in only:
        rows = paper.eigenvalue_rows()
        paper.plot_eigenvalue_rows(rows, path=out / "eigenvalues.png")
        for r in rows:
            lam = "no orbit" if r.dominant is None else f"{r.dominant:.3f}"
            print(f"  {r.case.label:<28} scale {r.case.scale:<4g} |λ| {lam:<9} paper "
                  f"{'—' if r.paper is None else r.paper}")
            if results is not None:
                problems.extend(paper.compare_with_results(r.case, None, results, r.dominant,
                                                           check_dominant=True))
        done("eigenvalues.png")
    if "fig3" in only:
        _, reps = paper.figure3(path=out / "fig3_saturation.png")
        check(reps)
        done("fig3_saturation.png")
    if "fig4" in only:
        _, reps = paper.figure4(path=out / "fig4_untrained.png")
        check(reps)
        done("fig4_untrained.png")
    if "training" in only:
        logs = {}
        for name in ("scale1.5", "scale3", "sat45"):
            pol = load_policy(name)
            run = paper.run_dir_of(pol, docs / "rl_runs")
            logs[f"{name} ({run.parent.name}/{run.name})"] = paper.read_run_log(run)
        paper.plot_training_curves(logs, path=out / "training_curves.png")
        done("training_curves.png")
    if "correction" in only:
        for name in ("scale1.5", "scale3"):
            corr = paper.correction_along_orbit(load_policy(name))
            paper.plot_learned_correction(corr, path=out / f"learned_vs_exact_{name}.png",
                                          title=f"policy {name}: learned against exact correction "
                                          f"along {paper.TRAINING_GAIT} (scale {corr['scale']:g})")
            done(f"learned_vs_exact_{name}.png")
    if "gif" in only:
        reps = dict((c.controller, r) for c, r in fig2[3.0] if c.torque_limit is None)
        t_max = min(3.0, float(reps["rl"].result.t[-1]))
        animate({"RL-enhanced controller (shipped policy scale3)": reps["rl"],
                 "original IO controller": reps["io"]}, t_max=t_max, fps=20, dpi=60,
                path=out / "walk_rl_scale3.gif", title="masses and inertias x 3")
        done("walk_rl_scale3.gif")
    if problems:
        print("\nthe figures' numbers differ from docs/rl_results.md (regenerate it with "
              "`python scripts/rl_experiments.py --runs docs/rl_runs`):", file=sys.stderr)
        for p in problems:
            print("  " + p, file=sys.stderr)
        return 1
    if results is not None:
        print("every number checked agrees with docs/rl_results.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
