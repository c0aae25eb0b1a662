"""The DDPG replay buffer: a ring of transitions, sampled uniformly into preallocated tensors."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch

__all__ = ["Batch", "ReplayBuffer"]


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
