"""Issue 27's recipes beyond one plant: the scale curriculum (scale8) and a family recipe's checkpoint
selection in the family goals' measures."""
import dataclasses

import numpy as np
import pytest

from rl.recipes import get_recipe


def test_the_scale_curriculum_rests_on_a_box_that_makes_the_exact_correction_scale_free():
    """scale8 starts from scale3's agent (issue 27): the default action box is sized by the plant's scale,
    (s - 1) times the model's terms, so the exact correction's *normalized* action is the same at every
    uniform scale (alpha* = (s - 1) A^-1, beta* = -(s - 1) A^-1 b), and an actor trained at one scale is, in
    its actions, one for every other."""
    from rabbit_hzd import IOController
    from rabbit_hzd.controller import exact_correction
    from rabbit_hzd.gait import load_gait
    from rl.rabbit_env import box_reference_scale, correction_scales

    rec = get_recipe("scale8")
    assert rec.env.scale == 8.0 and rec.steps <= 10_000
    gait = load_gait("rl_trajectory1")
    ctl = IOController(gait, epsilon=0.1)
    boxes = {s: correction_scales(ctl, box_reference_scale(s)) for s in (3.0, 8.0, 20.0)}
    for x in gait.nodes_x[::5]:
        acts = []
        for s, box in boxes.items():
            al, be = exact_correction(ctl, x, s)
            acts.append(np.concatenate([al.ravel(order="F"), be]) / box)
        for a in acts[1:]:
            assert np.allclose(a, acts[0], rtol=1e-9, atol=1e-9)
        assert np.abs(acts[0]).max() <= 1.0 / 1.5 + 1e-9  # the box's margin: at most 2/3 of it


def test_a_family_recipe_ranks_by_the_family_goals_measures(monkeypatch):
    """A family checkpoint is ranked in the goals' measures: the loss against the held exact correction is
    taken on the validation plants without their motor lag (the goal is stated on those), measured here
    independently; the largest peak ratio stands for the goal's p90."""
    import rl.selection as recipes
    from rabbit_hzd.plant import parse_plant
    from rl.quality import core_measures
    from rl.recipes import EXPERIMENTS

    monkeypatch.setattr(recipes, "VALIDATION_PLANTS", 1)  # one of the four, for time
    rec = EXPERIMENTS["family-adaptive-damping"]
    kw = dict(rec.env_kwargs(), action_scale=[1.0] * 20)  # the zero action's box does not matter
    settings = recipes.validation_settings(kw)
    assert len(settings) == 1 and all(parse_plant(s["plant"], scale=s["scale"]).actuator_lag > 0 for s in settings)

    def zero(x):
        return np.zeros(20)

    refs: dict = {}
    hold = recipes._hold_of(zero, kw)
    m = recipes.family_measures(hold, zero, kw, refs)
    assert m["loss_ratio_exact"] is not None and m["loss_ratio_exact"] > 1.0  # defined, though every plant lags
    rigid, peaks = [], []
    for s in settings:
        spec = dataclasses.replace(parse_plant(s["plant"], scale=s["scale"]), actuator_lag=0.0)
        rigid.append(core_measures(hold, zero, dict(s, plant=spec.text(scale=False)),
                                   references=refs)["loss_ratio_exact"])
        peaks.append(core_measures(hold, zero, s, references=refs)["peak_torque_ratio_oracle"])
    assert m["loss_ratio_exact"] == pytest.approx(float(np.median(rigid)), rel=1e-12)
    assert m["peak_torque_ratio_oracle_max"] == pytest.approx(max(peaks), rel=1e-12)
    g = recipes.FAMILY_GOALS
    assert m["core_goals_met"] == (m["loss_ratio_exact"] <= g["loss_ratio_exact"]
                                   and m["peak_torque_ratio_oracle_max"] <= g["peak_torque_ratio_oracle"])


def test_a_family_walk_is_judged_on_the_starts_the_oracle_walks():
    """Issue 27's walking goal is stated on the plants where the oracle walks: a start whose plant the oracle
    falls on is not asked of the policy, every other is, and a start never walked (after a fall from x+) is
    a fall."""
    from rl.selection import family_walk_score

    oracle = [200, 0, 200, 200, 200]
    fell_where_oracle_falls = {"walked": [200, 0, 200, 200, 200], "success": False}
    out = family_walk_score(fell_where_oracle_falls, oracle)
    assert out["success"] and not out["success_all_starts"] and out["oracle_walked"] == oracle
    assert not family_walk_score({"walked": [200, 200, 200, 199, 200], "success": False}, oracle)["success"]
    assert not family_walk_score({"walked": [12], "success": False}, oracle)["success"]  # the rest not walked
    assert family_walk_score({"walked": [200] * 5, "success": True}, oracle)["success_all_starts"]
    assert not family_walk_score({"walked": [0, 0], "success": False}, [0, 0])["success"]  # nothing to judge


def test_the_validation_stream_holds_a_plant_the_oracle_falls_on(monkeypatch):
    """The reason for the two tests around this one: the second validation start of the family recipes is a
    plant (scale 3.28, lag 6.4 ms) on which the oracle falls in its first step from the perturbed start, so
    a selection that asked every start of the policy asked what the goals do not; oracle_walks walks the
    starts of walk_score, plant by plant."""
    from rl import walk_eval
    from rl.rabbit_env import RabbitIOEnv
    from rl.selection import VALIDATION_SEED
    from rl.walk_eval import oracle_walks

    kw = dict(RabbitIOEnv(**get_recipe("family-adaptive-inertial-s2-obs").env_kwargs()).resolved_kwargs(),
              v_noise=0.0, plant_seed=VALIDATION_SEED)
    seen: list = []
    real = RabbitIOEnv.reset

    def reset(self, *a, **k):
        out = real(self, *a, **k)
        seen.append((self.plant_spec.text(), tuple(out[0][:14])))
        return out

    monkeypatch.setattr(RabbitIOEnv, "reset", reset)
    assert oracle_walks(kw, 2, 20) == [20, 0, 20]
    oracle_seen, seen[:] = list(seen), []
    walk_eval.walk_score(lambda obs: np.zeros(20), kw, 2, max_steps=2, stop_early=False)
    assert seen == oracle_seen and len({p for p, _ in seen}) == 3  # the same plant and state per start


def test_the_family_measures_are_taken_where_the_oracle_walks(monkeypatch):
    """A validation plant the oracle falls on is listed but not counted: its peak against a fallen oracle's
    and its policy's fall do not decide the goals (here its 9x peak would, and its fall would fail them)."""
    import rl.quality as quality
    import rl.selection as recipes
    from rl.recipes import EXPERIMENTS

    rec = EXPERIMENTS["family-adaptive-inertial-s2-obs"]
    kw = dict(rec.env_kwargs(), action_scale=[1.0] * 20)
    settings = recipes.validation_settings(kw)
    fallen = settings[1]["plant"]

    def fake(hold, act, kw_p, references=None):
        bad = kw_p["plant"] == fallen
        return {"walk": {"steps": 0 if bad else 20, "of": 20}, "oracle_walk_steps": 0 if bad else 20,
                "loss_ratio_exact": 50.0 if bad else 1.5, "peak_torque_ratio_oracle": 9.0 if bad else 1.1,
                "mean_torque_ratio_oracle": 1.0, "added_torque_rel_error": None, "saturated_fraction": 0.0,
                "core_goals_met": not bad}

    monkeypatch.setattr(quality, "core_measures", fake)
    m = recipes.family_measures(None, None, kw, {})
    assert m["oracle_plants"] == len(settings) - 1 and m["walk_rate_oracle_plants"] == 1.0
    assert m["peak_torque_ratio_oracle_max"] == 1.1 and m["loss_ratio_exact"] == 1.5 and m["core_goals_met"]
    assert [p["counted"] for p in m["per_plant"]] == [p["plant"] != fallen for p in settings]


def test_a_qp_model_on_a_family_is_selected_by_its_worst_tracking_ratio(monkeypatch):
    """A correction read as the CLF-QP's model on a family (issue 42 item 6: scale3-qp155cq's setting on uniform
    scales 2 to 3.5) is judged by its goal on every validation plant: the largest RMS ||y|| ratio against the
    CLF-QP on the plant's model, ``core_goals_met`` only when every plant is within 1.5, ranked by that largest
    ratio; an IO family keeps its goals. The walking evaluation's oracle takes the family's torque limit (one
    number for the four joints)."""
    import rl.quality as quality
    import rl.selection as recipes
    from rl.policy import load_policy

    card = load_policy("scale3-qp155cq").env_kwargs
    kw = dict({k: v for k, v in card.items() if k != "scale"}, plant_family="scale=2:3.5")
    assert kw["law"] == "clf-qp-contact"
    settings = recipes.validation_settings(kw)
    ratios = dict(zip((p["plant"] or str(p["scale"]) for p in settings), (1.2, 1.4, 1.1, 1.3)))

    def fake(hold, act, kw_p, references=None):
        r = ratios[kw_p["plant"] or str(kw_p["scale"])]
        return {"walk": {"steps": 20, "of": 20}, "oracle_walk_steps": 20, "loss_ratio_exact": None,
                "peak_torque_ratio_oracle": 1.0, "mean_torque_ratio_oracle": 1.0, "added_torque_rel_error": None,
                "saturated_fraction": 0.0, "core_goals_met": r <= 1.5, "rms_y_ratio_oracle": r}

    monkeypatch.setattr(quality, "core_measures", fake)
    m = recipes.family_measures(None, None, kw, {})
    assert m["rms_y_ratio_oracle"] == 1.4 and m["rms_y_ratio_oracle_median"] == 1.25 and m["core_goals_met"]
    assert recipes.goals_met_count(m) == 1
    ratios[next(iter(ratios))] = 1.6  # one plant over the goal: the family misses it
    worse = recipes.family_measures(None, None, kw, {})
    assert worse["rms_y_ratio_oracle"] == 1.6 and not worse["core_goals_met"] and recipes.goals_met_count(worse) == 0
    ev = {"success": True, "loss": 1.0}
    assert recipes.selection_key(dict(ev, measures=m)) > recipes.selection_key(dict(ev, measures=worse))
    io = recipes.family_measures(None, None, dict(kw, law="io"), {})
    assert "rms_y_ratio_oracle" not in io  # an IO family's goals are the family goals
    from rl.walk_eval import oracle_walks

    walk_kw = dict(kw, plant_seed=recipes.VALIDATION_SEED, v_noise=0.0, torque_limit=[155.0] * 4, loss_scale=None)
    assert len(oracle_walks(walk_kw, 0, 1)) == 1  # a resolved per-joint limit is the oracle's one limit
    with pytest.raises(ValueError, match="one torque limit"):
        oracle_walks(dict(walk_kw, torque_limit=[155.0, 150.0, 155.0, 155.0]), 0, 1)


def test_the_family_robust_runs_walk_every_validation_start_on_the_robust_gait():
    """Recipe ``family-robust`` (issue 42: ``family`` on ``family_trajectory1``), 3 seeds
    (docs/rl_runs/family/family-robust): each run's ranking picks the checkpoint it recorded, a walker of all five
    validation starts, every one of which the oracle walks on this gait too (on ``rl_trajectory1`` it falls on
    the second: tests/test_recipes.py), meeting the core goals."""
    import json
    from pathlib import Path

    from rl.recipes import EXPERIMENTS
    from rl.selection import FAMILY_GOALS, selection_key

    assert EXPERIMENTS["family-robust"].env.gait == "family_trajectory1"
    runs = sorted((Path(__file__).resolve().parents[1] / "docs" / "rl_runs" / "family" / "family-robust").glob("seed*"))
    assert len(runs) == 3
    for run in runs:
        state = json.loads((run / "state.json").read_text())
        assert state["done"] and state["recipe"]["env"]["gait"] == "family_trajectory1"
        evals = [json.loads(x) for x in (run / "evals.jsonl").read_text().splitlines() if x.strip()]
        best = max(evals, key=selection_key)
        assert best["step"] == state["best"]["step"]
        assert best["walked"] == best["oracle_walked"] == [200] * 5 and best["success_all_starts"]
        m = best["measures"]
        assert m["core_goals_met"] and m["oracle_plants"] == 4
        assert m["loss_ratio_exact"] <= FAMILY_GOALS["loss_ratio_exact"]


def test_the_family_robust_measures_on_16_validation_plants_are_counted_from_their_rows():
    """docs/rl_runs/family/family-robust/seedS/validation16.json (``python -m rl quality
    runs/robust/family-robust/seedS/best.pt --plants 16 --plant-seed 10000 --gait-oracle --json``): every walk
    rate and fall count is its rows'; on the robust gait the oracle walks every plant from every start."""
    import json
    from pathlib import Path

    found = sorted((Path(__file__).resolve().parents[1] / "docs" / "rl_runs" / "family" / "family-robust")
                   .glob("seed*/validation16.json"))
    assert found
    for path in found:
        _check_family_measure(json.loads(path.read_text()))


def _check_family_measure(q: dict) -> None:
    rows = q["rows"]
    assert q["plants"] == len(rows) == 16 and q["plant_seed"] == 10000 and q["setting"]["gait"] == "family_trajectory1"
    for name, causes in q["fall_causes"].items():
        walks = [r["controllers"][name]["walks"] for r in rows]
        assert sum(causes.values()) == walks.count(False)
    assert q["oracle_walk_rate"] == 1.0 == sum(r["controllers"]["oracle"]["walks"] for r in rows) / 16
    assert q["gait_oracle_walk_rate"] == sum(r["controllers"]["gait-oracle"]["walks"] for r in rows) / 16
    assert q["walk_rate"] == sum(r["controllers"][q["policy"]]["walks"] for r in rows) / 16
