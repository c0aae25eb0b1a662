"""Generic Poincare-map analysis: fixed point, finite-difference Jacobian, eigenvalues.

Everything here works on any return map ``P: R^n -> R^n`` given as a Python
callable; :mod:`poincare.rabbit` supplies RABBIT's map in independent
coordinates of the post-impact surface.

* :func:`fixed_point`: Newton's method on r(z) = P(z) - z with the Jacobian by
  central differences, stopping on the residual ||r||_inf.
* :func:`jacobian_fd`: central differences, (P(z + h e_i) - P(z - h e_i)) / 2h,
  with a relative step ``h * max(1, |z_i|)``.
* :func:`step_size_study`: Jacobians for a ladder of steps and the change
  between neighbours; the chosen step minimizes that change (truncation error
  falls with h, round-off and event-location noise grow as h shrinks).
* :func:`analyze`: all of it; local exponential stability iff every
  |lambda| < 1.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["PoincareError", "FixedPoint", "PoincareAnalysis", "fixed_point", "jacobian_fd",
           "step_size_study", "sorted_eigenvalues", "analyze", "DEFAULT_STEPS"]

DEFAULT_STEPS = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6)
"""Finite-difference steps tried by :func:`step_size_study`."""


class PoincareError(RuntimeError):
    """The return map could not be evaluated (e.g. the robot fell) or Newton failed."""


@dataclass(frozen=True)
class FixedPoint:
    """Result of :func:`fixed_point`."""

    z: np.ndarray
    """The fixed point."""
    residual: float
    """||P(z) - z||_inf at the returned point."""
    iterations: int
    """Newton iterations taken."""
    history: tuple
    """Residual after each iteration (the first entry is the initial guess)."""


@dataclass(frozen=True)
class PoincareAnalysis:
    """Fixed point, linearization and stability verdict of a return map."""

    fixed_point: np.ndarray
    """Fixed point z* in the map's coordinates."""
    fixed_point_residual: float
    """||P(z*) - z*||_inf."""
    jacobian: np.ndarray
    """dP/dz at z* (central differences)."""
    eigenvalues: np.ndarray
    """Eigenvalues of the Jacobian, sorted by magnitude, largest first."""
    step: float
    """Finite-difference step chosen by the step-size study."""
    newton_iterations: int
    """Newton iterations used for the fixed point."""
    study: list = field(default_factory=list)
    """(h, spectrum change, Jacobian entry change) to the next smaller h, for each step tried."""
    evaluations: int = 0
    """Number of return-map evaluations."""

    @property
    def eigenvalue_magnitudes(self) -> np.ndarray:
        """|lambda|, largest first."""
        return np.abs(self.eigenvalues)

    @property
    def dominant(self) -> float:
        """Largest |lambda|."""
        return float(self.eigenvalue_magnitudes[0])

    @property
    def stable(self) -> bool:
        """Locally exponentially stable iff all |lambda| < 1."""
        return bool(self.dominant < 1.0)

    def to_dict(self) -> dict:
        """JSON-compatible summary (keys relied on outside the package)."""
        ev = self.eigenvalues
        return {
            "fixed_point_residual": float(self.fixed_point_residual),
            "eigenvalue_magnitudes": [float(v) for v in self.eigenvalue_magnitudes],
            "stable": self.stable,
            "dominant_eigenvalue_magnitude": self.dominant,
            "eigenvalues_real": [float(v) for v in ev.real],
            "eigenvalues_imag": [float(v) for v in ev.imag],
            "fixed_point": [float(v) for v in self.fixed_point],
            "finite_difference_step": float(self.step),
            "newton_iterations": int(self.newton_iterations),
            "map_evaluations": int(self.evaluations),
        }


class _Counted:
    def __init__(self, P):
        self.P = P
        self.n = 0

    def __call__(self, z):
        self.n += 1
        out = np.asarray(self.P(np.asarray(z, float)), float)
        if out.shape != np.shape(z) or not np.all(np.isfinite(out)):
            raise PoincareError(f"return map gave {out!r} for z = {z!r}")
        return out


def jacobian_fd(P: Callable, z: np.ndarray, h: float) -> np.ndarray:
    """Central-difference Jacobian of ``P`` at ``z`` with relative step ``h``."""
    z = np.asarray(z, float)
    n = z.size
    J = np.empty((n, n))
    for i in range(n):
        hi = h * max(1.0, abs(z[i]))
        e = np.zeros(n)
        e[i] = hi
        J[:, i] = (P(z + e) - P(z - e)) / (2 * hi)
    return J


def fixed_point(P: Callable, z0: np.ndarray, *, tol: float = 1e-11, max_iter: int = 15,
                h: float = 1e-5) -> FixedPoint:
    """Newton's method on P(z) - z.

    Parameters
    ----------
    P : callable
        Return map.
    z0 : ndarray
        Initial guess.
    tol : float
        Stop when ||P(z) - z||_inf <= tol.
    max_iter : int
        Newton iterations at most.
    h : float
        Finite-difference step of the Newton Jacobian.

    Raises
    ------
    PoincareError
        If Newton does not reach ``tol`` (the message gives the residual history).
    """
    z = np.asarray(z0, float).copy()
    r = P(z) - z
    hist = [float(np.abs(r).max())]
    it = 0
    while hist[-1] > tol and it < max_iter:
        J = jacobian_fd(P, z, h)
        step = np.linalg.solve(J - np.eye(z.size), -r)
        # damped if the full step increases the residual or leaves the map's domain
        lam, trial, last_error = 1.0, None, None
        for _ in range(8):
            z_new = z + lam * step
            try:
                r_new = P(z_new) - z_new
            except PoincareError as exc:
                last_error = exc
                lam *= 0.5
                continue
            trial = (z_new, r_new)
            if np.abs(r_new).max() < hist[-1] or lam < 1e-2:
                break
            lam *= 0.5
        if trial is None:
            raise PoincareError(f"Newton step {it + 1}: the return map failed at every damped "
                                f"trial (last: {last_error}); residuals so far {hist}")
        z, r = trial
        it += 1
        hist.append(float(np.abs(r).max()))
    if hist[-1] > tol:
        raise PoincareError(f"Newton did not converge to {tol:g}: residuals {hist}")
    return FixedPoint(z=z, residual=hist[-1], iterations=it, history=tuple(hist))


def step_size_study(P: Callable, z: np.ndarray, steps: Sequence[float] = DEFAULT_STEPS
                    ) -> tuple[float, np.ndarray, list]:
    """Jacobians for a ladder of steps; choose the step whose spectrum changes least.

    The criterion is the change of the sorted eigenvalue magnitudes between
    neighbouring steps (what the analysis reports).  Entries of the Jacobian in
    directions the controller kills in finite time (psi_a with a < 1) converge
    only like h^((1-a)/(2-a)) and are not a useful criterion; the table also
    gives the largest entry change so that this can be seen.

    Returns
    -------
    (h, J, table)
        The chosen step, its Jacobian and ``[(h, spectrum change, max entry change), ...]``.
    """
    Js = []
    for h in steps:
        try:
            Js.append((h, jacobian_fd(P, z, h)))
        except PoincareError:
            continue
    if len(Js) < 2:
        raise PoincareError("the step-size study needs at least two evaluable steps")
    mags = [np.abs(sorted_eigenvalues(J)) for _, J in Js]
    table = [(Js[i][0], float(np.abs(mags[i] - mags[i + 1]).max()),
              float(np.abs(Js[i][1] - Js[i + 1][1]).max())) for i in range(len(Js) - 1)]
    k = int(np.argmin([row[1] for row in table]))
    # the pair (h_k, h_k+1) agrees best; take the larger step of the pair (less round-off)
    return Js[k][0], Js[k][1], table


def sorted_eigenvalues(J: np.ndarray) -> np.ndarray:
    """Eigenvalues sorted by magnitude, largest first (ties by real part)."""
    ev = np.linalg.eigvals(J)
    order = np.lexsort((-ev.real, -np.abs(ev)))
    return ev[order]


def analyze(P: Callable, z0: np.ndarray, *, tol: float = 1e-11,
            steps: Sequence[float] = DEFAULT_STEPS) -> PoincareAnalysis:
    """Fixed point (Newton), Jacobian (step-size study) and eigenvalues of ``P``."""
    Pc = _Counted(P)
    fp = fixed_point(Pc, z0, tol=tol)
    h, J, table = step_size_study(Pc, fp.z, steps)
    return PoincareAnalysis(fixed_point=fp.z, fixed_point_residual=fp.residual, jacobian=J,
                            eigenvalues=sorted_eigenvalues(J), step=h,
                            newton_iterations=fp.iterations, study=table, evaluations=Pc.n)
