"""Closed-loop walking experiments: a gait, a controller, a plant, a report.

:func:`walk` is what the CLI, the demo, the baseline-experiment script and the
notebooks share: it builds the (original or oracle) IO controller for a gait,
simulates a possibly mismatched and saturated plant, and measures the tracking
error ||y|| per step.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .closed_loop import METHODS
from .controller import IOController, check_psi_parameters
from .gait import Gait
from .model import RabbitModel
from .params import RabbitParams
from .simulator import SimulationResult, Simulator

__all__ = ["WalkConfig", "WalkReport", "walk", "build_plant", "build_controller", "CONTROLLERS",
           "gait_consistency", "GaitInconsistentError", "CONSISTENCY_TOL", "closed_loop",
           "make_report"]

CONSISTENCY_TOL = 1e-6
"""Tolerance of :func:`gait_consistency` (the optimizer's residuals are about 1e-13)."""


class GaitInconsistentError(ValueError):
    """A gait fails the cheap consistency checks run before simulating it."""

CONTROLLERS = ("io", "oracle", "rl")
"""Controller names: the original IO controller (nominal model), the oracle (plant model), and
the RL-enhanced controller u_IO + alpha(x) v + beta(x) (nominal model; the learned terms come
from a ``hold`` callable, e.g. ``rl.load_policy(name).hold``)."""


@dataclass(frozen=True)
class WalkConfig:
    """One closed-loop walking experiment."""

    scale: float = 1.0
    """Plant mass/inertia scale relative to the gait's model (the controller keeps the gait's model)."""
    torque_limit: float | None = None
    """Symmetric torque saturation [N m]; None for none."""
    steps: int = 20
    """Number of steps to walk at most."""
    epsilon: float = 0.1
    """psi_a convergence parameter [s]."""
    a: float = 0.9
    """psi_a exponent."""
    controller: str = "io"
    """'io' (original IO controller on the nominal model), 'oracle' (plant's true model) or 'rl'."""
    control_period: float = 0.01
    """Period of the learned terms' zero-order hold for controller 'rl' [s]."""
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

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"WalkConfig.controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"WalkConfig.scale must be positive, got {self.scale!r}")
        if self.torque_limit is not None and not (np.isfinite(self.torque_limit) and self.torque_limit > 0):
            raise ValueError(f"WalkConfig.torque_limit must be positive or None, got {self.torque_limit!r}")
        if int(self.steps) != self.steps or self.steps < 1:
            raise ValueError(f"WalkConfig.steps must be a positive integer, got {self.steps!r}")
        check_psi_parameters(self.epsilon, self.a, "WalkConfig.")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"WalkConfig.dt must be positive (seconds), got {self.dt!r}")
        if self.method not in METHODS:
            raise ValueError(f"WalkConfig.method must be one of {METHODS}, got {self.method!r}")
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0 < v < 1):
                raise ValueError(f"WalkConfig.{name} must lie in (0, 1), got {v!r}")
        if self.method == "rk4" and self.dt > self.epsilon / 4:
            raise ValueError(f"WalkConfig.dt = {self.dt:g} s is too coarse for WalkConfig.epsilon = "
                             f"{self.epsilon:g} s (psi_a acts on the time scale epsilon): use "
                             f"WalkConfig.dt <= epsilon/4 = {self.epsilon / 4:g} s")
        if not (np.isfinite(self.control_period) and self.control_period > 0):
            raise ValueError(f"WalkConfig.control_period must be positive (seconds), got "
                             f"{self.control_period!r}")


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
            "scale": c.scale, "torque_limit": c.torque_limit, "controller": c.controller,
            "epsilon": c.epsilon, "a": c.a, "steps_requested": c.steps, "dt": c.dt,
            "method": c.method, "rtol": c.rtol if c.method != "rk4" else None,
            "max_decoupling_condition": (self.extra["decoupling"].max_condition_number
                                         if "decoupling" in self.extra else None),
        }
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in out.items()}


def build_plant(gait, config: WalkConfig) -> RabbitModel:
    """The plant: the gait's model with masses and inertias times ``config.scale``."""
    base: RabbitParams = gait.params
    return RabbitModel(base.scaled(config.scale) if config.scale != 1.0 else base)


def build_controller(gait: Gait, plant: RabbitModel, config: WalkConfig) -> IOController:
    """The IO controller of ``config.controller`` for ``gait`` and ``plant``.

    The original controller uses the model the gait was optimized for
    (``gait.params``, nominal RABBIT for the shipped gaits); the oracle uses the
    plant's parameters.
    """
    model_params = plant.params if config.controller == "oracle" else gait.params
    return IOController(gait, model_params=model_params, epsilon=config.epsilon, a=config.a,
                        correction=config.controller == "rl")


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


def walk(gait: Gait, config: WalkConfig | None = None, x0=None, hold=None,
         check: bool = True) -> WalkReport:
    """Walk ``gait`` under the IO, oracle or RL-enhanced controller on a scaled, saturated plant.

    Parameters
    ----------
    gait : rabbit_hzd.gait.Gait
        The periodic orbit to track.
    config : WalkConfig
        The experiment (plant scale, saturation, controller, steps, epsilon).
    x0 : array_like, optional
        Initial state (default: the gait's post-impact state x+).
    hold : callable (t, x) -> [vec(alpha), beta], optional
        The learned terms, sampled every ``config.control_period`` (required with
        controller 'rl', refused otherwise).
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
    config = config or WalkConfig()
    if (config.controller == "rl") != (hold is not None):
        raise ValueError("controller 'rl' needs hold= (the learned terms, e.g. rl.load_policy(name).hold)"
                         if hold is None else f"hold= is only used with controller 'rl', not "
                         f"{config.controller!r}")
    plant, ctl, sim, decoupling = closed_loop(gait, config)
    x0 = gait.x_plus if x0 is None else x0
    res = sim.run(x0, max_steps=config.steps, torque_limit=config.torque_limit,
                  record_every=config.record_every, hold=hold,
                  control_period=config.control_period if hold is not None else None)
    return make_report(config, res, ctl, plant=plant, decoupling=decoupling)


def closed_loop(gait: Gait, config: WalkConfig):
    """The plant, controller and simulator of an experiment (built once, reusable for many runs).

    Returns ``(plant, controller, simulator, decoupling report)``; raises
    ``SingularDecouplingError`` when L_gL_f y is ill-conditioned along the gait.
    """
    plant = build_plant(gait, config)
    ctl = build_controller(gait, plant, config)
    decoupling = ctl.decoupling_report()
    sim = Simulator(plant, ctl, dt=config.dt, method=config.method, rtol=config.rtol, atol=config.atol)
    return plant, ctl, sim, decoupling


def make_report(config: WalkConfig, result: SimulationResult, controller: IOController,
                **extra) -> WalkReport:
    """The :class:`WalkReport` of a run: ||y|| at every sample and its maximum per step."""
    res = result
    ynorm = controller.tracking_error(res.x_local) if len(res.t) else np.zeros(0)
    n_phase = int(res.phase.max()) + 1 if len(res.phase) else 0
    per_step = np.array([ynorm[res.phase == k].max() for k in range(n_phase)])
    return WalkReport(config=config, result=res, y_norm=ynorm, per_step_max_error=per_step,
                      extra={"controller": controller, **extra})
