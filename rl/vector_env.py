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
from functools import cached_property
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rabbit_hzd.kinematics import NX
from rabbit_hzd.stance_field import N_OBS_OUT, OBS_LAYOUT, Status

from .rabbit_env import EnvConfig, RabbitIOEnv, period_rewards

_Y, _DY, _V, _YDD, _U = (OBS_LAYOUT[k] for k in ("y", "dy", "v", "ydd", "u"))
_LOSS, _LOSS_INT = OBS_LAYOUT["loss"], OBS_LAYOUT["loss_integral"]
_FUSE, _FY = OBS_LAYOUT["friction_use_max"], OBS_LAYOUT["normal_force_min"]
_END = int(Status.END)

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
        self._obs_block = np.zeros((self.num_envs, N_OBS_OUT))
        self._plan = None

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
        self._plan = None
        return self._obs.copy(), _vector_info(infos)

    def step(self, actions):
        actions = np.asarray(actions, dtype=float)
        if actions.shape != (self.num_envs,) + self.single_action_space.shape:
            raise ValueError(f"actions must have shape ({self.num_envs}, {self.single_action_space.shape[0]}), "
                             f"got {actions.shape}")
        if not np.isfinite(actions).all():
            raise ValueError(f"actions contain non-finite values in rows "
                             f"{np.flatnonzero(~np.isfinite(actions).all(axis=1)).tolist()}")
        if self._fast:
            return self._step_fast(actions)
        return self._step_each(actions)

    @cached_property
    def _fast(self) -> bool:
        """The vectorized step applies: every sub-environment compiled, the paper's action map, no
        noise drawn per period (those take :meth:`_step_each`, the same numbers period by period)."""
        e = self.envs[0]
        return (e.action_map == "alpha_beta" and not e.torque_noise and not e.v_noise
                and all(env.simulator.loop.compiled for env in self.envs))

    def _step_fast(self, actions):
        """One step with the action map, the integration and the rewards of the sub-environments
        that keep walking vectorized; a sub-environment whose period ends in an impact or a fall
        goes through the stepper's and the environment's own event logic."""
        n = self.num_envs
        envs = self.envs
        e0 = envs[0]
        clipped = np.clip(actions, -1.0, 1.0)
        W = clipped * e0.action_scale
        penalty = np.zeros(n)
        if e0.action_penalty:
            for i in range(n):  # the single environment's own dot product, bit for bit
                a = clipped[i, :16]
                penalty[i] = e0.action_penalty * float(a @ a)
        rewards = np.zeros(n)
        terms = np.zeros(n, dtype=bool)
        truncs = np.zeros(n, dtype=bool)
        special: dict[int, dict] = {}
        if self._autoreset.any():
            for i in np.flatnonzero(self._autoreset):
                self._obs[i], special[i] = envs[i].reset()
            self._plan = None  # new steppers (and maybe plants of another structure)
        if self._plan is None:
            self._plan = self._make_plan()
        period = e0.agent_period
        obs_all = self._obs_block
        running = np.zeros(n, dtype=bool)
        duration = np.zeros(n)
        for idx, sts, p in self._plan:  # one call into C per compiled structure
            if special:  # the sub-environments reset by this step are not stepped by it
                keep = [j for j, i in enumerate(idx) if i not in special]
                if not keep:
                    continue
                idx, sts, p = [idx[j] for j in keep], [sts[j] for j in keep], p[keep]
            k = len(idx)
            t = np.empty(k)
            x = np.empty((k, sts[0].sim.loop.nz))
            t_end = np.empty(k)
            phase_end = np.empty(k)
            w = np.zeros((k, self._w.shape[1]))
            w[:, :W.shape[1]] = W[idx]
            n_hold = sts[0].sim.law.n_hold
            for j, st in enumerate(sts):  # (a lag's motors start at this first held input's command)
                _, t_end[j], _, phase_end[j] = st._begin(w[j, :n_hold], period, check=False)
                t[j] = st.t
                x[j] = st._x
            t0 = t.copy()
            status, info, obs = sts[0]._integ.integrate_many(t, x, p, w, t_end, sts[0]._h, sts[0].sim._lim)
            walking = (status == _END) & (t < phase_end - 1e-12)
            obs_all[idx] = obs
            duration[idx] = t - t0
            running[idx] = walking
            steps, evals = info[:, 0].astype(int).tolist(), info[:, 1].astype(int).tolist()
            for j, (i, st) in enumerate(zip(idx, sts)):
                if walking[j]:  # walking on: the fast path (the stepper's "running" outcome)
                    st.t, st._x = float(t[j]), x[j]
                    stats = st._stats
                    stats[0] += steps[j]
                    stats[1] += evals[j]
                    stats[2] += 1
                else:  # an impact, a fall, a budget: the stepper's and the environment's own logic
                    st._obs[:] = obs[j]
                    x_prev = st._x
                    out = st._end(float(t0[j]), float(phase_end[j]), Status(int(status[j])), float(t[j]),
                                  x[j].copy(), None, info[j])
                    self._obs[i], rewards[i], terms[i], truncs[i], special[i] = envs[i]._conclude(
                        out, x_prev, float(penalty[i]))
        # the period-mean loss of every row, as the single environment's: the integral over the duration
        with np.errstate(invalid="ignore", divide="ignore"):
            loss = np.where(duration > 0, obs_all[:, _LOSS_INT] / np.where(duration > 0, duration, 1.0),
                            obs_all[:, _LOSS])
        r = np.flatnonzero(running)
        if len(r):
            ob = obs_all[r]
            rewards[r] = period_rewards(e0, loss[r], np.zeros(len(r), dtype=bool), ob[:, _FUSE], ob[:, _FY],
                                        penalty[r], np.array([envs[i]._f0 for i in r]))  # F_0: each plant's
            for i in r:
                self._obs[i] = envs[i]._stepper._x[:NX]
        self._autoreset = terms | truncs
        return self._obs.copy(), rewards, terms, truncs, self._info(running, special, obs_all, loss)

    def _make_plan(self) -> list[tuple[list[int], list, np.ndarray]]:
        """The sub-environments grouped by compiled structure: (indices, steppers, their field
        parameters stacked), valid until the next reset (a stepper's parameters are fixed)."""
        groups: dict[Any, list[int]] = {}
        for i, env in enumerate(self.envs):
            groups.setdefault(env.simulator.loop._built[1], []).append(i)
        plan = []
        for idx in groups.values():
            sts = [self.envs[i]._stepper for i in idx]
            plan.append((idx, sts, np.array([st.p for st in sts])))
        return plan

    def _info(self, running, special, obs_all, loss) -> dict:
        """The vector info: the running sub-environments' from their observation rows and period
        losses, the others' from their own info dicts (gymnasium's layout, each key with its
        ``_key`` mask)."""
        n = self.num_envs
        envs = self.envs
        ob = obs_all
        out = {"y": ob[:, _Y].copy(), "dy": ob[:, _DY].copy(), "v": ob[:, _V].copy(), "ydd": ob[:, _YDD].copy(),
               "u": ob[:, _U].copy(), "loss": loss, "friction_use": ob[:, _FUSE].copy(),
               "normal_force": ob[:, _FY].copy(),
               "stop_reason": np.array(["running"] * n, dtype=object),
               "steps": np.array([e._stepper.steps for e in envs]), "t": np.array([e._stepper.t for e in envs]),
               "plant": np.array([e._plant_text for e in envs], dtype=object)}
        mask = {k: running.copy() for k in out}
        for i, info in special.items():
            for k in out:
                if k in info:
                    out[k][i] = info[k]
                    mask[k][i] = True
                else:
                    mask[k][i] = False
        for k in list(out):
            out["_" + k] = mask[k]
        return out

    def _step_each(self, actions):
        from rabbit_hzd.simulator import advance_many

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
