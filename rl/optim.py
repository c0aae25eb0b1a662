"""Optimiser helpers of the DDPG update: Polyak averaging and Adam.

They change only how fast the update runs, never its arithmetic: :func:`polyak_update` is
one ``foreach`` lerp over the target parameters; :class:`Adam` is ``torch.optim.Adam``'s update
(no weight decay, no AMSGrad) issued as the same two kernels as ``torch.optim.Adam(fused=True).step()``
(bit-identical results, tested), with the same ``state_dict`` format, so that a checkpoint of either
loads into the other. It is not a ``torch.optim.Optimizer``: the first use of one imports
``torch._dynamo`` (about 1.2 s of every training process's start, for a compiler DDPG never uses).
:class:`FusedAdamStep` steps a ``torch.optim.Adam`` the same way.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import torch

__all__ = ["polyak_update", "Adam", "make_adam", "FusedAdamStep"]

_GROUP_DEFAULTS = {"weight_decay": 0.0, "amsgrad": False, "maximize": False, "foreach": None, "capturable": False,
                   "differentiable": False, "fused": True, "decoupled_weight_decay": False}
"""The keys ``torch.optim.Adam(fused=True).state_dict()`` writes into its param group besides lr, betas, eps."""


def _fused_kernel_works() -> bool:
    """Whether ``torch._fused_adam_`` takes the arguments :class:`Adam` passes (probed on throw-away tensors)."""
    if not hasattr(torch, "_fused_adam_"):
        return False
    try:
        probe = [[torch.zeros(1)] for _ in range(4)]
        torch._fused_adam_(*probe, [], [torch.tensor(1.0)], amsgrad=False, lr=1e-3,  # type: ignore[call-overload]
                           beta1=0.9, beta2=0.999, weight_decay=0.0, eps=1e-8,
                           maximize=False, grad_scale=None, found_inf=None)
    except (TypeError, RuntimeError, NotImplementedError):
        return False
    return True


class Adam:
    """Adam (Kingma and Ba) over a list of parameters, as ``torch.optim.Adam(params, lr, betas, eps)``.

    Per step k, for each parameter p with gradient g: m <- beta1 m + (1 - beta1) g, v <- beta2 v + (1 - beta2) g^2,
    p <- p - lr / (1 - beta1^k) * m / (sqrt(v) / sqrt(1 - beta2^k) + eps). Every parameter must have a gradient
    at :meth:`step`.

    Parameters
    ----------
    params : iterable of torch.nn.Parameter
        The parameters, in a fixed order (the order of the ``state_dict``).
    lr : float
        Learning rate (> 0, finite).
    betas : (float, float)
        Decay rates of the first and second moments, each in [0, 1).
    eps : float
        Added to the denominator (> 0).
    fused : bool or None
        Step with the fused kernel (None: when this torch has it); False: the same update as
        ``foreach`` operations (equal to ``torch.optim.Adam(foreach=True)`` to rounding).
    """

    def __init__(self, params: Iterable[torch.nn.Parameter], lr: float, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8, fused: bool | None = None) -> None:
        self.params: list[torch.Tensor] = list(params)
        if not self.params:
            raise ValueError("Adam: no parameters to optimise")
        if not (math.isfinite(lr) and lr > 0):
            raise ValueError(f"Adam: lr must be a positive finite number, got {lr!r}")
        if not all(0.0 <= b < 1.0 for b in betas) or len(betas) != 2:
            raise ValueError(f"Adam: betas must be two numbers in [0, 1), got {betas!r}")
        if not (math.isfinite(eps) and eps > 0):
            raise ValueError(f"Adam: eps must be a positive finite number, got {eps!r}")
        self.lr, self.betas, self.eps = float(lr), (float(betas[0]), float(betas[1])), float(eps)
        self.fused = _fused_kernel_works() if fused is None else bool(fused)
        self.steps = [torch.tensor(0.0, dtype=torch.float32) for _ in self.params]
        self.exp_avgs = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in self.params]
        self.exp_avg_sqs = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in self.params]

    @torch.no_grad()
    def step(self) -> None:
        """One Adam step from the parameters' ``.grad``."""
        grads: list[torch.Tensor] = []
        for p in self.params:
            if p.grad is None:
                raise ValueError("Adam.step: every parameter needs a gradient (run backward first)")
            grads.append(p.grad)
        beta1, beta2 = self.betas
        torch._foreach_add_(self.steps, 1)
        if self.fused:
            torch._fused_adam_(self.params, grads, self.exp_avgs, self.exp_avg_sqs, [], self.steps,
                               amsgrad=False, lr=self.lr, beta1=beta1, beta2=beta2, weight_decay=0.0,
                               eps=self.eps, maximize=False, grad_scale=None, found_inf=None)
            return
        torch._foreach_lerp_(self.exp_avgs, grads, 1.0 - beta1)
        torch._foreach_mul_(self.exp_avg_sqs, beta2)
        torch._foreach_addcmul_(self.exp_avg_sqs, grads, grads, 1.0 - beta2)
        for p, m, v, k in zip(self.params, self.exp_avgs, self.exp_avg_sqs, self.steps):
            n = float(k.item())
            denom = (v.sqrt() / math.sqrt(1.0 - beta2 ** n)).add_(self.eps)
            p.addcdiv_(m, denom, value=-self.lr / (1.0 - beta1 ** n))

    def state_dict(self) -> dict[str, Any]:
        """The state as ``torch.optim.Adam(fused=True).state_dict()`` writes it (copies)."""
        state = {i: {"step": k.clone(), "exp_avg": m.clone(), "exp_avg_sq": v.clone()}
                 for i, (k, m, v) in enumerate(zip(self.steps, self.exp_avgs, self.exp_avg_sqs))}
        group = {"lr": self.lr, "betas": self.betas, "eps": self.eps, **_GROUP_DEFAULTS,
                 "params": list(range(len(self.params)))}
        return {"state": state, "param_groups": [group]}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict` or from a ``torch.optim.Adam`` one of the same parameters (in place;
        a parameter without an entry, as torch's lazy state leaves one never stepped, starts from zero)."""
        try:
            groups, state = state_dict["param_groups"], state_dict["state"]
            (group,) = groups
            ids = list(group["params"])
            lr, betas, eps = float(group["lr"]), tuple(group["betas"]), float(group["eps"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"Adam.load_state_dict: not an Adam state of one param group ({exc})") from None
        if len(ids) != len(self.params):
            raise ValueError(f"Adam.load_state_dict: the state holds {len(ids)} parameters, this optimiser "
                             f"{len(self.params)}")
        if group.get("amsgrad") or group.get("maximize") or group.get("weight_decay", 0.0):
            raise ValueError("Adam.load_state_dict: an AMSGrad, maximizing or weight-decay state is another update")
        loaded = []
        for j, (i, p) in enumerate(zip(ids, self.params)):
            entry = state.get(i, {})
            m, v = entry.get("exp_avg"), entry.get("exp_avg_sq")
            if entry and (m is None or v is None or m.shape != p.shape or v.shape != p.shape):
                raise ValueError(f"Adam.load_state_dict: parameter {j}'s moments do not have its shape "
                                 f"{tuple(p.shape)}")
            loaded.append(entry)
        self.lr, self.betas, self.eps = lr, (float(betas[0]), float(betas[1])), eps
        with torch.no_grad():
            for k, m, v, entry in zip(self.steps, self.exp_avgs, self.exp_avg_sqs, loaded):
                if entry:
                    k.fill_(float(entry["step"]))
                    m.copy_(entry["exp_avg"])
                    v.copy_(entry["exp_avg_sq"])
                else:
                    k.zero_()
                    m.zero_()
                    v.zero_()


def polyak_update(target: Sequence[torch.Tensor], online: Sequence[torch.Tensor], tau: float) -> None:
    """In place ``target <- target + tau * (online - target)`` for lists of tensors."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target), list(online), tau)


def make_adam(params: list[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):  # pragma: no cover - older torch
        return torch.optim.Adam(params, lr=lr, foreach=True)


class FusedAdamStep:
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
                torch._fused_adam_(*probe, [], [torch.tensor(1.0)], amsgrad=False, lr=1e-3,  # type: ignore[call-overload]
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
