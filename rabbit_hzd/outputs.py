"""HZD virtual constraints: Bezier outputs in the stance-leg angle and their derivatives.

With the phase variable :math:`\\theta(q) = q_5 + q_1 + q_3/2` and the
normalized phase :math:`s = (\\theta - \\theta^+)/(\\theta^- - \\theta^+)`, the
outputs are

.. math::

    y(q) = H_0 q - h_d(s(q)), \\qquad H_0 q = [q_1, q_2, q_3, q_4],

with :math:`h_d` a Bezier curve whose coefficient matrix :math:`\\alpha` is
4 x (M+1) (rows q1..q4).  Then

.. math::

    \\dot y = \\frac{\\partial y}{\\partial q}\\dot q = \\dot q_a - h_d'(s)\\,\\dot s,
    \\qquad \\dot s = \\dot\\theta/(\\theta^- - \\theta^+).

Everything takes CasADi symbols (or DM) for ``q``, ``dq`` and for the gait
parameters, so the same expressions serve the gait optimizer (symbolic alpha)
and the compiled controller (alpha as a parameter input).
"""
from __future__ import annotations

from typing import Any

import casadi as ca

from .bezier import bezier, bezier_derivative
from .kinematics import IQ1, NQ, NU, stance_leg_angle

__all__ = ["phase", "phase_rate", "outputs", "output_jacobian", "theta_jacobian"]


def theta_jacobian() -> ca.DM:
    """Row vector c with theta = c q (1 x 7): the gradient of :func:`~rabbit_hzd.kinematics.stance_leg_angle`."""
    q = ca.SX.sym("q", NQ)
    return ca.densify(ca.evalf(ca.jacobian(stance_leg_angle(q), q)))


def phase(q: Any, theta_plus: Any, theta_minus: Any) -> Any:
    """Normalized phase s = (theta(q) - theta+)/(theta- - theta+) (0 at the start of a step)."""
    return (stance_leg_angle(q) - theta_plus) / (theta_minus - theta_plus)


def phase_rate(dq: Any, theta_plus: Any, theta_minus: Any) -> Any:
    """ds/dt = (dq5 + dq1 + dq3/2)/(theta- - theta+) [1/s] (theta is linear in q)."""
    return stance_leg_angle(dq) / (theta_minus - theta_plus)


def outputs(q: Any, dq: Any, alpha: Any, theta_plus: Any, theta_minus: Any) -> tuple[Any, Any]:
    """Outputs y (4) and their time derivative dy (4) as CasADi expressions.

    Parameters
    ----------
    q, dq : casadi.SX or MX or DM
        Configuration and velocity (7 each).
    alpha : array_like or casadi matrix
        Bezier coefficients, 4 x (M+1), rows q1..q4.
    theta_plus, theta_minus : scalar or casadi scalar
        Phase variable at the start and at the end of the step [rad].

    Returns
    -------
    y, dy : casadi column vectors (4)
    """
    s = phase(q, theta_plus, theta_minus)
    sdot = phase_rate(dq, theta_plus, theta_minus)
    qa = q[IQ1:IQ1 + NU]
    dqa = dq[IQ1:IQ1 + NU]
    hd = bezier(alpha, s)
    dhd = bezier_derivative(alpha, s, 1)
    return qa - hd, dqa - dhd * sdot


def output_jacobian(q: Any, alpha: Any, theta_plus: Any, theta_minus: Any) -> Any:
    """dy/dq (4 x 7): [0 0 I4 0] - h_d'(s) c/(theta- - theta+), c = dtheta/dq."""
    s = phase(q, theta_plus, theta_minus)
    dhd = bezier_derivative(alpha, s, 1)
    H0 = ca.DM.zeros(NU, NQ)
    for i in range(NU):
        H0[i, IQ1 + i] = 1.0
    return H0 - ca.mtimes(dhd, theta_jacobian()) / (theta_minus - theta_plus)
