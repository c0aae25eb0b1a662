"""The configuration of one DDPG run: :class:`DDPGConfig` and its field documentation.

Every field of :class:`DDPGConfig` carries a one-line docstring; :func:`config_field_docs`
reads them back from the source, so ``python -m rl train --help`` documents each flag with the
same sentence as the dataclass (one source for the CLI, the notebooks and the checkpoints).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["DDPGConfig", "config_field_docs", "NOISE_TYPES"]

MAX_TOTAL_STEPS = 1_000_000_000
"""Largest training budget [environment steps]."""
MAX_BUFFER = 50_000_000

MAX_HIDDEN_UNITS = 16_384
"""Most units of one hidden layer (``--actor-hidden``, ``--critic-hidden``)."""

MAX_TORCH_THREADS = 256
"""Most torch intra-op threads (``torch.set_num_threads``: 10 000 hung and 100 000 crashed torch)."""
"""Largest replay buffer [transitions]."""

NOISE_TYPES = ("gaussian", "ou", "none")
"""Exploration noise processes: Gaussian, Ornstein-Uhlenbeck, none."""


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
    init_actor_from: str = ""
    """Instead of ``init_from``: a policy (a shipped name or a ``.pt`` with its card, ``rl.policy``) whose actor and
    observation normalization start the actor and its target; the critic starts fresh (a policy file holds no
    critic). The environment's action box must be the policy's. Empty: none."""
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
            if len(value) > 16 or max(value) > MAX_HIDDEN_UNITS:
                raise ValueError(f"{name} {list(value)}: at most 16 layers of at most {MAX_HIDDEN_UNITS} units (a "
                                 "layer of 10^8 units does not fit in memory; the paper's is 400-300)")
            object.__setattr__(self, name, value)
        if not isinstance(self.init_from, str):
            raise ValueError(f"init_from must be a checkpoint path or empty, got {self.init_from!r}")
        if not isinstance(self.init_actor_from, str):
            raise ValueError(f"init_actor_from must be a policy name or path, or empty, got {self.init_actor_from!r}")
        if self.init_from and self.init_actor_from:
            raise ValueError("init_from and init_actor_from each start the networks: give one (init_from a checkpoint "
                             "with its critic, init_actor_from a policy)")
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
        if self.total_steps > MAX_TOTAL_STEPS:
            raise ValueError(f"total_steps {self.total_steps} is more than {MAX_TOTAL_STEPS} (at a few hundred "
                             "environment steps a second, months of training)")
        for name, bound, why in (("eval_episodes", 10_000, "each a whole episode, at every evaluation"),
                                 ("batch_size", 1_000_000, "one minibatch's tensors in memory"),
                                 ("gradient_steps", 10_000, "per environment step"),
                                 ("train_freq", 1_000_000, "environment steps between updates"),
                                 ("torch_threads", MAX_TORCH_THREADS, "torch's intra-op threads; more hang or crash "
                                  "torch")):
            if getattr(self, name) > bound:
                raise ValueError(f"{name} {getattr(self, name)} is more than {bound} ({why})")
        if self.buffer_size > MAX_BUFFER:
            raise ValueError(f"buffer_size {self.buffer_size} is more than {MAX_BUFFER} transitions (the buffer is "
                             "allocated up front)")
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
        if self.noise_type not in NOISE_TYPES:
            raise ValueError(f"noise_type must be one of {NOISE_TYPES}, got {self.noise_type!r}")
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
    def from_dict(cls, data: dict[str, Any]) -> DDPGConfig:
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
