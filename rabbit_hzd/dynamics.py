"""Symbolic floating-base dynamics of RABBIT, derived once with CasADi SX.

The Lagrangian of the seven-coordinate model gives

.. math::

    D(q)\\ddot q + C(q,\\dot q)\\dot q + G(q) = B u + J(q)^\\top \\lambda,
    \\qquad J(q)\\ddot q + \\dot J(q,\\dot q)\\dot q = 0,

with :math:`D` the inertia matrix, :math:`C` built from the Christoffel symbols
(so :math:`\\dot D - 2C` is skew-symmetric), :math:`G = \\partial V/\\partial q`,
:math:`B = [0_{2\\times4}; I_4; 0_{1\\times4}]`, :math:`J` the Jacobian of the
stance-foot position and :math:`\\lambda` the ground reaction force on the stance
foot (world x, y; N).  The constrained dynamics are solved through an explicit
LDL^T factorization of D and the 2x2 Schur complement :math:`J D^{-1} J^\\top`,
which gives the control-affine form

.. math:: \\ddot q = f_0(x) + g_0(x) u, \\qquad \\lambda = \\lambda_0(x) + \\lambda_1(x) u

(``ddq_drift`` and ``ddq_gain``: the letter ``a`` is kept for the exponent of psi_a).

The rigid impact at swing-foot touchdown solves

.. math:: \\begin{bmatrix} D & -E_2^\\top \\\\ E_2 & 0 \\end{bmatrix}
          \\begin{bmatrix} \\dot q^+ \\\\ F \\end{bmatrix} =
          \\begin{bmatrix} D \\dot q^- \\\\ 0 \\end{bmatrix}

(:math:`E_2` the swing-foot Jacobian, F the impulse in N s), followed by leg
relabelling and re-centring x at the new stance foot.

Everything here is symbolic; :class:`rabbit_hzd.model.RabbitModel` turns it into
compiled functions.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import casadi as ca

from .kinematics import IQ1, NQ, NU, link_geometry, relabel
from .params import BODY_FIELDS, N_BODY, RabbitParams

__all__ = [
    "SymbolicRabbit", "derive", "ldl_solve", "input_matrix", "impact_expressions",
    "angular_momentum_about", "runtime_model",
]


def input_matrix() -> ca.DM:
    """Actuation matrix B (7x4): torques act on q1..q4 (rows x, y, q1..q4, q5)."""
    B = ca.DM.zeros(NQ, NU)
    for i in range(NU):
        B[IQ1 + i, i] = 1.0
    return B


def ldl_solve(A: ca.SX, rhs: ca.SX) -> ca.SX:
    """Solve ``A X = rhs`` for symmetric positive-definite ``A`` by an unpivoted LDL^T.

    Written out element by element so the generated code is a short straight
    line (about n^3/6 multiplications) instead of a generic symbolic QR.
    """
    n = A.shape[0]
    L: list[list[Any]] = [[None] * n for _ in range(n)]
    d: list[Any] = [None] * n
    for j in range(n):
        dj = A[j, j]
        for k in range(j):
            dj = dj - L[j][k] * L[j][k] * d[k]
        d[j] = dj
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k] * d[k]
            L[i][j] = s / dj
    cols = []
    for c in range(rhs.shape[1]):
        z: list[Any] = [None] * n
        for i in range(n):
            s = rhs[i, c]
            for k in range(i):
                s = s - L[i][k] * z[k]
            z[i] = s
        w = [z[i] / d[i] for i in range(n)]
        xs: list[Any] = [None] * n
        for i in reversed(range(n)):
            s = w[i]
            for k in range(i + 1, n):
                s = s - L[k][i] * xs[k]
            xs[i] = s
        cols.append(ca.vertcat(*xs))
    return ca.horzcat(*cols)


def _inv2(S: ca.SX) -> ca.SX:
    det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
    return ca.vertcat(ca.horzcat(S[1, 1], -S[0, 1]), ca.horzcat(-S[1, 0], S[0, 0])) / det


@dataclass(frozen=True)
class SymbolicRabbit:
    """Symbolic expressions of the RABBIT model (CasADi SX), derived by :func:`derive`."""

    params: RabbitParams | None
    """Parameters baked in as constants, or None for the run-time form (``body`` a symbol)."""
    body: ca.SX | None
    """The body vector symbol (:data:`~rabbit_hzd.params.BODY_FIELDS`) of the run-time form, else None."""
    body_values: tuple
    """The body vector's entries as they enter the expressions (symbols or numbers)."""
    q: ca.SX
    """Generalized coordinates (7)."""
    dq: ca.SX
    """Generalized velocities (7)."""
    u: ca.SX
    """Joint torques (4) [N m]."""
    D: ca.SX
    """Inertia matrix (7x7)."""
    C: ca.SX
    """Coriolis/centrifugal matrix (7x7), Christoffel form."""
    coriolis: ca.SX
    """Coriolis/centrifugal vector C(q, dq) dq (7), computed as dD/dt dq - dT/dq."""
    G: ca.SX
    """Gravity vector (7)."""
    B: ca.DM
    """Actuation matrix (7x4)."""
    J_stance: ca.SX
    """Stance-foot Jacobian (2x7)."""
    dJdq_stance: ca.SX
    """dJ/dt * dq of the stance foot (2)."""
    J_swing: ca.SX
    """Swing-foot Jacobian (2x7)."""
    dJdq_swing: ca.SX
    """dJ/dt * dq of the swing foot (2)."""
    stance_foot: ca.SX
    """Stance-foot position (2)."""
    swing_foot: ca.SX
    """Swing-foot position (2)."""
    swing_velocity: ca.SX
    """Swing-foot velocity (2)."""
    kinetic: ca.SX
    """Kinetic energy [J]."""
    potential: ca.SX
    """Potential energy [J] (zero at y = 0)."""
    ddq_drift: ca.SX
    """Drift of the constrained accelerations, ddq = ddq_drift + ddq_gain u (7)."""
    ddq_gain: ca.SX
    """Input matrix of the constrained accelerations (7x4)."""
    lam0: ca.SX
    """Drift of the stance contact force, lambda = lam0 + lam1 u (2)."""
    lam1: ca.SX
    """Input matrix of the stance contact force (2x4)."""
    points: ca.SX
    """Stick-figure points (2x6): hip, head, stance knee, stance foot, swing knee, swing foot."""
    com: ca.SX
    """Whole-body centre of mass (2)."""

    @property
    def x(self) -> ca.SX:
        """State x = [q; dq] (14)."""
        return ca.vertcat(self.q, self.dq)

    @property
    def inputs(self) -> list[ca.SX]:
        """The parameter inputs of a function of these expressions: ``[body]`` or ``[]``."""
        return [] if self.body is None else [self.body]


_LINK_TYPE = (0, 1, 2, 1, 2)
"""Link type of each of :data:`~rabbit_hzd.kinematics.LINKS`: 0 torso, 1 femur, 2 tibia."""


def _link_terms(q, dq, b):
    """Per link: (proximal joint position, its velocity, angle, rate, m, m c, J), body entries ``b``.

    With the link's COM at distance c along ``e = (sin phi, cos phi)`` from its proximal joint
    ``p_j``: ``p_c = p_j + c e`` and ``v_c = v_j + c w e'`` (``e' = (cos phi, -sin phi)``), so
    its kinetic energy ``m |v_c|^2 / 2 + I w^2 / 2`` is
    ``m |v_j|^2 / 2 + (m c) w (v_j . e') + (I + m c^2) w^2 / 2``: linear in (m, m c, J).
    """
    P = dict(zip(BODY_FIELDS, b))
    lengths = SimpleNamespace(l_torso=P["l_torso"], l_femur=P["l_femur"], l_tibia=P["l_tibia"],
                              c_torso=0.0, c_femur=0.0, c_tibia=0.0)
    geo = link_geometry(q, lengths)
    out = []
    for k, (pj, phi) in enumerate(zip(geo.proximal, geo.angles)):
        i = _LINK_TYPE[k]
        pj = ca.vertcat(*pj)
        out.append((pj, ca.jtimes(pj, q, dq), phi, ca.jtimes(phi, q, dq), b[i], b[3 + i], b[6 + i]))
    return geo, out


def derive(params: RabbitParams | None = None) -> SymbolicRabbit:
    """Derive D, C, G, B, J, dJ*dq, energies and the constrained dynamics.

    Parameters
    ----------
    params : RabbitParams, optional
        Model parameters entering the expressions as numeric constants (for a symbolic use of
        one model, e.g. the gait optimizer's NLP).  None (default): the run-time form, in which
        the body vector (:meth:`RabbitParams.body_vector`) is the symbol ``body``, the input of
        every compiled function.

    Returns
    -------
    SymbolicRabbit
    """
    q = ca.SX.sym("q", NQ)
    dq = ca.SX.sym("dq", NQ)
    u = ca.SX.sym("u", NU)
    if params is None:
        body = ca.SX.sym("body", N_BODY)
        b: tuple[Any, ...] = tuple(body[i] for i in range(N_BODY))
    else:
        body = None
        b = tuple(float(v) for v in params.body_vector())
    P = dict(zip(BODY_FIELDS, b))
    numeric = body is None
    geo, links = _link_terms(q, dq, b)

    kinetic: Any = 0
    potential: Any = 0
    for pj, vj, phi, w, m, mc, J in links:
        e_rate = ca.vertcat(ca.cos(phi), -ca.sin(phi))
        kinetic = kinetic + 0.5 * m * ca.dot(vj, vj) + mc * w * ca.dot(vj, e_rate) + 0.5 * J * w * w
        potential = potential + P["g"] * (m * pj[1] + mc * ca.cos(phi))
    if not (numeric and P["rotor_reflected"] == 0.0):
        for i in range(NU):
            kinetic = kinetic + 0.5 * P["rotor_reflected"] * dq[IQ1 + i] ** 2

    D = ca.hessian(kinetic, dq)[0]
    # Christoffel symbols: C_kj = sum_i 1/2 (dD_kj/dq_i + dD_ki/dq_j - dD_ij/dq_k) dq_i
    dD = [ca.jacobian(D[:, j], q) for j in range(NQ)]  # dD[j][k, i] = dD_kj / dq_i
    C = ca.SX.zeros(NQ, NQ)
    for k in range(NQ):
        for j in range(NQ):
            c: Any = 0
            for i in range(NQ):
                c = c + 0.5 * (dD[j][k, i] + dD[i][k, j] - dD[j][i, k]) * dq[i]
            C[k, j] = c
    G = ca.gradient(potential, q)
    B = input_matrix()

    stance = ca.vertcat(*geo.stance_foot)
    swing = ca.vertcat(*geo.swing_foot)
    J1 = ca.jacobian(stance, q)
    J2 = ca.jacobian(swing, q)
    dJdq1 = ca.jtimes(ca.mtimes(J1, dq), q, dq)
    dJdq2 = ca.jtimes(ca.mtimes(J2, dq), q, dq)

    # Coriolis/centrifugal vector C dq = dD/dt dq - dT/dq: the same vector as the
    # Christoffel matrix times dq (tested), but about a third of the operations
    coriolis = ca.jtimes(ca.mtimes(D, dq), q, dq) - ca.gradient(kinetic, q)
    # constrained stance dynamics in control-affine form
    tau0 = -coriolis - G
    if not (numeric and P["joint_damping"] == 0.0):  # viscous joint friction -b dq_a, through B
        tau0 = tau0 - ca.mtimes(ca.SX(B), P["joint_damping"] * dq[IQ1:IQ1 + NU])
    Y = ldl_solve(D, ca.horzcat(tau0, ca.SX(B), J1.T))
    Y0, Yb, YJ = Y[:, 0], Y[:, 1:1 + NU], Y[:, 1 + NU:]
    Sinv = _inv2(ca.mtimes(J1, YJ))
    lam0 = -ca.mtimes(Sinv, dJdq1 + ca.mtimes(J1, Y0))
    lam1 = -ca.mtimes(Sinv, ca.mtimes(J1, Yb))
    ddq_drift = Y0 + ca.mtimes(YJ, lam0)
    ddq_gain = Yb + ca.mtimes(YJ, lam1)

    pts = ca.horzcat(*[ca.vertcat(*pt) for pt in (geo.hip, geo.head, geo.stance_knee,
                                                   geo.stance_foot, geo.swing_knee, geo.swing_foot)])
    # whole-body COM: sum_i (m_i p_j + (m c)_i e_i) / sum_i m_i
    mtot = sum(m for *_, m, _, _ in links)
    first: Any = sum(m * pj + mc * ca.vertcat(ca.sin(phi), ca.cos(phi)) for pj, _, phi, _, m, mc, _ in links)
    com = first / mtot
    return SymbolicRabbit(
        params=params, body=body, body_values=b, q=q, dq=dq, u=u, D=D, C=C, coriolis=coriolis, G=G, B=B,
        J_stance=J1, dJdq_stance=dJdq1, J_swing=J2, dJdq_swing=dJdq2,
        stance_foot=stance, swing_foot=swing, swing_velocity=ca.mtimes(J2, dq),
        kinetic=kinetic, potential=potential, ddq_drift=ddq_drift, ddq_gain=ddq_gain, lam0=lam0, lam1=lam1,
        points=pts, com=com,
    )


@functools.lru_cache(maxsize=1)
def runtime_model() -> SymbolicRabbit:
    """``derive()``, the run-time form, derived once per process (its symbols are shared by the
    compiled functions built from it; derivation takes about 0.15 s)."""
    return derive()


def impact_expressions(sym: SymbolicRabbit) -> dict[str, ca.SX]:
    """Symbolic rigid impact map at swing-foot touchdown, with relabelling.

    Returns a dict with ``x_plus`` (relabelled, re-centred post-impact state,
    14), ``impulse`` (F, 2, N s, on the touching foot in world axes),
    ``dq_plus`` (post-impact velocity before relabelling, 7) and
    ``trailing_velocity`` (velocity of the old stance foot just after impact, 2).
    """
    q, dq, D = sym.q, sym.dq, sym.D
    E2 = sym.J_swing
    Y = ldl_solve(D, E2.T)
    F = -ca.mtimes(_inv2(ca.mtimes(E2, Y)), ca.mtimes(E2, dq))
    dq_plus = dq + ca.mtimes(Y, F)
    q_new, dq_new = relabel(q, dq_plus, (sym.swing_foot[0], sym.swing_foot[1]))
    return {
        "x_plus": ca.vertcat(q_new, dq_new),
        "impulse": F,
        "dq_plus": dq_plus,
        "trailing_velocity": ca.mtimes(sym.J_stance, dq_plus),
    }


def angular_momentum_about(sym: SymbolicRabbit, point: ca.SX) -> ca.SX:
    """Angular momentum of the whole robot about a world point (clockwise positive) [kg m^2/s].

    Per link, with ``r = p_j - point`` from the point to the proximal joint and the planar cross
    product ``a x b = a_x b_y - a_y b_x``:
    ``H = -m (r x v_j) - (m c) (w (r x e') + e x v_j) + J w`` (``m (r_c x v_c) + I w`` written
    in the body vector's entries).  Public diagnostic (exported as
    :meth:`RabbitModel.angular_momentum`); the controller and simulator do not use it, the
    impact tests do (conservation about the impact point).
    """
    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]

    _, links = _link_terms(sym.q, sym.dq, sym.body_values)
    h: Any = 0
    for pj, vj, phi, w, m, mc, J in links:
        r = pj - point
        e = ca.vertcat(ca.sin(phi), ca.cos(phi))
        e_rate = ca.vertcat(ca.cos(phi), -ca.sin(phi))
        h = h - m * cross(r, vj) - mc * (w * cross(r, e_rate) + cross(e, vj)) + J * w
    return h
