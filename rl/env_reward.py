"""The reward of ``RabbitIO-v0`` per agent period (the formula is the environment's docstring's).

:func:`period_reward` is one environment's; :func:`period_rewards` the same operations over a vector
environment's sub-environments.  ``env`` is any object with the reward settings of
:class:`~rl.env_config.EnvConfig` (``loss_scale``, ``loss_clip``, ``loss_transform``, ``loss_floor``,
``alive_bonus``, ``fall_penalty``, ``contact_weight``, ``contact_margin``) and ``_f0`` [N].
"""
from __future__ import annotations

import numpy as np

__all__ = ["LOSS_TRANSFORMS", "period_reward", "period_rewards"]

LOSS_TRANSFORMS = ("clip", "log", "sqrt")
"""How the period loss enters the reward: ``"clip"`` -min(l/c, l_max) (linear), ``"log"``
-log10(min(l/c, l_max) + l_floor) (every factor of ten toward zero loss is worth the same),
``"sqrt"`` -sqrt(min(l/c, l_max)) (the RMS tracking defect: a cone in the added torque, whose
slope does not vanish at the optimum as the loss's own does)."""

def period_rewards(env, loss: np.ndarray, fell: np.ndarray, friction_use: np.ndarray, normal_force: np.ndarray,
                   penalty: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """The rewards of agent periods, arrays over a vector environment's sub-environments: the
    vector form of :class:`RabbitIOEnv`'s Reward (its ``_conclude``: the same operations in the same
    order, tested equal bit for bit), with the reward settings of ``env`` (``loss_scale``,
    ``loss_clip``, ``loss_transform``, ``loss_floor``, ``alive_bonus``, ``fall_penalty``,
    ``contact_weight``, ``contact_margin``), the period losses [rad^2/s^4 or N^2 m^2], falls, the
    contact margins, the action penalties and F_0 [N]."""
    with np.errstate(invalid="ignore", over="ignore"):
        ell = np.where(np.isfinite(loss), np.minimum(loss / env.loss_scale, env.loss_clip), env.loss_clip)
        if env.loss_transform == "log":
            reward = -np.log10(ell + env.loss_floor)
        elif env.loss_transform == "sqrt":
            reward = -np.sqrt(ell)
        else:
            reward = -ell
        reward = reward + (np.where(fell, -env.fall_penalty, env.alive_bonus) - penalty)
        if env.contact_weight:
            m = env.contact_margin
            df = np.maximum(friction_use - m, 0.0) / (1.0 - m)
            dn = np.maximum(f0 - normal_force, 0.0) / f0
            pf, pn = np.minimum(df * df, 4.0), np.minimum(dn * dn, 4.0)
            both = pf + pn
            reward = np.where(np.isfinite(both), reward - env.contact_weight * both, reward)
    return reward


def period_reward(env, loss: float, fell: bool, penalty: float, friction_use: float, normal_force: float) -> float:
    """The reward of one agent period of :class:`~rl.rabbit_env.RabbitIOEnv` (the scalar form of
    :func:`period_rewards`: the same operations in the same order, tested equal bit for bit)."""
    ell = min(loss / env.loss_scale, env.loss_clip) if np.isfinite(loss) else env.loss_clip
    if env.loss_transform == "log":
        reward = -np.log10(ell + env.loss_floor)
    elif env.loss_transform == "sqrt":
        reward = -np.sqrt(ell)
    else:
        reward = -ell
    reward += (-env.fall_penalty if fell else env.alive_bonus) - penalty
    if env.contact_weight:
        m = env.contact_margin
        df = max(friction_use - m, 0.0) / (1.0 - m)
        dn = max(env._f0 - normal_force, 0.0) / env._f0
        pf, pn = min(df * df, 4.0), min(dn * dn, 4.0)
        if np.isfinite(pf + pn):
            reward -= env.contact_weight * (pf + pn)
    return float(reward)
