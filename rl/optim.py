"""Optimiser helpers of the DDPG update: Polyak averaging and a direct fused-Adam step.

Both change only how fast the update runs, never its arithmetic: :func:`polyak_update` is
one ``foreach`` lerp over the target parameters and :class:`FusedAdamStep` issues the same
two kernels as ``torch.optim.Adam(fused=True).step()`` (bit-identical results, tested).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

__all__ = ["polyak_update", "make_adam", "FusedAdamStep"]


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
