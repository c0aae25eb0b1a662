"""The policies of recipes under study (rl/policies/experiments): loaded safely, each naming the recipe and
the command that made it, each tested for what it is for."""
import numpy as np
import pytest

from rabbit_hzd.gait import load_gait
from rabbit_hzd.walking import WalkConfig, walk
from rabbit_lab.controllers import resolve
from rl.policy import experiment_policies, load_policy, shipped_policies
from rl.recipes import EXPERIMENTS, WARM_STARTS, Recipe


def test_experiment_policies_name_their_recipe_and_are_not_the_shipped_ones():
    names = experiment_policies()
    assert {"sat40", "scale3-qp", "scale3-qp155c", "scale3-qp155cq",
            "scale8"} <= set(names) and not set(names) & set(shipped_policies())
    for name in names:
        pol = load_policy(name)
        card = pol.card
        rec = Recipe.from_dict(card["recipe"])
        if name in WARM_STARTS:  # started from its parent recipe's selected agent of the same seed
            assert rec.ddpg.init_from.endswith(f"{WARM_STARTS[name]}/seed{card['seed']}/best_agent.pt")
            rec = rec.replace(ddpg={"init_from": ""})
        assert card["name"] == name and rec == EXPERIMENTS[name]
        assert card["command"].startswith(("python -m rl train --recipe", "python scripts/train_rabbit_policies.py"))
        for key, value in EXPERIMENTS[name].env_kwargs().items():
            if key == "scale" and card["env_kwargs"].get("plant_family") is not None:
                continue  # a family's plants carry their scales
            if key == "plant_family":  # the card holds the family's canonical text
                from rabbit_hzd.plant import parse_plant_family

                assert parse_plant_family(card["env_kwargs"][key]).text() == parse_plant_family(value).text()
                continue
            want = [value] * 4 if key == "torque_limit" and value is not None else value
            assert card["env_kwargs"][key] == (list(want) if isinstance(want, tuple) else want), key


def test_sat40_walks_200_steps_at_40_n_m_where_sat45_does_not():
    """Issue 27's goal: a policy walking 200 steps at scale 1 on rl_trajectory1 under a 40 N m limit."""
    gait = load_gait("rl_trajectory1")
    rep = walk(gait, WalkConfig(controller=resolve("rl:sat40", torque_limit=40.0).spec, steps=200))
    assert rep.steps_completed == 200, rep.result.stop_reason
    assert rep.peak_torque <= 40.0 + 1e-9
    other = walk(gait, WalkConfig(controller=resolve("rl:sat45", torque_limit=40.0).spec, steps=200))
    assert other.steps_completed < 200


def test_scale3_qp_is_a_model_the_clf_qp_walks_scale_3_with_where_the_nominal_model_falls():
    """The correction trained with the CLF-QP in the loop, read as the QP's model, walks the paper's scale 3,
    tracking within the page's measured band of the CLF-QP on the plant's own model; the nominal model and
    the shipped scale3 (a correction of the IO controller, not a model) fall."""
    gait = load_gait("rl_trajectory1")
    steps = 10
    rep = walk(gait, WalkConfig(scale=3.0, controller=resolve("clf-qp+rl:scale3-qp").spec, steps=steps))
    assert rep.steps_completed == steps, rep.result.stop_reason
    oracle = walk(gait, WalkConfig(scale=3.0, controller=resolve("clf-qp-oracle").spec, steps=steps))
    assert rep.tracking_error_over(steps) <= 3.0 * oracle.tracking_error_over(steps)
    assert rep.result.stats["qp"]["failed"] == 0
    for name in ("clf-qp", "clf-qp+rl:scale3"):
        r = walk(gait, WalkConfig(scale=3.0, controller=resolve(name).spec, steps=steps))
        assert r.steps_completed < steps, name
    assert np.isfinite(rep.peak_torque)


def test_scale3_qp155c_holds_the_torque_limits_where_the_qp_on_the_plants_model_falls():
    """Issue 28's torque-limit curriculum (scale3-qp, then 165 and 155 N m in the loop with the contact terms):
    at scale 3 and 155 N m its CLF-QP walks where scale3-qp's falls after 4 steps; at 140 N m, with the
    contact rows, it walks where the CLF-QP with contact rows on the plant's model falls after 12."""
    gait = load_gait("rl_trajectory1")
    steps = 15

    def run(name, limit):
        return walk(gait, WalkConfig(scale=3.0, controller=resolve(name, torque_limit=limit).spec, steps=steps))

    rep = run("clf-qp+rl:scale3-qp155c", 155.0)
    assert rep.steps_completed == steps and rep.peak_torque <= 155.0 + 1e-9, rep.result.stop_reason
    assert rep.result.stats["qp"]["failed"] == 0
    assert run("clf-qp+rl:scale3-qp", 155.0).steps_completed < steps
    assert run("clf-qp-contact+rl:scale3-qp155c", 140.0).steps_completed == steps
    for name in ("clf-qp-oracle-contact", "clf-qp-contact+rl:scale3-qp"):
        assert run(name, 140.0).steps_completed < steps, name


def test_scale3_qp155cq_tracks_as_the_qp_on_the_plants_model_with_and_without_the_limit():
    """Issue 28's goal for the RL-enhanced CLF-QP at scale 3 (no limit, 155 N m): the 155 N m stage trained with
    the QP's contact rows in the loop, read by that QP, tracks within 1.5x the clf-qp-oracle's RMS ||y|| (1.07
    and 1.11 over these 10 steps, 1.11 and 1.12 over 200 on docs/controllers.md), where scale3-qp155c (the same
    stage without the rows in the loop) is 2.0 and 3.3x."""
    gait = load_gait("rl_trajectory1")
    steps = 10
    for limit in (None, 155.0):
        def rms(name):
            rep = walk(gait, WalkConfig(scale=3.0, controller=resolve(name, torque_limit=limit).spec, steps=steps))
            assert rep.steps_completed == steps, (name, limit, rep.result.stop_reason)
            return rep.tracking_error_over(steps)
        oracle = rms("clf-qp-oracle")
        assert rms("clf-qp-contact+rl:scale3-qp155cq") <= 1.5 * oracle, limit
        assert rms("clf-qp-contact+rl:scale3-qp155c") > 1.5 * oracle, limit
    # it needs the rows it was trained with: without them its CLF-QP falls at 155 N m (after 6 steps)
    rep = walk(gait, WalkConfig(scale=3.0, controller=resolve("clf-qp+rl:scale3-qp155cq", torque_limit=155.0).spec,
                                steps=steps))
    assert rep.steps_completed < steps and rep.result.stop_reason == "friction_cone"


def test_scale3_qp155cq_walks_the_ladder_below_the_rl_enhanced_io_controller():
    """Issue 28's ladder goal on docs/controllers.md §6 refined to 1 N m: at scale 3 and 133 N m the CLF-QP with
    the contact rows on scale3-qp155cq's model walks the ladder's 50 steps, where the RL-enhanced IO controller
    (rl:scale3, smallest 134 N m) falls in its 48th step and the same QP on the plant's model after 5."""
    gait = load_gait("rl_trajectory1")

    def run(name):
        return walk(gait, WalkConfig(scale=3.0, controller=resolve(name, torque_limit=133.0).spec, steps=50))

    rep = run("clf-qp-contact+rl:scale3-qp155cq")
    assert rep.steps_completed == 50 and rep.peak_torque <= 133.0 + 1e-9, rep.result.stop_reason
    for name, fell_after in (("rl:scale3", 47), ("clf-qp-oracle-contact", 5)):
        rep = run(name)
        assert rep.steps_completed == fell_after and rep.result.stop_reason != "max_steps", name


def test_a_qp_model_is_measured_by_its_tracking_against_the_qp_on_the_plants_model():
    """Issue 28's goal measure in the training's evaluations: a correction read as the CLF-QP's model (law
    clf-qp) has the RMS ||y|| of its walk against the clf-qp-oracle's on the same walk, the same number as
    the walks of docs/controllers.md, and its core goal is that ratio <= 1.5."""
    from rl.quality import QP_GOALS, QualityConfig, core_measures
    from rl.selection import _hold_of

    pol = load_policy("scale3-qp")
    kw = pol.env_kwargs
    steps = 3
    cm = core_measures(_hold_of(pol.act, kw), pol.act, kw, QualityConfig(walk_steps=steps))
    gait = load_gait("rl_trajectory1")
    runs = [walk(gait, WalkConfig(scale=3.0, controller=resolve(n).spec, steps=steps))
            for n in ("clf-qp+rl:scale3-qp", "clf-qp-oracle")]
    assert cm["rms_y"] == pytest.approx(runs[0].tracking_error_over(steps), rel=0.02)
    assert cm["rms_y_oracle"] == pytest.approx(runs[1].tracking_error_over(steps), rel=1e-6)
    assert cm["core_goals_met"] == (cm["rms_y_ratio_oracle"] <= QP_GOALS["rms_y_ratio_oracle"])
    # the shipped scale3 (an IO correction) read as the QP's model falls after 4 steps: no ratio, no goal
    io_pol = load_policy("scale3")
    kw_io = dict(io_pol.env_kwargs, law="clf-qp")
    fell = core_measures(_hold_of(io_pol.act, kw_io), io_pol.act, kw_io, QualityConfig(walk_steps=5))
    assert fell["walk"]["steps"] < 5 and fell["rms_y"] is not None
    assert fell["rms_y_ratio_oracle"] is None and not fell["core_goals_met"]
    # nor against a reference that fell: at 135 N m the clf-qp-oracle-contact falls in its 7th step, where
    # scale3-qp155cq's QP walks (scale3-qp135cq's training setting)
    cq = load_policy("scale3-qp155cq")
    kw_cq = dict(cq.env_kwargs, torque_limit=135.0)
    ref_fell = core_measures(_hold_of(cq.act, kw_cq), cq.act, kw_cq, QualityConfig(walk_steps=7))
    assert ref_fell["walk"]["steps"] == 7 and ref_fell["rms_y_oracle"] is not None
    assert ref_fell["rms_y_ratio_oracle"] is None and not ref_fell["core_goals_met"]


def test_scale8_walks_scale_8_meeting_the_20_step_goals_where_io_falls():
    """Issue 27's goal 2: the curriculum recipe's policy (scale3's agent, then at scale 8; selected at the first
    evaluation, 2 500 steps) walks
    the paper's trajectory at scale 8, within the 20-step quality goals; the original IO controller falls in
    its first step."""
    from rl.quality import core_measures
    from rl.selection import _hold_of

    pol = load_policy("scale8")
    kw = pol.env_kwargs
    assert kw["scale"] == 8.0 and pol.base == "io"
    gait = load_gait("rl_trajectory1")
    rep = walk(gait, WalkConfig(scale=8.0, controller=resolve("rl:scale8").spec, steps=50))
    assert rep.steps_completed == 50, rep.result.stop_reason
    cm = core_measures(_hold_of(pol.act, kw), pol.act, kw)
    assert cm["core_goals_met"], {k: cm[k] for k in ("loss_ratio_exact", "peak_torque_ratio_oracle")}
    io = walk(gait, WalkConfig(scale=8.0, controller=resolve("io").spec, steps=1))
    assert io.steps_completed == 0


def test_family_dr_is_one_correction_for_the_family_without_plant_information():
    """The domain-randomized baseline of issue 27 (the 14 states alone): on its first validation plant it walks
    where the original IO controller falls at once."""
    from rl.selection import validation_settings

    pol = load_policy("family-dr")
    assert pol.base == "io" and pol.env_kwargs["plant_family"]
    from rabbit_hzd.plant import parse_plant

    kw = validation_settings(pol.env_kwargs)[0]
    plant = parse_plant(kw.get("plant"), scale=kw["scale"])
    gait = load_gait("rl_trajectory1")
    rep = walk(gait, WalkConfig(plant=plant, controller=resolve("rl:family-dr").spec, steps=20))
    assert rep.steps_completed == 20, rep.result.stop_reason
    io = walk(gait, WalkConfig(plant=plant, controller=resolve("io").spec, steps=20))
    assert io.steps_completed < 20


def test_family_adaptive_damping_runs_its_correction_inside_the_damping_estimator():
    """The family policy of issue 27 (docs/family_quality.md): its card's base is adaptive-damping, and
    rl:family-adaptive-damping is the adaptive IO controller with the damping, the policy inside; on a plant of
    the family it estimates the plant's damping while it walks."""
    from rabbit_hzd.plant import parse_plant

    pol = load_policy("family-adaptive-damping")
    assert pol.base == "adaptive-damping" and pol.env_kwargs["plant_family"]
    spec = resolve("rl:family-adaptive-damping").spec
    assert spec.name == "adaptive-io-damping+rl" and spec.adaptive.damping
    gait = load_gait("rl_trajectory1")
    plant = parse_plant("scale=2.5,femur_scale=1.1,payload_mass=2,joint_damping=1.5")
    from rabbit_hzd.walking import build_closed_loop

    loop = build_closed_loop(gait, WalkConfig(plant=plant, controller=spec))
    kw = loop.run_kwargs()
    res = loop.run(steps=10, record=False, **kw)
    assert res.steps_completed == 10, res.stop_reason
    assert abs(kw["hold"].damping - 1.5) < 0.3


def test_family_adaptive_inertial_s2_obs_walks_the_validation_start_its_base_falls_from():
    """The residual inside adaptive-io-inertial-s2 with the estimate observed (issue 27, docs/family_quality.md):
    its observation is the 14 states and the base's 4 features; on the second validation start (the second plant
    of seed 10 000's stream, the start perturbed with reset seed 10 001) its zero correction, the base alone,
    falls in the first step, where it walks."""
    import numpy as np

    from rl.rabbit_env import RabbitIOEnv
    from rl.selection import VALIDATION_SEED
    from rl.walk_eval import PERTURB_EVAL

    pol = load_policy("family-adaptive-inertial-s2-obs")
    assert pol.base == "adaptive-inertial-s2-obs"
    kw = dict(pol.env_kwargs, plant_seed=VALIDATION_SEED, episode="walk", max_steps=3, torque_noise=0.0,
              init_noise=list(PERTURB_EVAL))  # the start of rl.walk_eval.walk_score's second walk
    walked = {}
    for name, act in (("base", lambda obs: np.zeros(20)), ("policy", pol.act)):
        env = RabbitIOEnv(**kw)
        env.reset(seed=10_000,
                  options={"x0": env.gait.x_plus})  # the first walk's plant: the stream's next is the second
        obs, _ = env.reset(seed=10_001)
        assert obs.shape == (18,)
        info = {"steps": 0}
        while True:
            obs, _, term, trunc, info = env.step(act(obs))
            if term or trunc:
                break
        walked[name] = info["steps"]
    assert walked == {"base": 0, "policy": 3}, walked


def test_the_family_policy_tracks_closer_than_its_base_within_the_peak_goal():
    """Issue 27's family recipe (docs/family_quality.md): the residual inside adaptive-io-inertial-s2 with a
    penalty on beta, in a quarter of the default action box. On the fourth validation plant without its lag (the
    goal's loss is stated there) its 20-step loss is well under the held exact correction's, where its base alone
    is at it, and its peak torque stays within the goal's 1.2 x the oracle's."""
    import dataclasses

    import numpy as np

    from rabbit_hzd.plant import parse_plant
    from rl.quality import core_measures
    from rl.selection import _hold_of, validation_settings

    pol = load_policy("family")
    assert pol.base == "adaptive-inertial-s2-obs" and pol.card["recipe"]["env"]["beta_penalty"] == 10.0
    assert pol.card["recipe"]["env"]["box_fraction"] == 0.25
    full = load_policy("family-box100")  # the same recipe in the full box, on the same reference plants
    np.testing.assert_allclose(pol.card["env_kwargs"]["action_scale"],
                               0.25 * np.asarray(full.card["env_kwargs"]["action_scale"]), rtol=1e-12)
    kw = validation_settings(pol.env_kwargs)[3]
    spec = parse_plant(kw["plant"], scale=kw["scale"])
    kw = dict(kw, plant=dataclasses.replace(spec, actuator_lag=0.0).text(scale=False))
    refs: dict = {}
    got = core_measures(_hold_of(pol.act, kw), pol.act, kw, references=refs)

    def zero(x):
        return np.zeros(20)

    base = core_measures(_hold_of(zero, kw), zero, kw, references=refs)
    assert got["walk"]["steps"] == 20 and base["walk"]["steps"] == 20
    assert got["loss_ratio_exact"] < 0.8 and base["loss_ratio_exact"] > 0.9, (got["loss_ratio_exact"],
                                                                              base["loss_ratio_exact"])
    assert got["peak_torque_ratio_oracle"] <= 1.2


def test_the_family_policy_adds_less_peak_torque_on_a_lagging_plant_than_in_the_full_box():
    """Issue 27: recipe ``family`` is ``family-box100`` in a quarter of its action box, chosen because the full box's
    residual pays for the motor lag in peak torque. On a lagging plant of the validation stream (the lag check's
    third, a 7.2 ms lag; no test plant) both walk 20 steps from x+; the quarter box's peak stays within the goal's
    1.2 x the oracle's, the full box's does not."""
    import json
    from pathlib import Path

    from rabbit_hzd.plant import parse_plant
    from rl.quality import QualityConfig, core_measures
    from rl.selection import _hold_of

    lag_check = Path(__file__).resolve().parents[1] / "docs" / "rl_runs" / "family" / "lag_check.json"
    text = json.loads(lag_check.read_text())["plants"][2]
    spec = parse_plant(text)
    assert spec.actuator_lag > 0.0065
    refs: dict = {}
    peaks = {}
    for name in ("family", "family-box100"):
        pol = load_policy(name)
        kw = dict({k: v for k, v in pol.env_kwargs.items() if k not in ("plant_family", "plant_seed")},
                  scale=spec.scale, plant=spec.text(scale=False))
        m = core_measures(_hold_of(pol.act, kw), pol.act, kw, config=QualityConfig(walk_steps=20), references=refs)
        assert m["walk"]["steps"] == 20 and m["oracle_walk_steps"] >= 20, name
        peaks[name] = m["peak_torque_ratio_oracle"]
    assert peaks["family"] <= 1.2 < peaks["family-box100"], peaks


def test_the_robust_family_policy_is_the_one_its_page_measured_on_the_robust_gait():
    """Issue 42, item 3: recipe family-robust's seed 0, shipped as ``family-robust`` (the page's ``family-robust-s0``,
    docs/family_robust.md), trained on ``family_trajectory1``, whose card names that gait, so that ``rl quality
    family-robust --plants N`` measures it there. Walked again on the first two test plants (with their lag), its
    20-step measures are the ones of the page's saved result, to round-off (1e-9 relative: the saved result predates
    changes of the compiled loop that moved its peak torque by 2e-12)."""
    import json
    from pathlib import Path

    from rabbit_hzd.plant import parse_plant
    from rl.family_quality import FamilyQualityConfig, plant_measures

    pol = load_policy("family-robust")
    assert pol.gait == "family_trajectory1" and pol.card["recipe"]["name"] == "family-robust"
    assert pol.base == "adaptive-inertial-s2-obs" and pol.card["seed"] == 0
    saved = json.loads((Path(__file__).resolve().parents[1] / "docs" / "rl_runs" / "family" / "family-robust"
                        / "test100.json").read_text())
    assert saved["policy"] == "family-robust-s0" and saved["setting"]["gait"] == pol.gait
    cfg = FamilyQualityConfig(steps=1, perturbed=0, measure_steps=saved["config"]["measure_steps"],
                              references=("oracle",))
    for row in saved["rows"][:2]:
        got = plant_measures(parse_plant(row["plant"]), {"family-robust": pol}, saved["setting"], cfg,
                             saved["plant_seed"], row["index"])
        want, now = row["controllers"]["family-robust-s0"], got["controllers"]["family-robust"]
        assert now["walk_20"] == want["walk_20"] == cfg.measure_steps
        assert got["oracle_peak_torque"] == pytest.approx(row["oracle_peak_torque"], rel=1e-9)
        assert now["peak_torque_ratio_oracle"] == pytest.approx(want["peak_torque_ratio_oracle"], rel=1e-9)
        assert now["loss"] == pytest.approx(want["loss"], rel=1e-9)
