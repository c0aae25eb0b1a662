"""`RabbitModel`: RABBIT's dynamics as compiled, named CasADi functions with a numpy API."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .compiled import FastFunction, build_or_fallback, cse_function, source_digest
from .dynamics import SymbolicRabbit, angular_momentum_about, derive, impact_expressions
from .kinematics import NQ, NU, NX
from .params import RabbitParams

__all__ = ["RabbitModel", "ImpactResult", "check_vector"]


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


class RabbitModel:
    """RABBIT's floating-base model: compiled D, C, G, B, J, dJ*dq, impact, energy.

    Functions are derived symbolically once (CasADi SX), generated to C and
    compiled into a per-user cache keyed by the parameter values, then evaluated
    through CasADi's buffer interface.  All methods take and return numpy arrays
    in the model card's order: q = [x, y, q1, q2, q3, q4, q5], x = [q, dq].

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

    def __repr__(self) -> str:
        return f"RabbitModel(params={self.params!r})"

    # ------------------------------------------------------------------ build
    @cached_property
    def symbolic(self) -> SymbolicRabbit:
        """The symbolic model (derived on first use)."""
        return derive(self.params)

    def casadi_functions(self) -> list[ca.Function]:
        """The model's named SX functions (what gets compiled)."""
        s = self.symbolic
        x, q, dq, u = s.x, s.q, s.dq, s.u
        imp = impact_expressions(s)
        point = ca.SX.sym("point", 2)
        return [
            cse_function("D", [q], [s.D], ["q"], ["D"]),
            cse_function("C", [q, dq], [s.C], ["q", "dq"], ["C"]),
            cse_function("G", [q], [s.G], ["q"], ["G"]),
            cse_function("J_stance", [q], [s.J_stance], ["q"], ["J"]),
            cse_function("dJdq_stance", [q, dq], [s.dJdq_stance], ["q", "dq"], ["dJdq"]),
            cse_function("J_swing", [q], [s.J_swing], ["q"], ["J"]),
            cse_function("dJdq_swing", [q, dq], [s.dJdq_swing], ["q", "dq"], ["dJdq"]),
            cse_function("feet", [q], [s.stance_foot, s.swing_foot], ["q"], ["stance", "swing"]),
            cse_function("swing_velocity", [x], [s.swing_velocity], ["x"], ["v"]),
            cse_function("energy", [x], [s.kinetic, s.potential], ["x"], ["kinetic", "potential"]),
            cse_function("control_affine", [x], [s.ddq_drift, s.ddq_gain, s.lam0, s.lam1],
                        ["x"], ["ddq_drift", "ddq_gain", "lam0", "lam1"]),
            cse_function("forward_dynamics", [x, u],
                        [s.ddq_drift + ca.mtimes(s.ddq_gain, u), s.lam0 + ca.mtimes(s.lam1, u)],
                        ["x", "u"], ["ddq", "lam"]),
            cse_function("impact", [x], [imp["x_plus"], imp["impulse"], imp["trailing_velocity"]],
                        ["x_minus"], ["x_plus", "impulse", "trailing_velocity"]),
            cse_function("points", [q], [s.points], ["q"], ["points"]),
            cse_function("com", [q], [s.com], ["q"], ["com"]),
            cse_function("angular_momentum", [x, point], [angular_momentum_about(s, point)],
                        ["x", "point"], ["H"]),
        ]

    @cached_property
    def cache_key(self) -> str:
        """Key of this model's compiled library (parameters + generating sources)."""
        return source_digest("model", self.params.digest())

    @cached_property
    def _compiled(self) -> tuple[dict[str, ca.Function], object]:
        return build_or_fallback("rabbit_model", self.casadi_functions(), self.cache_key)

    @property
    def functions(self) -> dict[str, ca.Function]:
        """Compiled (or SX fallback) CasADi functions by name, with named ports."""
        return self._compiled[0]

    @property
    def library(self):
        """Path of the compiled shared library, or None when using the SX fallback."""
        return self._compiled[1]

    @cached_property
    def _fast(self) -> dict[str, FastFunction]:
        return {name: FastFunction(f) for name, f in self.functions.items()}

    def fast(self, name: str) -> FastFunction:
        """Buffer-bound evaluator of the compiled function ``name``."""
        return self._fast[name]

    # --------------------------------------------------------------- numerics
    @property
    def B(self) -> np.ndarray:
        """Actuation matrix (7x4): rows x, y, q1..q4, q5."""
        return np.array(self.symbolic.B)

    def D(self, q) -> np.ndarray:
        """Inertia matrix D(q) (7x7) [kg, kg m, kg m^2]."""
        return self._fast["D"](check_vector(q, NQ, "q"))

    def C(self, q, dq) -> np.ndarray:
        """Coriolis matrix C(q, dq) (7x7) in Christoffel form (dD/dt - 2C skew-symmetric).

        Public API for analysis: the dynamics themselves use the cheaper vector C(q, dq) dq,
        which the tests check against this matrix.
        """
        return self._fast["C"](check_vector(q, NQ, "q"), check_vector(dq, NQ, "dq"))

    def G(self, q) -> np.ndarray:
        """Gravity vector G(q) = dV/dq (7)."""
        return self._fast["G"](check_vector(q, NQ, "q"))

    def J_stance(self, q) -> np.ndarray:
        """Jacobian of the stance-foot position (2x7)."""
        return self._fast["J_stance"](check_vector(q, NQ, "q"))

    def dJdq_stance(self, q, dq) -> np.ndarray:
        """dJ_stance/dt * dq (2) [m/s^2]."""
        return self._fast["dJdq_stance"](check_vector(q, NQ, "q"), check_vector(dq, NQ, "dq"))

    def J_swing(self, q) -> np.ndarray:
        """Jacobian of the swing-foot position (2x7)."""
        return self._fast["J_swing"](check_vector(q, NQ, "q"))

    def foot_positions(self, q) -> tuple[np.ndarray, np.ndarray]:
        """World positions (x, y) of the stance and swing feet [m]."""
        return self._fast["feet"](check_vector(q, NQ, "q"))

    def swing_foot_velocity(self, x) -> np.ndarray:
        """Swing-foot velocity (x, y) [m/s]."""
        return self._fast["swing_velocity"](check_vector(x, NX, "x"))

    def forward_dynamics(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """Constrained stance dynamics: accelerations ddq (7) and contact force lambda (2) [N]."""
        return self._fast["forward_dynamics"](check_vector(x, NX, "x"), check_vector(u, NU, "u"))

    def control_affine(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(ddq_drift, ddq_gain, lam0, lam1) with ddq = ddq_drift + ddq_gain u, lambda = lam0 + lam1 u."""
        return self._fast["control_affine"](check_vector(x, NX, "x"))

    def impact_details(self, x_minus) -> ImpactResult:
        """Rigid impact map with impulse and admissibility report.

        Admissible when the vertical impulse is positive, the impulse lies in
        the friction cone ``|F_x| <= mu F_y`` and the trailing (old stance)
        foot leaves the ground with positive vertical velocity.
        """
        x_plus, F, v_trail = self._fast["impact"](check_vector(x_minus, NX, "x_minus"))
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
        K, V = self._fast["energy"](check_vector(x, NX, "x"))
        return float(K[0]), float(V[0])

    def points(self, q) -> np.ndarray:
        """Stick-figure points (2x6): hip, head, stance knee, stance foot, swing knee, swing foot."""
        return self._fast["points"](check_vector(q, NQ, "q"))

    def com(self, q) -> np.ndarray:
        """Whole-body centre of mass (x, y) [m]."""
        return self._fast["com"](check_vector(q, NQ, "q"))

    def angular_momentum(self, x, point) -> float:
        """Angular momentum about a world point, clockwise positive [kg m^2/s].

        Public API for analysis (e.g. conservation about the impact point, which the tests
        check); the controller and the simulator do not need it.
        """
        return float(self._fast["angular_momentum"](check_vector(x, NX, "x"),
                                                     check_vector(point, 2, "point"))[0])
