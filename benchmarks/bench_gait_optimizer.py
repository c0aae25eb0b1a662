"""Benchmark: solve time of the nominal gait from a cold start, the whole optimize process, and the shipped
family gait's own recorded command.

Run:  python benchmarks/bench_gait_optimizer.py [--family-plants N]

"Cold start" = the built-in initial guess, no user guess; the compiled-function
cache is warm (the optimizer itself runs in CasADi's SX virtual machine, so no
compilation is involved).  Reports medians over repeats of (a) the in-process
IPOPT solve, (b) the whole ``python -m bezier_gaits optimize`` process from start
to file written, and (c) the whole command recorded in ``family_trajectory1`` (one gait for the design model and
a family's plants, each with its own collocation points, the plants chosen by constraint generation:
:mod:`bezier_gaits.family`; ``--family-plants`` and ``--family-rounds`` replace its own, ``--family-plants 0``
skips it), beside (b) as the ratio.  The last line is ``solve_seconds=<number>``.
"""
from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import machine_line  # noqa: E402  (benchmarks/ is not a package)

from bezier_gaits.optimizer import GaitSpec, optimize_gait  # noqa: E402


def main(argv=None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="in-process solves (median)")
    ap.add_argument("--processes", type=int, default=3, help="whole optimize processes timed (median)")
    ap.add_argument("--nodes", type=int, default=21, help="collocation nodes (21: the shipped gaits')")
    ap.add_argument("--family-plants", type=int, default=None, metavar="N",
                    help="first plants of the family gait's recorded command (default: its own; 0: skip the row)")
    ap.add_argument("--family-rounds", type=int, default=None, metavar="R",
                    help="its rounds of constraint generation (default: its own)")
    args = ap.parse_args(argv)
    print(machine_line(), flush=True)
    if not (1 <= args.repeat <= 100 and 1 <= args.processes <= 100 and 5 <= args.nodes <= 201):
        raise SystemExit("error: --repeat and --processes from 1 to 100, --nodes from 5 to 201")
    if args.family_plants is not None and not 0 <= args.family_plants <= 1000:
        raise SystemExit("error: --family-plants from 0 (skip) to 1000")
    if args.family_rounds is not None and not 0 <= args.family_rounds <= 100:
        raise SystemExit("error: --family-rounds from 0 to 100")
    repeat, nodes = args.repeat, args.nodes
    solves, builds, iters = [], [], []
    for _ in range(repeat):
        g = optimize_gait(GaitSpec(speed=0.75, nodes=nodes))
        solves.append(g.solver["solve_seconds"])
        builds.append(g.solver["build_seconds"])
        iters.append(g.solver["iterations"])
    procs = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.processes):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "bezier_gaits", "optimize", "--speed", "0.75",
                            "--nodes", str(nodes), "--quiet", "-o", str(Path(tmp) / "g.json")], cwd=ROOT, check=True,
                           capture_output=True)
            procs.append(time.perf_counter() - t0)
    family = None if args.family_plants == 0 else family_row(args.family_plants, args.family_rounds, nodes)
    print(f"Nominal gait (0.75 m/s, {nodes} nodes, degree 5), medians")
    print(f"  {'what':<44} {'seconds':>8}")
    print(f"  {'NLP construction (SX expansion, derivatives)':<44} {statistics.median(builds):>8.3f}")
    print(f"  {'IPOPT solve':<44} {statistics.median(solves):>8.3f}")
    print(f"  {'whole optimize process (start to file)':<44} {statistics.median(procs):>8.3f}")
    print(f"  IPOPT iterations: {iters[0]} (all runs: {sorted(set(iters))})")
    if family is not None:
        g, wall = family
        fam = g.solver["family"]
        n_solves = max(1, len(fam.get("rounds", [])))
        solve = g.solver["solve_seconds"]
        print(f"The shipped family gait's recorded command ({nodes} nodes): {fam['design']['plants']} plants first, "
              f"{fam['plants']} at the end, {n_solves} solve(s), one run:")
        print(f"  {'the whole command (solves and pool walks)':<44} {wall:>8.3f}")
        print(f"  {'its last NLP construction':<44} {g.solver['build_seconds']:>8.3f}")
        print(f"  {'its last IPOPT solve':<44} {solve:>8.3f}")
        ratio = wall / statistics.median(procs)
        print(f"  IPOPT iterations (last solve): {g.solver['iterations']}; the command {ratio:.0f}x the nominal "
              "gait's whole process")
        print(f"family_command_seconds={wall:.3f}")
    print(f"solve_seconds={statistics.median(solves):.3f}")


def family_row(plants: int | None, rounds: int | None, nodes: int):
    """``family_trajectory1``'s recorded command run in this process (``--family-plants``, ``--family-rounds``
    and ``--nodes`` replaced where given): (the gait, wall seconds of the whole command)."""
    from bezier_gaits.cli import main as cli_main
    from bezier_gaits.cli import recorded_arguments
    from rabbit_hzd.gait import load_gait

    drop = ("--nodes", *(("--family-plants",) if plants is not None else ()),
            *(("--family-rounds",) if rounds is not None else ()))
    keep = recorded_arguments(load_gait("family_trajectory1").command, drop)
    keep += ["--family-plants", str(plants)] if plants is not None else []
    keep += ["--family-rounds", str(rounds)] if rounds is not None else []
    import contextlib
    import io

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "family.json"
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
            code = cli_main([*keep, "--nodes", str(nodes), "--quiet", "-o", str(out)])
        wall = time.perf_counter() - t0
        if code != 0:
            print(err.getvalue(), file=sys.stderr)
            raise SystemExit(f"error: the family gait's command exited {code}")
        return load_gait(str(out)), wall


if __name__ == "__main__":
    main()
