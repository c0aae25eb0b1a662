"""Walking evaluation of a policy on RABBIT: steps walked from x+ and from perturbed starts.

Training returns of the one-step episodes of ``RabbitIO-v0`` do not predict walking, so
checkpoints are judged by walking (``scripts/train_rabbit_policies.py``, ``rl train --seeds``).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["walk_score", "oracle_walks", "WALK_STEPS", "PERTURB_EVAL"]

WALK_STEPS = 200
"""Steps a successful policy walks from every start."""
PERTURB_EVAL = (0.01, 0.05)
"""Std of the perturbed starts: joint angles [rad], joint rates [rad/s]."""


def _walk_env(env_kwargs: dict, max_steps: int):
    """The environment of the walking evaluation: ``env_kwargs`` as walks of ``max_steps`` steps, no torque
    noise, the evaluation's perturbation (:data:`PERTURB_EVAL`)."""
    from .rabbit_env import RabbitIOEnv

    kwargs: dict[str, Any] = dict(env_kwargs, episode="walk", max_steps=max_steps, torque_noise=0.0,
                                  init_noise=list(PERTURB_EVAL))
    return RabbitIOEnv(**kwargs)


def _reset_start(env, k: int) -> np.ndarray:
    """Start ``k`` of the evaluation (reset seed 10 000 + k; x+ for ``k == 0``, perturbed after): its observation.
    On a plant family each reset draws the stream's next plant, so the k-th start is on its k-th plant."""
    obs, _ = env.reset(seed=10_000 + k, options={"x0": env.gait.x_plus} if k == 0 else None)
    return obs


def walk_score(agent_act: Callable[[np.ndarray], np.ndarray], env_kwargs: dict, n_perturbed: int,
               max_steps: int = WALK_STEPS, stop_early: bool = True) -> dict:
    """Steps walked (of ``max_steps``) from x+ and from ``n_perturbed`` perturbed starts.

    Parameters
    ----------
    agent_act : callable
        Deterministic policy, observation (14) -> action (20) in [-1, 1].
    env_kwargs : dict
        Keyword arguments of ``RabbitIOEnv`` (the training ones; the episode becomes a walk).
    n_perturbed : int
        Perturbed starts (seeds 10001...) after the walk from x+; skipped when the walk from
        x+ does not reach 20 steps, unless ``stop_early`` is False (a family whose oracle falls
        from x+: the other starts are still judged).

    Returns
    -------
    dict
        ``walked`` (steps per start), ``reasons`` ('walking' or the stop reason), ``total``,
        ``success`` (every start walked ``max_steps``), ``rms_y`` [rad] and ``peak_torque``
        [N m] of the walk from x+ (at the ends of the agent periods).
    """
    env = _walk_env(env_kwargs, max_steps)
    walked, reasons = [], []
    y2, peak = [], 0.0
    for k in range(n_perturbed + 1):
        obs = _reset_start(env, k)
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
        if stop_early and k == 0 and steps < 20:
            break  # not a walker from x+: do not spend time on the perturbed starts
    return {"walked": walked, "reasons": reasons, "total": int(sum(walked)),
            "success": len(walked) == n_perturbed + 1 and min(walked) >= max_steps,
            "rms_y": float(np.sqrt(np.mean(y2))), "peak_torque": peak}


def oracle_walks(env_kwargs: dict, n_perturbed: int, max_steps: int = WALK_STEPS) -> list[int]:
    """Steps the oracle walks (of ``max_steps``) from the starts of :func:`walk_score`.

    The oracle is the IO controller on the plant's own rigid-body model (``named_controller("oracle")``),
    the reference of issue 27's family goals ("on the plants where the oracle walks"); for a correction read as
    the CLF-QP's model (``law`` ``clf-qp`` or ``clf-qp-contact``) it is the CLF-QP of that law on the plant's model,
    the reference of its tracking goal (:func:`rl.quality.core_measures`). Each start is the
    one :func:`walk_score` walks with the same ``env_kwargs``: the same reset seeds, so on a plant family
    the same plant of the environment's stream and the same perturbed state. Every start is walked (the
    list has ``n_perturbed + 1`` entries), so that a policy's starts can be matched to the oracle's.
    """
    from rabbit_hzd.controllers import named_controller
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    from .rabbit_env import NX

    env = _walk_env(env_kwargs, max_steps)
    lim = env_kwargs.get("torque_limit")
    if lim is not None:  # the environment's resolved limit is one per joint; the oracle's is one for all
        per_joint = np.broadcast_to(np.asarray(lim, float), (4,))
        if not np.all(per_joint == per_joint[0]):
            raise ValueError(f"oracle_walks: the oracle takes one torque limit for the four joints, got {lim!r}")
        lim = float(per_joint[0])
    law = env_kwargs.get("law", "io")  # a CLF-QP model's reference: the CLF-QP of its law on the plant's model
    ref = {"io": "oracle", "clf-qp": "clf-qp-oracle", "clf-qp-contact": "clf-qp-oracle-contact"}[law]
    ctl = named_controller(ref, epsilon=env.epsilon, a=env.a, torque_limit=lim)
    out = []
    for k in range(n_perturbed + 1):
        obs = _reset_start(env, k)
        spec = env.plant_spec
        loop = build_closed_loop(env.gait, WalkConfig(plant=spec, controller=ctl, dt=spec.rk4_step()))
        out.append(int(loop.run(np.asarray(obs[:NX], float), steps=max_steps, record=False).steps_completed))
    return out
