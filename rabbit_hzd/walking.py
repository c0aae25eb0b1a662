"""Closed-loop walking experiments: a gait, a controller specification, a plant, a report.

What runs on the plant is a :class:`ControllerSpec`: a feedback law (``law``: the IO
linearizing controller, or the torque-bounded CLF-QP of :mod:`rabbit_hzd.clf_qp` on the same
outputs and model terms) on the nominal model (``'io'``, the gait's) or on the plant's own
(``'oracle'``), its psi_a parameters, the torque limit, and, for the IO law, optionally a
:class:`HeldCorrection`, learned terms alpha(x), beta(x) added as
u = u_IO + alpha(x) v + beta(x), sampled every ``period`` and held.  The core knows nothing of who
made a correction (:mod:`rl` makes its policies' into one).

:func:`build_closed_loop` assembles the plant, the controller and the simulator of a
:class:`WalkConfig` (a :class:`ClosedLoop`, reusable for many runs); :func:`walk` runs it from a
state and measures the tracking error ||y|| per step (a :class:`WalkReport`).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Callable

import numpy as np

from .adaptive import AdaptiveSettings
from .clf_qp import ClfQp, ClfQpLaw, ClfQpSampler, ClfQpSettings
from .controller import (DecouplingReport, IOController, check_psi_parameters, exact_correction,
                         exact_correction_of_plant)
from .feedback import HeldTorque
from .gait import Gait
from .model import RabbitModel
from .params import RabbitParams
from .plant import PlantSpec
from .simulator import SimulationResult, Simulator, Stepper
from .stance_field import METHODS

__all__ = ["CONTROLLERS", "LAWS", "CONTROLLER_NAMES", "named_controller", "HeldCorrection", "ControllerSpec", "WalkConfig", "WalkReport", "ClosedLoop",
           "walk", "build_plant", "build_controller", "build_closed_loop", "gait_consistency",
           "GaitInconsistentError", "CONSISTENCY_TOL", "make_report", "MAX_WALK_STEPS"]

CONSISTENCY_TOL = 1e-6
"""Tolerance of :func:`gait_consistency` (the optimizer's residuals are about 1e-13)."""


class GaitInconsistentError(ValueError):
    """A gait fails the cheap consistency checks run before simulating it."""


MAX_WALK_STEPS = 100_000
"""Most steps of one walk (a step lasts about 0.5 s: 100 000 are about 14 hours)."""

CONTROLLERS = ("io", "oracle")
"""Models of the IO controller: 'io' the nominal model (the gait's), 'oracle' the plant's own."""

LAWS = ("io", "clf-qp")
"""Feedback laws: 'io' input-output linearization with psi_a, 'clf-qp' the torque-bounded CLF-QP."""


@dataclass(frozen=True)
class HeldCorrection:
    """Learned terms of u = u_IO + alpha(x) v + beta(x), sampled every ``period`` and held.

    ``hold(t, x)`` returns ``[vec(alpha) (16, column-major), beta (4)]`` at the sampling instants
    (every ``period`` and at each impact); the simulator holds it in between (zero-order hold).
    """

    hold: Callable[[float, np.ndarray], np.ndarray] | None
    """(t [s], x (14)) -> [vec(alpha) (16), beta (4)] [N m per rad/s^2, N m]; None: the caller
    supplies the terms period by period (an environment stepping :meth:`ClosedLoop.start`)."""
    period: float
    """Sampling period of the hold [s]."""
    kind: str = "corrected"
    """The controller's name in reports (e.g. the name the applications give the RL-enhanced one)."""
    source: str = ""
    """Where the terms come from (e.g. a policy's name), for reports."""

    def __post_init__(self) -> None:
        if self.hold is not None and not callable(self.hold):
            raise ValueError(f"HeldCorrection.hold must be callable (t, x) -> [vec(alpha), beta] or None, got "
                             f"{type(self.hold).__name__}")
        if not (np.isfinite(self.period) and self.period > 0):
            raise ValueError(f"HeldCorrection.period must be positive (seconds), got {self.period!r}")
        if not self.kind or self.kind in CONTROLLERS + LAWS or self.kind.startswith("clf-qp"):
            raise ValueError(f"HeldCorrection.kind must name the corrected controller (not empty, not one "
                             f"of {CONTROLLERS + LAWS[1:]}), got {self.kind!r}")


@dataclass(frozen=True)
class ControllerSpec:
    """What runs on the plant: the IO controller, its model, psi_a, the torque limit, a correction."""

    model: str = "io"
    """'io' (the nominal model the gait was optimized for) or 'oracle' (the plant's own model)."""
    epsilon: float = 0.1
    """psi_a convergence parameter [s]."""
    a: float = 0.9
    """psi_a exponent."""
    torque_limit: float | None = None
    """Symmetric torque saturation at the plant [N m]; None for none."""
    correction: HeldCorrection | None = None
    """Learned terms added to the IO controller (None: the IO controller alone)."""
    law: str = "io"
    """The feedback law: 'io' (u_IO with psi_a) or 'clf-qp' (the CLF-QP, its torque bounds the limit)."""
    clf: ClfQpSettings = field(default_factory=ClfQpSettings)
    """Weights, rate, control period and solver of the CLF-QP (used with law 'clf-qp')."""
    v_offset: bool = False
    """With a correction: four more held inputs added to the virtual input (exploration in v,
    :class:`~rabbit_hzd.controller.IOController` ``v_offset``)."""
    loss_metric: str = "output"
    """Metric of the linearization loss the closed loop integrates: 'output' (the paper's
    ||v - ydd||^2) or 'torque' (:class:`~rabbit_hzd.controller.IOController` ``loss_metric``)."""
    adaptive: AdaptiveSettings | None = None
    """The adaptive IO controller instead (:mod:`rabbit_hzd.adaptive`: the mass scale estimated online,
    u = s_hat u_IO held every ``adaptive.period``); law 'io', model 'io'. With a ``correction`` (its hold
    and period the estimator's) the correction is the inner one, scaled with the estimate: u = s_hat
    (u_IO + alpha v + beta) (:class:`~rabbit_hzd.adaptive.AdaptiveMassScale` ``inner``)."""

    def __post_init__(self) -> None:
        if self.model not in CONTROLLERS:
            raise ValueError(f"ControllerSpec.model must be one of {CONTROLLERS}, got {self.model!r}")
        if self.law not in LAWS:
            raise ValueError(f"ControllerSpec.law must be one of {LAWS}, got {self.law!r}")
        if not isinstance(self.clf, ClfQpSettings):
            raise ValueError(f"ControllerSpec.clf must be a ClfQpSettings, got {type(self.clf).__name__}")
        if self.law == "clf-qp" and self.correction is not None and (self.model != "io" or self.v_offset
                                                                      or not self.clf.compiled):
            raise ValueError("ControllerSpec.correction with law 'clf-qp' (the RL-enhanced CLF-QP: the correction "
                             "read as the QP's model) needs model 'io', no v_offset and the compiled solver")
        check_psi_parameters(self.epsilon, self.a, "ControllerSpec.")
        if self.torque_limit is not None and not (np.isfinite(self.torque_limit) and self.torque_limit > 0):
            raise ValueError(f"ControllerSpec.torque_limit must be positive or None, got {self.torque_limit!r}")
        if self.correction is not None and not isinstance(self.correction, HeldCorrection):
            raise ValueError(f"ControllerSpec.correction must be a HeldCorrection or None, got "
                             f"{type(self.correction).__name__}")
        if self.v_offset and self.correction is None:
            raise ValueError("ControllerSpec.v_offset needs a correction (the offset is a held input)")
        if self.adaptive is not None:
            if not isinstance(self.adaptive, AdaptiveSettings):
                raise ValueError(f"ControllerSpec.adaptive must be an AdaptiveSettings or None, got "
                                 f"{type(self.adaptive).__name__}")
            if self.law != "io" or self.model != "io" or self.v_offset:
                raise ValueError("ControllerSpec.adaptive is the IO controller on the nominal model with an estimated "
                                 "mass scale: law 'io', model 'io', no v_offset")
            if self.correction is not None and abs(self.correction.period - self.adaptive.period) > 1e-12:
                raise ValueError(f"ControllerSpec.adaptive with a correction: the correction is held at the estimator's "
                                 f"samples, so its period ({self.correction.period:g} s) must be adaptive.period "
                                 f"({self.adaptive.period:g} s)")
        from .controller import LOSS_METRICS

        if self.loss_metric not in LOSS_METRICS:
            raise ValueError(f"ControllerSpec.loss_metric must be one of {LOSS_METRICS}, got {self.loss_metric!r}")

    @property
    def name(self) -> str:
        """'io', 'oracle', 'clf-qp', 'clf-qp-oracle' (with '-contact' for the QP's contact rows),
        'adaptive-io', or the correction's kind."""
        if self.law == "clf-qp":
            return (("clf-qp" if self.model == "io" else "clf-qp-oracle") + ("-contact" if self.clf.contact else "")
                    + (f"+{self.correction.kind}" if self.correction is not None else ""))
        if self.adaptive is not None:
            kind = ("-inertial" + (f"-s{self.adaptive.initial_scale:g}" if self.adaptive.initial_scale != 1.0 else "")
                    if self.adaptive.parameters == "inertial" else ("-damping" if self.adaptive.damping else ""))
            return ("adaptive-io" + kind
                    + (f"+{self.correction.kind}" if self.correction is not None else ""))
        return self.correction.kind if self.correction is not None else self.model

    def run_kwargs(self) -> dict:
        """The keywords of :meth:`Simulator.run` this controller needs (torque limit, hold, period).

        For law 'clf-qp' the hold is the QP of a built controller: use
        :meth:`ClosedLoop.run_kwargs`.
        """
        if self.law == "clf-qp" or self.adaptive is not None:
            raise ValueError("a CLF-QP's or the adaptive controller's sampled terms need its built model terms: use "
                             "ClosedLoop.run_kwargs(spec) (build_closed_loop) instead of ControllerSpec.run_kwargs()")
        out: dict = {"torque_limit": self.torque_limit}
        if self.correction is not None:
            if self.correction.hold is None:
                raise ValueError("this correction is supplied period by period by its caller (HeldCorrection.hold "
                                 "is None): step ClosedLoop.start(...) instead of running it")
            out.update(hold=self.correction.hold, control_period=self.correction.period)
        return out


CONTROLLER_NAMES = ("io", "oracle", "clf-qp", "clf-qp-oracle", "adaptive-io", "clf-qp-contact", "clf-qp-oracle-contact",
                    "adaptive-io-damping", "adaptive-io-inertial", "adaptive-io-inertial-s2")
"""The core's controllers by name (:func:`named_controller`; the applications add ``rl:POLICY``)."""


def named_controller(name: str, *, epsilon: float | None = None, a: float = 0.9,
                     torque_limit: float | None = None, clf: ClfQpSettings | None = None) -> ControllerSpec:
    """The :class:`ControllerSpec` of a name of :data:`CONTROLLER_NAMES`.

    ``io``: the IO controller on the nominal model; ``oracle``: on the plant's; ``clf-qp`` and
    ``clf-qp-oracle``: the CLF-QP (settings ``clf``, default :class:`ClfQpSettings`) on the
    same; ``clf-qp-contact`` and ``clf-qp-oracle-contact``: the same with the QP's contact rows
    (``clf.contact`` set); ``adaptive-io``: the IO controller on the nominal model with the mass
    scale estimated online (:mod:`rabbit_hzd.adaptive`); ``adaptive-io-damping``: the same with the joint
    damping estimated online and compensated too; ``adaptive-io-inertial``: the nine inertial parameters and the
    damping estimated online, the IO controller of the estimated model; ``adaptive-io-inertial-s2``: the same
    started from a uniform scale of 2 (``AdaptiveSettings.initial_scale``: the geometric middle of a robot whose
    masses are known to a factor of 4, as issue 27's). ``epsilon`` defaults to 0.1 s.
    """
    if name not in CONTROLLER_NAMES:
        raise ValueError(f"controller {name!r}: use one of {', '.join(CONTROLLER_NAMES)}")
    if name.startswith("adaptive-io"):
        return ControllerSpec(epsilon=0.1 if epsilon is None else epsilon, a=a, torque_limit=torque_limit,
                              adaptive=AdaptiveSettings(damping=name != "adaptive-io",
                                                        parameters="inertial" if "-inertial" in name else "scale",
                                                        initial_scale=2.0 if name.endswith("-s2") else 1.0))
    law = "clf-qp" if name.startswith("clf-qp") else "io"
    model = "oracle" if "oracle" in name else "io"
    clf = clf or ClfQpSettings()
    if name.endswith("-contact"):
        from dataclasses import replace

        clf = replace(clf, contact=True)
    return ControllerSpec(model=model, law=law, epsilon=0.1 if epsilon is None else epsilon, a=a,
                          torque_limit=torque_limit, clf=clf)


@dataclass(frozen=True)
class WalkConfig:
    """One closed-loop walking experiment: a plant, a controller, a number of steps, an integrator."""

    scale: float = 1.0
    """Plant mass/inertia scale relative to the gait's model (the controller keeps the gait's model)."""
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    """What runs on the plant (:class:`ControllerSpec`)."""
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

    def __post_init__(self) -> None:
        if not isinstance(self.controller, ControllerSpec):
            raise ValueError(f"WalkConfig.controller must be a ControllerSpec, got {self.controller!r}")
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
        if self.method not in METHODS:
            raise ValueError(f"WalkConfig.method must be one of {METHODS}, got {self.method!r}")
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0 < v < 1):
                raise ValueError(f"WalkConfig.{name} must lie in (0, 1), got {v!r}")
        eps = self.controller.epsilon
        if self.method == "rk4" and self.dt > eps / 4:
            raise ValueError(f"WalkConfig.dt = {self.dt:g} s is too coarse for ControllerSpec.epsilon = "
                             f"{eps:g} s (psi_a acts on the time scale epsilon): use "
                             f"WalkConfig.dt <= epsilon/4 = {eps / 4:g} s")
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


def build_controller(gait: Gait, plant: RabbitModel, spec: ControllerSpec) -> IOController:
    """The IO controller of ``spec`` for ``gait`` and ``plant``.

    The original controller uses the model the gait was optimized for
    (``gait.params``, nominal RABBIT for the shipped gaits); the oracle uses the
    plant's parameters.  With a correction the controller takes the held terms
    alpha, beta (``IOController(correction=True)``).
    """
    kw = dict(epsilon=spec.epsilon, a=spec.a, correction=spec.correction is not None or spec.adaptive is not None,
              v_offset=spec.v_offset, loss_metric=spec.loss_metric)
    if spec.model == "oracle":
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


@dataclass(frozen=True)
class ClosedLoop:
    """The plant, controller and simulator of a :class:`WalkConfig`, built once for many runs."""

    gait: Gait
    """The orbit the controller tracks."""
    config: WalkConfig
    """The experiment."""
    plant: RabbitModel
    """The simulated robot (the gait's model changed as ``config.plant`` says)."""
    controller: IOController
    """The IO controller on its model (nominal or the plant's)."""
    simulator: Simulator
    """The compiled hybrid simulator of plant + controller."""
    decoupling: DecouplingReport
    """The controller's decoupling report along the gait (L_gL_f y's condition numbers)."""
    qp: ClfQp | None = None
    """The CLF-QP on ``controller``'s model terms (law 'clf-qp'; None for the IO law)."""

    def run_kwargs(self, spec: ControllerSpec | None = None) -> dict:
        """The keywords of :meth:`Simulator.run` for ``spec`` (default ``config.controller``; a
        spec of the same law and model, e.g. with another torque limit): the torque limit and,
        for a held correction or the CLF-QP, the hold and its period. A CLF-QP's hold is a new
        :class:`~rabbit_hzd.clf_qp.ClfQpSampler` (its ``stats`` count that run's solves)."""
        spec = self.config.controller if spec is None else spec
        own = self.config.controller
        if (spec.law, spec.model, spec.adaptive is None) != (own.law, own.model, own.adaptive is None):
            raise ValueError(f"ClosedLoop.run_kwargs: this loop runs {own.name!r}, not {spec.name!r}")
        if spec.law == "clf-qp" and (spec.correction is None) != (own.correction is None):
            raise ValueError(f"ClosedLoop.run_kwargs: this loop runs {own.name!r}, not {spec.name!r} (a CLF-QP with "
                             "and without a learned model are different loops)")
        if spec.adaptive is not None:  # a fresh estimator per run, on the nominal model's terms
            from .adaptive import adaptive_hold

            inner = None
            if spec.correction is not None:  # sampled with the estimate, at its instants
                if spec.correction.hold is None:
                    raise ValueError("this correction is supplied period by period by its caller (HeldCorrection.hold "
                                     "is None): step ClosedLoop.start(...) with AdaptiveMassScale.compose instead")
                inner = spec.correction.hold
            hold = adaptive_hold(self.nominal, spec.adaptive.period, spec.torque_limit, spec.adaptive, inner=inner)
            return {"torque_limit": spec.torque_limit, "hold": hold, "control_period": spec.adaptive.period}
        if spec.law != "clf-qp":
            return spec.run_kwargs()
        if spec.clf != own.clf:
            raise ValueError("ClosedLoop.run_kwargs: the CLF-QP settings differ from the loop's; build "
                             "a loop for them")
        if isinstance(self.simulator.law, ClfQpLaw):  # sampled inside the compiled integrator
            if spec.correction is not None:  # the learned model, held from Python
                if spec.correction.hold is None:
                    raise ValueError("this correction is supplied period by period by its caller (HeldCorrection.hold "
                                     "is None): step ClosedLoop.start(...) instead of running it")
                return {"torque_limit": spec.torque_limit, "hold": spec.correction.hold,
                        "control_period": spec.correction.period}
            return {"torque_limit": spec.torque_limit}
        from .stance_field import LIMIT_INDEX

        mu = float(self.simulator._lim[LIMIT_INDEX["mu"]])  # the compiled sampler's: FailureLimits.mu or the plant's
        return {"torque_limit": spec.torque_limit, "hold": self.qp.sampler(spec.torque_limit, mu),
                "control_period": spec.clf.period}

    def run(self, x0=None, steps: int | None = None, **kwargs) -> SimulationResult:
        """Simulate from ``x0`` (default x+) for ``steps`` (default ``config.steps``) steps.

        The controller's torque limit and held correction (or CLF-QP) are applied; other
        keywords go to :meth:`Simulator.run` (e.g. ``record=False``) and override them. A
        CLF-QP run's counts are in ``result.stats["qp"]``.
        """
        x0 = self.gait.x_plus if x0 is None else x0
        steps = self.config.steps if steps is None else steps
        kw = {"record_every": self.config.record_every, **self.run_kwargs(), **kwargs}
        res = self.simulator.run(x0, max_steps=steps, **kw)
        if isinstance(kw.get("hold"), ClfQpSampler):
            res.stats["qp"] = kw["hold"].stats
        return res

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
        if spec.model == "io" and spec.correction is None and spec.law == "io":
            return self.controller
        return IOController(self.gait, model_params=self.gait.params, epsilon=spec.epsilon, a=spec.a)

    @cached_property
    def oracle(self) -> IOController:
        """The IO controller on the plant's rigid-body parameters (it knows every mismatch but an
        actuator lag), without a correction (same psi_a)."""
        spec = self.config.controller
        if spec.model == "oracle" and spec.correction is None and spec.law == "io":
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

    def report(self, result: SimulationResult, **changes) -> "WalkReport":
        """The :class:`WalkReport` of a run of this loop (``changes`` replace config fields)."""
        from dataclasses import replace

        cfg = replace(self.config, **changes) if changes else self.config
        return make_report(cfg, result, self.controller, plant=self.plant, decoupling=self.decoupling)


def build_closed_loop(gait: Gait, config: WalkConfig) -> ClosedLoop:
    """Assemble the :class:`ClosedLoop` of an experiment (plant, controller, simulator).

    Raises ``SingularDecouplingError`` when L_gL_f y is ill-conditioned along the gait.
    """
    plant = build_plant(gait, config)
    spec = config.controller
    if spec.law == "clf-qp" and spec.correction is not None:  # the QP's model is the uncorrected controller's
        from dataclasses import replace

        ctl = build_controller(gait, plant, replace(spec, correction=None))
    else:
        ctl = build_controller(gait, plant, spec)
    decoupling = ctl.decoupling_report()
    qp = None
    law = ctl
    if config.controller.law == "clf-qp":
        qp = ClfQp(ctl, config.controller.clf)
        law = ClfQpLaw(qp, correction=spec.correction is not None) if qp.settings.compiled else HeldTorque()
    kw = {"dt": config.dt, "method": config.method, "rtol": config.rtol, "atol": config.atol,
          "actuator_lag": config.plant.actuator_lag}
    sim = Simulator(plant, law, **kw)
    if isinstance(law, ClfQpLaw) and not sim.loop.compiled:  # no compiler: sample the QP from Python
        if law.correction:
            raise ValueError("the RL-enhanced CLF-QP runs in the compiled loop only, and there is no C compiler here")
        sim = Simulator(plant, HeldTorque(), **kw)
    return ClosedLoop(gait=gait, config=config, plant=plant, controller=ctl, simulator=sim,
                      decoupling=decoupling, qp=qp)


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
