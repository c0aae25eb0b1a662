"""Controllers by name for the applications: a name (or a user's ``module:attribute``) made concrete once.

The core defines every controller and its name (:mod:`rabbit_hzd.controllers`: the parts, the
grammar, :data:`~rabbit_hzd.controllers.REGISTRY`); a policy correction ``rl:POLICY`` is loaded by
:func:`rl.policy.resolve_policy`.  This module is where the command lines, the sweeps, the Poincare
analyses and the experiments turn a name into a concrete controller and the policy behind it,
with their one-line errors.  ``python -m rabbit_hzd controllers`` lists the names.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rabbit_hzd.controllers import Controller, HeldCorrection, as_controller, parse
from rabbit_hzd.controllers import resolve as _resolve

__all__ = ["RL_KIND", "policy_correction", "controller_spec", "ResolvedController", "resolve",
           "check_controller_name", "QP_BASES"]

QP_BASES = ("clf-qp", "clf-qp-contact")
"""The CLF-QPs a policy can be the model of: ``<base>+rl:POLICY``."""

RL_KIND = "rl"
"""The name of the RL-enhanced controller in reports (``controller`` of a summary)."""


def policy_correction(policy: Any) -> HeldCorrection:
    """The held correction of a loaded policy (:class:`rl.policy.Policy`): its ``hold``, held
    for its agent period [s]."""
    return HeldCorrection(hold=policy.hold, period=float(policy.agent_period), kind=RL_KIND,
                          source=str(policy.name))


def check_controller_name(name: str) -> None:
    """Refuse a name the grammar does not read (ValueError naming the names there are). A policy is
    checked when it loads, a user's law when it is imported (:func:`resolve`)."""
    parse(name)


@dataclass(frozen=True)
class ResolvedController:
    """A controller made concrete: its value, and the policy behind it (if any)."""

    spec: Controller
    """What runs on the plant (a policy's correction held, a user's law by its factory)."""
    policy: Any = None
    """The loaded policy of ``rl:NAME`` (None otherwise)."""

    @property
    def gait(self) -> str | None:
        """The policy's training gait (the default gait of an RL-enhanced run), or None."""
        return None if self.policy is None else self.policy.gait


def resolve(name: Any, *, epsilon: float | None = None, a: float | None = None,
            torque_limit: float | None = None, policies: dict | None = None) -> ResolvedController:
    """The :class:`ResolvedController` of ``name``: a registry name, ``rl:POLICY``, ``clf-qp+rl:POLICY``,
    a user's ``module:attribute`` (imported here, so a bad path fails before any work), or a
    :class:`~rabbit_hzd.controllers.Controller`.

    Parameters
    ----------
    name : str or Controller
        The controller.
    epsilon : float, optional
        psi_a epsilon [s]; default 0.1, or the policy's for ``rl:POLICY``.
    a : float, optional
        psi_a exponent (default 0.9).
    torque_limit : float, optional
        Saturation at the plant [N m].
    policies : dict, optional
        A cache of loaded policies by name (filled as they load).

    Raises
    ------
    ValueError
        A bad name, a user's law that does not import, or a policy that does not load
        (:class:`rl.policy.PolicyError`) -- the message names it.
    """
    c = as_controller(name).with_options(epsilon=epsilon, a=a, torque_limit=torque_limit)
    if c.is_user:
        c.law.load()  # type: ignore[union-attr]  # (a bad module:attribute fails here, in one line)
    concrete, found = _resolve(c, policies=policies)
    return ResolvedController(concrete, None if found is None else found.policy)


def controller_spec(name: str, **kwargs) -> Controller:
    """The concrete :class:`~rabbit_hzd.controllers.Controller` of ``name`` (see :func:`resolve`)."""
    return resolve(name, **kwargs).spec


