"""`RabbitModel`: RABBIT's dynamics as compiled, named CasADi functions with a numpy API."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .compiled import FastFunction, cse_function, shared_build, source_digest
from .dynamics import SymbolicRabbit, angular_momentum_about, derive, impact_expressions, input_matrix, runtime_model
from .kinematics import NQ, NU, NX
from .params import RabbitParams

__all__ = ["RabbitModel", "ImpactResult", "check_vector", "model_functions", "MODEL_LIBRARY"]


def check_vector(value, n: int, name: str) -> np.ndarray:
    """Return ``value`` as a finite float64 vector of length ``n`` or raise ``ValueError``.

    The message names the argument, the expected length and what was found.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array of length {n}: {exc}") from None
    if arr.ndim != 1 or arr.shape[0] != n:
        raise ValueError(f"{name} must have shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise ValueError(f"{name} contains non-finite values at indices {bad}: refusing to evaluate")
    return arr


@dataclass(frozen=True)
class ImpactResult:
    """Outcome of the rigid impact map at swing-foot touchdown."""

    x_plus: np.ndarray
    """Post-impact state, legs relabelled and x re-centred at the new stance foot (14)."""
    impulse: np.ndarray
    """Impulse F on the touching foot, world (x, y) [N s]."""
    trailing_foot_velocity: np.ndarray
    """Velocity of the old stance foot right after impact (x, y) [m/s]."""
    admissible: bool
    """Vertical impulse > 0, impulse in the friction cone, and the trailing foot lifts off."""
    reasons: tuple[str, ...]
    """Why the impact is not admissible (empty when admissible)."""


def model_functions() -> list[ca.Function]:
    """The model's named SX functions in the run-time form (what gets compiled): each takes the
    body vector ``body`` (:meth:`RabbitParams.body_vector`) as its last input."""
    s = runtime_model()
    x, q, dq, u, b = s.x, s.q, s.dq, s.u, s.body
    imp = impact_expressions(s)
    point = ca.SX.sym("point", 2)

    def fn(name, inputs, outputs, in_names, out_names):
        return cse_function(name, [*inputs, b], outputs, [*in_names, "body"], out_names)

    return [
        fn("D", [q], [s.D], ["q"], ["D"]),
        fn("C", [q, dq], [s.C], ["q", "dq"], ["C"]),
        fn("G", [q], [s.G], ["q"], ["G"]),
        fn("J_stance", [q], [s.J_stance], ["q"], ["J"]),
        fn("dJdq_stance", [q, dq], [s.dJdq_stance], ["q", "dq"], ["dJdq"]),
        fn("J_swing", [q], [s.J_swing], ["q"], ["J"]),
        fn("dJdq_swing", [q, dq], [s.dJdq_swing], ["q", "dq"], ["dJdq"]),
        fn("feet", [q], [s.stance_foot, s.swing_foot], ["q"], ["stance", "swing"]),
        fn("swing_velocity", [x], [s.swing_velocity], ["x"], ["v"]),
        fn("energy", [x], [s.kinetic, s.potential], ["x"], ["kinetic", "potential"]),
        fn("control_affine", [x], [s.ddq_drift, s.ddq_gain, s.lam0, s.lam1],
           ["x"], ["ddq_drift", "ddq_gain", "lam0", "lam1"]),
        fn("forward_dynamics", [x, u],
           [s.ddq_drift + ca.mtimes(s.ddq_gain, u), s.lam0 + ca.mtimes(s.lam1, u)],
           ["x", "u"], ["ddq", "lam"]),
        fn("impact", [x], [imp["x_plus"], imp["impulse"], imp["trailing_velocity"]],
           ["x_minus"], ["x_plus", "impulse", "trailing_velocity"]),
        fn("points", [q], [s.points], ["q"], ["points"]),
        fn("com", [q], [s.com], ["q"], ["com"]),
        fn("angular_momentum", [x, point], [angular_momentum_about(s, point)],
           ["x", "point"], ["H"]),
    ]


MODEL_LIBRARY = "model-v2"
"""Label of the compiled model library's structure (one library for every :class:`RabbitParams`)."""


class RabbitModel:
    """RABBIT's floating-base model: compiled D, C, G, B, J, dJ*dq, impact, energy.

    The functions are derived symbolically once per process (CasADi SX) in the run-time form:
    the parameters are an input (the body vector, :meth:`RabbitParams.body_vector`), not
    constants.  They are generated to C and compiled once into a per-user cache; every model
    shares that library, so a new set of parameters costs nothing but its vector.  All methods
    take and return numpy arrays in the model card's order: q = [x, y, q1, q2, q3, q4, q5],
    x = [q, dq].

    Parameters
    ----------
    params : RabbitParams, optional
        Model parameters (nominal RABBIT by default).

    Examples
    --------
    >>> model = RabbitModel(RabbitParams().scaled(1.5))   # doctest: +SKIP
    >>> ddq, lam = model.forward_dynamics(x, u)           # doctest: +SKIP
    """

    def __init__(self, params: RabbitParams | None = None) -> None:
        if params is None:
            params = RabbitParams()
        if not isinstance(params, RabbitParams):
            raise ValueError(f"params must be a RabbitParams, got {type(params).__name__}")
        self.params = params
        self.body = params.body_vector()
        """The body vector of ``params`` (:data:`~rabbit_hzd.params.BODY_FIELDS`), the run-time input."""
        self._fast: dict[str, FastFunction] = {}

    def __repr__(self) -> str:
        return f"RabbitModel(params={self.params!r})"

    # ------------------------------------------------------------------ build
    @cached_property
    def symbolic(self) -> SymbolicRabbit:
        """The symbolic model with this model's parameters as constants (derived on first use;
        e.g. for an NLP over one model). The compiled functions use the run-time form instead."""
        return derive(self.params)

    def casadi_functions(self) -> list[ca.Function]:
        """The model's named SX functions in the run-time form (what gets compiled)."""
        return model_functions()

    @property
    def cache_key(self) -> str:
        """Label of the compiled library (the same for every parameter set)."""
        return source_digest("rabbit_model", MODEL_LIBRARY)

    @property
    def _compiled(self) -> tuple[dict[str, ca.Function], object]:
        return shared_build("rabbit_model", MODEL_LIBRARY, model_functions)

    @property
    def functions(self) -> dict[str, ca.Function]:
        """Compiled (or SX fallback) CasADi functions by name, with named ports (the last input
        of each is ``body``)."""
        return self._compiled[0]

    @property
    def library(self):
        """Path of the compiled shared library, or None when using the SX fallback."""
        return self._compiled[1]

    def fast(self, name: str) -> FastFunction:
        """Buffer-bound evaluator of the compiled function ``name``, this model's body vector bound."""
        f = self._fast.get(name)
        if f is None:
            f = self._fast[name] = FastFunction(self.functions[name], fixed={"body": self.body})
        return f

    # --------------------------------------------------------------- numerics
    @property
    def B(self) -> np.ndarray:
        """Actuation matrix (7x4): rows x, y, q1..q4, q5."""
        return np.array(input_matrix())

    def D(self, q) -> np.ndarray:
        """Inertia matrix D(q) (7x7) [kg, kg m, kg m^2]."""
        return self.fast("D")(check_vector(q, NQ, "q"))

    def C(self, q, dq) -> np.ndarray:
        """Coriolis matrix C(q, dq) (7x7) in Christoffel form (dD/dt - 2C skew-symmetric).

        Public API for analysis: the dynamics themselves use the cheaper vector C(q, dq) dq,
        which the tests check against this matrix.
        """
        return self.fast("C")(check_vector(q, NQ, "q"), check_vector(dq, NQ, "dq"))

    def G(self, q) -> np.ndarray:
        """Gravity vector G(q) = dV/dq (7)."""
        return self.fast("G")(check_vector(q, NQ, "q"))

    def J_stance(self, q) -> np.ndarray:
        """Jacobian of the stance-foot position (2x7)."""
        return self.fast("J_stance")(check_vector(q, NQ, "q"))

    def dJdq_stance(self, q, dq) -> np.ndarray:
        """dJ_stance/dt * dq (2) [m/s^2]."""
        return self.fast("dJdq_stance")(check_vector(q, NQ, "q"), check_vector(dq, NQ, "dq"))

    def J_swing(self, q) -> np.ndarray:
        """Jacobian of the swing-foot position (2x7)."""
        return self.fast("J_swing")(check_vector(q, NQ, "q"))

    def foot_positions(self, q) -> tuple[np.ndarray, np.ndarray]:
        """World positions (x, y) of the stance and swing feet [m]."""
        return self.fast("feet")(check_vector(q, NQ, "q"))

    def swing_foot_velocity(self, x) -> np.ndarray:
        """Swing-foot velocity (x, y) [m/s]."""
        return self.fast("swing_velocity")(check_vector(x, NX, "x"))

    def forward_dynamics(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """Constrained stance dynamics: accelerations ddq (7) and contact force lambda (2) [N]."""
        return self.fast("forward_dynamics")(check_vector(x, NX, "x"), check_vector(u, NU, "u"))

    def control_affine(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(ddq_drift, ddq_gain, lam0, lam1) with ddq = ddq_drift + ddq_gain u, lambda = lam0 + lam1 u."""
        return self.fast("control_affine")(check_vector(x, NX, "x"))

    def impact_details(self, x_minus) -> ImpactResult:
        """Rigid impact map with impulse and admissibility report.

        Admissible when the vertical impulse is positive, the impulse lies in
        the friction cone ``|F_x| <= mu F_y`` and the trailing (old stance)
        foot leaves the ground with positive vertical velocity.
        """
        x_plus, F, v_trail = self.fast("impact")(check_vector(x_minus, NX, "x_minus"))
        reasons = []
        if not F[1] > 0:
            reasons.append(f"vertical impulse {F[1]:.4g} N s is not positive")
        elif abs(F[0]) > self.params.mu * F[1]:
            reasons.append(f"impulse outside the friction cone: |F_x|/F_y = {abs(F[0]) / F[1]:.3f} "
                           f"> mu = {self.params.mu}")
        if not v_trail[1] > 0:
            reasons.append(f"trailing foot does not lift off (vertical velocity {v_trail[1]:.4g} m/s)")
        return ImpactResult(x_plus=x_plus, impulse=F, trailing_foot_velocity=v_trail,
                            admissible=not reasons, reasons=tuple(reasons))

    def impact(self, x_minus) -> np.ndarray:
        """Post-impact state (legs relabelled, x re-centred at the new stance foot) (14)."""
        return self.impact_details(x_minus).x_plus

    def energy(self, x) -> tuple[float, float]:
        """Kinetic and potential energy [J]."""
        K, V = self.fast("energy")(check_vector(x, NX, "x"))
        return float(K[0]), float(V[0])

    def points(self, q) -> np.ndarray:
        """Stick-figure points (2x6): hip, head, stance knee, stance foot, swing knee, swing foot."""
        return self.fast("points")(check_vector(q, NQ, "q"))

    def com(self, q) -> np.ndarray:
        """Whole-body centre of mass (x, y) [m]."""
        return self.fast("com")(check_vector(q, NQ, "q"))

    def angular_momentum(self, x, point) -> float:
        """Angular momentum about a world point, clockwise positive [kg m^2/s].

        Public API for analysis (e.g. conservation about the impact point, which the tests
        check); the controller and the simulator do not need it.
        """
        return float(self.fast("angular_momentum")(check_vector(x, NX, "x"),
                                                     check_vector(point, 2, "point"))[0])
