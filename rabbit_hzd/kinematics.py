"""Planar kinematics of RABBIT, written once for numbers and CasADi symbols alike.

Conventions (``shared/rabbit-model-card.md``): world x forward, y up; angles
positive clockwise; q = [x, y, q1, q2, q3, q4, q5] with (x, y) the hip, q5 the
absolute torso angle from the upward vertical, q1/q2 the stance/swing femur
angles relative to the torso axis and q3/q4 the stance/swing knee angles.  A
link whose absolute angle is phi (clockwise from up) points along
``(sin phi, cos phi)``.

Absolute link angles: torso q5, stance femur q5 + q1, stance tibia
q5 + q1 + q3, swing femur q5 + q2, swing tibia q5 + q2 + q4.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .params import RabbitParams

__all__ = [
    "IX", "IY", "IQ1", "IQ2", "IQ3", "IQ4", "IQ5", "NQ", "NX", "NU",
    "LINKS", "LinkGeometry", "link_angles", "link_geometry", "stance_leg_angle", "stance_leg_rate",
    "relabel_indices", "relabel", "hip_from_stance_foot",
]

IX, IY, IQ1, IQ2, IQ3, IQ4, IQ5 = range(7)
NQ = 7
"""Number of generalized coordinates."""
NX = 14
"""Dimension of the state x = [q, dq]."""
NU = 4
"""Number of actuators (stance hip, swing hip, stance knee, swing knee)."""

LINKS = ("torso", "stance_femur", "stance_tibia", "swing_femur", "swing_tibia")
"""Link names, in the order used by :func:`link_geometry`."""


def link_angles(q: Any) -> tuple[Any, Any, Any, Any, Any]:
    """Absolute link angles (clockwise from the upward vertical) [rad].

    Returns ``(torso, stance_femur, stance_tibia, swing_femur, swing_tibia)``.
    """
    q1, q2, q3, q4, q5 = q[IQ1], q[IQ2], q[IQ3], q[IQ4], q[IQ5]
    return (q5, q5 + q1, q5 + q1 + q3, q5 + q2, q5 + q2 + q4)


def stance_leg_angle(q: Any) -> Any:
    r"""Stance-leg angle :math:`\theta = q_5 + q_1 + q_3/2` [rad], the gait's phase variable.

    The one place the phase variable is written down (its gradient, where code needs
    it, is :func:`rabbit_hzd.outputs.theta_jacobian`, derived from this function).

    Parameters
    ----------
    q : sequence, numpy.ndarray or casadi expression
        Generalized coordinates (7), or anything indexed like them along its *first*
        axis: a state x = [q, dq] (14) or a (7, N) / (14, N) array of N configurations
        or states (pass ``X.T`` for an (N, 14) array such as ``gait.nodes_x``).

    Returns
    -------
    float, numpy.ndarray or casadi expression
    """
    return q[IQ5] + q[IQ1] + 0.5 * q[IQ3]


def stance_leg_rate(x: Any) -> Any:
    r"""Rate :math:`\dot\theta = \dot q_5 + \dot q_1 + \dot q_3/2` [rad/s] of a state x = [q, dq].

    ``x`` is a state (14) or a (14, N) array of states (``X.T`` for an (N, 14) array).
    """
    return stance_leg_angle(x[NQ:])


@dataclass(frozen=True)
class LinkGeometry:
    """Positions of the joints, feet and link centres of mass (world frame)."""

    hip: tuple[Any, Any]
    """Hip joint (x, y)."""
    head: tuple[Any, Any]
    """Distal end of the torso (x, y)."""
    stance_knee: tuple[Any, Any]
    """Stance knee (x, y)."""
    stance_foot: tuple[Any, Any]
    """Stance foot (x, y)."""
    swing_knee: tuple[Any, Any]
    """Swing knee (x, y)."""
    swing_foot: tuple[Any, Any]
    """Swing foot (x, y)."""
    com: tuple[tuple[Any, Any], ...]
    """Centres of mass of the links in :data:`LINKS` order."""
    angles: tuple[Any, ...]
    """Absolute link angles in :data:`LINKS` order."""
    proximal: tuple[tuple[Any, Any], ...] = ()
    """The proximal joint of each link in :data:`LINKS` order (hip, hip, stance knee, hip, swing knee)."""


def link_geometry(q: Any, p: RabbitParams) -> LinkGeometry:
    """Joint, foot and COM positions for configuration ``q``.

    Parameters
    ----------
    q : sequence or casadi.SX
        Generalized coordinates (7,).
    p : RabbitParams
        Geometry (lengths and COM offsets).
    """
    th_t, th_f1, th_t1, th_f2, th_t2 = link_angles(q)
    hx, hy = q[IX], q[IY]

    def along(base, phi, dist):
        return (base[0] + dist * ca.sin(phi), base[1] + dist * ca.cos(phi))

    hip = (hx, hy)
    head = along(hip, th_t, p.l_torso)
    k1 = along(hip, th_f1, p.l_femur)
    f1 = along(k1, th_t1, p.l_tibia)
    k2 = along(hip, th_f2, p.l_femur)
    f2 = along(k2, th_t2, p.l_tibia)
    com = (
        along(hip, th_t, p.c_torso),
        along(hip, th_f1, p.c_femur),
        along(k1, th_t1, p.c_tibia),
        along(hip, th_f2, p.c_femur),
        along(k2, th_t2, p.c_tibia),
    )
    return LinkGeometry(hip=hip, head=head, stance_knee=k1, stance_foot=f1,
                        swing_knee=k2, swing_foot=f2, com=com,
                        angles=(th_t, th_f1, th_t1, th_f2, th_t2), proximal=(hip, hip, k1, hip, k2))


def relabel_indices() -> list[int]:
    """Permutation of q that swaps the stance and swing legs (q1<->q2, q3<->q4).

    ``q_new = q_old[relabel_indices()]``; applying it twice is the identity.
    """
    return [IX, IY, IQ2, IQ1, IQ4, IQ3, IQ5]


def hip_from_stance_foot(q: Any, p: RabbitParams) -> tuple[Any, Any]:
    r"""Hip position (x, y) [m] that puts the stance foot at the origin, from the joint angles.

    :math:`(x, y) = -l_f(\sin a_f, \cos a_f) - l_t(\sin a_t, \cos a_t)` with the stance femur
    and tibia angles :math:`a_f = q_5 + q_1`, :math:`a_t = a_f + q_3` (the hip entries of ``q``
    are ignored).

    Parameters
    ----------
    q : numpy.ndarray or casadi expression
        Configuration (7), indexed along its *first* axis like :func:`stance_leg_angle`: a
        state (14) or a (7, N) array of configurations works too.
    p : RabbitParams
        Link lengths.
    """
    numeric = isinstance(q, np.ndarray)
    sin, cos = (np.sin, np.cos) if numeric else (ca.sin, ca.cos)
    a_f = q[IQ5] + q[IQ1]
    a_t = a_f + q[IQ3]
    return (-(p.l_femur * sin(a_f) + p.l_tibia * sin(a_t)),
            -(p.l_femur * cos(a_f) + p.l_tibia * cos(a_t)))


def relabel(q: Any, dq: Any, foot: tuple[Any, Any]) -> tuple[Any, Any]:
    r"""Swap the legs and re-centre at the new stance foot: the coordinate part of the impact map.

    :math:`q^+ = R q^-` with the hip moved to :math:`(x - x_f, y - y_f)` (``foot`` the
    touching swing foot, which becomes the stance foot at the origin), and
    :math:`\dot q^+_{new} = R \dot q^+`, R the permutation of :func:`relabel_indices`.

    Parameters
    ----------
    q : casadi expression or numpy array
        Pre-impact configuration (7).
    dq : casadi expression or numpy array
        Post-impact velocity before relabelling (7).
    foot : tuple
        Position of the touching foot (x, y) in the same frame as ``q``.

    Returns
    -------
    q_new, dq_new
        CasADi column vectors for CasADi input, numpy arrays otherwise.
    """
    perm = relabel_indices()
    if isinstance(q, (ca.SX, ca.MX, ca.DM)) or isinstance(dq, (ca.SX, ca.MX, ca.DM)):
        q_new = ca.vertcat(*[q[i] for i in perm])
        q_new[IX] = q[IX] - foot[0]
        q_new[IY] = q[IY] - foot[1]
        return q_new, ca.vertcat(*[dq[i] for i in perm])
    q = np.asarray(q, dtype=float)
    q_new = q[perm].copy()
    q_new[IX] = q[IX] - foot[0]
    q_new[IY] = q[IY] - foot[1]
    return q_new, np.asarray(dq, dtype=float)[perm].copy()
