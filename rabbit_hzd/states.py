"""Consistent stance states: projection onto the stance constraint, perturbed starts.

A state of the stance phase is *consistent* when the stance foot is on the
ground at the origin and at rest (the holonomic stance constraint and its
velocity form, :math:`J_{st}(q)\\dot q = 0`).  A state right after an impact
additionally has the swing foot (the foot that just lifted) on the ground and
moving up.  A perturbed post-impact state -- a start state drawn around a gait's
x+ for training, a Poincare-map argument -- must be projected back onto these
relations, or the simulation starts from a robot whose feet are in the ground
or sliding.  This module does it once for the whole package.

Geometry follows ``shared/rabbit-model-card.md`` through :mod:`rabbit_hzd.kinematics`
(:func:`~rabbit_hzd.kinematics.hip_from_stance_foot`, :func:`~rabbit_hzd.kinematics.link_geometry`).
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .kinematics import IQ1, IQ2, IQ3, IQ4, IQ5, IX, IY, NQ, NX, hip_from_stance_foot, link_geometry
from .model import RabbitModel, check_vector

__all__ = ["project_to_stance", "project_velocity", "perturb_post_impact", "parse_sigma",
           "standing_state", "StateProjectionError"]


class StateProjectionError(ValueError):
    """No consistent state exists near the one given (e.g. the swing foot cannot reach the ground)."""


def project_to_stance(model: RabbitModel, x, *, swing_on_ground: bool = True,
                      reference=None) -> np.ndarray:
    """Project a state onto the stance constraint (and the post-impact surface).

    Keeps the joint angles q1, q2, q3, q5 and all joint rates dq1..dq5 of ``x``
    and sets

    * the hip position (x, y) so that the stance foot is at the origin;
    * with ``swing_on_ground``, the swing knee q4 so that the swing foot is on
      the ground (closed form; of the two solutions, the one whose absolute
      swing-tibia angle q5 + q2 + q4 is nearest that of ``reference``);
    * the hip velocity (dx, dy) so that the stance foot is at rest:
      (dx, dy) = -J_st[:, 2:] dq[2:].

    Parameters
    ----------
    model : RabbitModel
        Geometry and stance Jacobian.
    x : array_like (14)
        State to project (its x, y, dx, dy and, with ``swing_on_ground``, q4 are
        overwritten).
    swing_on_ground : bool
        Also put the swing foot on the ground (post-impact surface).
    reference : array_like (14), optional
        Picks the branch of the swing-knee solution (default: ``x`` itself).

    Returns
    -------
    ndarray (14)
        The consistent state.

    Raises
    ------
    StateProjectionError
        If no swing-knee angle puts the swing foot on the ground.
    """
    x = check_vector(x, NX, "x").copy()
    ref = x if reference is None else check_vector(reference, NX, "reference")
    p = model.params
    q1, q2, q3, q5 = x[IQ1], x[IQ2], x[IQ3], x[IQ5]
    hip = hip_from_stance_foot(x[:NQ], p)
    x[IX], x[IY] = hip
    if swing_on_ground:
        knee_y = link_geometry(x[:NQ], p).swing_knee[1]
        c = -knee_y / p.l_tibia
        if abs(c) > 1:
            raise StateProjectionError(
                f"no swing-knee angle puts the swing foot on the ground (swing knee at height "
                f"{knee_y:.4f} m, tibia {p.l_tibia} m) for q1, q2, q3, q5 = "
                f"{np.round([q1, q2, q3, q5], 4).tolist()}")
        phi_ref = ref[IQ5] + ref[IQ2] + ref[IQ4]
        base = np.arccos(c)
        cands = np.array([base, -base])
        cands = cands + 2 * np.pi * np.round((phi_ref - cands) / (2 * np.pi))
        phi = cands[np.argmin(np.abs(cands - phi_ref))]
        x[IQ4] = phi - q5 - q2
    J = model.J_stance(x[:NQ])
    x[NQ + IX:NQ + IY + 1] = -J[:, 2:] @ x[NQ + 2:]
    return x


def project_velocity(model: RabbitModel, q, dq) -> np.ndarray:
    r"""Velocities consistent with a pinned stance foot: the orthogonal projection onto ker J_st(q).

    :math:`\dot q \mapsto \dot q - J^+ J \dot q` with :math:`J = J_{st}(q)` (2 x 7) and
    :math:`J^+` its pseudo-inverse: the nearest (Euclidean) velocity with :math:`J\dot q = 0`.
    Unlike :func:`project_to_stance` it changes every rate, not only the hip's.

    Parameters
    ----------
    model : RabbitModel
        Supplies the stance Jacobian.
    q : array_like (7)
        Configuration.
    dq : array_like (7)
        Velocities to project [rad/s, m/s].

    Returns
    -------
    ndarray (7)
    """
    q = check_vector(q, NQ, "q")
    dq = check_vector(dq, NQ, "dq")
    J = model.J_stance(q)
    return dq - np.linalg.pinv(J) @ (J @ dq)


def perturb_post_impact(model: RabbitModel, x_plus, sigma, rng: np.random.Generator, *,
                        max_tries: int = 100, accept: Callable[[np.ndarray], str] | None = None,
                        ) -> np.ndarray:
    """A random consistent post-impact state around ``x_plus``.

    Adds independent Gaussian noise to the joint angles q1, q2, q3, q5 (std
    ``sigma[0]`` [rad]) and the joint rates dq1..dq5 (std ``sigma[1]``
    [rad/s]), then :func:`project_to_stance` with the swing foot on the
    ground (q4 follows from the other angles).  Draws in which the swing foot
    would not lift off (vertical velocity <= 0) or cannot reach the ground are
    rejected and redrawn, and so are draws that ``accept`` refuses (e.g. a
    stance force outside the friction cone under the controller's torque).

    Parameters
    ----------
    model : RabbitModel
        Geometry.
    x_plus : array_like (14)
        Post-impact state to perturb (e.g. a gait's x+).
    sigma : float or (float, float)
        Standard deviations (angles [rad], rates [rad/s]); one number for both.
    rng : numpy.random.Generator
        Source of the noise (seeded by the caller).
    max_tries : int
        Give up after this many rejected draws.
    accept : callable x -> str, optional
        Further check of a projected draw: returns "" to accept it, or the
        reason it is refused.

    Returns
    -------
    ndarray (14)

    Raises
    ------
    StateProjectionError
        If ``max_tries`` draws were all rejected (sigma too large).
    """
    x_plus = check_vector(x_plus, NX, "x_plus")
    s_ang, s_rate = parse_sigma(sigma)
    if s_ang == 0 and s_rate == 0:
        return project_to_stance(model, x_plus, reference=x_plus)
    last = ""
    for _ in range(int(max_tries)):
        x = x_plus.copy()
        x[[IQ1, IQ2, IQ3, IQ5]] += s_ang * rng.standard_normal(4)
        x[[NQ + IQ1, NQ + IQ2, NQ + IQ3, NQ + IQ4, NQ + IQ5]] += s_rate * rng.standard_normal(5)
        try:
            x = project_to_stance(model, x, reference=x_plus)
        except StateProjectionError as exc:
            last = str(exc)
            continue
        if not model.swing_foot_velocity(x)[1] > 0:
            last = "the swing foot would not lift off"
            continue
        last = accept(x) if accept is not None else ""
        if not last:
            return x
    raise StateProjectionError(f"no admissible perturbed post-impact state in {max_tries} draws "
                               f"with sigma = {sigma!r} ({last}); use a smaller sigma")


def parse_sigma(sigma) -> tuple[float, float]:
    """(angle, rate) standard deviations from a number or a pair; ValueError otherwise."""
    arr = np.atleast_1d(np.asarray(sigma, dtype=float))
    if arr.shape not in ((1,), (2,)) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"sigma must be a non-negative number or a pair (angles [rad], rates "
                         f"[rad/s]), got {sigma!r}")
    return (float(arr[0]), float(arr[-1]))


def standing_state(model: RabbitModel) -> np.ndarray:
    """A state at rest on the stance leg: swing leg lifted forward, torso leaning slightly forward.

    The stance foot is at the origin and all velocities are zero (used by the joint-PD demo
    and the simulator benchmarks as a start that is not on any gait).
    """
    q = np.array([0.0, 0.0, np.pi - 0.1, np.pi - 0.45, 0.05, 0.5, 0.1])
    stance, _ = model.foot_positions(q)
    q[:2] -= stance
    return np.r_[q, np.zeros(NQ)]
