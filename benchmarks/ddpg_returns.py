"""Long return runs of :mod:`rl` DDPG on gymnasium tasks, and an SB3 comparison.

Runs every seed of a task (``python -m rl``'s training function, one torch
thread per run, ``--jobs`` runs in parallel), prints the final evaluation
(10 deterministic episodes) per seed and writes the table into
``docs/ddpg.md`` between ``<!-- BEGIN <task> -->`` / ``<!-- END <task> -->``
markers. With ``--sb3`` it also trains Stable-Baselines3's DDPG with the same
networks and hyper-parameters on Pendulum-v1 (same seeds, budget and
evaluation episodes) and tabulates final returns and wall time side by side.

Usage::

    python benchmarks/ddpg_returns.py --task pendulum --jobs 2
    python benchmarks/ddpg_returns.py --task mountaincar --jobs 2
    python benchmarks/ddpg_returns.py --task sb3 --jobs 2     # needs stable-baselines3
    python benchmarks/ddpg_returns.py --task pendulum --doc-only  # table from saved JSON
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine_line  # noqa: E402  (benchmarks/ is not a package)

__all__ = ["TASKS", "run_ours", "run_sb3", "main"]

# Hyper-parameters of each task (all other fields: DDPGConfig defaults, i.e.
# lr 1e-3/1e-3, gamma 0.99, tau 0.005, batch 256, buffer 1e6, 400-300 ReLU).
TASKS: dict[str, dict[str, Any]] = {
    "pendulum": dict(env_id="Pendulum-v1", total_steps=20_000, learning_starts=1_000,
                     noise_type="gaussian", noise_sigma=0.1, eval_every=5_000),
    "mountaincar": dict(env_id="MountainCarContinuous-v0", total_steps=50_000, learning_starts=1_000,
                        noise_type="ou", noise_sigma=0.5, ou_theta=0.15, ou_dt=1e-2,
                        eval_every=10_000),
}
THRESHOLDS = {"pendulum": -200.0, "mountaincar": 90.0}
SEEDS = (0, 1, 2, 3, 4)
DOC = ROOT / "docs" / "ddpg.md"


def run_ours(task: str, seed: int, out_root: str, steps: int | None = None) -> dict[str, Any]:
    """Train our DDPG on ``task`` with ``seed`` (``steps``: another budget); return the summary dict."""
    from rl.ddpg import DDPGConfig
    from rl.train import train

    kw = dict(TASKS[task])
    if steps is not None:  # a smaller budget (a smoke test): learning and evaluation within it
        kw.update(total_steps=steps, learning_starts=min(kw["learning_starts"], steps // 2),
                  eval_every=min(kw["eval_every"], steps), eval_episodes=1)
    cfg = DDPGConfig(**kw, seed=seed, torch_threads=1, progress=False)
    res = train(cfg, out_dir=Path(out_root) / task / f"seed{seed}")
    evals = {s: m for s, m, _ in res.evals}
    return {"impl": "ours", "task": task, "seed": seed, "mean": res.final_eval[0],
            "std": res.final_eval[1], "wall": res.wall_time, "evals": evals}


def run_sb3(seed: int, out_root: str) -> dict[str, Any]:
    """Train SB3 DDPG on Pendulum-v1 with the ``pendulum`` hyper-parameters."""
    import numpy as np
    import torch
    from stable_baselines3 import DDPG
    from stable_baselines3.common.noise import NormalActionNoise

    from rl.ddpg import DDPGConfig
    from rl.train import evaluate_policy, make_env

    torch.set_num_threads(1)
    cfg = DDPGConfig(**TASKS["pendulum"], seed=seed)
    env = make_env(cfg.env_id)
    n_act = env.action_space.shape[0]
    t0 = time.perf_counter()
    model = DDPG("MlpPolicy", env, learning_rate=cfg.actor_lr, buffer_size=cfg.buffer_size,
                 learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, tau=cfg.tau,
                 gamma=cfg.gamma, train_freq=cfg.train_freq, gradient_steps=cfg.gradient_steps,
                 action_noise=NormalActionNoise(np.zeros(n_act), cfg.noise_sigma * np.ones(n_act)),
                 policy_kwargs={"net_arch": list(cfg.actor_hidden)}, seed=seed, device="cpu", verbose=0)
    model.learn(total_timesteps=cfg.total_steps)
    wall = time.perf_counter() - t0
    rets = evaluate_policy(lambda o: model.predict(o, deterministic=True)[0], cfg.env_id,
                           cfg.eval_episodes, cfg.eval_seed)
    out = Path(out_root) / "sb3_pendulum"
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / f"seed{seed}")
    return {"impl": "sb3", "task": "pendulum", "seed": seed, "mean": float(rets.mean()),
            "std": float(rets.std()), "wall": wall}


def _table(rows: list[dict[str, Any]], threshold: float) -> str:
    lines = ["| seed | eval return (mean ± std, 10 ep.) | ≥ threshold | wall time [s] |",
             "|---:|---:|:---:|---:|"]
    for r in sorted(rows, key=lambda r: r["seed"]):
        ok = "yes" if r["mean"] >= threshold else "no"
        lines.append(f"| {r['seed']} | {r['mean']:.1f} ± {r['std']:.1f} | {ok} | {r['wall']:.0f} |")
    n_ok = sum(r["mean"] >= threshold for r in rows)
    means = [r["mean"] for r in rows]
    lines.append(f"\n{n_ok}/{len(rows)} seeds reach ≥ {threshold:g}; mean over seeds "
                 f"{sum(means) / len(means):.1f}.")
    return "\n".join(lines)


def _sb3_table(ours: list[dict[str, Any]], sb3: list[dict[str, Any]]) -> str:
    by_seed = {r["seed"]: r for r in ours}
    lines = ["| seed | ours: return | ours: wall [s] | SB3: return | SB3: wall [s] |",
             "|---:|---:|---:|---:|---:|"]
    for r in sorted(sb3, key=lambda r: r["seed"]):
        o = by_seed.get(r["seed"])
        o_ret = f"{o['mean']:.1f} ± {o['std']:.1f}" if o else "n/a"
        o_wall = f"{o['wall']:.0f}" if o else "n/a"
        lines.append(f"| {r['seed']} | {o_ret} | {o_wall} | {r['mean']:.1f} ± {r['std']:.1f} | {r['wall']:.0f} |")
    return "\n".join(lines)


def update_doc(marker: str, text: str, doc: Path = DOC) -> None:
    """Replace the block between ``<!-- BEGIN marker -->`` and ``<!-- END marker -->``."""
    content = doc.read_text() if doc.exists() else ""
    begin, end = f"<!-- BEGIN {marker} -->", f"<!-- END {marker} -->"
    block = f"{begin}\n{text}\n{end}"
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    content = pattern.sub(lambda _: block, content) if pattern.search(content) else content + "\n" + block + "\n"
    doc.write_text(content)


def main(argv: list[str] | None = None) -> None:
    """Command line entry point (see module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=[*TASKS, "sb3"], required=True)
    parser.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    parser.add_argument("--jobs", type=int, default=2, help="parallel runs (one torch thread each)")
    parser.add_argument("--out", default=str(ROOT / "runs" / "returns"))
    parser.add_argument("--no-doc", action="store_true", help="do not touch docs/ddpg.md")
    parser.add_argument("--steps", type=int, default=None,
                        help="another training budget (e.g. 200 for a smoke test; the table then means nothing)")
    parser.add_argument("--doc-only", action="store_true",
                        help="do not train: rebuild the table from the JSON of an earlier run")
    args = parser.parse_args(argv)
    print(machine_line(), flush=True)
    if args.steps is not None and not 2 <= args.steps <= 10_000_000:
        sys.exit(f"error: --steps {args.steps}: give a budget from 2 to 10000000")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    if args.doc_only:
        if args.task == "sb3":
            ours_file = out / "pendulum.json"
            ours = json.loads(ours_file.read_text()) if ours_file.exists() else []
            table = _sb3_table(ours, json.loads((out / "sb3.json").read_text()))
        else:
            table = _table(json.loads((out / f"{args.task}.json").read_text()), THRESHOLDS[args.task])
        print(table)
        update_doc(args.task, table)
        return

    if args.task == "sb3":
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            sys.exit("stable-baselines3 is not installed; it is an optional benchmark dependency: "
                     "pip install stable-baselines3 --no-deps (keeps the installed torch)")
        with ProcessPoolExecutor(args.jobs) as pool:
            sb3 = list(pool.map(run_sb3, args.seeds, [str(out)] * len(args.seeds)))
        ours_file = out / "pendulum.json"
        ours = json.loads(ours_file.read_text()) if ours_file.exists() else []
        (out / "sb3.json").write_text(json.dumps(sb3, indent=2))
        table = _sb3_table(ours, sb3)
        print(table)
        if not args.no_doc:
            update_doc("sb3", table)
        return

    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(run_ours, [args.task] * len(args.seeds), args.seeds,
                             [str(out)] * len(args.seeds), [args.steps] * len(args.seeds)))
    (out / f"{args.task}.json").write_text(json.dumps(rows, indent=2))
    table = _table(rows, THRESHOLDS[args.task])
    print(f"{TASKS[args.task]['env_id']}: {args.steps or TASKS[args.task]['total_steps']} steps")
    print(table)
    if not args.no_doc:
        update_doc(args.task, table)


if __name__ == "__main__":
    main()
