"""The arguments of ``RabbitIO-v0`` as one frozen dataclass, :class:`EnvConfig` (each documented once).

Kept apart from :mod:`rl.rabbit_env` (the environment that validates and uses it) so that a
recipe (:mod:`rl.recipes`) holds an environment configuration as data, without building one.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

__all__ = ["EnvConfig", "DEFAULT_AGENT_PERIOD", "MIN_AGENT_PERIOD", "MIN_DT", "EPISODES", "checked_settings",
           "positive"]

EPISODES = ("step", "walk")
"""Episode kinds: one walking step (the paper's), or a walk of ``max_steps`` steps."""

MIN_AGENT_PERIOD = 1e-4
"""Shortest agent period accepted [s] (shorter ones make an episode millions of calls)."""

MIN_DT = 1e-6
"""Shortest RK4 step accepted [s]."""

DEFAULT_AGENT_PERIOD = 10e-3
"""Default agent period [s] (see ``docs/rl_env.md`` for the sweep behind it)."""


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The arguments of ``RabbitIO-v0``, each documented here once (all keyword; the names are a
    stable interface). :class:`RabbitIOEnv` validates the values and refuses a bad one naming it."""

    gait: Any = "nominal"
    """Shipped gait name, path of a gait file, or a :class:`~rabbit_hzd.gait.Gait`."""
    scale: float = 1.0
    """Plant mass/inertia scale (the controller keeps the gait's model)."""
    plant: Any = None
    """How else the plant differs from the model: a :class:`rabbit_hzd.plant.PlantSpec`, its dict or
    its ``key=value`` text (per-link scales, torso COM shift, payload, joint damping, actuator lag);
    the exact correction of the loss diagnostics is the plant's."""
    plant_family: Any = None
    """Instead of ``scale`` and ``plant``: a :class:`rabbit_hzd.plant.PlantFamily` (or its text or
    dict); each reset draws the next plant of its stream (``info["plant"]`` names it); the action
    box and the loss scale are those of its first :data:`FAMILY_REFERENCE_PLANTS` plants."""
    plant_seed: int = 0
    """Seed of the family's stream."""
    torque_limit: Any = None
    """|u_i| <= limit on the *total* torque [N m]: None, one number or 4."""
    epsilon: float = 0.1
    """psi_a convergence parameter [s]."""
    a: float = 0.9
    """psi_a exponent, in (0, 1)."""
    agent_period: float = DEFAULT_AGENT_PERIOD
    """Hold of each action [s]."""
    episode: str = "step"
    """``"step"`` (one walking step, the paper's) or ``"walk"`` (up to ``max_steps`` steps)."""
    max_steps: int = 200
    """Steps of a ``"walk"`` episode."""
    init_noise: Any = (0.01, 0.05)
    """Start-state noise (angles [rad], rates [rad/s]); one number for both."""
    torque_noise: float = 0.0
    """Std of the additive torque noise w of the paper's eq. 8 [N m], drawn each period, added before
    saturation."""
    dt: float = 1e-3
    """RK4 step [s]."""
    step_timeout: float = 2.0
    """A stance phase longer than this is a fall [s]."""
    action_scale: Any = None
    """The 20 half-widths of the action box (None: from the exact correction, see the Action space)."""
    box_fraction: float = 1.0
    """The default action box's half-widths times this, in (0, 1] (a smaller residual; unused with ``action_scale``)."""
    loss_scale: float | None = None
    """c of the reward [rad^2/s^4] (None: the uncorrected controller's mean loss over its first step)."""
    loss_clip: float = 4.0
    """l_max of the reward."""
    alive_bonus: float = 1.0
    """R_e while walking."""
    fall_penalty: float = 20.0
    """-R_e on the period that ends in a fall."""
    contact_weight: float = 0.0
    """w_c of the reward's contact terms (0: the paper's reward)."""
    contact_margin: float = 0.8
    """m: friction-cone use penalized from here, in [0, 1)."""
    loss_transform: str = "clip"
    """phi of the reward: ``"clip"``, ``"log"`` or ``"sqrt"`` (:data:`LOSS_TRANSFORMS`)."""
    loss_floor: float = 1e-4
    """l_floor of the reward (``"log"`` only)."""
    action_penalty: float = 0.0
    """w_a: the penalty on the 16 alpha components of the action."""
    beta_penalty: float = 0.0
    """w_b: the penalty on the action's last 4 components, beta (du with ``action_map="alpha_du"``; 0: the paper's)."""
    du_penalty: float = 0.0
    """w_u: the penalty on the torque the correction adds at the period start, ||(alpha v(x) + beta) / box_beta||^2."""
    v_noise: float = 0.0
    """sigma_v [rad/s^2]: exploration in the virtual input."""
    action_map: str = "alpha_beta"
    """``"alpha_beta"`` or ``"alpha_du"`` (:data:`ACTION_MAPS`, see the Action space)."""
    loss_metric: str = "output"
    """``"output"``: the paper's ||v - ydd||^2; ``"torque"``: ||(L_gL_f y)^-1 (v - ydd)||^2 with the
    model's decoupling matrix (the added torque's error)."""
    law: str = "io"
    """The controller the correction enhances: ``"io"`` (the paper's, u = u_IO + alpha v + beta), or
    ``"clf-qp"`` / ``"clf-qp-contact"`` (the CLF-QP solved every 1 ms in the compiled loop, reading the
    correction as its model: the RL-enhanced CLF-QP, issue 28; the loss is the model's error)."""
    base: str = "io"
    """The controller the action corrects (:func:`rabbit_hzd.controllers.base_controller`: a card's base name,
    a name of the registry without a correction, or a user's law ``module:attribute``, whose torque the
    correction is added to, u = u_user + alpha v + beta): ``"io"`` (the paper's IO controller on the nominal model) or
    ``"adaptive"`` (the adaptive IO controller, :mod:`rabbit_hzd.adaptive`: the plant's mass scale s_hat
    estimated online every agent period, and the action's correction scaled with it, u = s_hat (u_IO +
    alpha v + beta); the action box is the one of a 50 % mismatch; issue 27), or ``"adaptive-damping"`` (the
    same with the joint damping estimated and compensated too, the controller ``adaptive-io-damping``), or
    ``"adaptive-inertial"`` (the nine inertial parameters, the damping and the lag estimated, the IO controller
    of the estimated model, ``adaptive-io-inertial``; the correction scaled by the estimated total mass), or
    ``"adaptive-inertial-obs"`` (the same with the estimate as four more observations), or
    ``"adaptive-inertial-s2"`` (``"adaptive-inertial"`` started from a uniform scale of 2,
    ``adaptive-io-inertial-s2``), or ``"adaptive-inertial-s2-obs"`` (that one with its estimate observed)."""
    check: bool = True
    """Refuse a gait failing its consistency checks."""

    @classmethod
    def of(cls, kwargs: dict) -> EnvConfig:
        """The config of keyword arguments, an unknown name refused with the valid ones."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(kwargs) - set(names))
        if unknown:
            raise ValueError(f"RabbitIO-v0: unknown argument(s) {unknown}; valid: {', '.join(names)}")
        return cls(**kwargs)


def positive(name: str, value: Any, allow_zero: bool = False) -> float:
    """``value`` as a positive (or non-negative) finite float, or ``ValueError`` naming the argument."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if ok:
        value = float(value)
        ok = np.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        kind = "a non-negative" if allow_zero else "a positive"
        raise ValueError(f"{name} must be {kind} finite number, got {value!r}")
    return value


def checked_settings(c: EnvConfig) -> dict[str, Any]:
    """The scalar settings of a config, validated (a bad one refused naming the argument): the episode, the
    time steps, the noises, the reward's weights, the action map and the loss metric. The gait, the plant,
    the law and the base are checked where they are built (:mod:`rl.env_plants`, :mod:`rl.env_controller`)."""
    from rabbit_hzd.controller import LOSS_METRICS, check_psi_parameters
    from rabbit_hzd.states import parse_sigma

    from .env_actions import ACTION_MAPS
    from .env_reward import LOSS_TRANSFORMS

    out: dict[str, Any] = {}
    out["box_fraction"] = positive("box_fraction", c.box_fraction)
    if out["box_fraction"] > 1.0:
        raise ValueError(f"box_fraction must be in (0, 1] (the default box is sized for the exact correction; "
                         f"give action_scale for a larger one), got {c.box_fraction!r}")
    check_psi_parameters(c.epsilon, c.a)
    out["epsilon"], out["a"] = float(c.epsilon), float(c.a)
    out["agent_period"] = positive("agent_period", c.agent_period)
    if c.episode not in EPISODES:
        raise ValueError(f"episode must be one of {EPISODES}, got {c.episode!r}")
    out["episode"] = c.episode
    if isinstance(c.max_steps, bool) or not isinstance(c.max_steps, (int, np.integer)) or c.max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {c.max_steps!r}")
    out["max_steps"] = int(c.max_steps)
    try:
        out["init_noise"] = parse_sigma(c.init_noise)
    except ValueError:
        raise ValueError(f"init_noise must be a non-negative number or a pair (angles [rad], "
                         f"rates [rad/s]), got {c.init_noise!r}") from None
    out["torque_noise"] = positive("torque_noise", c.torque_noise, allow_zero=True)
    out["dt"] = positive("dt", c.dt)
    if out["agent_period"] < MIN_AGENT_PERIOD:
        raise ValueError(f"agent_period must be at least {MIN_AGENT_PERIOD:g} s (one step of RABBIT "
                         f"would take over {0.4 / MIN_AGENT_PERIOD:.0f} agent periods), got {c.agent_period!r}")
    if out["dt"] < MIN_DT:
        raise ValueError(f"dt must be at least {MIN_DT:g} s (the RK4 step), got {c.dt!r}")
    if out["dt"] > out["agent_period"]:
        raise ValueError(f"dt ({out['dt']:g} s, the RK4 step) must not exceed agent_period "
                         f"({out['agent_period']:g} s, the hold of each action): pass dt <= agent_period")
    out["step_timeout"] = positive("step_timeout", c.step_timeout)
    out["loss_clip"] = positive("loss_clip", c.loss_clip)
    out["alive_bonus"] = float(c.alive_bonus)
    if not np.isfinite(out["alive_bonus"]):
        raise ValueError(f"alive_bonus must be finite, got {c.alive_bonus!r}")
    out["fall_penalty"] = positive("fall_penalty", c.fall_penalty, allow_zero=True)
    out["contact_weight"] = positive("contact_weight", c.contact_weight, allow_zero=True)
    out["contact_margin"] = positive("contact_margin", c.contact_margin, allow_zero=True)
    if not out["contact_margin"] < 1:
        raise ValueError(f"contact_margin must lie in [0, 1), got {c.contact_margin!r}")
    if c.loss_transform not in LOSS_TRANSFORMS:
        raise ValueError(f"loss_transform must be one of {LOSS_TRANSFORMS}, got {c.loss_transform!r}")
    out["loss_transform"] = c.loss_transform
    out["loss_floor"] = positive("loss_floor", c.loss_floor)
    for name in ("action_penalty", "beta_penalty", "du_penalty", "v_noise"):
        out[name] = positive(name, getattr(c, name), allow_zero=True)
    if c.action_map not in ACTION_MAPS:
        raise ValueError(f"action_map must be one of {ACTION_MAPS}, got {c.action_map!r}")
    out["action_map"] = c.action_map
    if c.loss_metric not in LOSS_METRICS:
        raise ValueError(f"loss_metric must be one of {LOSS_METRICS}, got {c.loss_metric!r}")
    out["loss_metric"] = c.loss_metric
    return out
