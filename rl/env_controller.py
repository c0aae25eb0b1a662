"""The controller ``RabbitIO-v0`` corrects, from the registry: its law, its base and the closed loop of a plant.

The environment keeps no lists of its own: ``law`` is one of
:data:`rabbit_hzd.controllers.CORRECTABLE_LAWS` (the IO law, or the CLF-QP reading the correction as
its model) and ``base`` is :func:`rabbit_hzd.controllers.base_controller`'s (a card's base name, a
registered IO controller on the nominal or an estimated model, or a user's law ``module:attribute``).
The agent supplies the held terms period by period: the loop's correction is a
:class:`~rabbit_hzd.controllers.HeldCorrection` without a hold.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from rabbit_hzd.controllers import (
    CORRECTABLE_LAWS,
    Controller,
    ControllerDefinitionError,
    EstimatedModel,
    HeldCorrection,
    base_controller,
    parse,
)

from .env_actions import box_reference_scale, correction_scales

__all__ = ["check_law_and_base", "loop_controller", "build_plant_loop", "default_action_scale", "base_torque"]


def check_law_and_base(law: Any, base: Any, settings: dict) -> Controller:
    """The base controller of ``(law, base)`` (:func:`rabbit_hzd.controllers.base_controller`), refused with
    the argument's name when the registry does not have it or the combination is not one the environment
    trains (the CLF-QP law and a base other than the nominal IO controller take the paper's action map and
    no noise; a user's base takes law 'io')."""
    if law not in CORRECTABLE_LAWS:
        raise ValueError(f"law must be one of {CORRECTABLE_LAWS}, got {law!r}")
    plain = (settings["v_noise"] or settings["torque_noise"] or settings["action_map"] != "alpha_beta")
    if law != "io" and plain:
        raise ValueError(f"law {law!r} (the correction read as the CLF-QP's model) takes the paper's "
                         "action map, no v_noise (the QP's virtual input is not psi_a's) and no torque_noise "
                         "(it would perturb the QP's model, not the torque)")
    try:
        b = base_controller(base)
    except ControllerDefinitionError as exc:
        raise ValueError(str(exc)) from None
    if b.is_qp:  # the CLF-QP's estimated model: a correction of the plant divided by its estimated scale
        assert b.clf is not None
        if law == "io" or plain or abs(settings["agent_period"] - b.clf.period) > 1e-12:
            raise ValueError(f"base {base!r} (the CLF-QP's estimated model, sampled with the QP) takes a CLF-QP law "
                             f"({', '.join(x for x in CORRECTABLE_LAWS if x != 'io')}), the paper's action map, no "
                             f"noise and agent_period = the QP's period ({b.clf.period:g} s)")
        return b
    if str(b) != "io" and (law != "io" or plain):
        kind = ("the correction added to a user's law" if b.is_user else
                "the correction scaled by the adaptive controller's mass scale")
        raise ValueError(f"base {base!r} ({kind}) takes law 'io', the paper's action map, no v_noise and no "
                         "torque_noise")
    return b


def loop_controller(env) -> Controller:
    """The controller of the environment's loops: its law (or its user's base) with psi_a and the loss
    metric, and a held correction the agent supplies (no hold)."""
    held = HeldCorrection(None, env.agent_period, kind="rl", source="RabbitIO-v0", v_offset=env.v_noise > 0)
    if env.base_controller.is_user:
        return dataclasses.replace(env.base_controller, correction=held)
    c = parse(env.law)
    law = dataclasses.replace(c.law, epsilon=env.epsilon, a=env.a, loss_metric=env.loss_metric)
    return dataclasses.replace(c, law=law, correction=held)


def build_plant_loop(env, spec):
    """The :class:`~rabbit_hzd.walking.ClosedLoop` of a plant (the one assembly,
    :func:`rabbit_hzd.walking.build_closed_loop`: about 2 ms, nothing compiled), errors naming the
    environment's arguments."""
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    try:
        dt = spec.rk4_step(env.dt)  # a lag shorter than dt is stepped at its lag (as sweeps and families do)
        config = WalkConfig(controller=loop_controller(env), plant=spec, dt=dt, steps=env.max_steps)
    except ValueError as exc:  # name the environment's arguments, not the config's fields
        raise ValueError(str(exc).replace("WalkConfig.", "").replace("IOLaw.", "").replace("QpLaw.", "")
                         .replace("PlantSpec.actuator_lag", "plant actuator_lag")) from None
    return build_closed_loop(env.gait, config)


def estimator(env):
    """A fresh estimator of an estimated base, on the nominal model's terms (None for another base)."""
    model = env.base_controller.model
    if not isinstance(model, EstimatedModel):
        return None
    if env.base_controller.is_qp:  # fitted to the torques the env's CLF-QP applies, with its model composed
        return env.loop.adaptive_qp(env.torque_limit, dataclasses.replace(model.settings, period=env.agent_period))
    from rabbit_hzd.adaptive import adaptive_hold

    return adaptive_hold(env._original, env.agent_period, env.torque_limit,
                         dataclasses.replace(model.settings, period=env.agent_period))


def base_torque(env, t: float, x: np.ndarray) -> np.ndarray | None:
    """The torque of a user's plain-callable base at ``(t, x)`` (4, checked finite), held over the period as the
    last entries of the held vector; None for any other base."""
    user = env.loop.user
    if user is None:
        return None
    from rabbit_hzd.walking import _user_hold

    return _user_hold(user[0], env.base_controller.name)(t, x[:14])


def default_action_scale(env) -> np.ndarray:
    """The default box of the environment's current plant (:func:`~rl.env_actions.correction_scales`): for an
    estimated base a 50 % mismatch's (a correction of the plant divided by its estimated scale); otherwise
    the plant's own exact correction's, at least a uniform scale's."""
    if isinstance(env.base_controller.model, EstimatedModel):
        return correction_scales(env._original, box_reference_scale(1.0))
    box = correction_scales(env._original, box_reference_scale(env.scale))
    if env._oracle is not None:  # the plant's own correction, at least the uniform floor
        box = np.maximum(box, correction_scales(env._original, 1.0, exact=env._rigid_correction))
    return box



