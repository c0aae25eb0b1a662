"""Periodic HZD walking gaits of RABBIT by direct collocation (CasADi + IPOPT).

Transcription: separated Hermite-Simpson collocation on ``nodes - 1`` uniform
intervals of one step (duration T a decision variable).  At every node and
every interval midpoint ("points") the decision variables are the state x (14),
the torques u (4), the stance contact force lambda (2) and the accelerations
ddq (7), tied by the implicit constrained dynamics

.. math:: D(q)\\ddot q + C(q,\\dot q)\\dot q + G(q) = B u + J^\\top\\lambda,
          \\qquad J\\ddot q + \\dot J\\dot q = 0.

Per interval (h = T/(nodes-1), f = [dq; ddq]):

.. math:: x_{k+1} = x_k + \\tfrac{h}{6}(f_k + 4 f_m + f_{k+1}), \\qquad
          x_m = \\tfrac12(x_k + x_{k+1}) + \\tfrac{h}{8}(f_k - f_{k+1}).

The gait lives on the zero-dynamics surface: y = 0 and dy = 0 at every node
(not at midpoints: with them each interval would be over-determined).  The
Bezier coefficients alpha (4 x (M+1)), theta+ and theta- are decision
variables.  The step closes through the rigid impact, written implicitly with
the post-impact velocity and the impulse as variables,

.. math:: D(q_N)(\\dot q^+ - \\dot q_N) = E_2^\\top F, \\qquad E_2\\dot q^+ = 0,

and x_0 equals the relabelled, re-centred post-impact state (all 14 entries;
the stance-foot position and velocity at t = 0 and the swing-foot height at
t = 0 follow from it and are not imposed again, which would break LICQ).

Cost: integrated squared torque per step length, (1/L) int |u|^2 dt
(Simpson quadrature), [N^2 m s].

Inequalities: swing foot above the ground at every point, at least
``clearance`` at mid-step, on the ground (relative to the stance foot) and
ahead at the end; stance normal force >= ``min_normal_force`` and inside the
friction cone of the *design* coefficient ``mu`` (default 0.5: the optimum
rides on the cone, so a margin under the physical 0.6 is kept); impulse
inside the cone with positive normal part; trailing foot lifting off;
torque, joint and velocity bounds; dtheta/dt >= ``min_theta_rate``; average
speed L/T equal to the request; optional step length, duration and maximum
hip height.
"""
from __future__ import annotations

import math
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from rabbit_hzd.bezier import bernstein_basis
from rabbit_hzd.gait import Gait
from rabbit_hzd.kinematics import (
    IQ1,
    IQ2,
    IQ3,
    IQ4,
    IQ5,
    IX,
    IY,
    NQ,
    NU,
    NX,
    hip_from_stance_foot,
    relabel,
    relabel_indices,
    stance_leg_angle,
    stance_leg_rate,
)
from rabbit_hzd.model import RabbitModel
from rabbit_hzd.outputs import outputs
from rabbit_hzd.params import RabbitParams

__all__ = ["GaitSpec", "GaitOptimizationError", "optimize_gait", "initial_guess"]


@dataclass(frozen=True)
class GaitSpec:
    """What gait to ask for, and how to transcribe the problem."""

    speed: float = 0.75
    """Average forward speed, step length / duration [m/s]."""
    step_length: float | None = None
    """Required step length [m]; None leaves it free."""
    duration: float | None = None
    """Required step duration [s]; None leaves it free."""
    max_hip_height: float | None = None
    """Upper bound on the hip height over the step [m]; None leaves it free."""
    torque_limit: float = 150.0
    """Bound on every joint torque [N m]."""
    degree: int = 5
    """Bezier degree M (alpha has M+1 columns)."""
    nodes: int = 21
    """Number of collocation nodes (intervals = nodes - 1)."""
    clearance: float = 0.04
    """Minimum swing-foot height at mid-step [m]."""
    mu: float = 0.5
    """Design friction coefficient for stance force and impulse (margin below the physical 0.6)."""
    min_normal_force: float = 20.0
    """Minimum stance normal force [N]."""
    min_liftoff_velocity: float = 0.05
    """Minimum vertical velocity of the trailing foot right after impact [m/s]."""
    min_theta_rate: float = 0.2
    """Minimum dtheta/dt along the step [rad/s] (theta strictly increasing)."""
    torso_range: tuple[float, float] = (-0.2, 0.5)
    """Bounds on the torso angle q5 [rad]."""
    knee_range: tuple[float, float] = (0.0, 1.4)
    """Bounds on the knee angles q3, q4 [rad] (0 straight, positive flexed)."""
    max_iter: int = 500
    """IPOPT iteration limit."""
    tol: float = 1e-9
    """IPOPT convergence tolerance."""

    def __post_init__(self) -> None:
        def pos(name):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"GaitSpec.{name} must be a positive number, got {v!r}")
        for name in ("speed", "step_length", "duration", "max_hip_height", "torque_limit", "mu",
                     "tol", "min_theta_rate"):
            pos(name)
        for name in ("clearance", "min_normal_force", "min_liftoff_velocity"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"GaitSpec.{name} must be >= 0, got {v!r}")
        if int(self.degree) != self.degree or not 3 <= self.degree <= 10:
            raise ValueError(f"GaitSpec.degree must be an integer in 3..10, got {self.degree!r}")
        if int(self.nodes) != self.nodes or not 5 <= self.nodes <= 101:
            raise ValueError(f"GaitSpec.nodes must be an integer in 5..101, got {self.nodes!r}")
        if int(self.max_iter) != self.max_iter or self.max_iter < 1:
            raise ValueError(f"GaitSpec.max_iter must be a positive integer, got {self.max_iter!r}")
        for name in ("torso_range", "knee_range"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"GaitSpec.{name} must be (low, high) with low < high")
        if self.step_length is not None and self.duration is not None:
            if abs(self.step_length / self.duration - self.speed) > 1e-9:
                raise ValueError("GaitSpec: step_length / duration must equal speed when all "
                                 "three are given; leave one of them None")

    def to_dict(self) -> dict:
        """JSON-compatible form (stored in the gait file's ``spec``)."""
        d = asdict(self)
        d["torso_range"] = list(self.torso_range)
        d["knee_range"] = list(self.knee_range)
        return d


class GaitOptimizationError(RuntimeError):
    """IPOPT did not find a feasible optimal gait; the message names the worst constraints."""


@dataclass
class _Layout:
    """Bookkeeping of decision variables and constraints (names for error messages)."""

    w: list = field(default_factory=list)
    w0: list = field(default_factory=list)
    lbw: list = field(default_factory=list)
    ubw: list = field(default_factory=list)
    g: list = field(default_factory=list)
    lbg: list = field(default_factory=list)
    ubg: list = field(default_factory=list)
    g_names: list = field(default_factory=list)
    w_names: list = field(default_factory=list)

    def var(self, name, n, guess, lb=-np.inf, ub=np.inf):
        v = ca.SX.sym(name, n)
        self.w.append(v)
        self.w_names.append(name)
        self.w0.append(np.broadcast_to(np.asarray(guess, float).ravel(), (n,)))
        self.lbw.append(np.broadcast_to(np.asarray(lb, float), (n,)))
        self.ubw.append(np.broadcast_to(np.asarray(ub, float), (n,)))
        return v

    def eq(self, name, expr):
        self.con(name, expr, 0.0, 0.0)

    def con(self, name, expr, lb, ub):
        expr = ca.vec(ca.SX(expr))
        n = expr.numel()
        self.g.append(expr)
        self.lbg.append(np.broadcast_to(np.asarray(lb, float), (n,)))
        self.ubg.append(np.broadcast_to(np.asarray(ub, float), (n,)))
        self.g_names.extend([f"{name}[{i}]" if n > 1 else name for i in range(n)])


def _model_functions(model: RabbitModel) -> dict[str, ca.Function]:
    s = model.symbolic
    q, dq, x = s.q, s.dq, s.x
    return {
        "D": ca.Function("D", [q], [s.D]),
        "cor_G": ca.Function("cor_G", [q, dq], [s.coriolis + s.G]),
        "J1": ca.Function("J1", [q], [s.J_stance]),
        "dJ1": ca.Function("dJ1", [q, dq], [s.dJdq_stance]),
        "J2": ca.Function("J2", [q], [s.J_swing]),
        "feet": ca.Function("feet", [q], [s.stance_foot, s.swing_foot]),
        "x": ca.Function("xx", [x], [x]),
    }


def initial_guess(spec: GaitSpec, params: RabbitParams, n_points: int) -> dict[str, np.ndarray]:
    """A crude symmetric guess: straight-ish legs scissoring, torso leaning forward.

    Returns arrays for ``n_points`` equally spaced points over the step:
    ``x`` (n x 14), plus the scalars ``T`` and ``L``.
    """
    L = spec.step_length or min(0.45, max(0.25, 0.5 * spec.speed + 0.05))
    T = spec.duration or L / spec.speed
    if spec.step_length is None and spec.duration is not None:
        L = spec.speed * T
    knee_st, q5 = 0.2, 0.1
    leg = 2 * params.l_femur * math.cos(knee_st / 2)
    beta = math.asin(min(0.95, 0.5 * L / leg))
    s = np.linspace(0.0, 1.0, n_points)
    th = math.pi - beta + 2 * beta * s                    # stance leg: foot ahead -> behind
    sw = math.pi + beta - 2 * beta * s                    # swing leg: behind -> ahead
    knee_sw = knee_st + 0.6 * np.sin(np.pi * s)
    q = np.zeros((n_points, NQ))
    # th, sw are the legs' angles theta = q5 + q1 + q3/2 (and the swing leg's q5 + q2 + q4/2)
    q[:, IQ5] = q5
    q[:, IQ1] = th - q5 - knee_st / 2
    q[:, IQ3] = knee_st
    q[:, IQ2] = sw - q5 - knee_sw / 2
    q[:, IQ4] = knee_sw
    # hip from the stance foot at the origin
    q[:, IX], q[:, IY] = hip_from_stance_foot(q.T, params)
    dq = np.gradient(q, s * T, axis=0)
    return {"x": np.hstack([q, dq]), "T": np.array(T), "L": np.array(L)}


def _fit_bezier(qa: np.ndarray, s: np.ndarray, degree: int) -> np.ndarray:
    Bm = np.asarray(bernstein_basis(degree, s)).T       # n x (M+1)
    coef, *_ = np.linalg.lstsq(Bm, qa, rcond=None)      # (M+1) x 4
    return coef.T


class _IterationPrinter(ca.Callback):
    """IPOPT iteration callback: one compact line (iteration, objective, infeasibility)."""

    def __init__(self, nx, ng, lbg, ubg, emit, every=1):
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.lbg, self.ubg = lbg, ubg
        self.emit = emit
        self.every = every
        self.it = 0
        self.construct("gait_iter", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        if self.it % self.every == 0:
            g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
            viol = float(np.max(np.maximum(self.lbg - g, 0) + np.maximum(g - self.ubg, 0), initial=0))
            f = float(arg[ca.nlpsol_out().index("f")])
            self.emit(f"  iter {self.it:4d}   objective {f:12.6g}   infeasibility {viol:9.2e}")
        self.it += 1
        return [0]


def optimize_gait(spec: GaitSpec | None = None, *, params: RabbitParams | None = None,
                  name: str = "gait", description: str = "", command: str | None = None,
                  progress: Callable[[str], None] | None = None, initial: Gait | None = None,
                  ) -> Gait:
    """Optimize a periodic HZD walking gait for RABBIT.

    Parameters
    ----------
    spec : GaitSpec
        Requested properties and transcription options (defaults: 0.75 m/s).
    params : RabbitParams, optional
        Model the gait is optimized for (nominal RABBIT by default).
    name, description : str
        Stored in the gait.
    command : str, optional
        The command line that made the gait (stored); defaults to ``sys.argv``.
    progress : callable(str), optional
        Receives one line per IPOPT iteration; None prints nothing.
    initial : Gait, optional
        Warm start from an existing gait with the same number of nodes.

    Returns
    -------
    Gait

    Raises
    ------
    GaitOptimizationError
        When IPOPT does not report success, or the constraint violation at its
        answer exceeds 1e-8; the message gives IPOPT's status and the largest
        violations by constraint name.
    """
    spec = spec or GaitSpec()
    params = params or RabbitParams()
    model = RabbitModel(params)
    fn = _model_functions(model)
    N = spec.nodes - 1
    npts = 2 * N + 1
    M = spec.degree
    B = np.array(model.symbolic.B)
    perm = relabel_indices()
    mg = params.total_mass * params.g

    guess = initial_guess(spec, params, npts)
    X0 = guess["x"]
    if initial is not None:
        if initial.n_nodes != spec.nodes or initial.mid_x is None or initial.mid_u is None:
            raise ValueError("initial gait must have the same number of nodes and midpoint data")
        X0 = np.empty((npts, NX))
        X0[0::2] = initial.nodes_x
        X0[1::2] = initial.mid_x
    lay = _Layout()
    T = lay.var("T", 1, initial.duration if initial is not None else guess["T"], 0.15, 2.0)
    s_guess = np.linspace(0, 1, npts)
    th_g = stance_leg_angle(X0.T)
    th_plus = lay.var("theta_plus", 1, th_g[0], 2.0, math.pi)
    th_minus = lay.var("theta_minus", 1, th_g[-1], math.pi, 4.3)
    s_fit = (th_g - th_g[0]) / (th_g[-1] - th_g[0]) if th_g[-1] != th_g[0] else s_guess
    alpha0 = (initial.alpha if initial is not None and initial.degree == M
              else _fit_bezier(X0[:, IQ1:IQ1 + NU], s_fit, M))
    alpha = lay.var("alpha", NU * (M + 1), alpha0.T.ravel())  # column-major
    alpha_m = ca.reshape(alpha, NU, M + 1)

    qlo = np.array([-1.0, 0.3, math.pi / 2, math.pi / 2, spec.knee_range[0], spec.knee_range[0],
                    spec.torso_range[0]])
    qhi = np.array([1.0, 1.0, 3 * math.pi / 2, 3 * math.pi / 2, spec.knee_range[1],
                    spec.knee_range[1], spec.torso_range[1]])
    vmax = 15.0
    X, U, LAM, A = [], [], [], []
    for j in range(npts):
        lam_guess = [0.0, mg] if initial is None else (
            initial.nodes_lambda[j // 2] if j % 2 == 0 else
            0.5 * (initial.nodes_lambda[j // 2] + initial.nodes_lambda[j // 2 + 1]))
        u_guess = np.zeros(NU) if initial is None else (
            initial.nodes_u[j // 2] if j % 2 == 0 else
            initial.mid_u[j // 2] if initial.mid_u is not None else
            0.5 * (initial.nodes_u[j // 2] + initial.nodes_u[j // 2 + 1]))
        X.append(lay.var(f"x{j}", NX, X0[j], np.r_[qlo, -vmax * np.ones(NQ)],
                         np.r_[qhi, vmax * np.ones(NQ)]))
        U.append(lay.var(f"u{j}", NU, u_guess, -spec.torque_limit, spec.torque_limit))
        LAM.append(lay.var(f"lam{j}", 2, lam_guess))
        A.append(lay.var(f"ddq{j}", NQ, 0.0, -200.0, 200.0))
    dq_plus = lay.var("dq_plus", NQ, X0[0, NQ:][np.argsort(perm)] if initial is None
                      else initial.x_plus[NQ:][np.argsort(perm)])
    F = lay.var("impulse", 2, [0.0, 0.2 * params.total_mass * spec.speed])

    # -- dynamics at every point
    for j in range(npts):
        q, dq = X[j][:NQ], X[j][NQ:]
        lay.eq(f"dynamics@{j}", ca.mtimes(fn["D"](q), A[j]) + fn["cor_G"](q, dq)
               - ca.mtimes(B, U[j]) - ca.mtimes(fn["J1"](q).T, LAM[j]))
        lay.eq(f"holonomic@{j}", ca.mtimes(fn["J1"](q), A[j]) + fn["dJ1"](q, dq))
    # -- Hermite-Simpson collocation
    h = T / N
    for k in range(N):
        j0, jm, j1 = 2 * k, 2 * k + 1, 2 * k + 2
        f0 = ca.vertcat(X[j0][NQ:], A[j0])
        fm = ca.vertcat(X[jm][NQ:], A[jm])
        f1 = ca.vertcat(X[j1][NQ:], A[j1])
        lay.eq(f"simpson@{k}", X[j1] - X[j0] - h / 6 * (f0 + 4 * fm + f1))
        lay.eq(f"hermite@{k}", X[jm] - 0.5 * (X[j0] + X[j1]) - h / 8 * (f0 - f1))
    # -- virtual constraints at the nodes
    for j in range(0, npts, 2):
        y, dy = outputs(X[j][:NQ], X[j][NQ:], alpha_m, th_plus, th_minus)
        lay.eq(f"y@node{j // 2}", y)
        lay.eq(f"dy@node{j // 2}", dy)
    thetas = [stance_leg_angle(X[j][:NQ]) for j in range(npts)]
    lay.eq("theta_plus", thetas[0] - th_plus)
    lay.eq("theta_minus", thetas[-1] - th_minus)
    # -- swing foot, contact and phase-rate inequalities
    qN, dqN = X[-1][:NQ], X[-1][NQ:]
    for j in range(npts):
        q = X[j][:NQ]
        st, sw = fn["feet"](q)
        if 0 < j < npts - 1:
            lb = spec.clearance if j == N else 0.0
            lay.con(f"swing_height@{j}", sw[1] - st[1], lb, np.inf)
        lay.con(f"normal_force@{j}", LAM[j][1], spec.min_normal_force, np.inf)
        lay.con(f"friction_cone@{j}", ca.vertcat(spec.mu * LAM[j][1] - LAM[j][0],
                                                 spec.mu * LAM[j][1] + LAM[j][0]), 0.0, np.inf)
        lay.con(f"theta_rate@{j}", stance_leg_rate(X[j]),
                spec.min_theta_rate, np.inf)
        if spec.max_hip_height is not None:
            lay.con(f"max_hip_height@{j}", q[IY], -np.inf, spec.max_hip_height)
    stN, swN = fn["feet"](qN)
    L = swN[0] - stN[0]
    lay.eq("swing_foot_on_ground@end", swN[1] - stN[1])
    lay.con("step_length_positive", L, 0.05, np.inf)
    # -- impact and periodicity
    E2 = fn["J2"](qN)
    lay.eq("impact_momentum", ca.mtimes(fn["D"](qN), dq_plus - dqN) - ca.mtimes(E2.T, F))
    lay.eq("impact_foot_at_rest", ca.mtimes(E2, dq_plus))
    lay.con("impulse_normal", F[1], 1e-3, np.inf)
    lay.con("impulse_cone", ca.vertcat(spec.mu * F[1] - F[0], spec.mu * F[1] + F[0]), 0.0, np.inf)
    v_trail = ca.mtimes(fn["J1"](qN), dq_plus)
    lay.con("trailing_foot_liftoff", v_trail[1], spec.min_liftoff_velocity, np.inf)
    q_new, dq_new = relabel(qN, dq_plus, (swN[0], swN[1]))
    lay.eq("periodicity", X[0] - ca.vertcat(q_new, dq_new))
    # -- requested properties
    lay.eq("speed", L - spec.speed * T)
    if spec.step_length is not None:
        lay.eq("step_length", L - spec.step_length)
    if spec.duration is not None and spec.step_length is None:
        lay.eq("duration", T - spec.duration)
    # -- cost: (1/L) int |u|^2 dt
    J = 0
    for k in range(N):
        J = J + h / 6 * (ca.sumsqr(U[2 * k]) + 4 * ca.sumsqr(U[2 * k + 1]) + ca.sumsqr(U[2 * k + 2]))
    J = J / L

    w = ca.vertcat(*lay.w)
    g = ca.vertcat(*lay.g)
    lbg = np.concatenate(lay.lbg)
    ubg = np.concatenate(lay.ubg)
    opts: dict[str, Any] = {
        "expand": True,
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": int(spec.max_iter),
        "ipopt.tol": spec.tol,
        "ipopt.constr_viol_tol": 1e-10,
        "ipopt.acceptable_iter": 0,
        "ipopt.mu_strategy": "adaptive",
        "ipopt.linear_solver": "mumps",
        # a larger pivot tolerance than the default 1e-6 takes the solve of the
        # nominal gait from ~130 to ~15 iterations (measured; same optimum)
        "ipopt.mumps_pivtol": 1e-3,
    }
    printer = None
    if progress is not None:
        printer = _IterationPrinter(w.numel(), g.numel(), lbg, ubg, progress)
        opts["iteration_callback"] = printer
    t0 = time.perf_counter()
    solver = ca.nlpsol("gait", "ipopt", {"x": w, "f": J, "g": g}, opts)
    t_build = time.perf_counter() - t0
    sol = solver(x0=np.concatenate(lay.w0), lbx=np.concatenate(lay.lbw),
                 ubx=np.concatenate(lay.ubw), lbg=lbg, ubg=ubg)
    t_solve = time.perf_counter() - t0
    stats = solver.stats()
    wopt = np.array(sol["x"]).ravel()
    gval = np.array(sol["g"]).ravel()
    viol_vec = np.maximum(lbg - gval, 0) + np.maximum(gval - ubg, 0)
    lbw, ubw = np.concatenate(lay.lbw), np.concatenate(lay.ubw)
    bound_viol = float(np.max(np.maximum(lbw - wopt, 0) + np.maximum(wopt - ubw, 0), initial=0))
    viol = max(float(viol_vec.max(initial=0)), bound_viol)
    status = str(stats.get("return_status", "unknown"))
    if not stats.get("success", False) or viol > 1e-8:
        worst = np.argsort(viol_vec)[::-1][:6]
        listing = ", ".join(f"{lay.g_names[i]} = {viol_vec[i]:.3g}" for i in worst if viol_vec[i] > 0)
        raise GaitOptimizationError(
            f"gait optimization failed: IPOPT status '{status}' after {stats.get('iter_count')} "
            f"iterations, max constraint violation {viol:.3g}"
            + (f"; largest violations: {listing}" if listing else "")
            + f". Request: {spec.to_dict()}")

    # -- unpack
    sizes = [v.numel() for v in lay.w]
    offs = np.cumsum([0] + sizes)
    vals = {nm: wopt[offs[i]:offs[i + 1]] for i, nm in enumerate(lay.w_names)}

    def get(name_prefix, n):
        return np.array([vals[f"{name_prefix}{j}"] for j in range(n)])
    Xs, Us, Ls = get("x", npts), get("u", npts), get("lam", npts)
    Topt = float(vals["T"][0])
    t_pts = np.linspace(0.0, Topt, npts)
    xN = Xs[-1]
    st_end, sw_end = model.foot_positions(xN[:NQ])
    L_opt = float(sw_end[0] - st_end[0])
    alpha_opt = vals["alpha"].reshape(M + 1, NU).T
    if command is None:
        command = " ".join(shlex.quote(a) for a in sys.argv) if sys.argv else ""
    gait = Gait(
        name=name, description=description or f"optimized gait, {spec.speed} m/s",
        alpha=alpha_opt, theta_plus=float(vals["theta_plus"][0]),
        theta_minus=float(vals["theta_minus"][0]), x_plus=Xs[0].copy(), duration=Topt,
        step_length=L_opt, speed=L_opt / Topt, params=params,
        nodes_t=t_pts[0::2], nodes_x=Xs[0::2], nodes_u=Us[0::2], nodes_lambda=Ls[0::2],
        mid_t=t_pts[1::2], mid_x=Xs[1::2], mid_u=Us[1::2],
        cost=float(sol["f"]),
        solver={"status": status, "iterations": int(stats.get("iter_count", -1)),
                "solve_seconds": float(t_solve - t_build), "constraint_violation": viol,
                "build_seconds": float(t_build)},
        command=command, spec=spec.to_dict(),
    )
    return gait
