"""Benchmark: the CLF-QP's solver (the table the default was chosen from) and 200 steps against IO.

Run:  python benchmarks/bench_clf_qp.py [--repeat 3] [--steps 200] [--states N] [--no-exact]

1. Solvers. The QP of :mod:`rabbit_hzd.clf_qp` at the states a controller meets: every 10th
   sample of a 10-step walk of the oracle IO controller on ``rl_trajectory1``, each also
   perturbed (0.02 rad on the joint angles, 0.2 rad/s on the rates; 2 x 434 states), with no
   torque bound, 45 N m and 20 N m. For the compiled solver (``goldfarb-idnani``, ``csrc/qp.c``)
   and each CasADi conic plugin: the median and 95th percentile of the solver call's wall time
   from Python (for the compiled solver mostly the ctypes call: its time inside the loop is in
   part 2), the failed solves (the package's KKT check, not the solver's own status), the median
   and largest KKT residual and the largest torque difference to the exact solution (30 digits,
   mpmath, on the active set, confirmed optimal), to daqp (the default before) and to qpOASES.
2. Walking. 200 steps of ``rl_trajectory1`` on the nominal plant (RK4 1 ms): the IO controller
   (compiled into the vector field), the CLF-QP sampled inside the compiled integrator (every
   1 ms: data, solve, KKT check, hold, no Python) and the CLF-QP sampled from Python with daqp
   (the path before), medians over ``--repeat`` interleaved runs; the solver share is the
   solves' total time (measured in C) over the compiled run's wall time.

The last line is ``clf_qp_seconds=<n> io_seconds=<n> ratio=<n> qp_share=<n> solver=<name>
python_seconds=<n>`` (the first five keys as before; the ratio is now the compiled loop's).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine_line  # noqa: E402  (benchmarks/ is not a package)

from rabbit_hzd.clf_qp import QP_SOLVERS, ClfQp, ClfQpSettings  # noqa: E402
from rabbit_hzd.controllers import named_controller
from rabbit_hzd.gait import load_gait  # noqa: E402
from rabbit_hzd.walking import WalkConfig, build_closed_loop  # noqa: E402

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


def exact_solution(H, g, A, uba, lbx, ubx, lam_a, lam_x) -> np.ndarray | None:
    """The QP's solution to 30 digits (mpmath) on the active set of a solver's answer (``lam_a``,
    ``lam_x`` non-zero), or None when that active set is not the optimal one (the high-precision
    point is infeasible or a multiplier has the wrong sign): a reference free of every solver's
    round-off. KKT system [[H, N'], [N, 0]] [z; nu] = [-g; b], nu in CasADi's convention (>= 0 for
    a row or an upper bound, <= 0 for a lower bound)."""
    import mpmath as mp

    mp.mp.dps = 30
    n = len(g)
    rows = [(A[k], uba[k], +1) for k in range(A.shape[0]) if lam_a[k] > 0]
    for i in range(n):
        if lam_x[i] != 0:
            rows.append((np.eye(n)[i], ubx[i] if lam_x[i] > 0 else lbx[i], +1 if lam_x[i] > 0 else -1))
    k = len(rows)
    K = mp.zeros(n + k, n + k)
    r = mp.zeros(n + k, 1)
    for i in range(n):
        for j in range(n):
            K[i, j] = mp.mpf(H[i, j])
        r[i] = -mp.mpf(g[i])
    for c, (row, b, _) in enumerate(rows):
        for j in range(n):
            K[n + c, j] = K[j, n + c] = mp.mpf(row[j])
        r[n + c] = mp.mpf(b)
    sol = mp.lu_solve(K, r)
    z = np.array([float(sol[i]) for i in range(n)])
    tol = 1e-9
    if np.any(A @ z > uba + tol * (1 + np.abs(uba))) or np.any(z < lbx - tol) or np.any(z > ubx + tol):
        return None
    if any(sign * float(sol[n + c]) < -tol for c, (_, _, sign) in enumerate(rows)):
        return None
    return z


def solver_table(gait, states, exact: bool = True) -> list[dict]:
    from rabbit_hzd import IOController

    ctl = IOController(gait)
    rows = []
    lims = (None, 45.0, 20.0)
    ref_qp, daqp_qp = ClfQp(ctl, ClfQpSettings(solver="qpoases")), ClfQp(ctl, ClfQpSettings(solver="daqp"))
    ref = {lim: [ref_qp.solve(x, lim).u for x in states] for lim in lims}
    daqp = {lim: [daqp_qp.solve(x, lim).u for x in states] for lim in lims}
    truth = {}
    if exact:
        gi = ClfQp(ctl, ClfQpSettings(solver="goldfarb-idnani"))
        for lim in lims:
            umax = np.full(4, np.inf) if lim is None else np.full(4, lim)
            out = []
            for x in states:
                H, g, A, uba, lbx, ubx = (np.array(v, float) for v in gi._data(x, gi._p, umax, np.zeros(2))[:6])
                A = A.reshape(1, -1)
                z, la, lx, st, _ = gi._solve_data(H, g, A, uba, lbx, ubx)
                z_exact = exact_solution(H, g, A, uba, lbx, ubx, la, lx) if st == 0 else None
                out.append(None if z_exact is None else z_exact[:4])
            truth[lim] = out
    for name in QP_SOLVERS:
        qp = ClfQp(ctl, ClfQpSettings(solver=name))
        for lim in lims:
            qp.solve(states[0], lim)  # first call: set-up
            sols = [qp.solve(x, lim) for x in states]
            t = np.array([s.solve_time for s in sols]) * 1e6

            def worst(refs):
                d = [float(np.max(np.abs(s.u - np.clip(r, -np.inf if lim is None else -lim, np.inf if lim is None
                                                       else lim))))
                     for s, r in zip(sols, refs) if s.ok and r is not None]
                return max(d) if d else float("nan")
            rows.append({"solver": name, "limit": lim, "median_us": float(np.median(t)),
                         "p95_us": float(np.percentile(t, 95)), "failed": sum(not s.ok for s in sols),
                         "n": len(sols), "max_du": worst(ref[lim]), "max_du_daqp": worst(daqp[lim]),
                         "max_du_exact": worst(truth[lim]) if exact else float("nan"),
                         "exact_n": sum(r is not None for r in truth[lim]) if exact else 0,
                         "kkt_median": float(np.median([s.kkt_residual for s in sols])),
                         "kkt_max": float(np.max([s.kkt_residual for s in sols]))})
    return rows


def walking(gait, steps: int, repeat: int, python: bool = True, adaptive: bool = False) -> dict:
    """200 steps (``steps``) of IO, the compiled CLF-QP, (``python``) the CLF-QP sampled from
    Python with daqp, the path before the compiled one, and (``adaptive``) the CLF-QP on the estimated mass scale
    (``adaptive-clf-qp``: the compiled QP, its model held from Python every sample); medians of ``repeat`` runs
    each, interleaved."""
    io = build_closed_loop(gait, WalkConfig(controller=named_controller("io"), steps=steps))
    qp = build_closed_loop(gait, WalkConfig(controller=named_controller("clf-qp"), steps=steps))
    py = build_closed_loop(gait, WalkConfig(controller=named_controller(
        "clf-qp", clf=ClfQpSettings(solver="daqp")), steps=steps)) if python else None
    ad = build_closed_loop(gait, WalkConfig(controller=named_controller("adaptive-clf-qp"), steps=steps)) \
        if adaptive else None
    extra = ((("py", py),) if py else ()) + ((("ad", ad),) if ad else ())
    for _, loop in (("io", io), ("qp", qp)) + extra:
        loop.run(steps=1, record=False)  # build, load, warm
    walls: dict[str, list[float]] = {"io": [], "qp": [], "py": [], "ad": []}
    stats = {}
    for _ in range(repeat):
        for key, loop in (("io", io), ("qp", qp)) + extra:
            t0 = time.perf_counter()
            res = loop.run(record=False)
            walls[key].append(time.perf_counter() - t0)
            assert res.steps_completed == steps, (key, res.stop_reason)
            if key != "io":
                stats.setdefault(key, []).append(res.stats["qp"])
    out = {k: statistics.median(v) for k, v in walls.items() if v}
    i = int(np.argsort(walls["qp"])[len(walls["qp"]) // 2])
    s = stats["qp"][i]
    out["qp_share"] = s["solve_us_mean"] * 1e-6 * s["solves"] / walls["qp"][i]
    out["stats"] = s
    if py:
        out["py_stats"] = stats["py"][-1]
    if ad:
        out["ad_stats"] = stats["ad"][-1]
    return out




def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--states", type=int, default=None, help="the solver table's first N states (default all 868)")
    ap.add_argument("--no-exact", action="store_true", help="skip the 30-digit reference solutions (mpmath)")
    args = ap.parse_args(argv)
    print(machine_line(), flush=True)
    if not (1 <= args.repeat <= 100 and 1 <= args.steps <= 100_000 and (args.states is None or args.states >= 1)):
        print("error: --repeat 1 to 100, --steps 1 to 100000, --states at least 1", file=sys.stderr)
        return 2
    gait = load_gait(GAIT)
    states = sample_states(gait)[:args.states]
    rows = solver_table(gait, states, exact=not args.no_exact)
    print(f"CLF-QP solvers on {len(states)} states of {GAIT} (goldfarb-idnani: csrc/qp.c; the others CasADi "
          f"{__import__('casadi').__version__} conic plugins); solve times of a call from Python")
    print("| solver | torque bound [N m] | median [us] | p95 [us] | failed (KKT) | median / max KKT residual | "
          "max |u - u_exact| [N m] | max |u - u_daqp| [N m] | max |u - u_qpOASES| [N m] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['solver']} | {r['limit'] or 'none'} | {r['median_us']:.1f} | {r['p95_us']:.1f} | "
              f"{r['failed']} / {r['n']} | {r['kkt_median']:.1e} / {r['kkt_max']:.1e} | {r['max_du_exact']:.1e} | "
              f"{r['max_du_daqp']:.1e} | {r['max_du']:.1e} |")
    if not args.no_exact:
        print(f"(u_exact: 30-digit solutions on the active set, {rows[0]['exact_n']} / {len(states)} states "
              "confirmed optimal at the first bound)")
    w = walking(gait, args.steps, args.repeat, adaptive=True)
    s, p, a = w["stats"], w["py_stats"], w["ad_stats"]
    print(f"\n{args.steps} steps of {GAIT}, nominal plant, RK4 1 ms (median of {args.repeat}, interleaved)")
    print("| controller | wall [s] | ratio to IO | QP solves | failed | relaxed | solve median [us] | solver share |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| IO (compiled) | {w['io']:.2f} | 1.00 | | | | | |")
    print(f"| CLF-QP, compiled loop ({s['solver']}) | {w['qp']:.2f} | {w['qp'] / w['io']:.2f} | {s['solves']} | "
          f"{s['failed']} | {s['relaxed']} | {s['solve_us_median']:.2f} | {w['qp_share']:.3f} |")
    print(f"| CLF-QP, sampled from Python ({p['solver']}) | {w['py']:.2f} | {w['py'] / w['io']:.1f} | {p['solves']} | "
          f"{p['failed']} | {p['relaxed']} | {p['solve_us_median']:.1f} | |")
    print(f"| CLF-QP on the estimated mass scale (adaptive-clf-qp: its model held from Python) | {w['ad']:.2f} | "
          f"{w['ad'] / w['io']:.1f} | {a['solves']} | {a['failed']} | {a['relaxed']} | {a['solve_us_median']:.2f} | |")
    print(f"clf_qp_seconds={w['qp']:.2f} io_seconds={w['io']:.2f} ratio={w['qp'] / w['io']:.2f} "
          f"qp_share={w['qp_share']:.3f} solver={s['solver']} python_seconds={w['py']:.2f} "
          f"adaptive_seconds={w['ad']:.2f} adaptive_ratio={w['ad'] / w['io']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
