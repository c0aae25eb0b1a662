"""The gait, the plants and the start states of ``RabbitIO-v0``: what a reset draws.

A plant is the configured one (``scale``, ``plant``) or the next of a family's stream (``plant_family``,
``plant_seed``: each reset draws one; the first :data:`FAMILY_REFERENCE_PLANTS` of the stream size the
action box and the loss scale).  A start state is the gait's x+ with Gaussian noise projected back onto
the post-impact surface, refused while the uncorrected torque would make the stance foot pull or slip, or
a given ``x0`` projected onto the stance constraint.
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from rabbit_hzd.gait import Gait, load_gait
from rabbit_hzd.kinematics import NU, NX
from rabbit_hzd.model import check_vector
from rabbit_hzd.states import perturb_post_impact, project_to_stance

from .env_config import positive

__all__ = ["FAMILY_REFERENCE_PLANTS", "resolve_gait", "configured_plants", "episode_plant", "contact_refusal",
           "start_state"]

FAMILY_REFERENCE_PLANTS = 8
"""With ``plant_family``: the first plants of its stream that size the action box (the largest
half-widths over them) and the loss scale (the median of their uncorrected losses)."""


def resolve_gait(gait: Any) -> Gait:
    """The gait of the ``gait`` argument (a name, a path or a :class:`~rabbit_hzd.gait.Gait`)."""
    if isinstance(gait, Gait):
        return gait
    if isinstance(gait, (str, os.PathLike)):
        try:
            return load_gait(gait)
        except (OSError, ValueError) as exc:
            raise ValueError(f"gait: {exc}") from None
    raise ValueError(f"gait must be a shipped gait name, a path to a gait file or a Gait, "
                     f"got {type(gait).__name__}")


def configured_plants(scale: Any, plant: Any, plant_family: Any, plant_seed: Any) -> dict[str, Any]:
    """The plants of the arguments: ``plant_spec`` (the configured plant, or a family's first reference plant),
    and with a family ``plant_family``, ``plant_seed``, its stream ``plants`` and ``reference_plants``."""
    from rabbit_hzd.plant import parse_plant, parse_plant_family

    out: dict[str, Any] = {"scale": positive("scale", scale), "plant_family": None}
    if plant_family is None and plant_seed != 0:
        raise ValueError(f"plant_seed = {plant_seed!r} seeds a plant_family's stream: give plant_family too")
    if plant_family is not None:
        if plant is not None or out["scale"] != 1.0:
            raise ValueError("plant_family draws each episode's plant (its scale too): give plant_family, "
                             "or plant / scale, not both")
        try:
            family = parse_plant_family(plant_family)
            out["plants"] = family.stream(plant_seed)
        except ValueError as exc:
            raise ValueError(f"plant_family: {exc}") from None
        out["plant_family"] = family
        out["plant_seed"] = int(plant_seed)
        out["reference_plants"] = family.sample(FAMILY_REFERENCE_PLANTS, out["plant_seed"])
        plant = out["reference_plants"][0]
    try:
        out["plant_spec"] = parse_plant(plant, scale=out["scale"])
    except ValueError as exc:
        raise ValueError(f"plant: {exc}") from None
    return out


def episode_plant(env, options: dict):
    """The plant of the next episode, or None to keep the current one: ``options["plant"]`` (for this episode
    only), the next of the family's stream, or the configured plant again after a given one."""
    if "plant" in options:  # this episode's plant, given (e.g. an evaluation on a chosen plant)
        from rabbit_hzd.plant import parse_plant

        try:
            return parse_plant(options["plant"])
        except ValueError as exc:
            raise ValueError(f"reset options['plant']: {exc}") from None
    if env.plant_family is not None:  # the next plant of the family's stream
        return next(env._plants)
    if env.plant_spec != env._configured_plant:  # a given plant lasts one episode
        return env._configured_plant
    return None


def contact_refusal(env, x) -> str:
    """Why a start state is refused ("" if not): the stance force under the uncorrected torque."""
    loop = env.simulator.loop
    w = env._zero_hold(0.0, x)
    if loop.sampled:  # the QP's torque is not known before its first sample: the saturated u_IO's force
        limit = np.full(NU, np.inf) if env.torque_limit is None else env.torque_limit
        w = np.concatenate([np.clip(env._original.u_io(x), -limit, limit), w])
        # (with a lag the motors deliver that torque too, as full_state sets them for the IO law)
        lam = loop.field(np.concatenate([x, w[:loop.nz - NX]]), env._p_field, w)[2]
    else:
        lam = loop.field(loop.full_state(x, env._p_field, w), env._p_field, w)[2]
    mu = env.plant.params.mu
    if not lam[1] > 0:
        return f"the stance foot would pull on the ground (normal force {lam[1]:.3g} N)"
    if abs(lam[0]) > mu * lam[1]:
        return (f"the stance force is outside the friction cone (|Fx|/Fy = "
                f"{abs(lam[0]) / lam[1]:.3f} > {mu})")
    return ""


def start_state(env, options: dict) -> np.ndarray:
    """The start state of an episode: ``options["x0"]`` projected onto the stance constraint (refused with the
    reason), or x+ perturbed by ``init_noise`` with the environment's generator."""
    if "x0" in options:
        x0 = project_to_stance(env.model, check_vector(options["x0"], NX, "options['x0']"), swing_on_ground=False)
        height = env.model.foot_positions(x0[:7])[1][1]
        if height < -1e-9:
            raise ValueError(f"options['x0']: the swing foot is {-height:.4g} m below the ground; "
                             "start from a stance state with the swing foot on or above it")
        refused = contact_refusal(env, x0)
        if refused:
            raise ValueError(f"options['x0']: {refused} under the original controller's torque")
        return x0
    return perturb_post_impact(env.model, env.gait.x_plus, env.init_noise, env.np_random,
                               accept=lambda x: contact_refusal(env, x))
