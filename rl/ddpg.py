"""Deep Deterministic Policy Gradient (Lillicrap et al., 2016) in plain PyTorch.

The module holds the algorithm only: the configuration, the actor and critic
networks, the replay buffer, the exploration noise and the agent that performs
one DDPG update. The environment loop lives in :mod:`rl.train`.

The update is the textbook one::

    y      = r + gamma * (1 - terminated) * Q'(s', mu'(s'))
    L_Q    = mean((Q(s, a) - y) ** 2)
    L_mu   = -mean(Q(s, mu(s)))
    theta' <- (1 - tau) * theta' + tau * theta

Only *termination* stops bootstrapping; a time-limit truncation still
bootstraps from ``Q'``. The implementation removes per-step overhead (fused
Adam, foreach Polyak averaging, no host syncs, preallocated batch tensors,
actor gradients only for the actor's parameters, a numpy path for acting)
without changing that math.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import math
from dataclasses import dataclass
from typing import Any, NamedTuple, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "DDPGConfig",
    "Actor",
    "Critic",
    "ReplayBuffer",
    "Batch",
    "GaussianNoise",
    "OrnsteinUhlenbeckNoise",
    "make_noise",
    "td_target",
    "polyak_update",
    "DDPGAgent",
    "config_field_docs",
]

_NOISE_TYPES = ("gaussian", "ou", "none")


@dataclass(frozen=True)
class DDPGConfig:
    """Hyper-parameters and run settings of one DDPG training run.

    Every field carries a one-line docstring (see the source, or
    :func:`config_field_docs`); the CLI builds one flag per field from them.
    Invalid values raise :class:`ValueError` naming the field.
    """

    env_id: str = "Pendulum-v1"
    """Environment id passed to ``gymnasium.make`` (``module:EnvId-v0`` works)."""
    env_kwargs: dict = dataclasses.field(default_factory=dict, hash=False)
    """Keyword arguments of the environment (JSON object), e.g. {"scale": 3.0} for RabbitIO-v0."""
    total_steps: int = 20_000
    """Total number of environment steps to train for."""
    seed: int = 0
    """Seed for torch (network init), numpy (noise, sampling) and the environment."""
    actor_lr: float = 1e-3
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak coefficient of the soft target update (1 = hard copy)."""
    batch_size: int = 256
    """Minibatch size of one gradient step."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity in transitions (ring buffer)."""
    learning_starts: int = 1_000
    """Steps before learning starts (acting uniformly at random, unless warmup_random is off)."""
    warmup_random: bool = True
    """Act uniformly at random before learning_starts; off: the actor plus exploration noise."""
    normalize_obs: bool = False
    """Normalize observations by the mean and std of the first learning_starts ones (fixed after)."""
    init_from: str = ""
    """Checkpoint whose actor and critic (with their targets and observation normalization)
    start this run (fine-tuning; optimisers, buffer and counters start fresh); empty: none."""
    actor_zero_init: bool = False
    """Zero the actor's last layer, so the initial policy is the box centre (RabbitIO-v0: no correction)."""
    train_freq: int = 1
    """Perform gradient steps every this many environment steps."""
    gradient_steps: int = 1
    """Gradient steps performed each time training is triggered."""
    noise_type: str = "gaussian"
    """Exploration noise: 'gaussian', 'ou' (Ornstein-Uhlenbeck) or 'none'."""
    noise_sigma: float = 0.1
    """Noise scale as a fraction of the action half-range (high - low) / 2."""
    ou_theta: float = 0.15
    """Mean-reversion rate of the Ornstein-Uhlenbeck noise."""
    ou_dt: float = 1e-2
    """Time step of the Ornstein-Uhlenbeck noise discretisation."""
    actor_hidden: tuple[int, ...] = (400, 300)
    """Hidden layer widths of the actor (ReLU)."""
    critic_hidden: tuple[int, ...] = (400, 300)
    """Hidden layer widths of the critic (ReLU)."""
    grad_clip: float = 0.0
    """Maximum global gradient norm for actor and critic; 0 disables clipping."""
    eval_every: int = 5_000
    """Evaluate the deterministic policy every this many steps; 0 disables."""
    eval_episodes: int = 10
    """Episodes per evaluation (periodic and final)."""
    eval_seed: int = 12_345
    """Evaluation episode i is reset with seed eval_seed + i."""
    log_every: int = 1_000
    """Write losses to the CSV every this many steps (the only host syncs)."""
    checkpoint_every: int = 0
    """Save a checkpoint every this many steps; 0 saves only at the end."""
    torch_threads: int = 1
    """Number of torch intra-op threads (torch.set_num_threads)."""
    progress: bool = True
    """Show a tqdm progress bar with the latest episode return."""

    def __post_init__(self) -> None:
        # Coerce list-valued hidden sizes (from JSON/checkpoints) to tuples.
        for name in ("actor_hidden", "critic_hidden"):
            value = getattr(self, name)
            if isinstance(value, (int, np.integer)):
                value = (int(value),)
            try:
                value = tuple(int(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a sequence of positive ints, got {value!r}") from None
            if len(value) == 0 or any(v <= 0 for v in value):
                raise ValueError(f"{name} must be a non-empty sequence of positive ints, got {value!r}")
            object.__setattr__(self, name, value)
        if not isinstance(self.init_from, str):
            raise ValueError(f"init_from must be a checkpoint path or empty, got {self.init_from!r}")
        if not isinstance(self.env_id, str) or not self.env_id:
            raise ValueError(f"env_id must be a non-empty string, got {self.env_id!r}")
        if not isinstance(self.env_kwargs, dict) or not all(isinstance(k, str) for k in self.env_kwargs):
            raise ValueError(f"env_kwargs must be a JSON object (dict with string keys), got {self.env_kwargs!r}")
        try:
            kwargs = json.loads(json.dumps(self.env_kwargs, allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"env_kwargs must hold JSON values only (numbers, strings, lists, "
                             f"null): {exc}") from None
        object.__setattr__(self, "env_kwargs", kwargs)
        positive_int = ("total_steps", "batch_size", "buffer_size", "train_freq",
                        "gradient_steps", "eval_episodes", "torch_threads", "log_every")
        for name in positive_int:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        for name in ("learning_starts", "eval_every", "checkpoint_every", "seed", "eval_seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f"{name} must be a non-negative int, got {value!r}")
        for name in ("actor_lr", "critic_lr", "ou_dt"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (0.0 <= self.gamma <= 1.0):
            raise ValueError(f"gamma must lie in [0, 1], got {self.gamma!r}")
        if not (0.0 < self.tau <= 1.0):
            raise ValueError(f"tau must lie in (0, 1], got {self.tau!r}")
        if self.noise_type not in _NOISE_TYPES:
            raise ValueError(f"noise_type must be one of {_NOISE_TYPES}, got {self.noise_type!r}")
        if not (math.isfinite(self.noise_sigma) and self.noise_sigma >= 0):
            raise ValueError(f"noise_sigma must be a non-negative finite number, got {self.noise_sigma!r}")
        if not (math.isfinite(self.ou_theta) and self.ou_theta >= 0):
            raise ValueError(f"ou_theta must be a non-negative finite number, got {self.ou_theta!r}")
        if not (math.isfinite(self.grad_clip) and self.grad_clip >= 0):
            raise ValueError(f"grad_clip must be a non-negative finite number (0 disables), got {self.grad_clip!r}")

    def to_dict(self) -> dict[str, Any]:
        """Return the configuration as a plain ``dict`` (tuples become lists).

        Returns
        -------
        dict
            JSON- and ``torch.load(weights_only=True)``-safe mapping.
        """
        out = dataclasses.asdict(self)
        out["env_kwargs"] = json.loads(json.dumps(self.env_kwargs))
        out["actor_hidden"] = list(self.actor_hidden)
        out["critic_hidden"] = list(self.critic_hidden)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "DDPGConfig":
        """Build a configuration from :meth:`to_dict` output.

        Parameters
        ----------
        data : dict
            Field values; unknown keys raise ``ValueError``.

        Returns
        -------
        DDPGConfig
        """
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown DDPGConfig fields: {sorted(unknown)}")
        return cls(**data)


def config_field_docs() -> dict[str, str]:
    """Return the one-line docstring of every :class:`DDPGConfig` field.

    Returns
    -------
    dict of str to str
        Field name to its attribute docstring (empty if the source is unavailable).
    """
    docs = {f.name: "" for f in dataclasses.fields(DDPGConfig)}
    try:
        tree = ast.parse(inspect.getsource(DDPGConfig))
    except (OSError, TypeError, SyntaxError):
        return docs
    body = tree.body[0].body  # type: ignore[attr-defined]
    for node, nxt in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)):
            docs[node.target.id] = nxt.value.value.strip()
    return docs


def _mlp(in_dim: int, hidden: Sequence[int], out_dim: int) -> nn.Sequential:
    # In-place ReLU is safe after a Linear layer (its backward does not need
    # its output) and saves one allocation per layer; values are unchanged.
    layers: list[nn.Module] = []
    dim = in_dim
    for width in hidden:
        layers += [nn.Linear(dim, width), nn.ReLU(inplace=True)]
        dim = width
    layers.append(nn.Linear(dim, out_dim))
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Deterministic policy ``mu(s)`` bounded to the action box.

    ``mu(s) = tanh(MLP(s)) * scale + bias`` with ``scale = (high - low) / 2`` and
    ``bias = (high + low) / 2`` stored as registered buffers.

    Parameters
    ----------
    obs_dim : int
        Observation dimension.
    action_low, action_high : array_like
        Finite lower and upper action bounds, shape ``(action_dim,)``.
    hidden : sequence of int
        Hidden layer widths.
    """

    def __init__(self, obs_dim: int, action_low: Any, action_high: Any,
                 hidden: Sequence[int] = (400, 300)) -> None:
        super().__init__()
        low = np.asarray(action_low, dtype=np.float32).reshape(-1)
        high = np.asarray(action_high, dtype=np.float32).reshape(-1)
        if low.shape != high.shape or not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError("action_low/action_high must be finite and of equal shape")
        if np.any(high <= low):
            raise ValueError("action_high must exceed action_low element-wise")
        self.obs_dim = int(obs_dim)
        self.action_dim = int(low.size)
        self.net = _mlp(self.obs_dim, hidden, self.action_dim)
        self.register_buffer("action_scale", torch.from_numpy((high - low) / 2.0))
        self.register_buffer("action_bias", torch.from_numpy((high + low) / 2.0))
        self.register_buffer("obs_mean", torch.zeros(self.obs_dim))
        self.register_buffer("obs_std", torch.ones(self.obs_dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Map observations ``(B, obs_dim)`` to actions ``(B, action_dim)`` within bounds.

        The observation is normalized first, ``(obs - obs_mean) / obs_std`` (identity by
        default; see ``DDPGConfig.normalize_obs``).
        """
        h = (obs - self.obs_mean) / self.obs_std
        return torch.tanh(self.net(h)) * self.action_scale + self.action_bias


class Critic(nn.Module):
    """Action-value function ``Q(s, a)``: an MLP on the concatenation ``[s, a]``.

    Parameters
    ----------
    obs_dim, action_dim : int
        Observation and action dimensions.
    hidden : sequence of int
        Hidden layer widths.
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden: Sequence[int] = (400, 300)) -> None:
        super().__init__()
        self.net = _mlp(int(obs_dim) + int(action_dim), hidden, 1)
        self.register_buffer("obs_mean", torch.zeros(int(obs_dim)))
        self.register_buffer("obs_std", torch.ones(int(obs_dim)))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Return ``Q(s, a)`` of shape ``(B, 1)`` (observation normalized as the actor's)."""
        return self.net(torch.cat([(obs - self.obs_mean) / self.obs_std, action], dim=-1))


class Batch(NamedTuple):
    """A minibatch of transitions as float32 tensors (rewards/flags are ``(B, 1)``)."""

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor


class ReplayBuffer:
    """Fixed-capacity ring buffer of transitions in preallocated float32 arrays.

    :meth:`sample` gathers into preallocated arrays and returns tensors that
    *share memory* with them (``torch.from_numpy``): a returned batch is
    valid until the next call to :meth:`sample`.

    Parameters
    ----------
    capacity : int
        Maximum number of stored transitions; older ones are overwritten.
    obs_dim, action_dim : int
        Observation and action dimensions.
    """

    def __init__(self, capacity: int, obs_dim: int, action_dim: int) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be positive, got {capacity!r}")
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros((capacity, action_dim), dtype=np.float32)
        self.rewards = np.zeros((capacity, 1), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.terminated = np.zeros((capacity, 1), dtype=np.float32)
        self.pos = 0
        self.size = 0
        self._batch_size = -1
        self._np_batch: tuple[np.ndarray, ...] = ()
        self._batch: Batch | None = None

    def __len__(self) -> int:
        return self.size

    def add(self, obs: Any, action: Any, reward: float, next_obs: Any, terminated: bool) -> None:
        """Store one transition, overwriting the oldest one when full."""
        i = self.pos
        self.obs[i] = obs
        self.actions[i] = action
        self.rewards[i, 0] = reward
        self.next_obs[i] = next_obs
        self.terminated[i, 0] = float(terminated)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def _ensure_batch(self, batch_size: int) -> None:
        if batch_size == self._batch_size:
            return
        arrays = tuple(np.empty((batch_size,) + a.shape[1:], dtype=np.float32)
                       for a in (self.obs, self.actions, self.rewards, self.next_obs, self.terminated))
        self._np_batch = arrays
        self._batch = Batch(*(torch.from_numpy(a) for a in arrays))
        self._batch_size = batch_size

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """Draw ``batch_size`` transitions uniformly with replacement.

        Parameters
        ----------
        batch_size : int
            Number of transitions.
        rng : numpy.random.Generator
            Source of the indices (keeps sampling seeded).

        Returns
        -------
        Batch
            Tensors backed by reused storage (overwritten by the next call).
        """
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, size=batch_size)
        return self.gather(idx)

    def gather(self, idx: np.ndarray) -> Batch:
        """Return the transitions at indices ``idx`` (same storage rules as :meth:`sample`)."""
        self._ensure_batch(len(idx))
        for src, dst in zip((self.obs, self.actions, self.rewards, self.next_obs, self.terminated),
                            self._np_batch):
            np.take(src, idx, axis=0, out=dst)
        assert self._batch is not None
        return self._batch

    def state_dict(self) -> dict[str, Any]:
        """Return the stored transitions (as tensors) and ring position."""
        n = self.size
        return {
            "capacity": self.capacity, "pos": self.pos, "size": n,
            "obs": torch.from_numpy(self.obs[:n].copy()),
            "actions": torch.from_numpy(self.actions[:n].copy()),
            "rewards": torch.from_numpy(self.rewards[:n].copy()),
            "next_obs": torch.from_numpy(self.next_obs[:n].copy()),
            "terminated": torch.from_numpy(self.terminated[:n].copy()),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict` (capacity must match)."""
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"buffer capacity mismatch: {state['capacity']} vs {self.capacity}")
        n = int(state["size"])
        for name in ("obs", "actions", "rewards", "next_obs", "terminated"):
            getattr(self, name)[:n] = state[name].numpy()
        self.size = n
        self.pos = int(state["pos"])


class GaussianNoise:
    """Independent Gaussian action noise ``sigma * scale * N(0, I)``.

    Parameters
    ----------
    sigma : float
        Standard deviation as a fraction of the action half-range.
    scale : array_like
        Action half-range ``(high - low) / 2``.
    """

    def __init__(self, sigma: float, scale: Any) -> None:
        self.std = sigma * np.asarray(scale, dtype=np.float64)

    def reset(self) -> None:
        """No state to reset."""

    def __call__(self, rng: np.random.Generator) -> np.ndarray:
        """Draw one noise vector."""
        return self.std * rng.standard_normal(self.std.shape)

    def state_dict(self) -> dict[str, Any]:
        """Stateless: empty dict."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Stateless: nothing to restore."""


class OrnsteinUhlenbeckNoise:
    """Temporally correlated Ornstein-Uhlenbeck noise (Euler-Maruyama).

    ``x <- x - theta * x * dt + sigma * sqrt(dt) * N(0, I)``; the returned
    noise is ``x * scale``. :meth:`reset` (at episode start) sets ``x = 0``.

    Parameters
    ----------
    sigma : float
        Diffusion coefficient, in units of the action half-range.
    theta : float
        Mean-reversion rate.
    dt : float
        Time step.
    scale : array_like
        Action half-range ``(high - low) / 2``.
    """

    def __init__(self, sigma: float, theta: float, dt: float, scale: Any) -> None:
        self.sigma, self.theta, self.dt = float(sigma), float(theta), float(dt)
        self.scale = np.asarray(scale, dtype=np.float64)
        self.x = np.zeros_like(self.scale)

    def reset(self) -> None:
        """Restart the process at zero."""
        self.x = np.zeros_like(self.scale)

    def __call__(self, rng: np.random.Generator) -> np.ndarray:
        """Advance the process one step and return the scaled noise."""
        self.x = (self.x - self.theta * self.x * self.dt
                  + self.sigma * math.sqrt(self.dt) * rng.standard_normal(self.x.shape))
        return self.x * self.scale

    def state_dict(self) -> dict[str, Any]:
        """Return the process state."""
        return {"x": torch.from_numpy(self.x.copy())}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore the process state."""
        self.x = state["x"].numpy().astype(np.float64).copy()


def make_noise(config: DDPGConfig, scale: Any) -> GaussianNoise | OrnsteinUhlenbeckNoise | None:
    """Build the exploration noise selected by ``config.noise_type``.

    Parameters
    ----------
    config : DDPGConfig
        Uses ``noise_type``, ``noise_sigma``, ``ou_theta``, ``ou_dt``.
    scale : array_like
        Action half-range.

    Returns
    -------
    GaussianNoise or OrnsteinUhlenbeckNoise or None
        ``None`` for ``noise_type == 'none'``.
    """
    if config.noise_type == "gaussian":
        return GaussianNoise(config.noise_sigma, scale)
    if config.noise_type == "ou":
        return OrnsteinUhlenbeckNoise(config.noise_sigma, config.ou_theta, config.ou_dt, scale)
    return None


def td_target(reward: torch.Tensor, terminated: torch.Tensor, next_q: torch.Tensor,
              gamma: float) -> torch.Tensor:
    """Bellman target ``r + gamma * (1 - terminated) * Q'(s', mu'(s'))``.

    Parameters
    ----------
    reward, terminated, next_q : torch.Tensor
        Shape ``(B, 1)``; ``terminated`` is 1.0 only for true terminal states
        (a time-limit truncation is stored as 0.0 and therefore bootstraps).
    gamma : float
        Discount factor.

    Returns
    -------
    torch.Tensor
        Target values, shape ``(B, 1)``.
    """
    return reward + gamma * (1.0 - terminated) * next_q


def polyak_update(target: Sequence[torch.Tensor], online: Sequence[torch.Tensor], tau: float) -> None:
    """In place ``target <- target + tau * (online - target)`` for lists of tensors."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target), list(online), tau)


def _make_adam(params: list[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):  # pragma: no cover - older torch
        return torch.optim.Adam(params, lr=lr, foreach=True)


class _FusedAdamStep:
    """Call the fused Adam kernel of a ``torch.optim.Adam(fused=True)`` directly.

    ``Optimizer.step`` spends more time in Python bookkeeping (hooks, grouping,
    state checks) than the kernel needs for 130k parameters. This helper
    initialises the optimiser state exactly as ``Adam`` would (zero moments,
    float32 ``step``), keeps the optimiser the owner of that state (so its
    ``state_dict`` stays valid) and issues the same two kernels
    ``Adam.step`` issues (``_foreach_add_`` on the steps, ``_fused_adam_``),
    giving bit-identical results. Falls back to ``opt.step()`` when the
    optimiser is not a plain single-group fused Adam, or when the private
    kernel's signature differs (probed once on throw-away tensors).
    """

    def __init__(self, opt: torch.optim.Optimizer) -> None:
        self.opt = opt
        self.ok = False
        self.refresh()

    def refresh(self) -> None:
        """(Re)bind the state tensors, e.g. after ``opt.load_state_dict``."""
        opt = self.opt
        group = opt.param_groups[0] if len(opt.param_groups) == 1 else {}
        self.ok = (hasattr(torch, "_fused_adam_") and isinstance(opt, torch.optim.Adam)
                   and bool(group.get("fused")) and not group.get("amsgrad")
                   and not group.get("maximize") and group.get("weight_decay", 0) == 0
                   and not group.get("differentiable") and not group.get("capturable")
                   and not isinstance(group.get("lr"), torch.Tensor))
        if self.ok:
            try:  # probe the private kernel's signature once, on throw-away one-element tensors
                probe = [[torch.zeros(1)] for _ in range(4)]
                torch._fused_adam_(*probe, [], [torch.tensor(1.0)], amsgrad=False, lr=1e-3,
                                   beta1=0.9, beta2=0.999, weight_decay=0.0, eps=1e-8,
                                   maximize=False, grad_scale=None, found_inf=None)
            except (TypeError, RuntimeError, NotImplementedError):
                self.ok = False
        if not self.ok:
            return
        self.params = list(group["params"])
        for p in self.params:
            st = opt.state[p]
            if not st:
                st["step"] = torch.tensor(0.0, dtype=torch.float32, device=p.device)
                st["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                st["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        self.steps = [opt.state[p]["step"] for p in self.params]
        self.exp_avgs = [opt.state[p]["exp_avg"] for p in self.params]
        self.exp_avg_sqs = [opt.state[p]["exp_avg_sq"] for p in self.params]
        self.group = group

    def __call__(self) -> None:
        if not self.ok:
            self.opt.step()
            return
        g = self.group
        beta1, beta2 = g["betas"]
        grads = [p.grad for p in self.params]
        torch._foreach_add_(self.steps, 1)
        torch._fused_adam_(self.params, grads, self.exp_avgs, self.exp_avg_sqs, [], self.steps,
                           amsgrad=False, lr=g["lr"], beta1=beta1, beta2=beta2, weight_decay=0.0,
                           eps=g["eps"], maximize=False, grad_scale=None, found_inf=None)


class DDPGAgent:
    """Actor, critic, their targets and optimisers, and the DDPG update.

    Network initialisation uses ``config.seed`` inside a forked torch RNG, so
    constructing an agent never perturbs the global torch RNG and two agents
    with the same config start from identical weights.

    Parameters
    ----------
    obs_dim : int
        Observation dimension.
    action_low, action_high : array_like
        Action bounds, shape ``(action_dim,)``.
    config : DDPGConfig
        Hyper-parameters.
    """

    def __init__(self, obs_dim: int, action_low: Any, action_high: Any, config: DDPGConfig) -> None:
        self.config = config
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            self.actor = Actor(obs_dim, action_low, action_high, config.actor_hidden)
            self.critic = Critic(obs_dim, self.actor.action_dim, config.critic_hidden)
        if config.actor_zero_init:
            last = [m for m in self.actor.net if isinstance(m, nn.Linear)][-1]
            with torch.no_grad():
                last.weight.zero_()
                last.bias.zero_()
        self.actor_target = Actor(obs_dim, action_low, action_high, config.actor_hidden)
        self.critic_target = Critic(obs_dim, self.actor.action_dim, config.critic_hidden)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        self._online = self.actor_params + self.critic_params
        self._targets = list(self.actor_target.parameters()) + list(self.critic_target.parameters())
        self.actor_opt = _make_adam(self.actor_params, config.actor_lr)
        self.critic_opt = _make_adam(self.critic_params, config.critic_lr)
        self._actor_step = _FusedAdamStep(self.actor_opt)
        self._critic_step = _FusedAdamStep(self.critic_opt)
        self.n_updates = 0
        self._np_layers: list[tuple[np.ndarray, np.ndarray]] | None = None

    @property
    def obs_dim(self) -> int:
        """Observation dimension."""
        return self.actor.obs_dim

    @property
    def action_dim(self) -> int:
        """Action dimension."""
        return self.actor.action_dim

    # ------------------------------------------------------------------ acting
    def set_obs_normalization(self, mean: Any, std: Any) -> None:
        """Fix the observation normalization of the actor, the critic and their targets.

        Parameters
        ----------
        mean, std : array_like (obs_dim)
            Networks see ``(obs - mean) / std``; ``std`` must be positive.
        """
        m = torch.as_tensor(np.asarray(mean, np.float32).reshape(-1))
        sd = torch.as_tensor(np.asarray(std, np.float32).reshape(-1))
        if m.shape != (self.obs_dim,) or sd.shape != (self.obs_dim,) or not bool((sd > 0).all()):
            raise ValueError(f"obs normalization needs mean and positive std of shape ({self.obs_dim},)")
        for net in (self.actor, self.critic, self.actor_target, self.critic_target):
            net.obs_mean.copy_(m)
            net.obs_std.copy_(sd)

    def _numpy_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        # ``detach().numpy()`` views share memory with the parameters, which the
        # optimiser and ``load_state_dict`` update in place: the cache never
        # goes stale, so no refresh is needed after an update.
        if self._np_layers is None:
            linears = [m for m in self.actor.net if isinstance(m, nn.Linear)]
            self._np_layers = [(m.weight.detach().numpy().T, m.bias.detach().numpy()) for m in linears]
            self._np_scale = self.actor.action_scale.numpy()
            self._np_bias = self.actor.action_bias.numpy()
            self._np_mean = self.actor.obs_mean.numpy()  # views: follow set_obs_normalization
            self._np_std = self.actor.obs_std.numpy()
        return self._np_layers

    def act(self, obs: Any) -> np.ndarray:
        """Deterministic action ``mu(obs)`` computed with numpy matmuls.

        Parameters
        ----------
        obs : array_like
            One observation ``(obs_dim,)`` or a batch ``(B, obs_dim)``.

        Returns
        -------
        numpy.ndarray
            float32 action(s) within the action bounds.
        """
        layers = self._numpy_layers()
        x = (np.asarray(obs, dtype=np.float32) - self._np_mean) / self._np_std
        for w_t, b in layers[:-1]:
            x = x @ w_t
            x += b
            np.maximum(x, 0.0, out=x)
        w_t, b = layers[-1]
        x = x @ w_t
        x += b
        np.tanh(x, out=x)
        x *= self._np_scale
        x += self._np_bias
        return x

    @torch.no_grad()
    def act_torch(self, obs: Any) -> np.ndarray:
        """Deterministic action through the torch actor (reference for :meth:`act`)."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        return self.actor(x).numpy()

    # ---------------------------------------------------------------- learning
    def update(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Perform one DDPG update: critic step, actor step, soft target update.

        Parameters
        ----------
        batch : Batch
            Minibatch of float32 tensors.

        Returns
        -------
        critic_loss, actor_loss : torch.Tensor
            Detached 0-d tensors (call ``.item()`` only when logging).
        """
        cfg = self.config
        obs, action, reward, next_obs, terminated = batch
        with torch.no_grad():
            next_q = self.critic_target(next_obs, self.actor_target(next_obs))
            target = td_target(reward, terminated, next_q, cfg.gamma)
        critic_loss = F.mse_loss(self.critic(obs, action), target)
        for p in self.critic_params:  # == critic_opt.zero_grad(set_to_none=True), minus overhead
            p.grad = None
        critic_loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.critic_params, cfg.grad_clip, foreach=True)
        self._critic_step()

        actor_loss = -self.critic(obs, self.actor(obs)).mean()
        for p in self.actor_params:
            p.grad = None
        # Gradients only for the actor: the critic's weight gradients of this
        # loss would be discarded anyway (they are zeroed before the next
        # critic step), so skipping them leaves the algorithm unchanged.
        actor_loss.backward(inputs=self.actor_params)
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.actor_params, cfg.grad_clip, foreach=True)
        self._actor_step()

        polyak_update(self._targets, self._online, cfg.tau)
        self.n_updates += 1
        return critic_loss.detach(), actor_loss.detach()

    # ------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """Return network and optimiser ``state_dict``s and the update count."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict` (parameters are copied in place).

        Checkpoints written before the observation normalization existed load with
        the identity normalization.
        """
        for name in ("actor", "critic", "actor_target", "critic_target"):
            net_state = dict(state[name])
            net_state.setdefault("obs_mean", torch.zeros(self.obs_dim))
            net_state.setdefault("obs_std", torch.ones(self.obs_dim))
            getattr(self, name).load_state_dict(net_state)
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.n_updates = int(state["n_updates"])
        self._actor_step.refresh()
        self._critic_step.refresh()
        self._np_layers = None
