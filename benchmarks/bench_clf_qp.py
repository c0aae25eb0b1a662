"""Benchmark: the CLF-QP's solver (the table the default was chosen from) and 200 steps against IO.

Run:  python benchmarks/bench_clf_qp.py [--repeat 3] [--steps 200]

1. Solvers. The QP of :mod:`rabbit_hzd.clf_qp` at the states a controller meets: every 10th
   sample of a 10-step walk of the oracle IO controller on ``rl_trajectory1``, each also
   perturbed (0.02 rad on the joint angles, 0.2 rad/s on the rates; 2 x 300 states), with no
   torque bound, 45 N m and 20 N m. For each CasADi conic plugin: the median and 95th
   percentile of the solver call's wall time, the failed solves (the package's KKT check,
   not the solver's own status), the median KKT residual and the largest torque difference
   to qpOASES (a second qpOASES instance for qpOASES itself).
2. Walking. 200 steps of ``rl_trajectory1`` on the nominal plant (RK4 1 ms), the IO
   controller (compiled into the vector field) against the CLF-QP (solved every 1 ms, held),
   medians over ``--repeat``; the QP's share is the solver calls' total time over the
   CLF-QP run's wall time, the sampling share everything the 1 kHz hold costs (data, solve,
   KKT check, the integrator restarts).

The last line is ``clf_qp_seconds=<n> io_seconds=<n> ratio=<n> qp_share=<n> solver=<name>``.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import timed  # noqa: E402

from rabbit_hzd.clf_qp import QP_SOLVERS, ClfQp, ClfQpSettings  # noqa: E402
from rabbit_hzd.gait import load_gait  # noqa: E402
from rabbit_hzd.walking import WalkConfig, build_closed_loop, named_controller  # noqa: E402

GAIT = "rl_trajectory1"


def sample_states(gait, n_steps: int = 10, every: int = 10, seed: int = 0) -> list[np.ndarray]:
    loop = build_closed_loop(gait, WalkConfig(controller=named_controller("oracle"), steps=n_steps))
    res = loop.run()
    xs = res.x_local[::every]
    rng = np.random.default_rng(seed)
    out = []
    for x in xs:
        out.append(x.copy())
        d = np.zeros(14)
        d[2:6] = 0.02 * rng.standard_normal(4)
        d[9:13] = 0.2 * rng.standard_normal(4)
        out.append(x + d)
    return out


def solver_table(gait, states) -> list[dict]:
    from rabbit_hzd import IOController

    ctl = IOController(gait)
    rows = []
    ref = {lim: [ClfQp(ctl, ClfQpSettings(solver="qpoases")).solve(x, lim).u for x in states]
           for lim in (None, 45.0, 20.0)}
    for name in QP_SOLVERS:
        qp = ClfQp(ctl, ClfQpSettings(solver=name))
        for lim in (None, 45.0, 20.0):
            qp.solve(states[0], lim)  # first call: set-up
            sols = [qp.solve(x, lim) for x in states]
            t = np.array([s.solve_time for s in sols]) * 1e6
            diff = max(float(np.max(np.abs(s.u - r))) for s, r in zip(sols, ref[lim]) if s.ok) \
                if any(s.ok for s in sols) else float("nan")
            rows.append({"solver": name, "limit": lim, "median_us": float(np.median(t)),
                         "p95_us": float(np.percentile(t, 95)), "failed": sum(not s.ok for s in sols),
                         "n": len(sols), "max_du": diff,
                         "kkt_median": float(np.median([s.kkt_residual for s in sols]))})
    return rows


def walking(gait, steps: int, repeat: int) -> dict:
    io = build_closed_loop(gait, WalkConfig(controller=named_controller("io"), steps=steps))
    qp = build_closed_loop(gait, WalkConfig(controller=named_controller("clf-qp"), steps=steps))
    io.run(steps=1, record=False)
    qp.run(steps=1, record=False)
    t_io, r_io = timed(lambda: io.run(record=False), repeat)
    walls, shares, stats = [], [], None
    for _ in range(repeat):
        kw = qp.run_kwargs()
        sampler = kw["hold"]
        hold_time = [0.0]

        def hold(t, x, _s=sampler):
            t0 = time.perf_counter()
            u = _s(t, x)
            hold_time[0] += time.perf_counter() - t0
            return u

        t0 = time.perf_counter()
        res = qp.simulator.run(gait.x_plus, max_steps=steps, record=False, torque_limit=None,
                               hold=hold, control_period=kw["control_period"])
        wall = time.perf_counter() - t0
        walls.append(wall)
        stats = sampler.stats
        solve_total = stats["solve_us_median"] * 1e-6 * stats["solves"]  # median x count
        shares.append((solve_total / wall, hold_time[0] / wall))
        assert res.steps_completed == steps, res.stop_reason
    assert r_io.steps_completed == steps, r_io.stop_reason
    i = int(np.argsort(walls)[len(walls) // 2])
    return {"io_s": t_io, "clf_qp_s": statistics.median(walls), "qp_share": shares[i][0],
            "hold_share": shares[i][1], "stats": stats}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--states", type=int, default=None, help="the solver table's first N states (default all 600)")
    args = ap.parse_args(argv)
    if not (1 <= args.repeat <= 100 and 1 <= args.steps <= 100_000 and (args.states is None or args.states >= 1)):
        print("error: --repeat 1 to 100, --steps 1 to 100000, --states at least 1", file=sys.stderr)
        return 2
    gait = load_gait(GAIT)
    states = sample_states(gait)[:args.states]
    rows = solver_table(gait, states)
    print(f"CLF-QP solvers on {len(states)} states of {GAIT} (CasADi {__import__('casadi').__version__} conic plugins)")
    print("| solver | torque bound [N m] | median [us] | p95 [us] | failed (KKT) | median KKT residual | "
          "max |u - u_qpOASES| [N m] |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['solver']} | {r['limit'] or 'none'} | {r['median_us']:.1f} | {r['p95_us']:.1f} | "
              f"{r['failed']} / {r['n']} | {r['kkt_median']:.1e} | {r['max_du']:.1e} |")
    w = walking(gait, args.steps, args.repeat)
    s = w["stats"]
    print(f"\n{args.steps} steps of {GAIT}, nominal plant, RK4 1 ms (median of {args.repeat})")
    print("| controller | wall [s] | ratio | QP solves | failed | relaxed | solver share | 1 kHz hold share |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| IO (compiled) | {w['io_s']:.2f} | 1.00 | | | | | |")
    print(f"| CLF-QP ({s['solver']}) | {w['clf_qp_s']:.2f} | {w['clf_qp_s'] / w['io_s']:.1f} | {s['solves']} | "
          f"{s['failed']} | {s['relaxed']} | {w['qp_share']:.2f} | {w['hold_share']:.2f} |")
    print(f"clf_qp_seconds={w['clf_qp_s']:.2f} io_seconds={w['io_s']:.2f} ratio={w['clf_qp_s'] / w['io_s']:.1f} "
          f"qp_share={w['qp_share']:.2f} solver={s['solver']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
