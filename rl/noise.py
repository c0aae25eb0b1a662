"""Exploration noise for DDPG: Gaussian and Ornstein-Uhlenbeck processes on the action scale."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from .ddpg_config import DDPGConfig

__all__ = ["GaussianNoise", "OrnsteinUhlenbeckNoise", "make_noise"]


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
