"""The ablation of the shipped training recipes: each change from the paper taken out, one at a time.

For every row, :func:`rl.recipes.train_recipe` trains a variant of a shipped recipe (the recipe
with one change undone, or a legacy recipe at the same budget) for the given seeds, and the
selected policy of each seed is measured on its setting: the first walking evaluation, the
first one whose 20-step measures meet issue 19's goals, and the selected policy's measures
(:func:`rl.quality.core_measures`), whether it walks 50 steps at the paper's test-time torque
limit, and 200 steps on the untrained trajectory 2.  Writes ``docs/rl_ablation.json``
(``scripts/rl_experiments.py`` renders it into ``docs/rl_results.md``).

    python scripts/rl_ablation.py --out runs/ablation --seeds 0 1 --workers 2
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rabbit_hzd.files import write_text
from rabbit_lab.experiments import command_line

# (row name, base recipe, env changes, DDPG changes, what the row undoes)
VARIANTS = (
    ("scale3 with the paper's output metric", "scale3", {"loss_metric": "output"}, {},
     "the loss in torque units"),
    ("scale3 with the clipped linear loss", "scale3", {"loss_transform": "clip"}, {},
     "the log-scaled loss"),
    ("scale3 without the alpha penalty", "scale3", {"action_penalty": 0.0}, {},
     "the penalty on the alpha components"),
    ("scale3 with one-step episodes", "scale3", {"episode": "step"}, {},
     "episodes of up to 10 steps"),
    ("scale3 with the environment's start noise", "scale3", {"init_noise": [0.01, 0.05]}, {},
     "the wider start-state distribution"),
    ("scale3 with discount 0.9, alive bonus and fall penalty", "scale3",
     {"alive_bonus": 1.0, "fall_penalty": 20.0}, {"gamma": 0.9}, "the one-period bandit"),
    ("scale3-v1 (the recipe shipped before)", "scale3-v1", {}, {}, "every change of issue 19"),
    ("sat45 as a one-period bandit (the mismatch recipes' reward)", "sat45",
     {"alive_bonus": 0.0, "fall_penalty": 0.0, "contact_weight": 0.0, "loss_transform": "log",
      "init_noise": [0.03, 0.15]}, {"gamma": 0.0}, "discount, alive/fall and contact terms"),
    ("scale1.5 with the paper's output metric", "scale1.5", {"loss_metric": "output"}, {},
     "the loss in torque units"),
)

TEST_LIMIT = {1.5: 105.0, 3.0: 155.0, 1.0: 45.0}


def variant(row: tuple, budget: int | None):
    from rl.recipes import get_recipe

    name, base, env, ddpg, _ = row
    rec = get_recipe(base)
    slug = base + "".join(f"-{k}={v}" for k, v in {**env, **ddpg}.items()).replace(" ", "")
    rec = rec.replace(name=slug, env=env, ddpg=ddpg, stop_after_walker=None)
    if budget is not None:
        rec = rec.replace(steps=budget)
    elif base.endswith("-v1"):
        rec = rec.replace(steps=get_recipe(base.replace("-v1", "")).steps)  # the same budget
    return rec


def measure_run(run: Path) -> dict:
    """The selected policy of a run directory, measured (see the module docstring)."""
    from rl.policy import load_policy
    from rl.quality import core_measures, rollout

    state = json.loads((run / "state.json").read_text())
    out = {"seed": state["seed"], "steps": state.get("steps"), "wall_s": state["wall_s"],
           "first_walker": state.get("first_walker"), "first_core_goals": state.get("first_core_goals"),
           "selected": state.get("best")}
    if not (run / "best.pt").exists():
        return out
    pol = load_policy(run / "best.pt")
    kw = pol.env_kwargs
    hold = lambda x: pol.hold(0.0, x)  # noqa: E731
    cm = core_measures(hold, pol.act, kw)
    out["measures"] = {k: cm[k] for k in ("loss_ratio_exact", "saturated_fraction",
                                          "mean_torque_ratio_oracle", "peak_torque_ratio_oracle",
                                          "added_torque_rel_error", "core_goals_met")}
    out["walk20"] = cm["walk"]["steps"]
    s = float(kw["scale"])
    common = dict(epsilon=pol.epsilon, agent_period=pol.agent_period, hold=hold, action=pol.act,
                  record=False, base=pol.base, law=kw.get("law", "io"))
    out["walks_50_at_test_limit"] = rollout(kw["gait"], s, steps=50, torque_limit=TEST_LIMIT[s],
                                            **common).steps
    out["trajectory2_steps"] = rollout("rl_trajectory2", s, steps=200, torque_limit=kw.get("torque_limit"),
                                       **common).steps
    return out


def _train(rec_dict: dict, seed: int, out: str) -> str:
    import torch

    from rl.recipe_runs import train_recipe
    from rl.recipes import Recipe

    torch.set_num_threads(1)
    train_recipe(Recipe.from_dict(rec_dict), seed, out, log=None)
    return out


@command_line
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/ablation")
    ap.add_argument("--docs", default="docs", help="the results directory (default: ./docs; the scripts/ wrapper "
                                                   "passes the repository's)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--steps", type=int, default=None, help="budget of every row (default: the recipe's)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--rows", type=int, nargs="*", default=None, help="row indices (default: all)")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    if args.json is None:
        args.json = str(docs / "rl_ablation.json")
    rows = [VARIANTS[i] for i in (args.rows if args.rows is not None else range(len(VARIANTS)))]
    jobs = []
    for row in rows:
        rec = variant(row, args.steps)
        for seed in args.seeds:
            jobs.append((rec.to_dict(), seed, str(Path(args.out) / rec.name / f"seed{seed}")))
    if args.workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        from rabbit_hzd.processes import die_with_parent

        with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn"),
                                 initializer=die_with_parent) as pool:  # workers end with this process
            list(pool.map(_train, *zip(*jobs)))
    else:
        for j in jobs:
            _train(*j)
    result = []
    for row in rows:
        rec = variant(row, args.steps)
        result.append({"row": row[0], "base": row[1], "undoes": row[4], "recipe": rec.to_dict(),
                       "seeds": [measure_run(Path(args.out) / rec.name / f"seed{s}") for s in args.seeds]})
        print(row[0], [(r["first_walker"], r.get("measures", {}).get("core_goals_met")) for r in result[-1]["seeds"]],
              flush=True)
    write_text(args.json, json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
