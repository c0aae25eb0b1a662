"""DDPG training loop, evaluation, checkpoints and CSV logging.

A run directory ``out`` receives

* ``episodes.csv`` -- ``step, episode, return, length`` for every finished episode;
* ``losses.csv``   -- ``step, critic_loss, actor_loss`` every ``log_every`` steps;
* ``evals.csv``    -- ``step, mean_return, std_return`` for periodic/final evaluations;
* ``checkpoint.pt`` -- see :func:`save_checkpoint`;
* ``summary.json`` -- final evaluation and wall time;
* TensorBoard event files under ``out/tb`` if ``tensorboard`` is installed.

Resume semantics
----------------
A checkpoint holds the networks, targets, optimisers, the replay buffer, the
numpy RNG (noise and minibatch sampling), the noise state, the environment's
RNG and all counters. A checkpoint taken at an episode boundary (in
particular when ``total_steps`` is a multiple of the episode length, or the
episode just ended) resumes *bit-identically*: the continued run produces the
same weights, losses and returns as an uninterrupted one. A checkpoint taken
mid-episode cannot restore the simulator's internal state in general; on
resume that partial episode is dropped and a new one starts, so learning
continues correctly but not identically.
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rabbit_hzd.files import write_text

from .ddpg import DDPGAgent, DDPGConfig, ReplayBuffer, make_noise

__all__ = [
    "CheckpointError",
    "TrainingDiverged",
    "check_checkpoint",
    "TrainResult",
    "train",
    "evaluate_policy",
    "evaluate_checkpoint",
    "save_checkpoint",
    "load_checkpoint",
    "make_env",
    "agent_from_checkpoint",
    "evaluation_env",
]

CHECKPOINT_VERSION = 1


@dataclass
class TrainResult:
    """Outcome of :func:`train`.

    Attributes
    ----------
    agent : DDPGAgent
        The trained agent.
    episode_returns : list of float
        Return of every finished episode of this call (resumed runs: only new ones).
    episode_steps : list of int
        Global step at which each of those episodes ended.
    losses : list of tuple
        ``(step, critic_loss, actor_loss)`` logged every ``log_every`` steps.
    evals : list of tuple
        ``(step, mean_return, std_return)``.
    final_eval : tuple of float or None
        ``(mean_return, std_return)`` of the final evaluation.
    wall_time : float
        Seconds spent in this call.
    steps : int
        Global environment step count at the end.
    buffer : ReplayBuffer or None
        The replay buffer at the end of training.
    """

    agent: DDPGAgent
    episode_returns: list[float] = field(default_factory=list)
    episode_steps: list[int] = field(default_factory=list)
    losses: list[tuple[int, float, float]] = field(default_factory=list)
    evals: list[tuple[int, float, float]] = field(default_factory=list)
    final_eval: tuple[float, float] | None = None
    wall_time: float = 0.0
    steps: int = 0
    buffer: ReplayBuffer | None = None


def make_env(env_id: str, **kwargs: Any) -> Any:
    """``gymnasium.make(env_id)`` with a check for a 1-D bounded Box action space.

    Parameters
    ----------
    env_id : str
        Any registered id, including ``"module:EnvId-v0"``.
    **kwargs
        Forwarded to ``gymnasium.make``.

    Returns
    -------
    gymnasium.Env
    """
    import gymnasium as gym

    env = gym.make(env_id, **kwargs)
    a_space, o_space = env.action_space, env.observation_space
    if not isinstance(a_space, gym.spaces.Box) or len(a_space.shape) != 1:
        raise ValueError(f"{env_id}: DDPG needs a 1-D Box action space, got {a_space}")
    if not (np.all(np.isfinite(a_space.low)) and np.all(np.isfinite(a_space.high))):
        raise ValueError(f"{env_id}: action space must be bounded, got {a_space}")
    if not isinstance(o_space, gym.spaces.Box) or len(o_space.shape) != 1:
        raise ValueError(f"{env_id}: DDPG needs a 1-D Box observation space, got {o_space}")
    return env


def evaluate_policy(policy: Callable[[np.ndarray], np.ndarray], env_id: str, episodes: int,
                    seed: int, env: Any = None, env_kwargs: dict | None = None) -> np.ndarray:
    """Run ``episodes`` episodes of a deterministic policy.

    Parameters
    ----------
    policy : callable
        Maps one observation to one action.
    env_id : str
        Environment id (ignored if ``env`` is given).
    episodes : int
        Number of episodes; episode ``i`` is reset with seed ``seed + i``.
    seed : int
        Base reset seed.
    env : gymnasium.Env, optional
        Reuse this environment instead of making one.
    env_kwargs : dict, optional
        Keyword arguments of the environment made (ignored if ``env`` is given).

    Returns
    -------
    numpy.ndarray
        Undiscounted return of every episode.
    """
    own = env is None
    if own:
        env = make_env(env_id, **(env_kwargs or {}))
    returns = np.zeros(episodes)
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + i)
            done, total = False, 0.0
            while not done:
                obs, reward, terminated, truncated, _ = env.step(policy(obs))
                total += float(reward)
                done = terminated or truncated
            returns[i] = total
    finally:
        if own:
            env.close()
    return returns


def _rng_state(gen: np.random.Generator) -> dict[str, Any]:
    return dict(gen.bit_generator.state)


def _rng_from_state(state: dict[str, Any]) -> np.random.Generator:
    bitgen = getattr(np.random, state["bit_generator"])()
    bitgen.state = state
    return np.random.Generator(bitgen)


def save_checkpoint(path: str | os.PathLike[str], agent: DDPGAgent, step: int,
                    extra: dict[str, Any] | None = None) -> None:
    """Save an agent (and optional training state) with ``torch.save``.

    The file contains only tensors, plain containers and numbers, so it loads
    with ``torch.load(path, weights_only=True)``.

    Parameters
    ----------
    path : path-like
        Destination file (written atomically via a temporary file).
    agent : DDPGAgent
        Networks, targets, optimisers and update count are saved.
    step : int
        Global environment step.
    extra : dict, optional
        Further state (replay buffer, RNGs, counters) stored under ``"train"``.
    """
    payload = {
        "version": CHECKPOINT_VERSION,
        "config": agent.config.to_dict(),
        "obs_dim": agent.obs_dim,
        "action_low": (agent.actor.action_bias - agent.actor.action_scale).clone(),
        "action_high": (agent.actor.action_bias + agent.actor.action_scale).clone(),
        "step": int(step),
        "agent": agent.state_dict(),
        "train": extra or {},
    }
    bad = _non_finite(payload["agent"], "agent")
    if bad:  # never over a good checkpoint
        raise TrainingDiverged(f"training diverged by step {step}: {bad} is not finite (lower --actor-lr / "
                               "--critic-lr); the last checkpoint is kept")
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


class CheckpointError(ValueError):
    """A file that loads but is not a usable checkpoint (:func:`check_checkpoint` says why)."""


class TrainingDiverged(RuntimeError):
    """The agent's weights or actions became non-finite (a learning rate too large, a reward that blows up)."""


def _non_finite(tree: Any, where: str = "") -> str | None:
    """The first place in a nested dict / list of tensors and numbers holding a NaN or an infinity, or None."""
    if isinstance(tree, torch.Tensor):
        if tree.is_floating_point() and not bool(torch.isfinite(tree).all()):
            return where or "a tensor"
        return None
    if isinstance(tree, float):
        return None if np.isfinite(tree) else (where or "a number")
    items: list[tuple[Any, Any]]
    if isinstance(tree, dict):
        items = list(tree.items())
    elif isinstance(tree, (list, tuple)):
        items = list(enumerate(tree))
    else:
        return None
    for k, v in items:
        found = _non_finite(v, f"{where}.{k}" if where else str(k))
        if found:
            return found
    return None


def check_checkpoint(ckpt: Any) -> str | None:
    """What makes a loaded checkpoint unusable, or None: not a checkpoint's dict, another format version, a step
    that is not a whole number >= 0, or a non-finite weight (a run that diverged, or an edited file)."""
    if not isinstance(ckpt, dict) or not {"config", "agent", "obs_dim", "step"} <= set(ckpt):
        return "a torch file but not a checkpoint of 'python -m rl train'"
    version = ckpt.get("version", CHECKPOINT_VERSION)
    if version != CHECKPOINT_VERSION:
        return (f"a checkpoint of format version {version!r}; this package reads version {CHECKPOINT_VERSION} "
                "(train it again, or use the package version that wrote it)")
    step = ckpt["step"]
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        return f"its step {step!r} is not a whole number >= 0 (an edited file?)"
    bad = _non_finite(ckpt["agent"], "agent")
    if bad:
        return f"{bad} holds non-finite values (NaN or inf): the run diverged, or the file was edited"
    return None


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load a checkpoint with ``torch.load(..., weights_only=True)`` (never full pickle).

    Raises
    ------
    CheckpointError
        When the file loads but is not a usable checkpoint (:func:`check_checkpoint`).
    """
    from .policy import safe_torch_load

    ckpt = safe_torch_load(path)
    problem = check_checkpoint(ckpt)
    if problem:
        raise CheckpointError(f"{path}: {problem}")
    return ckpt


def agent_from_checkpoint(ckpt: dict[str, Any]) -> DDPGAgent:
    """Rebuild a :class:`DDPGAgent` from a loaded checkpoint dict."""
    config = DDPGConfig.from_dict(ckpt["config"])
    agent = DDPGAgent(int(ckpt["obs_dim"]), ckpt["action_low"].numpy(), ckpt["action_high"].numpy(), config)
    agent.load_state_dict(ckpt["agent"])
    return agent


def evaluation_env(config: DDPGConfig, env_id: str | None = None,
                   env_kwargs: dict | None = None) -> tuple[str, dict]:
    """The environment id and keyword arguments to evaluate a checkpoint's agent on.

    The stored ones, with ``env_kwargs`` overriding some of them; another ``env_id``
    drops the stored keyword arguments (they belong to the training environment).
    """
    kwargs = dict(config.env_kwargs) if env_id in (None, config.env_id) else {}
    kwargs.update(env_kwargs or {})
    return env_id or config.env_id, kwargs


def evaluate_checkpoint(path: str | os.PathLike[str], episodes: int = 10, seed: int | None = None,
                        env_id: str | None = None, env_kwargs: dict | None = None) -> dict[str, Any]:
    """Evaluate the deterministic policy of a checkpoint.

    Parameters
    ----------
    path : path-like
        Checkpoint written by :func:`train`.
    episodes : int
        Number of episodes.
    seed : int, optional
        Base reset seed (default: the checkpoint config's ``eval_seed``).
    env_id : str, optional
        Override the environment id stored in the checkpoint (the stored
        keyword arguments are then dropped).
    env_kwargs : dict, optional
        Override some of the stored environment keyword arguments.

    Returns
    -------
    dict
        ``mean_return``, ``std_return``, ``returns``, ``episodes``, ``env_id``,
        ``env_kwargs``, ``step``.
    """
    ckpt = load_checkpoint(path)
    agent = agent_from_checkpoint(ckpt)
    env_id, kwargs = evaluation_env(agent.config, env_id, env_kwargs)
    seed = agent.config.eval_seed if seed is None else seed
    returns = evaluate_policy(agent.act, env_id, episodes, seed, env_kwargs=kwargs)
    return {"mean_return": float(returns.mean()), "std_return": float(returns.std()),
            "returns": [float(r) for r in returns], "episodes": int(episodes),
            "env_id": env_id, "env_kwargs": kwargs, "step": int(ckpt["step"])}


class _CsvLog:
    def __init__(self, path: Path, header: list[str], append: bool, upto_step: int | None = None) -> None:
        exists = append and path.exists()
        if exists and upto_step is not None:  # a resume: the rows written after the checkpoint are not kept
            _truncate_log(path, upto_step)
        self._fh = open(path, "a" if exists else "w", newline="")
        self._w = csv.writer(self._fh)
        if not exists:
            self._w.writerow(header)

    def row(self, values: list[Any]) -> None:
        self._w.writerow(values)
        self._fh.flush()  # rows are rare (episodes, log_every, evals): keep files live

    def close(self) -> None:
        self._fh.close()


def _truncate_log(path: Path, upto_step: int) -> None:
    """Keep the header and the rows of ``path`` whose ``step`` (first column) is at most ``upto_step``: a run
    interrupted after its last checkpoint wrote rows that the resumed run writes again."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return
    kept = [rows[0]]
    for r in rows[1:]:
        try:
            if r and float(r[0]) <= upto_step:
                kept.append(r)
        except ValueError:  # a torn last line
            continue
    if len(kept) == len(rows):
        return
    from rabbit_hzd.files import atomic_path

    with atomic_path(path) as staged, open(staged, "w", newline="") as fh:
        csv.writer(fh).writerows(kept)


def _tensorboard_writer(log_dir: Path) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional
        return None
    return SummaryWriter(str(log_dir))


def actor_start_refusal(policy: str, env: Any) -> tuple[Any, str]:
    """``(policy, "")`` when the policy ``policy`` (a shipped name or a ``.pt`` with its card) can start the actor of
    a run on ``env`` (``DDPGConfig.init_actor_from``), else ``(None, a one-line reason)``: the policy must load, the
    environment's action box must be its, and so must the law, the action map and the base its actions are read
    in (on an environment that resolves its arguments, RabbitIO-v0)."""
    from .policy import PolicyError, load_policy

    try:
        pol = load_policy(policy)
    except PolicyError as exc:
        return None, str(exc)
    box = getattr(env.unwrapped, "action_scale", None)
    if box is not None and (np.shape(box) != np.shape(pol.action_scale)
                            or not np.allclose(box, pol.action_scale, rtol=1e-12, atol=0.0)):
        return None, (f"the environment's action box is not policy {pol.name!r}'s: its actions would mean other "
                      "terms (give the environment the card's action_scale)")
    resolved = getattr(env.unwrapped, "resolved_kwargs", None)
    if callable(resolved):
        have, card = resolved(), pol.env_kwargs
        for key, default in (("law", "io"), ("action_map", "alpha_beta"), ("base", "io")):
            if card.get(key, default) != have.get(key, default):
                return None, (f"policy {pol.name!r} acts in {key} {card.get(key, default)!r}, the environment in "
                              f"{have.get(key, default)!r}: its actions would be read otherwise")
    return pol, ""


def _start_actor_from_policy(agent: DDPGAgent, policy: str, env: Any) -> None:
    """The actor and its target of ``agent`` from a policy's layers, the networks' observation normalization from
    its (``DDPGConfig.init_actor_from``); the critic keeps its fresh start. Refused (ValueError) unless
    :func:`actor_start_refusal` accepts the policy and its layers fit the actor."""
    from torch import nn

    pol, why = actor_start_refusal(policy, env)
    if pol is None:
        raise ValueError(f"init_actor_from: {why}")
    linear = [m for m in agent.actor.modules() if isinstance(m, nn.Linear)]
    shapes = [tuple(m.weight.shape) for m in linear]
    if shapes != [W.shape for W, _ in pol.layers]:
        raise ValueError(f"init_actor_from: policy {pol.name!r}'s layers {[W.shape for W, _ in pol.layers]} do not "
                         f"fit the actor {shapes} (actor_hidden and the observation must be the policy's)")
    with torch.no_grad():
        for m, (W, b) in zip(linear, pol.layers):
            m.weight.copy_(torch.as_tensor(W, dtype=m.weight.dtype))
            m.bias.copy_(torch.as_tensor(b, dtype=m.bias.dtype))
    agent.set_obs_normalization(pol.obs_mean, pol.obs_std)
    agent.actor_target.load_state_dict(agent.actor.state_dict())
    agent._np_layers = None


def train(config: DDPGConfig, out_dir: str | os.PathLike[str] | None = None,
          resume: str | os.PathLike[str] | None = None, total_steps: int | None = None,
          on_eval: Callable[[int, DDPGAgent], Any] | None = None) -> TrainResult:
    """Train DDPG on ``config.env_id``.

    Parameters
    ----------
    config : DDPGConfig
        Hyper-parameters. When resuming, the checkpoint's config is used
        (only ``total_steps``, ``progress`` and the logging/eval intervals may differ).
    out_dir : path-like, optional
        Run directory for CSVs, checkpoint and summary; ``None`` writes nothing.
    resume : path-like, optional
        Checkpoint to continue from (see the module docstring for exactness).
    total_steps : int, optional
        Override ``config.total_steps`` (global step count to reach).
    on_eval : callable (step, agent) -> Any, optional
        Called after every periodic and the final evaluation (e.g. a walking
        evaluation that keeps the best checkpoint); a return value of ``True``
        stops training early.

    Returns
    -------
    TrainResult
    """
    t_start = time.perf_counter()
    ckpt = load_checkpoint(resume) if resume is not None else None
    if ckpt is not None:
        saved = DDPGConfig.from_dict(ckpt["config"])
        config = replace(saved, total_steps=config.total_steps, progress=config.progress,
                         eval_every=config.eval_every, eval_episodes=config.eval_episodes,
                         log_every=config.log_every, checkpoint_every=config.checkpoint_every,
                         torch_threads=config.torch_threads)
    if total_steps is not None:
        config = replace(config, total_steps=total_steps)
    cfg = config
    torch.set_num_threads(cfg.torch_threads)

    env = make_env(cfg.env_id, **cfg.env_kwargs)
    resolved = getattr(env.unwrapped, "resolved_kwargs", None)
    if callable(resolved):
        # store what the env derived from its arguments (e.g. RabbitIO-v0's action map), so
        # that evaluation with other arguments keeps them
        cfg = config = replace(cfg, env_kwargs=resolved())
    obs_dim = env.observation_space.shape[0]
    low = env.action_space.low.astype(np.float32)
    high = env.action_space.high.astype(np.float32)
    act_dim = low.size
    scale = (high.astype(np.float64) - low) / 2.0

    agent = DDPGAgent(obs_dim, low, high, cfg)
    if cfg.init_from and ckpt is None:
        src = load_checkpoint(cfg.init_from)["agent"]
        for name in ("actor", "critic", "actor_target", "critic_target"):
            net_state = dict(src[name])
            net_state.setdefault("obs_mean", torch.zeros(obs_dim))
            net_state.setdefault("obs_std", torch.ones(obs_dim))
            getattr(agent, name).load_state_dict(net_state)
        agent._np_layers = None
    if cfg.init_actor_from and ckpt is None:
        _start_actor_from_policy(agent, cfg.init_actor_from, env)
    buffer = ReplayBuffer(cfg.buffer_size, obs_dim, act_dim)  # np.zeros: pages are committed lazily
    noise = make_noise(cfg, scale)
    rng = np.random.default_rng(cfg.seed)
    env.action_space.seed(cfg.seed)
    torch.manual_seed(cfg.seed)

    step, episode, ep_return, ep_len = 0, 0, 0.0, 0
    need_seed_reset = True
    obs: np.ndarray | None = None
    if ckpt is not None:
        tr = ckpt["train"]
        agent.load_state_dict(ckpt["agent"])
        step = int(ckpt["step"])
        episode = int(tr["episode"])
        if "buffer" in tr:
            if int(tr["buffer"]["capacity"]) != buffer.capacity:
                buffer = ReplayBuffer(int(tr["buffer"]["capacity"]), obs_dim, act_dim)
            buffer.load_state_dict(tr["buffer"])
        rng = _rng_from_state(tr["rng"])
        if noise is not None and "noise" in tr:
            noise.load_state_dict(tr["noise"])
        if "env_rng" in tr:
            env.reset(seed=cfg.seed)  # creates the env RNG; its state is replaced next
            env.unwrapped.np_random = _rng_from_state(tr["env_rng"])
            need_seed_reset = False
        if "torch_rng" in tr:
            torch.set_rng_state(tr["torch_rng"])
        if not tr.get("at_episode_boundary", True):
            # The simulator state of a partial episode cannot be restored: drop it.
            if noise is not None:
                noise.reset()

    out = Path(out_dir) if out_dir is not None else None
    logs: dict[str, _CsvLog] = {}
    tb = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        append = ckpt is not None
        upto = step if ckpt is not None else None  # the checkpoint's step: later rows are written again
        logs["episodes"] = _CsvLog(out / "episodes.csv", ["step", "episode", "return", "length"], append, upto)
        logs["losses"] = _CsvLog(out / "losses.csv", ["step", "critic_loss", "actor_loss"], append, upto)
        logs["evals"] = _CsvLog(out / "evals.csv", ["step", "mean_return", "std_return"], append, upto)
        tb = _tensorboard_writer(out / "tb")

    result = TrainResult(agent=agent)
    eval_env = None

    def run_eval() -> tuple[float, float]:
        nonlocal eval_env
        if eval_env is None:
            eval_env = make_env(cfg.env_id, **cfg.env_kwargs)
        rets = evaluate_policy(agent.act, cfg.env_id, cfg.eval_episodes, cfg.eval_seed, env=eval_env)
        m, s = float(rets.mean()), float(rets.std())
        result.evals.append((step, m, s))
        if "evals" in logs:
            logs["evals"].row([step, m, s])
        if tb is not None:
            tb.add_scalar("eval/mean_return", m, step)
        return m, s

    def checkpoint_extra(at_boundary: bool) -> dict[str, Any]:
        extra: dict[str, Any] = {
            "episode": episode, "rng": _rng_state(rng), "buffer": buffer.state_dict(),
            "torch_rng": torch.get_rng_state(), "at_episode_boundary": at_boundary,
        }
        if noise is not None:
            extra["noise"] = noise.state_dict()
        if not need_seed_reset:
            extra["env_rng"] = _rng_state(env.unwrapped.np_random)
        return extra

    bar = None
    if cfg.progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.total_steps, initial=step, desc=cfg.env_id, unit="step",
                   dynamic_ncols=True, mininterval=0.5)
    losses: tuple[torch.Tensor, torch.Tensor] | None = None
    try:
        while step < cfg.total_steps:
            if obs is None:
                if need_seed_reset:
                    obs, _ = env.reset(seed=cfg.seed)
                    need_seed_reset = False
                else:
                    obs, _ = env.reset()
                if noise is not None:
                    noise.reset()
                ep_return, ep_len = 0.0, 0

            if step < cfg.learning_starts and cfg.warmup_random:
                action = rng.uniform(low, high).astype(np.float32)
            else:
                action = agent.act(obs)
                if not np.all(np.isfinite(action)):
                    raise TrainingDiverged(f"training diverged at step {step}: the actor's action is not finite "
                                           "(lower --actor-lr / --critic-lr, or check the reward's scale); the "
                                           "last checkpoint is kept")
                if noise is not None:
                    action = np.clip(action + noise(rng), low, high).astype(np.float32)

            next_obs, reward, terminated, truncated, _ = env.step(action)
            buffer.add(obs, action, float(reward), next_obs, bool(terminated))
            obs = next_obs
            ep_return += float(reward)
            ep_len += 1
            step += 1

            if step == max(cfg.learning_starts, 1) and cfg.normalize_obs and not (cfg.init_from or cfg.init_actor_from):
                n = len(buffer)
                mean = buffer.obs[:n].mean(axis=0)
                std = np.maximum(buffer.obs[:n].std(axis=0), 1e-2)
                agent.set_obs_normalization(mean, std)
            if step > cfg.learning_starts and step % cfg.train_freq == 0:
                for _ in range(cfg.gradient_steps):
                    losses = agent.update(buffer.sample(cfg.batch_size, rng))

            if terminated or truncated:
                episode += 1
                result.episode_returns.append(ep_return)
                result.episode_steps.append(step)
                if "episodes" in logs:
                    logs["episodes"].row([step, episode, ep_return, ep_len])
                if tb is not None:
                    tb.add_scalar("train/episode_return", ep_return, step)
                if bar is not None:
                    bar.set_postfix(ret=f"{ep_return:.1f}", refresh=False)
                obs = None

            if losses is not None and step % cfg.log_every == 0:
                c, a = float(losses[0].item()), float(losses[1].item())
                result.losses.append((step, c, a))
                if "losses" in logs:
                    logs["losses"].row([step, c, a])
                if tb is not None:
                    tb.add_scalar("train/critic_loss", c, step)
                    tb.add_scalar("train/actor_loss", a, step)
            if cfg.eval_every and step % cfg.eval_every == 0 and step < cfg.total_steps:
                run_eval()
                if on_eval is not None and on_eval(step, agent) is True:
                    break
            if out is not None and cfg.checkpoint_every and step % cfg.checkpoint_every == 0:
                save_checkpoint(out / "checkpoint.pt", agent, step, checkpoint_extra(obs is None))
            if bar is not None:
                bar.update(1)
    except BaseException:  # a diverged agent, Ctrl-C: the logs closed with what they hold
        for log in logs.values():
            log.close()
        raise
    finally:
        if bar is not None:
            bar.close()

    result.final_eval = run_eval()
    if on_eval is not None:
        on_eval(step, agent)
    result.steps = step
    result.buffer = buffer
    result.wall_time = time.perf_counter() - t_start
    if out is not None:
        save_checkpoint(out / "checkpoint.pt", agent, step, checkpoint_extra(obs is None))
        summary = {"env_id": cfg.env_id, "env_kwargs": cfg.env_kwargs, "seed": cfg.seed, "steps": step,
                   "mean_return": result.final_eval[0], "std_return": result.final_eval[1],
                   "eval_episodes": cfg.eval_episodes, "wall_time_s": result.wall_time,
                   "config": cfg.to_dict()}
        write_text(out / "summary.json", json.dumps(summary, indent=2))
    for log in logs.values():
        log.close()
    if tb is not None:
        tb.close()
    env.close()
    if eval_env is not None:
        eval_env.close()
    return result
