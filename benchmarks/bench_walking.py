"""Benchmark: 200 closed-loop walking steps, ours vs solve_ivp, and the full Poincare analysis.

Run:  python benchmarks/bench_walking.py

Nominal gait, nominal model, original IO controller (epsilon 0.1, a 0.9), impacts and
event detection included.  solve_ivp (RK45 and DOP853, rtol 1e-8, atol 1e-10) uses the
same compiled closed-loop field through the buffer path, a terminal guard event and
the same compiled impact map.  Accuracy: the post-impact state after 200 steps against
a reference run of ours at dt = 1e-4 s.  Medians over repeats.  The last line is
``walk200_seconds=<n> speedup_vs_solve_ivp=<n> poincare_seconds=<n>``.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import timed  # noqa: E402

from rabbit_hzd.gait import load_gait  # noqa: E402
from poincare import analyze_walking  # noqa: E402
from rabbit_hzd import RabbitModel, Simulator  # noqa: E402
from rabbit_hzd.controller import IOController  # noqa: E402

STEPS = 200


def scipy_walk(sim: Simulator, x0, method, steps=STEPS):
    field, monitor = sim.loop.field, sim.loop.monitor
    p = sim.loop.pack_parameters(np.full(4, np.inf))
    w = np.zeros(1)
    plant = sim.plant

    def rhs(t, x):
        return field(x, p, w)[0]

    def guard(t, x):
        return monitor(x)[0]
    guard.terminal = True
    guard.direction = -1
    x, t, nfev = np.array(x0, float), 0.0, 0
    for _ in range(steps):
        # start the event search just after lift-off (the guard is zero at t0)
        sol = solve_ivp(rhs, (t, t + 2.0), x, method=method, rtol=1e-8, atol=1e-10,
                        events=guard, first_step=1e-4)
        nfev += sol.nfev
        if sol.status != 1:
            raise RuntimeError(f"solve_ivp {method}: no impact ({sol.message})")
        t = float(sol.t_events[0][-1])
        x = plant.impact(sol.y_events[0][-1])
    return x, nfev


def main() -> None:
    gait = load_gait("nominal")
    model = RabbitModel()
    ctl = IOController(gait)
    sim = Simulator(model, ctl, dt=1e-3)
    sim.run(gait.x_plus, max_steps=1, record=False)  # load the compiled libraries
    ref = Simulator(model, ctl, dt=1e-4).run(gait.x_plus, max_steps=STEPS, record=False)
    x_ref = ref.post_impact_states[-1]

    rows = []
    wall_ours, res = timed(lambda: sim.run(gait.x_plus, max_steps=STEPS, record=False), 5)
    assert res.steps_completed == STEPS
    err_ours = float(np.abs(res.post_impact_states[-1] - x_ref).max())
    rows.append(("ours RK4 dt=1e-3 (default)", wall_ours, err_ours, res.stats["field_evaluations"]))
    wall_rec, res_rec = timed(lambda: sim.run(gait.x_plus, max_steps=STEPS), 3)
    rows.append(("ours dt=1e-3, full history", wall_rec,
                 float(np.abs(res_rec.post_impact_states[-1] - x_ref).max()),
                 res_rec.stats["field_evaluations"]))
    ladder = []
    for dt in (2e-3, 1.5e-3, 7e-4, 5e-4, 3.5e-4, 2.5e-4):
        s_dt = Simulator(model, ctl, dt=dt)
        wall, r = timed(lambda: s_dt.run(gait.x_plus, max_steps=STEPS, record=False), 3)
        e = float(np.abs(r.post_impact_states[-1] - x_ref).max())
        ladder.append((dt, wall, e))
        rows.append((f"ours RK4 dt={dt:g}", wall, e, r.stats["field_evaluations"]))
    ladder.append((1e-3, wall_ours, err_ours))
    ladder.sort(key=lambda row: -row[0])
    ratios = {}
    for method in ("RK45", "DOP853"):
        wall, (xe, nfev) = timed(lambda: scipy_walk(sim, gait.x_plus, method), 1)
        err = float(np.abs(xe - x_ref).max())
        rows.append((f"solve_ivp {method} rtol=1e-8", wall, err, nfev))
        # our cheapest step size that is at least as accurate
        match = next((row for row in ladder if row[2] <= err), ladder[-1])
        ratios[method] = (wall / match[1], match[0], err, match[2])
    sim_time = float(res.stats["final_time"])
    print(f"{STEPS} walking steps, nominal gait and model, IO controller "
          f"({sim_time:.1f} s simulated), medians; error = max |x+ - x+_ref| after {STEPS} steps")
    print(f"  {'integrator':<32} {'wall s':>8} {'x real time':>11} {'error vs ref':>13} {'f evals':>9}")
    for name, wall, err, nfev in rows:
        print(f"  {name:<32} {wall:>8.3f} {sim_time / wall:>11.0f} {err:>13.2e} {nfev:>9}")
    for method, (ratio, dt, err, e_ours) in ratios.items():
        print(f"  equal accuracy vs {method}: ours at dt={dt:g} (error {e_ours:.1e} <= {err:.1e}) "
              f"is {ratio:.1f}x faster")
    speedup = min(r[0] for r in ratios.values())
    print(f"  speedup_vs_solve_ivp below = the smaller of the two (conservative); "
          f"default dt=1e-3 vs RK45: {rows[-2][1] / wall_ours:.1f}x")

    # the RL path: the learned-term hook sampled from Python every 2 ms (alpha = beta = 0)
    hooked = Simulator(model, IOController(gait, correction=True), dt=1e-3)
    zero = np.zeros(20)
    hooked.run(gait.x_plus, max_steps=1, hold=lambda t, x: zero, control_period=2e-3, record=False)
    wall_h, res_h = timed(lambda: hooked.run(gait.x_plus, max_steps=20, hold=lambda t, x: zero,
                                             control_period=2e-3, record=False), 5)
    calls = res_h.stats["integrator_calls"]
    print(f"\nsampled learned-term hook, 2 ms period, 20 steps: {wall_h:.3f} s, {calls} controller "
          f"periods, {wall_h / calls * 1e6:.1f} us per period (Python callback included)")

    pt, (an, _) = timed(lambda: analyze_walking(sim, gait.x_plus), 3)
    print(f"\nPoincare analysis (Newton fixed point + step-size study + eigenvalues): "
          f"{pt:.3f} s, {an.evaluations} return-map evaluations, residual "
          f"{an.fixed_point_residual:.1e}, dominant |lambda| {an.dominant:.4f}")
    print(f"walk200_seconds={wall_ours:.3f} speedup_vs_solve_ivp={speedup:.1f} poincare_seconds={pt:.3f}")


if __name__ == "__main__":
    main()
