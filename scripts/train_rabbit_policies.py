"""Train the RL-enhanced IO controllers for RABBIT with their recipes, and ship the selected ones.

Every run is :func:`rl.recipes.train_recipe` (the recipes are library API: ``rl.recipes.RECIPES``;
``python -m rl train --recipe NAME`` runs the same function): DDPG on ``RabbitIO-v0`` with the
recipe's setting, reward and settings, a walking evaluation every ``eval_every`` steps, and the
selected policy kept as ``DIR/best.pt`` + ``best.json``.  Runs are resumable (a second call
continues from ``DIR/checkpoint.pt``).

    python scripts/train_rabbit_policies.py run scale3 --seed 0 --out runs/rabbit   # runs/rabbit/scale3/seed0
    python scripts/train_rabbit_policies.py ship scale3 runs/rabbit/scale3/seed0
    python scripts/train_rabbit_policies.py all --seeds 0 1 2 --out runs/rabbit   # everything

Ablations derive a variant of a recipe: ``--env '{"action_penalty": 0}' --tag=-nopen`` (JSON
merged into the recipe's env / DDPG settings; the variant's name, and its directory, get the tag).
The layout is the one of ``python -m rl train --recipe NAME --seeds ...``: ``OUT/NAME/seedS``.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _json_object(flag: str, text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SystemExit(f"error: {flag}: not valid JSON ({exc.msg} at character {exc.pos}): {text!r}") from None
    if not isinstance(value, dict):
        raise SystemExit(f"error: {flag} must be a JSON object, got {text!r}")
    return value


def run(setting: str, seed: int, out: Path, steps: int | None = None, env: dict | None = None,
        ddpg: dict | None = None, tag: str = "") -> dict:
    """Train (or resume) one recipe and seed into ``out``; returns the run state. A recipe of
    :data:`rl.recipes.WARM_STARTS` first trains the recipe it starts from (``out/../../PARENT/seedS``)."""
    from rl.recipe_runs import train_recipe
    from rl.recipes import WARM_STARTS, RecipeError, get_recipe

    rec = get_recipe(setting)
    if rec.name in WARM_STARTS and not (ddpg or {}).get("init_from"):
        parent = WARM_STARTS[rec.name]
        parent_out = (out.parent.parent / parent / out.name).resolve()  # one spelling, whatever the cwd or --out
        run(parent, seed, parent_out)  # the parent's own recipe and budget: this run's overrides are its own
        rec = rec.replace(ddpg={"init_from": str(parent_out / "best_agent.pt")})
    if env or ddpg:
        try:
            rec = rec.replace(name=rec.name + (tag or "-variant"), env=env or {}, ddpg=ddpg or {})
            rec.config(seed)  # refuses unknown DDPG fields and bad values, naming them
        except (TypeError, ValueError) as exc:
            raise SystemExit(f"error: --ddpg/--env: {exc}") from None
    command = " ".join(shlex.quote(a) for a in ["python", "scripts/" + Path(sys.argv[0]).name, *sys.argv[1:]])
    try:
        return train_recipe(rec, seed, out, steps=steps, command=command)
    except RecipeError as exc:
        raise SystemExit(f"error: {exc}") from None
    except (TypeError, ValueError) as exc:  # the environment refuses a value of --env
        raise SystemExit(f"error: --env/--ddpg: {str(exc).splitlines()[0]}") from None


def ship(setting: str, run_dir: Path, dest: Path | None = None) -> Path:
    """Copy a run's selected policy into ``rl/policies/<setting>.pt/.json``, checked first.

    The candidate must load safely as a policy (``torch.load(weights_only=True)``), its card must
    be of this setting (gait, scale, torque limit) and its weights must match the card; the pair
    is written through temporary files and renamed, so a failure leaves the shipped pair as it was.
    ``dest`` is the policy directory (default ``rl/policies``).
    """
    from rl.policy import PolicyError, load_policy
    from rl.recipes import get_recipe

    src = run_dir / "best.pt"
    if not src.exists() or not src.with_suffix(".json").exists():
        raise SystemExit(f"error: {run_dir} has no best.pt/best.json (train it with 'run' first)")
    try:
        pol = load_policy(src)
    except PolicyError as exc:
        raise SystemExit(f"error: {src} is not a shippable policy: {exc}") from None
    want = get_recipe(setting).setting
    kw = pol.env_kwargs
    if "plant_family" in want:  # a family recipe: its plants are the family's, the card's text of it
        from rabbit_hzd.plant import parse_plant_family

        if kw.get("plant_family") is None or (parse_plant_family(kw["plant_family"]).text()
                                              != parse_plant_family(want["plant_family"]).text()):
            raise SystemExit(f"error: {src} was trained on plant family {kw.get('plant_family')!r}, not {setting}'s "
                             f"{want['plant_family']!r}: ship it under its own setting")
        kw = dict(kw, scale=want.get("scale"))
    for key in ("gait", "scale"):
        if kw.get(key) != want.get(key):
            raise SystemExit(f"error: {src} was trained with {key} {kw.get(key)!r}, not {setting}'s "
                             f"{want.get(key)!r}: ship it under its own setting")
    env = get_recipe(setting).env
    for key, want_value in (("law", env.law), ("agent_period", env.agent_period), ("base", env.base)):
        if kw.get(key, {"law": "io", "base": "io"}.get(key, 0.01)) != want_value:
            raise SystemExit(f"error: {src} was trained with {key} {kw.get(key)!r}, not {setting}'s {want_value!r}: "
                             "ship it under its own setting")
    lim = kw.get("torque_limit")
    lim = None if lim is None else float(max(lim))
    if lim != want.get("torque_limit"):
        raise SystemExit(f"error: {src} was trained with torque limit {lim!r}, not {setting}'s "
                         f"{want.get('torque_limit')!r}")
    card = dict(pol.card, name=setting)
    from rl.recipes import RECIPES

    default = ROOT / "rl" / "policies" / ("" if setting in RECIPES else "experiments")  # a recipe under study
    dst = (default if dest is None else Path(dest)) / f"{setting}.pt"
    dst.parent.mkdir(parents=True, exist_ok=True)
    pairs = []
    for path, data in ((dst, src.read_bytes()), (dst.with_suffix(".json"),
                                                   (json.dumps(card, indent=2) + "\n").encode())):
        fd, tmp = tempfile.mkstemp(dir=dst.parent, prefix=f".{path.name}.")
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would keep the shipped files from other users
        pairs.append((tmp, path))
    for tmp, path in pairs:
        os.replace(tmp, path)
    print(f"shipped {dst} (step {card['steps']}, walked {card['evaluation']['walked']})")
    return dst


def main(argv=None) -> int:
    from rl.recipes import RECIPES, recipe_names

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="train one recipe and seed (resumable)")
    r.add_argument("setting", choices=recipe_names())
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out", default="runs/rabbit", help="parent of the run directory SETTING-sSEED[TAG]")
    r.add_argument("--steps", type=int, default=None, help="environment-step budget (default: the recipe's)")
    r.add_argument("--ddpg", default="{}", help="JSON merged into the recipe's DDPG settings (ablations)")
    r.add_argument("--env", default="{}", help="JSON merged into the recipe's env kwargs (ablations)")
    r.add_argument("--tag", default="", help="suffix of the run directory and the variant's name")
    s = sub.add_parser("ship", help="copy a run's selected policy into rl/policies/")
    s.add_argument("setting", choices=recipe_names())
    s.add_argument("run_dir")
    a = sub.add_parser("all", help="train every shipped recipe for the given seeds, then ship seed 0's")
    a.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    a.add_argument("--out", default="runs/rabbit")
    args = ap.parse_args(argv)
    if args.cmd == "run":
        if args.steps is not None and args.steps < 1:
            raise SystemExit(f"error: --steps must be a positive integer, got {args.steps}")
        if args.seed < 0:
            raise SystemExit(f"error: --seed must be a non-negative integer, got {args.seed}")
        env = _json_object("--env", args.env)
        ddpg = _json_object("--ddpg", args.ddpg)
        name = args.setting + ((args.tag or "-variant") if (env or ddpg) else "")
        out = Path(args.out) / name / f"seed{args.seed}"
        run(args.setting, args.seed, out, args.steps, env, ddpg, args.tag)
    elif args.cmd == "ship":
        ship(args.setting, Path(args.run_dir))
    else:
        for setting in RECIPES:
            for seed in args.seeds:
                run(setting, seed, Path(args.out) / setting / f"seed{seed}")
            ship(setting, Path(args.out) / setting / f"seed{args.seeds[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
