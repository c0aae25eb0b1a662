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

from collections.abc import Callable
from typing import Any

import numpy as np

from rabbit_hzd.gait import Gait
from rabbit_hzd.kinematics import IQ1, IQ2, IQ3, IQ4, IQ5, NQ, NX
from rabbit_hzd.model import RabbitModel, check_vector
from rabbit_hzd.simulator import Simulator
from rabbit_hzd.states import StateProjectionError, project_to_stance
from rabbit_hzd.walking import WalkConfig

from .analysis import PoincareAnalysis, PoincareError, analyze

__all__ = ["COORDINATES", "MOTOR_COORDINATES", "PostImpactSection", "ReturnMap", "analyze_walking", "analyze_gait",
           "ACCURACY",
           "integrator_settings"]

COORDINATES = ("q1", "q2", "q3", "q5", "dq1", "dq2", "dq3", "dq4", "dq5")
"""Names of the independent coordinates on the post-impact surface."""

_Z_IDX = np.array([IQ1, IQ2, IQ3, IQ5, NQ + IQ1, NQ + IQ2, NQ + IQ3, NQ + IQ4, NQ + IQ5])


MOTOR_COORDINATES = ("tau1", "tau2", "tau3", "tau4")
"""The extra coordinates of a plant with an actuator lag: the motors' applied torques [N m]."""


class PostImpactSection:
    """Independent coordinates z (9) on RABBIT's post-impact surface.

    For a plant with an actuator lag the motors' torques are states too: ``reference`` then has
    18 entries and z 13 (:data:`COORDINATES` then :data:`MOTOR_COORDINATES`).

    Parameters
    ----------
    model : RabbitModel
        Geometry (and stance Jacobian) used to complete a state from z.
    reference : ndarray (14, or 18 with the motors' torques)
        A post-impact state; picks the branch of the closed-form swing-knee solution.
    """

    def __init__(self, model: RabbitModel, reference: np.ndarray) -> None:
        self.model = model
        ref = np.asarray(reference, float)
        self.n_motor = 4 if ref.shape == (NX + 4,) else 0
        self.reference = check_vector(ref, NX + self.n_motor, "reference")
        self.coordinates = COORDINATES + (MOTOR_COORDINATES if self.n_motor else ())
        """Names of the entries of z."""

    def to_coords(self, x: np.ndarray) -> np.ndarray:
        """z of a post-impact state x (14, or 18 with the motors' torques)."""
        x = np.asarray(x, float)
        return np.concatenate([x[_Z_IDX], x[NX:NX + self.n_motor]])

    def to_state(self, z: np.ndarray) -> np.ndarray:
        """Complete z to a post-impact state: swing foot on the ground, stance foot pinned and at rest.

        The completion is :func:`rabbit_hzd.states.project_to_stance` (the
        swing-knee branch nearest the reference state's).
        """
        z = check_vector(z, len(self.coordinates), "z")
        x = self.reference[:NX].copy()
        x[_Z_IDX] = z[:len(COORDINATES)]
        try:
            x = project_to_stance(self.model, x, reference=self.reference[:NX])
        except StateProjectionError as exc:
            raise PoincareError(f"{exc} (z = {z})") from None
        return np.concatenate([x, z[len(COORDINATES):]]) if self.n_motor else x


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
        if simulator.loop.nz != NX + section.n_motor:
            raise PoincareError(f"the section has {NX + section.n_motor} states but the simulator integrates "
                                f"{simulator.loop.nz}: with an actuator lag give the post-impact state with "
                                "the motors' torques (18 entries, e.g. a run's stats['final_state'])")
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
        if self.section.n_motor:  # the run ends at the impact: its final state is x+ with the motors'
            return self.section.to_coords(res.stats["final_state"])
        return self.section.to_coords(res.post_impact_states[0])


def analyze_walking(simulator: Simulator, x_guess: np.ndarray, *, tol: float = 1e-11,
                    **run_kwargs) -> tuple[PoincareAnalysis, Callable]:
    """Poincare analysis of the closed loop of ``simulator`` near post-impact state ``x_guess``.

    Returns the analysis and the :class:`ReturnMap` used.
    """
    section = PostImpactSection(simulator.plant, x_guess)
    P = ReturnMap(simulator, section, **run_kwargs)
    return analyze(P, section.to_coords(x_guess), tol=tol), P


ACCURACY: dict[str, dict[str, Any]] = {
    "default": {"method": "rk4"},
    "high": {"method": "dop853", "rtol": 1e-11, "atol": 1e-13},
}
"""Integrator presets of :func:`analyze_gait`: ``default`` is fixed-step RK4 at ``dt`` (what the
RL environment and the figures use); ``high`` is the adaptive Dormand-Prince 8(5,3) at rtol 1e-11
(about 2e-10 after 200 steps of the nominal gait; ``docs/benchmarks.md`` shows the eigenvalues
under both)."""


def integrator_settings(accuracy: str = "default", method: str | None = None, rtol: float | None = None,
                        atol: float | None = None) -> dict:
    """The :class:`~rabbit_hzd.walking.WalkConfig` integrator fields of a preset of :data:`ACCURACY`.

    ``method``, ``rtol`` and ``atol`` override the preset; ``rtol`` defaults to 1e-8 and
    ``atol`` to rtol/100.  Returns ``{"method", "rtol", "atol"}``.
    """
    if accuracy not in ACCURACY:
        raise ValueError(f"accuracy must be one of {tuple(ACCURACY)}, got {accuracy!r}")
    integ = dict(ACCURACY[accuracy])
    for key, value in (("method", method), ("rtol", rtol), ("atol", atol)):
        if value is not None:
            integ[key] = value
    integ.setdefault("rtol", 1e-8)
    integ.setdefault("atol", integ["rtol"] * 1e-2)
    return integ


def analyze_gait(gait: Gait, config: WalkConfig | None = None, *, warmup_steps: int = 30,
                 tol: float | None = None):
    """Walk ``warmup_steps`` to approach the orbit, then run the Poincare analysis.

    Parameters
    ----------
    gait : Gait
        The orbit the controller tracks (the warm-up starts at its x+).
    config : WalkConfig, optional
        Plant scale, controller specification (model, psi_a, torque limit, held correction)
        and integrator (:func:`integrator_settings` gives the presets of :data:`ACCURACY`);
        ``config.steps`` is ignored.
    warmup_steps : int
        Steps walked before the fixed-point search.
    tol : float, optional
        Newton's tolerance on ||P(z) - z||: default 1e-11 for RK4, whose fixed step makes P
        smooth in z, and 100 rtol for an adaptive method, whose step sequence changes with z
        and makes P(z) rough at the level of its tolerance (Newton cannot go below that).

    Returns
    -------
    (PoincareAnalysis or None, dict)
        ``None`` when no periodic orbit was found; the info dict names the integrator used
        (``method``, ``rtol``), the warm-up's outcome and Newton's tolerance.
    """
    import math
    from dataclasses import replace

    from rabbit_hzd.controllers import resolve
    from rabbit_hzd.gait import Gait as _Gait
    from rabbit_hzd.walking import build_closed_loop

    if not isinstance(gait, _Gait):
        raise TypeError(f"analyze_gait: gait must be a Gait (rabbit_hzd.gait.load_gait(name)), got "
                        f"{type(gait).__name__}")
    if tol is not None and (isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol)
                            or not 0 < tol < 1):
        raise ValueError(f"analyze_gait: tol must be a finite number in (0, 1) (Newton's tolerance on "
                         f"||P(z) - z||), got {tol!r}")
    if isinstance(warmup_steps, bool) or not isinstance(warmup_steps, int) or warmup_steps < 0:
        raise ValueError(f"analyze_gait: warmup_steps must be a whole number >= 0, got {warmup_steps!r}")
    config = config or WalkConfig()
    config = replace(config, controller=resolve(config.controller)[0])
    if config.controller.adaptive is not None:
        raise ValueError(f"{config.controller.base_name} (an estimated model) carries its estimate from step to "
                         "step: its return map is not a function of the robot's state alone (analyze the IO "
                         "controller, the oracle, a CLF-QP or an RL-enhanced one)")
    loop = build_closed_loop(gait, replace(config, steps=max(warmup_steps, 1)))
    warm = loop.run(steps=warmup_steps, record=False)
    info = {"warmup_steps_completed": warm.steps_completed, "warmup_stop_reason": warm.stop_reason,
            "method": config.method, "rtol": config.rtol if config.method != "rk4" else None}
    if warm.steps_completed < warmup_steps:
        info["error"] = f"the closed loop fell during warm-up: {warm.stop_reason} {warm.stop_detail}"
        return None, info
    try:
        newton_tol = tol if tol is not None else (
            1e-11 if config.method == "rk4" else max(1e-11, 100 * config.rtol))
        info["newton_tol"] = newton_tol
        # with an actuator lag the section holds the motors' torques too (the run ends at an impact)
        x_plus = warm.stats["final_state"] if loop.simulator.loop.nz > NX else warm.post_impact_states[-1]
        analysis, _ = analyze_walking(loop.simulator, x_plus, tol=newton_tol, **loop.run_kwargs())
    except PoincareError as exc:
        info["error"] = str(exc)
        return None, info
    return analysis, info
