"""Speed benchmark of one DDPG update and of single-observation acting.

Compares, in the same process and on the same data:

* ``ours``  -- :class:`rl.ddpg.DDPGAgent` (fused Adam, foreach Polyak, no host
  syncs, preallocated batch tensors, actor-only actor gradients, numpy acting);
* ``plain`` -- :class:`rl.testing.PlainDDPG`, a straightforward implementation of
  the same math (default Adam, Python-loop Polyak, ``.item()`` every update,
  fresh tensors per batch, torch forward for acting);
* ``sb3``   -- Stable-Baselines3's DDPG (if installed) with the same networks.

An "update" includes sampling the minibatch from the replay buffer. Times are
medians over repeats. The last printed line is
``update_ms_b64=<number> act_us=<number>`` for ``ours``.

Usage::

    python benchmarks/bench_ddpg.py [--threads 2 1] [--repeats 7] [--updates 50] [--no-sb3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine_line  # noqa: E402  (benchmarks/ is not a package)

from rl.ddpg import DDPGAgent, DDPGConfig, ReplayBuffer  # noqa: E402
from rl.testing import PlainDDPG  # noqa: E402

__all__ = ["main"]

OBS_DIM, ACT_DIM = 14, 20


def _filled_buffer(n: int, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(n, OBS_DIM, ACT_DIM)
    buf.obs[:] = rng.standard_normal(buf.obs.shape)
    buf.actions[:] = rng.uniform(-1, 1, buf.actions.shape)
    buf.rewards[:] = rng.standard_normal(buf.rewards.shape)
    buf.next_obs[:] = rng.standard_normal(buf.next_obs.shape)
    buf.terminated[:] = rng.random(buf.terminated.shape) < 0.05
    buf.size = n
    return buf


def _median_time(fn: Callable[[], Any], n_calls: int, repeats: int) -> float:
    """Median over ``repeats`` of the mean seconds per call of ``fn``."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n_calls):
            fn()
        times.append((time.perf_counter() - t0) / n_calls)
    return statistics.median(times)


def _bench_ours(buf: ReplayBuffer, batch: int, updates: int, repeats: int) -> float:
    agent = DDPGAgent(OBS_DIM, -np.ones(ACT_DIM), np.ones(ACT_DIM), DDPGConfig(batch_size=batch))
    rng = np.random.default_rng(1)
    return _median_time(lambda: agent.update(buf.sample(batch, rng)), updates, repeats)


def _bench_plain(buf: ReplayBuffer, batch: int, updates: int, repeats: int) -> float:
    cfg = DDPGConfig(batch_size=batch)
    ref = DDPGAgent(OBS_DIM, -np.ones(ACT_DIM), np.ones(ACT_DIM), cfg)
    plain = PlainDDPG(ref.actor, ref.critic, cfg)
    rng = np.random.default_rng(1)

    def step() -> None:
        idx = rng.integers(0, buf.size, size=batch)
        plain.update(buf.obs[idx], buf.actions[idx], buf.rewards[idx], buf.next_obs[idx],
                     buf.terminated[idx])

    return _median_time(step, updates, repeats)


def _make_sb3(batch: int, n_fill: int) -> Any:
    import gymnasium as gym
    from stable_baselines3 import DDPG

    class _RandomEnv(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)

        def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
            super().reset(seed=seed)
            return self.np_random.standard_normal(OBS_DIM).astype(np.float32), {}

        def step(self, action: Any) -> Any:
            obs = self.np_random.standard_normal(OBS_DIM).astype(np.float32)
            return obs, float(self.np_random.standard_normal()), False, False, {}

    model = DDPG("MlpPolicy", _RandomEnv(), learning_rate=1e-3, batch_size=batch, tau=0.005,
                 gamma=0.99, learning_starts=n_fill, buffer_size=n_fill + 10, train_freq=1,
                 gradient_steps=1, policy_kwargs={"net_arch": [400, 300]}, seed=0, device="cpu")
    model.learn(total_timesteps=n_fill)  # fills the buffer, sets up the logger, no updates
    return model


def _bench_sb3(batch: int, updates: int, repeats: int, n_fill: int) -> tuple[float, float]:
    model = _make_sb3(batch, n_fill)
    t_update = _median_time(lambda: model.train(gradient_steps=1, batch_size=batch), updates, repeats)
    obs = np.random.default_rng(0).standard_normal(OBS_DIM).astype(np.float32)
    t_act = _median_time(lambda: model.predict(obs, deterministic=True), 1000, repeats)
    return t_update, t_act


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark and print the table (see module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, nargs="+", default=[2, 1],
                        help="torch intra-op thread counts to measure; the last line uses the first")
    parser.add_argument("--repeats", type=int, default=7, help="repeats (median is reported)")
    parser.add_argument("--updates", type=int, default=50, help="updates per repeat")
    parser.add_argument("--batches", type=int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--no-sb3", action="store_true", help="skip Stable-Baselines3")
    args = parser.parse_args(argv)
    print(machine_line(), flush=True)
    if 64 not in args.batches:
        args.batches = [64, *args.batches]

    have_sb3 = False
    if not args.no_sb3:
        try:
            import stable_baselines3  # noqa: F401
            have_sb3 = True
        except ImportError:
            print("stable-baselines3 not installed: skipping the SB3 rows "
                  "(optional: pip install stable-baselines3 --no-deps)", file=sys.stderr)

    buf = _filled_buffer(10_000)
    print(f"DDPG update benchmark: obs={OBS_DIM} act={ACT_DIM} hidden=400-300, torch "
          f"{torch.__version__}, median of {args.repeats} x {args.updates} updates "
          f"(act: {args.repeats} x 2000 calls; sb3 act = model.predict)")
    header = (f"{'impl':<6} {'threads':>7} " + " ".join(f"{'b' + str(b) + ' ms':>9}" for b in args.batches)
              + f" {'act us':>9}")
    print(header)
    print("-" * len(header))
    obs = np.random.default_rng(0).standard_normal(OBS_DIM).astype(np.float32)
    last: tuple[float, float] | None = None
    for threads in args.threads:
        torch.set_num_threads(threads)
        rows: dict[str, tuple[list[float], float]] = {}
        cfg = DDPGConfig()
        agent = DDPGAgent(OBS_DIM, -np.ones(ACT_DIM), np.ones(ACT_DIM), cfg)
        plain = PlainDDPG(agent.actor, agent.critic, cfg)
        rows["plain"] = ([_bench_plain(buf, b, args.updates, args.repeats) * 1e3 for b in args.batches],
                         _median_time(lambda: plain.act(obs), 2000, args.repeats) * 1e6)
        if have_sb3:
            sb3 = [_bench_sb3(b, args.updates, args.repeats, 2_000) for b in args.batches]
            rows["sb3"] = ([t * 1e3 for t, _ in sb3], sb3[0][1] * 1e6)
        rows["ours"] = ([_bench_ours(buf, b, args.updates, args.repeats) * 1e3 for b in args.batches],
                        _median_time(lambda: agent.act(obs), 2000, args.repeats) * 1e6)
        for name, (times, act) in rows.items():
            print(f"{name:<6} {threads:>7} " + " ".join(f"{t:>9.2f}" for t in times) + f" {act:>9.1f}")
        if last is None:
            last = (rows["ours"][0][args.batches.index(64)], rows["ours"][1])
    assert last is not None
    print(f"update_ms_b64={last[0]:.2f} act_us={last[1]:.1f}")


if __name__ == "__main__":
    main()
