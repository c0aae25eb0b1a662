"""Train the RL-enhanced IO controllers for RABBIT and (optionally) ship the best ones.

Each run trains DDPG (:func:`rl.train.train`) on ``RabbitIO-v0`` for one setting and
seed and, every ``--eval-every`` environment steps, evaluates the deterministic
policy *by walking*: from the gait's x+ and from ``--perturbed`` perturbed starts
(``init_noise`` of the env), each up to 200 steps (first 20; 200 only once 20
are walked).  Checkpoint selection uses that walking score, not the training
return: one-step episodes solved in training do not carry over to walking, and
walkers appear and vanish as training goes on.  The best policy so far is kept
in ``DIR/best.pt`` (+ ``best.json`` card); the run stops at the first evaluation
that walks 200 steps from every start (success), or at ``--steps``.

Runs are resumable: ``DIR/checkpoint.pt`` is written every evaluation and a
second call with the same arguments continues from it (``DIR/evals.jsonl`` holds
the walking evaluations; wall time is accumulated across sessions).

    python scripts/train_rabbit_policies.py run scale1.5 --seed 0 --out runs/rabbit
    python scripts/train_rabbit_policies.py ship scale1.5 runs/rabbit/scale1.5-s0
    python scripts/train_rabbit_policies.py all --seeds 0 1 2 --out runs/rabbit   # everything

Settings (``SETTINGS``): ``scale1.5`` and ``scale3`` (plant masses/inertias x1.5 / x3,
no saturation in training) and ``sat45`` (nominal plant, 45 N m limit in training),
all on the ``rl_trajectory1`` gait with epsilon 0.1; scale3 and sat45 with the reward's
contact terms (the shipped ones were trained with the same values passed as ``--env``).
"""
from __future__ import annotations

import argparse
import json
import shlex
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

GAIT = "rl_trajectory1"
SETTINGS = {
    "scale1.5": {"gait": GAIT, "scale": 1.5},
    "scale3": {"gait": GAIT, "scale": 3.0, "contact_weight": 1.0},
    "sat45": {"gait": GAIT, "scale": 1.0, "torque_limit": 45.0, "contact_weight": 1.0},
}
"""Environment keyword arguments of each shipped policy (scale 3 and the saturation policy add
the reward's contact terms; ``--env '{"contact_weight": 0}'`` is the paper's reward)."""

DDPG = {"batch_size": 64, "learning_starts": 1000, "warmup_random": False, "actor_zero_init": True,
        "normalize_obs": True, "noise_sigma": 0.1, "gamma": 0.9, "actor_lr": 1e-4,
        "critic_lr": 1e-3, "tau": 0.005}
"""DDPG settings (the rest are DDPGConfig's defaults); see docs/rl_results.md for the ablation."""

from rl.walk_eval import PERTURB_EVAL, WALK_STEPS, walk_score  # noqa: E402,F401  (the library's)


def run_curriculum(setting: str, seed: int, out: Path, steps: int, eval_every: int,
                   n_perturbed: int, stages: list[float], extra: dict | None = None,
                   polish: int = 0, env_extra: dict | None = None) -> dict:
    """Train through plant scales ``stages`` (each until its first 200-step walker), then ``setting``.

    Each stage starts from the previous stage's best networks (``init_from``); the
    action box follows the stage's own scale, so the exact correction is the same
    action at every stage (it is linear in s - 1, and so is the box).  The reported
    wall time of the final stage includes the earlier stages'.
    """
    init, wall = (extra or {}).get("init_from", ""), 0.0
    for k, scale in enumerate(stages):
        sub = out / f"stage{k}-scale{scale:g}"
        kw = dict(SETTINGS[setting], **(env_extra or {}), scale=float(scale))
        st = run(setting, seed, sub, steps, eval_every, n_perturbed,
                 dict(extra or {}, init_from=init), env_kwargs=kw, wall_offset=wall)
        if st.get("first_success") is None:
            print(f"curriculum stage scale {scale:g} found no walker within {steps} steps: stop")
            return st
        init, wall = str(sub / "best_agent.pt"), st["first_success"]["wall_s"]
    return run(setting, seed, out, steps, eval_every, n_perturbed, dict(extra or {}, init_from=init),
               polish=polish, wall_offset=wall, env_kwargs=dict(SETTINGS[setting], **(env_extra or {})))


def run(setting: str, seed: int, out: Path, steps: int, eval_every: int, n_perturbed: int,
        extra: dict | None = None, polish: int = 0, env_kwargs: dict | None = None,
        wall_offset: float = 0.0) -> dict:
    """Train (or resume) one setting and seed; returns the run summary.

    Training stops ``polish`` environment steps after the first evaluation that walks
    200 steps from every start (0: at it); the best checkpoint is kept throughout.
    ``env_kwargs`` replaces the setting's (curriculum stages); ``wall_offset`` is added
    to the reported wall time (time spent in earlier stages).
    """
    from rl.ddpg import DDPGConfig
    from rl.policy import save_policy
    from rl.rabbit_env import RabbitIOEnv
    from rl.train import save_checkpoint, train

    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = dict(SETTINGS[setting]) if env_kwargs is None else dict(env_kwargs)
    ddpg = dict(DDPG, **(extra or {}))
    cfg = DDPGConfig(env_id="RabbitIO-v0", env_kwargs=env_kwargs, total_steps=steps, seed=seed,
                     eval_every=eval_every, eval_episodes=3, checkpoint_every=eval_every,
                     progress=False, log_every=eval_every, **ddpg)
    state_path = out / "state.json"
    state = json.loads(state_path.read_text()) if state_path.exists() else {
        "setting": setting, "seed": seed, "wall_before": float(wall_offset), "best": None,
        "first_success": None,
        "ddpg": ddpg, "env_kwargs": env_kwargs}
    ckpt = out / "checkpoint.pt"
    resume = ckpt if ckpt.exists() else None
    first = state.get("first_success")
    if first is not None and state.get("last_eval_step", 0) >= first["step"] + polish:
        print(f"{out}: done (first 200-step walker at step {first['step']})")
        return state
    # the checkpoint is the one of the last evaluation: the wall time after it is lost work
    state["wall_before"] = state.get("wall_now", state["wall_before"])
    resolved = RabbitIOEnv(**env_kwargs).resolved_kwargs()  # what training stores (deterministic)
    t_start = time.perf_counter()
    command = " ".join(shlex.quote(a) for a in [Path(sys.argv[0]).name if sys.argv else "", *sys.argv[1:]])

    seen: set[int] = set()  # steps evaluated by this process (a resume re-reaches older ones)

    def on_eval(step: int, agent) -> bool:
        if step in seen:  # train's final call after an early stop, at the same step
            return True
        seen.add(step)
        state["last_eval_step"] = step
        wall = state["wall_before"] + time.perf_counter() - t_start
        score = walk_score(agent.act, resolved, n_perturbed)
        rec = {"step": step, "wall_s": wall, **score}
        with open(out / "evals.jsonl", "a") as fh:
            fh.write(json.dumps(rec) + "\n")
        print(f"{setting} s{seed} step {step:7d} {wall:7.1f} s: walked {score['walked']} "
              f"{score['reasons'][0]} rms_y {score['rms_y']:.3f} peak {score['peak_torque']:.0f}",
              flush=True)
        best = state["best"]
        # more steps walked wins; among full walkers, the smaller tracking error from x+
        if best is None or (score["total"], -score["rms_y"]) > (best["total"], -best["rms_y"]):
            card = {"env_id": "RabbitIO-v0", "env_kwargs": resolved,
                    "hidden": list(agent.config.actor_hidden), "steps": step, "seed": seed,
                    "wall_time_s": wall, "command": f"python scripts/{command}", "ddpg": ddpg,
                    "evaluation": {"walked": score["walked"], "reasons": score["reasons"],
                                   "perturbation": list(PERTURB_EVAL), "max_steps": WALK_STEPS}}
            save_policy(out / "best", agent, card)
            save_checkpoint(out / "best_agent.pt", agent, step)  # networks only: a fine-tuning start
            state["best"] = {"step": step, "wall_s": wall, "total": score["total"],
                             "walked": score["walked"], "rms_y": score["rms_y"],
                             "peak_torque": score["peak_torque"]}
        if score["success"] and state["first_success"] is None:
            state["first_success"] = {"step": step, "wall_s": wall}
        state["wall_now"] = wall
        state_path.write_text(json.dumps(state, indent=2))
        first = state["first_success"]
        return first is not None and step >= first["step"] + polish

    train(cfg, out_dir=out, resume=resume, on_eval=on_eval)
    state["wall_before"] = state.get("wall_now", state["wall_before"])
    state_path.write_text(json.dumps(state, indent=2))
    return state


def ship(setting: str, run_dir: Path) -> Path:
    """Copy a run's best policy into rl/policies/<setting>.pt/.json."""
    src = run_dir / "best.pt"
    if not src.exists():
        raise SystemExit(f"{run_dir} has no best.pt")
    dst = ROOT / "rl" / "policies" / f"{setting}.pt"
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)
    card = json.loads((run_dir / "best.json").read_text())
    card["name"] = setting
    dst.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    print(f"shipped {dst} (walked {card['evaluation']['walked']})")
    return dst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="train one setting and seed (resumable)")
    r.add_argument("setting", choices=sorted(SETTINGS))
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out", default="runs/rabbit")
    r.add_argument("--steps", type=int, default=300_000, help="environment-step budget")
    r.add_argument("--eval-every", type=int, default=5000)
    r.add_argument("--perturbed", type=int, default=4, help="perturbed starts in the walking eval")
    r.add_argument("--ddpg", default="{}", help="JSON overrides of the DDPG settings (ablations)")
    r.add_argument("--tag", default="", help="suffix of the run directory (ablations)")
    r.add_argument("--env", default="{}", help="JSON overrides of the setting's env kwargs (ablations)")
    r.add_argument("--polish", type=int, default=0,
                   help="keep training this many steps after the first 200-step walker")
    r.add_argument("--curriculum", type=float, nargs="*", default=None, metavar="SCALE",
                   help="train through these plant scales first (each until its first walker)")
    s = sub.add_parser("ship", help="copy a run's best policy into rl/policies/")
    s.add_argument("setting", choices=sorted(SETTINGS))
    s.add_argument("run_dir")
    a = sub.add_parser("all", help="train every setting for the given seeds, then ship seed 0's")
    a.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    a.add_argument("--out", default="runs/rabbit")
    a.add_argument("--steps", type=int, default=300_000)
    a.add_argument("--polish", type=int, default=50_000)
    args = ap.parse_args(argv)
    if args.cmd == "run":
        out = Path(args.out) / f"{args.setting}-s{args.seed}{args.tag}"
        env_extra = json.loads(args.env)
        if args.curriculum:
            run_curriculum(args.setting, args.seed, out, args.steps, args.eval_every, args.perturbed,
                           args.curriculum, json.loads(args.ddpg), polish=args.polish,
                           env_extra=env_extra)
        else:
            run(args.setting, args.seed, out, args.steps, args.eval_every, args.perturbed,
                json.loads(args.ddpg), polish=args.polish,
                env_kwargs=dict(SETTINGS[args.setting], **env_extra))
    elif args.cmd == "ship":
        ship(args.setting, Path(args.run_dir))
    else:
        for setting in SETTINGS:
            for seed in args.seeds:
                run(setting, seed, Path(args.out) / f"{setting}-s{seed}", args.steps, 5000, 4,
                    polish=args.polish)
            ship(setting, Path(args.out) / f"{setting}-s{args.seeds[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
