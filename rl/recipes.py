"""Training recipes for ``RabbitIO-v0``: named, frozen presets and the one function that trains them.

A :class:`Recipe` is everything that made a shipped policy, as one frozen dataclass whose
defaults are the method (CleanRL's ``Args`` is the model): the environment
(:class:`rl.env_config.EnvConfig`: the setting -- gait, plant, training torque limit -- and the
reward and action map), the learner (:class:`rl.ddpg_config.DDPGConfig`), the step budget and
the walking evaluation that selects the checkpoint; variants derive with :meth:`Recipe.replace`.  :func:`train_recipe` trains
one seed of a recipe into a run directory (resumable), evaluating the deterministic policy every
``eval_every`` steps by walking (:func:`rl.walk_eval.walk_score`) and by the paper's loss on a
20-step walk (:func:`rl.quality.rollout`), and keeps the best policy so far as ``best.pt`` /
``best.json`` (a shippable policy pair).  It is what ``python -m rl train --recipe NAME``,
``python -m rl train --recipe NAME --seeds 0-2`` and ``scripts/train_rabbit_policies.py`` run.

=========  ========================================================================
recipe     setting
=========  ========================================================================
scale1.5   masses and inertias x 1.5, no torque limit in training (paper Fig. 2)
scale3     masses and inertias x 3, no torque limit in training (paper Fig. 2)
sat45      nominal plant, |u_i| <= 45 N m in training (paper Fig. 3)
=========  ========================================================================

All on the ``rl_trajectory1`` gait with epsilon 0.1 and a 10 ms agent period.  Each recipe's
``changes`` lists, one line each, how it departs from the paper (``docs/rl_results.md`` holds
the ablation row of each).  ``LEGACY`` holds the recipes of the policies shipped before (for
the ablation).

Checkpoint selection (:func:`selection_key`): an evaluation *walks* when the policy walks 200
steps from x+ and from ``perturbed`` perturbed starts (on a plant family, each start on its own
validation plant, those the oracle walks: :func:`family_walk_score`); among walking evaluations
the one that meets the 20-step core goals (in the measures the goals are stated in; on a family
:func:`family_measures`, on the validation plants the oracle walks), then the one that meets
more of them (:func:`goals_met_count`), then the one with the smallest loss against the plant's
held exact correction in the paper's output metric, then the smallest training loss; before the
first walker, the one that walked most. A correction read as the
CLF-QP's model (``law`` ``clf-qp[-contact]``, issue 28) ranks by the RMS ||y|| of its 20-step walk
against the CLF-QP of the same law on the plant's model in place of that loss.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .ddpg_config import DDPGConfig
from .env_config import EnvConfig

__all__ = ["Recipe", "RECIPES", "LEGACY", "get_recipe", "train_recipe", "recipe_names",
           "selection_key", "RecipeError", "TRAINING_GAIT", "check_run_dir", "METHOD_ENV", "LEARNER",
           "SETTING_FIELDS", "PLANT_FIELDS", "RUN_FIELDS", "RunLock", "check_seeds_dir", "write_json_atomic",
           "RUN_MARKER", "SEEDS_MARKER", "LOCK_NAME", "VALIDATION_SEED", "VALIDATION_PLANTS",
           "validation_settings", "family_measures", "family_walk_score", "goals_met_count", "EXPERIMENTS", "FAMILY_GOALS", "WARM_STARTS"]

TRAINING_GAIT = "rl_trajectory1"
"""The gait every recipe trains on (the paper's trajectory 1)."""


class RecipeError(ValueError):
    """An unknown recipe, or a run directory that belongs to another recipe."""


SETTING_FIELDS = ("gait", "scale", "torque_limit", "epsilon")
"""The :class:`rl.env_config.EnvConfig` fields that make a recipe's *setting* (the paper's
experiment), as against its method (reward, action map, episodes, noise)."""

PLANT_FIELDS = ("plant", "plant_family", "plant_seed")
"""The setting's plant fields besides ``scale`` (in :attr:`Recipe.setting` when not default)."""

RUN_FIELDS = ("env_id", "env_kwargs", "seed", "total_steps", "eval_every", "checkpoint_every", "log_every")
"""The :class:`rl.ddpg_config.DDPGConfig` fields a recipe sets per run (:meth:`Recipe.config`), so
its learner leaves them at their defaults."""


def _json_value(name: str, value: Any) -> Any:
    """A field value of an environment config in JSON form (plant objects as their dicts)."""
    if hasattr(value, "to_dict") and name in ("plant", "plant_family"):
        value = value.to_dict()
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError):
        raise RecipeError(f"Recipe.env.{name} must be a JSON value (a recipe names its gait and plant "
                          f"as text or dicts), got {type(value).__name__}") from None


def _frozen(value: Any) -> Any:
    """JSON lists as tuples (so that configs read back from JSON compare equal)."""
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    if isinstance(value, dict):
        return {k: _frozen(v) for k, v in value.items()}
    return value


def _env_dict(env: EnvConfig) -> dict:
    """Every field of an environment config, JSON-safe."""
    return {f.name: _json_value(f.name, getattr(env, f.name)) for f in dataclasses.fields(EnvConfig)}


def _canonical_env(env: EnvConfig) -> EnvConfig:
    return EnvConfig(**{k: _frozen(v) for k, v in _env_dict(env).items()})


def _learner_dict(ddpg: DDPGConfig) -> dict:
    """The learner's fields of a DDPG config (the run fields left out)."""
    return {k: v for k, v in ddpg.to_dict().items() if k not in RUN_FIELDS}


METHOD_ENV = EnvConfig(gait=TRAINING_GAIT, epsilon=0.1, alive_bonus=0.0, fall_penalty=0.0, contact_weight=0.0,
                       loss_transform="log", loss_metric="torque", action_penalty=0.1, episode="walk",
                       max_steps=10, init_noise=(0.03, 0.15))
"""The environment of the method (issue 19) on the nominal plant: the paper's loss, in torque units, as a
one-period contextual bandit, log-scaled, on the policy's own walks, with a prior toward the smallest
alpha on the part of the action the loss does not identify."""

LEARNER = DDPGConfig(batch_size=64, learning_starts=1000, warmup_random=False, actor_zero_init=True,
                     normalize_obs=True, noise_sigma=0.1, actor_lr=1e-4, critic_lr=1e-3, tau=0.005,
                     gamma=0.0, eval_episodes=1, progress=False)
"""The learner of the method (DDPG 400-300 ReLU, the paper's), discount 0: the changes from
DDPGConfig's generic defaults that RABBIT needs (no random warm-up: random corrections make it fall at
once)."""

_CHANGES = (
    "the loss in torque units, ||(L_gL_f y)^-1 (v - ydd)||^2 with the model's decoupling matrix: "
    "on a uniformly scaled plant exactly the added torque's error ||du* - du||^2 / s^2; the "
    "paper's ||v - ydd||^2 weighs torque errors by the singular values of L_gL_f y (a factor "
    "of ~40 apart on the gait), so it barely sees the weakest direction",
    "discount 0: the loss of one agent period is the whole return (a contextual bandit); its "
    "greedy optimum is the exact correction",
    "no alive bonus, no fall penalty: the reward is the loss alone",
    "the loss log-scaled, -log10(min(l/c, 4) + 1e-4): each factor of ten toward the exact "
    "correction is worth as much as the first",
    "a penalty 0.1 ||a_alpha||^2 on the 16 alpha components of the action: a prior toward the "
    "smallest alpha on the part of the action the loss does not identify",
    "episodes of up to 10 steps (the paper: one step), from x+ perturbed by 0.03 rad and 0.15 "
    "rad/s (3 x the environment's default): the start states include the policy's own "
    "post-impact states and a wider neighbourhood of the orbit",
    "the actor starts at the box centre (no correction) and explores with Gaussian noise from the "
    "first step (no random warm-up)",
)


@dataclass(frozen=True)
class Recipe:
    """A named training preset of ``RabbitIO-v0``: one frozen dataclass whose defaults are the method.

    ``Recipe(name=...)`` is the method of the shipped mismatch recipes on the nominal plant; a
    recipe changes its setting with ``env=replace(METHOD_ENV, scale=3.0)``, and :meth:`replace`
    derives variants (``rec.replace(env={"action_penalty": 0.0})`` merges into the environment).
    Equal recipes compare equal however they were made (from Python or read back from JSON).
    """

    name: str = "method"
    """The recipe's name (the shipped policy's name for the three shipped ones)."""
    env: EnvConfig = field(default_factory=lambda: METHOD_ENV)
    """The environment: the setting (gait, plant, torque limit, epsilon) and the method (reward terms,
    action map, episodes, noise); every field a JSON value."""
    ddpg: DDPGConfig = field(default_factory=lambda: LEARNER)
    """The learner; its run fields (:data:`RUN_FIELDS`) stay at their defaults (:meth:`config` sets them)."""
    steps: int = 60_000
    """Environment-step budget of one seed."""
    eval_every: int = 5_000
    """Walking evaluation (and checkpoint) every this many environment steps."""
    perturbed: int = 4
    """Perturbed starts of the walking evaluation (besides x+)."""
    stop_after_walker: int | None = None
    """Stop this many steps after the first walking evaluation (None: use the whole budget)."""
    changes: tuple[str, ...] = _CHANGES
    """One line per departure from the paper's method."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise RecipeError(f"Recipe.name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.env, EnvConfig):
            raise RecipeError(f"Recipe.env must be an rl.env_config.EnvConfig, got {type(self.env).__name__} "
                              "(Recipe.from_dict reads the JSON form; replace(env={...}) merges a dict)")
        if not isinstance(self.ddpg, DDPGConfig):
            raise RecipeError(f"Recipe.ddpg must be an rl.ddpg_config.DDPGConfig, got {type(self.ddpg).__name__} "
                              "(Recipe.from_dict reads the JSON form; replace(ddpg={...}) merges a dict)")
        object.__setattr__(self, "env", _canonical_env(self.env))
        default = DDPGConfig()
        for key in RUN_FIELDS:
            if getattr(self.ddpg, key) != getattr(default, key):
                raise RecipeError(f"Recipe.ddpg.{key} is set per run by the recipe (steps, eval_every, the "
                                  "seed and the environment): leave it at its default")
        for name in ("steps", "eval_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise RecipeError(f"Recipe.{name} must be a positive integer, got {v!r}")
        if isinstance(self.perturbed, bool) or not isinstance(self.perturbed, int) or self.perturbed < 0:
            raise RecipeError(f"Recipe.perturbed must be a non-negative integer, got {self.perturbed!r}")
        s = self.stop_after_walker
        if s is not None and (isinstance(s, bool) or not isinstance(s, int) or s < 0):
            raise RecipeError(f"Recipe.stop_after_walker must be None or a non-negative integer, got {s!r}")
        if isinstance(self.changes, str):
            raise RecipeError("Recipe.changes must be a sequence of lines, got one string")
        object.__setattr__(self, "changes", tuple(str(c) for c in self.changes))

    @property
    def setting(self) -> dict:
        """The setting: gait, scale, torque limit and epsilon (and the plant fields that are set)."""
        out = {k: _json_value(k, getattr(self.env, k)) for k in SETTING_FIELDS}
        default = EnvConfig()
        out.update({k: _json_value(k, getattr(self.env, k)) for k in PLANT_FIELDS
                    if getattr(self.env, k) != getattr(default, k)})
        return out

    def env_changes(self) -> dict:
        """The method's environment fields that differ from :class:`EnvConfig`'s defaults (the setting left out)."""
        default = _env_dict(EnvConfig())
        return {k: v for k, v in _env_dict(self.env).items()
                if v != default[k] and k not in SETTING_FIELDS + PLANT_FIELDS}

    def env_kwargs(self) -> dict:
        """The environment's keyword arguments: the setting, then the fields that differ from the defaults."""
        default = _env_dict(EnvConfig())
        changed = {k: v for k, v in _env_dict(self.env).items() if v != default[k]}
        return {**self.setting, **changed}

    def config(self, seed: int = 0, steps: int | None = None) -> DDPGConfig:
        """The :class:`rl.ddpg_config.DDPGConfig` of one seed."""
        return dataclasses.replace(self.ddpg, env_id="RabbitIO-v0", env_kwargs=self.env_kwargs(), seed=int(seed),
                                   total_steps=int(steps or self.steps), eval_every=self.eval_every,
                                   checkpoint_every=self.eval_every, log_every=min(1000, self.eval_every))

    def replace(self, **changes: Any) -> "Recipe":
        """A copy with some fields replaced; an ``env=`` or ``ddpg=`` dict is merged into the current one
        (unknown names refused), a config replaces it."""
        env = changes.pop("setting", None)  # the setting's keys are environment fields
        if env is not None:
            changes["env"] = {**env, **changes.get("env", {})} if isinstance(changes.get("env", {}), dict) else None
            if changes["env"] is None:
                raise RecipeError("Recipe.replace: give setting= and env= as dicts, or env= as an EnvConfig alone")
        if isinstance(changes.get("env"), dict):
            try:
                changes["env"] = EnvConfig.of({**_env_dict(self.env), **changes["env"]})
            except ValueError as exc:
                raise RecipeError(f"Recipe.env: {exc}") from None
        if isinstance(changes.get("ddpg"), dict):
            try:
                changes["ddpg"] = DDPGConfig.from_dict({**self.ddpg.to_dict(), **changes["ddpg"]})
            except (TypeError, ValueError) as exc:
                raise RecipeError(f"Recipe.ddpg: {exc}") from None
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-safe form (stored in run directories and policy cards): every environment and learner field."""
        return {"name": self.name, "env": _env_dict(self.env), "ddpg": _learner_dict(self.ddpg),
                "steps": self.steps, "eval_every": self.eval_every, "perturbed": self.perturbed,
                "stop_after_walker": self.stop_after_walker, "changes": list(self.changes)}

    @classmethod
    def from_dict(cls, data: dict) -> "Recipe":
        """The recipe of :meth:`to_dict` output, or of the form stored before the recipe was typed
        (``setting``, ``env`` and ``ddpg`` dicts of changes, as the shipped cards hold it); unknown keys
        raise :class:`RecipeError`."""
        if not isinstance(data, dict):
            raise RecipeError(f"a recipe must be a JSON object, got {type(data).__name__}")
        data = dict(data)
        names = {f.name for f in dataclasses.fields(cls)}
        legacy = "setting" in data
        unknown = set(data) - names - ({"setting"} if legacy else set())
        if unknown:
            raise RecipeError(f"unknown Recipe fields: {sorted(unknown)}")
        env, ddpg = data.pop("env", {}), data.pop("ddpg", {})
        setting = data.pop("setting", {})
        for key, value in (("setting", setting), ("env", env), ("ddpg", ddpg)):
            if not isinstance(value, dict):
                raise RecipeError(f"Recipe.{key} must be a JSON object, got {type(value).__name__}")
        if legacy:  # changes over the environment's defaults and over DDPGConfig's (eval_episodes 1, no bar)
            env = {**setting, **env}
            ddpg = {"eval_episodes": 1, "progress": False, **ddpg}
        # a field missing from the stored form (added to EnvConfig after it was written) has its default, as the
        # environment of that time behaved; unknown fields are refused by EnvConfig.of
        try:
            env_config = EnvConfig.of({k: _frozen(v) for k, v in env.items()})
        except (TypeError, ValueError) as exc:
            raise RecipeError(f"Recipe.env: {exc}") from None
        try:
            learner = DDPGConfig.from_dict(ddpg)
        except (TypeError, ValueError) as exc:
            raise RecipeError(f"Recipe.ddpg: {exc}") from None
        if "changes" in data and isinstance(data["changes"], list):
            data["changes"] = tuple(data["changes"])
        try:
            return cls(env=env_config, ddpg=learner, **data)
        except TypeError as exc:
            raise RecipeError(f"Recipe: {exc}") from None

    @classmethod
    def from_config(cls, config: DDPGConfig, perturbed: int = 4, name: str = "custom") -> "Recipe":
        """A recipe that trains exactly ``config`` (a :class:`rl.ddpg_config.DDPGConfig` of RabbitIO-v0)."""
        try:
            env = EnvConfig.of(dict(config.env_kwargs))
        except ValueError as exc:
            raise RecipeError(str(exc)) from None
        learner = dataclasses.replace(config, **{k: getattr(DDPGConfig(), k) for k in RUN_FIELDS})
        return cls(name=name, env=env, ddpg=learner, steps=int(config.total_steps),
                   eval_every=int(config.eval_every or config.total_steps), perturbed=int(perturbed), changes=())


# torque saturation without mismatch (sat45): the exact correction is zero and what keeps the
# robot up under 45 N m is a matter of many periods, not one, so the discount, the alive bonus
# and the fall penalty stay (a one-period bandit found a walker at 10 k steps and lost it again)
_SAT_ENV = dataclasses.replace(METHOD_ENV, torque_limit=45.0, alive_bonus=1.0, fall_penalty=20.0,
                               contact_weight=1.0, loss_transform="clip", init_noise=EnvConfig().init_noise)
_SAT_CHANGES = (
    _CHANGES[0],
    "discount 0.9 with an alive bonus 1 and a fall penalty 20 (the paper gives neither its "
    "discount nor R_e): under saturation staying up is a many-period matter",
    "the reward's contact terms (weight 1): a stance force near the end of the friction cone or "
    "a normal force below a fifth of the weight is penalized",
    _CHANGES[4],
    "episodes of up to 10 steps (the paper: one step): the start states include the policy's "
    "own post-impact states",
    _CHANGES[6],
)

RECIPES: dict[str, Recipe] = {
    "scale1.5": Recipe(name="scale1.5", env=dataclasses.replace(METHOD_ENV, scale=1.5), steps=25_000),
    "scale3": Recipe(name="scale3", env=dataclasses.replace(METHOD_ENV, scale=3.0), steps=40_000),
    "sat45": Recipe(name="sat45", env=_SAT_ENV, ddpg=dataclasses.replace(LEARNER, gamma=0.9), steps=40_000,
                    changes=_SAT_CHANGES),
}
"""The recipes of the shipped policies (``rl/policies/NAME.json`` names its recipe)."""

# the environment's defaults (gamma 0.9, clipped loss, alive bonus 1, fall penalty 20, one-step episodes)
_LEGACY_ENV = EnvConfig(gait=TRAINING_GAIT, epsilon=0.1)
_LEGACY_DDPG = dataclasses.replace(LEARNER, gamma=0.9)
LEGACY: dict[str, Recipe] = {
    "scale1.5-v1": Recipe(name="scale1.5-v1", env=dataclasses.replace(_LEGACY_ENV, scale=1.5), ddpg=_LEGACY_DDPG,
                          steps=300_000, stop_after_walker=0, changes=()),
    "scale3-v1": Recipe(name="scale3-v1", env=dataclasses.replace(_LEGACY_ENV, scale=3.0, contact_weight=1.0),
                        ddpg=_LEGACY_DDPG, steps=300_000, stop_after_walker=0, changes=()),
    "sat45-v1": Recipe(name="sat45-v1", env=dataclasses.replace(_LEGACY_ENV, torque_limit=45.0, contact_weight=1.0),
                       ddpg=_LEGACY_DDPG, steps=300_000, stop_after_walker=0, changes=()),
}
"""The recipes of the policies shipped before issue 19 (gamma 0.9, clipped loss, alive bonus 1,
fall penalty 20; scale3 and sat45 with the contact terms): the ablation's baseline."""


VALIDATION_SEED = 10_000
"""The plant seed of a family recipe's checkpoint selection: its validation plants (no page tests on it;
``docs/family_quality.md`` uses 2027)."""

VALIDATION_PLANTS = 4
"""Validation plants of a family recipe's selection (the first of :data:`VALIDATION_SEED`'s stream)."""


_QP_IN_THE_LOOP = ("the CLF-QP in the loop (law clf-qp): the QP, solved every 1 ms in the compiled loop, reads the "
                   "action's correction as its model (A_hat^-1 = A^-1 + alpha, A_hat^-1 b_hat = A^-1 b - beta), and the "
                   "loss is that model's error on the plant under the QP's own torque, "
                   "||A^-1 (b_hat + A_hat u - ydd)||^2 (issue 28)")

_FAMILY_FIELDS = ("scale=1:4,torso_scale=0.7:1.3,femur_scale=0.7:1.3,tibia_scale=0.7:1.3,torso_com_shift=-0.05:0.05,"
                  "payload_mass=0:5,joint_damping=0:2,actuator_lag=0:0.01")  # rl.family_quality.UNCERTAIN_ROBOT
def _family_recipe(name: str, base: str, change: str) -> Recipe:
    """A family recipe of issue 27: the method on a plant of the uncertain robot's family per episode, its
    correction inside ``base``, 40 000 steps, the method's changes and this one."""
    return Recipe(name=name, env=dataclasses.replace(METHOD_ENV, plant_family=_FAMILY_FIELDS, base=base),
                  steps=40_000, changes=_CHANGES + (change,))


def _family_tuning_recipe(name: str, base: str, change: str) -> Recipe:
    """:func:`_family_recipe` at fine-tuning rates, for a base that already meets the family goals."""
    rec = _family_recipe(name, base, change)
    return dataclasses.replace(
        rec, ddpg=dataclasses.replace(LEARNER, noise_sigma=0.03, actor_lr=1e-5), steps=20_000, eval_every=2_500,
        changes=rec.changes + (
            "fine-tuning rates (exploration sigma 0.03, actor learning rate 1e-5, scale3-qp155cq's) and 20 000 "
            "steps evaluated every 2 500, so that the residual grows from zero slowly and each evaluation sees "
            "whether it still helps: family-adaptive-inertial's checkpoints, at the method's rates, lost 1.84-12.4 "
            "x the held exact correction's against their zero correction's 1.46",))


_QP_LIMIT_CURRICULUM = (("scale3-qp165", "scale3-qp", 165.0, 0.0), ("scale3-qp155L", "scale3-qp165", 155.0, 0.0),
                        ("scale3-qp165c", "scale3-qp", 165.0, 1.0), ("scale3-qp155c", "scale3-qp165c", 155.0, 1.0))
"""Issue 28's torque-limit curriculum for the RL-enhanced CLF-QP: (recipe, the recipe whose selected agent it
starts from, limit [N m], contact_weight)."""


def _qp_limit_recipe(name: str, parent: str, limit: float, contact_weight: float, *, law: str = "clf-qp",
                     actor_lr: float = 3e-5, steps: int = 20_000, why: tuple[str, ...] = ()) -> Recipe:
    """A stage of :data:`_QP_LIMIT_CURRICULUM`: ``scale3-qp``'s recipe under a torque limit (``law`` the QP in the
    loop, ``actor_lr`` and ``steps`` the learner's; ``why`` the reasons of what differs from the stages)."""
    reference = "clf-qp-oracle's" if law == "clf-qp" else "clf-qp-oracle-contact's (the rows on the plant's model)"
    in_loop = _QP_IN_THE_LOOP if law == "clf-qp" else _QP_IN_THE_LOOP.replace(
        "(law clf-qp)", "with its contact rows (law clf-qp-contact)")
    learner = ("exploration sigma 0.03 and actor learning rate 3e-5 (scale3-qp's)" if actor_lr == 3e-5 else
               f"exploration sigma 0.03 (scale3-qp's) and actor learning rate {actor_lr:g}")
    changes = [in_loop,
               f"a curriculum over the torque limit (issue 28): {limit:g} N m in the loop, started from the selected "
               f"agent of {parent} (the same "
               "seed); scale3-qp walks 50 steps at 170 N m and falls in its 10th step at 165, its 4th at 155, so "
               "each stage starts from an agent that walks most of the training episodes' 10 steps",
               f"the log's floor at 1e-7 of the uncorrected loss, an agent period of 1 ms, {learner}",
               "evaluated every 2 500 steps (with the QP in the loop the agent swings between walkers and fallers "
               f"from one evaluation at 5 000 to the next), selected by RMS ||y|| against the {reference}"]
    if contact_weight:
        changes.append(f"the contact terms of the reward (contact_weight {contact_weight:g}, margin 0.8): the "
                       "learned model's CLF-QP falls on the friction cone at 155-165 N m, where the oracle's "
                       "does not")
    return Recipe(name=name, env=dataclasses.replace(METHOD_ENV, scale=3.0, law=law, agent_period=0.001,
                                                     loss_floor=1e-7, torque_limit=limit,
                                                     contact_weight=contact_weight),
                  ddpg=dataclasses.replace(LEARNER, noise_sigma=0.03, actor_lr=actor_lr), steps=steps,
                  eval_every=2_500, changes=_CHANGES + tuple(changes) + why)


EXPERIMENTS: dict[str, Recipe] = {
    "family-dr": Recipe(name="family-dr", env=dataclasses.replace(METHOD_ENV, plant_family=_FAMILY_FIELDS),
                        steps=40_000, changes=_CHANGES + (
                            "domain randomization: a plant of the uncertain robot's family per episode (issue 27), "
                            "the 14 states alone in the observation (no plant information); selected on the "
                            f"first {VALIDATION_PLANTS} plants of seed {VALIDATION_SEED}",)),
    "family-adaptive": _family_recipe(
        "family-adaptive", "adaptive",
        "the uncertain robot's family (issue 27), a plant per episode, with the correction "
        "inside the adaptive IO controller (base adaptive): u = s_hat (u_IO + alpha v + "
        "beta), s_hat the plant's mass scale estimated online by least squares every agent "
        "period; a plant whose masses are s times another's moves under u as the other "
        "under u / s, so the policy learns the residual mismatch of the plant divided by "
        "its mass scale (per-link, payload, damping, lag), the 14 states alone in the "
        "observation; the action box that of a 50 % mismatch; selected on the first "
        f"{VALIDATION_PLANTS} plants of seed {VALIDATION_SEED}"),
    "family-adaptive-damping": _family_recipe(
        "family-adaptive-damping", "adaptive-damping",
        "the uncertain robot's family (issue 27), a plant per episode, with the correction inside the adaptive "
        "IO controller that also estimates the joint damping (base adaptive-damping): u = s_hat (u_IO + alpha v "
        "+ beta) + b_hat dq_a, s_hat and b_hat estimated online by least squares every agent period (the "
        "family's damping, 0-2 N m s/rad, is the largest part of the mass scale's error against the exact "
        "correction); the policy learns the residual of the plant divided by its mass scale, the 14 states "
        "alone in the observation; the action box that of a 50 % mismatch; selected on the first "
        f"{VALIDATION_PLANTS} plants of seed {VALIDATION_SEED}"),
    "family-adaptive-inertial": _family_recipe(
        "family-adaptive-inertial", "adaptive-inertial",
        "the uncertain robot's family (issue 27), a plant per episode, with the correction inside the adaptive "
        "IO controller of the estimated inertial parameters (base adaptive-inertial: the nine m, m c, J, the "
        "damping and the motor lag estimated online by least squares from the pinned stance dynamics every agent "
        "period, u = IO of the estimated model + s_hat (alpha v + beta)); on a plant without a lag the base is "
        "near its held exact correction, so the residual's job is what the rigid model leaves: the lag and the "
        "impacts; the 14 states alone in the observation; the action box that of a 50 % mismatch; selected on "
        f"the first {VALIDATION_PLANTS} plants of seed {VALIDATION_SEED}"),
    "family-adaptive-inertial-obs": _family_recipe(
        "family-adaptive-inertial-obs", "adaptive-inertial-obs",
        "family-adaptive-inertial with the base's estimate in the observation (base adaptive-inertial-obs: the "
        "14 states, then log s_hat, b_hat / 2 N m s/rad, the lag / 10 ms and the estimate's age, min(updates, "
        "10) / 10, as of the sample before): the policy knows which plant it is on as far as the least squares "
        "does, and when the estimate is still the model's (the first periods of a walk)"),
    "family-adaptive-inertial-s2": _family_tuning_recipe(
        "family-adaptive-inertial-s2", "adaptive-inertial-s2",
        "the correction inside the adaptive IO controller of the estimated inertial parameters started from a "
        "uniform scale of 2 (base adaptive-inertial-s2, the controller adaptive-io-inertial-s2, which meets the "
        "four family goals with no correction); the 14 states alone in the observation"),
    "family-adaptive-inertial-s2-obs": _family_tuning_recipe(
        "family-adaptive-inertial-s2-obs", "adaptive-inertial-s2-obs",
        "family-adaptive-inertial-s2 with the base's estimate in the observation (as "
        "family-adaptive-inertial-obs): on a plant without a lag the base is near its held exact correction "
        "and the loss has nothing to gain; with a lag, a residual of the states alone cannot tell a lagging "
        "plant from a rigid one, the estimate's lag can"),
    "family-box100": _family_tuning_recipe(
        "family-box100", "adaptive-inertial-s2-obs",
        "family-adaptive-inertial-s2-obs (the correction inside adaptive-io-inertial-s2, its estimate observed) "
        "with a penalty on beta, the torque the correction adds along the orbit (beta_penalty 10 on the "
        "normalized action's ||a_beta||^2; the method's 0.1 on alpha kept): a prior toward the base, which "
        "meets the four family goals with no correction, so that the residual grows only where it buys "
        "loss (the sweep of the weight behind 10, seed 0 at 0, 1 and 10, is in the recipes' docstring)",
        ).replace(env={"beta_penalty": 10.0}),
    "scale3-model": Recipe(name="scale3-model", env=dataclasses.replace(METHOD_ENV, scale=3.0, v_noise=2.0,
                                                                          action_penalty=0.0),
                           steps=40_000, changes=tuple(c for c in _CHANGES if not c.startswith("a penalty")) + (
                               "exploration in v (v_noise 2 rad/s^2, a fresh Gaussian offset of the virtual input "
                               "each period) and no penalty on alpha: along the closed loop's orbit v is about 0, "
                               "so the loss sees alpha v + beta only through beta and leaves alpha free (the "
                               "shipped scale3's alpha is 94 % off the exact one); with random v the loss "
                               "identifies alpha, and the correction becomes a model of the output dynamics, "
                               "which the RL-enhanced CLF-QP reads (issue 28)",)),
    "sat40": dataclasses.replace(RECIPES["sat45"], name="sat40", env=dataclasses.replace(_SAT_ENV, torque_limit=40.0),
                                 changes=_SAT_CHANGES + ("the limit 40 N m (issue 27: past sat45's 45 N m; sat45 "
                                                         "walks 200 steps at 42 N m, not at 40)",)),
    "scale8": Recipe(name="scale8", env=dataclasses.replace(METHOD_ENV, scale=8.0), steps=10_000, eval_every=2_500,
                     changes=_CHANGES + (
                         "a curriculum over the scale (issue 27, past the paper's limitation): started from the "
                         "selected agent of scale3 (the same seed), then trained at scale 8, where the original IO "
                         "controller falls 34 % into its first step; the action box is sized by the plant's scale "
                         "((s - 1) times the model's correction), so the normalized exact correction is the same "
                         "at every uniform scale and scale3's actor is one for scale 8 from the first step",)),
    "scale3-qp10": Recipe(name="scale3-qp10", env=dataclasses.replace(METHOD_ENV, scale=3.0, law="clf-qp"),
                          steps=40_000, changes=_CHANGES + (_QP_IN_THE_LOOP,)),
    "scale3-qp": Recipe(name="scale3-qp", env=dataclasses.replace(METHOD_ENV, scale=3.0, law="clf-qp",
                                                                    agent_period=0.001, loss_floor=1e-7),
                        ddpg=dataclasses.replace(LEARNER, noise_sigma=0.03, actor_lr=3e-5), steps=40_000,
                        changes=_CHANGES + (
                            _QP_IN_THE_LOOP,
                            "started from the selected agent of scale3-qp10 (the same recipe at a 10 ms agent "
                            "period), then an agent period of 1 ms, the QP's: a model held for 10 ms lags the state "
                            "(the exact model held so tracks 5.9 x worse than the CLF-QP on the plant's model at "
                            "scale 3); from scratch at 1 ms a walker took the whole 40 000 steps",
                            "the log's floor at 1e-7 of the uncorrected loss (the method's 1e-4 is 35 x the exact "
                            "model's loss here, 0.027 against 0.93: below it the reward cannot tell models apart)",
                            "fine-tuning: exploration sigma 0.03 and actor learning rate 3e-5 (from 0.1 and 1e-4)",)),
    "scale3-qp155": Recipe(name="scale3-qp155", env=dataclasses.replace(METHOD_ENV, scale=3.0, law="clf-qp",
                                                                          agent_period=0.001, loss_floor=1e-7,
                                                                          torque_limit=155.0),
                           ddpg=dataclasses.replace(LEARNER, noise_sigma=0.03, actor_lr=3e-5), steps=20_000,
                           changes=_CHANGES + (
                               _QP_IN_THE_LOOP,
                               "started from the selected agent of scale3-qp, then the paper's 155 N m limit in the "
                               "loop: scale3-qp (trained without a limit) falls within 4 steps at 155 N m, where the "
                               "saturated QP asks the model for torques it never saw",
                               "the log's floor at 1e-7 of the uncorrected loss, an agent period of 1 ms, exploration "
                               "sigma 0.03 and actor learning rate 3e-5 (scale3-qp's)",)),
    **{name: _qp_limit_recipe(name, parent, limit, weight) for name, parent, limit, weight in _QP_LIMIT_CURRICULUM},
    "scale3-qp155cq": _qp_limit_recipe(
        "scale3-qp155cq", "scale3-qp165c", 155.0, 1.0, law="clf-qp-contact", actor_lr=1e-5, steps=40_000, why=(
            "the contact rows in the loop (the QP keeps the model's stance force in its friction cone and above "
            "a normal-force margin, rows relaxed and counted where infeasible): the agent trains under the QP "
            "it is read by with the rows, and the cone's edge no longer ends its episodes",
            "actor learning rate 1e-5 and 40 000 steps (from 3e-5 and 20 000: scale3-qp155c's evaluations swing "
            "between walkers and fallers; on seed 0, the same stage without the contact rows at 1e-5 selects "
            "0.88 x the clf-qp-oracle's RMS ||y|| without a limit, and falls at 155 N m without the rows)")),
    "scale3-qp135cq": _qp_limit_recipe(
        "scale3-qp135cq", "scale3-qp155cq", 135.0, 1.0, law="clf-qp-contact", actor_lr=1e-5, why=(
            "the next stage below scale3-qp155cq, whose ladder's 140 N m rung is the RL-enhanced IO "
            "controller's (issue 28 asks for less): seeds 0, 1, 2 of scale3-qp155cq complete 50, 6 and 4 steps "
            "at 135 N m and 5, 4 and 3 at 130 with the contact rows, the nearer of the two",
            "at 135 N m the clf-qp-oracle-contact falls in its 7th step from x+, so the tracking ratio has no "
            "reference (None) and the walkers rank by the training loss")),
}
"""Recipes under study, not shipped: ``family-dr`` (issue 27) trains the method on the uncertain robot's family
with no plant information in the observation (the baseline of a family policy; seed 0 shipped in
``rl/policies/experiments``); ``family-adaptive`` and ``family-adaptive-damping`` (issue 27) train it inside the
adaptive IO controller without and with the damping estimate (``base``). Measured on the validation plants, in the
goals' measures (loss against the held exact correction, median, the plants without their lag; largest peak against
the oracle's), the learned residual did not beat its own base: ``family-adaptive`` seed 0 4.01 and 1.48 against
the zero correction's 5.19 and 1.65, ``family-adaptive-damping`` seeds 0 and 1 3.96 / 4.06 and 1.87 / 1.68 against
2.39 and 1.81 (seed 0 shipped, for the family page); its variants with the box of a 20 % mismatch, with and without
the paper's output metric, stopped at 25 000 steps, 2.52-4.64 / 1.71-3.56 and 1.87-2.37.
``family-adaptive-inertial`` and ``family-adaptive-inertial-obs`` train inside the estimator of the inertial
parameters, the damping and the lag (the second with the estimate in the observation); its zero correction walks
4 of the 5 validation starts (the second falls on the friction cone at an impact) with 1.46 and 1.35. Seed 0 of
each, 40 000 steps (8.7 and 8.8 min): the state-only one selects its step 20 000, which walks all 5 starts, with
3.37 and 1.30 (its other checkpoints 1.84-12.4 and 1.19-1.37, each falling on one start); the observing one selects
step 5 000 (all 5 starts, 11.5 and 1.42; its best loss 1.66 with 1.33 at 25 000 falls on one). Neither shipped:
the residual buys the knife-edge impact at the price of the loss. ``family-adaptive-inertial-s2`` and
``family-adaptive-inertial-s2-obs`` train inside the same estimator started from a uniform scale of 2
(``adaptive-io-inertial-s2``, which meets the four family goals on the test plants with no correction), at
fine-tuning rates for 20 000 steps (seed 0, 5.1 and 5.3 min); their zero correction walks 4 of the 5 validation
starts (the second falls at once on an inadmissible impact) with 1.01 and 1.17. The state-only residual never
walks that start (its checkpoints 1.39-4.53 and 1.13-1.28); the observing one walks all five once (step 15 000:
1.89 and 1.28, over the goal's 1.2), its other checkpoints 1.98-49.3 and 1.21-1.40: with a base this near its
exact correction the residual again trades the loss and the peak for one start. The observing one's seed 0 is
shipped for the family page (docs/family_quality.md, the 100 test plants of seed 2027): it walks 83 % of the
plants with the lag (its base 76 %, the oracle 76 %) and every one the oracle walks, with peak p90 1.41 x the
oracle's; without the lag, loss median 2.32 x the held exact correction's (its base 1.11): 2 of the 4 family
goals, its base 4. Its seeds 1 and 2 (5.0 and 4.5 min) select step 20 000 (loss 2.55, largest peak 1.27) and
7 500 (12.9, 1.28), each walking all 5 validation starts; no seed meets the validation goals. Those figures are
of the former selection, which asked the policy to walk every validation start and plant; the second of each is one
the oracle falls on at once (scale 3.28 with a 6.4 ms lag), and the goals are stated on the plants where the oracle
walks. The selection now judges walking and the measures there (:func:`family_walk_score`, :func:`family_measures`: 3
plants, 4 starts), where the zero correction of ``adaptive-inertial-s2-obs`` scores 1.00 and 1.03. ``family-box100``
(issue 27's recipe ``family`` before its action box was shrunk) is ``family-adaptive-inertial-s2-obs`` with
``beta_penalty`` 10, a prior toward that base. The sweep of the weight, seed 0, under the new selection: at 0
(``family-adaptive-inertial-s2-obs`` trained again: the same walks, and the same selected step 15 000, 2.04 and 1.28;
its checkpoints 2.04-52.3 and 1.21-1.40) and at 1 (1.27-326 and 1.10-3.13) no evaluation meets the validation goals;
at 10 every one from step 7 500 does, with 0.62-1.04 and 1.09-1.15. Seeds 0, 1, 2 of ``family-box100`` (5.5, 5.5 and
6.0 min, two at a time on the 2 cores) meet them first at 7 500 and select 15 000, 12 500 and 12 500: 0.62 / 1.14,
0.64 / 1.11, 0.54 / 1.06. The residual tracks closer than its base (1.00), and than the held exact correction, at a
higher peak (its base 1.03). On the 100 test plants (docs/family_quality.md) seed 0 meets three of the four family
goals: it walks 96 % of the plants the oracle walks with the lag (its base 97 %), its loss median without the lag is
0.85 x the held exact correction's (the lowest of every controller measured; its base 1.11), its saturation 0; its
peak p90 with the lag is 1.28 x the oracle's (goal 1.2, its base 1.12), and it meets the paper's settings. Without
the lag it walks 86 % of the plants the oracle walks (its base 99 %; not a goal, which is stated with the lag). Seeds
1 and 2 on the same plants (``docs/rl_runs/family``, each ``test.json``): 99 % and 97 % walking, loss 0.75 and 0.77,
peak p90 1.23 and 1.15, saturation 0, the paper's settings met; seed 2 meets all four family goals, the first learned
family policy to, seeds 0 and 1 miss the peak: 1 of 3 seeds. The seeds' test peaks follow their validation peaks
(1.14, 1.11, 1.06 against 1.28, 1.23, 1.15). Its peak ratio follows the plant's lag (correlation 0.73 over the plants
the oracle walks and it walks 20 steps, 76): on the 24 of those with a lag over 6.5 ms where its base walks too, it
adds a median 0.23 (-0.02 to 0.42) to its base's, which stays near 1, and the validation plants counted hold one lag
over 1 ms (4.3 ms). On ten plants of the validation stream past the selection's four with a lag over 6.5 ms (20-step
walks from x+, no test plant) its median peak ratio is 1.28, its base's 1.02. Variants of seed 0, each selected as
``family-box100``: ``family-bp30`` and ``family-bp100`` (beta_penalty 30, 100) select 10 000 and 20 000 steps, 0.59 /
1.14 and 0.60 / 1.11 on the validation plants, and 1.28 and 1.25 on the ten lagging ones; ``family-sqrt`` and
``family-clip`` (the reward's loss transform) 17 500 and 7 500, 0.63 / 1.12 and 0.77 / 1.09, and 1.24 and 1.21;
``family-du10`` and ``family-du30`` (a penalty on the added torque alpha v + beta) fall from x+ on the first
validation plant at every evaluation to 7 500 and 10 000 steps and were stopped there. A residual trained on the
tracking loss compensates the lag and pays for it in peak torque, under each of these priors (seed 0; the ten-plant
figures are ``docs/rl_runs/family/lag_check.json``); the oracle, the reference of the peak goal, does not compensate
the lag. ``family`` is issue 27's recipe: ``family-box100`` in a quarter of its action box (``box_fraction`` 0.25,
the box of a 12.5 % mismatch; the base's estimate already holds the masses, so the residual needs little room, and
the box bounds the torque it can add). Chosen on the validation stream (no test plant) from seed-0 runs: half the box
(``family-box50``) selects 12 500 steps, 0.59 / 1.07, a quarter 12 500, 0.62 / 1.04, and on the ten lagging plants
their median peak ratio is 1.14 and 1.10 (``family-box100`` 1.28). A run repeats on one machine, not on another (the
training's floating point; a given policy's walks repeat): seeds 0, 1, 2 of ``family`` trained again on another (5.7,
5.6 and 5.5 min, two at a time on the 2 cores) meet the validation goals from step 2 500 and select 20 000, 17 500
and 20 000: 0.74 / 1.06, 0.65 / 1.05, 0.66 / 1.05; seed 0 (shipped) has 1.14 on the ten lagging plants, its base
1.02, and ``family-box50``'s seed 0 trained again there (6.6 min) selects 12 500, 0.50 / 1.09, and has 1.19 (the
runs of ``docs/rl_runs/family``). On the 100 test plants (docs/family_quality.md for seed 0, ``--seed-test`` for seeds 1 and 2, each
``test.json`` in ``docs/rl_runs/family/family``) seeds 0, 1, 2 walk 97 %, 99 % and 99 % of the plants the oracle
walks with the lag (the base 97 %), with the loss median without the lag 0.90, 0.82 and 0.89 x the held exact
correction's (the base 1.11), peak p90 1.14, 1.13 and 1.13 x the oracle's (goal 1.2; the base 1.12), saturation 0,
and the paper's settings met: 3 of 3 seeds meet the four family goals, trained in 11.1 min on the 2 cores (5.7 + 5.5:
two at a time). Without the lag they walk 97 %, 99 % and 99 % of the plants the oracle walks (``family-box100`` 86 %,
the base 99 %). ``scale8`` (issue 27) is
the scale curriculum: 3 of 3 seeds meet the 20-step goals at scale 8 (seed 0 shipped); ``scale3-model`` (issue 28)
trains a correction that is a model (alpha identified), for the CLF-QP; ``scale3-qp10``, ``scale3-qp`` (issue 28)
train with the CLF-QP in the loop (``scale3-qp`` is shipped in ``rl/policies/experiments``), ``scale3-qp155`` the
same under the 155 N m limit (seed 0 walked 7 steps from x+ after its 20 000 steps, and at most 48 when continued
to 60 000: not shipped); ``scale3-qp165`` then ``scale3-qp155L``, and ``scale3-qp165c`` then
``scale3-qp155c`` (the reward's contact terms on), are the torque-limit curriculum from ``scale3-qp``'s agent
(``scale3-qp155c`` seed 0 shipped). Measured on its own 200-step walks at scale 3 (RMS ||y|| against the
clf-qp-oracle's, no limit / 155 N m) and the ladder of docs/controllers.md §6 (the smallest limit walking 50
steps, without / with the contact rows), ``scale3-qp155c`` seeds 0, 1, 2: 2.06 / 3.96, 150 / 140 N m; 1.56 /
2.36, 150 / 150; 1.74 / 6.40, 155 / 130: every seed walks 200 steps at 155 N m (scale3-qp falls after 4)
and the ladder within the clf-qp-oracle's 155 + 5, none tracks within 1.5x. ``scale3-qp155L`` seed 0 (no
contact terms): 1.06 and a fall after 2 steps at 155 N m (2.03 with the contact rows), 160 / 155 N m;
``scale3-qp155c`` seed 0 with actor learning rate 1e-5 for 40 000 steps (selects 22 500): 0.88 and, at 155 N m, a
fall on the friction cone at the first step from x+ (1.59 with the contact rows), 160 / 150 N m; the same with
exploration sigma 0.01 falls after 13 steps without a limit. The learning-rate variant's selected agent
walked all 5 starts at 155 N m in its evaluation and its loaded policy falls from x+: the training evaluates
the agent's float32 actor and ``rl.policy.Policy`` computes in float64, and this start sits on the cone's
edge (the float32 actor walks its 20 steps). ``scale3-qp155cq`` is that slower stage with the contact rows in the
loop (``law="clf-qp-contact"``; seed 0 shipped), read by ``clf-qp-contact+rl``: seed 0 (selects 35 000) 1.11 /
1.12, 160 / 140 N m, the goal's tracking met at both settings; seed 1 (32 500) 2.40 / 3.14, 160 / 155; seed 2
(37 500) 1.13 / 1.54, 155 / 150: one seed of three meets the tracking goal at both settings, one misses it
at 155 N m by 0.04; the same stage at the learning rate 3e-5, 20 000 steps, selects 5 000 at a 20-step ratio of 4.99.
Refined to 1 N m with the contact rows (docs/controllers.md §6 for seed 0; seeds 1 and 2 measured the same way
off the page), the ladders of seeds 0, 1, 2 are 133, 151 (150 walks 29 steps) and 148 N m, the RL-enhanced IO
controller's 134: below it with seed 0 only, by 1 N m.
``scale3-qp135cq`` is the next stage, 135 N m, from ``scale3-qp155cq`` (the same seed; seed 1's and 2's parents
re-run under the current recipe text, bit-identical agents); at 135 N m the clf-qp-oracle-contact falls, so
its walkers rank by the training loss. Seeds 0, 1, 2 select 7 500, 10 000 and 12 500 (4.0, 4.5 and 4.7 min) and
track at 2.16 / 4.11, 6.09 / 10.61 and 6.47 / 12.63, ladder rungs (with the rows, not refined) 140, 120 and
140 N m: the stage buys seed 1 the 120 N m rung at the price of the tracking; not shipped. ``sat40`` is
sat45's recipe at 40 N m (issue 27; seed 1 shipped). Measured, not tuned to a page: ``scale3-model`` left alpha
77-117 % off the exact one after 20 000 steps (exploration in v at 2 rad/s^2; at 6 rad/s^2 it fell more)."""


_FAMILY_PEAK = ("family-box100's seed 0 meets three of the four family goals on the test plants and misses the peak "
                "(p90 1.28 x the oracle's, its base 1.12), the residual adding a median 0.23 to the peak ratio on "
                "the plants of a lag over 6.5 ms, where its base stays near 1")


def _family_with(name: str, env: dict, why: str) -> Recipe:
    """Recipe ``family-box100`` (``family`` with the full action box) with ``env`` merged into its environment,
    named ``name``; ``why`` its changes' line."""
    fam = EXPERIMENTS["family-box100"]
    return fam.replace(name=name, env=env, changes=fam.changes[:-1] + (why,) + fam.changes[-1:])


_FAMILY_BOX = 0.25
"""Recipe ``family``'s ``box_fraction``: the action box a quarter of ``family-box100``'s."""


def _family_variants() -> dict[str, Recipe]:
    """Issue 27's recipe ``family`` (``family-box100`` in a quarter of its action box) and the variants of
    ``family-box100`` tried against its missed peak goal: ``family-bp30`` and ``family-bp100`` (a stronger penalty on
    beta), ``family-du10`` and ``family-du30`` (a penalty on the added torque), ``family-sqrt`` and ``family-clip``
    (the reward's loss transform), ``family-box50`` (half its action box)."""
    out = {f"family-bp{w}": _family_with(f"family-bp{w}", {"beta_penalty": float(w)}, (
        f"beta_penalty {w} in place of family-box100's 10: {_FAMILY_PEAK}; a stronger prior toward the base"))
        for w in (30, 100)}
    out.update({f"family-du{w}": _family_with(f"family-du{w}", {"du_penalty": float(w)}, (
        f"du_penalty {w}, a penalty on the torque the correction adds at the period start, alpha v(x) + beta in "
        "beta's box, beside family-box100's on beta: family-bp30 and family-bp100 (seed 0) still add 0.23-0.26 to "
        "the median peak ratio on ten plants of the validation stream with a lag over 6.5 ms (1.25-1.28 against "
        "the base's 1.02), so the peak is not beta's alone: on a lagging plant v is not near 0 and alpha v adds "
        "torque")) for w in (10, 30)})
    out.update({f"family-{t}": _family_with(f"family-{t}", {"loss_transform": t}, (
        f"the reward's loss transform {t} in place of the method's log: family-box100's residual tracks below the "
        "held exact correction's loss (0.85 x on the test plants without the lag) at the price of the peak on the "
        "lagging ones; the log rewards every halving of the loss alike, however small the loss already is, the "
        "square root and the clipped linear loss (the paper's) less and less as it shrinks")) for t in ("sqrt", "clip")})
    def box(f: float, pct: float) -> str:
        return (f"the action box {f:g} x family-box100's (box_fraction {f:g}; the box of a {pct:g} % mismatch): "
                f"{_FAMILY_PEAK}, under each prior on the action tried (beta_penalty 10-100, the loss transforms); "
                "the base's estimate already holds the masses, so the residual needs little room, and a smaller box "
                "bounds the torque it can add on a lagging plant")
    out["family-box50"] = _family_with("family-box50", {"box_fraction": 0.5}, box(0.5, 25))
    out["family"] = _family_with("family", {"box_fraction": _FAMILY_BOX}, box(_FAMILY_BOX, 12.5) + (
        "; chosen on the validation stream, no test plant: on the ten plants of a lag over 6.5 ms a seed-0 run's "
        "median peak ratio was 1.10 at a quarter of the box and 1.14 at half of it (family-box100 1.28, the base "
        "1.02), with the validation loss 0.62 and 0.59 x the held exact correction's (family-box100 0.62); a run "
        "repeats on one machine, not on another (the training's floating point; the walks of a given policy repeat), "
        "and seed 0 trained again on another (shipped) has 1.14 there and 0.74"))
    return out


EXPERIMENTS.update(_family_variants())


WARM_STARTS: dict[str, str] = {"scale3-qp": "scale3-qp10", "scale3-qp155": "scale3-qp", "scale8": "scale3",
                               **{name: parent for name, parent, _, _ in _QP_LIMIT_CURRICULUM},
                               "scale3-qp155cq": "scale3-qp165c", "scale3-qp135cq": "scale3-qp155cq"}
"""Recipes that start from another recipe's selected agent (``best_agent.pt``) of the same seed: ``python
scripts/train_rabbit_policies.py run NAME`` trains that one first, in its sibling directory."""


def recipe_names() -> list[str]:
    """Every recipe name (shipped first, then the legacy ones, then the experiments)."""
    return list(RECIPES) + list(LEGACY) + list(EXPERIMENTS)


def get_recipe(name: str | Recipe) -> Recipe:
    """The recipe called ``name`` (a :class:`Recipe` is returned as is)."""
    if isinstance(name, Recipe):
        return name
    rec = RECIPES.get(name) or LEGACY.get(name) or EXPERIMENTS.get(name)
    if rec is None:
        raise RecipeError(f"unknown recipe {name!r}; known: {', '.join(recipe_names())}")
    return rec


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
    measure of its goal, and its core goal is that ratio <= 1.5 (:data:`rl.quality.QP_GOALS`). An evaluation without ``measures``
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
    if "oracle_plants" in m or "peak_torque_ratio_oracle_max" in m:  # a family's (before oracle_plants was kept too)
        pairs = (("loss_ratio_exact", FAMILY_GOALS["loss_ratio_exact"]),
                 ("peak_torque_ratio_oracle_max", FAMILY_GOALS["peak_torque_ratio_oracle"]),
                 ("saturated_fraction", FAMILY_GOALS["saturated_fraction"]))
        return sum(m.get(k) is not None and m[k] <= bound for k, bound in pairs)
    if "rms_y_ratio_oracle" in m:
        v = m["rms_y_ratio_oracle"]
        return int(v is not None and v <= QP_GOALS["rms_y_ratio_oracle"])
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
    has no reference torque); ``per_plant`` lists every plant, ``counted`` those."""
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
        from .walk_eval import WALK_STEPS as max_steps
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


RUN_MARKER = "run.json"
"""The file that names a recipe run's owner (kind, recipe, seed), written before anything else."""

SEEDS_MARKER = "seeds.json"
"""The file that names a multi-seed parent directory's recipe (``rl train --recipe R --seeds ...``)."""

LOCK_NAME = ".lock"
"""The lock file of a directory in use (``fcntl.flock``; released when its process ends, however)."""


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        raise RecipeError(f"{path} is not readable JSON: use another directory") from None


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON through a temporary file and a rename (a kill leaves the old file or the new one)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


class RunLock:
    """An exclusive lock on a run directory for one training at a time (``with RunLock(out):``).

    A second training on the directory is refused with :class:`RecipeError` while the first
    runs; the kernel releases the lock when its process ends, even on SIGKILL.
    """

    def __init__(self, out: str | os.PathLike) -> None:
        self.path = Path(out) / LOCK_NAME
        self._fh = None

    def __enter__(self) -> "RunLock":
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(self.path, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            owner = fh.read().strip() or "another process"
            fh.close()
            raise RecipeError(f"{self.path.parent} is in use by another training ({owner}): wait for it to end, "
                              "or use another directory") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}")
        fh.flush()
        self._fh = fh
        return self

    def __exit__(self, *exc) -> None:
        if self._fh is not None:
            self._fh.close()  # closing releases the lock
            self._fh = None


def check_seeds_dir(recipe: str | Recipe, out: str | os.PathLike) -> None:
    """Refuse ``out`` as the parent of a recipe's seeds when it is a single run's directory or another
    recipe's parent (:class:`RecipeError`)."""
    rec = get_recipe(recipe)
    out = Path(out)
    if (out / "state.json").exists() or (out / RUN_MARKER).exists():
        raise RecipeError(f"{out} holds a single training run, not a parent of seed directories: use another "
                          "directory for --seeds")
    for name in (SEEDS_MARKER, "seeds_summary.json"):
        if (out / name).exists():
            data = _read_json(out / name)
            if not isinstance(data, dict) or data.get("recipe") != rec.name:
                raise RecipeError(f"{out} holds the seeds of recipe {data.get('recipe') if isinstance(data, dict) else None!r}, "
                                  f"not {rec.name!r}: use another directory")


def _same_start(rec: Recipe) -> Recipe:
    """``rec`` with its warm start's path resolved: a run started from ``runs/a/best_agent.pt`` is the same
    run however the path was spelled (relative to the working directory, or absolute)."""
    init = rec.ddpg.init_from
    return rec if not init else dataclasses.replace(
        rec, ddpg=dataclasses.replace(rec.ddpg, init_from=str(Path(init).resolve())))


def check_run_dir(recipe: str | Recipe, seed: int, out: str | os.PathLike, force: bool = False) -> dict | None:
    """The run state of ``out`` if it is a run of this recipe and seed (None for a new directory).

    Raises :class:`RecipeError` for a run of another recipe, seed or recipe version (the budget
    may differ), a multi-seed parent directory, a training run that is not a recipe's, or a
    non-empty directory that no recipe run owns (``force`` takes that one over).
    """
    rec = get_recipe(recipe)
    out = Path(out)
    if (out / SEEDS_MARKER).exists() or (out / "seeds_summary.json").exists() or any(out.glob("seed*/state.json")):
        raise RecipeError(f"{out} is the parent of a multi-seed run (rl train --seeds): give one of its seed "
                          "directories, or another directory")
    marker = out / RUN_MARKER
    if marker.exists():
        owner = _read_json(marker)
        if not isinstance(owner, dict) or owner.get("kind") != "recipe-run":
            raise RecipeError(f"{marker} does not name a recipe run: use another directory")
        if owner.get("recipe") != rec.name or owner.get("seed") != int(seed):
            raise RecipeError(f"{out} holds a run of recipe {owner.get('recipe')!r} seed {owner.get('seed')!r}, not "
                              f"{rec.name!r} seed {seed}: use another directory")
    state_path = out / "state.json"
    if state_path.exists():
        try:
            state = json.loads(state_path.read_text())
        except ValueError:
            raise RecipeError(f"{state_path} is not a run state (not JSON): use another directory") from None
        if not isinstance(state, dict) or not isinstance(state.get("recipe"), dict):
            raise RecipeError(f"{state_path} is not a recipe's run state: use another directory")
        if state["recipe"].get("name") != rec.name or state.get("seed") != int(seed):
            raise RecipeError(f"{out} holds a run of recipe {state['recipe'].get('name')!r} "
                              f"seed {state.get('seed')!r}, not {rec.name!r} seed {seed}: use another "
                              "directory")

        try:  # the stored form of any version, read back; the budget may grow, nothing else may change
            stored = Recipe.from_dict(state["recipe"])
        except RecipeError:
            stored = None
        if stored is None or _same_start(dataclasses.replace(stored, steps=rec.steps)) != _same_start(rec):
            raise RecipeError(f"{out} holds a run of an earlier version of recipe {rec.name!r}: use "
                              "another directory")
        return state
    if (out / "checkpoint.pt").exists() or (out / "summary.json").exists():
        raise RecipeError(f"{out} holds a training run that is not a recipe's (no state.json): use "
                          "another directory")
    others = [p.name for p in out.iterdir() if p.name not in (LOCK_NAME, RUN_MARKER)] if out.is_dir() else []
    if others and not marker.exists() and not force:
        raise RecipeError(f"{out} is not empty and no recipe run owns it ({', '.join(sorted(others)[:3])}"
                          f"{', ...' if len(others) > 3 else ''}): use another directory, or --force to take it over")
    return None


def train_recipe(recipe: str | Recipe, seed: int, out: str | os.PathLike, *, steps: int | None = None,
                 command: str = "", log: Callable[[str], None] | None = print, force: bool = False) -> dict:
    """Train one seed of a recipe into ``out`` (resuming its checkpoint); returns the run state.

    Writes ``out/checkpoint.pt`` (every evaluation), ``out/evals.jsonl`` (one line per
    evaluation: step, wall time, walking score, 20-step loss), ``out/best.pt`` + ``best.json``
    (the selected policy and its card, with the recipe), ``out/best_agent.pt`` (its networks)
    and ``out/state.json`` (recipe, seed, wall time across sessions, the best and the first
    walking evaluation, the first walking evaluation whose 20-step measures meet issue 19's
    goals (``first_core_goals``, :func:`rl.quality.core_measures`; reported, not used to
    select), ``done``), besides :func:`rl.train.train`'s CSV logs.

    A second call on the same directory continues from the checkpoint and re-evaluates
    nothing; a directory of another recipe or seed is refused (:class:`RecipeError`), and so is
    one another training holds (:class:`RunLock`) or a non-empty one no recipe run owns (unless
    ``force``).  ``out/run.json`` names the owner from the start; ``state.json`` is written
    atomically after each evaluation, and an evaluation line the state does not hold yet (a kill
    between the two) is dropped on resume and evaluated again.

    Parameters
    ----------
    recipe : str or Recipe
        A name of :data:`RECIPES` / :data:`LEGACY`, or a recipe.
    seed : int
        Training seed (network initialisation, noise, minibatches, start states).
    out : path-like
        Run directory.
    steps : int, optional
        Budget override (default: the recipe's).
    command : str
        The command line recorded in the card.
    log : callable or None
        Progress lines (one per evaluation).
    """
    rec = get_recipe(recipe)
    out = Path(out)
    if rec.name in WARM_STARTS and not rec.ddpg.init_from:
        raise RecipeError(f"recipe {rec.name!r} starts from {WARM_STARTS[rec.name]!r}'s selected agent: train it with "
                          f"'python scripts/train_rabbit_policies.py run {rec.name}' (which trains "
                          f"{WARM_STARTS[rec.name]} first), or give the agent (--init-from)")
    rec = _same_start(rec)  # the warm start stored as an absolute path, whatever the working directory
    config = rec.config(seed, steps)
    check_run_dir(rec, seed, out, force=force)  # before the directory is made or locked
    out.mkdir(parents=True, exist_ok=True)
    with RunLock(out):
        return _train_locked(rec, seed, out, config, command, log, force)


def _train_locked(rec: Recipe, seed: int, out: Path, config, command: str, log, force: bool) -> dict:
    from .policy import save_policy
    from .rabbit_env import RabbitIOEnv
    from .train import load_checkpoint, save_checkpoint, train
    from .walk_eval import PERTURB_EVAL, WALK_STEPS, oracle_walks, walk_score

    say = log or (lambda _m: None)
    state_path = out / "state.json"
    state = check_run_dir(rec, seed, out, force=force)  # again under the lock
    if not (out / RUN_MARKER).exists():
        write_json_atomic(out / RUN_MARKER, {"kind": "recipe-run", "recipe": rec.name, "seed": int(seed)})
    evals_path = out / "evals.jsonl"
    if state is not None:
        state["recipe"] = rec.to_dict()
        if evals_path.exists():  # keep the evaluations the state holds (a kill may have left one more)
            done = int(state.get("last_eval_step", 0))
            kept = []
            for line in evals_path.read_text().splitlines():
                try:
                    ev = json.loads(line) if line.strip() else None
                    if ev is not None and int(ev["step"]) <= done:
                        kept.append(line)
                        best = state.get("best")
                        if best and "measures" not in best and ev["step"] == best.get("step") and "measures" in ev:
                            best["measures"] = ev["measures"]  # a state written before best kept them
                except (ValueError, KeyError, TypeError):
                    pass  # a torn last line
            tmp = evals_path.with_name(".evals.jsonl.tmp")
            tmp.write_text("".join(x + "\n" for x in kept))
            os.replace(tmp, evals_path)
    else:
        if evals_path.exists():  # no state: no evaluation was committed (a kill during the first one)
            evals_path.unlink()
        state = {"recipe": rec.to_dict(), "seed": int(seed), "wall_s": 0.0, "best": None,
                 "first_walker": None, "first_core_goals": None, "last_eval_step": 0, "done": False}
    ckpt = out / "checkpoint.pt"
    at = int(load_checkpoint(ckpt)["step"]) if ckpt.exists() else 0
    if state.get("done") and (at >= config.total_steps or state.get("stopped_early")):
        say(f"{out}: done ({at} steps)")
        return state
    if state is not None and rec.env.plant_family is not None and state.get("best") \
            and "oracle_plants" not in (state["best"].get("measures") or {}):
        raise RecipeError(f"{out}: a family run begun before its selection was judged on the plants where the "
                          "oracle walks (its best was ranked on every validation plant and start): train it again "
                          "in a new directory rather than resume it")
    resolved = RabbitIOEnv(**config.env_kwargs).resolved_kwargs()
    eval_kw = dict(resolved, v_noise=0.0)  # evaluation without exploration
    wall_before = float(state["wall_s"])
    t0 = time.perf_counter()
    references: dict = {}  # the exact-correction and oracle walks, once per run
    from .train import _tensorboard_writer

    tb = _tensorboard_writer(out / "tb")  # the evaluations beside train()'s losses (None without tensorboard)

    def on_eval(step: int, agent) -> bool:
        # a resumed run re-reaches the checkpoint's step, and train() calls again after an early stop
        if step <= int(state.get("last_eval_step", 0)):
            return False
        wall = wall_before + time.perf_counter() - t0
        # on a family, the walks start on the validation plants (the stream of VALIDATION_SEED, one per start)
        family = eval_kw.get("plant_family") is not None
        walk_kw = eval_kw if not family else dict(eval_kw, plant_seed=VALIDATION_SEED)
        if not family:
            score = walk_score(agent.act, walk_kw, rec.perturbed)
        else:  # the goals' walking: the starts the oracle walks (every one walked if the oracle falls from x+)
            if "oracle_walked" not in references:
                references["oracle_walked"] = oracle_walks(walk_kw, rec.perturbed)
            ow = references["oracle_walked"]
            score = family_walk_score(walk_score(agent.act, walk_kw, rec.perturbed, stop_early=ow[0] >= 20), ow)
        # what the policy does on the plant (issue 19's keys of a 20-step walk), in the goals' measures
        from .quality import core_measures

        if not family:
            cm = core_measures(_hold_of(agent.act, eval_kw), agent.act, eval_kw, references=references)
            walk20 = _walk_loss(agent.act, eval_kw)
        else:
            cm = family_measures(_hold_of(agent.act, eval_kw), agent.act, eval_kw, references)
            walk20 = _walk_loss(agent.act, eval_kw, plants=[p["plant"] for p in cm["per_plant"] if p["counted"]])
        ev = {"step": step, "wall_s": wall, **score, **walk20}
        ev["measures"] = {k: cm[k] for k in ("loss_ratio_exact", "saturated_fraction",
                                             "mean_torque_ratio_oracle", "peak_torque_ratio_oracle",
                                             "added_torque_rel_error", "core_goals_met",
                                             "peak_torque_ratio_oracle_max", "oracle_plants",
                                             "walk_rate_oracle_plants", "per_plant") if k in cm}
        if eval_kw.get("law", "io") != "io" and "rms_y_ratio_oracle" in cm:  # issue 28: the QP's model
            ev["measures"]["rms_y_ratio_oracle"] = cm["rms_y_ratio_oracle"]
        ev["eval_wall_s"] = wall_before + time.perf_counter() - t0 - wall
        with open(out / "evals.jsonl", "a") as fh:
            fh.write(json.dumps(ev) + "\n")
        if tb is not None:  # what the policy does on the plant, as it trains
            scalars = {"walk/total_steps": score["total"], "walk/success": float(score["success"]),
                       "walk/steps_from_x_plus": score["walked"][0] if score["walked"] else 0,
                       "walk20/loss": ev["loss"], "walk20/steps": ev["walk20"],
                       "walk20/peak_torque": ev["peak_torque_20"], "walk20/saturated_fraction": ev["saturated_fraction"],
                       **{f"quality/{k}": (float(v) if v is not None else None) for k, v in ev["measures"].items()
                          if not isinstance(v, (list, dict))}}
            if "oracle_walked" in score:  # a family: the validation starts walked where the oracle walks them
                ow = [w for w, o in zip(score["walked"], score["oracle_walked"]) if o >= WALK_STEPS]
                scalars["walk/oracle_starts_walked"] = sum(w >= WALK_STEPS for w in ow) / max(len(ow), 1)
            for tag, v in scalars.items():
                if v is not None and math.isfinite(float(v)):
                    tb.add_scalar(tag, float(v), step)
            tb.flush()
        loss = ev["loss"]
        say(f"{rec.name} s{seed} step {step:7d} {wall:7.1f} s: walked {score['walked']} "
            f"loss {loss if loss is None else round(loss, 1)} peak {ev['peak_torque_20']:.0f} N m")
        best = state["best"]
        if best is None or selection_key(ev) > selection_key(best):
            card = {"env_id": "RabbitIO-v0", "env_kwargs": eval_kw,
                    "hidden": list(agent.config.actor_hidden), "steps": step, "seed": int(seed),
                    "wall_time_s": wall, "command": command, "recipe": rec.to_dict(),
                    "ddpg": {k: v for k, v in _learner_dict(config).items()
                             if v != _learner_dict(DDPGConfig())[k]},
                    "evaluation": {"walked": score["walked"], "reasons": score["reasons"],
                                   "perturbation": list(PERTURB_EVAL), "max_steps": WALK_STEPS,
                                   "loss": loss, **{k: score[k] for k in ("oracle_walked", "success_all_starts")
                                                    if k in score}}}
            save_policy(out / "best", agent, card)
            save_checkpoint(out / "best_agent.pt", agent, step)
            state["best"] = {k: ev[k] for k in ("step", "wall_s", "success", "total", "walked", "loss",
                                                "peak_torque_20", "measures", "oracle_walked",
                                                "success_all_starts") if k in ev}
        if score["success"] and state["first_walker"] is None:
            state["first_walker"] = {"step": step, "wall_s": wall}
        if score["success"] and cm["core_goals_met"] and state.get("first_core_goals") is None:
            state["first_core_goals"] = {"step": step, "wall_s": wall}
        first = state["first_walker"]
        stop = (rec.stop_after_walker is not None and first is not None
                and step >= first["step"] + rec.stop_after_walker)
        state["last_eval_step"] = step
        state["stopped_early"] = bool(stop)
        state["wall_s"] = wall_before + time.perf_counter() - t0  # the evaluation included
        write_json_atomic(state_path, state)
        return stop

    try:
        result = train(config, out_dir=out, resume=ckpt if ckpt.exists() else None, on_eval=on_eval)
    finally:
        if tb is not None:
            tb.close()
    state["wall_s"] = wall_before + time.perf_counter() - t0
    state["steps"] = int(result.steps)
    state["done"] = True
    write_json_atomic(state_path, state)
    return state
