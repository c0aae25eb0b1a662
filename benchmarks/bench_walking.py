"""Benchmark: 200 closed-loop walking steps, ours vs solve_ivp, and the full Poincare analysis.

Run:  python benchmarks/bench_walking.py

Nominal gait, nominal model, original IO controller (epsilon 0.1, a 0.9), impacts and
event detection included.  solve_ivp (RK45 and DOP853, atol = rtol/100) uses the same
compiled closed-loop field through the buffer path, a terminal guard event and the same
compiled impact map.  Accuracy: max |x+ - x+_ref| of the post-impact state after 200 steps,
against a reference run of ours with the adaptive Dormand-Prince 8(5,3) at rtol 1e-13 (its
distance to an independent RK4 run at dt = 2.5e-5 s is printed).  Medians over repeats
(the long solve_ivp runs once each).

Equal accuracy at 1e-6 and 1e-8: for each integrator the cheapest run of its ladder (RK4 step
sizes, tolerances) whose error is at most the target; the ratio is the faster of solve_ivp's
RK45 / DOP853 over the faster of ours.  A solve_ivp ladder stops once a run takes longer than
the other solve_ivp method's best at that target without reaching it (a tighter tolerance
only costs more).  The last line is ``walk200_seconds=<n> speedup_vs_solve_ivp=<n>
poincare_seconds=<n> speedup_1e-6=<n> speedup_1e-8=<n>``; ``speedup_vs_solve_ivp`` is the
ratio at the strictest target, 1e-8.

``--counts PATH`` also writes the run's counting figures (every f-evals column, the periods, the return-map
evaluations: deterministic, the same on every machine) as JSON with the command, the CPU and the date;
``docs/benchmark_counts.json``'s ``walking`` entry is that file, and ``tests/test_benchmark_counts.py``
regenerates its cheap part (:func:`count_figures`) and holds the page to it.
"""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import machine_line, timed  # noqa: E402

from poincare import analyze_gait, analyze_walking, integrator_settings  # noqa: E402
from rabbit_hzd import RabbitModel, Simulator  # noqa: E402
from rabbit_hzd.controller import IOController  # noqa: E402
from rabbit_hzd.gait import load_gait  # noqa: E402
from rabbit_hzd.walking import WalkConfig  # noqa: E402

STEPS = 200
DEFAULT_LABEL = "ours RK4 dt=1e-3 (default)"


TARGETS = (1e-6, 1e-8)
"""Accuracies of the equal-accuracy comparison (max |x+ - x+_ref| after 200 steps)."""
RK4_LADDER = (2e-3, 1.5e-3, 7e-4, 5e-4, 3.5e-4, 2.5e-4, 1.5e-4, 1e-4)
DOP853_LADDER = (1e-5, 3e-6, 1e-6, 3e-7, 1e-7, 3e-8, 1e-8, 3e-9, 1e-9, 3e-10, 1e-10, 1e-11)
SCIPY_LADDER = (1e-6, 3e-7, 1e-7, 3e-8, 1e-8, 3e-9, 1e-9, 3e-10, 1e-10, 3e-11, 1e-11)


def scipy_walk(sim: Simulator, x0, method, steps=None, rtol=1e-8):
    steps = STEPS if steps is None else steps
    field, monitor = sim.loop.field, sim.loop.monitor
    p = sim.loop.pack_parameters(np.full(4, np.inf))
    w = np.zeros(1)
    plant = sim.plant

    def rhs(t, x):
        return field(x, p, w)[0]

    def guard(t, x):
        return monitor(x, p)[0]
    guard.terminal = True
    guard.direction = -1
    x, t, nfev = np.array(x0, float), 0.0, 0
    for _ in range(steps):
        # start the event search just after lift-off (the guard is zero at t0)
        sol = solve_ivp(rhs, (t, t + 2.0), x, method=method, rtol=rtol, atol=rtol * 1e-2,
                        events=guard, first_step=1e-4)
        nfev += sol.nfev
        if sol.status != 1:
            raise RuntimeError(f"solve_ivp {method}: no impact ({sol.message})")
        t = float(sol.t_events[0][-1])
        x = plant.impact(sol.y_events[0][-1])
    return x, nfev


def ours_simulators(model: RabbitModel, ctl: IOController, labels: tuple[str, ...] | None = None,
                    ) -> list[tuple[str, Simulator]]:
    """Our 200-step rows' simulators as the table labels them: the default, the RK4 ladder, the DOP853 ladder
    (``labels``: those rows only)."""
    rows = [(DEFAULT_LABEL, {"dt": 1e-3})]
    rows += [(f"ours RK4 dt={dt:g}", {"dt": dt}) for dt in RK4_LADDER]
    rows += [(f"ours DOP853 rtol={r:g}", {"method": "dop853", "rtol": r, "atol": r * 1e-2}) for r in DOP853_LADDER]
    return [(label, Simulator(model, ctl, **kw)) for label, kw in rows if labels is None or label in labels]


def hook_walk(model: RabbitModel, gait, steps: int):
    """The sampled learned-term hook's walk (alpha = beta = 0, sampled every 2 ms): a thunk of ``steps`` steps."""
    hooked = Simulator(model, IOController(gait, correction=True), dt=1e-3)
    zero = np.zeros(20)
    hooked.run(gait.x_plus, max_steps=1, hold=lambda t, x: zero, control_period=2e-3, record=False)
    return lambda: hooked.run(gait.x_plus, max_steps=steps, hold=lambda t, x: zero, control_period=2e-3,
                              record=False)


def rl_path_configs(quick: bool = False) -> list[tuple[str, str, dict]]:
    """(label, method, settings) of the RL environment's path table."""
    configs = [("RK4 dt=1e-3 (env default)", "rk4", {"dt": 1e-3}), ("RK4 dt=5e-4", "rk4", {"dt": 5e-4})]
    configs += [(f"DOP853 rtol={r:g}", "dop853", {"rtol": r, "atol": r * 1e-2})
                for r in (1e-4, 3e-5, 1e-5, 1e-6)[:1 if quick else None]]
    configs += [(f"DOPRI5 rtol={r:g}", "dopri5", {"rtol": r, "atol": r * 1e-2}) for r in (1e-5, 1e-6)]
    return configs


def rl_path_walk(method: str, steps: int, pol=None, heavy: RabbitModel | None = None, **kw):
    """The RL environment's path: the scale-3 policy's terms (``pol``, loaded when None) held for its agent period
    on the x 3 plant (``heavy``, built when None)."""
    from rabbit_hzd import RabbitParams
    from rl.policy import load_policy

    pol = load_policy("scale3") if pol is None else pol
    heavy = RabbitModel(RabbitParams().scaled(3.0)) if heavy is None else heavy
    g1 = load_gait(pol.gait)
    s = Simulator(heavy, IOController(g1, correction=True, epsilon=pol.epsilon), method=method, **kw)
    s.run(g1.x_plus, max_steps=1, hold=pol.hold, control_period=pol.agent_period, record=False)
    return lambda: s.run(g1.x_plus, max_steps=steps, hold=pol.hold, control_period=pol.agent_period, record=False)


def count_figures(walk_rows: tuple[str, ...] | None = None, short: int = 20) -> dict:
    """The deterministic counts of the page's configuration, without timing: f evals of our 200-step rows
    (``walk_rows``: those labels only; None: all), the hook's and the RL path's periods, the RL path's f evals,
    the Poincare analysis's return-map evaluations (solve_ivp's rows are the full run's, ``--counts``)."""
    gait = load_gait("nominal")
    model = RabbitModel()
    ctl = IOController(gait)
    walk = {label: int(s.run(gait.x_plus, max_steps=STEPS, record=False).stats["field_evaluations"])
            for label, s in ours_simulators(model, ctl, walk_rows)}
    from rabbit_hzd import RabbitParams
    from rl.policy import load_policy

    pol, heavy = load_policy("scale3"), RabbitModel(RabbitParams().scaled(3.0))
    rl = {label: rl_path_walk(m, short, pol, heavy, **kw)() for label, m, kw in rl_path_configs()}
    an, _ = analyze_walking(Simulator(model, ctl, dt=1e-3), gait.x_plus)
    return {"walk200_f_evals": walk,
            "hook_periods": int(hook_walk(model, gait, short)().stats["integrator_calls"]),
            "rl_path_periods": int(rl["RK4 dt=1e-3 (env default)"].stats["integrator_calls"]),
            "rl_path_f_evals": {label: int(r.stats["field_evaluations"]) for label, r in rl.items()},
            "poincare_evaluations": int(an.evaluations)}


def write_counts(path: str, counts: dict, argv) -> None:
    """``counts`` as JSON at ``path`` with the command, the CPU and the date."""
    import datetime
    import json
    import platform

    from rabbit_hzd.files import write_text

    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else \
        platform.processor()
    write_text(path, json.dumps({"command": " ".join(["python", *argv]), "cpu": cpu,
                                 "date": datetime.date.today().isoformat(), "counts": counts}, indent=1) + "\n")


def main(argv=None) -> None:
    import argparse

    global STEPS, RK4_LADDER, DOP853_LADDER, SCIPY_LADDER
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 steps, one repeat, the ladders' first rungs (a smoke "
                    "test: the numbers mean nothing)")
    ap.add_argument("--counts", metavar="PATH", help="also write the run's counting figures (f evals, periods, "
                    "return-map evaluations) as JSON")
    args = ap.parse_args(argv)
    print(machine_line(), flush=True)
    quick = args.quick
    if quick:
        STEPS, RK4_LADDER, DOP853_LADDER, SCIPY_LADDER = 3, RK4_LADDER[:1], DOP853_LADDER[:2], SCIPY_LADDER[:2]

    def reps(n: int) -> int:
        return 1 if quick else n

    gait = load_gait("nominal")
    model = RabbitModel()
    ctl = IOController(gait)
    sims = dict(ours_simulators(model, ctl))
    sim = sims[DEFAULT_LABEL]
    sim.run(gait.x_plus, max_steps=1, record=False)  # load the compiled libraries
    ref = Simulator(model, ctl, method="dop853", rtol=1e-13, atol=1e-15).run(
        gait.x_plus, max_steps=STEPS, record=False)
    x_ref = ref.post_impact_states[-1]
    check = Simulator(model, ctl, dt=2.5e-5).run(gait.x_plus, max_steps=STEPS, record=False)
    ref_gap = float(np.abs(check.post_impact_states[-1] - x_ref).max())

    rows = []
    wall_ours, res = timed(lambda: sim.run(gait.x_plus, max_steps=STEPS, record=False), reps(5))
    assert res.steps_completed == STEPS
    err_ours = float(np.abs(res.post_impact_states[-1] - x_ref).max())
    rows.append((DEFAULT_LABEL, wall_ours, err_ours, res.stats["field_evaluations"]))
    wall_rec, res_rec = timed(lambda: sim.run(gait.x_plus, max_steps=STEPS), reps(3))
    rows.append(("ours dt=1e-3, full history", wall_rec,
                 float(np.abs(res_rec.post_impact_states[-1] - x_ref).max()),
                 res_rec.stats["field_evaluations"]))
    ladder = []
    d8_runs = []  # (label, wall, error) of the DOP853 ladder, loosest first
    for dt in RK4_LADDER:
        s_dt = sims[f"ours RK4 dt={dt:g}"]
        wall, r = timed(lambda: s_dt.run(gait.x_plus, max_steps=STEPS, record=False), reps(3))
        e = float(np.abs(r.post_impact_states[-1] - x_ref).max())
        ladder.append((dt, wall, e))
        rows.append((f"ours RK4 dt={dt:g}", wall, e, r.stats["field_evaluations"]))
    ladder.append((1e-3, wall_ours, err_ours))
    for rtol in DOP853_LADDER:
        s8 = sims[f"ours DOP853 rtol={rtol:g}"]
        s8.run(gait.x_plus, max_steps=1, record=False)
        wall, r = timed(lambda: s8.run(gait.x_plus, max_steps=STEPS, record=False), reps(3))
        e = float(np.abs(r.post_impact_states[-1] - x_ref).max())
        rows.append((f"ours DOP853 rtol={rtol:g}", wall, e, r.stats["field_evaluations"]))
        d8_runs.append((f"DOP853 rtol={rtol:g}", wall, e))
    ladder.sort(key=lambda row: -row[0])
    ratios = {}
    scipy_done = {}  # (method, rtol) -> (wall, error, nfev)
    for method in ("RK45", "DOP853"):
        wall, (xe, nfev) = timed(lambda: scipy_walk(sim, gait.x_plus, method), reps(1))
        err = float(np.abs(xe - x_ref).max())
        scipy_done[method, 1e-8] = (wall, err, nfev)
        rows.append((f"solve_ivp {method} rtol=1e-8", wall, err, nfev))
        # our cheapest step size that is at least as accurate
        match = next((row for row in ladder if row[2] <= err), ladder[-1])
        ratios[method] = (wall / match[1], match[0], err, match[2])
    # solve_ivp ladders for the equal-accuracy targets (the rtol 1e-8 runs above are reused);
    # DOP853 first, so that the RK45 ladder can stop once it is slower than DOP853's best
    scipy_runs = {"DOP853": [], "RK45": []}
    for method in scipy_runs:
        for rtol in SCIPY_LADDER:
            runs = scipy_runs[method]
            if runs and runs[-1][2] <= TARGETS[-1]:
                break  # the strictest target is reached: tighter runs only cost more
            other = [w for m, rs in scipy_runs.items() if m != method for _, w, e, _ in rs
                     if e <= TARGETS[-1]]
            if other and runs and runs[-1][1] > min(other):
                break  # slower than the other method's best at the strictest target already
            if (method, rtol) in scipy_done:
                wall, err, nfev = scipy_done[method, rtol]
            else:
                wall, (xe, nfev) = timed(lambda: scipy_walk(sim, gait.x_plus, method, rtol=rtol), reps(1))
                err = float(np.abs(xe - x_ref).max())
            runs.append((rtol, wall, err, nfev))
    for method, runs in scipy_runs.items():
        for rtol, wall, err, nfev in runs:
            if rtol != 1e-8:
                rows.append((f"solve_ivp {method} rtol={rtol:g}", wall, err, nfev))
    def reliable(runs, target):
        """Runs (loosest first) from which on every tighter run of the same ladder meets target."""
        out = []
        for i, run in enumerate(runs):
            if all(r[2] <= target for r in runs[i:]):
                out.append(run)
        return out

    # the RK4 ladder (1 ms included), coarsest first
    rk4_runs = [(f"RK4 dt={dt:g}", wall, e) for dt, wall, e in ladder]
    targets = {}
    for target in TARGETS:
        # ours: the cheapest setting from which on every finer one meets the target too (the
        # error is not monotone in the tolerance: psi_a is not smooth)
        ok = reliable(rk4_runs, target) + reliable(d8_runs, target)
        best_ours = min(ok, key=lambda r: r[1], default=None)
        best_rk4 = min(reliable(rk4_runs, target), key=lambda r: r[1], default=None)
        cands = [(m, rtol, wall, err) for m, runs in scipy_runs.items() for rtol, wall, err, _ in runs
                 if err <= target]
        best_scipy = min(cands, key=lambda c: c[2], default=None)
        per_method = {m: min(((rtol, wall, err) for rtol, wall, err, _ in runs if err <= target),
                             key=lambda c: c[1], default=None) for m, runs in scipy_runs.items()}
        targets[target] = (best_ours, best_rk4, best_scipy, per_method)

    sim_time = float(res.stats["final_time"])
    print(f"{STEPS} walking steps, nominal gait and model, IO controller "
          f"({sim_time:.1f} s simulated), medians; error = max |x+ - x+_ref| after {STEPS} steps")
    print(f"  reference: ours DOP853 rtol=1e-13; an independent RK4 dt=2.5e-5 run is {ref_gap:.1e} "
          f"from it")
    print(f"  {'integrator':<32} {'wall s':>8} {'x real time':>11} {'error vs ref':>13} {'f evals':>9}")
    for name, wall, err, nfev in rows:
        print(f"  {name:<32} {wall:>8.3f} {sim_time / wall:>11.0f} {err:>13.2e} {nfev:>9}")
    for method, (ratio, dt, err, e_ours) in ratios.items():
        print(f"  equal accuracy vs {method}: ours at dt={dt:g} (error {e_ours:.1e} <= {err:.1e}) "
              f"is {ratio:.1f}x faster")
    rk45_wall = next(w for n, w, _, _ in rows if n == "solve_ivp RK45 rtol=1e-8")
    print(f"  default dt=1e-3 vs solve_ivp RK45 rtol=1e-8: {rk45_wall / wall_ours:.1f}x")
    speedups = {}
    print("\nequal accuracy (ours: the cheapest setting from which on every finer one has error <= "
          "target; solve_ivp: the cheapest run with error <= target; 'no (rtol=r) >t': the ladder "
          "stopped at r, already slower than the other method's best, without reaching it):")
    print(f"  {'target':>7} {'ours (fastest)':<24} {'wall s':>7} {'RK4 alone':<18} {'wall s':>7} "
          f"{'solve_ivp RK45':<18} {'wall s':>7} {'solve_ivp DOP853':<18} {'wall s':>7} {'ratio':>6}")
    for target, (best, rk4, best_scipy, per_method) in targets.items():
        if best is None or best_scipy is None:
            print(f"  {target:>7.0e} not reached by {'ours' if best is None else 'solve_ivp'}")
            continue
        ratio = best_scipy[2] / best[1]
        speedups[target] = ratio

        def cell(run, method):
            if run is not None:
                return f"{'rtol=' + format(run[0], 'g'):<18} {run[1]:>7.3f}"
            last = scipy_runs[method][-1]  # the ladder stopped: already slower, target not met
            return f"{'no (rtol=' + format(last[0], 'g') + ')':<18} {'>' + format(last[1], '.2f'):>7}"
        rk4_cell = f"{'-':<18} {'-':>7}" if rk4 is None else f"{rk4[0]:<18} {rk4[1]:>7.3f}"
        print(f"  {target:>7.0e} {best[0]:<24} {best[1]:>7.3f} {rk4_cell} "
              f"{cell(per_method['RK45'], 'RK45')} {cell(per_method['DOP853'], 'DOP853')} {ratio:>5.1f}x")
    speedup = speedups.get(TARGETS[-1], float("nan"))
    print(f"  speedup_vs_solve_ivp below = the ratio at {TARGETS[-1]:g} against the faster solve_ivp "
          f"method (the smaller of the two ratios)")

    # the RL path: the learned-term hook sampled from Python every 2 ms (alpha = beta = 0)
    short = 2 if quick else 20  # steps of the hook and RL-path walks
    wall_h, res_h = timed(hook_walk(model, gait, short), reps(5))
    calls = res_h.stats["integrator_calls"]
    print(f"\nsampled learned-term hook, 2 ms period, {short} steps: {wall_h:.3f} s, {calls} controller "
          f"periods, {wall_h / calls * 1e6:.1f} us per period (Python callback included)")

    # which integrator for the RL environment: the scale-3 policy's learned terms held for its
    # 10 ms agent period (the environment's path), 20 steps, error against a DOP853 rtol=1e-12 run
    from rabbit_hzd import RabbitParams
    from rl.policy import load_policy

    pol = load_policy("scale3")
    heavy = RabbitModel(RabbitParams().scaled(3.0))

    def held(method, **kw):
        return rl_path_walk(method, short, pol, heavy, **kw)

    held_ref = held("dop853", rtol=1e-12, atol=1e-14)()
    configs = rl_path_configs(quick)
    runners = {label: held(m, **kw) for label, m, kw in configs}
    times = {label: [] for label in runners}
    last = {}
    for _ in range(reps(15)):  # interleaved: the machine's drift hits every configuration alike
        for label, fn in runners.items():
            t0 = time.perf_counter()
            last[label] = fn()
            times[label].append(time.perf_counter() - t0)
    print(f"\nthe RL environment's path (policy scale3, plant x 3, learned terms held for "
          f"{pol.agent_period * 1e3:g} ms, {short} steps, {last[configs[0][0]].stats['integrator_calls']} "
          f"periods; error vs DOP853 rtol=1e-12; medians of 15 interleaved runs):")
    print(f"  {'integrator':<26} {'wall s':>7} {'error':>9} {'f evals':>8}")
    for label, _, _ in configs:
        r_h = last[label]
        e_h = float(np.abs(r_h.post_impact_states[-1] - held_ref.post_impact_states[-1]).max())
        print(f"  {label:<26} {statistics.median(times[label]):>7.4f} {e_h:>9.1e} "
              f"{r_h.stats['field_evaluations']:>8}")

    pt, (an, _) = timed(lambda: analyze_walking(sim, gait.x_plus), reps(3))
    print(f"\nPoincare analysis (Newton fixed point + step-size study + eigenvalues): "
          f"{pt:.3f} s, {an.evaluations} return-map evaluations, residual "
          f"{an.fixed_point_residual:.1e}, dominant |lambda| {an.dominant:.4f}")
    print("\nPoincare eigenvalues against integration accuracy (analyze_gait, nominal gait, plant "
          "x 1.5, original IO controller):")
    print(f"  {'integrator':<24} {'wall s':>7} {'Newton tol':>10} {'FD step':>8} {'|lambda_1|':>10} "
          f"{'|lambda_2|':>10} {'|lambda_4|':>10}")
    for label, kw in (("RK4 dt=1e-3 (default)", {}), ("RK4 dt=5e-4", {"dt": 5e-4}),
                      ("RK4 dt=2.5e-4", {"dt": 2.5e-4}),
                      ("DOP853 rtol=1e-9", {"accuracy": "high", "rtol": 1e-9}),
                      ("DOP853 rtol=1e-10", {"accuracy": "high", "rtol": 1e-10}),
                      ("DOP853 rtol=1e-11 (high)", {"accuracy": "high"}),
                      ("DOP853 rtol=1e-12", {"accuracy": "high", "rtol": 1e-12}))[:1 if quick else None]:
        integ = integrator_settings(kw.pop("accuracy", "default"), rtol=kw.pop("rtol", None))
        cfg = WalkConfig(scale=1.5, **integ, **kw)
        wall, (an_s, info_s) = timed(lambda: analyze_gait(gait, cfg), reps(1))
        if an_s is None:
            print(f"  {label:<24} {wall:>7.2f} no orbit: {info_s.get('error')}")
            continue
        mags = an_s.eigenvalue_magnitudes
        print(f"  {label:<24} {wall:>7.2f} {info_s['newton_tol']:>10.0e} {an_s.step:>8.0e} "
              f"{mags[0]:>10.6f} {mags[1]:>10.6f} {mags[3]:>10.6f}")
    if args.counts:
        write_counts(args.counts, {"walk200_f_evals": {name: int(n) for name, _, _, n in rows},
                                   "hook_periods": int(calls),
                                   "rl_path_periods": int(last[configs[0][0]].stats["integrator_calls"]),
                                   "rl_path_f_evals": {label: int(last[label].stats["field_evaluations"])
                                                       for label, _, _ in configs},
                                   "poincare_evaluations": int(an.evaluations)}, sys.argv)
    print(f"walk200_seconds={wall_ours:.3f} speedup_vs_solve_ivp={speedup:.1f} poincare_seconds={pt:.3f} "
          f"speedup_1e-6={speedups.get(1e-6, float('nan')):.1f} "
          f"speedup_1e-8={speedups.get(1e-8, float('nan')):.1f}")


if __name__ == "__main__":
    main()
