"""Trained RL-enhanced controllers: the actor's weights plus a JSON card, loaded safely.

A policy file pair ``NAME.pt`` / ``NAME.json``:

* ``NAME.pt`` -- a dict of tensors only (``torch.load(..., weights_only=True)``):
  the actor's layers ``"0.weight"``, ``"0.bias"``, ... (the ``Linear`` layers of
  the MLP, in order) and the observation normalization ``"obs_mean"``,
  ``"obs_std"`` (14 each; zeros and ones when none was used);
* ``NAME.json`` -- the card: ``env_id``, ``env_kwargs`` (with the action map
  ``action_scale``), ``hidden``, ``steps``, ``seed``, ``wall_time_s``,
  ``command`` and ``evaluation``.

``rl.load_policy("scale3")`` loads a shipped policy (``rl/policies/``); a path
loads any other.  The policy maps a state (stance-foot frame) to the action of
``RabbitIO-v0`` and to the learned terms alpha(x), beta(x) of
u = u_IO + alpha(x) v + beta(x); :meth:`Policy.hold` plugs it into
:meth:`rabbit_hzd.Simulator.run` as the held input of
``IOController(gait, correction=True)``, exactly as the environment applies it.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Policy", "load_policy", "resolve_policy", "save_policy", "shipped_policies", "experiment_policies",
           "EXPERIMENT_DIR", "PolicyError", "POLICY_DIR",
           "check_card", "read_card"]

POLICY_DIR = Path(__file__).resolve().parent / "policies"
"""Directory of the shipped policies."""

_CARD_KEYS = ("env_id", "env_kwargs", "hidden")


class PolicyError(ValueError):
    """A policy file or card is missing, unreadable or inconsistent."""


def safe_torch_load(path) -> Any:
    """``torch.load(path, map_location="cpu", weights_only=True)`` without torch's note on pickle protocols: a
    file of another protocol is read by the same restricted unpickler (it refuses anything but tensors and plain
    containers), so the note says nothing a caller can act on."""
    import warnings

    import torch

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
        return torch.load(path, map_location="cpu", weights_only=True)


def shipped_policies() -> list[str]:
    """Names of the policies shipped with the package (those of the shipped recipes)."""
    if not POLICY_DIR.is_dir():
        return []
    return sorted(p.stem for p in POLICY_DIR.glob("*.pt") if p.with_suffix(".json").exists())


EXPERIMENT_DIR = POLICY_DIR / "experiments"
"""Policies of recipes under study (``rl.recipes.EXPERIMENTS``), shipped for the pages that measure them
(``docs/controllers.md`` section 6, ``docs/rl_results.md``), loaded by name like the shipped ones."""


def experiment_policies() -> list[str]:
    """Names of the experiment policies shipped with the package (:data:`EXPERIMENT_DIR`)."""
    if not EXPERIMENT_DIR.is_dir():
        return []
    return sorted(p.stem for p in EXPERIMENT_DIR.glob("*.pt") if p.with_suffix(".json").exists())


class Policy:
    """A deterministic actor ``a = tanh(MLP((x - mean)/std))`` with its card.

    Parameters
    ----------
    layers : list of (W, b)
        Weights (out x in) and biases of the MLP's Linear layers, ReLU between them.
    obs_mean, obs_std : ndarray (14, or 14 + the base's estimate's features)
        Observation normalization applied before the MLP.
    card : dict
        The JSON card (``env_kwargs`` must hold ``action_scale``).
    name : str
        Name (file stem).
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]], obs_mean: np.ndarray,
                 obs_std: np.ndarray, card: dict, name: str = "") -> None:
        self.layers = [(np.asarray(W, np.float64), np.asarray(b, np.float64)) for W, b in layers]
        self.obs_mean = np.asarray(obs_mean, np.float64)
        self.obs_std = np.asarray(obs_std, np.float64)
        self.card = card
        self.name = name
        kw = card.get("env_kwargs", {})
        scale = np.asarray(kw.get("action_scale", []), np.float64)
        n_act = self.layers[-1][0].shape[0]
        if scale.shape != (n_act,):
            raise PolicyError(f"policy {name!r}: card env_kwargs.action_scale must hold {n_act} "
                              f"numbers, got {kw.get('action_scale')!r}")
        self.action_scale = scale
        n_obs = self.layers[0][0].shape[1]
        if self.obs_mean.shape != (n_obs,) or self.obs_std.shape != (n_obs,) or np.any(self.obs_std <= 0):
            raise PolicyError(f"policy {name!r}: obs_mean/obs_std must be {n_obs} numbers (std > 0)")
        for (W, b), (W2, _) in zip(self.layers, self.layers[1:]):
            if W2.shape[1] != W.shape[0] or b.shape != (W.shape[0],):
                raise PolicyError(f"policy {name!r}: layer shapes do not chain: {W.shape} then {W2.shape}")

    def __repr__(self) -> str:
        kw = self.env_kwargs
        return (f"Policy({self.name!r}, gait={kw.get('gait')!r}, scale={kw.get('scale')}, "
                f"torque_limit={kw.get('torque_limit')}, epsilon={kw.get('epsilon')})")

    @property
    def env_kwargs(self) -> dict:
        """Keyword arguments of the environment the policy was trained in (a copy)."""
        return json.loads(json.dumps(self.card.get("env_kwargs", {})))

    @property
    def gait(self) -> str:
        """The training gait (default wherever the policy is used)."""
        return self.env_kwargs.get("gait", "nominal")

    @property
    def epsilon(self) -> float:
        """The training psi_a epsilon (default wherever the policy is used)."""
        return float(self.env_kwargs.get("epsilon", 0.1))

    @property
    def agent_period(self) -> float:
        """The period over which each action is held [s]."""
        from .rabbit_env import DEFAULT_AGENT_PERIOD

        return float(self.env_kwargs.get("agent_period", DEFAULT_AGENT_PERIOD))

    def act(self, obs) -> np.ndarray:
        """Action in [-1, 1]^20 for an observation (14 states, then the base's estimate with an observing base,
        :func:`rl.rabbit_env.observed_features`) or a batch (N x that)."""
        obs = np.asarray(obs, np.float64)
        n = self.layers[0][0].shape[1]
        if obs.shape[-1:] != (n,):
            raise ValueError(f"policy {self.name!r} observes {n} numbers (base {self.base!r}), got an observation of "
                             f"shape {obs.shape}")
        h = (obs - self.obs_mean) / self.obs_std
        for W, b in self.layers[:-1]:
            h = np.maximum(h @ W.T + b, 0.0)
        W, b = self.layers[-1]
        return np.tanh(h @ W.T + b)

    def __call__(self, obs) -> np.ndarray:
        return self.act(obs)

    @property
    def base(self) -> str:
        """The controller the policy corrects (``RabbitIO-v0``'s ``base``): ``"io"``, ``"adaptive"`` (its
        correction scaled by the adaptive IO controller's online mass scale, sampled at its agent period) or
        ``"adaptive-damping"`` (the same with the joint damping estimated and compensated), ``"adaptive-inertial"``
        (inside the IO controller of the online-estimated inertial parameters, damping and lag) or
        ``"adaptive-inertial-obs"`` (the same, the estimate in the observation) or ``"adaptive-inertial-s2"``
        (the inertial one started from a uniform scale of 2; ``"adaptive-inertial-s2-obs"`` with its estimate
        observed), or under a CLF-QP law ``"adaptive-clf-qp"`` / ``"adaptive-clf-qp-damping"`` (inside the CLF-QP's
        estimated model: run it as ``adaptive-clf-qp[-damping][-contact]+rl:P``)."""
        return str(self.card.get("env_kwargs", {}).get("base", "io"))

    @property
    def action_map(self) -> str:
        """How the action's last four components are read (``RabbitIO-v0``'s ``action_map``)."""
        return str(self.card.get("env_kwargs", {}).get("action_map", "alpha_beta"))

    def _virtual_input(self, x) -> np.ndarray | None:
        """psi_a's v(x) of the training gait's controller (``action_map="alpha_du"`` only)."""
        if self.action_map == "alpha_beta":
            return None
        ctl = getattr(self, "_controller", None)
        if ctl is None:
            from rabbit_hzd import IOController
            from rabbit_hzd.gait import load_gait

            kw = self.env_kwargs
            ctl = IOController(load_gait(self.gait), epsilon=self.epsilon, a=float(kw.get("a", 0.9)))
            self._controller = ctl
        return ctl.evaluate(x)["v"]

    def correction(self, x) -> tuple[np.ndarray, np.ndarray]:
        """The learned terms at state ``x``: the gain alpha(x) (4 x 4) [N m s^2/rad], beta (4) [N m]."""
        from .rabbit_env import correction_from_action

        if not np.all(np.isfinite(np.asarray(x, float))):
            raise ValueError(f"policy {self.name!r}: the state holds non-finite values (NaN or inf): give 14 finite "
                             "numbers")
        return correction_from_action(np.clip(self.act(x), -1.0, 1.0), self.action_scale,
                                      self.action_map, self._virtual_input(x))

    def hold(self, t: float, x) -> np.ndarray:
        """Held input ``[vec(alpha), beta]`` (20) for ``Simulator.run(hold=...)``."""
        if self.action_map == "alpha_beta":
            return np.clip(self.act(x), -1.0, 1.0) * self.action_scale
        gain, beta = self.correction(x)
        return np.concatenate([gain.ravel(order="F"), beta])

    def make_env(self, **overrides: Any):
        """The training environment, with some keyword arguments replaced."""
        from .rabbit_env import RabbitIOEnv

        kw = self.env_kwargs
        kw.update(overrides)
        return RabbitIOEnv(**kw)


def resolve_policy(name: str, cache: dict | None = None):
    """The core's view of a policy (:data:`rabbit_hzd.controllers.POLICY_RESOLVER`): its held terms
    (kind ``"rl"``, held for its agent period), its base, law, epsilon and gait, as a
    :class:`rabbit_hzd.controllers.ResolvedPolicy`. ``cache`` maps names to loaded policies (filled as
    they load). A policy that does not load raises :class:`PolicyError` naming it."""
    from rabbit_hzd.controllers import HeldCorrection, ResolvedPolicy

    if cache is not None and name in cache:
        policy = cache[name]
    else:
        policy = load_policy(name)
        if cache is not None:
            cache[name] = policy
    held = HeldCorrection(hold=policy.hold, period=float(policy.agent_period), kind="rl", source=str(policy.name))
    return ResolvedPolicy(correction=held, base=policy.base, law=str(policy.env_kwargs.get("law", "io")),
                          epsilon=policy.epsilon, gait=policy.gait, policy=policy)


def save_policy(path: str | os.PathLike[str], agent: Any, card: dict,
                obs_mean: np.ndarray | None = None, obs_std: np.ndarray | None = None) -> Path:
    """Write ``path`` (.pt, tensors only) and its card (.json) from a DDPG agent's actor.

    The observation normalization is the actor's own unless ``obs_mean``/``obs_std`` are given.

    Returns the path of the ``.pt`` file.
    """
    import torch
    from torch import nn

    path = Path(path).with_suffix(".pt")
    for key in _CARD_KEYS:
        if key not in card:
            raise PolicyError(f"card must hold {key!r}")
    linears = [m for m in agent.actor.net if isinstance(m, nn.Linear)]
    mean = agent.actor.obs_mean.detach().cpu().numpy() if obs_mean is None else np.asarray(obs_mean, float)
    std = agent.actor.obs_std.detach().cpu().numpy() if obs_std is None else np.asarray(obs_std, float)
    scale = agent.actor.action_scale.detach().cpu().numpy()
    bias = agent.actor.action_bias.detach().cpu().numpy()
    if not (np.allclose(scale, 1.0) and np.allclose(bias, 0.0)):
        raise PolicyError("the actor's action box must be [-1, 1] (RabbitIO-v0's)")
    tensors = {}
    for i, m in enumerate(linears):
        tensors[f"{i}.weight"] = m.weight.detach().cpu().clone()
        tensors[f"{i}.bias"] = m.bias.detach().cpu().clone()
    tensors["obs_mean"] = torch.as_tensor(mean, dtype=torch.float64)
    tensors["obs_std"] = torch.as_tensor(std, dtype=torch.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    from rabbit_hzd.files import atomic_path, write_text

    with atomic_path(path) as staged:
        torch.save(tensors, staged)
    write_text(path.with_suffix(".json"), json.dumps(card, indent=2) + "\n")
    return path


def read_card(name: str) -> dict:
    """The JSON card of a shipped or experiment policy, read without its weights (no torch import).

    For listing and describing; :func:`load_policy` checks the card against the weights.

    Raises
    ------
    PolicyError
        An unknown name, a missing or invalid card.
    """
    if name in shipped_policies():
        path = POLICY_DIR / f"{name}.json"
    elif name in experiment_policies():
        path = EXPERIMENT_DIR / f"{name}.json"
    else:
        raise PolicyError(f"no policy {name!r}: not a shipped name ({', '.join(shipped_policies()) or 'none'})")
    return _card_of(path)


def _card_of(card_path: Path) -> dict:
    """A card file's JSON object, checked for its keys."""
    try:
        card = json.loads(card_path.read_text())
    except json.JSONDecodeError as exc:
        raise PolicyError(f"card {card_path} is not valid JSON: {exc}") from None
    if not isinstance(card, dict) or any(k not in card for k in _CARD_KEYS):
        raise PolicyError(f"card {card_path} must be a JSON object with {', '.join(_CARD_KEYS)}")
    return card


def load_policy(name_or_path: str | os.PathLike[str]) -> Policy:
    """Load a shipped policy by name, or a policy file (``.pt`` with its ``.json`` card).

    Loaded with ``torch.load(..., weights_only=True)``.

    Raises
    ------
    PolicyError
        With one line naming the problem (unknown name, missing card, not a policy file).
    """
    import torch

    text = os.fspath(name_or_path)
    if not text.strip():
        raise PolicyError(f"no policy given (an empty name): pass a shipped name "
                          f"({', '.join(shipped_policies()) or 'none'}) or a .pt file")
    if text in shipped_policies():
        path = POLICY_DIR / f"{text}.pt"
    elif text in experiment_policies():
        path = EXPERIMENT_DIR / f"{text}.pt"
    else:
        path = Path(text)
        if path.suffix != ".pt":
            path = path.with_suffix(".pt")
        if not path.exists():
            raise PolicyError(f"no policy {text!r}: not a shipped name ({', '.join(shipped_policies()) or 'none'}) "
                              f"and no file {path}")
    card_path = path.with_suffix(".json")
    if not card_path.exists():
        raise PolicyError(f"policy {path} has no card {card_path}")
    card = _card_of(card_path)
    try:
        tensors = safe_torch_load(path)
    except Exception as exc:  # torch raises several types for non-checkpoint files
        first = (str(exc).splitlines() or ["empty or truncated"])[0][:120]
        raise PolicyError(f"{path} is not a policy file ({type(exc).__name__}: {first})") from None
    if not isinstance(tensors, dict) or "0.weight" not in tensors:
        raise PolicyError(f"{path} is not a policy file (no actor layers)")
    layers = _layers_of(tensors, path)
    n_obs = layers[0][0].shape[1]
    if ("obs_mean" in tensors) != ("obs_std" in tensors):  # one without the other acts differently, silently
        have, lack = ("obs_mean", "obs_std") if "obs_mean" in tensors else ("obs_std", "obs_mean")
        raise PolicyError(f"{path}: has {have} but no {lack}: the observation normalization is incomplete "
                          "(a damaged or hand-edited file)")
    mean = _tensor(tensors.get("obs_mean", torch.zeros(n_obs)), path, "obs_mean")
    std = _tensor(tensors.get("obs_std", torch.ones(n_obs)), path, "obs_std")
    if mean.shape != (n_obs,) or std.shape != (n_obs,):
        raise PolicyError(f"{path}: obs_mean {mean.shape} and obs_std {std.shape} must each hold {n_obs} numbers")
    if not np.all(std > 0):
        raise PolicyError(f"{path}: obs_std must be positive (it divides the observations)")
    check_card(card, layers, card_path)
    return Policy(layers, mean, std, card, name=path.stem)


def _tensor(value: Any, path: Path, key: str) -> np.ndarray:
    """A tensor of a policy file as finite float64 numbers, or a one-line PolicyError."""
    import torch

    if not isinstance(value, torch.Tensor) or not (value.is_floating_point()):
        raise PolicyError(f"{path}: {key!r} must be a floating-point tensor, got {type(value).__name__}"
                          + (f" of {value.dtype}" if isinstance(value, torch.Tensor) else ""))
    arr = value.double().numpy()
    if not np.all(np.isfinite(arr)):
        raise PolicyError(f"{path}: {key!r} holds non-finite values (NaN or inf): the weights are damaged")
    return arr


def _layers_of(tensors: dict, path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """The consecutive ``i.weight`` / ``i.bias`` pairs of a policy file, checked."""
    layers: list[tuple[np.ndarray, np.ndarray]] = []
    i = 0
    while f"{i}.weight" in tensors:
        if f"{i}.bias" not in tensors:
            raise PolicyError(f"{path}: layer {i} has a weight but no {i}.bias: not a complete policy file")
        W, b = _tensor(tensors[f"{i}.weight"], path, f"{i}.weight"), _tensor(tensors[f"{i}.bias"], path, f"{i}.bias")
        if W.ndim != 2 or b.shape != (W.shape[0],):
            raise PolicyError(f"{path}: layer {i} has weight {W.shape} and bias {b.shape}: not a Linear layer")
        if layers and W.shape[1] != layers[-1][0].shape[0]:
            raise PolicyError(f"{path}: layer {i} takes {W.shape[1]} inputs but layer {i - 1} gives "
                              f"{layers[-1][0].shape[0]}")
        layers.append((W, b))
        i += 1
    from rabbit_hzd.adaptive import N_FEATURES
    from rabbit_hzd.kinematics import NX

    from .rabbit_env import N_ACTIONS

    if layers[0][0].shape[1] not in (NX, NX + N_FEATURES) or layers[-1][0].shape[0] != N_ACTIONS:
        raise PolicyError(f"{path}: the actor maps {layers[0][0].shape[1]} inputs to "
                          f"{layers[-1][0].shape[0]} outputs; a RabbitIO-v0 policy maps {NX} states "
                          f"(and {N_FEATURES} of its base's estimate, with an observing base) to {N_ACTIONS} actions")
    return layers


def check_card(card: dict, layers: list[tuple[np.ndarray, np.ndarray]], card_path: Path | str) -> None:
    """Check a policy card against its weights and against ``RabbitIO-v0``'s own argument checks.

    Raises :class:`PolicyError` naming the card file and the field: ``env_id`` must be
    ``RabbitIO-v0``; ``hidden`` must be the widths of the weights' hidden layers; ``env_kwargs``
    must be an object whose ``action_scale`` holds 20 positive finite numbers, whose ``epsilon``
    and ``a`` pass :func:`rabbit_hzd.controller.check_psi_parameters`, whose ``agent_period`` and
    ``scale`` are positive, and whose ``action_map`` and ``loss_metric`` are known.
    """
    from rabbit_hzd.controller import LOSS_METRICS, check_psi_parameters

    from .rabbit_env import ACTION_MAPS, N_ACTIONS, action_scale_vector

    where = f"card {card_path}"
    if card.get("env_id") != "RabbitIO-v0":
        raise PolicyError(f"{where}: env_id must be 'RabbitIO-v0' (the environment these policies act in), "
                          f"got {card.get('env_id')!r}")
    widths = [int(W.shape[0]) for W, _ in layers[:-1]]
    hidden = card.get("hidden")
    if not isinstance(hidden, list) or [h for h in hidden] != widths:
        raise PolicyError(f"{where}: hidden is {hidden!r} but the weights have hidden layers {widths}")
    kw = card.get("env_kwargs")
    if not isinstance(kw, dict):
        raise PolicyError(f"{where}: env_kwargs must be a JSON object, got {type(kw).__name__}")
    scale = kw.get("action_scale")
    if action_scale_vector(scale) is None:
        raise PolicyError(f"{where}: env_kwargs.action_scale must be {N_ACTIONS} positive finite numbers "
                          f"(the action box's half-widths), got {scale!r}")
    for key in ("epsilon", "a"):
        v = kw.get(key, 0.1 if key == "epsilon" else 0.9)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise PolicyError(f"{where}: env_kwargs.{key} must be a number, got {v!r}")
    try:
        check_psi_parameters(float(kw.get("epsilon", 0.1)), float(kw.get("a", 0.9)))
    except ValueError as exc:
        raise PolicyError(f"{where}: env_kwargs: {exc}") from None
    for key in ("agent_period", "scale"):
        v = kw.get(key, 0.01 if key == "agent_period" else 1.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (np.isfinite(v) and v > 0):
            raise PolicyError(f"{where}: env_kwargs.{key} must be a positive finite number, got {v!r}")
    if kw.get("action_map", "alpha_beta") not in ACTION_MAPS:
        raise PolicyError(f"{where}: env_kwargs.action_map must be one of {ACTION_MAPS}, "
                          f"got {kw.get('action_map')!r}")
    if kw.get("loss_metric", "output") not in LOSS_METRICS:
        raise PolicyError(f"{where}: env_kwargs.loss_metric must be one of {LOSS_METRICS}, "
                          f"got {kw.get('loss_metric')!r}")
    if not isinstance(kw.get("gait", "nominal"), str):
        raise PolicyError(f"{where}: env_kwargs.gait must be a gait name or path, got {kw.get('gait')!r}")
    from .env_config import EnvConfig

    try:
        EnvConfig.of(kw)
    except ValueError as exc:
        raise PolicyError(f"{where}: env_kwargs: {str(exc).removeprefix('RabbitIO-v0: ')}") from None
    from rabbit_hzd.kinematics import NX

    from .rabbit_env import observed_features

    n_obs = NX + observed_features(kw.get("base", "io"))
    if layers[0][0].shape[1] != n_obs:
        raise PolicyError(f"{where}: env_kwargs.base {kw.get('base', 'io')!r} observes {n_obs} numbers but the actor "
                          f"takes {layers[0][0].shape[1]}")
    from rabbit_hzd.gait import GaitFileError, available_gaits, load_gait

    gait = kw.get("gait", "nominal")
    looks_like_a_path = gait.endswith(".json") or os.sep in gait or "/" in gait
    if not looks_like_a_path and gait not in available_gaits():  # a name that is no shipped gait
        raise PolicyError(f"{where}: env_kwargs.gait {gait!r} is not a shipped gait ({', '.join(available_gaits())}) "
                          "nor a gait file's path")
    if looks_like_a_path and Path(gait).exists():  # a file here must be a gait; one of another machine is not
        try:                                     # needed to act (give --gait where a command walks)
            load_gait(gait)
        except (GaitFileError, OSError, ValueError) as exc:
            raise PolicyError(f"{where}: env_kwargs.gait: {exc}") from None
