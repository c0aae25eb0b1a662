"""Walking evaluation of a policy on RABBIT: steps walked from x+ and from perturbed starts.

Training returns of the one-step episodes of ``RabbitIO-v0`` do not predict walking, so
checkpoints are judged by walking (``scripts/train_rabbit_policies.py``, ``rl train --seeds``).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["walk_score", "WALK_STEPS", "PERTURB_EVAL"]

WALK_STEPS = 200
"""Steps a successful policy walks from every start."""
PERTURB_EVAL = (0.01, 0.05)
"""Std of the perturbed starts: joint angles [rad], joint rates [rad/s]."""


def walk_score(agent_act: Callable[[np.ndarray], np.ndarray], env_kwargs: dict, n_perturbed: int,
               max_steps: int = WALK_STEPS) -> dict:
    """Steps walked (of ``max_steps``) from x+ and from ``n_perturbed`` perturbed starts.

    Parameters
    ----------
    agent_act : callable
        Deterministic policy, observation (14) -> action (20) in [-1, 1].
    env_kwargs : dict
        Keyword arguments of ``RabbitIOEnv`` (the training ones; the episode becomes a walk).
    n_perturbed : int
        Perturbed starts (seeds 10001...) after the walk from x+; skipped when the walk from
        x+ does not reach 20 steps.

    Returns
    -------
    dict
        ``walked`` (steps per start), ``reasons`` ('walking' or the stop reason), ``total``,
        ``success`` (every start walked ``max_steps``), ``rms_y`` [rad] and ``peak_torque``
        [N m] of the walk from x+ (at the ends of the agent periods).
    """
    from .rabbit_env import RabbitIOEnv

    kw = dict(env_kwargs, episode="walk", max_steps=max_steps, torque_noise=0.0,
              init_noise=list(PERTURB_EVAL))
    env = RabbitIOEnv(**kw)
    walked, reasons = [], []
    y2, peak = [], 0.0
    for k in range(n_perturbed + 1):
        options = {"x0": env.gait.x_plus} if k == 0 else None
        obs, _ = env.reset(seed=10_000 + k, options=options)
        steps = 0
        for target in (20, max_steps):  # stop early on a policy that cannot walk 20 steps
            while True:
                obs, _, term, trunc, info = env.step(agent_act(obs))
                if k == 0:
                    y2.append(float(info["y"] @ info["y"]))
                    peak = max(peak, float(np.abs(info["u"]).max()))
                if term or trunc or info["steps"] >= target:
                    break
            steps = info["steps"]
            if term or steps < target:
                break
        walked.append(int(steps))
        reasons.append(info["stop_reason"] if term else "walking")
        if k == 0 and steps < 20:
            break  # not a walker from x+: do not spend time on the perturbed starts
    return {"walked": walked, "reasons": reasons, "total": int(sum(walked)),
            "success": len(walked) == n_perturbed + 1 and min(walked) >= max_steps,
            "rms_y": float(np.sqrt(np.mean(y2))), "peak_torque": peak}
