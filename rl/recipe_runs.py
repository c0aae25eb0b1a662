"""Training a recipe into a run directory: resumable runs, their locks and markers, and the one training function.

:func:`train_recipe` trains one seed of a :class:`rl.recipes.Recipe` into a run directory (resumable),
evaluating the deterministic policy every ``eval_every`` steps by walking (:func:`rl.walk_eval.walk_score`)
and by the paper's loss on a 20-step walk (:func:`rl.quality.rollout`), and keeps the best policy so far
as ``best.pt`` / ``best.json`` (a shippable policy pair), selected by :func:`rl.selection.selection_key`.
It is what ``python -m rl train --recipe NAME``, ``python -m rl train --recipe NAME --seeds 0-2`` and
``scripts/train_rabbit_policies.py`` run.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from .ddpg_config import DDPGConfig
from .recipes import WARM_STARTS, Recipe, RecipeError, _learner_dict, get_recipe
from .selection import VALIDATION_SEED, _hold_of, _walk_loss, family_measures, family_walk_score, selection_key

__all__ = ["train_recipe", "check_run_dir", "check_seeds_dir", "RunLock", "write_json_atomic", "RUN_MARKER",
           "SEEDS_MARKER", "LOCK_NAME"]

RUN_MARKER = "run.json"
"""The file that names a recipe run's owner (kind, recipe, seed), written before anything else."""

SEEDS_MARKER = "seeds.json"
"""The file that names a multi-seed parent directory's recipe (``rl train --recipe R --seeds ...``)."""

LOCK_NAME = ".lock"
"""The lock file of a directory in use (``fcntl.flock``; released when its process ends, however)."""


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        raise RecipeError(f"{path} is not readable JSON: use another directory") from None


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON through a temporary file and a rename (a kill leaves the old file or the new one)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


class RunLock:
    """An exclusive lock on a run directory for one training at a time (``with RunLock(out):``).

    A second training on the directory is refused with :class:`RecipeError` while the first
    runs; the kernel releases the lock when its process ends, even on SIGKILL.
    """

    def __init__(self, out: str | os.PathLike) -> None:
        self.path = Path(out) / LOCK_NAME
        self._fh: IO[str] | None = None

    def __enter__(self) -> RunLock:
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(self.path, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            owner = fh.read().strip() or "another process"
            fh.close()
            raise RecipeError(f"{self.path.parent} is in use by another training ({owner}): wait for it to end, "
                              "or use another directory") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}")
        fh.flush()
        self._fh = fh
        return self

    def __exit__(self, *exc) -> None:
        if self._fh is not None:
            self._fh.close()  # closing releases the lock
            self._fh = None


def check_seeds_dir(recipe: str | Recipe, out: str | os.PathLike) -> None:
    """Refuse ``out`` as the parent of a recipe's seeds when it is a single run's directory or another
    recipe's parent (:class:`RecipeError`)."""
    rec = get_recipe(recipe)
    out = Path(out)
    if (out / "state.json").exists() or (out / RUN_MARKER).exists():
        raise RecipeError(f"{out} holds a single training run, not a parent of seed directories: use another "
                          "directory for --seeds")
    for name in (SEEDS_MARKER, "seeds_summary.json"):
        if (out / name).exists():
            data = _read_json(out / name)
            if not isinstance(data, dict) or data.get("recipe") != rec.name:
                raise RecipeError(f"{out} holds the seeds of recipe "
                                  f"{data.get('recipe') if isinstance(data, dict) else None!r}, "
                                  f"not {rec.name!r}: use another directory")


def _same_start(rec: Recipe) -> Recipe:
    """``rec`` with its warm start's path resolved: a run started from ``runs/a/best_agent.pt`` is the same
    run however the path was spelled (relative to the working directory, or absolute)."""
    init = rec.ddpg.init_from
    return rec if not init else dataclasses.replace(
        rec, ddpg=dataclasses.replace(rec.ddpg, init_from=str(Path(init).resolve())))


def check_run_dir(recipe: str | Recipe, seed: int, out: str | os.PathLike, force: bool = False) -> dict | None:
    """The run state of ``out`` if it is a run of this recipe and seed (None for a new directory).

    Raises :class:`RecipeError` for a run of another recipe, seed or recipe version (the budget
    may differ), a multi-seed parent directory, a training run that is not a recipe's, or a
    non-empty directory that no recipe run owns (``force`` takes that one over).
    """
    rec = get_recipe(recipe)
    out = Path(out)
    if (out / SEEDS_MARKER).exists() or (out / "seeds_summary.json").exists() or any(out.glob("seed*/state.json")):
        raise RecipeError(f"{out} is the parent of a multi-seed run (rl train --seeds): give one of its seed "
                          "directories, or another directory")
    marker = out / RUN_MARKER
    if marker.exists():
        owner = _read_json(marker)
        if not isinstance(owner, dict) or owner.get("kind") != "recipe-run":
            raise RecipeError(f"{marker} does not name a recipe run: use another directory")
        if owner.get("recipe") != rec.name or owner.get("seed") != int(seed):
            raise RecipeError(f"{out} holds a run of recipe {owner.get('recipe')!r} seed {owner.get('seed')!r}, not "
                              f"{rec.name!r} seed {seed}: use another directory")
    state_path = out / "state.json"
    if state_path.exists():
        try:
            state = json.loads(state_path.read_text())
        except ValueError:
            raise RecipeError(f"{state_path} is not a run state (not JSON): use another directory") from None
        if not isinstance(state, dict) or not isinstance(state.get("recipe"), dict):
            raise RecipeError(f"{state_path} is not a recipe's run state: use another directory")
        if state["recipe"].get("name") != rec.name or state.get("seed") != int(seed):
            raise RecipeError(f"{out} holds a run of recipe {state['recipe'].get('name')!r} "
                              f"seed {state.get('seed')!r}, not {rec.name!r} seed {seed}: use another "
                              "directory")

        try:  # the stored form of any version, read back; the budget may grow, nothing else may change
            stored = Recipe.from_dict(state["recipe"])
        except RecipeError:
            stored = None
        if stored is None or _same_start(dataclasses.replace(stored, steps=rec.steps)) != _same_start(rec):
            raise RecipeError(f"{out} holds a run of an earlier version of recipe {rec.name!r}: use "
                              "another directory")
        return state
    if (out / "checkpoint.pt").exists() or (out / "summary.json").exists():
        raise RecipeError(f"{out} holds a training run that is not a recipe's (no state.json): use "
                          "another directory")
    others = [p.name for p in out.iterdir() if p.name not in (LOCK_NAME, RUN_MARKER)] if out.is_dir() else []
    if others and not marker.exists() and not force:
        raise RecipeError(f"{out} is not empty and no recipe run owns it ({', '.join(sorted(others)[:3])}"
                          f"{', ...' if len(others) > 3 else ''}): use another directory, or --force to take it over")
    return None


def train_recipe(recipe: str | Recipe, seed: int, out: str | os.PathLike, *, steps: int | None = None,
                 command: str = "", log: Callable[[str], None] | None = print, force: bool = False) -> dict:
    """Train one seed of a recipe into ``out`` (resuming its checkpoint); returns the run state.

    Writes ``out/checkpoint.pt`` (every evaluation), ``out/evals.jsonl`` (one line per
    evaluation: step, wall time, walking score, 20-step loss), ``out/best.pt`` + ``best.json``
    (the selected policy and its card, with the recipe), ``out/best_agent.pt`` (its networks)
    and ``out/state.json`` (recipe, seed, wall time across sessions, the best and the first
    walking evaluation, the first walking evaluation whose 20-step measures meet issue 19's
    goals (``first_core_goals``, :func:`rl.quality.core_measures`; reported, not used to
    select), ``done``), besides :func:`rl.train.train`'s CSV logs.

    A second call on the same directory continues from the checkpoint and re-evaluates
    nothing; a directory of another recipe or seed is refused (:class:`RecipeError`), and so is
    one another training holds (:class:`RunLock`) or a non-empty one no recipe run owns (unless
    ``force``).  ``out/run.json`` names the owner from the start; ``state.json`` is written
    atomically after each evaluation, and an evaluation line the state does not hold yet (a kill
    between the two) is dropped on resume and evaluated again.

    Parameters
    ----------
    recipe : str or Recipe
        A name of :data:`RECIPES` / :data:`LEGACY`, or a recipe.
    seed : int
        Training seed (network initialisation, noise, minibatches, start states).
    out : path-like
        Run directory.
    steps : int, optional
        Budget override (default: the recipe's).
    command : str
        The command line recorded in the card.
    log : callable or None
        Progress lines (one per evaluation).
    """
    rec = get_recipe(recipe)
    out = Path(out)
    if rec.name in WARM_STARTS and not rec.ddpg.init_from:
        raise RecipeError(f"recipe {rec.name!r} starts from {WARM_STARTS[rec.name]!r}'s selected agent: train it with "
                          f"'python scripts/train_rabbit_policies.py run {rec.name}' (which trains "
                          f"{WARM_STARTS[rec.name]} first), or give the agent (--init-from)")
    rec = _same_start(rec)  # the warm start stored as an absolute path, whatever the working directory
    config = rec.config(seed, steps)
    check_run_dir(rec, seed, out, force=force)  # before the directory is made or locked
    out.mkdir(parents=True, exist_ok=True)
    with RunLock(out):
        return _train_locked(rec, seed, out, config, command, log, force)


def _train_locked(rec: Recipe, seed: int, out: Path, config, command: str, log, force: bool) -> dict:
    from .policy import save_policy
    from .rabbit_env import RabbitIOEnv
    from .train import load_checkpoint, save_checkpoint, train
    from .walk_eval import PERTURB_EVAL, WALK_STEPS, oracle_walks, walk_score

    say = log or (lambda _m: None)
    state_path = out / "state.json"
    state = check_run_dir(rec, seed, out, force=force)  # again under the lock
    if not (out / RUN_MARKER).exists():
        write_json_atomic(out / RUN_MARKER, {"kind": "recipe-run", "recipe": rec.name, "seed": int(seed)})
    evals_path = out / "evals.jsonl"
    if state is not None:
        state["recipe"] = rec.to_dict()
        if evals_path.exists():  # keep the evaluations the state holds (a kill may have left one more)
            done = int(state.get("last_eval_step", 0))
            kept = []
            for line in evals_path.read_text().splitlines():
                try:
                    ev = json.loads(line) if line.strip() else None
                    if ev is not None and int(ev["step"]) <= done:
                        kept.append(line)
                        best = state.get("best")
                        if best and "measures" not in best and ev["step"] == best.get("step") and "measures" in ev:
                            best["measures"] = ev["measures"]  # a state written before best kept them
                except (ValueError, KeyError, TypeError):
                    pass  # a torn last line
            tmp = evals_path.with_name(".evals.jsonl.tmp")
            tmp.write_text("".join(x + "\n" for x in kept))
            os.replace(tmp, evals_path)
    else:
        if evals_path.exists():  # no state: no evaluation was committed (a kill during the first one)
            evals_path.unlink()
        state = {"recipe": rec.to_dict(), "seed": int(seed), "wall_s": 0.0, "best": None,
                 "first_walker": None, "first_core_goals": None, "last_eval_step": 0, "done": False}
    ckpt = out / "checkpoint.pt"
    at = int(load_checkpoint(ckpt)["step"]) if ckpt.exists() else 0
    if state.get("done") and (at >= config.total_steps or state.get("stopped_early")):
        say(f"{out}: done ({at} steps)")
        return state
    if state is not None and rec.env.plant_family is not None and state.get("best") \
            and "oracle_plants" not in (state["best"].get("measures") or {}):
        raise RecipeError(f"{out}: a family run begun before its selection was judged on the plants where the "
                          "oracle walks (its best was ranked on every validation plant and start): train it again "
                          "in a new directory rather than resume it")
    resolved = RabbitIOEnv(**config.env_kwargs).resolved_kwargs()
    eval_kw = dict(resolved, v_noise=0.0)  # evaluation without exploration
    wall_before = float(state["wall_s"])
    t0 = time.perf_counter()
    references: dict = {}  # the exact-correction and oracle walks, once per run
    from .train import _tensorboard_writer

    tb = _tensorboard_writer(out / "tb")  # the evaluations beside train()'s losses (None without tensorboard)

    def on_eval(step: int, agent) -> bool:
        # a resumed run re-reaches the checkpoint's step, and train() calls again after an early stop
        if step <= int(state.get("last_eval_step", 0)):
            return False
        wall = wall_before + time.perf_counter() - t0
        # on a family, the walks start on the validation plants (the stream of VALIDATION_SEED, one per start)
        family = eval_kw.get("plant_family") is not None
        walk_kw = eval_kw if not family else dict(eval_kw, plant_seed=VALIDATION_SEED)
        if not family:
            score = walk_score(agent.act, walk_kw, rec.perturbed)
        else:  # the goals' walking: the starts the oracle walks (every one walked if the oracle falls from x+)
            if "oracle_walked" not in references:
                references["oracle_walked"] = oracle_walks(walk_kw, rec.perturbed)
            ow = references["oracle_walked"]
            score = family_walk_score(walk_score(agent.act, walk_kw, rec.perturbed, stop_early=ow[0] >= 20), ow)
        # what the policy does on the plant (issue 19's keys of a 20-step walk), in the goals' measures
        from .quality import core_measures

        if not family:
            cm = core_measures(_hold_of(agent.act, eval_kw), agent.act, eval_kw, references=references)
            walk20 = _walk_loss(agent.act, eval_kw)
        else:
            cm = family_measures(_hold_of(agent.act, eval_kw), agent.act, eval_kw, references)
            walk20 = _walk_loss(agent.act, eval_kw, plants=[p["plant"] for p in cm["per_plant"] if p["counted"]])
        ev = {"step": step, "wall_s": wall, **score, **walk20}
        ev["measures"] = {k: cm[k] for k in ("loss_ratio_exact", "saturated_fraction",
                                             "mean_torque_ratio_oracle", "peak_torque_ratio_oracle",
                                             "added_torque_rel_error", "core_goals_met",
                                             "peak_torque_ratio_oracle_max", "oracle_plants",
                                             "walk_rate_oracle_plants", "per_plant") if k in cm}
        if eval_kw.get("law", "io") != "io" and "rms_y_ratio_oracle" in cm:  # issue 28: the QP's model
            ev["measures"]["rms_y_ratio_oracle"] = cm["rms_y_ratio_oracle"]
        ev["eval_wall_s"] = wall_before + time.perf_counter() - t0 - wall
        with open(out / "evals.jsonl", "a") as fh:
            fh.write(json.dumps(ev) + "\n")
        if tb is not None:  # what the policy does on the plant, as it trains
            scalars = {"walk/total_steps": score["total"], "walk/success": float(score["success"]),
                       "walk/steps_from_x_plus": score["walked"][0] if score["walked"] else 0,
                       "walk20/loss": ev["loss"], "walk20/steps": ev["walk20"],
                       "walk20/peak_torque": ev["peak_torque_20"],
                       "walk20/saturated_fraction": ev["saturated_fraction"],
                       **{f"quality/{k}": (float(v) if v is not None else None) for k, v in ev["measures"].items()
                          if not isinstance(v, (list, dict))}}
            if "oracle_walked" in score:  # a family: the validation starts walked where the oracle walks them
                ow = [w for w, o in zip(score["walked"], score["oracle_walked"]) if o >= WALK_STEPS]
                scalars["walk/oracle_starts_walked"] = sum(w >= WALK_STEPS for w in ow) / max(len(ow), 1)
            for tag, v in scalars.items():
                if v is not None and math.isfinite(float(v)):
                    tb.add_scalar(tag, float(v), step)
            tb.flush()
        loss = ev["loss"]
        say(f"{rec.name} s{seed} step {step:7d} {wall:7.1f} s: walked {score['walked']} "
            f"loss {loss if loss is None else round(loss, 1)} peak {ev['peak_torque_20']:.0f} N m")
        best = state["best"]
        if best is None or selection_key(ev) > selection_key(best):
            card = {"env_id": "RabbitIO-v0", "env_kwargs": eval_kw,
                    "hidden": list(agent.config.actor_hidden), "steps": step, "seed": int(seed),
                    "wall_time_s": wall, "command": command, "recipe": rec.to_dict(),
                    "ddpg": {k: v for k, v in _learner_dict(config).items()
                             if v != _learner_dict(DDPGConfig())[k]},
                    "evaluation": {"walked": score["walked"], "reasons": score["reasons"],
                                   "perturbation": list(PERTURB_EVAL), "max_steps": WALK_STEPS,
                                   "loss": loss, **{k: score[k] for k in ("oracle_walked", "success_all_starts")
                                                    if k in score}}}
            save_policy(out / "best", agent, card)
            save_checkpoint(out / "best_agent.pt", agent, step)
            state["best"] = {k: ev[k] for k in ("step", "wall_s", "success", "total", "walked", "loss",
                                                "peak_torque_20", "measures", "oracle_walked",
                                                "success_all_starts") if k in ev}
        if score["success"] and state["first_walker"] is None:
            state["first_walker"] = {"step": step, "wall_s": wall}
        if score["success"] and cm["core_goals_met"] and state.get("first_core_goals") is None:
            state["first_core_goals"] = {"step": step, "wall_s": wall}
        first = state["first_walker"]
        stop = (rec.stop_after_walker is not None and first is not None
                and step >= first["step"] + rec.stop_after_walker)
        state["last_eval_step"] = step
        state["stopped_early"] = bool(stop)
        state["wall_s"] = wall_before + time.perf_counter() - t0  # the evaluation included
        write_json_atomic(state_path, state)
        return stop

    try:
        result = train(config, out_dir=out, resume=ckpt if ckpt.exists() else None, on_eval=on_eval)
    finally:
        if tb is not None:
            tb.close()
    state["wall_s"] = wall_before + time.perf_counter() - t0
    state["steps"] = int(result.steps)
    state["done"] = True
    write_json_atomic(state_path, state)
    return state
