"""What a user would pick instead: the shipped recipe against Stable-Baselines3 DDPG, TD3 and SAC.

On the same ``RabbitIO-v0`` setting, with the same step budget, the same walking evaluation
every ``--eval-every`` environment steps (:func:`rl.walk_eval.walk_score`: 200 steps from x+ and
from 4 perturbed starts) and the same seeds, this script trains

* ``ours``   -- :func:`rl.recipes.train_recipe` with the shipped recipe;
* ``<algo>`` -- SB3's DDPG, TD3 and SAC at their library defaults on the setting alone (the
  environment's default reward);
* ``<algo>+recipe`` -- the same, on the recipe's environment keyword arguments and discount.

and prints, per learner and seed, the steps and wall time to the first walking evaluation,
environment steps per second (training wall time / steps), and the 20-step measures
(:func:`rl.quality.core_measures`) of the policy each learner ends with: ours the one its
recipe selects (the walking evaluation with the smallest training loss), SB3's the final one
(SB3 has no walking selection of its own).  Results go to ``--out`` as JSON.  The last
line is ``ours_steps_to_walker= sb3_best_steps_to_walker= ratio=`` (medians over seeds; a
learner without a walker in a seed counts as the budget plus one; ratio = SB3's best / ours;
relied on outside the package).  Each finished run is kept in ``--out`` as it completes, so an
interrupted benchmark resumes where it stopped.

    python benchmarks/bench_rl_learners.py --setting scale3 --seeds 0 1 2 --steps 40000

Needs ``stable-baselines3`` (the dev and bench extras).  One run per process core: ``--workers``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine_line  # noqa: E402  (benchmarks/ is not a package)

ALGOS = ("DDPG", "TD3", "SAC")


def _sb3_run(algo: str, setting: str, seed: int, steps: int, eval_every: int, with_recipe: bool) -> dict:
    import numpy as np
    import torch
    from stable_baselines3 import DDPG, SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback

    from rl.quality import core_measures
    from rl.rabbit_env import RabbitIOEnv
    from rl.recipes import get_recipe
    from rl.selection import _hold_of
    from rl.walk_eval import walk_score

    torch.set_num_threads(1)
    rec = get_recipe(setting)
    kwargs = rec.env_kwargs() if with_recipe else dict(rec.setting)
    env = RabbitIOEnv(**kwargs)
    eval_kw = dict(env.resolved_kwargs(), v_noise=0.0)
    cls = {"DDPG": DDPG, "TD3": TD3, "SAC": SAC}[algo]
    extra = {"gamma": rec.ddpg.gamma} if with_recipe else {}
    model = cls("MlpPolicy", env, seed=seed, verbose=0, device="cpu", **extra)
    evals: list[dict] = []
    t0 = time.perf_counter()
    state = {"train_wall": 0.0, "mark": t0}

    def act(obs):
        return model.predict(np.asarray(obs, np.float32), deterministic=True)[0]

    class Eval(BaseCallback):
        def _on_step(self) -> bool:
            n = self.num_timesteps
            if n % eval_every == 0:
                state["train_wall"] += time.perf_counter() - state["mark"]
                score = walk_score(act, eval_kw, 4)
                evals.append({"step": n, "train_wall_s": state["train_wall"],
                              "wall_s": time.perf_counter() - t0, "walked": score["walked"],
                              "success": score["success"]})
                state["mark"] = time.perf_counter()
            return True

    model.learn(total_timesteps=steps, callback=Eval())
    state["train_wall"] += time.perf_counter() - state["mark"]
    first = next((e for e in evals if e["success"]), None)
    cm = core_measures(_hold_of(act, eval_kw), act, eval_kw)
    return {"learner": algo + ("+recipe" if with_recipe else ""), "seed": seed, "steps": steps,
            "first_walker": None if first is None else {"step": first["step"], "wall_s": first["wall_s"]},
            "env_steps_per_s": steps / state["train_wall"], "evals": evals,
            "final": {k: cm[k] for k in ("loss_ratio_exact", "saturated_fraction",
                                         "mean_torque_ratio_oracle", "peak_torque_ratio_oracle",
                                         "added_torque_rel_error", "core_goals_met")},
            "final_walk20": cm["walk"]["steps"]}


def _ours(setting: str, seed: int, steps: int, eval_every: int, out: str) -> dict:
    import torch

    from rl.policy import load_policy
    from rl.quality import core_measures
    from rl.recipe_runs import train_recipe
    from rl.recipes import get_recipe

    torch.set_num_threads(1)
    rec = get_recipe(setting).replace(steps=steps, eval_every=eval_every)
    run = Path(out) / f"ours-{setting}-s{seed}-{steps}-e{eval_every}"
    st = train_recipe(rec, seed, run, log=None)
    evals = [json.loads(x) for x in (run / "evals.jsonl").read_text().splitlines()]
    eval_wall = sum(e.get("eval_wall_s", 0.0) for e in evals)
    pol = load_policy(run / "best.pt")
    cm = core_measures(lambda x: pol.hold(0.0, x), pol.act, pol.env_kwargs)
    return {"learner": "ours", "seed": seed, "steps": steps, "first_walker": st["first_walker"],
            "env_steps_per_s": steps / max(st["wall_s"] - eval_wall, 1e-9),
            "evals": [{k: e[k] for k in ("step", "wall_s", "walked", "success")} for e in evals],
            "final": {k: cm[k] for k in ("loss_ratio_exact", "saturated_fraction",
                                         "mean_torque_ratio_oracle", "peak_torque_ratio_oracle",
                                         "added_torque_rel_error", "core_goals_met")},
            "final_walk20": cm["walk"]["steps"], "selected_step": st["best"]["step"] if st["best"] else None}


def _write_atomic(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def _job(args: tuple) -> dict:
    kind = args[0]
    return _ours(*args[1:]) if kind == "ours" else _sb3_run(*args[1:])


def _steps_to_walker(r: dict) -> int:
    return r["first_walker"]["step"] if r["first_walker"] else r["steps"] + 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setting", default="scale3", choices=("scale1.5", "scale3", "sat45"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=40_000)
    ap.add_argument("--eval-every", type=int, default=5_000)
    ap.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="runs/bench_rl_learners")
    args = ap.parse_args(argv)
    print(machine_line(), flush=True)
    from rl.seeds import MAX_SEEDS

    problems = [msg for bad, msg in (
        (not 1 <= args.steps <= 10_000_000, f"--steps {args.steps}: give a budget from 1 to 10000000 steps"),
        (not 1 <= args.eval_every <= args.steps, f"--eval-every {args.eval_every}: give 1 to --steps ({args.steps})"),
        (any(s < 0 for s in args.seeds), f"--seeds {args.seeds}: seeds are non-negative integers"),
        (len(args.seeds) > MAX_SEEDS, f"--seeds: at most {MAX_SEEDS} seeds"),
        (len(set(args.seeds)) != len(args.seeds), f"--seeds {args.seeds} repeats a seed"),
        (not 1 <= args.workers <= 64, f"--workers {args.workers}: give 1 to 64"),
        (Path(args.out).exists() and not Path(args.out).is_dir(), f"--out {args.out} exists and is not a directory"),
    ) if bad]
    if problems:
        print(f"error: {problems[0]}", file=sys.stderr)
        return 2
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        print("error: this benchmark needs stable-baselines3: pip install '.[bench]'", file=sys.stderr)
        return 2
    Path(args.out).mkdir(parents=True, exist_ok=True)
    jobs = [("ours", args.setting, s, args.steps, args.eval_every, args.out) for s in args.seeds]
    for algo in args.algos:
        for with_recipe in (False, True):
            jobs += [("sb3", algo, args.setting, s, args.steps, args.eval_every, with_recipe)
                     for s in args.seeds]
    out = Path(args.out)

    def result_path(job: tuple) -> Path:  # one file per finished run (its budget and evaluation period in
        if job[0] == "ours":              # the name): an interrupted benchmark resumes
            return out / f"result-ours-{job[1]}-s{job[2]}-{job[3]}-e{job[4]}.json"
        _, algo, setting, seed, steps, every, with_recipe = job
        return out / f"result-{algo}{'+recipe' if with_recipe else ''}-{setting}-s{seed}-{steps}-e{every}.json"

    def finished(job: tuple) -> bool:
        try:
            return isinstance(json.loads(result_path(job).read_text()), dict)
        except FileNotFoundError:
            return False
        except (OSError, ValueError):  # truncated by a kill: run it again
            print(f"{result_path(job)} is damaged: running it again", file=sys.stderr)
            return False

    todo = [j for j in jobs if not finished(j)]
    if len(todo) < len(jobs):
        print(f"resuming: {len(jobs) - len(todo)} of {len(jobs)} runs already in {out}", file=sys.stderr)
    if args.workers > 1 and len(todo) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        from rabbit_hzd.processes import die_with_parent

        with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn"),
                                 initializer=die_with_parent) as pool:  # workers end with this process
            futures = {pool.submit(_job, j): j for j in todo}
            for f in as_completed(futures):
                _write_atomic(result_path(futures[f]), f.result())
    else:
        for j in todo:
            _write_atomic(result_path(j), _job(j))
    results = [json.loads(result_path(j).read_text()) for j in jobs]
    (out / f"{args.setting}.json").write_text(json.dumps(results, indent=1))

    def fmt(v, f="{:.2f}"):
        return "-" if v is None else f.format(v)

    print(f"setting {args.setting}, budget {args.steps} steps, walking evaluation every "
          f"{args.eval_every}, seeds {args.seeds}")
    print(f"{'learner':<14} {'seed':>4} {'walker at':>9} {'[min]':>6} {'steps/s':>8} {'loss/exact':>10} "
          f"{'sat':>5} {'peak/oracle':>11} {'du err':>6} {'goals':>5}")
    for r in results:
        f, fin = r["first_walker"], r["final"]
        print(f"{r['learner']:<14} {r['seed']:>4} {fmt(f and f['step'], '{:d}'):>9} "
              f"{fmt(f and f['wall_s'] / 60, '{:.1f}'):>6} {r['env_steps_per_s']:>8.0f} "
              f"{fmt(fin['loss_ratio_exact']):>10} {fmt(fin['saturated_fraction']):>5} "
              f"{fmt(fin['peak_torque_ratio_oracle']):>11} {fmt(fin['added_torque_rel_error']):>6} "
              f"{'yes' if fin['core_goals_met'] and r['final_walk20'] >= 20 else 'no':>5}")
    by = {}
    for r in results:
        by.setdefault(r["learner"], []).append(_steps_to_walker(r))
    med = {k: statistics.median(v) for k, v in by.items()}
    ours = med.pop("ours")
    best_name = min(med, key=med.get)
    print("medians over seeds (no walker = budget + 1): " + ", ".join(f"{k} {v:g}" for k, v in
                                                                     sorted(med.items())) + f", ours {ours:g}")
    print(f"ours_steps_to_walker={ours:g} sb3_best_steps_to_walker={med[best_name]:g} "
          f"ratio={med[best_name] / ours:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
