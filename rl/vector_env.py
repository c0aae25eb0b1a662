"""``gymnasium.make_vec("RabbitIO-v0", num_envs=N, ...)``: N sub-environments stepped in one call into C.

Each sub-environment is a :class:`rl.rabbit_env.RabbitIOEnv` with its own plant (with
``plant_family``, sub-environment ``i`` draws from the family's stream of seed
``plant_seed + i``, one plant per episode); the action box and the loss scale are the first
sub-environment's, so one policy acts on all of them.  A step maps each action to its held
input as the single environment does (:meth:`RabbitIOEnv._held_input`), integrates every
sub-environment's agent period in one call into the compiled library
(:func:`rabbit_hzd.simulator.advance_many`; sub-environments of another structure, a plant with
an actuator lag among plants without, go in a second call), and turns each result into the
single environment's observation, reward and info (:meth:`RabbitIOEnv._conclude`): the same
numbers as N separate environments, stepped one by one.

Autoreset: gymnasium's ``NEXT_STEP`` mode (a sub-environment whose episode ended is reset by the
next ``step``, which returns its first observation with reward 0).  ``infos`` are gymnasium's
vector form (each key an array over the sub-environments, with its ``_key`` mask).
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .rabbit_env import EnvConfig, RabbitIOEnv

__all__ = ["RabbitIOVectorEnv"]


class RabbitIOVectorEnv(VectorEnv):
    """``num_envs`` sub-environments of ``RabbitIO-v0`` (the same keyword arguments; see there)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        kwargs.pop("max_episode_steps", None)  # gymnasium's, not the environment's (no time limit here)
        config = kwargs.pop("config", None)
        if config is None:
            config = EnvConfig.of(kwargs)
        elif kwargs:
            raise ValueError("RabbitIO-v0: give an EnvConfig or keyword arguments, not both")
        first = RabbitIOEnv(config=config)
        shared = dataclasses.replace(config, action_scale=[float(v) for v in first.action_scale],
                                     loss_scale=first.loss_scale)
        family = config.plant_family is not None
        self.envs = [first] + [RabbitIOEnv(config=dataclasses.replace(shared, plant_seed=config.plant_seed + i)
                                           if family else shared) for i in range(1, int(num_envs))]
        self.num_envs = int(num_envs)
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, self.num_envs)
        self.action_space = batch_space(first.action_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._obs = np.zeros((self.num_envs,) + first.observation_space.shape)
        self._w = np.zeros((self.num_envs, max(first.controller.n_hold, 1)))

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Reset every sub-environment (``seed``: an int seeds sub-environment i with seed + i, or a
        list of one seed per sub-environment)."""
        seeds = ([None] * self.num_envs if seed is None else [seed + i for i in range(self.num_envs)]
                 if isinstance(seed, (int, np.integer)) else list(seed))
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset: give one seed per sub-environment ({self.num_envs}), got {len(seeds)}")
        infos = []
        for i, (env, s) in enumerate(zip(self.envs, seeds)):
            self._obs[i], info = env.reset(seed=s, options=options)
            infos.append(info)
        self._autoreset[:] = False
        return self._obs.copy(), _vector_info(infos)

    def step(self, actions):
        from rabbit_hzd.simulator import advance_many

        actions = np.asarray(actions, dtype=float)
        if actions.shape != (self.num_envs,) + self.single_action_space.shape:
            raise ValueError(f"actions must have shape ({self.num_envs}, {self.single_action_space.shape[0]}), "
                             f"got {actions.shape}")
        rewards = np.zeros(self.num_envs)
        terms = np.zeros(self.num_envs, dtype=bool)
        truncs = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict] = [{}] * self.num_envs
        groups: dict[Any, list[int]] = {}
        pending: dict[int, tuple] = {}
        for i, env in enumerate(self.envs):
            if self._autoreset[i]:
                self._obs[i], infos[i] = env.reset()
                continue
            if not env.simulator.loop.compiled:  # no C compiler: the environment's own step
                self._obs[i], rewards[i], terms[i], truncs[i], infos[i] = env.step(actions[i])
                continue
            w, penalty = env._held_input(actions[i])
            self._w[i, :len(w)] = w
            pending[i] = (env._stepper._x, penalty)
            groups.setdefault(env.simulator.loop._built[1], []).append(i)
        for idx in groups.values():  # one call into C per compiled structure
            outs = advance_many([self.envs[i]._stepper for i in idx], self._w[idx], self.envs[idx[0]].agent_period,
                                check=False)  # the steppers of one library, RK4, not recording (built so)
            for i, out in zip(idx, outs):
                x_prev, penalty = pending[i]
                self._obs[i], rewards[i], terms[i], truncs[i], infos[i] = self.envs[i]._conclude(out, x_prev, penalty)
        self._autoreset = terms | truncs
        return self._obs.copy(), rewards, terms, truncs, _vector_info(infos)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()


def _vector_info(infos: list[dict]) -> dict:
    """Gymnasium's vector info of one info dict per sub-environment: each key an array over the
    sub-environments (stacked along the first axis; strings as an object array) and ``_key`` the
    mask of those that have it (a sub-environment reset by this step has the keys of a reset)."""
    out: dict = {}
    n = len(infos)
    keys = dict.fromkeys(k for info in infos for k in info)
    for k in keys:
        have = [k in info for info in infos]
        values = [info.get(k) for info in infos]
        sample = next(v for v in values if v is not None)
        if isinstance(sample, str):
            arr = np.array(["" if v is None else v for v in values], dtype=object)
        else:
            ref = np.asarray(sample)
            arr = np.zeros((n,) + ref.shape, dtype=ref.dtype if ref.dtype != bool else bool)
            for i, v in enumerate(values):
                if v is not None:
                    arr[i] = v
        out[k] = arr
        out["_" + k] = np.array(have)
    return out
