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

Between events the walking sub-environments' states live in the vector env's arrays: step a
sub-environment only through the vector env (its own ``envs[i].step()`` in between would not be
seen by the next vector step).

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
from rabbit_hzd.stance_field import N_INFO, N_OBS_OUT, OBS_LAYOUT, Status

from .rabbit_env import EnvConfig, RabbitIOEnv, period_rewards

_Y, _DY, _V, _YDD, _U = (OBS_LAYOUT[k] for k in ("y", "dy", "v", "ydd", "u"))
_LOSS, _LOSS_INT = OBS_LAYOUT["loss"], OBS_LAYOUT["loss_integral"]
_FUSE, _FY = OBS_LAYOUT["friction_use_max"], OBS_LAYOUT["normal_force_min"]
_END = int(Status.END)

__all__ = ["RabbitIOVectorEnv", "MAX_NUM_ENVS"]

MAX_NUM_ENVS = 4096
"""Most sub-environments of one vector environment (each holds its own simulator)."""


class RabbitIOVectorEnv(VectorEnv):
    """``num_envs`` sub-environments of ``RabbitIO-v0`` (the same keyword arguments; see there)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if num_envs > MAX_NUM_ENVS:
            raise ValueError(f"num_envs {num_envs} is more than {MAX_NUM_ENVS} (each sub-environment holds its own "
                             "simulator): use fewer, or several vector environments in processes")
        self._was_reset = False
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
        self._obs = np.zeros((self.num_envs,) + tuple(first.observation_space.shape or ()))
        self._w = np.zeros((self.num_envs, max(first.simulator.law.n_hold, 1)))
        self._groups: list[_Group] | None = None
        self._where: dict[int, tuple[_Group, int]] = {}
        self._steps_all = np.zeros(self.num_envs, dtype=int)
        self._t_all = np.zeros(self.num_envs)
        self._plant_all = np.array([""] * self.num_envs, dtype=object)
        self._f0_all = np.zeros(self.num_envs)
        self._running_reasons = np.array(["running"] * self.num_envs, dtype=object)
        self._no_falls = np.zeros(self.num_envs, dtype=bool)  # the walking rows' "fell" (read only)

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
        self._groups = None
        for i in range(self.num_envs):
            self._track(i)
        self._autoreset[:] = False
        self._was_reset = True
        return self._obs.copy(), _vector_info(infos)

    def step(self, actions):
        if not self._was_reset:
            from gymnasium.error import ResetNeeded

            raise ResetNeeded("RabbitIO-v0 (vector): call reset() before step()")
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
        noise drawn per period, no du_penalty (it needs v(x)), the IO controller as the base (an adaptive base's
        estimator composes each
        action in :meth:`RabbitIOEnv._held_input`; those take :meth:`_step_each`, the same numbers period
        by period)."""
        e = self.envs[0]
        return (e.action_map == "alpha_beta" and not e.torque_noise and not e.v_noise and e.law == "io"
                and not e.du_penalty
                and e.base == "io" and all(env.simulator.loop.compiled for env in self.envs))

    def _step_fast(self, actions: np.ndarray) -> tuple:
        """One step with the action map, the time budget, the integration and the rewards of the
        sub-environments that keep walking vectorized over their structure's arrays (:class:`_Group`);
        a sub-environment whose period ends in an impact or a fall goes through the stepper's and
        the environment's own event logic."""
        n = self.num_envs
        envs = self.envs
        e0 = envs[0]
        clipped = np.maximum(np.minimum(actions, 1.0), -1.0)  # np.clip's values, without its overhead
        W = clipped * e0.action_scale
        penalty = np.zeros(n)
        if e0.action_penalty:
            for i in range(n):  # the single environment's own dot product, bit for bit
                a = clipped[i, :16]
                penalty[i] = e0.action_penalty * float(a @ a)
        if e0.beta_penalty:
            for i in range(n):
                b = clipped[i, 16:20]
                penalty[i] += e0.beta_penalty * float(b @ b)
        rewards = np.zeros(n)
        terms = np.zeros(n, dtype=bool)
        truncs = np.zeros(n, dtype=bool)
        special: dict[int, dict] = {}
        if self._autoreset.any():
            for i in np.flatnonzero(self._autoreset).tolist():
                self._obs[i], special[i] = envs[i].reset()
                self._track(i)
        if self._groups is None:
            self._groups = self._make_groups()
        period = e0.agent_period
        obs_all = np.zeros((n, N_OBS_OUT))  # this step's own: the infos' slices are views of it
        running = np.zeros(n, dtype=bool)
        duration = np.zeros(n)
        for g in self._groups:  # one call into C per compiled structure
            whole = not special or not any(i in special for i in g.idx_list)
            if whole:
                rows = g.rows
            else:  # the sub-environments reset by this step are not stepped by it
                rows = np.array([i not in special for i in g.idx_list])
                if not rows.any():
                    continue
            g.W[:, :W.shape[1]] = W[g.idx] if g.sl is None else W[g.sl]
            for jj in np.flatnonzero(g.dirty & rows).tolist():  # new phases: the stepper's own _begin
                st = g.sts[jj]  # (a lag's motors start at this first held input's command)
                _, _, _, g.PE[jj] = st._begin(g.W[jj, :g.n_hold], period, check=False)
                g.T[jj] = st.t
                g.X[jj] = st._x
                g.S[jj] = st._stats
                st._x, st._stats = g.X[jj], g.S[jj]  # views: the integration and the counts update them
                g.dirty[jj] = False
            if whole:  # the group's own arrays, in place
                sel, idx = g.all_rows, g.idx
                at = g.idx if g.sl is None else g.sl
                T, X, PE = g.T, g.X, g.PE
                t0 = T.copy()
                x0 = X.copy()
                np.minimum(np.add(T, period, out=g.TE), PE, out=g.TE)  # the time budget, as Stepper._begin's
                g.call(g.h)
                status, info, obs = g.status, g.info, g.OBS
            else:
                sel = np.flatnonzero(rows)
                idx = at = g.idx[sel]
                T, X, P, Wr, PE = g.T[sel], g.X[sel], g.P[sel], g.W[sel], g.PE[sel]
                t0 = T.copy()
                x0 = X.copy()
                status, info, obs = g.integ.integrate_many(T, X, P, Wr, np.minimum(T + period, PE), g.h, g.lim)
                g.T[sel] = T
                g.X[sel] = X
            obs_all[at] = obs
            walking = (status == _END) & (T < PE - 1e-12)
            duration[at] = T - t0
            running[at] = walking
            self._t_all[at] = T
            # walking on: the stepper's "running" outcome (its state and counts are views of g.X, g.S)
            sts = g.sts
            if whole and walking.all():  # the common step: every row walks on (slices, no fancy indexing)
                self._obs[at] = X[:, :NX]
                g.S[:, :2] += info[:, :2]
                g.S[:, 2] += 1
                for st, tj in zip(sts, T.tolist()):
                    st.t = tj
                continue
            pos = np.flatnonzero(walking)  # rows of this call
            rows_w = sel[pos]  # their rows of the group
            self._obs[idx[pos]] = X[pos, :NX]
            g.S[rows_w, :2] += info[pos, :2]
            g.S[rows_w, 2] += 1
            for jj, tj in zip(rows_w.tolist(), T[pos].tolist()):
                sts[jj].t = tj
            for j in np.flatnonzero(~walking).tolist():  # an impact, a fall, a budget: the stepper's own logic
                jj, i = int(sel[j]), int(idx[j])
                st = g.sts[jj]
                st._obs[:] = obs[j]
                out = st._end(float(t0[j]), float(PE[j]), Status(int(status[j])), float(T[j]), X[j].copy(), None,
                              info[j])
                self._obs[i], rewards[i], terms[i], truncs[i], special[i] = envs[i]._conclude(
                    out, x0[j], float(penalty[i]))
                g.dirty[jj] = True
                self._steps_all[i] = st.steps
        # the period-mean loss of every row, as the single environment's: the integral over the duration
        loss = obs_all[:, _LOSS].copy()
        np.divide(obs_all[:, _LOSS_INT], duration, out=loss, where=duration > 0)
        if running.all():
            rewards[:] = period_rewards(e0, loss, self._no_falls, obs_all[:, _FUSE], obs_all[:, _FY], penalty,
                                        self._f0_all)  # F_0: each plant's
        elif running.any():
            r = np.flatnonzero(running)
            ob = obs_all[r]
            rewards[r] = period_rewards(e0, loss[r], self._no_falls[r], ob[:, _FUSE], ob[:, _FY], penalty[r],
                                        self._f0_all[r])
        self._autoreset = terms | truncs
        return self._obs.copy(), rewards, terms, truncs, self._info(running, special, obs_all, loss)

    def _track(self, i: int) -> None:
        """Sub-environment ``i`` has a new episode (a new stepper, maybe a new plant): its per-episode
        entries, and its row of its structure's arrays (the groups are rebuilt if its structure changed)."""
        env = self.envs[i]
        st = env._running()
        self._steps_all[i] = st.steps
        self._t_all[i] = st.t
        self._plant_all[i] = env._plant_text
        self._f0_all[i] = env._f0
        if self._groups is None:
            return
        g, jj = self._where[i]
        old = g.sts[jj]
        if old is not st and isinstance(old._stats, np.ndarray):  # the ended episode's counts, its own again
            old._stats = [int(v) for v in old._stats]
        if (env.simulator.loop._built[1], st._h) != g.key:
            self._groups = None  # rebuilt before the integration
            return
        g.sts[jj] = st
        g.P[jj] = st.p
        g.dirty[jj] = True

    def _make_groups(self) -> list[_Group]:
        """The sub-environments grouped by compiled structure (their arrays; every row to be read
        from its stepper at the next step)."""
        keys: dict[Any, list[int]] = {}
        for i, env in enumerate(self.envs):  # one call per library and RK4 step
            keys.setdefault((env.simulator.loop._built[1], env._running()._h), []).append(i)
        groups = [_Group(key, idx, [self.envs[i]._running() for i in idx], self._w.shape[1])
                  for key, idx in keys.items()]
        self._where = {i: (g, jj) for g in groups for jj, i in enumerate(g.idx.tolist())}
        return groups

    def _info(self, running, special, obs_all, loss) -> dict:
        """The vector info: the running sub-environments' from their observation rows and period
        losses, the others' from their own info dicts (gymnasium's layout, each key with its
        ``_key`` mask)."""
        ob = obs_all
        # obs_all is this step's own array: its slices need no copies
        out = {"y": ob[:, _Y], "dy": ob[:, _DY], "v": ob[:, _V], "ydd": ob[:, _YDD], "u": ob[:, _U], "loss": loss,
               "friction_use": ob[:, _FUSE], "normal_force": ob[:, _FY],
               "stop_reason": self._running_reasons.copy(),
               "steps": self._steps_all.copy(), "t": self._t_all.copy(), "plant": self._plant_all.copy()}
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

    def _step_each(self, actions: np.ndarray) -> tuple:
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
            if not env.simulator.loop.compiled or env.simulator.loop.sampled:
                # no C compiler, or the CLF-QP sampled inside the integrator (one loop a call): the env's own step
                self._obs[i], rewards[i], terms[i], truncs[i], infos[i] = env.step(actions[i])
                continue
            w, penalty = env._held_input(actions[i])
            self._w[i, :len(w)] = w
            pending[i] = (env._running()._x, penalty)
            groups.setdefault(env.simulator.loop._built[1], []).append(i)
        for idx in groups.values():  # one call into C per compiled structure
            outs = advance_many([self.envs[i]._running() for i in idx], self._w[idx], self.envs[idx[0]].agent_period,
                                check=False)  # the steppers of one library, RK4, not recording (built so)
            for i, out in zip(idx, outs):
                x_prev, penalty = pending[i]
                self._obs[i], rewards[i], terms[i], truncs[i], infos[i] = self.envs[i]._conclude(out, x_prev, penalty)
        self._autoreset = terms | truncs
        return self._obs.copy(), rewards, terms, truncs, _vector_info(infos)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()


class _Group:
    """The sub-environments of one compiled structure between events: their times, states, phase ends
    (the stepper's time budget), field parameters and held inputs as contiguous arrays, the rows of
    one ``integrate_many`` call.  A row is *dirty* after a reset or an event (its stepper then holds
    the state, and :meth:`rabbit_hzd.simulator.Stepper._begin` starts its next period); otherwise the
    arrays hold it: the walking stepper's state and its counts (``_x``, ``_stats``) are views of its
    rows of ``X`` and ``S``, its time is set after each period."""

    __slots__ = ("key", "idx", "idx_list", "sl", "rows", "all_rows", "sts", "P", "T", "X", "PE", "TE", "W", "S",
                 "dirty", "status", "info", "OBS", "integ", "h", "lim", "n_hold", "call")

    def __init__(self, key: Any, idx: list[int], sts: list, n_w: int) -> None:
        first = sts[0]
        k = len(idx)
        self.key = key
        self.idx = np.asarray(idx, dtype=np.intp)
        self.idx_list = [int(i) for i in idx]
        # the group's rows of the vector arrays as a slice when they are contiguous (one structure: all)
        self.sl = slice(idx[0], idx[0] + k) if self.idx_list == list(range(idx[0], idx[0] + k)) else None
        self.rows = np.ones(k, dtype=bool)
        self.all_rows = np.arange(k)
        self.status = np.zeros(k, dtype=np.int32)
        self.info = np.zeros((k, N_INFO))
        self.sts = list(sts)
        self.P = np.array([st.p for st in sts], dtype=float)
        self.T = np.zeros(k)
        self.X = np.zeros((k, first.sim.loop.nz))
        self.PE = np.zeros(k)
        self.W = np.zeros((k, n_w))
        self.S = np.array([[float(v) for v in st._stats] for st in sts]).reshape(k, 3)  # counts, exact to 2^53
        self.dirty = np.ones(k, dtype=bool)
        self.TE = np.zeros(k)
        self.OBS = np.zeros((k, N_OBS_OUT))
        self.integ = first._integ
        self.h = float(first._h)
        self.lim = np.array(first.sim._lim, dtype=float)
        self.n_hold = first.sim.law.n_hold
        self.call = self.integ.bind_many(self.T, self.X, self.P, self.W, self.TE, self.lim, self.status, self.info,
                                         self.OBS)  # one call into C on these arrays, checked once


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
