"""Training recipes for ``RabbitIO-v0``: named, frozen presets and the one function that trains them.

A :class:`Recipe` is everything that made a shipped policy, as one frozen dataclass whose defaults are the method
(CleanRL's ``Args`` is the model): the environment (:class:`rl.env_config.EnvConfig`: the setting -- gait, plant,
training torque limit -- and the reward and action map), the learner (:class:`rl.ddpg_config.DDPGConfig`), the step
budget and the walking evaluation that selects the checkpoint; variants derive with :meth:`Recipe.replace`.
:func:`train_recipe` trains one seed of a recipe into a run directory (resumable), evaluating the deterministic policy
every ``eval_every`` steps by walking (:func:`rl.walk_eval.walk_score`) and by the paper's loss on a 20-step walk
(:func:`rl.quality.rollout`), and keeps the best policy so far as ``best.pt`` / ``best.json`` (a shippable policy
pair). It is what ``python -m rl train --recipe NAME``, ``python -m rl train --recipe NAME --seeds 0-2`` and
``scripts/train_rabbit_policies.py`` run.

=========  ========================================================================
recipe     setting
=========  ========================================================================
scale1.5   masses and inertias x 1.5, no torque limit in training (paper Fig. 2)
scale3     masses and inertias x 3, no torque limit in training (paper Fig. 2)
sat45      nominal plant, |u_i| <= 45 N m in training (paper Fig. 3)
=========  ========================================================================

All on the ``rl_trajectory1`` gait with epsilon 0.1 and a 10 ms agent period.  Each recipe's
``changes`` lists, one line each, how it departs from the paper (``docs/rl_results.md`` holds
the ablation row of each).

The recipes under study are data, one table: ``rl/experiments.json`` holds each as its changes over the
method (``env`` over :data:`METHOD_ENV`, ``ddpg`` over :data:`LEARNER`, the budget, the agent it starts
from, its lines of ``changes``), read into the same :class:`Recipe` (:data:`EXPERIMENTS`; ``LEGACY`` the one
of the policies shipped before, the ablation's baseline).  Their measured figures are results, in
``docs/rl_runs/recipe_notes.json``.

Training a recipe is :func:`rl.recipe_runs.train_recipe`, its checkpoint selection :func:`rl.selection.selection_key`.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .ddpg_config import DDPGConfig
from .env_config import EnvConfig

__all__ = ["Recipe", "RECIPES", "LEGACY", "get_recipe", "recipe_names", "RecipeError", "TRAINING_GAIT",
           "METHOD_ENV", "LEARNER", "SETTING_FIELDS", "PLANT_FIELDS", "RUN_FIELDS", "EXPERIMENTS", "WARM_STARTS",
           "EXPERIMENTS_FILE", "experiment_recipe"]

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

    def replace(self, **changes: Any) -> Recipe:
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
    def from_dict(cls, data: dict) -> Recipe:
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
    def from_config(cls, config: DDPGConfig, perturbed: int = 4, name: str = "custom") -> Recipe:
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


EXPERIMENTS_FILE = Path(__file__).resolve().parent / "experiments.json"
"""The table of the recipes under study (package data)."""

_CHANGES_OF = {"method": lambda: _CHANGES, "sat45": lambda: RECIPES["sat45"].changes}


def experiment_recipe(name: str, entry: dict) -> Recipe:
    """The :class:`Recipe` of a row of :data:`EXPERIMENTS_FILE`: ``env`` merged over :data:`METHOD_ENV`, ``ddpg``
    over :data:`LEARNER`, ``changes`` after those of ``changes_from`` (``"method"`` or a shipped recipe); a bad
    row raises :class:`RecipeError` naming it."""
    known = {"legacy", "warm_start", "env", "ddpg", "steps", "eval_every", "perturbed", "stop_after_walker",
             "changes_from", "changes"}
    if not isinstance(entry, dict) or set(entry) - known:
        raise RecipeError(f"{EXPERIMENTS_FILE.name}: recipe {name!r}: a JSON object of {sorted(known)}, got "
                          f"{sorted(entry) if isinstance(entry, dict) else type(entry).__name__}")
    start = entry.get("changes_from")
    if start is not None and start not in _CHANGES_OF:
        raise RecipeError(f"{EXPERIMENTS_FILE.name}: recipe {name!r}: changes_from must be one of "
                          f"{sorted(_CHANGES_OF)}, got {start!r}")
    changes = (tuple(_CHANGES_OF[start]()) if start else ()) + tuple(entry.get("changes", ()))
    data = {"name": name, "env": {**_env_dict(METHOD_ENV), **entry.get("env", {})},
            "ddpg": {**_learner_dict(LEARNER), **entry.get("ddpg", {})}, "changes": list(changes)}
    data.update({k: entry[k] for k in ("steps", "eval_every", "perturbed", "stop_after_walker") if k in entry})
    return Recipe.from_dict(data)


def _read_experiments() -> tuple[dict[str, Recipe], dict[str, Recipe], dict[str, str]]:
    rows = json.loads(EXPERIMENTS_FILE.read_text())
    experiments: dict[str, Recipe] = {}
    legacy: dict[str, Recipe] = {}
    for name, entry in rows.items():
        (legacy if entry.get("legacy") else experiments)[name] = experiment_recipe(name, entry)
    warm = {name: str(entry["warm_start"]) for name, entry in rows.items() if "warm_start" in entry}
    for name, parent in warm.items():
        if parent not in rows and parent not in RECIPES:
            raise RecipeError(f"{EXPERIMENTS_FILE.name}: recipe {name!r} starts from {parent!r}, which is no recipe")
    return experiments, legacy, warm


EXPERIMENTS, LEGACY, WARM_STARTS = _read_experiments()
"""The recipes under study (:data:`EXPERIMENTS_FILE`), the one of the policies shipped before issue 19 (``LEGACY``:
gamma 0.9, clipped loss, alive bonus 1, fall penalty 20, the contact terms; the ablation's baseline), and the
recipes that start from another's selected agent (``best_agent.pt``) of the same seed (``WARM_STARTS``: ``python
scripts/train_rabbit_policies.py run NAME`` trains that one first, in its sibling directory)."""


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


_MOVED = {**{n: "rl.selection" for n in ("selection_key", "goals_met_count", "validation_settings", "family_measures",
                                          "family_walk_score", "FAMILY_GOALS", "VALIDATION_SEED", "VALIDATION_PLANTS",
                                          "_hold_of")},
          **{n: "rl.recipe_runs" for n in ("train_recipe", "check_run_dir", "check_seeds_dir", "RunLock",
                                            "write_json_atomic", "RUN_MARKER", "SEEDS_MARKER", "LOCK_NAME")}}


def __getattr__(name: str) -> Any:
    """The training and selection names that moved to :mod:`rl.recipe_runs` and :mod:`rl.selection`, with a
    DeprecationWarning (one release)."""
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib
    import warnings

    warnings.warn(f"rl.recipes.{name} is deprecated: use {_MOVED[name]}.{name.lstrip('_')}", DeprecationWarning,
                  stacklevel=2)
    return getattr(importlib.import_module(_MOVED[name]), name)
