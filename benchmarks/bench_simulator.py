"""Benchmark: compiled dynamics per-call cost, and our hybrid simulator vs scipy's solve_ivp.

Run:  python benchmarks/bench_simulator.py

Part 1 times one evaluation of the constrained forward dynamics (x, u) -> (ddq, lambda)
through the buffer path, the numpy wrapper, an ordinary CasADi call and the SX virtual
machine.  Part 2 integrates one stance phase (joint PD from standing until the swing foot
strikes, about 0.74 s) with our integrators (fixed-step RK4, adaptive DOPRI5) and with solve_ivp (RK45, DOP853; rtol
1e-8,
the same compiled vector field through the buffer path, a terminal guard event) and compares
wall time per simulated second at equal final-state accuracy against a tight reference.
The last line is ``speedup_vs_solve_ivp=<number>`` (read by scripts outside the project).
``--counts PATH`` also writes the stance table's f evals (deterministic) as JSON with the command, the CPU and
the date: ``docs/benchmark_counts.json``'s ``simulator`` entry (held by ``tests/test_benchmark_counts.py``).
"""
from __future__ import annotations

import statistics
import sys
import timeit
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import machine_line, timed  # noqa: E402

from rabbit_hzd import JointPD, RabbitModel, RabbitParams, Simulator  # noqa: E402
from rabbit_hzd.compiled import FastFunction  # noqa: E402
from rabbit_hzd.stance_field import INFO_INDEX  # noqa: E402
from rabbit_hzd.states import standing_state  # noqa: E402


def per_call_us(fn, number: int, repeat: int = 7, quick: bool = False) -> float:
    if quick:  # a smoke test: one short repeat
        number, repeat = max(number // 1000, 1), 1
    return statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def part1(model: RabbitModel, quick: bool = False) -> None:
    x = standing_state(model)
    u = np.zeros(4)
    fast = model.fast("forward_dynamics")
    fast(x, u)
    ext = model.functions["forward_dynamics"]
    sx = {f.name(): f for f in model.casadi_functions()}["forward_dynamics"]
    sx_fast = FastFunction(sx, fixed={"body": model.body})
    rows = [
        ("compiled, Function.buffer() eval only", per_call_us(fast._eval, 200000, quick=quick)),
        ("compiled, numpy wrapper (copy in/out)", per_call_us(lambda: fast(x, u), 50000, quick=quick)),
        ("compiled, ordinary f(x, u) call", per_call_us(lambda: ext(x, u, model.body), 5000, quick=quick)),
        ("SX virtual machine, buffer", per_call_us(sx_fast._eval, 20000, quick=quick)),
        ("SX virtual machine, f(x, u) call", per_call_us(lambda: sx(x, u, model.body), 2000, quick=quick)),
    ]
    print("Constrained forward dynamics (x, u) -> (ddq, lambda), median per call")
    print(f"  {'path':<42} {'us/call':>9}")
    for name, us in rows:
        print(f"  {name:<42} {us:>9.2f}")
    print()


RK4_STEPS = (4e-3, 2e-3, 1.5e-3, 1.25e-3, 1e-3, 8e-4, 6e-4, 5e-4, 2.5e-4)
DOPRI5_RTOLS = (1e-7, 1e-8, 1e-9, 1e-10)


def stance_phase(model: RabbitModel):
    """The stance phase's two integrations: ``ours(dt, method, rtol)`` (our integrator's return) and
    ``scipy_run(method, rtol, atol)`` (impact time, state, f evals)."""
    x0 = standing_state(model)
    law = JointPD(x0[2:6], kp=300.0, kd=30.0)
    sim = Simulator(model, law, dt=1e-3)
    p = sim.loop.pack_parameters(np.full(4, np.inf))
    w = np.zeros(1)
    field = sim.loop.field
    monitor = sim.loop.monitor
    lim = sim.limits.vector(model.params.mu)

    def ours(dt, method="rk4", rtol=1e-8):
        return sim.integrator.integrate(0.0, x0, p, np.zeros(0), 2.0, dt, lim, method=method, rtol=rtol,
                                        atol=rtol * 1e-2)

    def rhs(t, x):
        return field(x, p, w)[0]

    def guard(t, x):
        return monitor(x, p)[0] if t > 1e-6 else 1.0
    guard.terminal = True
    guard.direction = -1

    def scipy_run(method, rtol, atol):
        sol = solve_ivp(rhs, (0.0, 2.0), x0, method=method, rtol=rtol, atol=atol, events=guard)
        assert sol.status == 1, f"solve_ivp {method} did not reach the guard: {sol.message}"
        return sol.t_events[0][0], sol.y_events[0][0], sol.nfev

    return ours, scipy_run


def stance_counts(model: RabbitModel) -> dict[str, int]:
    """The stance table's f evals per row label (no timing)."""
    ours, scipy_run = stance_phase(model)
    out = {f"solve_ivp {m} rtol=1e-8": int(scipy_run(m, 1e-8, 1e-10)[2]) for m in ("RK45", "DOP853")}
    out.update({f"ours RK4 dt={dt:g}": int(ours(dt)[4][INFO_INDEX["evaluations"]]) for dt in RK4_STEPS})
    out.update({f"ours DOPRI5 rtol={r:g}": int(ours(1e-3, "dopri5", r)[4][INFO_INDEX["evaluations"]])
                for r in DOPRI5_RTOLS})
    return out


def part2(model: RabbitModel, quick: bool = False) -> tuple[float, dict[str, int]]:
    ours, scipy_run = stance_phase(model)
    # tight reference: DOP853 at rtol 1e-13 (cross-checked against our RK4 at 1e-5 s)
    t_ref, x_ref, _ = scipy_run("DOP853", 1e-13, 1e-13)
    st, t_rk, x_rk, _, _ = ours(1e-5)
    assert abs(t_rk - t_ref) < 1e-9 and np.abs(x_rk - x_ref).max() < 1e-7

    def err(t, x):
        return max(abs(t - t_ref), float(np.abs(x - x_ref).max()))

    rows = []
    scipy_best = None
    for method in ("RK45", "DOP853"):
        wall, (te, xe, nfev) = timed(lambda: scipy_run(method, 1e-8, 1e-10), 1 if quick else 5)
        e = err(te, xe)
        rows.append((f"solve_ivp {method} rtol=1e-8", wall, e, nfev))
        if scipy_best is None or wall < scipy_best[1]:
            scipy_best = (method, wall, e)
    # ours: every setting of a ladder; at equal accuracy the fastest one whose error is at
    # most that of the faster solve_ivp method
    candidates = []
    for dt in RK4_STEPS:
        wall, (st, te, xe, _, info) = timed(lambda: ours(dt), 1 if quick else 21)
        e = err(te, xe)
        rows.append((f"ours RK4 dt={dt:g}", wall, e, int(info[INFO_INDEX["evaluations"]])))
        candidates.append((f"RK4 dt={dt:g}", wall, e))
    for rtol in DOPRI5_RTOLS:
        wall, (st, te, xe, _, info) = timed(lambda: ours(1e-3, "dopri5", rtol), 1 if quick else 21)
        e = err(te, xe)
        rows.append((f"ours DOPRI5 rtol={rtol:g}", wall, e, int(info[INFO_INDEX["evaluations"]])))
        candidates.append((f"DOPRI5 rtol={rtol:g}", wall, e))
    ok = [c for c in candidates if c[2] <= scipy_best[2]]
    if not ok:
        print("WARNING: no setting of ours reached solve_ivp's accuracy; the ratio below compares "
              "the most accurate of ours at unequal accuracy")
    chosen = min(ok, key=lambda c: c[1]) if ok else min(candidates, key=lambda c: c[2])
    print(f"One stance phase (joint PD from standing, impact at t = {t_ref:.6f} s), medians")
    print(f"  {'integrator':<28} {'wall ms':>9} {'ms per sim s':>13} {'final error':>12} {'f evals':>8}")
    for name, wall, e, nfev in rows:
        print(f"  {name:<28} {wall * 1e3:>9.3f} {wall / t_ref * 1e3:>13.3f} {e:>12.2e} {nfev:>8}")
    speedup = scipy_best[1] / chosen[1]
    rk4_ok = [c for c in ok if c[0].startswith("RK4")]
    print(f"\nequal accuracy: ours {chosen[0]} (error {chosen[2]:.1e}) vs solve_ivp "
          f"{scipy_best[0]} (error {scipy_best[2]:.1e}), the faster solve_ivp method")
    if rk4_ok:
        best_rk4 = min(rk4_ok, key=lambda c: c[1])
        print(f"fixed-step RK4 alone at equal accuracy ({best_rk4[0]}): "
              f"{scipy_best[1] / best_rk4[1]:.1f}x")
    return speedup, {name: int(nfev) for name, _, _, nfev in rows}


def main(argv=None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one repeat of everything (a smoke test; the "
                    "numbers mean nothing)")
    ap.add_argument("--counts", metavar="PATH", help="also write the stance table's f evals as JSON")
    args = ap.parse_args(argv)
    print(machine_line(), flush=True)
    model = RabbitModel(RabbitParams())
    part1(model, args.quick)
    speedup, counts = part2(model, args.quick)
    if args.counts:
        from bench_walking import write_counts

        write_counts(args.counts, {"stance_f_evals": counts}, sys.argv)
    print(f"speedup_vs_solve_ivp={speedup:.1f}")


if __name__ == "__main__":
    main()
