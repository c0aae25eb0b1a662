"""Multi-seed training: one DDPG run per seed, on one process, a local process pool or Ray.

``python -m rl train ... --seeds 0-4 --out DIR [--workers N | --ray [ADDRESS]]`` writes one run
directory per seed (``DIR/seed<S>``, the layout of a single ``rl train``) and, next to them,
``DIR/seeds_summary.json``: per seed the final evaluation return, the steps, the wall time and,
on ``RabbitIO-v0``, the walking evaluation of every checkpoint
(:func:`rl.walk_eval.walk_score`) with the first one that walked 200 steps from x+ and from the
perturbed starts (on a plant family, those whose plant the oracle walks: :func:`rl.recipes.family_walk_score`);
over the seeds the success count and the median time to that first walker.

A seed whose run directory already holds a finished run is not trained again; one with a
checkpoint resumes from it (runs interrupted with the session continue).
"""
from __future__ import annotations

import dataclasses
import json
import statistics
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rabbit_hzd.files import write_text

__all__ = ["parse_seeds", "train_seed", "train_seeds", "summarize", "SUMMARY_NAME",
           "train_recipe_seed", "train_recipe_seeds"]

SUMMARY_NAME = "seeds_summary.json"
"""File name of the summary written next to the seed directories (relied on outside the package)."""


MAX_SEEDS = 1000
"""Most seeds one ``--seeds`` takes (each is a training run)."""


def parse_seeds(text: str) -> list[int]:
    """``'0-4'`` -> [0, 1, 2, 3, 4]; ``'0,3,7'`` -> [0, 3, 7]."""
    out: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-"))
                if hi < lo:
                    raise ValueError
                if hi - lo + 1 + len(out) > MAX_SEEDS:
                    raise OverflowError
                out += list(range(lo, hi + 1))
            elif part:
                out.append(int(part))
    except OverflowError:
        raise ValueError(f"--seeds {text!r}: more than {MAX_SEEDS} seeds; give fewer") from None
    except ValueError:
        raise ValueError(f"--seeds {text!r}: use a range like 0-4 or a list like 0,3,7 "
                         "(non-negative integers)") from None
    if len(out) > MAX_SEEDS:
        raise ValueError(f"--seeds {text!r}: more than {MAX_SEEDS} seeds; give fewer")
    if not out or min(out) < 0 or len(set(out)) != len(out):
        raise ValueError(f"--seeds {text!r}: give distinct non-negative seeds, e.g. 0-4")
    return out


def train_seed(config_dict: dict, out_dir: str, walk_eval: int | None = None) -> dict:
    """Train one seed (resuming its checkpoint if there is one); returns its summary.

    Parameters
    ----------
    config_dict : dict
        ``dataclasses.asdict`` of the run's :class:`rl.ddpg.DDPGConfig` (seed included).
    out_dir : str
        The seed's run directory.
    walk_eval : int, optional
        On RabbitIO-v0: perturbed starts of the walking evaluation run at every evaluation
        (None: no walking evaluation).
    """
    import torch

    from .ddpg import DDPGConfig
    from .train import train

    torch.set_num_threads(1)  # one core per seed: runs in parallel do not compete for threads
    fields = {f.name for f in dataclasses.fields(DDPGConfig)}
    kwargs: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                              for k, v in config_dict.items() if k in fields}
    config = DDPGConfig(**kwargs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / "seed_state.json"
    state: dict[str, Any] = json.loads(state_path.read_text()) if state_path.exists() else {
        "seed": config.seed, "wall_before": 0.0, "evaluations": [], "first_success": None}
    if state.get("done"):
        return state
    if walk_eval is not None:
        # the walking evaluation and checkpoint selection live once, in rl.recipes.train_recipe
        from .recipe_runs import train_recipe
        from .recipes import Recipe

        rec = Recipe.from_config(config, perturbed=int(walk_eval))
        rstate = train_recipe(rec, config.seed, out, log=None)
        evals = _read_evals(out)
        state.update(done=True, steps=int(rstate.get("steps", 0)), out=str(out),
                     wall_s=float(rstate["wall_s"]), evaluations=evals,
                     first_success=rstate.get("first_walker"), best=rstate.get("best"),
                     final_mean_return=_final_return(out)[0], final_std_return=_final_return(out)[1])
        write_text(state_path, json.dumps(state, indent=1))
        return state
    from .recipe_runs import RunLock

    t0 = time.perf_counter()
    with RunLock(out):  # one training at a time in a seed's directory
        result = train(config, out_dir=out, resume=out / "checkpoint.pt" if (out / "checkpoint.pt").exists()
                       else None)
    mean, std = result.final_eval if result.final_eval else (float("nan"), float("nan"))
    state.update(done=True, steps=int(result.steps), final_mean_return=float(mean),
                 final_std_return=float(std), out=str(out),
                 wall_s=state["wall_before"] + time.perf_counter() - t0)
    write_text(state_path, json.dumps(state, indent=1))
    return state


def _read_evals(out: Path) -> list[dict]:
    path = out / "evals.jsonl"
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _final_return(out: Path) -> tuple[float, float]:
    """The final evaluation return of rl.train's summary.json (NaN if none)."""
    path = out / "summary.json"
    if not path.exists():
        return float("nan"), float("nan")
    s = json.loads(path.read_text())
    return float(s.get("mean_return", float("nan"))), float(s.get("std_return", float("nan")))


def train_recipe_seed(recipe_dict: dict, seed: int, out_dir: str, steps: int | None = None,
                      force: bool = False) -> dict:
    """One seed of a recipe (a worker of :func:`train_recipe_seeds`): :func:`rl.recipes.train_recipe`."""
    import torch

    from .recipe_runs import train_recipe
    from .recipes import Recipe

    torch.set_num_threads(1)
    rec = Recipe.from_dict(recipe_dict)
    state = train_recipe(rec, seed, out_dir, steps=steps, log=None, force=force,
                         command=f"python -m rl train --recipe {rec.name} --seed {seed}")
    return dict(state, out=str(out_dir))


def train_recipe_seeds(recipe, seeds: Sequence[int], out: str | Path, *, steps: int | None = None,
                       workers: int = 1, use_ray: bool = False, ray_address: str | None = None,
                       force: bool = False) -> dict:
    """Train a recipe once per seed into ``out/seed<S>`` (:func:`rl.recipes.train_recipe`, resumable).

    Writes and returns ``out/seeds_summary.json``: per seed the first walking evaluation, the
    selected evaluation (``best``) and the wall time; the walker count and the median time to
    the first walker.
    """
    from .recipe_runs import SEEDS_MARKER, check_seeds_dir, write_json_atomic
    from .recipes import get_recipe

    rec = get_recipe(recipe)
    out = Path(out)
    check_seeds_dir(rec, out)
    out.mkdir(parents=True, exist_ok=True)
    if not (out / SEEDS_MARKER).exists():
        write_json_atomic(out / SEEDS_MARKER, {"kind": "recipe-seeds", "recipe": rec.name})
    jobs = [(rec.to_dict(), int(s), str(out / f"seed{s}"), steps, force) for s in seeds]
    states = _run_jobs(train_recipe_seed, jobs, workers, use_ray, ray_address)
    firsts = [s.get("first_walker") for s in states]
    ok = [f for f in firsts if f]
    summary = {"recipe": rec.name, "seeds": [int(s) for s in seeds],
               "first_walker": firsts, "best": [s.get("best") for s in states],
               "steps": [s.get("steps") for s in states], "wall_s": [s.get("wall_s") for s in states],
               "walker_count": len(ok),
               "median_steps_to_first_walker": statistics.median(f["step"] for f in ok) if ok else None,
               "median_wall_s_to_first_walker": statistics.median(f["wall_s"] for f in ok) if ok else None,
               "runs": [s.get("out") for s in states]}
    write_text(out / SUMMARY_NAME, json.dumps(summary, indent=1))
    return summary


def _seed_worker_init() -> None:
    """A seed's worker: it ends with its parent, and Ctrl-C ends it at once (exit 130) instead of failing its
    seed and taking the next one (the pool would hand it the next seed and wait for it to finish); the seed's
    last checkpoint stays for ``--resume``."""
    import os
    import signal

    from rabbit_hzd.processes import die_with_parent

    die_with_parent()
    signal.signal(signal.SIGINT, lambda *_: os._exit(130))


def _run_jobs(fn, jobs: list[tuple], workers: int, use_ray: bool, ray_address: str | None) -> list:
    """``fn(*job)`` for every job: in this process, a spawned process pool, or on Ray."""
    if use_ray:
        import ray

        if not ray.is_initialized():
            kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                  "configure_logging": False}
            ray.init(address=ray_address, **kw) if ray_address else ray.init(num_cpus=workers, **kw)
        remote = ray.remote(num_cpus=1)(fn)
        return ray.get([remote.remote(*j) for j in jobs])
    if workers > 1 and len(jobs) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                 initializer=_seed_worker_init) as pool:  # workers end with this process
            futures = [pool.submit(fn, *j) for j in jobs]
            try:
                return [f.result() for f in futures]
            except BaseException:  # Ctrl-C or a failed seed: the seeds not started yet are not started
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    return [fn(*j) for j in jobs]


def summarize(states: Sequence[dict]) -> dict:
    """Success count, time to the first walker (median over the successful seeds), final returns."""
    states = sorted(states, key=lambda s: s["seed"])
    firsts = [s["first_success"] for s in states if s.get("first_success")]
    walking = any(s.get("evaluations") for s in states)
    return {
        "seeds": [s["seed"] for s in states],
        "final_mean_return": [s.get("final_mean_return") for s in states],
        "final_std_return": [s.get("final_std_return") for s in states],
        "steps": [s.get("steps") for s in states],
        "wall_s": [s.get("wall_s") for s in states],
        "walking_evaluation": walking,
        "success_count": len(firsts) if walking else None,
        "first_success": [s.get("first_success") for s in states],
        "median_steps_to_first_success": statistics.median(f["step"] for f in firsts) if firsts else None,
        "median_wall_s_to_first_success": statistics.median(f["wall_s"] for f in firsts) if firsts else None,
        "runs": [s.get("out") for s in states],
    }


def train_seeds(config, seeds: Sequence[int], out: str | Path, *, workers: int = 1,
                use_ray: bool = False, ray_address: str | None = None,
                walk_eval: int | None = None) -> dict:
    """Train ``config`` once per seed into ``out/seed<S>``; write and return the summary.

    Parameters
    ----------
    config : rl.ddpg.DDPGConfig
        The run's configuration (its ``seed`` is replaced by each seed).
    seeds : sequence of int
        Seeds to train.
    out : path-like
        Parent directory of the seed directories and of :data:`SUMMARY_NAME`.
    workers : int
        1: one seed after another in this process; N > 1: a local pool of N spawned
        processes; with Ray, the CPUs of a local Ray instance.
    use_ray, ray_address : bool, str
        Train on Ray (``ray.init(address=ray_address)``; local when None), one CPU per seed.
    walk_eval : int, optional
        Perturbed starts of the walking evaluation (RabbitIO-v0 only; None: none).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(dataclasses.asdict(dataclasses.replace(config, seed=int(s))), str(out / f"seed{s}"),
             walk_eval) for s in seeds]
    states = _run_jobs(train_seed, jobs, workers, use_ray, ray_address)
    summary = summarize(states)
    write_text(out / SUMMARY_NAME, json.dumps(summary, indent=1))
    return summary
