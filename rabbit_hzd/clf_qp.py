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

**Contact** (``contact=True``). The stance foot's force under the model,
:math:`\\lambda = \\lambda_0(x) + \\lambda_1(x) u`, is affine in u, so unilateral contact and the
friction cone are three more rows of the same QP:
:math:`\\lambda_y \\ge f_{min}`, :math:`|\\lambda_x| \\le \\mu' \\lambda_y` with
:math:`\\mu' = ` ``friction_fraction`` times the plant's :math:`\\mu`. When the torque box and the
cone cannot both hold the QP is infeasible; it is then solved again without the contact rows
and the sample is counted (``contact_dropped``).

**Sampling.** The QP is solved at a fixed control rate (default 1 kHz) and its torque held
(zero-order hold), as on hardware. With the default solver, ``goldfarb-idnani`` (a dense dual
active-set method written for this package, ``csrc/qp.c``), the whole sampled controller runs
inside the compiled integrator (:class:`ClfQpLaw`: the QP data, the solve, the KKT check and
the hold, no Python per sample; the active-set method stops after 800 steps, a failed solve, and takes
at most 9 on the benchmark's states; ``docs/benchmarks.md``: 0.49 us median in the loop). With a CasADi
plugin (:data:`QP_SOLVERS`) it is sampled from
Python (:meth:`ClfQp.sampler`, the plant seeing :class:`HeldTorque`). Each solution is checked
against the QP's KKT conditions (stationarity, primal feasibility, the multipliers' signs,
complementarity, finite); a solve that fails the check is a *failed solve*: it is counted
(``stats``) and the torque falls back to the saturated IO torque, or, with ``strict``, raises
:class:`ClfQpError`. Nothing fails silently.
"""
from __future__ import annotations

import ctypes
import math
import time
import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from .compiled import FastFunction, cse_function, shared_build
from .controller import IOController
from .dynamics import runtime_model
from .feedback import QP_OPTION_FIELDS, SampledQpLaw
from .kinematics import NU, NX
from .model import check_vector

__all__ = ["ClfQpSettings", "ClfQp", "ClfQpSampler", "ClfQpError", "QpSolution", "QP_SOLVERS",
           "clf_matrices", "ClfQpLaw", "COMPILED_SOLVER", "RELAX_FRACTION", "corrected_model"]

COMPILED_SOLVER = "goldfarb-idnani"
"""The solver of ``csrc/qp.c`` (a dense dual active-set method, Goldfarb and Idnani 1983), the one
that runs inside the compiled integrator (:class:`ClfQpLaw`)."""

QP_SOLVERS = (COMPILED_SOLVER, "daqp", "qpoases", "osqp", "proxqp")
"""Solvers accepted for the QP: the compiled ``goldfarb-idnani`` (the default, chosen by
``benchmarks/bench_clf_qp.py``: ``docs/benchmarks.md``) and CasADi ``conic`` plugins (``daqp``, a
dual active-set method for small dense QPs, was the default before; these run from Python)."""

_QP_OK, _QP_INFEASIBLE = 0, 1

NZ = NU + 1
"""QP variables: the torques (4) and the relaxation."""


class ClfQpError(RuntimeError):
    """A QP solve failed its KKT check with ``ClfQpSettings.strict``."""


def corrected_model(A, b, alpha, beta):
    """The output model ``(A_hat, b_hat)`` a correction ``u = u_IO + alpha v + beta`` of the IO controller on
    ``(A, b) = (L_gL_f y, L_f^2 y)`` stands for: A_hat^-1 = A^-1 + alpha, A_hat^-1 b_hat = A^-1 b - beta (CasADi
    expressions)."""
    A_inv = ca.inv(A)
    A_hat = ca.inv(A_inv + alpha)
    return A_hat, ca.mtimes(A_hat, ca.mtimes(A_inv, b) - beta)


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
    solver: str = COMPILED_SOLVER
    """One of :data:`QP_SOLVERS`: the compiled one (sampled inside the integrator) or a CasADi plugin."""
    kkt_tol: float = 1e-5
    """Relative tolerance of the KKT check that tells a solved QP from a failed one."""
    strict: bool = False
    """Raise :class:`ClfQpError` on a failed solve (default: count it and apply the saturated u_IO)."""
    contact: bool = False
    """Add the model's stance-force rows: lam_y >= normal_force_min, |lam_x| <= friction_fraction mu lam_y."""
    friction_fraction: float = 0.9
    """The share of the plant's friction coefficient mu the QP may use (a margin for the hold and the model's error)."""
    normal_force_min: float = 20.0
    """Smallest stance normal force the QP may command [N] (with ``contact``)."""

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
        if not (isinstance(self.friction_fraction, (int, float)) and 0 < self.friction_fraction <= 1):
            raise ValueError(f"ClfQpSettings.friction_fraction must be in (0, 1], got {self.friction_fraction!r}")
        if not (isinstance(self.normal_force_min, (int, float)) and math.isfinite(self.normal_force_min)
                and self.normal_force_min >= 0):
            raise ValueError(f"ClfQpSettings.normal_force_min must be >= 0 [N], got {self.normal_force_min!r}")
        for name in ("strict", "contact"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"ClfQpSettings.{name} must be True or False, got {getattr(self, name)!r}")

    @property
    def compiled(self) -> bool:
        """True when the solver runs inside the compiled integrator (``goldfarb-idnani``)."""
        return self.solver == COMPILED_SOLVER

    @property
    def n_rows(self) -> int:
        """Rows of the QP's constraint matrix: the CLF decrease, and the three contact rows."""
        return 4 if self.contact else 1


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
    contact_dropped: bool = False
    """The contact rows were dropped: the QP with them was infeasible (``contact`` only)."""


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

    def qp_terms(self, x: ca.SX, p: ca.SX, umax: ca.SX, contact: ca.SX | None = None,
                 correction: tuple[ca.SX, ca.SX] | None = None) -> tuple:
        """The QP's data as CasADi expressions of the state ``x`` (14), the controller's parameter
        vector ``p`` (its model is an entry), the torque limits ``umax`` (4) [N m] and, with
        ``contact``, ``contact = [mu', f_min]``: ``(H, g, A, uba, lbx, ubx, V, required, u_fallback)``,
        A having :attr:`ClfQpSettings.n_rows` rows (the CLF decrease, then the contact rows).

        ``correction = (alpha (4 x 4), beta (4))``, a learned correction of the IO controller
        u = u_IO + alpha v + beta, is read as a model of the output dynamics (issue 28): the IO
        controller on the plant, A_p^-1 (v - b_p), equals it for every v when
        A_p^-1 = A_m^-1 + alpha and A_p^-1 b_p = A_m^-1 b_m - beta (A = L_gL_f y, b = L_f^2 y), so
        the QP uses A_hat = (A_m^-1 + alpha)^-1 and b_hat = A_hat (A_m^-1 b_m - beta); the fallback
        torque is then the RL-enhanced IO torque u_IO + alpha v + beta.
        """
        c, s = self.controller, self.settings
        y, dy, Lf2, A, v, u_io = c.terms(x, p)
        if correction is not None:
            A, Lf2 = corrected_model(A, Lf2, *correction)
            u_io = u_io + ca.mtimes(correction[0], v) + correction[1]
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
        rows = [ca.horzcat(LgV, -1)]
        required = self.rate / eps * V
        bounds = [-LfV - required]
        if s.contact:
            if contact is None:
                raise ValueError("ClfQp.qp_terms: the contact rows need contact = [mu', f_min]")
            m = runtime_model()
            assert m.body is not None  # the run-time model's body is a symbol
            force = ca.Function("force", [m.x, m.body], [m.lam0, m.lam1])
            lam0, lam1 = force(x, c.model_body(p))
            mu, fmin = contact[0], contact[1]
            # lam_y >= f_min; lam_x - mu lam_y <= 0; -lam_x - mu lam_y <= 0 (u only: delta's column is 0)
            for coef, const, bound in ((-lam1[1, :], -lam0[1], -fmin),
                                       (lam1[0, :] - mu * lam1[1, :], lam0[0] - mu * lam0[1], 0),
                                       (-lam1[0, :] - mu * lam1[1, :], -lam0[0] - mu * lam0[1], 0)):
                rows.append(ca.horzcat(coef, 0))
                bounds.append(bound - const)
        lbx = ca.vertcat(-umax, 0)
        ubx = ca.vertcat(umax, ca.inf)
        return H, g, ca.vertcat(*rows), ca.vertcat(*bounds), lbx, ubx, V, required, u_io

    @cached_property
    def _built(self):
        c, s = self.controller, self.settings
        label = "-".join(("clf-qp-data-v3", c.structure_key(), repr(self.rate), repr(s.regularization),
                          repr(s.relaxation_weight), f"rows{s.n_rows}"))
        src = Path(__file__).resolve().parent / "csrc" / "qp.c"
        return shared_build("rabbit_clf_qp", label, self._data_functions, [src])

    @cached_property
    def _data(self) -> FastFunction:
        """x (14), p_law, u_max (4), contact (2) -> the QP data (H, g, A, uba, lbx, ubx), V, the
        required decrease and u_IO (the controller's model is an entry of p_law: one library for
        every model of a structure)."""
        return FastFunction(self._built[0]["clf_qp_data"])

    @cached_property
    def _data_corrected(self) -> FastFunction:
        """:attr:`_data` with a learned correction ``[vec(alpha) (16, column-major), beta (4)]`` as the model."""
        return FastFunction(self._built[0]["clf_qp_data_corrected"])

    def _data_functions(self) -> list[ca.Function]:
        x = ca.SX.sym("x", NX)
        p = ca.SX.sym("p", self.controller.n_params)
        umax = ca.SX.sym("u_max", NU)
        contact = ca.SX.sym("contact", 2)
        corr = ca.SX.sym("correction", NU * NU + NU)
        outs = ["H", "g", "A", "uba", "lbx", "ubx", "V", "required", "u_io"]
        f = cse_function("clf_qp_data", [x, p, umax, contact], list(self.qp_terms(x, p, umax, contact)),
                         ["x", "p", "u_max", "contact"], outs)
        alpha_beta = (ca.reshape(corr[:NU * NU], NU, NU), corr[NU * NU:])
        fc = cse_function("clf_qp_data_corrected", [x, p, umax, contact, corr],
                          list(self.qp_terms(x, p, umax, contact, alpha_beta)),
                          ["x", "p", "u_max", "contact", "correction"], outs)
        return [f, fc]

    @cached_property
    def _compiled_solver(self):
        """``(rh_qp_solve, rh_qp_kkt)`` of ``csrc/qp.c`` in the data library, or None without a compiler."""
        lib = self._built[1]
        if lib is None:
            return None
        dll = ctypes.CDLL(str(lib))
        vp = ctypes.c_void_p
        solve, kkt = dll.rh_qp_solve, dll.rh_qp_kkt
        solve.restype = ctypes.c_int
        solve.argtypes = [ctypes.c_int, ctypes.c_int] + [vp] * 10
        kkt.restype = ctypes.c_double
        kkt.argtypes = [ctypes.c_int, ctypes.c_int] + [vp] * 9
        return dll, solve, kkt

    @cached_property
    def solver_name(self) -> str:
        """The solver :meth:`solve` uses: the settings', or ``daqp`` for the compiled one where there
        is no compiler (with a warning)."""
        if self.settings.solver == COMPILED_SOLVER and self._compiled_solver is None:
            warnings.warn(f"rabbit_hzd: the CLF-QP solver {COMPILED_SOLVER!r} needs a C compiler; "
                          "solving with CasADi's daqp instead", RuntimeWarning, stacklevel=3)
            return "daqp"
        return self.settings.solver

    def _conic(self, m: int) -> FastFunction:
        cache = self.__dict__.setdefault("_conics", {})
        if m not in cache:
            opts: dict = {"error_on_fail": False}
            name = self.solver_name
            if name == "qpoases":
                opts.update(printLevel="none")
            elif name == "osqp":
                opts.update(osqp={"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000,
                                  "polish": True})
            elif name == "proxqp":
                opts.update(proxqp={"eps_abs": 1e-9})
            qp = ca.conic("clf_qp", name, {"h": ca.Sparsity.dense(NZ, NZ), "a": ca.Sparsity.dense(m, NZ)}, opts)
            cache[m] = FastFunction(qp)
        return cache[m]

    @cached_property
    def _p(self) -> np.ndarray:
        return self.controller.parameters()

    def _solve_data(self, H, g, A, uba, lbx, ubx):
        """One solve of the data: ``(z, lam_a, lam_x, status, seconds)``; status 0 solved (by the
        solver's account, the KKT check is the caller's), 1 infeasible, other failures."""
        m = A.shape[0]
        if self.solver_name == COMPILED_SOLVER:
            _, solve, _ = self._compiled_solver
            z, lam_a, lam_x = np.zeros(NZ), np.zeros(m), np.zeros(NZ)
            args = [np.ascontiguousarray(v, dtype=float) for v in (H, g, np.asfortranarray(A).ravel(order="F"),
                                                                    uba, lbx, ubx)]
            it = ctypes.c_int(0)
            t0 = time.perf_counter()
            st = solve(NZ, m, *[a.ctypes.data for a in args], z.ctypes.data, lam_a.ctypes.data,
                       lam_x.ctypes.data, ctypes.byref(it))
            return z, lam_a, lam_x, st, time.perf_counter() - t0
        t0 = time.perf_counter()
        z, _, lam_a, lam_x = self._conic(m)(H, g, A, np.full(m, -np.inf), uba, lbx, ubx, np.zeros(NZ),
                                           np.zeros(NZ), np.zeros(m), np.zeros(0), np.zeros(0))
        dt = time.perf_counter() - t0
        return np.array(z, float), np.array(lam_a, float), np.array(lam_x, float), 0, dt

    def solve(self, x, torque_limit=None, mu: float | None = None, correction=None) -> QpSolution:
        """Solve the QP at state ``x`` (stance-foot frame) with ``|u_i| <= torque_limit``.

        ``torque_limit``: None (no bounds), a number or 4 numbers [N m]; ``mu``: the friction
        coefficient of the contact rows (required with ``contact``; the QP uses
        ``friction_fraction * mu``); ``correction``: a learned correction of the IO controller,
        ``[vec(alpha) (16, column-major), beta (4)]``, read as the QP's model (as :class:`ClfQpLaw`'s).
        """
        x = check_vector(x, NX, "x")
        s = self.settings
        umax = np.full(NU, np.inf) if torque_limit is None else np.broadcast_to(
            np.asarray(torque_limit, float), (NU,)).copy()
        if s.contact and not (mu is not None and math.isfinite(mu) and mu > 0):
            raise ValueError(f"ClfQp.solve: the contact rows need the friction coefficient mu > 0, got {mu!r}")
        contact = np.array([(mu or 0.0) * s.friction_fraction, s.normal_force_min])
        if correction is None:
            data = self._data(x, self._p, umax, contact)
        else:
            data = self._data_corrected(x, self._p, umax, contact, check_vector(correction, NU * NU + NU, "correction"))
        H, g, A, uba, lbx, ubx, V, req, u_io = (np.array(v, float) for v in data)
        A = A.reshape(s.n_rows, NZ)
        z, lam_a, lam_x, st, dt = self._solve_data(H, g, A, uba, lbx, ubx)
        res = _kkt_residual(H, g, A, uba, lbx, ubx, z, lam_a, lam_x) if st == _QP_OK else math.inf
        dropped = False
        if s.contact and not (math.isfinite(res) and res <= s.kkt_tol) and st in (_QP_OK, _QP_INFEASIBLE):
            # the box and the cone cannot both hold (a plugin reports that as a failed check)
            if st == _QP_INFEASIBLE or self.solver_name != COMPILED_SOLVER:
                A, uba = A[:1], uba[:1]
                z, lam_a, lam_x, st, dt2 = self._solve_data(H, g, A, uba, lbx, ubx)
                dt += dt2
                res = _kkt_residual(H, g, A, uba, lbx, ubx, z, lam_a, lam_x) if st == _QP_OK else math.inf
                dropped = True
        ok = bool(math.isfinite(res) and res <= s.kkt_tol)
        if ok:
            u = np.clip(z[:NU], -umax, umax)  # the solver's bound violation is within kkt_tol
            delta = float(z[NU])
        else:
            if s.strict:
                raise ClfQpError(f"the CLF-QP ({self.solver_name}) failed its KKT check at x = "
                                 f"{np.array2string(x, precision=4)} (residual {res:.3g} > {s.kkt_tol:g})")
            u = np.clip(u_io, -umax, umax)
            delta = float("nan")
        return QpSolution(u=u, delta=delta, V=float(V[0]), required_decrease=float(req[0]), ok=ok,
                          kkt_residual=float(res), solve_time=dt, contact_dropped=dropped)

    def sampler(self, torque_limit=None, mu: float | None = None, correction=None,
                correction_period: float | None = None) -> ClfQpSampler:
        """A hold callable ``(t, x) -> u`` for :meth:`Simulator.run` (with :class:`HeldTorque`),
        counting its solves (``mu``: the plant's friction coefficient, for the contact rows).
        ``correction``: a held correction ``(t, x) -> [vec(alpha), beta]`` (a policy's), sampled every
        ``correction_period`` [s] and read as the QP's model between its samples."""
        return ClfQpSampler(self, torque_limit, mu, correction, correction_period)


def _kkt_residual(H, g, a, uba, lbx, ubx, z, lam_a, lam_x) -> float:
    """Largest relative violation of the QP's KKT conditions (CasADi's sign convention:
    ``H z + g + A' lam_a + lam_x = 0``; lam > 0 at an upper bound, < 0 at a lower one).

    Checked: stationarity, feasibility of the rows (upper bounds ``uba``) and the bounds, the
    signs of the multipliers and complementarity (each multiplier times the distance to its
    bound); ``csrc/qp.c``'s ``rh_qp_kkt`` is the same check. Five variables: a plain loop is
    cheaper than array operations here (it runs every sample).
    """
    if not (np.isfinite(z).all() and np.isfinite(lam_a).all() and np.isfinite(lam_x).all()):
        return float("inf")  # (a NaN would pass every comparison below)
    uba_, lbx_, ubx_ = (np.asarray(v, float).reshape(-1) for v in (uba, lbx, ubx))
    if (np.isnan(uba_).any() or np.isnan(lbx_).any() or np.isnan(ubx_).any() or (uba_ == -np.inf).any()
            or (lbx_ == np.inf).any() or (ubx_ == -np.inf).any()):
        return float("inf")  # a bound no point can meet (as csrc/qp.c's rh_qp_kkt)
    A = np.asarray(a, float).reshape(-1, NZ)
    Hz = H @ z
    scale = 1.0 + float(np.max(np.abs(g))) + float(np.max(np.abs(Hz)))
    resid = (Hz + g + A.T @ np.asarray(lam_a, float).reshape(-1) + lam_x).tolist()
    worst = max(abs(v) for v in resid) / scale                     # stationarity
    for az, ub_a, la in zip((A @ z).tolist(), np.asarray(uba, float).reshape(-1).tolist(),
                            np.asarray(lam_a, float).reshape(-1).tolist()):
        if math.isfinite(ub_a):
            worst = max(worst, max(0.0, az - ub_a) / (1.0 + abs(ub_a)),          # the row
                        abs(la * (az - ub_a)) / (scale * (1.0 + abs(ub_a))))
        elif la != 0.0:
            worst = math.inf
        worst = max(worst, max(0.0, -la) / scale)                                 # lam_a >= 0 (upper bounds only)
    for zi, lo, hi, li in zip(z.tolist(), lbx.tolist(), ubx.tolist(), lam_x.tolist()):
        worst = max(worst, max(0.0, lo - zi, zi - hi) / (1.0 + abs(zi)))  # the bounds
        if li > 0:    # an upper bound's multiplier: the bound must be there and active
            worst = max(worst, li * (hi - zi) / (scale * (1.0 + abs(hi))) if math.isfinite(hi) else math.inf)
        elif li < 0:  # a lower bound's
            worst = max(worst, -li * (zi - lo) / (scale * (1.0 + abs(lo))) if math.isfinite(lo) else math.inf)
    return worst if math.isfinite(worst) else float("inf")


RELAX_FRACTION = 1e-2
"""A solution whose relaxation delta exceeds this share of the required decrease counts as relaxed."""


class ClfQpSampler:
    """``(t, x) -> u``: the CLF-QP's torque at a sampling instant from Python, with counts of what
    happened (the path of the CasADi plugins; the compiled solver samples inside the integrator,
    :class:`ClfQpLaw`).

    ``stats`` (after a run): ``solves``, ``failed`` (KKT check failed; the saturated u_IO was
    applied), ``relaxed`` (delta above 1 % of the required decrease: the torque box could not
    deliver it), ``bounded`` (some |u_i| at the bound), ``contact_dropped`` (the contact rows
    were infeasible and dropped), ``solve_us_median``, ``solve_us_mean`` and ``solve_us_max``
    (solver call wall time [us]).
    """

    def __init__(self, qp: ClfQp, torque_limit=None, mu: float | None = None, correction=None,
                 correction_period: float | None = None) -> None:
        if correction is not None and not (correction_period and correction_period > 0):
            raise ValueError("ClfQpSampler: a correction needs its sampling period correction_period [s]")
        self.qp = qp
        self.torque_limit = torque_limit
        self.mu = mu
        self.correction = correction
        self.correction_period = correction_period
        self._w: np.ndarray | None = None
        self._next = -math.inf
        self._times: list[float] = []
        self.solves = self.failed = self.relaxed = self.bounded = self.contact_dropped = 0
        self.last_dropped = self.last_failed = 0
        self._lim = (None if torque_limit is None else
                     np.broadcast_to(np.asarray(torque_limit, float), (NU,)))

    def touchdown(self) -> None:
        """A new step: the held correction is sampled afresh at the next call (as the rigid engine does at a
        phase's start)."""
        self._w = None

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        if self.correction is not None and (self._w is None or t >= self._next - 1e-12):
            self._w = np.asarray(self.correction(t, x), float).ravel()
            self._next = t + float(self.correction_period)  # type: ignore[arg-type]
        sol = self.qp.solve(x, self.torque_limit, self.mu, self._w)
        self.solves += 1
        self._times.append(sol.solve_time)
        self.contact_dropped += sol.contact_dropped
        self.last_dropped, self.last_failed = int(sol.contact_dropped), int(not sol.ok)
        if not sol.ok:
            self.failed += 1
        else:
            if sol.delta > RELAX_FRACTION * sol.required_decrease + 1e-12:
                self.relaxed += 1
            if self._lim is not None and np.any(np.abs(sol.u) >= self._lim * (1 - 1e-9)):
                self.bounded += 1
        return sol.u

    @property
    def stats(self) -> dict:
        """Counts and solve times of the samples so far (JSON-safe)."""
        t = np.asarray(self._times) * 1e6
        return {"solver": self.qp.solver_name, "solves": self.solves, "failed": self.failed,
                "relaxed": self.relaxed, "bounded": self.bounded, "contact_dropped": self.contact_dropped,
                "last_dropped": self.last_dropped, "last_failed": self.last_failed,
                "solve_us_median": float(np.median(t)) if len(t) else None,
                "solve_us_mean": float(np.mean(t)) if len(t) else None,
                "solve_us_max": float(np.max(t)) if len(t) else None}


class ClfQpLaw(SampledQpLaw):
    """The CLF-QP as a law of the compiled loop: every ``settings.period`` the integrator solves the
    QP of :class:`ClfQp` at the state with ``csrc/qp.c``, checks it and holds the torque.

    The counts of a run are in ``result.stats["qp"]`` (:meth:`~rabbit_hzd.stance_field.QpSamplerState.summary`).
    The loop's observation vector carries the outputs and, as ``v``, the output acceleration the
    QP's model predicts under the held torque, ``L_f^2 y + L_gL_f y u``: the loss is then the
    model's error on the plant.

    With ``correction`` the law holds a learned correction of the IO controller from Python
    (``[vec(alpha) (16, column-major), beta (4)]``, a :class:`~rabbit_hzd.walking.HeldCorrection`,
    e.g. a shipped policy's) and the QP reads it as a model of the output dynamics
    (:meth:`ClfQp.qp_terms`): the RL-enhanced CLF-QP.

    Parameters
    ----------
    qp : ClfQp
        The QP (controller, settings); its solver must be :data:`COMPILED_SOLVER`.
    correction : bool
        Hold a learned correction (20 inputs from Python) and use it as the QP's model.
    """

    def __init__(self, qp: ClfQp, correction: bool = False) -> None:
        if not isinstance(qp, ClfQp):
            raise ValueError(f"ClfQpLaw needs a ClfQp, got {type(qp).__name__}")
        if not qp.settings.compiled:
            raise ValueError(f"ClfQpLaw runs the compiled solver {COMPILED_SOLVER!r}; the settings ask for "
                             f"{qp.settings.solver!r} (sample that one from Python: ClfQp.sampler)")
        self.qp = qp
        self.controller = qp.controller
        self.correction = bool(correction)
        self.n_params = self.controller.n_params
        self.n_hold = NU * NU + NU if self.correction else 0
        self.n_rows = qp.settings.n_rows

    def __repr__(self) -> str:
        return f"ClfQpLaw({self.qp!r})"

    def structure_key(self) -> str:
        s = self.qp.settings
        return "-".join(("clf-qp-law-v1", self.controller.structure_key(), repr(self.qp.rate),
                         repr(s.regularization), repr(s.relaxation_weight), f"rows{s.n_rows}",
                         f"corr{int(self.correction)}"))

    def parameters(self) -> np.ndarray:
        return self.controller.parameters()

    def model_slice(self) -> slice:
        return self.controller.model_slice()

    def _correction(self, w):
        """(alpha, beta) of the held vector [u (4), vec(alpha) (16, column-major), beta (4)], or None."""
        if not self.correction:
            return None
        return ca.reshape(w[NU:NU + NU * NU], NU, NU), w[NU + NU * NU:NU + NU * NU + NU]

    def qp_terms(self, x, p, u_max, w, contact):
        return self.qp.qp_terms(x, p, u_max, contact, self._correction(w))

    def output_terms(self, x, p, w=None):
        """(y, dy, the output acceleration the QP's model predicts under the held torque)."""
        y, dy, Lf2, A, _, _ = self.controller.terms(x, p)
        corr = self._correction(w)
        if corr is not None:
            A, Lf2 = corrected_model(A, Lf2, *corr)
        return y, dy, Lf2 + ca.mtimes(A, w[:NU])

    def loss_metric(self, x, p):
        """The controller's (the model's (L_gL_f y)^-1 with ``loss_metric="torque"``; None: the identity)."""
        return self.controller.loss_metric(x, p)

    def sampler_options(self) -> np.ndarray:
        s = self.qp.settings
        values = {"period": s.period, "kkt_tol": s.kkt_tol, "relax_fraction": RELAX_FRACTION,
                  "strict": float(s.strict), "friction_fraction": s.friction_fraction,
                  "normal_force_min": s.normal_force_min}
        return np.array([float(values[k]) for k in QP_OPTION_FIELDS])

    def failed_solve_error(self, t: float, x: np.ndarray) -> Exception:
        return ClfQpError(f"the CLF-QP ({COMPILED_SOLVER}) failed its KKT check at t = {t:.6f} s, x = "
                          f"{np.array2string(np.asarray(x), precision=4)}")
