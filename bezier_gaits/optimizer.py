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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from rabbit_hzd.bezier import bernstein_basis
from rabbit_hzd.dynamics import input_matrix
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
from rabbit_hzd.params import BODY_FIELDS, RabbitParams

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
    """Design friction coefficient of the stance force, |lambda_t| <= mu lambda_n at every point (the margin
    below the physical 0.6 is 0.6 - mu)."""
    impulse_mu: float | None = None
    """Design friction coefficient of the impact impulse, |F_t| <= impulse_mu F_n (None: ``mu``); a margin of its
    own, because exact tracking on a heavier or lighter plant moves the impulse more than the stance force."""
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
    held_torque_mu: float | None = None
    """Design friction coefficient of the stance force just after the impact under the pre-impact torques, held
    through the leg swap (on each plant of a family at its own post-impact state), also kept above
    ``min_normal_force``; None: not imposed.  A motor with a lag cannot change its torque at the impact (the
    force is affine in the torque at a fixed state, so the cone then holds along the lag's move from one torque
    to the other, to first order in the lag); a margin of its own, as the post-impact state of a plant off the
    design moves this force the most."""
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
                     "impulse_mu", "held_torque_mu", "tol", "min_theta_rate"):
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

    @property
    def impulse_cone(self) -> float:
        """The impulse's design friction coefficient (``impulse_mu``, else ``mu``)."""
        return self.mu if self.impulse_mu is None else float(self.impulse_mu)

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
    bias = s.coriolis + s.G
    b = model.params.joint_damping
    if b != 0.0:  # viscous joint friction: D ddq + C dq + G = B (u - b dq_a) + J^T lambda
        bias = bias + ca.mtimes(ca.SX(s.B), b * dq[IQ1:IQ1 + NU])
    return {
        "D": ca.Function("D", [q], [s.D]),
        "cor_G": ca.Function("cor_G", [q, dq], [bias]),
        "J1": ca.Function("J1", [q], [s.J_stance]),
        "dJ1": ca.Function("dJ1", [q, dq], [s.dJdq_stance]),
        "J2": ca.Function("J2", [q], [s.J_swing]),
        "feet": ca.Function("feet", [q], [s.stance_foot, s.swing_foot]),
        "x": ca.Function("xx", [x], [x]),
    }


def _hermite_simpson(lay: _Layout, pre: str, X: list, A: list, h, N: int) -> None:
    """The separated Hermite-Simpson equations of the module docstring on ``N`` intervals of length ``h``
    (points: node, midpoint, node, ...; f = [dq; ddq])."""
    for k in range(N):
        j0, jm, j1 = 2 * k, 2 * k + 1, 2 * k + 2
        f0 = ca.vertcat(X[j0][NQ:], A[j0])
        fm = ca.vertcat(X[jm][NQ:], A[jm])
        f1 = ca.vertcat(X[j1][NQ:], A[j1])
        lay.eq(f"{pre}simpson@{k}", X[j1] - X[j0] - h / 6 * (f0 + 4 * fm + f1))
        lay.eq(f"{pre}hermite@{k}", X[jm] - 0.5 * (X[j0] + X[j1]) - h / 8 * (f0 - f1))


TORQUE_RELABEL = [1, 0, 3, 2]
"""The joints' torques after the leg swap: u+ = u-[TORQUE_RELABEL] (the stance hip's motor was the swing
hip's; :func:`rabbit_hzd.kinematics.relabel_indices` on the actuated coordinates)."""


def _held_torque_cone(lay: _Layout, pre: str, spec: GaitSpec, u_end, D, bias, J1, dJ1, B) -> None:
    """The stance force just after the impact (the terms ``D``, ``bias``, ``J1``, ``dJ1`` at the post-impact
    state) under ``u_end`` (the step's last torques) held through the leg swap, inside the cone and above the
    minimum normal force (:attr:`GaitSpec.held_torque_mu`): its accelerations and force are variables tied by
    the constrained dynamics."""
    u_held = ca.vertcat(*[u_end[k] for k in TORQUE_RELABEL])
    ddq = lay.var(pre + "held_ddq", NQ, 0.0, -400.0, 400.0)
    lam = lay.var(pre + "held_lam", 2, [0.0, 200.0])
    lay.eq(pre + "held_dynamics", ca.mtimes(D, ddq) + bias - ca.mtimes(B, u_held) - ca.mtimes(J1.T, lam))
    lay.eq(pre + "held_holonomic", ca.mtimes(J1, ddq) + dJ1)
    lay.con(pre + "held_normal_force", lam[1], spec.min_normal_force, np.inf)
    mu = spec.held_torque_mu
    lay.con(pre + "held_friction_cone", ca.vertcat(mu * lam[1] - lam[0], mu * lam[1] + lam[0]), 0.0, np.inf)


def _family_functions() -> dict[str, ca.Function]:
    """The run-time form's functions of (q, dq, body): one derivation for every plant of a family NLP
    (:func:`rabbit_hzd.dynamics.runtime_model`), the body vector a numeric constant per plant."""
    from rabbit_hzd.dynamics import angular_momentum_about, runtime_model

    s = runtime_model()
    q, dq = s.q, s.dq
    body = s.body
    if body is None:  # the run-time form always has its body vector symbol
        raise RuntimeError("rabbit_hzd.dynamics.runtime_model() has no body symbol")
    point = ca.SX.sym("point", 2)
    damping = s.body_values[BODY_FIELDS.index("joint_damping")]
    bias = s.coriolis + s.G + ca.mtimes(ca.SX(s.B), damping * dq[IQ1:IQ1 + NU])
    return {
        "D": ca.Function("D", [q, body], [s.D]),
        "cor_G": ca.Function("cor_G", [q, dq, body], [bias]),
        "J1": ca.Function("J1", [q, body], [s.J_stance]),
        "dJ1": ca.Function("dJ1", [q, dq, body], [s.dJdq_stance]),
        "J2": ca.Function("J2", [q, body], [s.J_swing]),
        "feet": ca.Function("feet", [q, body], [s.stance_foot, s.swing_foot]),
        "sigma": ca.Function("sigma", [q, dq, point, body], [angular_momentum_about(s, point)]),
    }


def _plant_block(lay: _Layout, fam: dict[str, ca.Function], i: int, params: RabbitParams, spec: GaitSpec,
                 constraints: tuple, X0: np.ndarray, T0: float, N: int, bounds: tuple,
                 design_mass: float) -> dict[str, Any]:
    """Plant ``i``'s orbit along the shared virtual constraints: its own collocation points (state, torque,
    contact force, accelerations), step time and impact, under its own dynamics (``params``), with the
    design's torque, friction, clearance and liftoff constraints.

    Its start is on the constraint surface at theta+ with the stance foot at rest at the origin, and with the
    angular momentum about the stance foot sigma of its own post-impact state.  A plant whose mass distribution
    differs from the design model's is not impact-invariant on these constraints (its post-impact velocity
    leaves the surface by the defect :func:`optimize_gait` reports); the start is that state's projection
    keeping sigma, which the IO controller's fast output transient leaves nearly unchanged: dsigma/dt =
    m g x_com (clockwise positive, x_com from the stance foot) depends on the configuration alone, not on the
    torques.  The design model itself is periodic exactly."""
    alpha_m, th_plus, th_minus = constraints
    lbx, ubx = bounds
    pre = f"plant{i}."
    body = ca.DM(params.body_vector())
    B = np.array(input_matrix())
    npts = 2 * N + 1
    m_ratio = params.total_mass / design_mass  # the cost's weight; also in the impulse's (rough) guess
    mg = params.total_mass * params.g
    T = lay.var(pre + "T", 1, T0, 0.15, 2.0)
    X, U, LAM, A = [], [], [], []
    for j in range(npts):
        X.append(lay.var(f"{pre}x{j}", NX, X0[j], lbx, ubx))
        U.append(lay.var(f"{pre}u{j}", NU, 0.0, -spec.torque_limit, spec.torque_limit))
        LAM.append(lay.var(f"{pre}lam{j}", 2, [0.0, mg]))
        A.append(lay.var(f"{pre}ddq{j}", NQ, 0.0, -200.0, 200.0))
    dq_plus = lay.var(pre + "dq_plus", NQ, X0[0, NQ:][np.argsort(relabel_indices())])
    F = lay.var(pre + "impulse", 2, [0.0, 0.2 * params.total_mass * spec.speed * m_ratio])
    for j in range(npts):
        q, dq = X[j][:NQ], X[j][NQ:]
        lay.eq(f"{pre}dynamics@{j}", ca.mtimes(fam["D"](q, body), A[j]) + fam["cor_G"](q, dq, body)
               - ca.mtimes(B, U[j]) - ca.mtimes(fam["J1"](q, body).T, LAM[j]))
        lay.eq(f"{pre}holonomic@{j}", ca.mtimes(fam["J1"](q, body), A[j]) + fam["dJ1"](q, dq, body))
    h = T / N
    _hermite_simpson(lay, pre, X, A, h, N)
    cost = 0
    for k in range(N):
        j0, jm, j1 = 2 * k, 2 * k + 1, 2 * k + 2
        cost = cost + h / 6 * (ca.sumsqr(U[j0]) + 4 * ca.sumsqr(U[jm]) + ca.sumsqr(U[j1])) / m_ratio ** 2
    for j in range(0, npts, 2):
        y, dy = outputs(X[j][:NQ], X[j][NQ:], alpha_m, th_plus, th_minus)
        lay.eq(f"{pre}y@node{j // 2}", y)
        lay.eq(f"{pre}dy@node{j // 2}", dy)
    lay.eq(pre + "theta_plus", stance_leg_angle(X[0][:NQ]) - th_plus)
    lay.eq(pre + "theta_minus", stance_leg_angle(X[-1][:NQ]) - th_minus)
    for j in range(npts):
        q = X[j][:NQ]
        st, sw = fam["feet"](q, body)
        if 0 < j < npts - 1:
            lay.con(f"{pre}swing_height@{j}", sw[1] - st[1], spec.clearance if j == N else 0.0, np.inf)
        lay.con(f"{pre}normal_force@{j}", LAM[j][1], spec.min_normal_force, np.inf)
        lay.con(f"{pre}friction_cone@{j}", ca.vertcat(spec.mu * LAM[j][1] - LAM[j][0],
                                                      spec.mu * LAM[j][1] + LAM[j][0]), 0.0, np.inf)
        lay.con(f"{pre}theta_rate@{j}", stance_leg_rate(X[j]), spec.min_theta_rate, np.inf)
        if spec.max_hip_height is not None:
            lay.con(f"{pre}max_hip_height@{j}", q[IY], -np.inf, spec.max_hip_height)
    # -- the start: the stance foot at rest at the origin, sigma of the post-impact state
    q0, dq0 = X[0][:NQ], X[0][NQ:]
    st0, _ = fam["feet"](q0, body)
    lay.eq(pre + "stance_foot@start", st0)
    lay.eq(pre + "stance_foot_at_rest@start", ca.mtimes(fam["J1"](q0, body), dq0))
    qN, dqN = X[-1][:NQ], X[-1][NQ:]
    _, swN = fam["feet"](qN, body)
    # sigma is continuous through the impact about the touching foot (the impulse acts there)
    lay.eq(pre + "sigma@start", fam["sigma"](q0, dq0, st0, body) - fam["sigma"](qN, dqN, swN, body))
    E2 = fam["J2"](qN, body)
    lay.eq(pre + "impact_momentum", ca.mtimes(fam["D"](qN, body), dq_plus - dqN) - ca.mtimes(E2.T, F))
    lay.eq(pre + "impact_foot_at_rest", ca.mtimes(E2, dq_plus))
    lay.con(pre + "impulse_normal", F[1], 1e-3, np.inf)
    mu_f = spec.impulse_cone
    lay.con(pre + "impulse_cone", ca.vertcat(mu_f * F[1] - F[0], mu_f * F[1] + F[0]), 0.0, np.inf)
    v_trail = ca.mtimes(fam["J1"](qN, body), dq_plus)
    lay.con(pre + "trailing_foot_liftoff", v_trail[1], spec.min_liftoff_velocity, np.inf)
    if spec.held_torque_mu is not None:  # at the plant's actual post-impact state (off the surface by the defect)
        qa, dqa = relabel(qN, dq_plus, (swN[0], swN[1]))
        _held_torque_cone(lay, pre, spec, U[-1], fam["D"](qa, body), fam["cor_G"](qa, dqa, body),
                          fam["J1"](qa, body), fam["dJ1"](qa, dqa, body), B)
    return {"cost": cost, "prefix": pre, "params": params}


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
                  plants: Sequence[RabbitParams] = (), family: Mapping[str, Any] | None = None,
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
    plants : sequence of RabbitParams, optional
        A family's plants (masses, inertias, damping; the design's lengths and gravity): one gait whose
        constraints hold for every one of them and for ``params``.  Each plant has its own collocation
        points and step time along the same virtual constraints (see :func:`_plant_block` for its start); the
        cost is the mean over ``params`` and the plants, each plant's divided by the square of its total mass
        over the design model's (a plant s times heavier needs s times the torque: every plant weighs alike).  The
        design model ``params`` alone is periodic exactly, and the gait stores it.
    family : mapping, optional
        How ``plants`` were drawn (e.g. the family's text, the count and the seed), stored in the gait's
        ``solver["family"]`` with each plant's figures (``solver["plants"]``).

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
    plants = list(plants)
    for k, pl in enumerate(plants):
        if not isinstance(pl, RabbitParams):
            raise ValueError(f"plants[{k}] must be a RabbitParams (e.g. PlantSpec.apply(params)), got "
                             f"{type(pl).__name__}")
        changed = [f for f in ("l_torso", "l_femur", "l_tibia", "g") if getattr(pl, f) != getattr(params, f)]
        if changed:
            raise ValueError(f"plants[{k}] changes {', '.join(changed)}: a family's plants share the design model's "
                             "lengths and gravity (the virtual constraints fix the configuration along the step)")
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
    guess_T = float(initial.duration if initial is not None else guess["T"])
    T = lay.var("T", 1, guess_T, 0.15, 2.0)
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
    _hermite_simpson(lay, "", X, A, h, N)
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
    mu_f = spec.impulse_cone
    lay.con("impulse_cone", ca.vertcat(mu_f * F[1] - F[0], mu_f * F[1] + F[0]), 0.0, np.inf)
    v_trail = ca.mtimes(fn["J1"](qN), dq_plus)
    lay.con("trailing_foot_liftoff", v_trail[1], spec.min_liftoff_velocity, np.inf)
    q_new, dq_new = relabel(qN, dq_plus, (swN[0], swN[1]))
    lay.eq("periodicity", X[0] - ca.vertcat(q_new, dq_new))
    if spec.held_torque_mu is not None:
        q0, dq0 = X[0][:NQ], X[0][NQ:]
        _held_torque_cone(lay, "", spec, U[-1], fn["D"](q0), fn["cor_G"](q0, dq0), fn["J1"](q0),
                          fn["dJ1"](q0, dq0), B)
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
    # -- the family's plants: each its own orbit along the same virtual constraints
    fam = _family_functions() if plants else {}
    blocks = [_plant_block(lay, fam, i, p, spec, (alpha_m, th_plus, th_minus), X0, guess_T, N,
                           (np.r_[qlo, -vmax * np.ones(NQ)], np.r_[qhi, vmax * np.ones(NQ)]), params.total_mass)
              for i, p in enumerate(plants)]
    if blocks:  # the mean over the design model and the plants
        for blk in blocks:
            J = J + blk["cost"]
        J = J / L / (1 + len(blocks))
    else:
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
    solver_info: dict[str, Any] = {"status": status, "iterations": int(stats.get("iter_count", -1)),
                                   "solve_seconds": float(t_solve - t_build), "constraint_violation": viol,
                                   "build_seconds": float(t_build)}
    if plants:
        solver_info["family"] = dict(family or {})
        solver_info["plants"] = [_plant_figures(vals, blk, npts, L_opt) for blk in blocks]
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
        solver=solver_info,
        command=command, spec=spec.to_dict(),
    )
    return gait


def _plant_figures(vals: Mapping[str, np.ndarray], blk: Mapping[str, Any], npts: int,
                   step_length: float) -> dict[str, float]:
    """One plant's orbit in numbers: step time [s], speed [m/s], peak |u| [N m], the largest stance
    |lambda_t| / lambda_n and the impulse's |F_t| / F_n, the smallest normal force [N], the cost
    (1/L) int |u|^2 dt [N^2 m s], the impact-invariance defect: the largest entry of its relabelled
    post-impact velocity minus its start's (the projection) [rad/s or m/s]; with
    :attr:`GaitSpec.held_torque_mu`, the stance force's |lambda_t| / lambda_n and lambda_n [N] just after the
    impact under the held torques."""
    pre = blk["prefix"]
    X = np.array([vals[f"{pre}x{j}"] for j in range(npts)])
    U = np.array([vals[f"{pre}u{j}"] for j in range(npts)])
    lam = np.array([vals[f"{pre}lam{j}"] for j in range(npts)])
    T = float(vals[pre + "T"][0])
    F = vals[pre + "impulse"]
    dq_new = np.asarray(vals[pre + "dq_plus"])[relabel_indices()]
    N = (npts - 1) // 2
    h = T / N
    cost = sum(h / 6 * (U[2 * k] @ U[2 * k] + 4 * U[2 * k + 1] @ U[2 * k + 1] + U[2 * k + 2] @ U[2 * k + 2])
               for k in range(N))
    held = {}
    if pre + "held_lam" in vals:
        lam_h = vals[pre + "held_lam"]
        held = {"held_friction_ratio": float(abs(lam_h[0]) / lam_h[1]), "held_normal_force": float(lam_h[1])}
    return {"duration": T, "speed": step_length / T, "peak_torque": float(np.abs(U).max()),
            "stance_friction_ratio": float(np.max(np.abs(lam[:, 0]) / lam[:, 1])),
            "min_normal_force": float(lam[:, 1].min()),
            "impulse_friction_ratio": float(abs(F[0]) / F[1]),
            "cost": float(cost / step_length),
            "impact_invariance_defect": float(np.max(np.abs(dq_new - X[0, NQ:]))), **held}
