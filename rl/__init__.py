"""Reinforcement learning: hand-written DDPG and the RABBIT environment.

``import rl`` is cheap: torch and gymnasium are imported only when one of the
names below is first accessed (module ``__getattr__``).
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
]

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
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rl' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
