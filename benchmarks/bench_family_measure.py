"""Benchmark: the family measure, in units of one compiled nominal 200-step walk timed in the same run.

Run:  python benchmarks/bench_family_measure.py [--policy family] [--plants 40] [--workers 2] [--repeat 3]

Times, in this order on this machine:

* ``unit``: one 200-step walk of the IO controller on the nominal plant from x+ on the policy's gait
  (compiled, no recording; the closed loop built and warmed first), median of ``--repeat``;
* ``measure``: the whole command ``python -m rl quality POLICY --plants N --workers W --json`` as a user
  runs it (a fresh interpreter: imports, the workers' start, the compiled libraries loaded from the
  cache), once.

With ``--baseline-tree DIR`` (a checkout of an older commit, e.g. ``git worktree add /tmp/before 36ac4fa``, the
last commit whose adaptive estimators were sampled from Python every period), the same command runs on that tree
with ``--baseline-plants`` plants and the same workers, in the same run, and its units per plant per worker are
given beside this tree's.

Issue 42's goal for ``--plants 40 --workers 2`` is a ratio of at most 700.  What a plant costs is its walks
(every controller of the measure from x+ and the perturbed starts, 200 steps each, a fall ending a walk early)
and the 20-step measures; the adaptive estimators are sampled inside the compiled loop
(:mod:`rabbit_hzd.estimator_functions`, ``csrc/held.c``), the policies' corrections from Python every period.

The last line is ``family_measure_s=<s> unit_walk_s=<median s> ratio=<measure/unit> plants=<N> workers=<W>``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import machine_line, timed  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def unit_walk(gait: str, repeat: int) -> float:
    """Median seconds of one compiled 200-step nominal walk on ``gait`` (built and warmed first)."""
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    loop = build_closed_loop(load_gait(gait), WalkConfig())
    loop.run(steps=2, record=False)
    t, res = timed(lambda: loop.run(steps=200, record=False), repeat)
    if res.steps_completed != 200:
        raise SystemExit(f"the nominal walk on {gait} fell after {res.steps_completed} steps: no unit to time against")
    return t


def run_measure(tree: Path, args, plants: int) -> tuple[float, dict]:
    """Seconds of the whole command on ``tree`` (its packages first on the path), and its JSON; with
    ``args.in_process`` this tree's ``rl`` main in this interpreter."""
    cmd = [sys.executable, "-m", "rl", "quality", args.policy, "--plants", str(plants), "--plant-seed",
           str(args.plant_seed), "--workers", str(args.workers), "--json"]
    if args.steps is not None:
        cmd += ["--steps", str(args.steps)]
    if args.in_process and tree == ROOT:
        import contextlib
        import io

        from rl.__main__ import main as rl_main

        buf, err = io.StringIO(), io.StringIO()
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
            code = rl_main(cmd[3:])
        seconds = time.perf_counter() - t0
        if code:
            raise SystemExit(f"{' '.join(cmd[3:])} failed ({code}): {err.getvalue().strip()[-2000:]}")
        return seconds, json.loads(buf.getvalue())
    env = dict(os.environ, PYTHONPATH=str(tree) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[1:])} on {tree} failed ({out.returncode}): {out.stderr.strip()[-2000:]}")
    return seconds, json.loads(out.stdout)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", default="family", help="the policy measured (default family)")
    ap.add_argument("--plants", type=int, default=40, help="plants of the family (default 40)")
    ap.add_argument("--plant-seed", type=int, default=0, help="seed of the plants (default 0)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--steps", type=int, default=None, help="steps a walk must walk (default the measure's, 200)")
    ap.add_argument("--repeat", type=int, default=3, help="repeats of the unit walk (median; default 3)")
    ap.add_argument("--in-process", action="store_true",
                    help="run the command's main in this interpreter (no start-up of a fresh one): a smoke run's")
    ap.add_argument("--baseline-tree", type=Path, default=None,
                    help="also run the command on this checkout (an older commit), in the same run")
    ap.add_argument("--baseline-plants", type=int, default=8, help="plants of the baseline's run (default 8)")
    args = ap.parse_args(argv)
    print(machine_line(), flush=True)
    if args.plants < 1 or args.workers < 1 or args.repeat < 1:
        ap.error("--plants, --workers and --repeat must be positive")

    from rl.policy import load_policy

    gait = load_policy(args.policy).env_kwargs.get("gait", "nominal")
    unit = unit_walk(gait, args.repeat)
    measure, q = run_measure(ROOT, args, args.plants)
    ratio = measure / unit
    base = None
    if args.baseline_tree is not None:
        base = run_measure(args.baseline_tree.resolve(), args, args.baseline_plants)[0] / unit
    print(f"The family measure of {args.policy} ({args.plants} plants, seed {args.plant_seed}, {args.workers} "
          f"workers) against one compiled nominal 200-step walk on {gait}")
    print(f"  {'what':<48} {'seconds':>10} {'units':>8}")
    print(f"  {'unit: nominal 200-step walk (median of ' + str(args.repeat) + ')':<48} {unit:>10.3f} {1:>8}")
    print(f"  {'rl quality ' + args.policy + ' --plants ' + str(args.plants):<48} {measure:>10.1f} {ratio:>8.0f}")
    print(f"  per plant per worker: {ratio * args.workers / args.plants:.1f} units; walk rates: policy "
          f"{q['walk_rate']:.2f}, oracle {q['oracle_walk_rate']:.2f}")
    if base is not None:
        per, per_base = ratio * args.workers / args.plants, base * args.workers / args.baseline_plants
        print(f"  baseline {args.baseline_tree} ({args.baseline_plants} plants): {base:.0f} units, "
              f"{per_base:.1f} per plant per worker ({per_base / per:.1f}x this tree's)")
    print(f"family_measure_s={measure:.1f} unit_walk_s={unit:.3f} ratio={ratio:.0f} plants={args.plants} "
          f"workers={args.workers}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
