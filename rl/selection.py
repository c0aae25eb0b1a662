"""How a training run selects its checkpoint: the walking and the 20-step goals an evaluation is ranked by.

:func:`selection_key` orders evaluations (first walking, then meeting the 20-step core goals, then meeting more of
them, then the loss against the held exact correction, then the training loss); on a plant family the walks and
the measures are on the validation plants the oracle walks (:func:`family_walk_score`, :func:`family_measures`,
:data:`VALIDATION_SEED`, :data:`VALIDATION_PLANTS`).  Used by :func:`rl.recipe_runs.train_recipe`.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

__all__ = ["selection_key", "goals_met_count", "validation_settings", "family_measures", "family_walk_score",
           "FAMILY_GOALS", "VALIDATION_SEED", "VALIDATION_PLANTS", "hold_of"]

VALIDATION_SEED = 10_000
"""The plant seed of a family recipe's checkpoint selection: its validation plants (no page tests on it;
``docs/family_quality.md`` uses 2027)."""

VALIDATION_PLANTS = 4
"""Validation plants of a family recipe's selection (the first of :data:`VALIDATION_SEED`'s stream)."""


def selection_key(ev: dict) -> tuple:
    """Sort key of an evaluation (larger is better), in the measures the goals are stated in.

    First walking (every start 200 steps, on a family every start the oracle walks; before the first
    walker, the most steps walked), then the 20-step core goals met (:func:`rl.quality.core_measures`: the
    loss against the plant's held exact correction in the paper's output metric, saturation, mean and
    peak torque against the oracle, du's error; on a family :data:`FAMILY_GOALS`), then the number of
    them met (:func:`goals_met_count`), then the smallest ``loss_ratio_exact`` (that output-metric loss against the
    exact correction), then the smallest training loss (the environment's metric; the only one
    where no exact correction exists, e.g. without mismatch). A correction read as the CLF-QP's model
    (``law="clf-qp"`` or ``"clf-qp-contact"``; issue 28) ranks by ``rms_y_ratio_oracle`` in place of the
    loss ratio: RMS ||y|| of the 20-step walk against the CLF-QP of the same law on the plant's model, the
    measure of its goal, and its core goal is that ratio <= 1.5 (:data:`rl.quality.QP_GOALS`). An evaluation without
    ``measures``
    (runs before they were recorded) ranks by the training loss alone.
    """
    loss = ev.get("loss")
    loss = math.inf if loss is None or not math.isfinite(loss) else float(loss)
    if not ev.get("success"):
        return (False, False, ev.get("total", 0), -loss)
    m = ev.get("measures") or {}
    # a model for the CLF-QP (law clf-qp[-contact]) is judged by its tracking against that QP on the plant's model
    ratio = m["rms_y_ratio_oracle"] if "rms_y_ratio_oracle" in m else m.get("loss_ratio_exact")
    ratio = -math.inf if ratio is None or not math.isfinite(ratio) else -float(ratio)  # none: ranks last
    return (True, bool(m.get("core_goals_met")), goals_met_count(m), ratio, -loss)


def goals_met_count(measures: dict) -> int:
    """How many of its goals an evaluation's ``measures`` meet: a family's (:data:`FAMILY_GOALS`, recognised by
    ``oracle_plants``: the loss median, the largest peak, the saturation), a model for the CLF-QP's (its
    tracking ratio, :data:`rl.quality.QP_GOALS`), or issue 19's core goals (:data:`rl.quality.GOALS`: a measure
    without a value, such as the loss ratio without an exact correction, counts as met, as in
    :func:`rl.quality.core_measures`). :func:`selection_key` ranks walkers that miss some goals by this count
    before the loss, so that the selected checkpoint misses no more goals than another walker."""
    from .quality import GOALS, QP_GOALS

    m = measures or {}
    if "rms_y_ratio_oracle" in m:  # a model for the CLF-QP (on a family: its largest ratio over the plants)
        v = m["rms_y_ratio_oracle"]
        return int(v is not None and v <= QP_GOALS["rms_y_ratio_oracle"])
    if "oracle_plants" in m or "peak_torque_ratio_oracle_max" in m:  # a family's (before oracle_plants was kept too)
        pairs = (("loss_ratio_exact", FAMILY_GOALS["loss_ratio_exact"]),
                 ("peak_torque_ratio_oracle_max", FAMILY_GOALS["peak_torque_ratio_oracle"]),
                 ("saturated_fraction", FAMILY_GOALS["saturated_fraction"]))
        return sum(m.get(k) is not None and m[k] <= bound for k, bound in pairs)
    keys = ("loss_ratio_exact", "saturated_fraction", "mean_torque_ratio_oracle", "peak_torque_ratio_oracle",
            "added_torque_rel_error")
    return sum(k in m and (m[k] is None or m[k] <= GOALS[k]) for k in keys)


def _hold_of(act: Callable, env_kwargs: dict) -> Callable:
    """state -> held input [vec(alpha), beta] of an actor on an environment's action map."""
    import numpy as np

    from .rabbit_env import correction_from_action

    kw = env_kwargs
    amap = kw.get("action_map", "alpha_beta")
    ctl = None
    if amap != "alpha_beta":
        from rabbit_hzd import IOController
        from rabbit_hzd.gait import load_gait

        ctl = IOController(load_gait(kw["gait"]), epsilon=kw.get("epsilon", 0.1), a=kw.get("a", 0.9))

    def hold(x):
        a = np.clip(np.asarray(act(x), float), -1.0, 1.0)
        g, b = correction_from_action(a, kw["action_scale"], amap,
                                      None if ctl is None else ctl.evaluate(x)["v"])
        return np.concatenate([g.ravel(order="F"), b])
    return hold


def validation_settings(env_kwargs: dict) -> list[dict]:
    """One setting per validation plant of a family environment's arguments (``plant_family`` replaced by
    the plant's ``scale`` and ``plant``)."""
    from rabbit_hzd.plant import parse_plant_family

    fam = parse_plant_family(env_kwargs["plant_family"])
    base = {k: v for k, v in env_kwargs.items() if k not in ("plant_family", "plant_seed")}
    return [dict(base, scale=spec.scale, plant=spec.text(scale=False) or None)
            for spec in fam.sample(VALIDATION_PLANTS, VALIDATION_SEED)]


FAMILY_GOALS = {"loss_ratio_exact": 2.0, "peak_torque_ratio_oracle": 1.2, "saturated_fraction": 0.1}
"""Issue 27's goals of a family policy, on the validation plants: the loss against each plant's held exact
correction (median, the plants without their lag), the peak torque against the oracle's (the largest over
the plants, for the goal's p90 of 100) and the saturated fraction (mean)."""


def family_measures(hold: Callable, act: Callable, env_kwargs: dict, references: dict) -> dict:
    """:func:`rl.quality.core_measures` over the validation plants, in the measures of issue 27's family goals
    (:data:`FAMILY_GOALS`): the median loss ratio against the held exact correction (a plant with a motor lag
    has none: measured on the same plant without its lag, as the goal is stated on the plants without one),
    the median and largest peak torque against the oracle's, the mean saturation; ``core_goals_met`` when
    every plant walks its 20 steps and the three goals hold. As the goals, every measure is taken on the
    validation plants where the oracle walks its 20 steps from x+ (``oracle_plants`` of them; a plant it falls on
    has no reference torque); ``per_plant`` lists every plant, ``counted`` those. A correction read as the CLF-QP's
    model (``law`` not ``io``) is judged by its goal instead: ``rms_y_ratio_oracle`` is the largest of its plants'
    RMS ||y|| against the CLF-QP on each plant's model (None if one of them fell), ``core_goals_met`` when every
    plant walks and that largest ratio is at most :data:`rl.quality.QP_GOALS`'s."""
    import numpy as np

    from rabbit_hzd.plant import parse_plant

    from .quality import core_measures

    every_settings = validation_settings(env_kwargs)
    every = [core_measures(hold, act, kw_p, references=references) for kw_p in every_settings]
    # the goals are stated on the plants where the oracle walks: a plant it falls on is no reference
    kept = [(kw_p, p) for kw_p, p in zip(every_settings, every) if p["oracle_walk_steps"] >= p["walk"]["of"]]
    settings, per = [k for k, _ in kept], [p for _, p in kept]
    rigid = []
    for kw_p, p in zip(settings, per):
        spec = parse_plant(kw_p.get("plant"), scale=kw_p["scale"])
        if spec.actuator_lag > 0:
            text = dataclasses.replace(spec, actuator_lag=0.0).text(scale=False) or None
            p = core_measures(hold, act, dict(kw_p, plant=text), references=references)
        rigid.append(p["loss_ratio_exact"])
    out: dict = {}
    ratios = [r for r in rigid if r is not None]
    out["loss_ratio_exact"] = float(np.median(ratios)) if ratios else None
    for k in ("mean_torque_ratio_oracle", "peak_torque_ratio_oracle", "added_torque_rel_error"):
        vals = [p[k] for p in per if p[k] is not None]
        out[k] = float(np.median(vals)) if vals else None
    peaks = [p["peak_torque_ratio_oracle"] for p in per if p["peak_torque_ratio_oracle"] is not None]
    out["peak_torque_ratio_oracle_max"] = float(max(peaks)) if peaks else None
    sats = [p["saturated_fraction"] for p in per if p["saturated_fraction"] is not None]
    out["saturated_fraction"] = float(np.mean(sats)) if sats else None
    walked = all(p["walk"]["steps"] >= p["walk"]["of"] for p in per)
    out["oracle_plants"] = len(per)
    out["walk_rate_oracle_plants"] = (sum(p["walk"]["steps"] >= p["walk"]["of"] for p in per) / len(per)
                                      if per else None)
    g = FAMILY_GOALS
    out["core_goals_met"] = bool(per and walked and len(ratios) == len(per) and len(peaks) == len(per)
                                 and out["loss_ratio_exact"] <= g["loss_ratio_exact"]
                                 and out["peak_torque_ratio_oracle_max"] <= g["peak_torque_ratio_oracle"]
                                 and out["saturated_fraction"] is not None
                                 and out["saturated_fraction"] <= g["saturated_fraction"])
    out["core_goals_met_plants"] = sum(p["core_goals_met"] for p in per)
    if env_kwargs.get("law", "io") != "io":  # a model for the CLF-QP: its goal on every plant (issue 42, item 6)
        from .quality import QP_GOALS

        qp = [p["rms_y_ratio_oracle"] for p in per]
        out["rms_y_ratio_oracle"] = float(max(qp)) if qp and all(r is not None for r in qp) else None
        out["rms_y_ratio_oracle_median"] = (float(np.median([r for r in qp if r is not None]))
                                            if any(r is not None for r in qp) else None)
        out["core_goals_met"] = bool(per and walked and out["rms_y_ratio_oracle"] is not None
                                     and out["rms_y_ratio_oracle"] <= QP_GOALS["rms_y_ratio_oracle"])
    rigid_of = {id(p): r for p, r in zip(per, rigid)}
    out["per_plant"] = [{"plant": kw_p.get("plant"), "scale": kw_p["scale"], "walk_20": p["walk"]["steps"],
                         "oracle_walk_20": p["oracle_walk_steps"], "counted": id(p) in rigid_of,
                         "loss_ratio_exact": rigid_of.get(id(p)),
                         "peak_torque_ratio_oracle": p["peak_torque_ratio_oracle"],
                         "saturated_fraction": p["saturated_fraction"]}
                        for kw_p, p in zip(every_settings, every)]
    return out


def family_walk_score(score: dict, oracle_walked: list[int], max_steps: int | None = None) -> dict:
    """:func:`rl.walk_eval.walk_score`'s result on a plant family, judged as issue 27's goal is stated: on
    the plants where the oracle walks. ``success`` when every start the oracle walks ``max_steps`` is walked
    as far (a start the policy was not walked from, after a fall from x+, counts as a fall); the former
    criterion, every start walked, is kept as ``success_all_starts``, and ``oracle_walked`` beside it;
    ``total`` (the ranking of non-walkers) counts the steps of those starts, ``total_all_starts`` every one
    (``max_steps`` defaults to :data:`rl.walk_eval.WALK_STEPS`)."""
    if max_steps is None:
        from .walk_eval import WALK_STEPS

        max_steps = WALK_STEPS
    walked = list(score["walked"]) + [0] * (len(oracle_walked) - len(score["walked"]))
    needed = [w for w, o in zip(walked, oracle_walked) if o >= max_steps]
    return dict(score, success=bool(needed) and min(needed) >= max_steps, total=int(sum(needed)),
                total_all_starts=int(score["total"]) if "total" in score else int(sum(score["walked"])),
                success_all_starts=bool(score["success"]), oracle_walked=list(map(int, oracle_walked)))


def _walk_loss(act: Callable, env_kwargs: dict, steps: int = 20, plants: list[str | None] | None = None) -> dict:
    """The training loss (mean per period, the env's own loss metric), completed steps, peak |u|
    [N m] and the fraction of saturated action components of a walk of ``steps`` steps from x+; on a family,
    over the validation plants (those whose ``plant`` text is in ``plants`` if given: the ones the oracle walks)."""
    import numpy as np

    from .quality import rollout

    kw = env_kwargs
    if kw.get("plant_family") is not None:  # the median over the validation plants
        settings = [kw_p for kw_p in validation_settings(kw) if plants is None or kw_p.get("plant") in plants]
        per = [_walk_loss(act, kw_p, steps) for kw_p in settings or validation_settings(kw)]
        losses = [p["loss"] for p in per if p["loss"] is not None]
        sats = [p["saturated_fraction"] for p in per if p["saturated_fraction"] is not None]
        return {"loss": float(np.median(losses)) if losses else None, "walk20": min(p["walk20"] for p in per),
                "peak_torque_20": max(p["peak_torque_20"] for p in per),
                "saturated_fraction": float(np.mean(sats)) if sats else None}
    hold = _hold_of(act, kw)
    r = rollout(kw["gait"], float(kw.get("scale", 1.0)), steps=steps, hold=hold, action=act,
                torque_limit=kw.get("torque_limit"), epsilon=kw.get("epsilon", 0.1), a=kw.get("a", 0.9),
                agent_period=kw.get("agent_period", 0.01), loss_metric=kw.get("loss_metric", "output"),
                plant=kw.get("plant"), law=kw.get("law", "io"),
                base=kw.get("base", "io"))  # the card's plant and controller
    return {"loss": float(r.loss.mean()) if r.loss.size else None, "walk20": r.steps,
            "peak_torque_20": r.peak_torque,
            "saturated_fraction": float(np.mean(np.abs(r.actions) > 0.99)) if r.actions.size else None}


hold_of = _hold_of
"""state -> held input of an actor on an environment's action map (public name of :func:`_hold_of`)."""
