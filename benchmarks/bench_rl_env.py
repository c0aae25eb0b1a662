"""Speed of ``RabbitIO-v0``: one environment step against the C integration it wraps.

For the default agent period and for 2 ms, on the scale-1.5 plant (the original
controller walks there, so a long walk has no resets) with the zero action,
times in the same process:

* ``env``   -- ``RabbitIOEnv.step`` (action map, one call into C that integrates the
  period and returns y, dy, v, the plant's ydd, u and the loss integral, impact
  map when the step ends, reward, info);
* ``gym``   -- the same through ``gymnasium.make`` (order and passive checker wrappers);
* ``bare``  -- the C integration alone: ``rh_integrate`` through ctypes on the same
  periods from the same states (no argument checks, no impact map);
* ``integrate`` -- the same through the checked ``StanceIntegrator.integrate``;
* ``naive`` -- the per-period Python stepping the environment replaces:
  ``IOController.evaluate`` at the start, ``StanceIntegrator.integrate``, and
  ``evaluate`` again at the end (ydd by finite difference of dy).

Then the training throughput: ``rl.train`` on RabbitIO-v0 (scale 3, default agent
period, DDPG defaults but ``--batch-size``), environment steps per second with one
update per step, next to the cost of one update alone.

Then the vector form (``gymnasium.make_vec("RabbitIO-v0", num_envs=16)``, one plant per
sub-environment, stepped in one call into C), per sub-environment and period, against the bare C
integration of the same periods and against one ``integrate_many`` call per step.

Medians over repeats.  The last line is
``env_step_us=... bare_step_us=... naive_step_us=... train_steps_per_s=... vector_step_us=...
vector_bare_us=...`` (at the default agent period).

    python benchmarks/bench_rl_env.py [--repeats 5] [--periods 400] [--train-steps 3000]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import gymnasium as gym  # noqa: E402
from _timing import machine_line  # noqa: E402  (benchmarks/ is not a package)

import rl  # noqa: E402,F401
from rl.rabbit_env import DEFAULT_AGENT_PERIOD, RabbitIOEnv  # noqa: E402


def _median_us(fn, n: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(times)


def bench_period(period: float, n: int, repeats: int) -> dict:
    env = RabbitIOEnv(scale=1.5, agent_period=period, episode="walk", max_steps=10_000, init_noise=0.0)
    zero = np.zeros(20, np.float32)
    # the states at the start of each period, for the bare and naive loops
    env.reset(seed=0)
    starts = []
    for _ in range(n):
        st = env._stepper
        starts.append((st.t, st.x))
        env.step(zero)

    def env_loop():
        env.reset(seed=0)
        for _ in range(n):
            env.step(zero)

    genv = gym.make("RabbitIO-v0", scale=1.5, agent_period=period, episode="walk", max_steps=10_000,
                    init_noise=0.0)

    def gym_loop():
        genv.reset(seed=0)
        for _ in range(n):
            genv.step(zero)

    sim = env.simulator
    integ = sim.integrator
    p = sim.loop.pack_parameters(np.full(4, np.inf))
    lim = sim.limits.vector(sim.plant.params.mu)
    w = np.zeros(20)

    def bare_loop():
        for t, x in starts:
            integ._call(t, x, p, w, t + period, 1e-3, lim, 0, 0, 1e-8, 1e-10)

    def integrate_loop():
        for t, x in starts:
            integ.integrate(t, x, p, w, t + period, 1e-3, lim)

    ctl = env._original

    def naive_loop():
        for t, x in starts:
            e0 = ctl.evaluate(x)
            _, t1, x1, _, _ = integ.integrate(t, x, p, w, t + period, 1e-3, lim)
            e1 = ctl.evaluate(x1)
            ydd = (e1["dy"] - e0["dy"]) / (t1 - t)
            d = e1["v"] - ydd
            _ = -float(d @ d)

    out = {}
    for name, fn in (("env", env_loop), ("gym", gym_loop), ("bare", bare_loop),
                     ("integrate", integrate_loop), ("naive", naive_loop)):
        fn()  # warm-up
        out[name] = _median_us(fn, n, repeats)
    out["impacts"] = env._stepper.steps
    return out


VECTOR_FAMILY = "scale=1.3:1.7,femur_scale=0.9:1.1"
"""Plants of the vector environment's sub-environments (the original controller walks on them)."""


def bench_vector(num_envs: int, period: float, n: int, repeats: int) -> dict:
    """Per sub-environment and agent period [us]: ``gymnasium.make_vec`` of ``num_envs``
    sub-environments, each its own plant, stepped in one call into C, against the bare C integration
    of the same periods from the same states (one ctypes call each, as in :func:`bench_period`) and
    that of one ``integrate_many`` call per step (the floor of any vector step)."""
    kw = dict(plant_family=VECTOR_FAMILY, plant_seed=0, agent_period=period, episode="walk", max_steps=10_000,
              init_noise=0.0)
    venv = gym.make_vec("RabbitIO-v0", num_envs=num_envs, **kw)
    envs = venv.unwrapped.envs
    zero = np.zeros((num_envs, 20), np.float32)
    venv.reset(seed=0)
    starts = []  # per step: (t, x, p) of every sub-environment
    for _ in range(n):
        starts.append([(e._stepper.t, e._stepper._x.copy(), e._stepper.p.copy()) for e in envs])
        venv.step(zero)
    integ = envs[0].simulator.integrator
    lim = envs[0].simulator._lim
    w = np.zeros(max(envs[0].controller.n_hold, 1))

    def vec_loop():  # the steps alone (16 resets cost as much as about 50 steps: not timed)
        venv.reset(seed=0)
        t0 = time.perf_counter()
        for _ in range(n):
            venv.step(zero)
        return time.perf_counter() - t0

    def bare_loop():
        for row in starts:
            for t, x, p in row:
                integ._call(t, x, p, w, t + period, 1e-3, lim, 0, 0, 1e-8, 1e-10)

    T = np.array([[t for t, _, _ in row] for row in starts])
    X = np.array([[x for _, x, _ in row] for row in starts])
    P = np.array([[p for _, _, p in row] for row in starts])
    W = np.zeros((num_envs, len(w)))

    def many_loop():
        for k in range(n):
            t = T[k].copy()
            integ.integrate_many(t, X[k].copy(), P[k], W, t + period, 1e-3, lim)

    out = {"resets": sum(e._stepper.steps for e in envs)}
    times = {"vec": [], "bare": [], "many": []}
    for fn in (vec_loop, bare_loop, many_loop):
        fn()  # warm-up
    for _ in range(repeats):  # interleaved: the machine's drift hits each alike
        for name, fn in (("vec", vec_loop), ("bare", bare_loop), ("many", many_loop)):
            t0 = time.perf_counter()
            own = fn()
            times[name].append((own if own is not None else time.perf_counter() - t0) / (n * num_envs) * 1e6)
    out.update({k: statistics.median(v) for k, v in times.items()})
    out["impacts"] = sum(e._stepper.steps for e in envs)
    return out


def bench_training(steps: int, batch: int) -> tuple[float, float, float]:
    import torch

    from rl.ddpg import DDPGAgent, DDPGConfig, ReplayBuffer
    from rl.train import train

    cfg = DDPGConfig(env_id="RabbitIO-v0", env_kwargs={"scale": 3.0}, total_steps=steps,
                     learning_starts=200, batch_size=batch, eval_every=0, eval_episodes=1,
                     progress=False, seed=0)
    t0 = time.perf_counter()
    train(cfg)
    wall = time.perf_counter() - t0
    # one update alone, same networks and batch size
    torch.set_num_threads(1)
    agent = DDPGAgent(14, -np.ones(20, np.float32), np.ones(20, np.float32), cfg)
    buf = ReplayBuffer(10_000, 14, 20)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        buf.add(rng.normal(size=14), rng.uniform(-1, 1, 20), rng.normal(), rng.normal(size=14), False)
    for _ in range(20):
        agent.update(buf.sample(batch, rng))
    upd = _median_us(lambda: [agent.update(buf.sample(batch, rng)) for _ in range(50)], 50, 5) / 1e3
    return steps / wall, wall, upd


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--periods", type=int, default=400, help="agent periods per timed loop")
    ap.add_argument("--train-steps", type=int, default=3000)
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--num-envs", type=int, default=16, help="sub-environments of the vector env (default 16)")
    args = ap.parse_args(argv)
    print(machine_line(), flush=True)
    rows = {}
    for period in (DEFAULT_AGENT_PERIOD, 2e-3):
        rows[period] = bench_period(period, args.periods, args.repeats)
    print(f"RabbitIO-v0 step cost (scale 1.5, zero action, {args.periods} periods per loop, "
          f"median of {args.repeats}) [us per agent period]")
    print(f"  {'period':>8} {'env':>8} {'gym.make':>9} {'bare C':>8} {'integrate':>10} {'naive':>8} "
          f"{'env/bare':>9} {'naive/env':>10} {'impacts':>8}")
    for period, r in rows.items():
        print(f"  {period * 1e3:>6g}ms {r['env']:>8.1f} {r['gym']:>9.1f} {r['bare']:>8.1f} "
              f"{r['integrate']:>10.1f} {r['naive']:>8.1f} {r['env'] / r['bare']:>9.2f} "
              f"{r['naive'] / r['env']:>10.2f} {r['impacts']:>8}")
    vec = bench_vector(args.num_envs, DEFAULT_AGENT_PERIOD, max(args.periods // 4, 1), args.repeats)
    print(f"\ngymnasium.make_vec('RabbitIO-v0', num_envs={args.num_envs}): one plant per sub-environment "
          f"({VECTOR_FAMILY}), 10 ms, zero action; us per sub-environment and period (median of {args.repeats})")
    print(f"  {'vector env':>10} {'bare C':>8} {'one C call':>11} {'vector/bare':>12} {'impacts':>8}")
    print(f"  {vec['vec']:>10.1f} {vec['bare']:>8.1f} {vec['many']:>11.1f} {vec['vec'] / vec['bare']:>12.2f} "
          f"{vec['impacts']:>8}")
    sps, wall, upd = bench_training(args.train_steps, args.batch_size)
    print(f"\ntraining (rl.train, scale 3, {args.train_steps} steps, batch {args.batch_size}, one "
          f"update per step after 200): {sps:.0f} env steps/s ({wall:.1f} s); one update alone "
          f"{upd:.2f} ms")
    r = rows[DEFAULT_AGENT_PERIOD]
    print(f"env_step_us={r['env']:.1f} bare_step_us={r['bare']:.1f} naive_step_us={r['naive']:.1f} "
          f"train_steps_per_s={sps:.0f} vector_step_us={vec['vec']:.1f} vector_bare_us={vec['bare']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
