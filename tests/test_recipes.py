"""rl.recipes: the training recipes as library API, one training loop for every front end."""
import dataclasses
import json
from pathlib import Path

import pytest

from rl.policy import load_policy, shipped_policies
from rl.recipe_runs import train_recipe
from rl.recipes import LEGACY, RECIPES, Recipe, RecipeError, get_recipe
from rl.selection import selection_key

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


def _tiny(name="scale3"):
    return get_recipe(name).replace(steps=300, eval_every=150,
                                    ddpg={"learning_starts": 100, "batch_size": 32})


def test_recipes_are_frozen_and_complete():
    assert set(RECIPES) == {"scale1.5", "scale3", "sat45"}
    for rec in list(RECIPES.values()) + list(LEGACY.values()):
        cfg = rec.config(seed=2)
        assert cfg.env_id == "RabbitIO-v0" and cfg.seed == 2 and cfg.total_steps == rec.steps
        assert cfg.warmup_random is False  # random warm-up makes RABBIT fall at once
        assert Recipe.from_dict(rec.to_dict()) == rec
        with pytest.raises(dataclasses.FrozenInstanceError):
            rec.steps = 1  # frozen
    for rec in RECIPES.values():
        assert rec.changes and all(isinstance(c, str) and c for c in rec.changes)
    with pytest.raises(RecipeError, match="unknown recipe"):
        get_recipe("scale2")
    with pytest.raises(RecipeError, match="steps"):
        Recipe(name="x", steps=0)


def test_shipped_policies_name_their_recipe():
    """Each shipped card records the recipe that made it, and the setting matches."""
    assert set(shipped_policies()) == set(RECIPES)
    for name in shipped_policies():
        card = load_policy(name).card
        rec = Recipe.from_dict(card["recipe"])
        assert rec == RECIPES[name]
        kw = card["env_kwargs"]
        for key, value in rec.env_kwargs().items():
            if key == "torque_limit" and value is not None:
                assert kw[key] == [value] * 4
            else:
                assert kw[key] == value, key
        assert card["command"].startswith(("python -m rl train --recipe", "python scripts/train_rabbit_policies.py"))


def test_selection_prefers_walkers_then_the_smallest_loss():
    walker = {"success": True, "total": 1000, "loss": 5.0}
    better = {"success": True, "total": 1000, "loss": 2.0}
    faller = {"success": False, "total": 900, "loss": 0.1}
    assert selection_key(better) > selection_key(walker) > selection_key(faller)
    assert selection_key({"success": False, "total": 901, "loss": None}) > selection_key(faller)


def test_selection_ranks_by_the_measures_the_goals_are_stated_in():
    """Issue 27: scale3 seed 7's selected checkpoint had the smaller training (torque-metric) loss but missed
    the loss goal in the paper's metric that another met; goals met, then the output-metric ratio, decide."""
    def ev(loss, met, ratio):
        return {"success": True, "total": 1000, "loss": loss,
                "measures": {"core_goals_met": met, "loss_ratio_exact": ratio}}

    low_training_loss_missing_a_goal = ev(2.9, False, 1.13)
    meets_the_goals = ev(5.0, True, 0.60)
    meets_them_better = ev(7.0, True, 0.45)
    assert (selection_key(meets_them_better) > selection_key(meets_the_goals)
            > selection_key(low_training_loss_missing_a_goal))
    no_exact = [ev(48.3, True, None), ev(63.6, True, None)]  # without mismatch: the training loss decides
    assert selection_key(no_exact[0]) > selection_key(no_exact[1])
    assert selection_key(ev(9.0, True, 0.9)) > selection_key(ev(1.0, True, None))  # a missing ratio ranks last
    # a model for the CLF-QP (issue 28) ranks by its tracking against the clf-qp-oracle's, not the IO loss ratio
    tracks = {"success": True, "total": 1000, "loss": 9.0,
              "measures": {"core_goals_met": True, "loss_ratio_exact": 88.0, "rms_y_ratio_oracle": 1.1}}
    lower_loss = {"success": True, "total": 1000, "loss": 1.0,
                  "measures": {"core_goals_met": True, "loss_ratio_exact": 2.0, "rms_y_ratio_oracle": 1.4}}
    assert selection_key(tracks) > selection_key(lower_loss)


def test_the_shipped_runs_select_the_same_checkpoint_under_the_goal_measures():
    """The new ranking applied to the shipped seeds' own evaluations picks the checkpoint that was shipped (the
    three recipes, and the experiment policies whose runs docs/rl_runs keeps)."""
    runs = {name: ROOT / "docs" / "rl_runs" / name / "seed0" for name in RECIPES}
    runs.update({"scale8": ROOT / "docs" / "rl_runs" / "curriculum" / "scale8" / "seed0"})
    runs.update({name: ROOT / "docs" / "rl_runs" / "family" / name / "seed0"
                 for name in ("family-adaptive-damping", "family-adaptive-inertial-s2-obs", "family-box100", "family")})
    for name, run in runs.items():
        evals = [json.loads(x) for x in (run / "evals.jsonl").read_text().splitlines() if x.strip()]
        best = max(evals, key=selection_key)
        assert best["step"] == load_policy(name).card["steps"], name


def test_the_family_runs_select_on_the_plants_the_oracle_walks():
    """Recipe ``family``'s runs (docs/rl_runs/family/family): the ranking picks, from each seed's own evaluations,
    the checkpoint the run selected (seed 0's is the shipped policy), a walker of every validation start the
    oracle walks that meets the validation goals; the start the oracle falls on is not asked of it."""
    from rl.selection import FAMILY_GOALS, family_walk_score, goals_met_count

    runs = sorted((ROOT / "docs" / "rl_runs" / "family" / "family").glob("seed*"))
    assert len(runs) == 3
    for run in runs:
        evals = [json.loads(x) for x in (run / "evals.jsonl").read_text().splitlines() if x.strip()]
        best = max(evals, key=selection_key)
        assert best["step"] == json.loads((run / "state.json").read_text())["best"]["step"]
        assert best["success"] and not best["success_all_starts"] and best["oracle_walked"][1] == 0
        assert family_walk_score({"walked": best["walked"], "success": False}, best["oracle_walked"])["success"]
        m = best["measures"]
        assert m["core_goals_met"] and goals_met_count(m) == 3 and m["oracle_plants"] == 3
        assert m["loss_ratio_exact"] <= FAMILY_GOALS["loss_ratio_exact"]
    assert max((json.loads(x) for x in (runs[0] / "evals.jsonl").read_text().splitlines()),
               key=selection_key)["step"] == load_policy("family").card["steps"]


def test_a_walker_meeting_more_goals_ranks_first():
    """Issue 27: no selected checkpoint misses a goal another walker met. Among walkers that miss some goals,
    the count of goals met ranks before the loss (here the lower loss misses the peak and the saturation)."""
    from rl.selection import goals_met_count

    fam = {"oracle_plants": 3, "core_goals_met": False}
    a = {"step": 1, "success": True, "loss": 1.0,
         "measures": dict(fam, loss_ratio_exact=1.5, peak_torque_ratio_oracle_max=1.3, saturated_fraction=0.2)}
    b = {"step": 2, "success": True, "loss": 2.0,
         "measures": dict(fam, loss_ratio_exact=1.6, peak_torque_ratio_oracle_max=1.3, saturated_fraction=0.05)}
    assert goals_met_count(a["measures"]) == 1 and goals_met_count(b["measures"]) == 2
    assert max([a, b], key=selection_key)["step"] == 2
    io = {"loss_ratio_exact": 0.9, "saturated_fraction": 0.0, "mean_torque_ratio_oracle": 1.0,
          "peak_torque_ratio_oracle": 1.2, "added_torque_rel_error": None, "core_goals_met": False}
    assert goals_met_count(io) == 4  # the peak missed; du's error without a value counts as met
    assert goals_met_count({"rms_y_ratio_oracle": 1.4, "loss_ratio_exact": 9.0}) == 1


def test_train_recipe_resumes_without_duplicates_and_refuses_another_run(tmp_path):
    rec = _tiny()
    out = tmp_path / "run"
    st = train_recipe(rec, 0, out, log=None)
    assert st["done"] and st["steps"] == 300 and st["last_eval_step"] == 300
    lines = (out / "evals.jsonl").read_text().splitlines()
    assert [json.loads(line)["step"] for line in lines] == [150, 300]
    # an IO-law run ranks by its loss ratio: the QP's tracking measure is not recorded for it
    assert all("rms_y_ratio_oracle" not in json.loads(line)["measures"] for line in lines)
    card = json.loads((out / "best.json").read_text())
    assert card["recipe"] == rec.to_dict() and card["env_kwargs"]["scale"] == 3.0
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = set()  # the walking evaluations and the quality measures, as scalars beside the losses
    for events in (out / "tb").glob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events))
        acc.Reload()
        tags |= set(acc.Tags()["scalars"])
    assert {"walk/total_steps", "walk20/loss", "quality/peak_torque_ratio_oracle", "train/critic_loss"} <= tags
    load_policy(out / "best.pt")  # a shippable pair
    wall = st["wall_s"]
    again = train_recipe(rec, 0, out, log=None)  # nothing to do: no new evaluation, no wall time
    assert (out / "evals.jsonl").read_text().splitlines() == lines and again["wall_s"] == wall
    more = train_recipe(rec, 0, out, steps=450, log=None)  # a larger budget continues
    assert more["steps"] == 450
    assert [json.loads(x)["step"] for x in (out / "evals.jsonl").read_text().splitlines()] == [150, 300, 450]
    with pytest.raises(RecipeError, match="seed"):
        train_recipe(rec, 1, out, log=None)
    with pytest.raises(RecipeError, match="recipe"):
        train_recipe(_tiny("scale1.5"), 0, out, log=None)


def test_cli_rabbit_without_recipe_is_refused_with_the_flag_to_pass(tmp_path):
    r = run_cli("rl", "train", "--env", "RabbitIO-v0", "--steps", "10", "--out", str(tmp_path / "x"), cwd=ROOT)
    assert r.returncode == 2 and "--recipe" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()
    r = run_cli("rl", "train", "--recipe", "scale3", "--actor-lr", "0.1", "--out", str(tmp_path / "y"), cwd=ROOT)
    assert r.returncode == 2 and "--actor-lr" in r.stderr
    r = run_cli("rl", "train", "--recipe", "nosuch", cwd=ROOT)
    assert r.returncode == 2 and "unknown recipe" in r.stderr


def test_cli_recipe_seeds_go_through_the_same_loop(tmp_path):
    out = tmp_path / "seeds"
    r = run_cli("rl", "train", "--recipe", "sat45", "--steps", "200", "--seeds", "0-1", "--workers", "1",
                "--out", str(out), "--json", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["recipe"] == "sat45" and summary["seeds"] == [0, 1] and summary["steps"] == [200, 200]
    for s in (0, 1):
        state = json.loads((out / f"seed{s}" / "state.json").read_text())
        assert state["recipe"]["name"] == "sat45" and state["seed"] == s
        assert (out / f"seed{s}" / "best.pt").exists()
    assert json.loads((out / "seeds_summary.json").read_text()) == summary


def test_an_early_stop_evaluates_once_and_stays_stopped(tmp_path, monkeypatch):
    """stop_after_walker=0: training stops at the first walking evaluation, which is logged once,
    and a second call on the directory trains no further."""
    import rl.walk_eval

    def walker(act, kw, n, max_steps=200):
        return {"walked": [200] * (n + 1), "reasons": ["walking"] * (n + 1), "total": 200 * (n + 1),
                "success": True, "rms_y": 0.01, "peak_torque": 50.0}

    monkeypatch.setattr(rl.walk_eval, "walk_score", walker)
    rec = _tiny().replace(stop_after_walker=0, steps=600)
    out = tmp_path / "run"
    st = train_recipe(rec, 0, out, log=None)
    assert st["stopped_early"] and st["first_walker"]["step"] == 150 and st["steps"] == 150
    assert [json.loads(x)["step"] for x in (out / "evals.jsonl").read_text().splitlines()] == [150]
    again = train_recipe(rec, 0, out, log=None)
    assert again["steps"] == 150
    assert len((out / "evals.jsonl").read_text().splitlines()) == 1


def test_a_plain_training_run_is_not_resumed_as_a_recipe(tmp_path):
    (tmp_path / "summary.json").write_text("{}")
    with pytest.raises(RecipeError, match="not a recipe"):
        train_recipe(_tiny(), 0, tmp_path, log=None)


def test_a_recipe_run_is_reproducible(tmp_path):
    """The same recipe and seed give the same selected policy, bit for bit (the shipped cards'
    commands rely on it)."""
    import torch

    rec = _tiny().replace(steps=200, eval_every=200)
    a = train_recipe(rec, 3, tmp_path / "a", log=None)
    b = train_recipe(rec, 3, tmp_path / "b", log=None)
    assert a["best"]["step"] == b["best"]["step"] == 200
    ta = torch.load(tmp_path / "a" / "best.pt", weights_only=True)
    tb = torch.load(tmp_path / "b" / "best.pt", weights_only=True)
    assert ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta)


def test_a_recipe_is_one_typed_dataclass_whose_stored_forms_agree(tmp_path):
    """The environment and the learner are typed configs; variants derive with replace (a dict merges,
    unknown names refused); the form the shipped cards hold and to_dict's read back to the same recipe,
    and a run directory written in the older form is still this recipe's."""
    import dataclasses

    from rl.ddpg_config import DDPGConfig
    from rl.env_config import EnvConfig
    from rl.recipe_runs import check_run_dir
    from rl.recipes import LEARNER, METHOD_ENV

    rec = RECIPES["scale3"]
    assert isinstance(rec.env, EnvConfig) and isinstance(rec.ddpg, DDPGConfig)
    assert rec.env.scale == 3.0 and rec.ddpg.gamma == 0.0 and rec.ddpg == LEARNER
    assert Recipe(name="scale3", env=dataclasses.replace(METHOD_ENV, scale=3.0), steps=40_000) == rec
    var = rec.replace(env={"action_penalty": 0.0}, ddpg={"gamma": 0.5})
    assert var.env == dataclasses.replace(rec.env, action_penalty=0.0) and var.ddpg.gamma == 0.5
    assert var.ddpg.batch_size == rec.ddpg.batch_size and var != rec
    with pytest.raises(RecipeError, match="nosuch"):
        rec.replace(env={"nosuch": 1})
    with pytest.raises(RecipeError, match="nosuch"):
        rec.replace(ddpg={"nosuch": 1})
    with pytest.raises(RecipeError, match="EnvConfig"):
        Recipe(name="x", env={"scale": 2.0})
    with pytest.raises(RecipeError, match="total_steps"):
        Recipe(name="x", ddpg=dataclasses.replace(LEARNER, total_steps=5))
    with pytest.raises(RecipeError, match="JSON value"):
        Recipe(name="x", env=dataclasses.replace(METHOD_ENV, gait=object()))
    stored = rec.to_dict()
    assert set(stored["env"]) == {f.name for f in dataclasses.fields(EnvConfig)}
    assert json.loads(json.dumps(stored)) == stored
    later = {**stored, "env": {k: v for k, v in stored["env"].items() if k != "loss_floor"}}  # a field added later
    assert Recipe.from_dict(later) == rec  # ... takes its default, as the environment then behaved
    with pytest.raises(RecipeError, match="nosuch"):
        Recipe.from_dict({**stored, "env": {**stored["env"], "nosuch": 1}})
    legacy = load_policy("scale3").card["recipe"]
    assert "setting" in legacy and Recipe.from_dict(legacy) == rec
    run = tmp_path / "old"
    run.mkdir()
    (run / "state.json").write_text(json.dumps({"recipe": dict(legacy, steps=10), "seed": 0}))
    assert check_run_dir(rec, 0, run)["seed"] == 0
    (run / "state.json").write_text(json.dumps({"recipe": var.to_dict() | {"name": "scale3"}, "seed": 0}))
    with pytest.raises(RecipeError, match="earlier version"):
        check_run_dir(rec, 0, run)
    # a warm start is the same run however its path is spelled (a chain resolves it; a user may not)
    started = rec.replace(ddpg={"init_from": "runs/parent/best_agent.pt"})
    (run / "state.json").write_text(json.dumps({"recipe": started.to_dict(), "seed": 0}))
    absolute = rec.replace(ddpg={"init_from": str(Path("runs/parent/best_agent.pt").resolve())})
    assert check_run_dir(absolute, 0, run)["seed"] == 0
    with pytest.raises(RecipeError, match="earlier version"):
        check_run_dir(rec.replace(ddpg={"init_from": "runs/other/best_agent.pt"}), 0, run)


def test_run_directories_are_owned_locked_and_commit_each_evaluation(tmp_path):
    """Issue 29: an evaluation line the state does not hold is dropped and evaluated again on resume;
    a directory another training holds, one no recipe run owns, one owned by another recipe or seed
    (even before its first evaluation), and a multi-seed parent are refused."""
    from rl.recipe_runs import RUN_MARKER, RunLock, check_seeds_dir

    rec = _tiny()
    out = tmp_path / "run"
    train_recipe(rec, 0, out, steps=150, log=None)
    assert json.loads((out / RUN_MARKER).read_text()) == {"kind": "recipe-run", "recipe": rec.name, "seed": 0}
    with open(out / "evals.jsonl", "a") as fh:  # a kill after the line of step 300, before its state
        fh.write(json.dumps({"step": 300, "loss": 0.0}) + "\n")
    train_recipe(rec, 0, out, steps=300, log=None)
    lines = [json.loads(x) for x in (out / "evals.jsonl").read_text().splitlines()]
    assert [e["step"] for e in lines] == [150, 300] and lines[1]["loss"] != 0.0  # evaluated again, once
    with RunLock(out):
        with pytest.raises(RecipeError, match="in use by another training"):
            train_recipe(rec, 0, out, steps=450, log=None)
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "losses.csv").write_text("step\n")
    with pytest.raises(RecipeError, match="--force"):
        train_recipe(rec, 0, stray, steps=150, log=None)
    assert train_recipe(rec, 0, stray, steps=150, log=None, force=True)["done"]
    first = tmp_path / "first"  # killed during its first evaluation: a line, no state, no checkpoint
    first.mkdir()
    (first / RUN_MARKER).write_text(json.dumps({"kind": "recipe-run", "recipe": rec.name, "seed": 0}))
    (first / "evals.jsonl").write_text(json.dumps({"step": 150, "loss": 0.0}) + "\n")
    train_recipe(rec, 0, first, steps=150, log=None)
    lines = [json.loads(x) for x in (first / "evals.jsonl").read_text().splitlines()]
    assert [e["step"] for e in lines] == [150] and lines[0]["loss"] != 0.0
    early = tmp_path / "early"  # interrupted before its first evaluation: run.json alone names the owner
    early.mkdir()
    (early / RUN_MARKER).write_text(json.dumps({"kind": "recipe-run", "recipe": rec.name, "seed": 0}))
    (early / "losses.csv").write_text("step\n")
    with pytest.raises(RecipeError, match="seed"):
        train_recipe(rec, 1, early, steps=150, log=None)
    with pytest.raises(RecipeError, match="recipe"):
        train_recipe(_tiny("sat45"), 0, early, steps=150, log=None)
    parent = tmp_path / "seeds"
    (parent / "seed0").mkdir(parents=True)
    (parent / "seeds.json").write_text(json.dumps({"kind": "recipe-seeds", "recipe": rec.name}))
    with pytest.raises(RecipeError, match="multi-seed"):
        train_recipe(rec, 0, parent, steps=150, log=None)
    with pytest.raises(RecipeError, match="single training run"):
        check_seeds_dir(rec, out)
    with pytest.raises(RecipeError, match="seeds of recipe"):
        check_seeds_dir(_tiny("sat45"), parent)


def test_a_family_recipe_selects_on_its_validation_plants(tmp_path):
    """A recipe on a plant family (the experiment ``family-dr``) trains a plant per episode and evaluates on the
    first plants of the validation seed, never the training stream's: its walks and 20-step measures are those
    plants', reduced to medians."""
    from rl.recipes import EXPERIMENTS
    from rl.selection import VALIDATION_PLANTS, VALIDATION_SEED, validation_settings

    rec = EXPERIMENTS["family-dr"].replace(steps=100, eval_every=100, perturbed=0,
                                           ddpg={"learning_starts": 50, "batch_size": 16})
    settings = validation_settings(rec.env_kwargs())
    assert len(settings) == VALIDATION_PLANTS and all("plant_family" not in s for s in settings)
    from rabbit_hzd.plant import parse_plant_family

    fam = parse_plant_family(rec.env.plant_family)
    assert [parse_plant_family(rec.env.plant_family).sample(VALIDATION_PLANTS, VALIDATION_SEED)[0].scale] == \
        [settings[0]["scale"]] and fam.sample(1, 0)[0].scale != settings[0]["scale"]
    st = train_recipe(rec, 0, tmp_path / "fam", log=None)
    ev = json.loads((tmp_path / "fam" / "evals.jsonl").read_text().splitlines()[0])
    assert st["done"] and ev["step"] == 100 and set(ev["measures"]) >= {"loss_ratio_exact", "core_goals_met"}
    assert "loss" in ev and ev["walk20"] >= 0 and len(ev["walked"]) == 1  # x+ of the first validation plant
    # walking judged where the oracle walks (issue 27's goal): the oracle's walk of the same start recorded
    assert ev["oracle_walked"] == [200] and ev["success"] == (ev["walked"] == [200])
    assert "success_all_starts" in ev and ev["measures"]["oracle_plants"] == len(ev["measures"]["per_plant"]) - 1
    # a family run whose best was ranked under the former selection is not resumed under the new one
    state = json.loads((tmp_path / "fam" / "state.json").read_text())
    assert state["best"]["oracle_walked"] == [200]
    del state["best"]["measures"]["oracle_plants"]
    (tmp_path / "fam" / "state.json").write_text(json.dumps(state))
    with pytest.raises(RecipeError, match="train it again in a new directory"):
        train_recipe(rec, 0, tmp_path / "fam", steps=200, log=None)


def test_a_warm_started_recipe_trains_its_parent_first_and_starts_from_its_agent(tmp_path, monkeypatch):
    """scale3-qp starts from scale3-qp10's selected agent (rl.recipes.WARM_STARTS): alone it is refused with
    the command to use; the script trains the parent in its sibling directory, then the child from it."""
    import importlib.util

    import rl.recipes as recipes

    assert recipes.WARM_STARTS == {"scale3-qp": "scale3-qp10", "scale8": "scale3", "scale3-qp165c": "scale3-qp",
                                   "scale3-qp155c": "scale3-qp165c", "scale3-qp155cq": "scale3-qp165c"}
    assert all(parent in recipes.EXPERIMENTS for parent in recipes.WARM_STARTS.values() if parent != "scale3")
    with pytest.raises(RecipeError, match="train_rabbit_policies.py run scale3-qp"):
        train_recipe("scale3-qp", 0, tmp_path / "alone", log=None)
    import rl.recipe_runs as runs

    real = recipes.get_recipe
    small = (lambda name: real(name) if isinstance(name, Recipe) else
             real(name).replace(steps=200, eval_every=100, ddpg={"learning_starts": 50, "batch_size": 16}))
    monkeypatch.setattr(recipes, "get_recipe", small)
    monkeypatch.setattr(runs, "get_recipe", small)
    spec = importlib.util.spec_from_file_location("train_rabbit_policies",
                                                  ROOT / "scripts" / "train_rabbit_policies.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    out = tmp_path / "runs" / "scale3-qp" / "seed0"
    st = script.run("scale3-qp", 0, out, steps=300)  # a budget of the child's own: the parent keeps its recipe's
    parent = tmp_path / "runs" / "scale3-qp10" / "seed0"
    assert (parent / "best_agent.pt").exists() and st["done"] and st["last_eval_step"] == 300
    assert json.loads((parent / "state.json").read_text())["last_eval_step"] == 200
    assert st["recipe"]["ddpg"]["init_from"] == str(parent / "best_agent.pt")
    assert st["recipe"]["env"]["law"] == "clf-qp" and st["recipe"]["env"]["agent_period"] == 0.001
    assert json.loads((parent / "state.json").read_text())["recipe"]["env"]["agent_period"] == 0.01

