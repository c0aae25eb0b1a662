"""Closed-loop walking experiments: a gait, a controller, a plant, a report.

What runs on the plant is a :class:`~rabbit_hzd.controllers.Controller` (a feedback law on a
model, an optional correction, the torque limit; :mod:`rabbit_hzd.controllers` defines them and
their names).  :func:`build_closed_loop` assembles the plant, the controller and the simulator of
a :class:`WalkConfig` (a :class:`ClosedLoop`, reusable for many runs); :func:`walk` runs it from a
state and measures the tracking error ||y|| per step (a :class:`WalkReport`).

``ControllerSpec``, ``named_controller``, ``HeldCorrection`` and ``CONTROLLER_NAMES`` of this
module moved to :mod:`rabbit_hzd.controllers`; the old names warn for one release.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from .adaptive import AdaptiveSettings
from .clf_qp import ClfQp, ClfQpLaw, ClfQpSampler, ClfQpSettings
from .controller import DecouplingReport, IOController, exact_correction, exact_correction_of_plant
from .controllers import (
    Controller,
    EstimatedModel,
    IOLaw,
    Model,
    NominalModel,
    PlantModel,
    QpLaw,
    TorqueLimit,
    UserLaw,
    as_controller,
)
from .controllers import HeldCorrection as _HeldCorrection
from .feedback import FeedbackLaw, HeldTorque
from .gait import Gait
from .model import RabbitModel
from .mujoco_plant import MujocoContact, MujocoPlant
from .mujoco_sim import MujocoLoop, MujocoSensing, check_mujoco_sampling, run_mujoco
from .params import RabbitParams
from .plant import PlantSpec
from .simulator import SimulationResult, Simulator, Stepper
from .stance_field import METHODS

__all__ = ["Controller", "WalkConfig", "WalkReport", "ClosedLoop",
           "walk", "build_plant", "build_controller", "build_closed_loop", "gait_consistency",
           "GaitInconsistentError", "CONSISTENCY_TOL", "make_report", "MAX_WALK_STEPS", "MIN_DT", "ENGINES"]

CONSISTENCY_TOL = 1e-6
"""Tolerance of :func:`gait_consistency` (the optimizer's residuals are about 1e-13)."""


class GaitInconsistentError(ValueError):
    """A gait fails the cheap consistency checks run before simulating it."""


ENGINES = ("rigid", "mujoco")
"""The engines a walk can run on (:attr:`WalkConfig.engine`)."""

MAX_WALK_STEPS = 100_000
"""Most steps of one walk (a step lasts about 0.5 s: 100 000 are about 14 hours)."""

MIN_DT = 1e-6
"""Shortest RK4 step [s] (a thousandth of the default; a shorter one is unbounded work, not accuracy)."""

def ControllerSpec(model: str = "io", epsilon: float = 0.1, a: float = 0.9, torque_limit: float | None = None,
                   correction: _HeldCorrection | None = None, law: str = "io", clf: ClfQpSettings | None = None,
                   v_offset: bool = False, loss_metric: str = "output",
                   adaptive: AdaptiveSettings | None = None) -> Controller:
    """Deprecated (one release): the flat record of the former ``ControllerSpec``, made a :class:`Controller`.

    ``model`` 'io' / 'oracle', ``law`` 'io' / 'clf-qp' (``clf`` its settings), ``adaptive`` an estimated
    model, ``v_offset`` the correction's; use :class:`~rabbit_hzd.controllers.Controller` and its parts.
    """
    import warnings

    warnings.warn("rabbit_hzd.walking.ControllerSpec is deprecated: compose a rabbit_hzd.controllers.Controller "
                  "(or parse a name) instead", DeprecationWarning, stacklevel=2)
    return spec_to_controller(model=model, epsilon=epsilon, a=a, torque_limit=torque_limit, correction=correction,
                              law=law, clf=clf, v_offset=v_offset, loss_metric=loss_metric, adaptive=adaptive)


def spec_to_controller(*, model: str = "io", epsilon: float = 0.1, a: float = 0.9,
                       torque_limit: float | None = None, correction: _HeldCorrection | None = None,
                       law: str = "io", clf: ClfQpSettings | None = None, v_offset: bool = False,
                       loss_metric: str = "output", adaptive: AdaptiveSettings | None = None) -> Controller:
    """The :class:`Controller` of the former ``ControllerSpec`` fields (errors name ``ControllerSpec.FIELD``)."""
    models: dict[str, Model] = {"io": NominalModel(), "oracle": PlantModel()}
    if model not in models:
        raise ValueError(f"ControllerSpec.model must be one of {tuple(models)}, got {model!r}")
    if law not in ("io", "clf-qp"):
        raise ValueError(f"ControllerSpec.law must be one of ('io', 'clf-qp'), got {law!r}")
    if clf is not None and not isinstance(clf, ClfQpSettings):
        raise ValueError(f"ControllerSpec.clf must be a ClfQpSettings, got {type(clf).__name__}")
    if v_offset and correction is None:
        raise ValueError("ControllerSpec.v_offset needs a correction (the offset is a held input)")
    try:
        part = (QpLaw(clf or ClfQpSettings(), epsilon=epsilon, a=a, loss_metric=loss_metric) if law == "clf-qp"
                else IOLaw(epsilon=epsilon, a=a, loss_metric=loss_metric))
        if correction is not None and v_offset:
            correction = replace(correction, v_offset=True)
        mod = models[model] if adaptive is None else EstimatedModel(adaptive)
        if adaptive is not None and model != "io":
            raise ValueError("ControllerSpec.adaptive is the IO controller on the nominal model with an estimated "
                             "mass scale: law 'io', model 'io', no v_offset")
        return Controller(law=part, model=mod, correction=correction, limit=TorqueLimit(torque_limit))
    except ValueError as exc:
        text = str(exc)
        for old, new in (("IOLaw.", "ControllerSpec."), ("QpLaw.", "ControllerSpec."),
                         ("TorqueLimit.value", "ControllerSpec.torque_limit"),
                         ("EstimatedModel.settings", "ControllerSpec.adaptive")):
            text = text.replace(old, new)
        raise ValueError(text) from None


_MOVED = {"CONTROLLER_NAMES": "rabbit_hzd.controllers.NAMES",
          "named_controller": "rabbit_hzd.controllers.named_controller",
          "HeldCorrection": "rabbit_hzd.controllers.HeldCorrection", "CONTROLLERS": "rabbit_hzd.controllers' model "
                                                                                    "parts",
          "LAWS": "rabbit_hzd.controllers' law parts"}


def __getattr__(name: str):
    """The names that moved to :mod:`rabbit_hzd.controllers`, with a DeprecationWarning (one release)."""
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import warnings

    warnings.warn(f"rabbit_hzd.walking.{name} is deprecated: use {_MOVED[name]}", DeprecationWarning, stacklevel=2)
    from . import controllers

    return {"CONTROLLER_NAMES": ("io", "oracle", "clf-qp", "clf-qp-oracle", "adaptive-io", "clf-qp-contact",
                                 "clf-qp-oracle-contact", "adaptive-io-damping", "adaptive-io-inertial",
                                 "adaptive-io-inertial-s2"),
            "CONTROLLERS": ("io", "oracle"), "LAWS": ("io", "clf-qp"),
            "named_controller": controllers.named_controller, "HeldCorrection": controllers.HeldCorrection}[name]


@dataclass(frozen=True)
class WalkConfig:
    """One closed-loop walking experiment: a plant, a controller, a number of steps, an integrator."""

    scale: float = 1.0
    """Plant mass/inertia scale relative to the gait's model (the controller keeps the gait's model)."""
    controller: Controller = field(default_factory=Controller)
    """What runs on the plant (:class:`~rabbit_hzd.controllers.Controller`; a name or a user's factory
    ``factory(gait, params)`` is made one)."""
    steps: int = 20
    """Number of steps to walk at most."""
    dt: float = 1e-3
    """RK4 step [s] (initial step for dopri5)."""
    method: str = "rk4"
    """Integrator: 'rk4' (fixed step), 'dopri5' or 'dop853' (adaptive, tolerances rtol and atol)."""
    rtol: float = 1e-8
    """Relative tolerance of the adaptive methods (ignored by rk4)."""
    atol: float = 1e-10
    """Absolute tolerance of the adaptive methods (ignored by rk4)."""
    record_every: int = 1
    """Keep every n-th integrator step in the history."""
    plant: PlantSpec = field(default_factory=PlantSpec)
    """How the plant differs from the gait's model (:class:`~rabbit_hzd.plant.PlantSpec`); its
    ``scale`` and ``WalkConfig.scale`` are one number (give it in either)."""
    engine: str = "rigid"
    """The engine that simulates the plant: 'rigid' (the package's hybrid model) or 'mujoco' (MuJoCo's
    compliant contact, :mod:`rabbit_hzd.mujoco_sim`; the ``mujoco`` extra)."""
    contact: MujocoContact | None = None
    """MuJoCo's contact, foot and physics step (None: :class:`~rabbit_hzd.mujoco_plant.MujocoContact`'s
    defaults); the MuJoCo engine only."""
    sensing: MujocoSensing | None = None
    """How the controller samples the MuJoCo plant (None: every 1 ms, no delay, no noise); the MuJoCo
    engine only."""

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "controller", as_controller(self.controller))
        except ValueError as exc:
            raise ValueError(f"WalkConfig.controller: {exc}") from None
        if not isinstance(self.plant, PlantSpec):
            raise ValueError(f"WalkConfig.plant must be a PlantSpec (rabbit_hzd.plant), got {self.plant!r}")
        if not (isinstance(self.scale, (int, float)) and np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"WalkConfig.scale must be positive, got {self.scale!r}")
        if self.scale != 1.0 and self.plant.scale not in (1.0, self.scale):
            raise ValueError(f"WalkConfig.scale = {self.scale:g} and WalkConfig.plant.scale = "
                             f"{self.plant.scale:g}: give the plant's scale once")
        if self.scale != 1.0:
            object.__setattr__(self, "plant", replace(self.plant, scale=float(self.scale)))
        object.__setattr__(self, "scale", float(self.plant.scale))
        if int(self.steps) != self.steps or self.steps < 1:
            raise ValueError(f"WalkConfig.steps must be a positive integer, got {self.steps!r}")
        if self.steps > MAX_WALK_STEPS:
            raise ValueError(f"WalkConfig.steps = {self.steps} is more than {MAX_WALK_STEPS} (about 14 hours of "
                             "walking; the history of a longer walk does not fit in memory: walk in pieces with "
                             "ClosedLoop.start)")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"WalkConfig.dt must be positive (seconds), got {self.dt!r}")
        if self.dt < MIN_DT:
            raise ValueError(f"WalkConfig.dt = {self.dt:g} s is below {MIN_DT:g} s (a 0.5 s step would take "
                             f"{0.5 / self.dt:.2g} RK4 steps): give a step of {MIN_DT:g} s or more, or the adaptive "
                             "method dopri5 / dop853 for accuracy")
        if self.method not in METHODS:
            raise ValueError(f"WalkConfig.method must be one of {METHODS}, got {self.method!r}")
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0 < v < 1):
                raise ValueError(f"WalkConfig.{name} must lie in (0, 1), got {v!r}")
        eps = self.controller.epsilon
        if self.method == "rk4" and self.dt > eps / 4:
            raise ValueError(f"WalkConfig.dt = {self.dt:g} s is too coarse for the controller's epsilon = "
                             f"{eps:g} s (psi_a acts on the time scale epsilon): use "
                             f"WalkConfig.dt <= epsilon/4 = {eps / 4:g} s")
        if self.engine not in ENGINES:
            raise ValueError(f"WalkConfig.engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if self.engine != "mujoco" and (self.contact is not None or self.sensing is not None):
            raise ValueError("WalkConfig.contact and WalkConfig.sensing are the MuJoCo engine's: give "
                             "engine='mujoco' with them")
        if self.contact is not None and not isinstance(self.contact, MujocoContact):
            raise ValueError(f"WalkConfig.contact must be a MujocoContact, got {self.contact!r}")
        if self.sensing is not None and not isinstance(self.sensing, MujocoSensing):
            raise ValueError(f"WalkConfig.sensing must be a MujocoSensing, got {self.sensing!r}")
        if self.engine == "mujoco":
            check_mujoco_sampling(self.sensing or MujocoSensing(), self.contact or MujocoContact())
        if int(self.record_every) != self.record_every or self.record_every < 1:
            raise ValueError(f"WalkConfig.record_every must be a positive integer, got {self.record_every!r}")
        lag = self.plant.actuator_lag
        if 0 < lag < self.dt:
            raise ValueError(f"PlantSpec.actuator_lag = {lag:g} s is shorter than the RK4 step WalkConfig.dt = "
                             f"{self.dt:g} s: use a smaller WalkConfig.dt (RK4 needs a step well below the lag)")


@dataclass(frozen=True)
class WalkReport:
    """Outcome of :func:`walk`."""

    config: WalkConfig
    """The experiment."""
    result: SimulationResult
    """Full simulation result."""
    y_norm: np.ndarray
    """Tracking error ||y|| at each recorded sample [rad]."""
    per_step_max_error: np.ndarray
    """max ||y|| within each stance phase [rad]."""
    extra: dict = field(default_factory=dict)
    """Anything else (e.g. the controller object)."""

    @property
    def steps_completed(self) -> int:
        """Steps that ended in an admissible impact."""
        return self.result.steps_completed

    @property
    def max_tracking_error(self) -> float:
        """max ||y|| over the run [rad]."""
        return float(self.y_norm.max()) if len(self.y_norm) else float("nan")

    @property
    def peak_torque(self) -> float:
        """max |u_i| that reached the plant [N m]."""
        return float(np.abs(self.result.u).max()) if len(self.result.u) else float("nan")

    def tracking_error_over(self, n_steps: int) -> float:
        """Euclidean norm of ||y|| samples over the first n steps, RMS in time [rad]."""
        r = self.result
        mask = r.phase < n_steps
        if not mask.any():
            return float("nan")
        t = r.t[mask]
        y = self.y_norm[mask]
        if len(t) < 2 or t[-1] <= t[0]:
            return float(np.sqrt(np.mean(y ** 2)))
        dt = np.diff(t)
        return float(np.sqrt(np.sum(0.5 * (y[1:] ** 2 + y[:-1] ** 2) * dt) / (t[-1] - t[0])))

    def summary(self) -> dict:
        """JSON-compatible summary (keys relied on by scripts outside the package).

        Undefined numbers (e.g. the tracking error of a run with no samples) are None.
        """
        c = self.config
        r = self.result
        out = {
            "steps_completed": int(r.steps_completed),
            "stop_reason": r.stop_reason,
            "stop_detail": r.stop_detail,
            "max_tracking_error": self.max_tracking_error,
            "peak_torque": self.peak_torque,
            "tracking_error_per_step": [float(v) for v in self.per_step_max_error],
            "rms_tracking_error_10_steps": self.tracking_error_over(10),
            "rms_tracking_error_200_steps": self.tracking_error_over(200),
            "simulated_time": float(r.t[-1]) if len(r.t) else 0.0,
            "scale": c.scale, "plant": c.plant.changes(),
            "torque_limit": c.controller.torque_limit, "controller": c.controller.name,
            "epsilon": c.controller.epsilon, "a": c.controller.a, "steps_requested": c.steps, "dt": c.dt,
            "method": c.method, "rtol": c.rtol if c.method != "rk4" else None,
            "max_decoupling_condition": (self.extra["decoupling"].max_condition_number
                                         if "decoupling" in self.extra else None),
        }
        qp = r.stats.get("qp")
        if qp is not None:
            out.update({f"qp_{k}": v for k, v in qp.items()})
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in out.items()}


def build_plant(gait, config: WalkConfig) -> RabbitModel:
    """The plant: the gait's model changed as ``config.plant`` says (masses and inertias times
    ``config.scale`` for the paper's mismatch)."""
    base: RabbitParams = gait.params
    return RabbitModel(config.plant.apply(base))


def build_controller(gait: Gait, plant: RabbitModel, spec: Controller) -> IOController:
    """The IO controller of ``spec``'s law and model for ``gait`` and ``plant``.

    The nominal model is the one the gait was optimized for (``gait.params``, nominal RABBIT for the
    shipped gaits); :class:`~rabbit_hzd.controllers.PlantModel` is the plant's parameters.  With a held
    correction, or an estimated model, the controller takes the held terms alpha, beta
    (``IOController(correction=True)``).  A CLF-QP's model and a user's law's outputs are this
    controller too (without the held terms).
    """
    io_law = isinstance(spec.law, IOLaw)
    held = io_law and (spec.correction is not None or isinstance(spec.model, EstimatedModel))
    kw: dict[str, Any] = dict(epsilon=spec.epsilon, a=spec.a, correction=held, v_offset=spec.v_offset and io_law,
                              loss_metric=spec.loss_metric)
    if isinstance(spec.model, PlantModel):
        return IOController.oracle(gait, plant, **kw)
    return IOController(gait, model_params=gait.params, **kw)


def gait_consistency(gait: Gait, tol: float = CONSISTENCY_TOL) -> list[str]:
    """The cheap consistency checks of a gait; returns one line per failed check (empty: ok).

    * periodicity: the impact map takes the gait's x- to its x+,
      ``max |Delta(x-) - x+| <= tol``;
    * virtual constraints at the ends: ``max |y|, |dy| <= tol`` at x+ and at x-
      (the Bezier coefficients agree with the orbit).

    ``python -m bezier_gaits check`` (the optimizer package) is the full, independent verification.
    """
    model = RabbitModel(gait.params)
    lines = []
    per = float(np.max(np.abs(model.impact(gait.x_minus) - gait.x_plus)))
    if not per <= tol:
        lines.append(f"periodicity |Delta(x-) - x+| = {per:.3g} > {tol:g}")
    ctl = IOController(gait, model_params=gait.params)
    for label, x in (("x+", gait.x_plus), ("x-", gait.x_minus)):
        e = ctl.evaluate(x)
        vc = float(max(np.max(np.abs(e["y"])), np.max(np.abs(e["dy"]))))
        if not vc <= tol:
            lines.append(f"virtual constraints at {label}: max |y|, |dy| = {vc:.3g} > {tol:g}")
    return lines


def _same_loop(own: Controller, spec: Controller) -> str:
    """Why ``spec`` cannot run on a loop built for ``own`` ('' when it can: only the limit, or the held
    terms' source, differ)."""
    if (type(spec.law), type(spec.model)) != (type(own.law), type(own.model)):
        return "another law or model"
    if spec.is_qp and (spec.correction is None) != (own.correction is None):
        return "a CLF-QP with and one without a learned model"
    if isinstance(spec.law, IOLaw) and spec.correction is not None and own.correction is None \
            and not isinstance(own.model, EstimatedModel):
        return "held terms on a loop built without them"
    if spec.is_qp and spec.clf != own.clf:
        return "other CLF-QP settings"
    if spec.is_user and spec.law != own.law:
        return "another user's law"
    if (spec.epsilon, spec.a, spec.v_offset) != (own.epsilon, own.a, own.v_offset):
        return "another psi_a or v_offset"
    return ""


def _user_hold(fn: Callable, name: str) -> Callable[[float, np.ndarray], np.ndarray]:
    """A user's plain-callable law as a hold: its torque checked (4 finite numbers) at every sample."""
    from .kinematics import NU

    def hold(t: float, x: np.ndarray) -> np.ndarray:
        u = np.asarray(fn(t, x), dtype=float)
        if u.shape != (NU,) or not np.all(np.isfinite(u)):
            raise ValueError(f"controller {name}: u = c(t, x) must return {NU} finite torques [N m], got "
                             f"{np.array2string(u, precision=4)} at t = {t:.6f} s")
        return u
    return hold


@dataclass(frozen=True)
class ClosedLoop:
    """The plant, controller and simulator of a :class:`WalkConfig`, built once for many runs."""

    gait: Gait
    """The orbit the controller tracks."""
    config: WalkConfig
    """The experiment (its controller made concrete: a policy loaded, :func:`rabbit_hzd.controllers.resolve`)."""
    plant: RabbitModel
    """The simulated robot (the gait's model changed as ``config.plant`` says)."""
    controller: IOController
    """The IO controller on its model (nominal or the plant's); for a user's law, the nominal one that
    measures the tracking error of the gait's outputs."""
    simulator: Simulator
    """The compiled hybrid simulator of plant + controller."""
    decoupling: DecouplingReport
    """The controller's decoupling report along the gait (L_gL_f y's condition numbers)."""
    qp: ClfQp | None = None
    """The CLF-QP on ``controller``'s model terms (law 'clf-qp'; None for the IO law)."""
    user: tuple | None = None
    """A user's plain-callable law and its control period (None otherwise)."""

    def run_kwargs(self, spec: Controller | None = None) -> dict:
        """The keywords of :meth:`Simulator.run` for ``spec`` (default ``config.controller``; a
        controller of the same law and model, e.g. with another torque limit): the torque limit and,
        for a held correction, an estimated model, the CLF-QP or a user's callable, the hold and its
        period. A CLF-QP's hold is a new :class:`~rabbit_hzd.clf_qp.ClfQpSampler` (its ``stats`` count
        that run's solves); an estimated model's a fresh estimator."""
        own = self.config.controller
        spec = own if spec is None else as_controller(spec)
        why = _same_loop(own, spec)
        if why:
            raise ValueError(f"ClosedLoop.run_kwargs: this loop runs {own.name!r}, not {spec.name!r} ({why}: "
                             "build a loop for it)")
        limit = spec.torque_limit
        corr = spec.correction
        if corr is not None and not isinstance(corr, _HeldCorrection):
            raise ValueError(f"ClosedLoop.run_kwargs: {spec} names a policy: resolve it first "
                             "(rabbit_hzd.controllers.resolve)")
        if corr is not None and corr.hold is None:
            raise ValueError("this correction is supplied period by period by its caller (HeldCorrection.hold "
                             "is None): step ClosedLoop.start(...) instead of running it")
        if isinstance(spec.model, EstimatedModel) and spec.is_qp:  # the CLF-QP on the estimate, fitted to its torques
            assert spec.clf is not None
            qp_hold = self.adaptive_qp(limit, spec.model.settings, inner=None if corr is None else corr.hold)
            return {"torque_limit": limit, "hold": qp_hold, "control_period": spec.clf.period}
        if isinstance(spec.model, EstimatedModel):  # a fresh estimator per run, on the nominal model's terms
            from .adaptive import adaptive_hold

            settings = spec.model.settings
            hold = adaptive_hold(self.nominal, settings.period, limit, settings,
                                 inner=None if corr is None else corr.hold)
            return {"torque_limit": limit, "hold": hold, "control_period": settings.period}
        if spec.is_user:
            if self.user is None:  # a FeedbackLaw: evaluated inside the compiled loop
                return {"torque_limit": limit, **({} if corr is None else
                                                  {"hold": corr.hold, "control_period": corr.period})}
            fn, period = self.user
            user = _user_hold(fn, spec.name)
            if corr is None:
                return {"torque_limit": limit, "hold": user, "control_period": period}
            held = corr.hold  # both sampled at the correction's period: [alpha, beta, u_user]

            def both(t, x):
                return np.concatenate([np.asarray(held(t, x), float), user(t, x)])
            return {"torque_limit": limit, "hold": both, "control_period": corr.period}
        if spec.is_qp and not isinstance(self.simulator.law, ClfQpLaw):  # the QP sampled from Python
            assert self.qp is not None and spec.clf is not None
            return {"torque_limit": limit, "hold": self.qp.sampler(limit, self.friction),
                    "control_period": spec.clf.period}
        out: dict = {"torque_limit": limit}
        if corr is not None:  # the IO law's held terms, or the compiled QP's learned model
            out.update(hold=corr.hold, control_period=corr.period)
        return out

    @property
    def friction(self) -> float:
        """The friction coefficient of the QP's contact rows: the compiled sampler's, ``FailureLimits.mu`` or the
        plant's."""
        from .stance_field import LIMIT_INDEX

        return float(self.simulator._lim[LIMIT_INDEX["mu"]])

    def adaptive_qp(self, torque_limit, settings, inner=None):
        """A fresh :class:`~rabbit_hzd.adaptive_qp.AdaptiveQp` on this loop's CLF-QP (the hold of the CLF-QP on an
        estimated model; ``inner``: a correction composed inside it), with the loop's friction: the one assembly
        that walks, the environment and :func:`rl.quality.rollout` use."""
        from .adaptive_qp import AdaptiveQp

        if self.qp is None:
            raise ValueError("ClosedLoop.adaptive_qp: this loop runs no CLF-QP (law 'clf-qp...')")
        return AdaptiveQp(self.qp, torque_limit, self.friction, settings, inner=inner)

    def run(self, x0=None, steps: int | None = None, **kwargs) -> SimulationResult:
        """Simulate from ``x0`` (default x+) for ``steps`` (default ``config.steps``) steps.

        The controller's torque limit and held correction (or CLF-QP) are applied; other
        keywords go to :meth:`Simulator.run` (e.g. ``record=False``) and override them. A
        CLF-QP run's counts are in ``result.stats["qp"]``.
        """
        x0 = self.gait.x_plus if x0 is None else x0
        steps = self.config.steps if steps is None else steps
        if self.config.engine == "mujoco":
            return self._run_mujoco(x0, steps, **kwargs)
        kw = {"record_every": self.config.record_every, **self.run_kwargs(), **kwargs}
        res = self.simulator.run(x0, max_steps=steps, **kw)
        if isinstance(kw.get("hold"), ClfQpSampler):
            res.stats["qp"] = kw["hold"].stats
        return res

    @cached_property
    def mujoco_plant(self) -> MujocoPlant:
        """The plant as a MuJoCo model (its parameters, its actuator lag, ``config.contact``)."""
        return MujocoPlant(self.plant.params, self.config.plant.actuator_lag, self.config.contact)

    @cached_property
    def _mujoco_law(self) -> MujocoLoop:
        """The law run on MuJoCo (the loop's, or a held torque for the compiled CLF-QP, sampled from Python
        there) made ready for the MuJoCo loop, once per loop."""
        law = self.simulator.law
        if isinstance(law, ClfQpLaw):  # its model held from Python too (a policy's, an estimator's): see _run_mujoco
            law = HeldTorque()
        return MujocoLoop(law)

    def _run_mujoco(self, x0, steps: int, **kwargs) -> SimulationResult:
        """:meth:`run` on the MuJoCo engine: the same law and held inputs, sampled every
        ``config.sensing.control_period`` (:func:`rabbit_hzd.mujoco_sim.run_mujoco`). Keywords: those of
        :meth:`run_kwargs` (``torque_limit``, ``hold``, ``control_period``: they override the controller's) and
        ``record_every``."""
        unknown = set(kwargs) - {"record_every", "torque_limit", "hold", "control_period", "record"}
        if unknown:
            raise ValueError(f"ClosedLoop.run on MuJoCo takes record, record_every, torque_limit, hold and "
                             f"control_period, not {', '.join(sorted(unknown))}")
        if kwargs.pop("record", True) is False:  # the first and last samples only
            kwargs["record_every"] = 10 ** 9
        spec = self.config.controller
        loop = self._mujoco_law
        kw = {**self.run_kwargs(), **{k: v for k, v in kwargs.items() if k != "record_every"}}
        if isinstance(self.simulator.law, ClfQpLaw):  # the compiled sampler is the rigid loop's: sample from Python
            assert self.qp is not None and spec.clf is not None
            mu = self.mujoco_plant.contact.friction(self.plant.params)
            corr = kw.get("hold") if self.simulator.law.correction else None  # a policy as the QP's model
            from .adaptive_qp import AdaptiveQp

            if isinstance(corr, AdaptiveQp):  # its regression's QP solves with MuJoCo's contact friction
                corr.mu = float(mu)
            kw = {"torque_limit": kw.get("torque_limit"),
                  "hold": self.qp.sampler(kw.get("torque_limit"), mu, correction=corr,
                                          correction_period=kw.get("control_period") if corr else None),
                  "control_period": spec.clf.period}
        return run_mujoco(self.mujoco_plant, loop.law, x0, max_steps=steps, torque_limit=kw.get("torque_limit"),
                          hold=kw.get("hold"), hold_period=kw.get("control_period"), sensing=self.config.sensing,
                          record_every=kwargs.get("record_every", self.config.record_every), loop=loop)

    def start(self, x0=None, **kwargs) -> Stepper:
        """A :class:`~rabbit_hzd.simulator.Stepper` of this loop at ``x0`` (default x+) with the
        controller's torque limit; keywords go to :meth:`Simulator.start` and override it (e.g.
        ``record=False``, ``step_timeout``). For a loop whose correction its caller supplies."""
        x0 = self.gait.x_plus if x0 is None else x0
        kw = {"torque_limit": self.config.controller.torque_limit, "record_every": self.config.record_every,
              **kwargs}
        return self.simulator.start(x0, **kw)

    @cached_property
    def nominal(self) -> IOController:
        """The IO controller on the gait's (nominal) model, without a correction (same psi_a)."""
        spec = self.config.controller
        if self.controller.model_params is self.gait.params and not self.controller.correction \
                and not self.controller.v_offset:
            return self.controller
        return IOController(self.gait, model_params=self.gait.params, epsilon=spec.epsilon, a=spec.a)

    @cached_property
    def oracle(self) -> IOController:
        """The IO controller on the plant's rigid-body parameters (it knows every mismatch but an
        actuator lag), without a correction (same psi_a)."""
        spec = self.config.controller
        if spec.uses_plant_model and isinstance(spec.law, IOLaw) and spec.correction is None:
            return self.controller
        return IOController.oracle(self.gait, self.plant, epsilon=spec.epsilon, a=spec.a)

    @property
    def has_exact_correction(self) -> bool:
        """True unless the plant has an actuator lag (which alpha(x) v + beta(x) cannot undo)."""
        return self.config.plant.has_exact_correction

    def exact_correction(self, x) -> tuple[np.ndarray, np.ndarray]:
        """The correction (alpha* (4 x 4) [N m s^2/rad], beta* (4) [N m]) at ``x`` that makes the
        nominal IO controller exact on this plant: :func:`~rabbit_hzd.controller.exact_correction`
        for the paper's uniform scale, :func:`~rabbit_hzd.controller.exact_correction_of_plant`
        (u_IO on the plant's model minus u_IO on the nominal one) otherwise.

        Raises ``ValueError`` for a plant with an actuator lag (no such correction exists).
        """
        plant = self.config.plant
        if not plant.has_exact_correction:
            raise ValueError(f"the plant's actuator lag ({plant.actuator_lag:g} s) has no exact correction "
                             "alpha(x) v + beta(x): it would need the motors' torques, which are not in the state")
        if plant.is_uniform:
            return exact_correction(self.nominal, x, plant.scale)
        return exact_correction_of_plant(self.nominal, self.oracle, x)

    def report(self, result: SimulationResult, **changes) -> WalkReport:
        """The :class:`WalkReport` of a run of this loop (``changes`` replace config fields)."""
        from dataclasses import replace

        cfg = replace(self.config, **changes) if changes else self.config
        return make_report(cfg, result, self.controller, plant=self.plant, decoupling=self.decoupling)


def build_closed_loop(gait: Gait, config: WalkConfig, *, policies: dict | None = None) -> ClosedLoop:
    """Assemble the :class:`ClosedLoop` of an experiment (plant, controller, simulator).

    The controller is made concrete first (:func:`rabbit_hzd.controllers.resolve`: a policy loaded,
    ``policies`` caching the loaded ones); a user's law is built by its factory on the gait and the
    nominal parameters.

    Raises ``SingularDecouplingError`` when L_gL_f y is ill-conditioned along the gait.
    """
    from .controllers import resolve

    spec, _ = resolve(config.controller, policies=policies)
    if spec is not config.controller:
        config = replace(config, controller=spec)
    plant = build_plant(gait, config)
    ctl = build_controller(gait, plant, spec)
    decoupling = ctl.decoupling_report()
    qp = None
    user = None
    law: FeedbackLaw = ctl
    if isinstance(spec.law, QpLaw):
        qp = ClfQp(ctl, spec.law.settings)
        held = spec.correction is not None or isinstance(spec.model, EstimatedModel)  # the QP's model, held
        law = ClfQpLaw(qp, correction=held) if qp.settings.compiled else HeldTorque()
    elif isinstance(spec.law, UserLaw):
        made = spec.law.build(gait, gait.params)
        if isinstance(made, tuple):
            user, law = made, HeldTorque()
        else:
            law = made
        if spec.correction is not None:  # u = u_user + alpha v + beta, v the nominal IO controller's
            from .controller import CorrectedLaw

            law = CorrectedLaw(law, ctl)
    kw: dict[str, Any] = {"dt": config.dt, "method": config.method, "rtol": config.rtol, "atol": config.atol,
                          "actuator_lag": config.plant.actuator_lag}
    sim = Simulator(plant, law, **kw)
    if isinstance(law, ClfQpLaw) and not sim.loop.compiled:  # no compiler: sample the QP from Python
        if law.correction:
            raise ValueError("the RL-enhanced CLF-QP and the CLF-QP on an estimated model run in the compiled loop "
                             "only, and there is no C compiler here")
        sim = Simulator(plant, HeldTorque(), **kw)
    return ClosedLoop(gait=gait, config=config, plant=plant, controller=ctl, simulator=sim,
                      decoupling=decoupling, qp=qp, user=user)


def walk(gait: Gait, config: WalkConfig | None = None, x0=None, check: bool = True) -> WalkReport:
    """Walk ``gait`` under ``config.controller`` on a scaled, saturated plant.

    Parameters
    ----------
    gait : rabbit_hzd.gait.Gait
        The periodic orbit to track.
    config : WalkConfig
        The experiment (plant scale, controller specification, steps, integrator).
    x0 : array_like, optional
        Initial state (default: the gait's post-impact state x+).
    check : bool
        Refuse a gait that fails :func:`gait_consistency` (raises
        :class:`GaitInconsistentError` naming the failed checks).
    """
    if check:
        failed = gait_consistency(gait)
        if failed:
            raise GaitInconsistentError(f"gait {getattr(gait, 'name', '?')!r} fails its consistency "
                                        "checks: " + "; ".join(failed) + " (check=False / --no-check "
                                        "to simulate it anyway)")
    loop = build_closed_loop(gait, config or WalkConfig())
    return loop.report(loop.run(x0))


def make_report(config: WalkConfig, result: SimulationResult, controller: IOController,
                **extra) -> WalkReport:
    """The :class:`WalkReport` of a run: ||y|| at every sample and its maximum per step."""
    res = result
    ynorm = controller.tracking_error(res.x_local) if len(res.t) else np.zeros(0)
    n_phase = int(res.phase.max()) + 1 if len(res.phase) else 0
    per_step = np.array([ynorm[res.phase == k].max() for k in range(n_phase)])
    return WalkReport(config=config, result=res, y_norm=ynorm, per_step_max_error=per_step,
                      extra={"controller": controller, **extra})
