"""A rapidly exponentially stabilizing CLF-QP on the HZD outputs, with torque bounds.

The controller the paper sets the RL-enhanced one against (Galloway, Sreenath, Ames and
Grizzle 2015; Ames et al. 2014). It uses exactly the model knowledge of the IO controller: the
compiled ``L_f^2 y`` and ``L_g L_f y`` of :class:`~rabbit_hzd.controller.IOController` on its
model (nominal, or the plant's for the oracle variant), so that

.. math::

    \\ddot y = L_f^2 y + L_g L_f y\\, u = \\mu .

**Lyapunov function.** With :math:`\\eta = (y, \\dot y)` (8) the outputs are a double
integrator :math:`\\dot\\eta = F\\eta + G\\mu`. :math:`P` solves the continuous algebraic
Riccati equation :math:`F^TP + PF - PGG^TP + Q = 0` (``Q = I``, ``R = I``), and

.. math::

    V_\\epsilon(\\eta) = \\eta^T P_\\epsilon \\eta, \\qquad
    P_\\epsilon = \\begin{bmatrix} I/\\epsilon & 0 \\\\ 0 & I \\end{bmatrix} P
                  \\begin{bmatrix} I/\\epsilon & 0 \\\\ 0 & I \\end{bmatrix},

with :math:`\\epsilon` the controller's psi_a parameter (0.1 s: the IO controller's
bandwidth 1/epsilon), which makes :math:`V_\\epsilon` a RES-CLF: the LQR feedback achieves the
rate :math:`\\gamma/\\epsilon`, :math:`\\gamma = \\lambda_{min}(Q)/\\lambda_{max}(P) = 0.366`.
The decrease the QP demands is :math:`c/\\epsilon` with ``c = 1`` by default (``rate``): the
smallest rate of the sweep in ``docs/controllers.md`` (0.366, 0.5, 1, 2, 4) at which the CLF-QP on
the true model, unsaturated, tracks both shipped gaits (``nominal``, ``rl_trajectory1``) at
scales 1, 1.5 and 3 for 200 steps; at 0.366 it falls on the nominal gait within 14 steps, at
0.5 it walks but drifts off the orbit (RMS ||y|| 0.14 rad over 200 steps).

**QP** (variables :math:`u` (4) [N m] and the relaxation :math:`\\delta \\ge 0`):

.. math::

    \\min_{u,\\delta}\\; \\|L_f^2 y + L_gL_f y\\,u\\|^2 + r\\|u\\|^2 + p\\,\\delta^2
    \\quad\\text{s.t.}\\quad L_fV + L_gV\\,u \\le -\\frac{c}{\\epsilon}V + \\delta,
    \\quad |u_i| \\le u_{max},

:math:`L_fV = 2\\eta^TP_\\epsilon(F\\eta + G L_f^2 y)`, :math:`L_gV = 2\\eta^TP_\\epsilon G
L_gL_f y`. The cost is the usual one of the CLF-QP literature, the norm of the output
acceleration :math:`\\mu` it commands: where the decrease condition is slack the QP asks for no
output acceleration at all, where it binds it asks for the least that keeps V decreasing at the
rate. ``r`` (1e-6 [rad^2 s^-4 / (N m)^2]) only breaks ties: it is below 0.1 % of the smallest
eigenvalue of :math:`(L_gL_f y)^T L_gL_f y` along the gaits (about 0.026 on the nominal model,
0.026/s^2 on a model scaled by s, so for s <= 5). A larger r is not harmless: the QP trades
tracking for torque, and on the oracle's x3 model r = 1e-4 (9e-4 effective) made it fall within
8 steps. ``p`` (1e5) makes the relaxation a last resort: wherever the condition binds, the
quadratic penalty leaves a small delta = lam/(2p) > 0, so the decrease holds to about 1/p;
unsaturated, delta exceeds 1 % of the required decrease in a few dozen of the ~90 000 samples of
200 steps (right after impacts, where V jumps); with bounds it is what keeps the QP feasible when
the box cannot deliver the decrease.

**Sampling.** The QP is solved at a fixed control rate (default 1 kHz) and its torque held
(zero-order hold), as on hardware; in the simulator the plant sees :class:`HeldTorque`
through :meth:`ClfQp.sampler`. Each solution is checked against the QP's KKT conditions
(stationarity, primal feasibility, finite); a solve that fails the check is a *failed solve*:
it is counted (:class:`ClfQpSampler` ``stats``) and the torque falls back to the saturated
IO torque, or, with ``strict``, raises :class:`ClfQpError`. Nothing fails silently.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .compiled import FastFunction, cse_function, shared_build
from .controller import IOController
from .kinematics import NU, NX
from .model import check_vector

__all__ = ["ClfQpSettings", "ClfQp", "ClfQpSampler", "ClfQpError", "QpSolution", "QP_SOLVERS",
           "clf_matrices"]

QP_SOLVERS = ("daqp", "qpoases", "osqp", "proxqp")
"""CasADi ``conic`` plugins accepted for the QP (``benchmarks/bench_clf_qp.py`` measures them;
``daqp``, a dual active-set method for small dense QPs, is the default)."""

NZ = NU + 1
"""QP variables: the torques (4) and the relaxation."""


class ClfQpError(RuntimeError):
    """A QP solve failed its KKT check with ``ClfQpSettings.strict``."""


def clf_matrices(epsilon: float, rate: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """The CLF of the output double integrator: ``(P, P_eps, gamma)``.

    ``P`` (8 x 8) solves the CARE of ``F = [[0, I], [0, 0]]``, ``G = [[0], [I]]`` with
    ``Q = I``, ``R = I``; ``P_eps = E P E`` with ``E = diag(I/epsilon, I)``; ``gamma`` is
    ``rate`` if given, else ``lambda_min(Q) / lambda_max(P)`` (the exponential rate of V is
    ``gamma / epsilon``).
    """
    from scipy.linalg import solve_continuous_are

    if not (math.isfinite(epsilon) and epsilon > 0):
        raise ValueError(f"epsilon must be positive [s], got {epsilon!r}")
    F = np.zeros((2 * NU, 2 * NU))
    F[:NU, NU:] = np.eye(NU)
    G = np.vstack([np.zeros((NU, NU)), np.eye(NU)])
    P = solve_continuous_are(F, G, np.eye(2 * NU), np.eye(NU))
    P = 0.5 * (P + P.T)
    E = np.diag([1.0 / epsilon] * NU + [1.0] * NU)
    gamma = float(1.0 / np.max(np.linalg.eigvalsh(P))) if rate is None else float(rate)
    return P, E @ P @ E, gamma


@dataclass(frozen=True)
class ClfQpSettings:
    """Tuning and numerics of the CLF-QP (the rate epsilon is the controller's psi_a epsilon)."""

    relaxation_weight: float = 1e5
    """p, the weight of delta^2 in the cost (large: the relaxation is a last resort)."""
    regularization: float = 1e-6
    """r, the weight of ||u||^2 in the cost [rad^2 s^-4 / (N m)^2]."""
    rate: float | None = 1.0
    """c of the decrease condition dV <= -(c/epsilon) V + delta; None: lambda_min(Q)/lambda_max(P) = 0.366."""
    period: float = 1e-3
    """Control period: the QP is solved every period and its torque held [s]."""
    solver: str = "daqp"
    """CasADi conic plugin (one of :data:`QP_SOLVERS`)."""
    kkt_tol: float = 1e-5
    """Relative tolerance of the KKT check that tells a solved QP from a failed one."""
    strict: bool = False
    """Raise :class:`ClfQpError` on a failed solve (default: count it and apply the saturated u_IO)."""

    def __post_init__(self) -> None:
        for name in ("relaxation_weight", "period", "kkt_tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"ClfQpSettings.{name} must be a positive number, got {v!r}")
        if not (isinstance(self.regularization, (int, float)) and math.isfinite(self.regularization)
                and self.regularization >= 0):
            raise ValueError(f"ClfQpSettings.regularization must be >= 0, got {self.regularization!r}")
        if self.rate is not None and not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate)
                                          and self.rate > 0):
            raise ValueError(f"ClfQpSettings.rate must be positive or None, got {self.rate!r}")
        if self.solver not in QP_SOLVERS:
            raise ValueError(f"ClfQpSettings.solver must be one of {QP_SOLVERS}, got {self.solver!r}")


@dataclass(frozen=True)
class QpSolution:
    """One solve of the CLF-QP."""

    u: np.ndarray
    """Torque (4) [N m] (the fallback torque if the solve failed)."""
    delta: float
    """Relaxation of the decrease condition (units of dV/dt: rad^2/s^3)."""
    V: float
    """V_eps at the state."""
    required_decrease: float
    """c/epsilon V: dV/dt must stay below minus this (with delta = 0)."""
    ok: bool
    """The solution passed the KKT check."""
    kkt_residual: float
    """Largest relative violation of stationarity or feasibility."""
    solve_time: float
    """Wall time of the solver call [s]."""


class ClfQp:
    """The CLF-QP of an IO controller's model and outputs.

    Parameters
    ----------
    controller : IOController
        The outputs (gait), the model (nominal or the plant's) and epsilon.
    settings : ClfQpSettings
        Cost weights, rate, control period and solver.
    """

    def __init__(self, controller: IOController, settings: ClfQpSettings | None = None) -> None:
        if not isinstance(controller, IOController) or controller.correction:
            raise ValueError("ClfQp needs an IOController without a learned correction")
        self.controller = controller
        self.settings = settings or ClfQpSettings()
        self.P, self.P_eps, self.rate = clf_matrices(controller.epsilon, self.settings.rate)

    def __repr__(self) -> str:
        return f"ClfQp({self.controller!r}, {self.settings})"

    @cached_property
    def _data(self) -> FastFunction:
        """x (14), p_law, u_max (4) -> the QP data (H, g, a, uba, lbx, ubx), V, u_IO (the
        controller's model is an entry of p_law: one library for every model of a structure)."""
        c, s = self.controller, self.settings
        label = "-".join(("clf-qp-data", c.structure_key(), repr(self.rate), repr(s.regularization),
                          repr(s.relaxation_weight)))
        fns, _ = shared_build("rabbit_clf_qp", label, self._data_functions)
        return FastFunction(fns["clf_qp_data"])

    def _data_functions(self) -> list[ca.Function]:
        c = self.controller
        s = self.settings
        x = ca.SX.sym("x", NX)
        p = ca.SX.sym("p", c.n_params)
        umax = ca.SX.sym("u_max", NU)
        y, dy, Lf2, A, _, u_io = c.terms(x, p)
        eps = c._unpack(p)[3]
        e = ca.vertcat(y / eps, dy)           # E eta: V = e' P e
        P = ca.DM(self.P)
        V = ca.mtimes([e.T, P, e])
        # dV/dt = 2 e' P E (F eta + G mu) with E F eta = (dy/eps, 0) and E G mu = (0, mu)
        Pe = 2 * ca.mtimes(P, e)
        LfV = ca.dot(Pe[:NU], dy / eps) + ca.dot(Pe[NU:], Lf2)
        LgV = ca.mtimes(Pe[NU:].T, A)
        H = ca.SX.zeros(NZ, NZ)
        H[:NU, :NU] = 2 * (ca.mtimes(A.T, A) + s.regularization * ca.SX.eye(NU))
        H[NU, NU] = 2 * s.relaxation_weight
        g = ca.vertcat(2 * ca.mtimes(A.T, Lf2), 0)
        a = ca.horzcat(LgV, -1)
        required = self.rate / eps * V
        uba = -LfV - required
        lbx = ca.vertcat(-umax, 0)
        ubx = ca.vertcat(umax, ca.inf)
        f = cse_function("clf_qp_data", [x, p, umax], [H, g, a, uba, lbx, ubx, V, required, u_io],
                         ["x", "p", "u_max"],
                         ["H", "g", "a", "uba", "lbx", "ubx", "V", "required", "u_io"])
        return [f]

    @cached_property
    def _solver(self) -> FastFunction:
        opts: dict = {"error_on_fail": False}
        name = self.settings.solver
        if name == "qpoases":
            opts.update(printLevel="none")
        elif name == "osqp":
            opts.update(osqp={"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000,
                              "polish": True})
        elif name == "proxqp":
            opts.update(proxqp={"eps_abs": 1e-9})
        qp = ca.conic("clf_qp", name, {"h": ca.Sparsity.dense(NZ, NZ), "a": ca.Sparsity.dense(1, NZ)}, opts)
        return FastFunction(qp)

    @cached_property
    def _p(self) -> np.ndarray:
        return self.controller.parameters()

    def solve(self, x, torque_limit=None) -> QpSolution:
        """Solve the QP at state ``x`` (stance-foot frame) with ``|u_i| <= torque_limit``.

        ``torque_limit``: None (no bounds), a number or 4 numbers [N m].
        """
        x = check_vector(x, NX, "x")
        umax = np.full(NU, np.inf) if torque_limit is None else np.broadcast_to(
            np.asarray(torque_limit, float), (NU,)).copy()
        H, g, a, uba, lbx, ubx, V, req, u_io = self._data(x, self._p, umax)
        t0 = time.perf_counter()
        z, _, lam_a, lam_x = self._solver(H, g, a, np.array([-np.inf]), uba, lbx, ubx, np.zeros(NZ),
                                          np.zeros(NZ), np.zeros(1), np.zeros(0), np.zeros(0))
        dt = time.perf_counter() - t0
        res = _kkt_residual(H, g, a, uba, lbx, ubx, z, lam_a, lam_x)
        ok = bool(np.isfinite(res) and res <= self.settings.kkt_tol)
        if ok:
            u = np.clip(z[:NU], -umax, umax)  # the solver's bound violation is within kkt_tol
            delta = float(z[NU])
        else:
            if self.settings.strict:
                raise ClfQpError(f"the CLF-QP ({self.settings.solver}) failed its KKT check at x = "
                                 f"{np.array2string(x, precision=4)} (residual {res:.3g} > "
                                 f"{self.settings.kkt_tol:g})")
            u = np.clip(u_io, -umax, umax)
            delta = float("nan")
        return QpSolution(u=u, delta=delta, V=float(V[0]), required_decrease=float(req[0]), ok=ok,
                          kkt_residual=float(res), solve_time=dt)

    def sampler(self, torque_limit=None) -> "ClfQpSampler":
        """A hold callable ``(t, x) -> u`` for :meth:`Simulator.run` (with :class:`HeldTorque`),
        counting its solves."""
        return ClfQpSampler(self, torque_limit)


def _kkt_residual(H, g, a, uba, lbx, ubx, z, lam_a, lam_x) -> float:
    """Largest relative violation of the QP's KKT conditions (CasADi's sign convention:
    ``H z + g + a' lam_a + lam_x = 0``; lam > 0 at an upper bound, < 0 at a lower one).

    Checked: stationarity, feasibility of the constraint and the bounds, the signs of the
    multipliers and complementarity (each multiplier times the distance to its bound). Five
    variables: a plain loop is cheaper than array operations here (it runs every sample).
    """
    if not (np.isfinite(z).all() and np.isfinite(lam_a).all() and np.isfinite(lam_x).all()):
        return float("inf")  # (a NaN would pass every comparison below)
    a = a.reshape(NZ)
    Hz = H @ z
    scale = 1.0 + float(np.max(np.abs(g))) + float(np.max(np.abs(Hz)))
    la, ub_a = float(lam_a[0]), float(uba[0])
    resid = (Hz + g + a * la + lam_x).tolist()
    az = float(a @ z)
    worst = max(max(abs(v) for v in resid) / scale,            # stationarity
                max(0.0, az - ub_a) / (1.0 + abs(ub_a)),         # the constraint
                max(0.0, -la) / scale,                            # lam_a >= 0 (an upper bound only)
                abs(la * (az - ub_a)) / (scale * (1.0 + abs(ub_a))))
    for zi, lo, hi, li in zip(z.tolist(), lbx.tolist(), ubx.tolist(), lam_x.tolist()):
        worst = max(worst, max(0.0, lo - zi, zi - hi) / (1.0 + abs(zi)))  # the bounds
        if li > 0:    # an upper bound's multiplier: the bound must be there and active
            worst = max(worst, li * (hi - zi) / (scale * (1.0 + abs(hi))) if math.isfinite(hi) else math.inf)
        elif li < 0:  # a lower bound's
            worst = max(worst, -li * (zi - lo) / (scale * (1.0 + abs(lo))) if math.isfinite(lo) else math.inf)
    return worst if math.isfinite(worst) else float("inf")


class ClfQpSampler:
    """``(t, x) -> u``: the CLF-QP's torque at a sampling instant, with counts of what happened.

    ``stats`` (after a run): ``solves``, ``failed`` (KKT check failed; the saturated u_IO was
    applied), ``relaxed`` (delta above 1 % of the required decrease: the torque box could not
    deliver it), ``bounded`` (some |u_i| at the bound), ``solve_us_median`` and
    ``solve_us_max`` (solver call wall time [us]).
    """

    def __init__(self, qp: ClfQp, torque_limit=None) -> None:
        self.qp = qp
        self.torque_limit = torque_limit
        self._times: list[float] = []
        self.solves = self.failed = self.relaxed = self.bounded = 0
        self._lim = (None if torque_limit is None else
                     np.broadcast_to(np.asarray(torque_limit, float), (NU,)))

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        sol = self.qp.solve(x, self.torque_limit)
        self.solves += 1
        self._times.append(sol.solve_time)
        if not sol.ok:
            self.failed += 1
        else:
            if sol.delta > 1e-2 * sol.required_decrease + 1e-12:
                self.relaxed += 1
            if self._lim is not None and np.any(np.abs(sol.u) >= self._lim * (1 - 1e-9)):
                self.bounded += 1
        return sol.u

    @property
    def stats(self) -> dict:
        """Counts and solve times of the samples so far (JSON-safe)."""
        t = np.asarray(self._times) * 1e6
        return {"solver": self.qp.settings.solver, "solves": self.solves, "failed": self.failed,
                "relaxed": self.relaxed, "bounded": self.bounded,
                "solve_us_median": float(np.median(t)) if len(t) else None,
                "solve_us_max": float(np.max(t)) if len(t) else None}
