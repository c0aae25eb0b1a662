"""Command line interface: ``python -m rl train ...`` and ``python -m rl evaluate ...``.

Examples
--------
::

    python -m rl train --env Pendulum-v1 --steps 20000 --seed 0 --out runs/pendulum
    python -m rl evaluate runs/pendulum/checkpoint.pt --episodes 10 [--json]
    python -m rl train --env RabbitIO-v0 --env-kwargs '{"scale": 3.0}' --steps 50000 --out runs/s3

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
import sys
import typing
from typing import Any, Sequence

__all__ = ["build_parser", "config_from_args", "main"]

_SHORT_NAMES = {"env_id": "--env", "total_steps": "--steps"}


def _add_config_flags(parser: argparse.ArgumentParser) -> None:
    from .ddpg import DDPGConfig, config_field_docs

    docs = config_field_docs()
    hints = typing.get_type_hints(DDPGConfig)
    for f in dataclasses.fields(DDPGConfig):
        flag = _SHORT_NAMES.get(f.name, "--" + f.name.replace("_", "-"))
        help_text = f"{docs.get(f.name, '')} (default: {f.default!r})"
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
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc.msg} at character {exc.pos}): {text!r}")
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object like '{{\"scale\": 3.0}}', got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """Return the ``python -m rl`` argument parser."""
    parser = argparse.ArgumentParser(prog="python -m rl", description="Hand-written PyTorch DDPG.")
    sub = parser.add_subparsers(dest="command", required=True)
    p_train = sub.add_parser("train", help="train DDPG and write a run directory")
    p_train.add_argument("--out", default=None, help="run directory (CSVs, checkpoint.pt, summary.json)")
    p_train.add_argument("--resume", default=None, help="checkpoint to continue from")
    p_train.add_argument("--json", action="store_true", help="print the final summary as JSON")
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
    return parser


def config_from_args(args: argparse.Namespace) -> Any:
    """Build a :class:`rl.ddpg.DDPGConfig` from parsed ``train`` arguments."""
    from .ddpg import DDPGConfig

    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(DDPGConfig)
              if getattr(args, f.name, None) is not None}
    return DDPGConfig(**values)


_RUN_FIELDS = ("total_steps", "progress", "eval_every", "eval_episodes", "log_every",
               "checkpoint_every", "torch_threads")


def _resume_config(args: argparse.Namespace) -> Any:
    """Checkpoint config with only the explicitly given run-setting flags applied."""
    from .ddpg import DDPGConfig
    from .train import load_checkpoint

    saved = DDPGConfig.from_dict(load_checkpoint(args.resume)["config"])
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(DDPGConfig)
             if getattr(args, f.name, None) is not None}
    ignored = sorted(k for k, v in given.items() if k not in _RUN_FIELDS and v != getattr(saved, k))
    if ignored:
        print(f"warning: --resume keeps the checkpoint's {', '.join(ignored)}", file=sys.stderr)
    return dataclasses.replace(saved, **{k: v for k, v in given.items() if k in _RUN_FIELDS})


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m rl``; returns the process exit code."""
    args = build_parser().parse_args(argv)
    if args.command == "train":
        from .train import train

        try:
            if args.resume is not None:
                config = _resume_config(args)
            else:
                config = config_from_args(args)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        result = train(config, out_dir=args.out, resume=args.resume)
        mean, std = result.final_eval if result.final_eval else (float("nan"), float("nan"))
        if args.json:
            print(json.dumps({"mean_return": mean, "std_return": std, "steps": result.steps,
                              "wall_time_s": result.wall_time, "out": args.out}))
        else:
            print(f"{config.env_id}: {result.steps} steps in {result.wall_time:.1f} s, "
                  f"eval return {mean:.1f} +- {std:.1f} ({config.eval_episodes} episodes)")
        return 0
    from .train import evaluate_checkpoint

    if args.episodes <= 0:
        print("error: --episodes must be positive", file=sys.stderr)
        return 2
    res = evaluate_checkpoint(args.checkpoint, episodes=args.episodes, seed=args.seed, env_id=args.env,
                              env_kwargs=args.env_kwargs)
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{res['env_id']} (step {res['step']}): mean return {res['mean_return']:.2f} "
              f"+- {res['std_return']:.2f} over {res['episodes']} episodes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
