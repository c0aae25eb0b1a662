"""The CLF-QP on an estimated model: the mass scale (and joint damping) fitted online to the torques the QP applied.

On a plant whose masses and inertias are s times the model's, with viscous joint damping b_d at the four actuated
joints, the output dynamics are

.. math::

    \\ddot y = L_f^2 y + \\tfrac{1}{s} L_gL_f y\\,(u - b_d \\dot q_a)

(the drift is scale-free, the input gain is not; the Lie derivatives are the nominal model's). The QP of the model
``(A_hat, b_hat) = (A / s_hat, b - (b_hat_d / s_hat) A dq_a)`` (A = L_gL_f y, b = L_f^2 y) is the CLF-QP on the
estimated plant. As a correction read as the QP's model (:func:`rabbit_hzd.clf_qp.corrected_model`) it is the held
correction of :mod:`rabbit_hzd.adaptive`,

.. math::

    \\alpha = (\\hat s - 1) A^{-1}, \\qquad \\beta = -(\\hat s - 1) A^{-1} L_f^2 y + \\hat b_d\\, \\dot q_a ,

sampled at every QP sample (its ``period``): held longer, the QP's model would mix terms of two states.

**The regression uses the torque the QP applied.** Over the sample period T just ended, with the torque u held,

.. math::

    z = \\frac{\\Delta \\dot y}{T} - \\overline{L_f^2 y}, \\qquad
    \\Phi = [\\,\\overline{A}\\,u,\\; -\\overline{A \\dot q_a}\\,], \\qquad z \\approx \\Phi\\,(1/s,\\; b_d/s)

(bars: trapezoids of the two end states), a forgetting-weighted least squares (``AdaptiveSettings.forgetting``,
prior variance ``p0`` around 1/``initial_scale``). The torque is the QP's own solution at the previous sample,
solved here with the same data and solver as the compiled loop's (:meth:`~rabbit_hzd.clf_qp.ClfQp.solve`). The
IO controller's estimator (:class:`~rabbit_hzd.adaptive.AdaptiveMassScale`) assumes the saturated IO torque instead,
which is not the QP's: read as the QP's model it settles elsewhere on a torque-limited plant
(``tests/test_adaptive_qp.py``). A period that contains an impact (the hold is sampled again at each impact, so the
period is shorter) is not used.

The hold runs from Python at every QP sample (the nominal model's terms and one QP solve); the QP itself runs in
the compiled loop (on MuJoCo both are sampled from Python). With an actuator lag the applied torque is not the
commanded one and the estimate is biased; with ``ClfQpSettings.strict`` a failed solve in the hold raises. Only the
mass scale and the damping are estimated (``parameters="scale"``): a plant of per-link scales or a payload is fitted
by its least-squares uniform scale.
"""
from __future__ import annotations

import numpy as np

from .adaptive import AdaptiveSettings
from .model import check_vector

__all__ = ["AdaptiveQp"]

NU = 4


class AdaptiveQp:
    """The held correction ``(t, x) -> [vec(alpha) (16, column-major), beta (4)]`` of the CLF-QP on the estimated model.

    Parameters
    ----------
    qp : rabbit_hzd.clf_qp.ClfQp
        The CLF-QP on the nominal model (its controller's terms are the regression's).
    torque_limit : float or None
        The plant's torque limit [N m] (the QP's box), as in the loop.
    mu : float
        The plant's friction coefficient (the QP's contact rows).
    settings : AdaptiveSettings
        The estimator's settings; ``period`` must be the QP's sample period.
    inner : callable, optional
        An inner correction ``(t, x) -> [vec(alpha_r), beta_r]`` of the plant divided by its estimated scale (a
        policy's hold, ``adaptive-clf-qp...+rl:POLICY``), sampled with the QP and composed by :meth:`compose`.
    """

    def __init__(self, qp, torque_limit, mu: float, settings: AdaptiveSettings | None = None, inner=None) -> None:
        if inner is not None and not callable(inner):
            raise ValueError(f"AdaptiveQp: inner must be callable (t, x) -> 20 numbers, got {type(inner).__name__}")
        self.inner = inner
        settings = settings or AdaptiveSettings(period=qp.settings.period)
        if not isinstance(settings, AdaptiveSettings) or settings.parameters != "scale" or settings.observe:
            raise ValueError("AdaptiveQp: settings must be an AdaptiveSettings estimating the mass scale "
                             "(parameters='scale', observe=False)")
        if abs(settings.period - qp.settings.period) > 1e-12:
            raise ValueError(f"AdaptiveQp: the estimator samples with the QP: settings.period must be the QP's "
                             f"{qp.settings.period:g} s, got {settings.period:g} s")
        self.qp = qp
        self.io = qp.controller
        self.torque_limit = torque_limit
        self.mu = float(mu)
        self.settings = settings
        self.period = float(settings.period)
        self.history: list[tuple[float, float]] = []
        self.reset()

    def reset(self) -> None:
        """A new walk: the estimate back to its prior (1/``initial_scale``, no damping)."""
        n = 2 if self.settings.damping else 1
        self._S = np.eye(n) / self.settings.p0
        theta0 = np.zeros(n)
        theta0[0] = 1.0 / self.settings.initial_scale
        self._r = self._S @ theta0
        self._theta: np.ndarray = theta0
        self._prev: tuple | None = None
        self.updates = 0
        self.history = []

    @property
    def scale(self) -> float:
        """The estimated mass scale s_hat (clipped to [scale_min, scale_max])."""
        th = self._theta[0]
        s = self.settings
        return float(np.clip(1.0 / th, s.scale_min, s.scale_max)) if th > 0 else float(s.scale_max)

    @property
    def damping(self) -> float:
        """The estimated joint damping b_hat [N m s/rad] (0 without ``settings.damping``)."""
        if not self.settings.damping or self._theta[0] <= 0:
            return 0.0
        return float(np.clip(self._theta[1] / self._theta[0], 0.0, self.settings.damping_max))

    def _update(self, t: float, A, b, dy, dq_a) -> None:
        if self._prev is None:
            return
        tp, Ap, bp, dyp, dqp, up = self._prev
        if abs((t - tp) - self.period) > 1e-9:  # the period holds an impact (or the walk restarted): not used
            return
        z = (dy - dyp) / self.period - 0.5 * (b + bp)
        cols = [0.5 * (A + Ap) @ up]
        if self.settings.damping:
            cols.append(-0.5 * (A @ dq_a + Ap @ dqp))
        Phi = np.column_stack(cols)
        weak = Phi[:, 0] @ Phi[:, 0] < self.settings.min_excitation
        if weak or not (np.isfinite(z).all() and np.isfinite(Phi).all()):
            return
        lam = self.settings.forgetting
        self._S = lam * self._S + Phi.T @ Phi
        self._r = lam * self._r + Phi.T @ z
        self._theta = np.asarray(np.linalg.solve(self._S, self._r), dtype=float)
        self.updates += 1

    def __call__(self, t: float, x) -> np.ndarray:
        """The held correction at a QP sample, after the update on the period that ends here (with the inner
        correction's terms at ``x``, if one was given)."""
        if self.inner is None:
            return self.compose(t, x, None)
        if self._prev is not None and float(t) < self._prev[0]:
            self.reset()  # a new walk (before the inner correction sees it)
        return self.compose(t, x, np.asarray(self.inner(float(t), np.asarray(x, float)), float))

    def compose(self, t: float, x, w_inner=None) -> np.ndarray:
        """The held correction at a QP sample with an inner correction ``w_inner`` = [vec(alpha_r), beta_r] (20, or
        None) of the plant divided by its estimated scale (as :meth:`rabbit_hzd.adaptive.AdaptiveMassScale.compose`):
        ``alpha = (s_hat - 1) A^-1 + s_hat alpha_r``, ``beta = ... + s_hat beta_r``, read as the QP's model, which is
        ``A_hat^-1 = s_hat (A^-1 + alpha_r)``. The regression's torque is the QP's with the whole correction."""
        t = float(t)
        x = check_vector(x, 14, "x")
        if self._prev is not None and t < self._prev[0]:
            self.reset()  # a new walk
        ev = self.io.evaluate(x)
        A, b, dy = ev["LgLfy"], ev["Lf2y"], ev["dy"]
        dq_a = x[9:13]
        self._update(t, A, b, dy, dq_a)
        s, bd = self.scale, self.damping
        a_inv = np.linalg.inv(A)
        alpha = (s - 1.0) * a_inv
        beta = -(s - 1.0) * (a_inv @ b) + bd * dq_a
        w = np.concatenate([alpha.ravel(order="F"), beta])
        if w_inner is not None:
            wi = np.asarray(w_inner, float)
            if wi.shape != (20,) or not np.isfinite(wi).all():
                raise ValueError(f"the inner correction must be 20 finite numbers [vec(alpha_r), beta_r], got {wi!r}")
            w = w + s * wi
        u = self.qp.solve(x, self.torque_limit, self.mu, correction=w).u
        self._prev = (t, A, b, dy, dq_a, np.asarray(u, float))
        self.history.append((t, s))
        return w
