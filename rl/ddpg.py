"""Deep Deterministic Policy Gradient (Lillicrap et al., 2016) in plain PyTorch.

This module holds the networks and the agent that performs one DDPG update, readable
top to bottom; around it sit :mod:`rl.ddpg_config` (the run configuration),
:mod:`rl.replay_buffer`, :mod:`rl.noise` (exploration) and :mod:`rl.optim` (Polyak
averaging, the direct fused-Adam step). Their names are re-exported here. The
environment loop lives in :mod:`rl.train`.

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

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .ddpg_config import DDPGConfig, config_field_docs
from .noise import GaussianNoise, OrnsteinUhlenbeckNoise, make_noise
from .optim import Adam, polyak_update
from .replay_buffer import Batch, ReplayBuffer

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

    action_scale: torch.Tensor
    action_bias: torch.Tensor
    obs_mean: torch.Tensor
    obs_std: torch.Tensor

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

    obs_mean: torch.Tensor
    obs_std: torch.Tensor

    def __init__(self, obs_dim: int, action_dim: int, hidden: Sequence[int] = (400, 300)) -> None:
        super().__init__()
        self.net = _mlp(int(obs_dim) + int(action_dim), hidden, 1)
        self.register_buffer("obs_mean", torch.zeros(int(obs_dim)))
        self.register_buffer("obs_std", torch.ones(int(obs_dim)))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Return ``Q(s, a)`` of shape ``(B, 1)`` (observation normalized as the actor's)."""
        return self.net(torch.cat([(obs - self.obs_mean) / self.obs_std, action], dim=-1))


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
        self.actor_opt = Adam(self.actor_params, config.actor_lr)
        self.critic_opt = Adam(self.critic_params, config.critic_lr)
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
        self.critic_opt.step()

        actor_loss = -self.critic(obs, self.actor(obs)).mean()
        for p in self.actor_params:
            p.grad = None
        # Gradients only for the actor: the critic's weight gradients of this
        # loss would be discarded anyway (they are zeroed before the next
        # critic step), so skipping them leaves the algorithm unchanged.
        actor_loss.backward(inputs=self.actor_params)
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.actor_params, cfg.grad_clip, foreach=True)
        self.actor_opt.step()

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
        self._np_layers = None
