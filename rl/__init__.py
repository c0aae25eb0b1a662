"""Reinforcement learning: hand-written DDPG and the RABBIT environment.

``import rl`` registers the gymnasium environment ``RabbitIO-v0``
(:class:`rl.rabbit_env.RabbitIOEnv`; this imports gymnasium, about 0.15 s).
torch, CasADi and the robot model are imported only when one of the names
below is first accessed (module ``__getattr__``) or the environment is made.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "DDPGConfig",
    "DDPGAgent",
    "Actor",
    "Critic",
    "ReplayBuffer",
    "train",
    "evaluate_policy",
    "evaluate_checkpoint",
    "load_checkpoint",
    "save_checkpoint",
    "RabbitIOEnv",
    "Policy",
    "load_policy",
    "save_policy",
    "shipped_policies",
    "ENV_IDS",
]

ENV_IDS = ("RabbitIO-v0",)
"""Environments registered by this package."""


def _register_envs() -> None:
    from gymnasium.envs.registration import register, registry

    if "RabbitIO-v0" not in registry:
        register(id="RabbitIO-v0", entry_point="rl.rabbit_env:RabbitIOEnv",
                 vector_entry_point="rl.vector_env:RabbitIOVectorEnv")


_register_envs()

_LAZY = {
    "DDPGConfig": "rl.ddpg",
    "DDPGAgent": "rl.ddpg",
    "Actor": "rl.ddpg",
    "Critic": "rl.ddpg",
    "ReplayBuffer": "rl.ddpg",
    "train": "rl.train",
    "evaluate_policy": "rl.train",
    "evaluate_checkpoint": "rl.train",
    "load_checkpoint": "rl.train",
    "save_checkpoint": "rl.train",
    "RabbitIOEnv": "rl.rabbit_env",
    "Policy": "rl.policy",
    "load_policy": "rl.policy",
    "save_policy": "rl.policy",
    "shipped_policies": "rl.policy",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rl' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
