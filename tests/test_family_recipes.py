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
    import rl.recipes as recipes
    from rabbit_hzd.plant import parse_plant
    from rl.quality import core_measures

    monkeypatch.setattr(recipes, "VALIDATION_PLANTS", 1)  # one of the four, for time
    rec = recipes.EXPERIMENTS["family-adaptive-damping"]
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
        rigid.append(core_measures(hold, zero, dict(s, plant=spec.text(scale=False)), references=refs)["loss_ratio_exact"])
        peaks.append(core_measures(hold, zero, s, references=refs)["peak_torque_ratio_oracle"])
    assert m["loss_ratio_exact"] == pytest.approx(float(np.median(rigid)), rel=1e-12)
    assert m["peak_torque_ratio_oracle_max"] == pytest.approx(max(peaks), rel=1e-12)
    g = recipes.FAMILY_GOALS
    assert m["core_goals_met"] == (m["loss_ratio_exact"] <= g["loss_ratio_exact"]
                                   and m["peak_torque_ratio_oracle_max"] <= g["peak_torque_ratio_oracle"])
