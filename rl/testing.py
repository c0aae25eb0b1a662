"""Reference implementations for tests and benchmarks (not used by training).

:class:`PlainDDPG` is DDPG written the obvious way -- default ``torch.optim.Adam``, a
Python-loop Polyak average, fresh tensors per batch, ``.item()`` after every update.  The
tests check that :class:`rl.ddpg.DDPGAgent` computes the same update, and
``benchmarks/bench_ddpg.py`` times it as the baseline.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F

from .ddpg import Actor, Critic
from .ddpg_config import DDPGConfig

__all__ = ["PlainDDPG"]


class PlainDDPG:
    """Straightforward DDPG update (the baseline), same math as ``DDPGAgent``.

    Parameters
    ----------
    actor, critic : torch.nn.Module
        Initial online networks; they are deep-copied (ReLUs made out-of-place),
        and the targets are deep copies of those.
    config : DDPGConfig
        Uses ``actor_lr``, ``critic_lr``, ``gamma``, ``tau``, ``grad_clip``.
    """

    def __init__(self, actor: Actor, critic: Critic, config: DDPGConfig) -> None:
        self.config = config
        self.actor, self.critic = copy.deepcopy(actor), copy.deepcopy(critic)
        for net in (self.actor, self.critic):  # plain out-of-place ReLUs
            for m in net.modules():
                if isinstance(m, torch.nn.ReLU):
                    m.inplace = False
        actor, critic = self.actor, self.critic
        self.actor_target = copy.deepcopy(actor)
        self.critic_target = copy.deepcopy(critic)
        self.actor_opt = torch.optim.Adam(actor.parameters(), lr=config.actor_lr)
        self.critic_opt = torch.optim.Adam(critic.parameters(), lr=config.critic_lr)

    def update(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
               next_obs: np.ndarray, terminated: np.ndarray) -> tuple[float, float]:
        """One update from numpy arrays; returns (critic_loss, actor_loss) floats."""
        cfg = self.config
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        act_t = torch.as_tensor(action, dtype=torch.float32)
        rew_t = torch.as_tensor(reward, dtype=torch.float32)
        next_t = torch.as_tensor(next_obs, dtype=torch.float32)
        term_t = torch.as_tensor(terminated, dtype=torch.float32)
        with torch.no_grad():
            next_q = self.critic_target(next_t, self.actor_target(next_t))
            target = rew_t + cfg.gamma * (1.0 - term_t) * next_q
        q = self.critic(obs_t, act_t)
        critic_loss = F.mse_loss(q, target)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.grad_clip)
        self.critic_opt.step()
        actor_loss = -self.critic(obs_t, self.actor(obs_t)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.grad_clip)
        self.actor_opt.step()
        with torch.no_grad():
            for net, tgt in ((self.actor, self.actor_target), (self.critic, self.critic_target)):
                for p, tp in zip(net.parameters(), tgt.parameters()):
                    tp.data.copy_(cfg.tau * p.data + (1.0 - cfg.tau) * tp.data)
        return critic_loss.item(), actor_loss.item()

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action for one observation through torch."""
        with torch.no_grad():
            return self.actor(torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0))[0].numpy()
