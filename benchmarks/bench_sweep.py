"""Throughput of ``python -m rabbit_hzd sweep``: a fixed 48-run grid on 1 worker, on all cores, on Ray.

The grid: gait ``nominal``, controllers io and oracle, scales 1, 1.5, 2, 3, torque limits
none, 20, 30 N m, 2 seeds of a 0.01 perturbation, 50 steps each (48 runs). Every
configuration starts cold (worker processes and their compiled-function contexts built
inside the timing, the on-disk compile cache warm), and runs the same tasks:

* ``1 worker``  -- :func:`rabbit_lab.sweep.run_sweep` in this process (its per-process
  context cache cleared first);
* ``pool``      -- a local pool of ``os.cpu_count()`` spawned processes;
* ``ray``       -- local Ray with as many CPUs (``ray.init`` itself is timed separately and
  not counted: a cluster is started once, not per sweep).

Ray's overhead per task is the median round trip of an empty remote task, beside the
median wall time of one 50-step run. The rows of all configurations are checked equal.

The line before the last: ``ray_runs_per_s=... ray_task_overhead_ms=... ray_overhead_fraction=...``.
Last line: ``sweep_runs_per_s_1=... sweep_runs_per_s_all=... scaling=...`` (scaling = the
all-core rate over the one-worker rate; goal >= 0.85 x cores).

    python benchmarks/bench_sweep.py [--repeats 1] [--no-ray]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine_line  # noqa: E402  (benchmarks/ is not a package)

from rabbit_lab import sweep  # noqa: E402


def grid(steps: int = 50):
    return sweep.make_grid("nominal", ["io", "oracle"], [1.0, 1.5, 2.0, 3.0], [None, 20.0, 30.0],
                           [0.1], seeds=2, steps=steps, perturb=0.01)


def _strip(rows):
    return sorted(tuple((k, repr(r[k])) for k in sweep.ROW_FIELDS if k != "wall_seconds") for r in rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1, help="timings per configuration (median)")
    ap.add_argument("--no-ray", action="store_true", help="skip Ray")
    ap.add_argument("--steps", type=int, default=50, help="steps per run (default 50; fewer for a smoke test)")
    args = ap.parse_args(argv)
    print(machine_line(), flush=True)
    tasks = grid(args.steps)
    assert len(tasks) == 48, len(tasks)
    cores = os.cpu_count() or 1
    # warm the on-disk compile cache (not timed): every plant and controller library exists
    sweep.run_sweep(sweep.make_grid("nominal", ["io", "oracle"], [1.0, 1.5, 2.0, 3.0], [None],
                                    [0.1], steps=1))

    def timed(label, **kw):
        walls, rows = [], None
        for _ in range(args.repeats):
            sweep._context.cache_clear()
            sweep._checked_gait.cache_clear()
            t0 = time.perf_counter()
            rows = sweep.run_sweep(tasks, **kw)
            walls.append(time.perf_counter() - t0)
        wall = statistics.median(walls)
        print(f"{label:<28} {wall:8.2f} s  {len(tasks) / wall:7.2f} runs/s", flush=True)
        return wall, rows

    print(f"{len(tasks)} runs of {args.steps} steps; {cores} cores")
    print(f"{'configuration':<28} {'wall':>10}  {'rate':>12}")
    w1, rows1 = timed("1 worker (this process)", workers=1)
    wall_run = statistics.median(r["wall_seconds"] for r in rows1)
    wn, rowsn = timed(f"pool, {cores} processes", workers=cores)
    assert _strip(rows1) == _strip(rowsn), "the pool's rows differ from the one-worker rows"
    rate1, raten = len(tasks) / w1, len(tasks) / wn
    scaling = raten / rate1
    print(f"scaling on {cores} cores: {scaling:.2f} (goal >= {0.85 * cores:.2f}); median run "
          f"{wall_run * 1e3:.0f} ms")
    if not args.no_ray:
        import ray

        t0 = time.perf_counter()
        ray.init(num_cpus=cores, include_dashboard=False, log_to_driver=False,
                 configure_logging=False)
        t_init = time.perf_counter() - t0
        try:
            wr, rowsr = timed(f"ray, {cores} CPUs", workers=cores, use_ray=True)
            assert _strip(rows1) == _strip(rowsr), "Ray's rows differ from the one-worker rows"
            noop = ray.remote(lambda: None)
            ray.get([noop.remote() for _ in range(20)])  # workers up
            trips = []
            for _ in range(200):
                t0 = time.perf_counter()
                ray.get(noop.remote())
                trips.append(time.perf_counter() - t0)
            over = statistics.median(trips)
        finally:
            ray.shutdown()
        print(f"ray.init {t_init:.1f} s (not counted); empty task round trip {over * 1e3:.2f} ms = "
              f"{100 * over / wall_run:.2f} % of a 50-step run (goal <= 10 %)")
        print(f"ray_runs_per_s={len(tasks) / wr:.2f} ray_task_overhead_ms={over * 1e3:.2f} "
              f"ray_overhead_fraction={over / wall_run:.4f}")
    print(f"sweep_runs_per_s_1={rate1:.2f} sweep_runs_per_s_all={raten:.2f} scaling={scaling:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
