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

from .params import RabbitParams

__all__ = [
    "IX", "IY", "IQ1", "IQ2", "IQ3", "IQ4", "IQ5", "NQ", "NX", "NU",
    "LINKS", "LinkGeometry", "link_angles", "link_geometry", "stance_leg_angle",
    "relabel_indices",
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


def _sin(v: Any) -> Any:
    return ca.sin(v)


def _cos(v: Any) -> Any:
    return ca.cos(v)


def link_angles(q: Any) -> tuple[Any, Any, Any, Any, Any]:
    """Absolute link angles (clockwise from the upward vertical) [rad].

    Returns ``(torso, stance_femur, stance_tibia, swing_femur, swing_tibia)``.
    """
    q1, q2, q3, q4, q5 = q[IQ1], q[IQ2], q[IQ3], q[IQ4], q[IQ5]
    return (q5, q5 + q1, q5 + q1 + q3, q5 + q2, q5 + q2 + q4)


def stance_leg_angle(q: Any) -> Any:
    """Stance-leg angle theta = q5 + q1 + q3/2 [rad] (the gait's phase variable)."""
    return q[IQ5] + q[IQ1] + 0.5 * q[IQ3]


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
        return (base[0] + dist * _sin(phi), base[1] + dist * _cos(phi))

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
                        angles=(th_t, th_f1, th_t1, th_f2, th_t2))


def relabel_indices() -> list[int]:
    """Permutation of q that swaps the stance and swing legs (q1<->q2, q3<->q4).

    ``q_new = q_old[relabel_indices()]``; applying it twice is the identity.
    """
    return [IX, IY, IQ2, IQ1, IQ4, IQ3, IQ5]
