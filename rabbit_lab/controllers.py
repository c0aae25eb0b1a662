"""Controllers by name: ``io``, ``oracle`` and ``rl:POLICY`` as one :class:`~rabbit_hzd.walking.ControllerSpec`.

The core runs a :class:`~rabbit_hzd.walking.ControllerSpec` (the IO controller on the nominal
or the plant's model, psi_a, the torque limit, and optionally a held correction).  The
applications name controllers with short strings; this module is where a name becomes a
spec, once, for the command lines, the sweeps, the Poincare analyses and the experiments:

=========================  ===========================================================================
name                       controller
=========================  ===========================================================================
``io``                     the original IO controller on the nominal model (the gait's)
``oracle``                 the IO controller on the plant's own model
``clf-qp``                 the torque-bounded CLF-QP (:mod:`rabbit_hzd.clf_qp`) on the nominal model
``clf-qp-oracle``          the CLF-QP on the plant's own model
``clf-qp-contact``         the CLF-QP with the model's stance-force rows (contact, friction cone)
``clf-qp-oracle-contact``  the same on the plant's own model
``adaptive-io``            the IO controller with the mass scale estimated online
``adaptive-io-damping``    the same with the joint damping estimated online and compensated
``adaptive-io-inertial``   the IO controller of the model whose nine inertial parameters, joint damping
                           and motor lag are estimated online (:class:`rabbit_hzd.adaptive.AdaptiveInertial`)
``adaptive-io-inertial-s2`` the same started from a uniform scale of 2
``rl:NAME``                the RL-enhanced controller u_IO + alpha(x) v + beta(x) of the policy NAME
                           (a shipped name or a ``.pt`` file, :func:`rl.policy.load_policy`): the
                           policy's terms held for its agent period, its epsilon unless one is given
``clf-qp+rl:NAME``         the RL-enhanced CLF-QP: the CLF-QP whose model is the policy's correction
                           (A_hat^-1 = A^-1 + alpha, A_hat^-1 b_hat = A^-1 b - beta), solved every 1 ms
                           in the compiled loop, the policy's terms held for its agent period
``clf-qp-contact+rl:NAME`` the same with the QP's contact rows
=========================  ===========================================================================
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rabbit_hzd.walking import CONTROLLER_NAMES, ControllerSpec, HeldCorrection, named_controller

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
    """Refuse a controller name that is not one of the core's (``io``, ``oracle``, ``clf-qp``,
    ``clf-qp-oracle``) or ``rl:POLICY`` (ValueError).

    The policy itself is checked when it loads (:func:`resolve`)."""
    if name in CONTROLLER_NAMES or name.startswith(RL_KIND + ":"):
        return
    if any(name.startswith(f"{b}+{RL_KIND}:") and len(name) > len(f"{b}+{RL_KIND}:") for b in QP_BASES):
        return
    raise ValueError(f"controller {name!r}: use {', '.join(CONTROLLER_NAMES)}, rl:POLICY (e.g. rl:scale3) or "
                     f"{'/'.join(QP_BASES)}+rl:POLICY (e.g. clf-qp+rl:scale3)")


@dataclass(frozen=True)
class ResolvedController:
    """A controller name made concrete: its spec, and the policy behind it (if any)."""

    spec: ControllerSpec
    """What runs on the plant."""
    policy: Any = None
    """The loaded policy of ``rl:NAME`` (None otherwise)."""

    @property
    def gait(self) -> str | None:
        """The policy's training gait (the default gait of an RL-enhanced run), or None."""
        return None if self.policy is None else self.policy.gait


def resolve(name: str, *, epsilon: float | None = None, a: float = 0.9,
            torque_limit: float | None = None, policies: dict | None = None) -> ResolvedController:
    """The :class:`ResolvedController` of ``name`` (a core name or ``rl:POLICY``).

    Parameters
    ----------
    name : str
        The controller's name.
    epsilon : float, optional
        psi_a epsilon [s]; default 0.1, or the policy's for ``rl:POLICY``.
    a : float
        psi_a exponent.
    torque_limit : float, optional
        Saturation at the plant [N m].
    policies : dict, optional
        A cache of loaded policies by name (filled as they load).

    Raises
    ------
    ValueError
        A bad name, or a policy that does not load (:class:`rl.policy.PolicyError`, the file's
        errors) -- the message names the policy.
    """
    check_controller_name(name)
    if name in CONTROLLER_NAMES:
        return ResolvedController(named_controller(name, epsilon=epsilon, a=a, torque_limit=torque_limit))
    from rl.policy import load_policy

    base = next((b for b in QP_BASES if name.startswith(f"{b}+{RL_KIND}:")), None)
    policy_name = name.split(":", 1)[1]
    if policies is not None and policy_name in policies:
        policy = policies[policy_name]
    else:
        policy = load_policy(policy_name)
        if policies is not None:
            policies[policy_name] = policy
    trained = policy.env_kwargs.get("law", "io")
    if base is None and trained != "io":  # (an IO policy read as the QP's model is the issue-28 experiment)
        import warnings

        warnings.warn(f"policy {policy_name!r} was trained as the CLF-QP's model (law {trained!r}) and runs here on "
                      f"the IO controller ({name!r}); use clf-qp+rl:{policy_name}", RuntimeWarning, stacklevel=2)
    if base is not None and policy.base != "io":
        raise ValueError(f"policy {policy_name!r} corrects the adaptive IO controller (base {policy.base!r}: its "
                         f"correction is one of the plant divided by its estimated mass scale), not a model the "
                         f"CLF-QP can read; use rl:{policy_name}")
    if base is not None:
        # the policy's correction as the CLF-QP's model, held for the policy's agent period as in its training (a
        # policy trained at 10 ms is worse evaluated every 1 ms: it learned the hold; docs/controllers.md section 6);
        # epsilon: the QP's (0.1 s default)
        qp = named_controller(base, epsilon=epsilon, a=a, torque_limit=torque_limit)
        from dataclasses import replace

        return ResolvedController(replace(qp, correction=policy_correction(policy)), policy)
    from rl.rabbit_env import base_settings

    # a base other than io: the correction inside the adaptive IO controller's estimated mass scale
    adaptive = base_settings(policy.base, policy.agent_period)
    spec = ControllerSpec(model="io", epsilon=policy.epsilon if epsilon is None else epsilon, a=a,
                          torque_limit=torque_limit, correction=policy_correction(policy), adaptive=adaptive)
    return ResolvedController(spec, policy)


def controller_spec(name: str, **kwargs) -> ControllerSpec:
    """The :class:`~rabbit_hzd.walking.ControllerSpec` of ``name`` (see :func:`resolve`)."""
    return resolve(name, **kwargs).spec
