"""Benchmark: solve time of the nominal gait from a cold start, and the whole optimize process.

Run:  python benchmarks/bench_gait_optimizer.py

"Cold start" = the built-in initial guess, no user guess; the compiled-function
cache is warm (the optimizer itself runs in CasADi's SX virtual machine, so no
compilation is involved).  Reports medians over repeats of (a) the in-process
IPOPT solve, (b) the whole ``python -m bezier_gaits optimize`` process from start
to file written.  The last line is ``solve_seconds=<number>``.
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

from bezier_gaits.optimizer import GaitSpec, optimize_gait  # noqa: E402


def main(argv=None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="in-process solves (median)")
    ap.add_argument("--processes", type=int, default=3, help="whole optimize processes timed (median)")
    ap.add_argument("--nodes", type=int, default=21, help="collocation nodes (21: the shipped gaits')")
    args = ap.parse_args(argv)
    if not (1 <= args.repeat <= 100 and 1 <= args.processes <= 100 and 5 <= args.nodes <= 201):
        raise SystemExit("error: --repeat and --processes from 1 to 100, --nodes from 5 to 201")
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
    print(f"Nominal gait (0.75 m/s, {nodes} nodes, degree 5), medians")
    print(f"  {'what':<44} {'seconds':>8}")
    print(f"  {'NLP construction (SX expansion, derivatives)':<44} {statistics.median(builds):>8.3f}")
    print(f"  {'IPOPT solve':<44} {statistics.median(solves):>8.3f}")
    print(f"  {'whole optimize process (start to file)':<44} {statistics.median(procs):>8.3f}")
    print(f"  IPOPT iterations: {iters[0]} (all runs: {sorted(set(iters))})")
    print(f"solve_seconds={statistics.median(solves):.3f}")


if __name__ == "__main__":
    main()
