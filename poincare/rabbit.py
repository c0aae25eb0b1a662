"""RABBIT's Poincare map on the post-impact surface, in independent coordinates.

Section S: states right after an impact (legs relabelled, stance foot at the
origin).  On S

* the stance foot is pinned at the origin, so the hip position (x, y) follows
  from the angles;
* the swing foot (the foot that just lifted) is on the ground, one holonomic
  relation among the angles, solved here for the swing knee q4 in closed form;
* the stance foot is at rest, so (dx, dy) follow from the angle rates.

That leaves n = 9 independent coordinates

    z = [q1, q2, q3, q5, dq1, dq2, dq3, dq4, dq5].

The map P: z -> z' simulates one closed-loop step from the state of z through
the next impact and reads the coordinates of the post-impact state.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from rabbit_hzd.kinematics import IQ1, IQ2, IQ3, IQ4, IQ5, IX, IY, NQ, NX
from rabbit_hzd.model import RabbitModel, check_vector
from rabbit_hzd.simulator import Simulator

from .analysis import PoincareAnalysis, PoincareError, analyze

__all__ = ["COORDINATES", "PostImpactSection", "ReturnMap", "analyze_walking"]

COORDINATES = ("q1", "q2", "q3", "q5", "dq1", "dq2", "dq3", "dq4", "dq5")
"""Names of the independent coordinates on the post-impact surface."""

_Z_IDX = np.array([IQ1, IQ2, IQ3, IQ5, NQ + IQ1, NQ + IQ2, NQ + IQ3, NQ + IQ4, NQ + IQ5])


class PostImpactSection:
    """Independent coordinates z (9) on RABBIT's post-impact surface.

    Parameters
    ----------
    model : RabbitModel
        Geometry (and stance Jacobian) used to complete a state from z.
    reference : ndarray (14)
        A post-impact state; picks the branch of the closed-form swing-knee solution.
    """

    def __init__(self, model: RabbitModel, reference: np.ndarray) -> None:
        self.model = model
        ref = check_vector(reference, NX, "reference")
        self._phi_ref = ref[IQ5] + ref[IQ2] + ref[IQ4]
        self.reference = ref

    def to_coords(self, x: np.ndarray) -> np.ndarray:
        """z of a post-impact state x (14)."""
        return np.asarray(x, float)[_Z_IDX].copy()

    def to_state(self, z: np.ndarray) -> np.ndarray:
        """Complete z to a post-impact state: swing foot on the ground, stance foot pinned and at rest."""
        z = check_vector(z, len(COORDINATES), "z")
        p = self.model.params
        q1, q2, q3, q5 = z[:4]
        a1, a3 = q5 + q1, q5 + q1 + q3
        hip = -np.array([p.l_femur * np.sin(a1) + p.l_tibia * np.sin(a3),
                         p.l_femur * np.cos(a1) + p.l_tibia * np.cos(a3)])
        knee_y = hip[1] + p.l_femur * np.cos(q5 + q2)
        c = -knee_y / p.l_tibia
        if abs(c) > 1:
            raise PoincareError(f"no swing-knee angle puts the swing foot on the ground for z = {z}")
        base = np.arccos(c)
        cands = np.array([base, -base])
        cands = cands + 2 * np.pi * np.round((self._phi_ref - cands) / (2 * np.pi))
        phi = cands[np.argmin(np.abs(cands - self._phi_ref))]
        q = np.array([hip[0], hip[1], q1, q2, q3, phi - q5 - q2, q5])
        dq = np.zeros(NQ)
        dq[[IQ1, IQ2, IQ3, IQ4, IQ5]] = z[4:]
        J = self.model.J_stance(q)
        dq[[IX, IY]] = -J[:, 2:] @ dq[2:]
        return np.concatenate([q, dq])


class ReturnMap:
    """P: z -> z', one closed-loop step of a :class:`~rabbit_hzd.simulator.Simulator`.

    Parameters
    ----------
    simulator : Simulator
        Plant + compiled feedback law.
    section : PostImpactSection
        Coordinates on S.
    **run_kwargs
        Passed to :meth:`Simulator.run` (``torque_limit``, ``hold``,
        ``control_period`` for a Python-callable / learned controller, ...).
    """

    def __init__(self, simulator: Simulator, section: PostImpactSection, **run_kwargs) -> None:
        self.simulator = simulator
        self.section = section
        self.run_kwargs = dict(run_kwargs)
        self.run_kwargs.setdefault("record", False)

    def __call__(self, z: np.ndarray) -> np.ndarray:
        x = self.section.to_state(z)
        res = self.simulator.run(x, max_steps=1, **self.run_kwargs)
        if res.steps_completed != 1:
            raise PoincareError(f"the step from z did not end in an admissible impact: "
                                f"{res.stop_reason} {res.stop_detail}")
        return self.section.to_coords(res.post_impact_states[0])


def analyze_walking(simulator: Simulator, x_guess: np.ndarray, *, tol: float = 1e-11,
                    **run_kwargs) -> tuple[PoincareAnalysis, Callable]:
    """Poincare analysis of the closed loop of ``simulator`` near post-impact state ``x_guess``.

    Returns the analysis and the :class:`ReturnMap` used.
    """
    section = PostImpactSection(simulator.plant, x_guess)
    P = ReturnMap(simulator, section, **run_kwargs)
    return analyze(P, section.to_coords(x_guess), tol=tol), P
