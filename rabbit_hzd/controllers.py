"""Controllers as values: the parts a controller is composed of, its name grammar and the registry.

A :class:`Controller` is composed of four parts, each a small frozen dataclass that checks its
own fields:

=================  ==========================================================================
part               values
=================  ==========================================================================
``law``            :class:`IOLaw` (input-output linearization with psi_a), :class:`QpLaw` (the
                   torque-bounded CLF-QP, :mod:`rabbit_hzd.clf_qp`), :class:`UserLaw` (a user's
                   factory, ``"module:attribute"``)
``model``          :class:`NominalModel` (the gait's), :class:`PlantModel` (the plant's own: the
                   oracle), :class:`EstimatedModel` (estimated online, :mod:`rabbit_hzd.adaptive`),
                   :class:`PolicyBase` (the base a policy correction was trained with)
``correction``     None, :class:`PolicyCorrection` (a policy's held terms, by name) or
                   :class:`HeldCorrection` (any callable ``(t, x) -> [vec(alpha), beta]``)
``limit``          :class:`TorqueLimit` (symmetric saturation at the plant [N m], or none)
=================  ==========================================================================

The rules that combine parts are stated once, in :data:`COMPOSITION_RULES`; a
:class:`Controller` that breaks one is refused with the rule's text.

**Names.**  Every controller whose parts have names has one (``str(c)``), and :func:`parse`
reads it back: ``parse(str(c)) == c``.  The grammar::

    controller := body ['@' option {',' option}]
    body       := base ['+' correction] | correction        (a correction alone: on its policy's base)
    base       := 'io' | 'oracle'
                | 'clf-qp' ['-oracle'] ['-contact']
                | 'adaptive-io' ['-damping' | '-inertial' ['-s' NUMBER]] ['-obs']
                | 'adaptive-clf-qp' ['-damping'] ['-contact']      (the CLF-QP on the estimated mass scale)
                | MODULE ':' ATTRIBUTE                      (a user's law)
    correction := 'rl:' POLICY                              (a shipped policy's name or a .pt path)
    option     := 'limit=' NUMBER | 'epsilon=' NUMBER | 'a=' NUMBER | 'loss=' ('output' | 'torque')
                | 'period=' NUMBER                          (a user's plain-callable law)
                | 'qp.' FIELD '=' VALUE                     (a ClfQpSettings field)
                | 'est.' FIELD '=' VALUE                    (an AdaptiveSettings field; the CLF-QP's
                                                              estimator samples at qp.period)

Options at their defaults are left out of a name; ``io@limit=45`` is the IO controller saturated at
45 N m.  :data:`REGISTRY` maps every name of the package to a one-line description
(``python -m rabbit_hzd controllers``).

**A user's law** is a factory called as ``factory(gait, params)`` with the gait and the nominal
:class:`~rabbit_hzd.params.RabbitParams`.  It returns a
:class:`~rabbit_hzd.feedback.FeedbackLaw` (compiled into the closed loop like the built-in laws) or
a plain callable ``u = c(t, x)`` (14 states to 4 torques [N m], run every control period and held
in between; the period is :attr:`UserLaw.period`, else the callable's own ``period`` attribute,
else 1 ms).

**Policies.**  The core knows nothing of policies: a :class:`PolicyCorrection` is made concrete by
the entry point :data:`POLICY_RESOLVER` (``"module:attribute"``, imported on first use), which
returns a :class:`ResolvedPolicy`.
"""
from __future__ import annotations

import importlib
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from .adaptive import AdaptiveSettings
from .clf_qp import ClfQpSettings

__all__ = ["IOLaw", "QpLaw", "UserLaw", "NominalModel", "PlantModel", "EstimatedModel", "PolicyBase",
           "PolicyCorrection", "HeldCorrection", "TorqueLimit", "Controller", "ControllerDefinitionError",
           "COMPOSITION_RULES", "REGISTRY", "NAMES", "TEMPLATES", "parse", "named_controller", "as_controller",
           "load_entry_point", "POLICY_RESOLVER", "CORRECTABLE_LAWS", "ResolvedPolicy", "resolve", "estimator_of_base",
           "base_controller", "BASE_NAMES",
           "DEFAULT_EPSILON", "describe"]

DEFAULT_EPSILON = 0.1
"""psi_a's epsilon [s] of a controller that names none (a policy correction's own epsilon otherwise)."""

POLICY_RESOLVER = "rl.policy:resolve_policy"
"""Entry point that makes a :class:`PolicyCorrection` concrete: called as ``f(name, cache)`` with the
policy's name and a dict of loaded policies (or None); returns a :class:`ResolvedPolicy`."""


class ControllerDefinitionError(ValueError):
    """A controller's name, part or composition is refused (the message names the part and the fix)."""


def _number(owner: str, name: str, value: Any, *, positive: bool = True, optional: bool = False) -> float | None:
    """``value`` as a float (refusing bools, NaN and infinities), or None when ``optional`` allows it."""
    if value is None and optional:
        return None
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if ok:
        value = float(value)
        ok = math.isfinite(value) and (value > 0 or not positive)
    if not ok:
        raise ControllerDefinitionError(f"{owner}.{name} must be {'positive and ' if positive else ''}finite"
                                        f"{' (or None)' if optional else ''}, got {value!r}")
    return value


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


# ---------------------------------------------------------------------------------------------- laws
LOSS_METRICS = ("output", "torque")
"""Metrics of the linearization loss a closed loop integrates (:class:`~rabbit_hzd.controller.IOController`)."""


def _check_psi(owner: str, law: Any) -> None:
    _set(law, "epsilon", _number(owner, "epsilon", law.epsilon, optional=True))
    _set(law, "a", _number(owner, "a", law.a))
    from .controller import check_psi_parameters

    try:
        check_psi_parameters(DEFAULT_EPSILON if law.epsilon is None else law.epsilon, law.a, owner + ".")
    except ValueError as exc:
        raise ControllerDefinitionError(str(exc)) from None
    if law.loss_metric not in LOSS_METRICS:
        raise ControllerDefinitionError(f"{owner}.loss_metric must be one of {LOSS_METRICS}, got {law.loss_metric!r}")


@dataclass(frozen=True)
class IOLaw:
    """Input-output linearization, u_IO = (L_gL_f y)^-1 (v - L_f^2 y) with v = psi_a(y, eps dy) / eps^2."""

    epsilon: float | None = None
    """psi_a's convergence parameter [s]; None: 0.1 s, or a policy correction's own."""
    a: float = 0.9
    """psi_a's exponent, in (0, 1)."""
    loss_metric: str = "output"
    """The linearization loss the closed loop integrates: 'output' ||v - ydd||^2 (the paper's) or 'torque'."""

    def __post_init__(self) -> None:
        _check_psi("IOLaw", self)


@dataclass(frozen=True)
class QpLaw:
    """The torque-bounded CLF-QP on the IO outputs and model terms (:mod:`rabbit_hzd.clf_qp`), solved every
    ``settings.period`` and held; its decrease rate is c/epsilon."""

    settings: ClfQpSettings = field(default_factory=ClfQpSettings)
    """Weights, rate, control period, solver and contact rows (:class:`~rabbit_hzd.clf_qp.ClfQpSettings`)."""
    epsilon: float | None = None
    """The outputs' time scale [s] (as psi_a's); None: 0.1 s."""
    a: float = 0.9
    """psi_a's exponent (the saturated u_IO the QP falls back to)."""
    loss_metric: str = "output"
    """The linearization loss the closed loop integrates (as :attr:`IOLaw.loss_metric`)."""

    def __post_init__(self) -> None:
        if not isinstance(self.settings, ClfQpSettings):
            raise ControllerDefinitionError("QpLaw.settings must be a ClfQpSettings, got "
                                            f"{type(self.settings).__name__}")
        _check_psi("QpLaw", self)


_IMPORT_PATH = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")


def load_entry_point(path: str, what: str = "controller") -> Any:
    """The object of an import path ``"module:attribute"`` (``attribute`` may be dotted).

    Raises :class:`ControllerDefinitionError` with one line naming what is missing: the colon, the module or the
    attribute.
    """
    if not isinstance(path, str) or not _IMPORT_PATH.match(path):
        raise ControllerDefinitionError(f"{what} {path!r}: give an import path module:attribute (e.g. "
                                        "mypkg.laws:make_pd)")
    module, attr = path.split(":", 1)
    try:
        obj: Any = importlib.import_module(module)
    except ImportError as exc:
        raise ControllerDefinitionError(f"{what} {path}: cannot import module {module!r} ({exc}); put it on PYTHONPATH "
                              "or install it") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ControllerDefinitionError(f"{what} {path}: module {module!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def _entry_of(obj: Any) -> str | None:
    """The import path of a module-level object, or None (a lambda, a local function, an instance)."""
    module, qual = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    if not module or not qual or "<" in qual or module == "__main__":
        return None
    path = f"{module}:{qual}"
    try:
        return path if load_entry_point(path) is obj else None
    except ControllerDefinitionError:
        return None


@dataclass(frozen=True)
class UserLaw:
    """A user's feedback law: a factory ``factory(gait, params) -> FeedbackLaw | callable (t, x) -> u``.

    Give the factory itself or its import path ``"module:attribute"`` (the form a name, a command line
    and a worker process use). Two user laws are equal when their import paths are (or, for an object
    without one, when they hold the same object).
    """

    factory: Any
    """The factory, or its import path ``"module:attribute"``."""
    period: float | None = None
    """Control period of a plain-callable law [s]: run every period and held; None: the callable's own
    ``period`` attribute, else 1 ms (a FeedbackLaw is evaluated continuously)."""
    entry: str | None = field(default=None, init=False)
    """The import path (None for an object that has none: such a controller has no name)."""

    def __post_init__(self) -> None:
        if isinstance(self.factory, str):
            if not _IMPORT_PATH.match(self.factory):
                raise ControllerDefinitionError(f"UserLaw.factory {self.factory!r}: give an import path "
                                                "module:attribute "
                                      "(e.g. mypkg.laws:make_pd) or the factory itself")
            _set(self, "entry", self.factory)
        elif callable(self.factory):
            _set(self, "entry", _entry_of(self.factory))
        else:
            raise ControllerDefinitionError("UserLaw.factory must be a callable factory(gait, params) or its "
                                            "import path "
                                  f"'module:attribute', got {type(self.factory).__name__}")
        _set(self, "period", _number("UserLaw", "period", self.period, optional=True))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, UserLaw):
            return NotImplemented
        same = (self.entry == other.entry) if self.entry is not None else (self.factory is other.factory)
        return same and self.period == other.period

    def __hash__(self) -> int:
        return hash((self.entry if self.entry is not None else id(self.factory), self.period))

    def load(self) -> Callable:
        """The factory (imported from its path on first use)."""
        if isinstance(self.factory, str):
            obj = load_entry_point(self.factory)
            if not callable(obj):
                raise ControllerDefinitionError(f"controller {self.factory}: {type(obj).__name__} is not callable; "
                                                "give a factory(gait, params)")
            return obj
        return self.factory

    def build(self, gait, params) -> Any:
        """Call the factory: a :class:`~rabbit_hzd.feedback.FeedbackLaw`, or a callable ``(t, x) -> u`` with
        its control period as ``(callable, period)``."""
        from .feedback import FeedbackLaw

        name = self.entry or repr(self.factory)
        try:
            made = self.load()(gait, params)
        except ControllerDefinitionError:
            raise
        except Exception as exc:
            raise ControllerDefinitionError(f"controller {name}: its factory(gait, params) failed: "
                                  f"{type(exc).__name__}: {exc}") from exc
        if isinstance(made, FeedbackLaw):
            return made
        if not callable(made):
            raise ControllerDefinitionError(f"controller {name}: its factory returned {type(made).__name__}; return a "
                                  "FeedbackLaw or a callable u = c(t, x)")
        period = self.period if self.period is not None else getattr(made, "period", 1e-3)
        period = _number(f"controller {name}", "period", period)
        return made, period


Law = IOLaw | QpLaw | UserLaw


# --------------------------------------------------------------------------------------------- models
@dataclass(frozen=True)
class NominalModel:
    """The model the gait was optimized for (``gait.params``): what a real robot's controller knows."""


@dataclass(frozen=True)
class PlantModel:
    """The plant's own rigid-body model (the oracle: every mismatch but an actuator lag known)."""


@dataclass(frozen=True)
class EstimatedModel:
    """The nominal model with parameters estimated online (:mod:`rabbit_hzd.adaptive`), held every
    ``settings.period``: the mass scale, optionally the joint damping, or the nine inertial parameters."""

    settings: AdaptiveSettings = field(default_factory=AdaptiveSettings)
    """The estimator (:class:`~rabbit_hzd.adaptive.AdaptiveSettings`)."""

    def __post_init__(self) -> None:
        if not isinstance(self.settings, AdaptiveSettings):
            raise ControllerDefinitionError(f"EstimatedModel.settings must be an AdaptiveSettings, got "
                                  f"{type(self.settings).__name__}")


@dataclass(frozen=True)
class PolicyBase:
    """The model a :class:`PolicyCorrection`'s policy was trained with (its card's base: the nominal model
    or an estimated one): ``rl:POLICY`` runs a policy on its own base."""


Model = NominalModel | PlantModel | EstimatedModel | PolicyBase


# ---------------------------------------------------------------------------------------- corrections
@dataclass(frozen=True)
class PolicyCorrection:
    """The held terms alpha(x), beta(x) of a trained policy, by name (made concrete by
    :data:`POLICY_RESOLVER`)."""

    policy: str
    """A shipped policy's name or the path of a ``.pt`` file."""

    def __post_init__(self) -> None:
        if not isinstance(self.policy, str) or not self.policy.strip():
            raise ControllerDefinitionError(f"policy {self.policy!r}: an empty name; give a shipped policy's name or a "
                                            ".pt path (python -m rabbit_hzd controllers lists them)")
        if self.policy != self.policy.strip():
            raise ControllerDefinitionError(f"policy {self.policy!r}: a name or path without surrounding spaces")
        bad = [c for c in "@," if c in self.policy]
        if bad:
            raise ControllerDefinitionError(f"PolicyCorrection.policy {self.policy!r}: a name or path without "
                                            f"{' or '.join(bad)} "
                                  "(they separate a controller's options); rename the file")


@dataclass(frozen=True)
class HeldCorrection:
    """Learned terms of u = u_IO + alpha(x) v + beta(x), sampled every ``period`` and held.

    ``hold(t, x)`` returns ``[vec(alpha) (16, column-major), beta (4)]`` at the sampling instants
    (every ``period`` and at each impact); the simulator holds it in between (zero-order hold).
    """

    hold: Callable[[float, np.ndarray], np.ndarray] | None
    """(t [s], x (14)) -> [vec(alpha) (16), beta (4)] (N m per rad/s^2, N m); None: the caller
    supplies the terms period by period (an environment stepping :meth:`ClosedLoop.start`)."""
    period: float
    """Sampling period of the hold [s]."""
    kind: str = "corrected"
    """The controller's name in reports (e.g. the name the applications give the RL-enhanced one)."""
    source: str = ""
    """Where the terms come from (e.g. a policy's name), for reports."""
    v_offset: bool = False
    """Four more held inputs added to the virtual input (exploration in v,
    :class:`~rabbit_hzd.controller.IOController` ``v_offset``)."""

    def __post_init__(self) -> None:
        if self.hold is not None and not callable(self.hold):
            raise ControllerDefinitionError("HeldCorrection.hold must be callable (t, x) -> [vec(alpha), beta] or "
                                            "None, got "
                                  f"{type(self.hold).__name__}")
        if not (isinstance(self.period, (int, float)) and np.isfinite(self.period) and self.period > 0):
            raise ControllerDefinitionError(f"HeldCorrection.period must be positive (seconds), got {self.period!r}")
        if (not isinstance(self.kind, str) or not self.kind or self.kind in ("io", "oracle")
                or self.kind.startswith("clf-qp")):
            raise ControllerDefinitionError(f"HeldCorrection.kind must name the corrected controller (not empty, not "
                                            f"io, oracle or a CLF-QP's name), got {self.kind!r}")
        if not isinstance(self.v_offset, bool):
            raise ControllerDefinitionError(f"HeldCorrection.v_offset must be True or False, got {self.v_offset!r}")


Correction = PolicyCorrection | HeldCorrection


@dataclass(frozen=True)
class TorqueLimit:
    """Symmetric torque saturation at the plant."""

    value: float | None = None
    """The limit [N m] on every joint; None for none."""

    def __post_init__(self) -> None:
        _set(self, "value", _number("TorqueLimit", "value", self.value, optional=True))


# -------------------------------------------------------------------------------------- composition
def _estimated_model_rule(c: Controller) -> bool:
    if not isinstance(c.model, EstimatedModel) or isinstance(c.law, IOLaw):
        return True
    e = c.model.settings
    corr = c.correction
    held_ok = corr is None or isinstance(corr, PolicyCorrection) or (
        isinstance(corr, HeldCorrection) and corr.period == e.period and not corr.v_offset)
    return (isinstance(c.law, QpLaw) and c.law.settings.compiled and e.parameters == "scale" and not e.observe
            and e.initial_scale == 1.0 and e.period == c.law.settings.period and held_ok)


def _qp_correction_rule(c: Controller) -> bool:
    return not (isinstance(c.law, QpLaw) and isinstance(c.correction, HeldCorrection)
                and (not isinstance(c.model, (NominalModel, EstimatedModel)) or c.correction.v_offset
                     or not c.law.settings.compiled))


COMPOSITION_RULES: tuple[tuple[str, Callable[[Controller], bool]], ...] = (
    ("an estimated model runs the IO law, or the CLF-QP of the compiled solver with the mass scale (and damping) "
     "estimated at the QP's sample period (est.period = qp.period), from the model itself (initial scale 1), no "
     "observation, and a correction (+rl:POLICY) only one held at that period without v_offset",
     _estimated_model_rule),
    ("a user's law is built on the nominal model (its factory gets the nominal RabbitParams); a correction on it "
     "(u = u_user + alpha v + beta) takes no v_offset",
     lambda c: not (isinstance(c.law, UserLaw) and (not isinstance(c.model, NominalModel)
                                                    or (isinstance(c.correction, HeldCorrection)
                                                        and c.correction.v_offset)))),
    ("a correction corrects the nominal or an estimated model, not the plant's own (the oracle needs none)",
     lambda c: not (isinstance(c.model, PlantModel) and c.correction is not None)),
    ("the CLF-QP with a held correction (the correction read as the QP's model) needs the nominal or its estimated "
     "model, no v_offset and the compiled solver", _qp_correction_rule),
    ("a held correction inside an estimated model is sampled at the estimator's instants: its period is "
     "the estimator's, and it takes no v_offset",
     lambda c: not (isinstance(c.model, EstimatedModel) and isinstance(c.correction, HeldCorrection)
                    and (abs(c.correction.period - c.model.settings.period) > 1e-12 or c.correction.v_offset))),
    ("PolicyBase (a policy's own base) goes with a PolicyCorrection and the IO law: write rl:POLICY",
     lambda c: not (isinstance(c.model, PolicyBase)
                    and (not isinstance(c.correction, PolicyCorrection) or not isinstance(c.law, IOLaw)))),
)
"""The rules that combine parts: (what the rule says, a test a valid controller passes)."""

_LAW_TYPES = (IOLaw, QpLaw, UserLaw)
_MODEL_TYPES = (NominalModel, PlantModel, EstimatedModel, PolicyBase)
_CORRECTION_TYPES = (PolicyCorrection, HeldCorrection)


@dataclass(frozen=True)
class Controller:
    """What runs on the plant: a feedback law on a model, an optional correction and the torque limit.

    ``Controller()`` is the paper's original IO controller on the nominal model; :func:`parse` reads a
    name (``parse("clf-qp-oracle@limit=105")``) and ``str(c)`` writes one.
    """

    law: Law = field(default_factory=IOLaw)
    """The feedback law: :class:`IOLaw`, :class:`QpLaw` or :class:`UserLaw`."""
    model: Model = field(default_factory=NominalModel)
    """The model the law uses: :class:`NominalModel`, :class:`PlantModel`, :class:`EstimatedModel` or
    :class:`PolicyBase`."""
    correction: Correction | None = None
    """Learned terms added to the law (u_IO + alpha v + beta): :class:`PolicyCorrection`,
    :class:`HeldCorrection` or None."""
    limit: TorqueLimit = field(default_factory=TorqueLimit)
    """The torque saturation at the plant (:class:`TorqueLimit`)."""

    def __post_init__(self) -> None:
        for name, types in (("law", _LAW_TYPES), ("model", _MODEL_TYPES), ("correction", _CORRECTION_TYPES),
                            ("limit", (TorqueLimit,))):
            value = getattr(self, name)
            if value is None and name == "correction":
                continue
            if not isinstance(value, types):
                raise ControllerDefinitionError(f"Controller.{name} must be one of "
                                                f"{', '.join(t.__name__ for t in types)}"
                                      f"{' or None' if name == 'correction' else ''}, got {type(value).__name__}")
        # epsilon None is 0.1 s unless a policy's own decides it (made concrete by resolve())
        if (not isinstance(self.law, UserLaw) and self.law.epsilon is None
                and not isinstance(self.correction, PolicyCorrection)):
            _set(self, "law", replace(self.law, epsilon=DEFAULT_EPSILON))
        for text, ok in COMPOSITION_RULES:
            if not ok(self):
                raise ControllerDefinitionError(f"Controller {self._parts_text()}: {text}")

    def _parts_text(self) -> str:
        return (f"({type(self.law).__name__}, {type(self.model).__name__}"
                + (f", {type(self.correction).__name__}" if self.correction is not None else "") + ")")

    # ------------------------------------------------------------------ convenience
    @property
    def epsilon(self) -> float:
        """psi_a's epsilon [s] (0.1 for a user's law, which names none)."""
        e = getattr(self.law, "epsilon", None)
        return DEFAULT_EPSILON if e is None else float(e)

    @property
    def a(self) -> float:
        """psi_a's exponent."""
        return float(getattr(self.law, "a", 0.9))

    @property
    def torque_limit(self) -> float | None:
        """The torque limit [N m] (None: none)."""
        return self.limit.value

    @property
    def loss_metric(self) -> str:
        """The law's loss metric ('output' for a user's law)."""
        return getattr(self.law, "loss_metric", "output")

    @property
    def adaptive(self) -> AdaptiveSettings | None:
        """The estimator's settings of an estimated model (None otherwise)."""
        return self.model.settings if isinstance(self.model, EstimatedModel) else None

    @property
    def clf(self) -> ClfQpSettings | None:
        """The CLF-QP's settings (None for another law)."""
        return self.law.settings if isinstance(self.law, QpLaw) else None

    @property
    def is_qp(self) -> bool:
        """True for the CLF-QP law."""
        return isinstance(self.law, QpLaw)

    @property
    def is_user(self) -> bool:
        """True for a user's law."""
        return isinstance(self.law, UserLaw)

    @property
    def uses_plant_model(self) -> bool:
        """True when the law runs on the plant's own model (the oracles)."""
        return isinstance(self.model, PlantModel)

    @property
    def held_correction(self) -> HeldCorrection | None:
        """The held correction (None without one, or while it is a policy's name: see :func:`resolve`)."""
        return self.correction if isinstance(self.correction, HeldCorrection) else None

    @property
    def v_offset(self) -> bool:
        """True when the held correction adds the exploration offset to v."""
        return bool(self.held_correction is not None and self.held_correction.v_offset)

    def with_options(self, *, epsilon: float | None = None, a: float | None = None,
                     torque_limit: float | None = None, clf: ClfQpSettings | None = None) -> Controller:
        """This controller with the given options replaced (None keeps the current one)."""
        c = self
        if torque_limit is not None:
            c = replace(c, limit=TorqueLimit(torque_limit))
        law = c.law
        if isinstance(law, (IOLaw, QpLaw)):
            if epsilon is not None:
                law = replace(law, epsilon=epsilon)
            if a is not None:
                law = replace(law, a=a)
        elif epsilon is not None or a is not None:
            pass  # a user's law has no psi_a (its own factory decides)
        if clf is not None:
            if not isinstance(law, QpLaw):
                raise ControllerDefinitionError(f"controller {c}: clf settings are the CLF-QP's (clf-qp...)")
            law = replace(law, settings=replace(clf, contact=law.settings.contact or clf.contact))
            if isinstance(c.model, EstimatedModel):  # the CLF-QP's estimator samples with the QP
                c = replace(c, law=law, model=EstimatedModel(replace(c.model.settings, period=law.settings.period)))
        return replace(c, law=law) if law is not c.law else c

    # -------------------------------------------------------------------------- names
    @property
    def base_name(self) -> str:
        """The name of the law and model, without the correction or options ('io', 'clf-qp-oracle-contact',
        'adaptive-io-inertial-s2', 'mypkg.laws:make_pd'; '' for a policy's own base)."""
        law, model = self.law, self.model
        if isinstance(law, UserLaw):
            return law.entry or f"<{getattr(law.factory, '__qualname__', type(law.factory).__name__)}>"
        if isinstance(model, PolicyBase):
            return ""
        if isinstance(law, QpLaw):
            if isinstance(model, EstimatedModel):
                return ("adaptive-clf-qp" + ("-damping" if model.settings.damping else "")
                        + ("-contact" if law.settings.contact else ""))
            return ("clf-qp" + ("-oracle" if isinstance(model, PlantModel) else "")
                    + ("-contact" if law.settings.contact else ""))
        if isinstance(model, EstimatedModel):
            s = model.settings
            if s.parameters == "inertial":
                kind = "-inertial" + (f"-s{_fmt(s.initial_scale)}" if s.initial_scale != 1.0 else "")
            else:
                kind = "-damping" if s.damping else ""
            return "adaptive-io" + kind + ("-obs" if s.observe else "")
        return "oracle" if isinstance(model, PlantModel) else "io"

    @property
    def name(self) -> str:
        """The controller's name in reports: the base's name, with ``+kind`` of a held correction (the
        IO controller with a held correction is the correction's kind alone, e.g. 'rl'); the options
        (limit, epsilon) are reported on their own."""
        corr = self.correction
        if corr is None:
            return self.base_name
        tail = corr.kind if isinstance(corr, HeldCorrection) else f"rl:{corr.policy}"
        if isinstance(self.model, PolicyBase) or (isinstance(self.law, IOLaw) and isinstance(self.model, NominalModel)
                                                  and isinstance(corr, HeldCorrection)):
            return tail
        return f"{self.base_name}+{tail}"

    @property
    def nameable(self) -> bool:
        """True when :func:`parse` can read this controller's ``str`` back (no held callable, and a user's
        law with an import path)."""
        return (not isinstance(self.correction, HeldCorrection)
                and not (isinstance(self.law, UserLaw) and self.law.entry is None))

    def __str__(self) -> str:
        corr = self.correction
        if isinstance(corr, PolicyCorrection):
            body = (f"rl:{corr.policy}" if isinstance(self.model, PolicyBase)
                    else f"{self.base_name}+rl:{corr.policy}")
        else:
            body = self.name
        opts = _options_of(self)
        return body + ("@" + ",".join(opts) if opts else "")


def _fmt(v: Any) -> str:
    """A value as an option's text (floats exactly: integral ones without '.0')."""
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)
    return str(v)


_EST_NAMED = ("damping", "parameters", "initial_scale", "observe")
"""AdaptiveSettings fields a base name fixes (the others are ``est.`` options)."""


def _options_of(c: Controller) -> list[str]:
    out = []
    if c.limit.value is not None:
        out.append(f"limit={_fmt(c.limit.value)}")
    law = c.law
    if isinstance(law, (IOLaw, QpLaw)):
        if law.epsilon is not None and (law.epsilon != DEFAULT_EPSILON or isinstance(c.correction, PolicyCorrection)):
            out.append(f"epsilon={_fmt(law.epsilon)}")
        if law.a != 0.9:
            out.append(f"a={_fmt(law.a)}")
        if law.loss_metric != "output":
            out.append(f"loss={law.loss_metric}")
    if isinstance(law, UserLaw) and law.period is not None:
        out.append(f"period={_fmt(law.period)}")
    if isinstance(law, QpLaw):
        out += _field_options("qp", law.settings, ClfQpSettings(), skip=("contact",))
    if isinstance(c.model, EstimatedModel):  # the CLF-QP's estimator samples at the QP's period (named by it)
        skip = _EST_NAMED + (("period",) if isinstance(law, QpLaw) else ())
        out += _field_options("est", c.model.settings, AdaptiveSettings(), skip=skip)
    return out


def _field_options(prefix: str, value: Any, default: Any, skip: tuple[str, ...]) -> list[str]:
    return [f"{prefix}.{f.name}={_fmt(getattr(value, f.name))}" for f in fields(value)
            if f.name not in skip and getattr(value, f.name) != getattr(default, f.name)]


# ---------------------------------------------------------------------------------------------- parse
_EST = re.compile(r"^adaptive-io(?P<kind>-damping|-inertial(?:-s(?P<s>[0-9.eE+-]+?))?)?(?P<obs>-obs)?$")
_QP = re.compile(r"^clf-qp(?P<oracle>-oracle)?(?P<contact>-contact)?$")
_AQP = re.compile(r"^adaptive-clf-qp(?P<damping>-damping)?(?P<contact>-contact)?$")


def _parse_value(owner: str, key: str, text: str, default: Any) -> Any:
    if isinstance(default, bool):
        if text not in ("true", "false"):
            raise ControllerDefinitionError(f"{owner}: option {key}={text}: give true or false")
        return text == "true"
    if isinstance(default, str):
        return text
    if text == "none":
        return None
    try:
        v = float(text)
    except ValueError:
        raise ControllerDefinitionError(f"{owner}: option {key}={text}: give a number") from None
    return v


def _base(text: str, owner: str) -> tuple[Law, Model]:
    if text == "io":
        return IOLaw(), NominalModel()
    if text == "oracle":
        return IOLaw(), PlantModel()
    m = _QP.match(text)
    if m:
        return (QpLaw(ClfQpSettings(contact=bool(m["contact"]))),
                PlantModel() if m["oracle"] else NominalModel())
    m = _AQP.match(text)
    if m:
        qp = ClfQpSettings(contact=bool(m["contact"]))
        return QpLaw(qp), EstimatedModel(AdaptiveSettings(period=qp.period, damping=bool(m["damping"])))
    m = _EST.match(text)
    if m:
        kind = m["kind"] or ""
        scale = 1.0
        if m["s"] is not None:
            try:
                scale = float(m["s"])
            except ValueError:
                raise ControllerDefinitionError(f"{owner}: -s{m['s']} is not a number (e.g. adaptive-io-inertial-s2)") \
                    from None
        try:
            settings = AdaptiveSettings(damping=bool(kind), parameters="inertial" if kind.startswith("-inertial")
                                        else "scale", initial_scale=scale, observe=bool(m["obs"]))
        except ValueError as exc:
            raise ControllerDefinitionError(f"{owner}: {exc}") from None
        return IOLaw(), EstimatedModel(settings)
    if _IMPORT_PATH.match(text):
        return UserLaw(text), NominalModel()
    raise ControllerDefinitionError(f"{owner}: unknown base {text!r}; use one of {', '.join(NAMES)}, rl:POLICY, "
                          "clf-qp+rl:POLICY or a user's law module:attribute (python -m rabbit_hzd controllers)")


def parse(text: str) -> Controller:
    """The :class:`Controller` of a name (the grammar of this module's docstring).

    Raises :class:`ControllerDefinitionError` (a ``ValueError``) naming what is wrong and the names there are.
    """
    if isinstance(text, Controller):
        return text
    if not isinstance(text, str) or not text.strip():
        raise ControllerDefinitionError(f"controller {text!r}: give a name (python -m rabbit_hzd controllers lists "
                                        "them)")
    owner = f"controller {text!r}"
    body, _, opts = text.strip().partition("@")
    if _ and not opts:
        raise ControllerDefinitionError(f"{owner}: nothing after '@' (options are key=value,..., e.g. io@limit=45)")
    correction: Correction | None = None
    law: Law
    model: Model
    if body.startswith("rl:"):
        law, model = IOLaw(), PolicyBase()
        correction = PolicyCorrection(body[3:])
    elif "+rl:" in body:
        base, policy = body.split("+rl:", 1)
        law, model = _base(base, owner)
        correction = PolicyCorrection(policy)
    elif "+" in body:
        raise ControllerDefinitionError(f"{owner}: a correction is written +rl:POLICY (e.g. clf-qp+rl:scale3)")
    else:
        law, model = _base(body, owner)
    limit = TorqueLimit()
    law_kw: dict[str, Any] = {}
    qp_kw: dict[str, Any] = {}
    est_kw: dict[str, Any] = {}
    seen: set[str] = set()
    for item in filter(None, opts.split(",")) if opts else ():
        key, eq, value = item.partition("=")
        if not eq or not value:
            raise ControllerDefinitionError(f"{owner}: option {item!r}: write key=value (e.g. limit=45)")
        if key in seen:
            raise ControllerDefinitionError(f"{owner}: option {key} is given twice")
        seen.add(key)
        if key == "limit":
            limit = TorqueLimit(_parse_value(owner, key, value, 0.0))
        elif key in ("epsilon", "a") and isinstance(law, (IOLaw, QpLaw)):
            law_kw[key] = _parse_value(owner, key, value, 0.0)
        elif key == "loss" and isinstance(law, (IOLaw, QpLaw)):
            law_kw["loss_metric"] = value
        elif key == "period" and isinstance(law, UserLaw):
            law_kw["period"] = _parse_value(owner, key, value, 0.0)
        elif key.startswith("qp.") and isinstance(law, QpLaw) and key[3:] in _names(ClfQpSettings, ("contact",)):
            qp_kw[key[3:]] = _parse_value(owner, key, value, getattr(ClfQpSettings(), key[3:]))
        elif (key.startswith("est.") and isinstance(model, EstimatedModel)
              and key[4:] in _names(AdaptiveSettings, _EST_NAMED)):
            est_kw[key[4:]] = _parse_value(owner, key, value, getattr(AdaptiveSettings(), key[4:]))
        else:
            raise ControllerDefinitionError(f"{owner}: unknown option {key!r} for this controller; options: "
                                  + ", ".join(_option_keys(law, model)))
    try:
        if qp_kw:
            assert isinstance(law, QpLaw)
            law = replace(law, settings=replace(law.settings, **qp_kw))
        if law_kw:
            law = replace(law, **law_kw)
        if isinstance(law, QpLaw) and isinstance(model, EstimatedModel) and "period" not in est_kw:
            est_kw["period"] = law.settings.period  # the QP's estimator samples with the QP
        if est_kw:
            assert isinstance(model, EstimatedModel)
            model = EstimatedModel(replace(model.settings, **est_kw))
        return Controller(law=law, model=model, correction=correction, limit=limit)
    except ControllerDefinitionError as exc:
        raise ControllerDefinitionError(f"{owner}: {exc}") from None
    except ValueError as exc:  # a settings dataclass's own refusal
        raise ControllerDefinitionError(f"{owner}: {exc}") from None


def _names(cls: type, skip: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls) if f.name not in skip)


def _option_keys(law: Law, model: Model) -> list[str]:
    keys = ["limit"]
    if isinstance(law, (IOLaw, QpLaw)):
        keys += ["epsilon", "a", "loss"]
    if isinstance(law, UserLaw):
        keys.append("period")
    if isinstance(law, QpLaw):
        keys += [f"qp.{n}" for n in _names(ClfQpSettings, ("contact",))]
    if isinstance(model, EstimatedModel):
        keys += [f"est.{n}" for n in _names(AdaptiveSettings, _EST_NAMED)]
    return keys


def as_controller(value: Any) -> Controller:
    """A :class:`Controller` of a controller, a name, or a user's factory (a callable)."""
    if isinstance(value, Controller):
        return value
    if isinstance(value, str):
        return parse(value)
    if callable(value):
        return Controller(law=UserLaw(value))
    raise ControllerDefinitionError(f"controller must be a Controller, a name (python -m rabbit_hzd controllers) or a "
                          f"factory(gait, params), got {type(value).__name__}")


def named_controller(name: str, *, epsilon: float | None = None, a: float | None = None,
                     torque_limit: float | None = None, clf: ClfQpSettings | None = None) -> Controller:
    """The :class:`Controller` of a name (:func:`parse`) with the given options replaced.

    ``io``: the IO controller on the nominal model; ``oracle``: on the plant's; ``clf-qp`` and
    ``clf-qp-oracle``: the CLF-QP (settings ``clf``, default :class:`~rabbit_hzd.clf_qp.ClfQpSettings`)
    on the same; ``-contact``: with the QP's contact rows; ``adaptive-io...``: the IO controller with
    an estimated model (:data:`REGISTRY` describes each). ``epsilon`` defaults to 0.1 s.
    """
    return parse(name).with_options(epsilon=epsilon, a=a, torque_limit=torque_limit, clf=clf)


# ---------------------------------------------------------------------------------- policies, bases
BASE_NAMES = {"io": "io", "adaptive": "adaptive-io", "adaptive-damping": "adaptive-io-damping",
              "adaptive-inertial": "adaptive-io-inertial", "adaptive-inertial-obs": "adaptive-io-inertial-obs",
              "adaptive-inertial-s2": "adaptive-io-inertial-s2",
              "adaptive-inertial-s2-obs": "adaptive-io-inertial-s2-obs"}
"""The bases a policy card names (``EnvConfig.base``) and the controllers they are."""


def base_controller(base: str) -> Controller:
    """The controller a learned correction is added to, by a policy card's ``base``: a name of
    :data:`BASE_NAMES` (the cards' own), a registered name of the IO law on the nominal or an estimated model
    (``adaptive-io-inertial-s2``), or a user's law ``module:attribute`` (u = u_user + alpha v + beta).

    Raises :class:`ControllerDefinitionError` naming the bases there are."""
    if not isinstance(base, str):
        raise ControllerDefinitionError(f"base must be a name, got {type(base).__name__}")
    try:
        c = parse(BASE_NAMES.get(base, base))
    except ControllerDefinitionError:
        raise ControllerDefinitionError(f"base must be one of {', '.join(BASE_NAMES)}, a registered IO controller "
                                        f"(python -m rabbit_hzd controllers) or a user's law module:attribute, got "
                                        f"{base!r}") from None
    options = (not c.is_user) and str(c) != BASE_NAMES.get(base, base)
    qp_estimated = c.is_qp and isinstance(c.model, EstimatedModel) and c.clf is not None and not c.clf.contact
    if (c.correction is not None or (c.is_qp and not qp_estimated) or isinstance(c.model, (PlantModel, PolicyBase))
            or c.limit.value is not None or options):
        raise ControllerDefinitionError(f"base must be the IO law on the nominal or an estimated model (without "
                                        f"options or a correction), the CLF-QP's estimated model (adaptive-clf-qp, "
                                        f"adaptive-clf-qp-damping: the law gives the contact rows), or a user's law "
                                        f"module:attribute; got {base!r} (bases: {', '.join(BASE_NAMES)})")
    return c


def estimator_of_base(base: str, period: float) -> AdaptiveSettings | None:
    """The estimator of a base (:func:`base_controller`), sampled every ``period`` [s]; None for the nominal
    model (``"io"``, or a user's law)."""
    model = base_controller(base).model
    if not isinstance(model, EstimatedModel):
        return None
    return replace(model.settings, period=float(period))


CORRECTABLE_LAWS = ("io", "clf-qp", "clf-qp-contact")
"""The registered controllers a learned correction is trained on (``RabbitIO-v0``'s ``law``): the IO law, and the
CLF-QP reading the correction as its model (without and with the contact rows), all on the nominal model."""


@dataclass(frozen=True)
class ResolvedPolicy:
    """What :data:`POLICY_RESOLVER` returns for a policy: its held terms and the setting it was trained in."""

    correction: HeldCorrection
    """The policy's held terms (its ``hold``, its agent period)."""
    base: str
    """Its card's base (:data:`BASE_NAMES`)."""
    law: str
    """The law it was trained on: 'io', 'clf-qp' or 'clf-qp-contact'."""
    epsilon: float
    """Its psi_a epsilon [s]."""
    gait: str | None = None
    """Its training gait (the default gait of a run), if known."""
    policy: Any = None
    """The loaded policy object (the applications' own)."""


def resolve(controller: Controller | str, *, policies: dict | None = None,
            resolver: str | Callable | None = None) -> tuple[Controller, ResolvedPolicy | None]:
    """A controller made concrete: a :class:`PolicyCorrection` loaded and held, a :class:`PolicyBase` made
    the policy's base, an epsilon left to the policy made its own. Returns ``(controller, policy or None)``.

    ``policies`` caches loaded policies by name; ``resolver`` replaces :data:`POLICY_RESOLVER`.
    """
    c = as_controller(controller)
    corr = c.correction
    if not isinstance(corr, PolicyCorrection):
        return c, None
    fn = resolver if callable(resolver) else load_entry_point(resolver or POLICY_RESOLVER, "policy resolver")
    found: ResolvedPolicy = fn(corr.policy, policies)
    law, model = c.law, c.model
    own_base = base_controller(found.base)
    if own_base.is_qp and not (isinstance(law, QpLaw) and isinstance(model, EstimatedModel)):
        raise ControllerDefinitionError(f"policy {corr.policy!r} corrects the CLF-QP's estimated model (base "
                                        f"{found.base!r}, law {found.law!r}): write {own_base.base_name}"
                                        f"{'-contact' if found.law.endswith('-contact') else ''}+rl:{corr.policy}")
    if isinstance(model, PolicyBase):  # (a policy of the CLF-QP's estimated model was refused above)
        base = own_base
        model = base.model
        if base.is_user:
            law = base.law
        if isinstance(model, EstimatedModel):
            model = EstimatedModel(replace(model.settings, period=found.correction.period))
        if found.law != "io":
            import warnings

            warnings.warn(f"policy {corr.policy!r} was trained as the CLF-QP's model (law {found.law!r}) and runs "
                          f"here on the IO controller ({c}); use {found.law}+rl:{corr.policy}", RuntimeWarning,
                          stacklevel=2)
    elif isinstance(law, QpLaw) and isinstance(model, EstimatedModel):  # inside the CLF-QP's estimated model
        want = "adaptive-clf-qp" + ("-damping" if model.settings.damping else "")
        qp_law = "clf-qp" + ("-contact" if law.settings.contact else "")
        if found.base != want or found.law != qp_law or found.correction.period != model.settings.period:
            raise ControllerDefinitionError(
                f"policy {corr.policy!r} was trained with law {found.law!r}, base {found.base!r} and agent period "
                f"{found.correction.period:g} s; {c.base_name}+rl:POLICY needs law {qp_law!r}, base {want!r} and "
                f"the QP's period {model.settings.period:g} s")
        if law.epsilon is None:  # the QP of its training (RabbitIO-v0 gives the law the card's epsilon)
            law = replace(law, epsilon=found.epsilon)
    elif isinstance(law, QpLaw) and found.base != "io":
        raise ControllerDefinitionError(f"policy {corr.policy!r} corrects the adaptive IO controller (base "
                                        f"{found.base!r}: its correction is one of the plant divided by its "
                                        f"estimated mass scale), not a model the CLF-QP can read; use rl:{corr.policy}")
    elif isinstance(model, EstimatedModel):
        model = EstimatedModel(replace(model.settings, period=found.correction.period))
    if isinstance(law, IOLaw) and law.epsilon is None:
        law = replace(law, epsilon=found.epsilon)
    elif isinstance(law, QpLaw) and law.epsilon is None:
        law = replace(law, epsilon=DEFAULT_EPSILON)  # the QP's own (a policy held as its model keeps 0.1 s)
    return Controller(law=law, model=model, correction=found.correction, limit=c.limit), found


# -------------------------------------------------------------------------------------------- registry
REGISTRY: dict[str, str] = {
    "io": "the original IO controller on the nominal model (the gait's), psi_a with epsilon 0.1 s",
    "oracle": "the IO controller on the plant's own rigid-body model (knows every mismatch but an actuator lag)",
    "clf-qp": "the torque-bounded CLF-QP on the nominal model, solved every 1 ms in the compiled loop",
    "clf-qp-oracle": "the CLF-QP on the plant's own model",
    "clf-qp-contact": "the CLF-QP with the stance-force rows (normal force >= 20 N, friction cone 0.9 mu)",
    "clf-qp-oracle-contact": "the CLF-QP with the stance-force rows on the plant's own model",
    "adaptive-io": "the IO controller with the mass scale estimated online (u = s_hat u_IO, held every 10 ms)",
    "adaptive-io-damping": "the same with the joint damping estimated online and compensated",
    "adaptive-io-inertial": "the IO controller of the model whose nine inertial parameters, joint damping and "
                            "motor lag are estimated online",
    "adaptive-io-inertial-s2": "the same started from a uniform scale of 2 (a robot known to a factor of 4)",
    "adaptive-io-inertial-obs": "adaptive-io-inertial with its estimate in a policy's observation",
    "adaptive-io-inertial-s2-obs": "adaptive-io-inertial-s2 with its estimate in a policy's observation",
    "adaptive-clf-qp": "the CLF-QP on the model of the mass scale estimated online from the torques the QP "
                       "applied (every QP sample, 1 ms)",
    "adaptive-clf-qp-contact": "the same with the QP's stance-force rows",
    "adaptive-clf-qp-damping": "adaptive-clf-qp with the joint damping estimated too and in the QP's model",
    "adaptive-clf-qp-damping-contact": "the same with the QP's stance-force rows",
}
"""Every concrete name of the core and its one-line description."""

NAMES: tuple[str, ...] = tuple(REGISTRY)
"""The core's concrete controller names (:data:`REGISTRY`'s keys)."""

TEMPLATES: dict[str, str] = {
    "rl:POLICY": "the RL-enhanced controller u + alpha(x) v + beta(x) of a trained policy (a shipped name or a "
                 ".pt file) on the base it was trained with, its terms held for its agent period",
    "clf-qp+rl:POLICY": "the RL-enhanced CLF-QP: the CLF-QP whose model is the policy's correction",
    "clf-qp-contact+rl:POLICY": "the same with the QP's stance-force rows",
    "adaptive-io...+rl:POLICY": "a policy's correction inside an estimated model, u = s_hat (u_IO + alpha v + beta)",
    "module:attribute": "a user's law: factory(gait, params) returning a FeedbackLaw or a callable u = c(t, x)",
    "NAME@key=value,...": "options: limit [N m], epsilon [s], a, loss, period [s], qp.FIELD, est.FIELD",
}
"""The name patterns beside :data:`NAMES` and what they mean."""


def describe(name: str) -> str:
    """The one-line description of a registered name (or of a template)."""
    if name in REGISTRY:
        return REGISTRY[name]
    if name in TEMPLATES:
        return TEMPLATES[name]
    raise ControllerDefinitionError(f"controller {name!r} is not registered; python -m rabbit_hzd controllers lists "
                                    "them")


