"""Command line interface: ``python -m rl train ...``, ``evaluate ...`` and ``quality ...``.

Examples
--------
::

    python -m rl train --env Pendulum-v1 --steps 20000 --seed 0 --out runs/pendulum
    python -m rl evaluate runs/pendulum/checkpoint.pt --episodes 10 [--json]
    python -m rl train --recipe scale3 --seed 0 --out runs/s3          # a shipped policy's recipe
    python -m rl train --recipe scale3 --seeds 0-2 --workers 2 --out runs/s3-seeds
    python -m rl quality scale3 [--json]        # what a policy does on the plant (rl.quality)
    python -m rl quality scale3 --plants 100 --plant-seed 2027 --plant-family F --against scale1.5
                                                # ... on a family's plants (rl.family_quality)

The environment keyword arguments are stored in the checkpoint; ``evaluate``
rebuilds the same environment (``--env-kwargs`` overrides some of them).

Every :class:`rl.ddpg.DDPGConfig` field has a flag (``--actor-lr``,
``--noise-type`` ...); ``--env`` and ``--steps`` are the short names of
``env_id`` and ``total_steps``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["build_parser", "config_from_args", "main"]

_SHORT_NAMES = {"env_id": "--env", "total_steps": "--steps"}
MAX_EVAL_EPISODES = 100_000
"""Most episodes of ``rl evaluate`` (a billion would run for years)."""
_EXTRA_HELP = {"total_steps": " (the total, also with --resume)"}


def _add_config_flags(parser: argparse.ArgumentParser) -> None:
    from .ddpg_config import DDPGConfig, config_field_docs

    docs = config_field_docs()
    hints = typing.get_type_hints(DDPGConfig)
    for f in dataclasses.fields(DDPGConfig):
        flag = _SHORT_NAMES.get(f.name, "--" + f.name.replace("_", "-"))
        default = f.default if f.default_factory is dataclasses.MISSING else f.default_factory()
        help_text = f"{docs.get(f.name, '')}{_EXTRA_HELP.get(f.name, '')} (default: {default!r})"
        hint = hints[f.name]
        if hint is bool:
            parser.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                                default=None, help=help_text)
        elif hint is dict or typing.get_origin(hint) is dict:
            parser.add_argument(flag, dest=f.name, type=_json_object, default=None, metavar="JSON",
                                help=help_text)
        elif typing.get_origin(hint) is tuple:
            parser.add_argument(flag, dest=f.name, type=int, nargs="+", default=None,
                                metavar="N", help=help_text)
        else:
            parser.add_argument(flag, dest=f.name, type=hint, default=None, help=help_text)


def _json_object(text: str) -> dict:
    """argparse type: a JSON object such as '{"scale": 3.0}'."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc.msg} at character {exc.pos}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object like '{{\"scale\": 3.0}}', got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """Return the ``python -m rl`` argument parser."""
    parser = argparse.ArgumentParser(prog="python -m rl", description="Hand-written PyTorch DDPG.")
    sub = parser.add_subparsers(dest="command", required=True)
    p_train = sub.add_parser("train", help="train DDPG and write a run directory")
    p_train.add_argument("--out", default=None,
                         help="run directory (CSVs, checkpoint.pt, summary.json); default "
                         "runs/<env>-s<seed>-<timestamp>; an existing non-empty one needs --force")
    p_train.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    p_train.add_argument("--resume", default=None,
                         help="checkpoint to continue from; --steps is the total step count to reach")
    p_train.add_argument("--json", action="store_true", help="print the final summary as JSON")
    p_train.add_argument("--seeds", default=None,
                         help="train one run per seed (e.g. 0-4 or 0,3,7) into --out/seed<S>, with "
                         "the summary of all seeds in --out/seeds_summary.json (replaces --seed)")
    p_train.add_argument("--workers", type=int, default=1,
                         help="with --seeds: seeds trained at once in local processes (default 1)")
    p_train.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                         help="with --seeds: train on Ray (ray.init(address=ADDRESS); local without one)")
    p_train.add_argument("--recipe", default=None,
                         help="train RabbitIO-v0 with a named recipe (rl.recipes: scale1.5, scale3, "
                         "sat45, and the legacy *-v1): its setting, reward, DDPG settings, budget, "
                         "walking evaluation and checkpoint selection; --steps overrides the budget")
    p_train.add_argument("--no-recipe", dest="no_recipe", action="store_true",
                         help="train RabbitIO-v0 from the DDPG flags as given, without a recipe")
    _add_config_flags(p_train)
    p_eval = sub.add_parser("evaluate", help="evaluate a checkpoint's deterministic policy")
    p_eval.add_argument("checkpoint", help="path to checkpoint.pt")
    p_eval.add_argument("--episodes", type=int, default=10, help="number of episodes (default: 10)")
    p_eval.add_argument("--seed", type=int, default=None, help="base reset seed (default: config eval_seed)")
    p_eval.add_argument("--env", default=None, help="override the environment id of the checkpoint")
    p_eval.add_argument("--env-kwargs", dest="env_kwargs", type=_json_object, default=None,
                        metavar="JSON", help="override some of the checkpoint's environment keyword "
                        "arguments, e.g. '{\"gait\": \"trajectory2\"}'")
    p_eval.add_argument("--json", action="store_true", help="print one JSON object")
    p_q = sub.add_parser("quality", help="measure a policy on its card's setting against the exact "
                         "correction and the oracle (rl.quality)")
    p_q.add_argument("policy", help="a shipped policy name (scale1.5, scale3, sat45) or a policy .pt path")
    p_q.add_argument("--json", action="store_true", help="print one JSON object (keys: rl.quality)")
    p_q.add_argument("--plant", default=None, metavar="SPEC",
                     help="measure on this plant instead of the card's (key=value,... or a JSON file, as "
                     "simulate --plant; its uniform scale with scale=S, else the card's)")
    p_q.add_argument("--quick", action="store_true",
                     help="short ladders (torque limits every 25 N m from 50 to 300, scales every 0.5 "
                     "from 0.5 to 5): for a first look")
    p_q.add_argument("--torque-ladder", default=None, metavar="LIMITS",
                     help="comma-separated test-time torque limits [N m] of min_torque_limit "
                     "(default every 10 N m from 10 to 400, and 45, 105, 155)")
    p_q.add_argument("--scale-ladder", default=None, metavar="SCALES",
                     help="comma-separated plant scales of scale_band (default every 0.25 from 0.5 to 5)")
    p_q.add_argument("--perturbed-starts", dest="perturbed_starts", type=int, default=None, metavar="N",
                     help="perturbed starts of the walking key besides x+ (default 4, as in training's "
                     "evaluation)")
    p_q.add_argument("--plants", type=int, default=None, metavar="N",
                     help="measure on N plants of a family instead (rl.family_quality: walk rates of the "
                     "policy, the oracle, IO, the CLF-QP and the adaptive IO controller, loss and torque "
                     "ratios); the family is the card's or --plant-family's")
    p_q.add_argument("--plant-seed", dest="plant_seed", type=int, default=None, metavar="S",
                     help="seed of the family's plants (with --plants; default 0)")
    p_q.add_argument("--plant-family", dest="plant_family", default=None, metavar="FAMILY",
                     help="the family of --plants (key=low:high,... or a JSON file, as sweep --plant-family)")
    p_q.add_argument("--against-controllers", default=None, metavar="NAMES",
                     help="comma-separated controllers walked and measured on the same plants (with --plants): names "
                     "of `python -m rabbit_hzd controllers` or a user's law module:attribute")
    p_q.add_argument("--against", default=None, metavar="POLICIES",
                     help="comma-separated policies measured on the same plants (with --plants; each of the "
                     "policy's setting and the IO law)")
    p_q.add_argument("--workers", type=int, default=1, metavar="W",
                     help="worker processes of --plants (default 1)")
    p_q.add_argument("--engine", default=None, metavar="ENGINE",
                     help="the engine of --plants' walks: rigid (default) or mujoco (MuJoCo's default contact and "
                     "sensing; the walks only, not the rigid engine's loss and torque keys)")
    p_q.add_argument("--steps", type=int, default=None, metavar="N",
                     help="steps a controller must walk from each start (with --plants; default 200)")
    p_q.add_argument("--gait-oracle", action="store_true",
                     help="also walk the gait-oracle (with --plants): the oracle on each plant's own gait, the "
                     "policy's gait's request optimized on the plant's rigid-body model (cached per plant)")
    p_q.add_argument("--untrained", default=None, metavar="GAITS",
                     help="comma-separated gaits of the untrained key, or 'none' (default "
                     "rl_trajectory2,rl_trajectory3)")
    return parser


def config_from_args(args: argparse.Namespace) -> Any:
    """Build a :class:`rl.ddpg.DDPGConfig` from parsed ``train`` arguments."""
    from .ddpg_config import DDPGConfig

    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(DDPGConfig)
              if getattr(args, f.name, None) is not None}
    return DDPGConfig(**values)


_RUN_FIELDS = ("total_steps", "progress", "eval_every", "eval_episodes", "log_every",
               "checkpoint_every", "torch_threads")


def _resume_config(args: argparse.Namespace) -> Any:
    """Checkpoint config with only the explicitly given run-setting flags applied."""
    from .ddpg_config import DDPGConfig
    from .train import load_checkpoint

    saved = DDPGConfig.from_dict(load_checkpoint(args.resume)["config"])
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(DDPGConfig)
             if getattr(args, f.name, None) is not None}
    ignored = sorted(k for k, v in given.items() if k not in _RUN_FIELDS and v != getattr(saved, k))
    if ignored:
        print(f"warning: --resume keeps the checkpoint's {', '.join(ignored)}", file=sys.stderr)
    return dataclasses.replace(saved, **{k: v for k, v in given.items() if k in _RUN_FIELDS})


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _load_checkpoint_or_fail(path: str) -> tuple[dict | None, str]:
    """The checkpoint at ``path``, or (None, a one-line reason)."""
    from .train import CheckpointError, load_checkpoint

    p = Path(path)
    if not p.exists():
        return None, f"no such checkpoint: {path}"
    if p.is_dir():
        hint = " (did you mean " + str(p / "checkpoint.pt") + "?)" if (p / "checkpoint.pt").exists() else ""
        return None, f"{path} is a directory, not a checkpoint file{hint}"
    try:
        ckpt = load_checkpoint(p)
    except CheckpointError as exc:  # loaded, but not usable (check_checkpoint)
        return None, str(exc).splitlines()[0]
    except Exception as exc:  # torch raises several types for files that are not checkpoints
        first = str(exc).strip().splitlines()[0][:100] if str(exc).strip() else ""
        if not first or first.isdigit():  # e.g. KeyError: 101 for a text file
            first = "not a torch file"
        return None, f"{path} is not a checkpoint written by 'python -m rl train' ({first})"
    return ckpt, ""  # (load_checkpoint checked it: check_checkpoint)


def _other_run(out: Path, ckpt: dict) -> str:
    """What run ``out`` holds if it is not the one of checkpoint ``ckpt`` ('' if none or the same)."""
    mine = (ckpt["config"].get("env_id"), json.dumps(ckpt["config"].get("env_kwargs", {}), sort_keys=True))
    summary = out / "summary.json"
    theirs = None
    if (out / "checkpoint.pt").exists():
        from .train import load_checkpoint

        try:
            c = load_checkpoint(out / "checkpoint.pt")["config"]
            theirs = (c.get("env_id"), json.dumps(c.get("env_kwargs", {}), sort_keys=True))
        except Exception:  # not a checkpoint: the directory is someone else's
            return f"an unreadable checkpoint ({out / 'checkpoint.pt'})"
    elif summary.exists():
        try:
            d = json.loads(summary.read_text())
            theirs = (d.get("env_id"), json.dumps(d.get("env_kwargs", {}), sort_keys=True))
        except (ValueError, AttributeError):
            return f"an unreadable {summary}"
    if theirs is None or theirs == mine:
        return ""
    return f"{theirs[0]!r}" + (" with other env kwargs" if theirs[0] == mine[0] else "")


def _env_refusal(env_id: str, kwargs: dict) -> str:
    """Why ``make_env(env_id, **kwargs)`` fails, in one line ('' if it does not)."""
    from .train import make_env

    try:
        env = make_env(env_id, **kwargs)
    except Exception as exc:  # gymnasium and the environments raise their own types
        close = _close_ids(env_id)
        first = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        return (f"cannot make {env_id!r} with --env-kwargs {json.dumps(kwargs)}: {first}"
                + (f" (close ids: {', '.join(close)})" if close else ""))
    try:  # a keyword the constructor keeps without a check (e.g. Pendulum's g="x") fails at the first step
        env.reset(seed=0)
        env.step(env.action_space.sample() * 0)
    except Exception as exc:
        first = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        return f"{env_id!r} with --env-kwargs {json.dumps(kwargs)} fails at its first step: {first}"
    finally:
        env.close()
    return ""


def _close_ids(env_id: str) -> list[str]:
    import difflib

    from gymnasium.envs.registration import registry

    return difflib.get_close_matches(env_id, list(registry), n=5, cutoff=0.5)


MAX_PERTURBED_STARTS = 1000
"""Most perturbed starts ``rl quality --perturbed-starts`` takes."""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m rl``; returns the process exit code."""
    from rabbit_hzd.cli import cache_problem, quiet_pipe

    args = build_parser().parse_args(argv)
    problem = cache_problem()
    if problem:
        return _fail(problem)
    run = {"train": _train, "quality": _quality}.get(args.command, _evaluate)
    return quiet_pipe(lambda: run(args))


def _family_quality(args: argparse.Namespace) -> int:
    """``rl quality POLICY --plants N --plant-seed S [--plant-family F] [--against P,Q]``."""
    from .family_quality import MAX_PLANTS, FamilyQualityConfig, family_quality, format_family_quality
    from .policy import PolicyError, load_policy

    for flag, value in (("--plant", args.plant), ("--torque-ladder", args.torque_ladder),
                        ("--scale-ladder", args.scale_ladder), ("--untrained", args.untrained)):
        if value is not None:
            return _fail(f"--plants measures a family: drop {flag} (it belongs to the one-plant measure)")
    if args.quick:
        return _fail("--plants measures a family: drop --quick (use --steps and --perturbed-starts)")
    if args.engine is not None:
        from rabbit_hzd.walking import ENGINES

        if args.engine not in ENGINES:
            return _fail(f"--engine {args.engine!r}: give one of {', '.join(ENGINES)}")
        if args.engine == "mujoco":
            try:
                from rabbit_hzd.mujoco_plant import import_mujoco

                import_mujoco()
            except ImportError as exc:
                return _fail(f"--engine mujoco: {exc}")
    if not 1 <= args.plants <= MAX_PLANTS:
        return _fail(f"--plants {args.plants}: give a count from 1 to {MAX_PLANTS} (each plant is several "
                     "200-step walks per controller)")
    seed = 0 if args.plant_seed is None else args.plant_seed
    if seed < 0:
        return _fail(f"--plant-seed {seed}: give a non-negative integer")
    if not 1 <= args.workers <= 64:
        return _fail(f"--workers {args.workers}: give a count from 1 to 64")
    kw: dict = {} if args.engine is None else {"engine": args.engine}
    if args.steps is not None:
        if not 1 <= args.steps <= 100_000:
            return _fail(f"--steps {args.steps}: give a count from 1 to 100000")
        kw["steps"] = args.steps
    if args.perturbed_starts is not None:
        if not 0 <= args.perturbed_starts <= MAX_PERTURBED_STARTS:
            return _fail(f"--perturbed-starts {args.perturbed_starts}: give a count from 0 to "
                         f"{MAX_PERTURBED_STARTS}")
        kw["perturbed"] = args.perturbed_starts
    if args.gait_oracle:
        kw["gait_oracle"] = True
    against = [] if not args.against else [a.strip() for a in args.against.split(",") if a.strip()]
    if args.against_controllers is not None:
        from rabbit_hzd.controllers import ControllerDefinitionError, UserLaw, parse

        names = [a.strip() for a in args.against_controllers.split(",") if a.strip()]
        if not names:
            return _fail("--against-controllers gives no controller: e.g. adaptive-io-damping,mypkg.laws:make")
        try:
            for n in names:
                c = parse(n)
                if isinstance(c.law, UserLaw):
                    c.law.load()  # a bad module:attribute fails here, not in a worker
        except ControllerDefinitionError as exc:
            return _fail(f"--against-controllers: {exc}")
        kw["controllers"] = tuple(names)
    family = None
    if args.plant_family is not None:
        from rabbit_hzd.plant import parse_plant_family

        try:
            family = parse_plant_family(args.plant_family)
        except ValueError as exc:
            return _fail(f"--plant-family: {exc}")
    try:
        for name in [args.policy] + against:
            load_policy(name)
        q = family_quality(args.policy, plants=args.plants, plant_seed=seed, family=family, against=against,
                           config=FamilyQualityConfig(**kw), workers=args.workers,
                           progress=lambda m: print(m, file=sys.stderr))  # stdout: the table or the JSON
    except PolicyError as exc:
        return _fail(str(exc))
    except ValueError as exc:
        return _fail(str(exc).splitlines()[0])
    print(json.dumps(q) if args.json else format_family_quality(q))
    return 0


def _quality(args: argparse.Namespace) -> int:
    from .policy import PolicyError, load_policy
    from .quality import QualityConfig, format_quality, quality

    if args.plants is not None:
        return _family_quality(args)
    for flag, value in (("--plant-seed", args.plant_seed), ("--plant-family", args.plant_family),
                        ("--against", args.against), ("--steps", args.steps),
                        ("--against-controllers", args.against_controllers), ("--engine", args.engine),
                        ("--gait-oracle", args.gait_oracle or None)):
        if value is not None:
            return _fail(f"{flag} belongs to the family measure: add --plants N (or drop {flag})")
    if args.workers != 1:
        return _fail("--workers belongs to the family measure: add --plants N (or drop --workers)")

    try:
        pol = load_policy(args.policy)
    except PolicyError as exc:
        return _fail(str(exc))
    cfg = QualityConfig()
    if args.quick:
        cfg = QualityConfig(torque_ladder=tuple(float(v) for v in range(50, 301, 25)),
                            scale_ladder=tuple(0.5 * k for k in range(1, 11)))
    changes: dict = {}
    for flag, field, text in (("--torque-ladder", "torque_ladder", args.torque_ladder),
                              ("--scale-ladder", "scale_ladder", args.scale_ladder)):
        if text is None:
            continue
        try:
            values = tuple(float(v) for v in text.split(",") if v.strip())
        except ValueError:
            return _fail(f"{flag} {text!r}: give comma-separated numbers, e.g. 45,105,155")
        if not values or not all(math.isfinite(v) and v > 0 for v in values):
            return _fail(f"{flag} {text!r}: give positive finite numbers, e.g. 45,105,155")
        changes[field] = tuple(sorted(set(values)))
    if args.untrained is not None:
        gaits = () if args.untrained.strip().lower() == "none" else tuple(
            g.strip() for g in args.untrained.split(",") if g.strip())
        from rabbit_hzd.gait import GaitFileError, load_gait
        for g in gaits:
            try:
                load_gait(g)
            except (GaitFileError, FileNotFoundError, ValueError) as exc:
                return _fail(f"--untrained: {exc}")
        changes["untrained_gaits"] = gaits
    if args.perturbed_starts is not None:
        if not 0 <= args.perturbed_starts <= MAX_PERTURBED_STARTS:
            return _fail(f"--perturbed-starts {args.perturbed_starts}: give a count from 0 to {MAX_PERTURBED_STARTS} "
                         "(each is a 200-step walk)")
        changes["walking_perturbed"] = args.perturbed_starts
    if changes:
        from dataclasses import replace
        cfg = replace(cfg, **changes)
    plant = None
    if args.plant is not None:
        from rabbit_hzd.plant import parse_plant

        try:
            plant = parse_plant(args.plant)
            if "scale" not in plant.changes():  # no uniform scale given: the card's
                plant = parse_plant(plant, scale=float(pol.env_kwargs.get("scale", 1.0)))
        except ValueError as exc:
            return _fail(f"--plant: {exc}")
    q = quality(pol, cfg, progress=None if args.json else (lambda m: print(m, file=sys.stderr)), plant=plant)
    print(json.dumps(q) if args.json else format_quality(q))
    return 0


def _train_recipe(args: argparse.Namespace) -> int:
    """``rl train --recipe NAME [--seed S | --seeds ...] [--steps N] --out DIR``."""
    from .recipe_runs import train_recipe
    from .recipes import RecipeError, get_recipe

    try:
        rec = get_recipe(args.recipe)
    except RecipeError as exc:
        return _fail(f"--recipe: {exc}")
    given = sorted(f.name for f in dataclasses.fields(_config_cls())
                   if getattr(args, f.name, None) is not None
                   and f.name not in ("seed", "total_steps", "progress"))
    if given:
        flags = ", ".join(_SHORT_NAMES.get(n, "--" + n.replace("_", "-")) for n in given)
        return _fail(f"--recipe {rec.name} fixes the DDPG and environment settings; drop {flags} "
                     "(or derive a recipe in Python: rl.recipes.get_recipe(name).replace(...))")
    if args.resume is not None:
        return _fail("--recipe resumes from its --out directory's checkpoint: drop --resume")
    steps = args.total_steps
    from .ddpg_config import MAX_TOTAL_STEPS

    if steps is not None and not 1 <= steps <= MAX_TOTAL_STEPS:
        return _fail(f"--steps must be a budget from 1 to {MAX_TOTAL_STEPS} environment steps, got {steps}")
    if args.seeds is not None:
        from .seeds import SUMMARY_NAME, parse_seeds, train_recipe_seeds

        try:
            seeds = parse_seeds(args.seeds)
        except ValueError as exc:
            return _fail(str(exc))
        if args.workers < 1:
            return _fail("--workers must be >= 1")
        out = Path(args.out or Path("runs") / f"{rec.name}-seeds")
        if out.exists() and not out.is_dir():
            return _fail(f"--out {out} exists and is not a directory")
        from .recipe_runs import check_run_dir, check_seeds_dir

        try:  # refuse another run's directory here, not inside a worker
            check_seeds_dir(rec, out)
            for s_ in seeds:
                check_run_dir(rec, s_, out / f"seed{s_}", force=args.force)
        except RecipeError as exc:
            return _fail(str(exc))
        if args.ray:
            from rabbit_hzd.processes import address_problem

            problem = address_problem(args.ray)
            if problem:
                return _fail(f"--ray {args.ray}: {problem}: start the head there (ray start --head), or give "
                             "--ray without an address for a local Ray")
        try:
            summary = train_recipe_seeds(rec, seeds, out, steps=steps, workers=args.workers,
                                         use_ray=args.ray is not None, ray_address=args.ray or None,
                                         force=args.force)
        except RecipeError as exc:
            return _fail(str(exc))
        if args.json:
            print(json.dumps(summary))
        else:
            for s, first, best in zip(summary["seeds"], summary["first_walker"], summary["best"]):
                line = f"seed {s}: " + (f"first walker at {first['step']} steps ({first['wall_s'] / 60:.1f} min)"
                                        if first else "no walker")
                if best:
                    line += f"; selected step {best['step']} (loss {best['loss']})"
                print(line)
            print(f"{summary['walker_count']} of {len(seeds)} seeds found a walker; summary {out / SUMMARY_NAME}")
        return 0
    if args.workers != 1 or args.ray is not None:
        return _fail("--workers and --ray are for --seeds (several runs at once)")
    seed = 0 if args.seed is None else args.seed
    if seed < 0:
        return _fail(f"--seed must be a non-negative integer, got {seed}")
    out = Path(args.out or Path("runs") / f"{rec.name}-s{seed}")
    if out.exists() and not out.is_dir():
        return _fail(f"--out {out} exists and is not a directory")
    command = "python -m rl " + " ".join(sys.argv[1:]) if argv_is_cli() else ""
    try:
        state = train_recipe(rec, seed, out, steps=steps, command=command,
                             log=lambda m: print(m, file=sys.stderr), force=args.force)
    except RecipeError as exc:
        return _fail(str(exc))
    if args.json:
        print(json.dumps(state))
    else:
        first = state.get("first_walker")
        print(f"{rec.name} seed {seed}: {state.get('steps')} steps in {state['wall_s']:.0f} s; "
              + (f"first walker at {first['step']} steps" if first else "no walker")
              + f"; best policy {out / 'best.pt'}")
    return 0


def argv_is_cli() -> bool:
    """True when this process was started as ``python -m rl`` (the card records the command)."""
    return bool(sys.argv and sys.argv[0].endswith(("__main__.py", "rabbit-rl")))


def _config_cls():
    from .ddpg_config import DDPGConfig

    return DDPGConfig


def _train(args: argparse.Namespace) -> int:
    from .train import train

    if args.no_recipe and args.recipe is not None:
        return _fail("--recipe and --no-recipe exclude each other")
    if args.recipe is not None:
        return _train_recipe(args)
    if not args.no_recipe and ((args.env_id or "") == "RabbitIO-v0"
                               or (args.env_id or "").endswith(":RabbitIO-v0")):
        from .recipes import recipe_names

        return _fail("RabbitIO-v0 needs a training recipe: pass --recipe NAME (one of "
                     f"{', '.join(recipe_names())}); DDPGConfig's generic defaults (random warm-up, "
                     "discount 0.99) make RABBIT fall at once. For a hand-made configuration pass "
                     "--no-recipe with the DDPG flags you want")
    if args.seeds is not None:
        return _train_seeds(args)
    if args.workers != 1 or args.ray is not None:
        return _fail("--workers and --ray are for --seeds (several runs at once)")
    ckpt: dict[str, Any] = {}
    if args.resume is not None:
        loaded, why = _load_checkpoint_or_fail(args.resume)
        if loaded is None:
            return _fail(f"--resume: {why}")
        ckpt = loaded
    try:
        config = _resume_config(args) if args.resume is not None else config_from_args(args)
    except ValueError as exc:
        return _fail(str(exc))
    from gymnasium.envs.registration import registry

    env_id = config.env_id
    if env_id not in registry and ":" not in env_id:
        close = _close_ids(env_id)
        return _fail(f"unknown environment id {env_id!r}"
                     + (f"; registered ids that look close: {', '.join(close)}" if close else ""))
    if args.resume is not None and int(ckpt["step"]) >= config.total_steps:
        return _fail(f"the checkpoint is already at step {int(ckpt['step'])} >= --steps "
                     f"{config.total_steps} (--steps is the total step count to reach)")
    if config.total_steps <= config.learning_starts:
        print(f"warning: --steps {config.total_steps} <= --learning-starts {config.learning_starts}: "
              "no gradient step will be taken; the evaluation is of the untrained policy",
              file=sys.stderr)
    out = args.out
    if out is None and args.resume is not None:
        out = str(Path(args.resume).parent)  # continue the run in its own directory
    if out is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out = str(Path("runs") / f"{env_id.replace(':', '_').replace('/', '_')}-s{config.seed}-{stamp}")
    out_path = Path(out)
    if out_path.exists() and not out_path.is_dir():
        return _fail(f"--out {out} exists and is not a directory")
    resuming_here = args.resume is not None and Path(args.resume).resolve().parent == out_path.resolve()
    if args.resume is not None and out_path.is_dir():
        clash = _other_run(out_path, ckpt)
        if clash:
            return _fail(f"--out {out} holds a run of {clash}; --resume {args.resume} is of "
                         f"{ckpt['config'].get('env_id')!r} with other settings: its rows would mix with "
                         "that run's. Resume into the checkpoint's own directory or an empty --out")
    if out_path.is_dir() and any(out_path.iterdir()) and not args.force and not resuming_here:
        return _fail(f"--out {out} is not empty: pass --force to overwrite it, or another --out")
    if config.init_actor_from and not resuming_here:  # refused before anything is written
        from .train import actor_start_refusal, make_env

        try:
            probe = make_env(config.env_id, **config.env_kwargs)
        except Exception:  # noqa: BLE001 - the environment's own refusal is reported below, in one line
            probe = None
        if probe is not None:
            _, why = actor_start_refusal(config.init_actor_from, probe)
            probe.close()
            if why:
                return _fail(f"--init-actor-from: {why}")
    try:
        out_path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _fail(f"--out {out}: cannot create the directory ({exc.strerror})")
    if config.init_from:
        init, why = _load_checkpoint_or_fail(config.init_from)
        if init is None:
            return _fail(f"--init-from: {why}")
    why = _env_refusal(config.env_id, config.env_kwargs)
    if why:
        return _fail(why)
    print(f"run directory: {out}", file=sys.stderr)
    from .recipe_runs import RunLock
    from .recipes import RecipeError
    from .train import TrainingDiverged

    try:
        with RunLock(out_path):  # one training at a time in a directory
            result = train(config, out_dir=out, resume=args.resume)
    except RecipeError as exc:
        return _fail(str(exc))
    except TrainingDiverged as exc:  # the settings' fault (learning rates, the reward's scale): named, exit 2
        return _fail(str(exc))
    mean, std = result.final_eval if result.final_eval else (float("nan"), float("nan"))
    if args.json:
        print(json.dumps({"mean_return": mean, "std_return": std, "steps": result.steps,
                          "wall_time_s": result.wall_time, "out": out}))
    else:
        print(f"{config.env_id}: {result.steps} steps in {result.wall_time:.1f} s, "
              f"eval return {mean:.1f} +- {std:.1f} ({config.eval_episodes} episodes); saved {out}")
    return 0


def _train_seeds(args: argparse.Namespace) -> int:
    from .seeds import SUMMARY_NAME, parse_seeds, train_seeds

    if args.resume is not None:
        return _fail("--seeds resumes each seed from its own checkpoint: drop --resume")
    try:
        seeds = parse_seeds(args.seeds)
        config = config_from_args(args)
    except ValueError as exc:
        return _fail(str(exc))
    if args.workers < 1:
        return _fail("--workers must be >= 1")
    if args.ray is not None:
        try:
            import ray  # noqa: F401
        except ImportError:
            return _fail("--ray needs Ray: pip install '.[cluster]' (or pip install ray)")
        from rabbit_hzd.processes import address_problem

        problem = address_problem(args.ray)
        if problem:
            return _fail(f"--ray {args.ray}: {problem}: start the head there (ray start --head), or give --ray "
                         "without an address for a local Ray")
    from gymnasium.envs.registration import registry

    if config.env_id not in registry and ":" not in config.env_id:
        return _fail(f"unknown environment id {config.env_id!r}")
    why = _env_refusal(config.env_id, config.env_kwargs)
    if why:
        return _fail(why)
    out = Path(args.out or Path("runs") / f"{config.env_id.replace(':', '_').replace('/', '_')}-seeds")
    if out.exists() and not out.is_dir():
        return _fail(f"--out {out} exists and is not a directory")
    if out.is_dir() and not args.force:
        foreign = [p.name for p in out.iterdir() if not (p.name.startswith("seed") and (
            p.is_dir() or p.name == SUMMARY_NAME))]
        if foreign:
            return _fail(f"--out {out} holds other files ({', '.join(foreign[:3])}): another --out, "
                         "or --force")
    walk_eval = 4 if config.env_id == "RabbitIO-v0" else None
    print(f"seeds {seeds} into {out}/seed<S> on "
          + (f"Ray ({args.ray or 'local'})" if args.ray is not None else f"{args.workers} process(es)"),
          file=sys.stderr)
    summary = train_seeds(config, seeds, out, workers=args.workers, use_ray=args.ray is not None,
                          ray_address=args.ray or None, walk_eval=walk_eval)
    if args.json:
        print(json.dumps(summary))
        return 0
    for s, m, st, w, first in zip(summary["seeds"], summary["final_mean_return"],
                                  summary["final_std_return"], summary["wall_s"],
                                  summary["first_success"]):
        line = f"seed {s}: eval return {m:.1f} +- {st:.1f}, {w:.0f} s"
        if summary["walking_evaluation"]:
            line += (f", first 200-step walker at {first['step']} steps ({first['wall_s'] / 60:.1f} min)"
                     if first else ", no 200-step walker")
        print(line)
    if summary["walking_evaluation"]:
        print(f"{summary['success_count']} of {len(seeds)} seeds found a walker")
    print(f"summary {out / SUMMARY_NAME}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    import numpy as np

    from .train import agent_from_checkpoint, evaluate_policy

    if not 1 <= args.episodes <= MAX_EVAL_EPISODES:
        return _fail(f"--episodes {args.episodes}: give a count from 1 to {MAX_EVAL_EPISODES} (each a whole episode)")
    if args.seed is not None and args.seed < 0:
        return _fail(f"--seed must be a non-negative integer, got {args.seed}")
    ckpt, why = _load_checkpoint_or_fail(args.checkpoint)
    if ckpt is None:
        return _fail(why)
    try:
        agent = agent_from_checkpoint(ckpt)
    except (ValueError, KeyError, RuntimeError) as exc:
        return _fail(f"{args.checkpoint}: the networks do not load ({str(exc).splitlines()[0][:120]})")
    from .train import evaluation_env, make_env

    env_id, kwargs = evaluation_env(agent.config, args.env, args.env_kwargs)
    if args.env_kwargs:  # changed keywords: tried for one step first (the constructor may not check them)
        why = _env_refusal(env_id, kwargs)
        if why:
            return _fail(why)
    try:
        env = make_env(env_id, **kwargs)
    except Exception as exc:  # gymnasium raises its own error types for unknown ids
        close = _close_ids(env_id)
        return _fail(f"cannot make {env_id!r}: {str(exc).splitlines()[0][:150]}"
                     + (f" (close ids: {', '.join(close)})" if close else ""))
    obs_dim = env.observation_space.shape[0]
    if obs_dim != agent.obs_dim or env.action_space.shape[0] != agent.action_dim:
        return _fail(f"the checkpoint's networks take {agent.obs_dim} observations and give "
                     f"{agent.action_dim} actions; {env_id} has {obs_dim} and "
                     f"{env.action_space.shape[0]}")
    seed = agent.config.eval_seed if args.seed is None else args.seed
    returns = evaluate_policy(agent.act, env_id, args.episodes, seed, env=env)
    env.close()
    if not np.all(np.isfinite(returns)):
        return _fail(f"{args.checkpoint}: the episodes' returns are not finite ({returns.tolist()[:5]}): the "
                     "environment or the agent gives NaN or inf (check --env-kwargs)")
    res = {"mean_return": float(returns.mean()), "std_return": float(returns.std()),
           "returns": [float(r) for r in returns], "episodes": int(args.episodes),
           "env_id": env_id, "env_kwargs": kwargs, "step": int(ckpt["step"])}
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{res['env_id']} (step {res['step']}): mean return {res['mean_return']:.2f} "
              f"+- {res['std_return']:.2f} over {res['episodes']} episodes")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C: one line, not a traceback (checkpoints are written as they go)
        print("interrupted", file=sys.stderr)
        sys.exit(130)
