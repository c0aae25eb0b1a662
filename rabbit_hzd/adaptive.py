"""An adaptive IO controller: the plant's mass scale estimated online by least squares, no learning.

The reference a control engineer asks for first when the masses are not known.  On a plant whose
masses and inertias are s times the model's, the output dynamics are
``ydd = L_f^2 y + (1/s) L_gL_f y u`` (the drift is scale-free, the input gain is not; the Lie
derivatives are the nominal model's), so ``u = s u_IO`` linearizes exactly.  The controller
estimates ``theta = 1/s`` by recursive least squares with forgetting from the loop's own signals
and applies ``u = s_hat u_IO``, i.e. the held correction of :class:`rabbit_hzd.walking.HeldCorrection`

.. math::

    \\alpha = (\\hat s - 1) (L_gL_f y)^{-1}, \\qquad \\beta = -(\\hat s - 1)(L_gL_f y)^{-1} L_f^2 y.

Every agent period T the regression uses the period just ended, from its two end states only (what
a robot measures): the mean output acceleration is exact, ``(dy(t_k) - dy(t_{k-1})) / T``; the mean
drift and input term are trapezoids of the nominal model at the two ends, with the torque the held
correction gave there (saturated at the torque limit, if one is given),

.. math::

    z = \\frac{\\Delta \\dot y}{T} - \\overline{L_f^2 y}, \\qquad
    \\varphi = \\overline{L_gL_f y\\, u}, \\qquad z \\approx \\theta \\varphi .

A period that contains an impact (the hold is sampled again at each impact) is not used.  On a
non-uniform plant (per-link scales, a payload, damping, a lag) the model is wrong and s_hat is the
least-squares mass scale of the recent periods: a reference, not an exact correction.

**The joint damping** (``AdaptiveSettings(damping=True)``): the plant's viscous joint friction -b dq_a at
the four actuated joints enters as ``ydd = L_f^2 y + (1/s) L_gL_f y (u - b dq_a)``, linear in
(1/s, b/s), so the same least squares estimates both from the regressors (trapezoids, as above)
``[L_gL_f y u, -L_gL_f y dq_a]`` and the controller compensates the friction,
``u = s_hat u_IO + b_hat dq_a`` (held: ``beta`` gains ``b_hat dq_a`` at the sample).  Without it the
friction of a plant is read as a larger mass scale.

**An inner correction** (``inner``, or :meth:`AdaptiveMassScale.compose`'s ``w``): a held correction
[vec(alpha_r), beta_r] of the *normalized* plant, scaled with the estimate,
``u = s_hat (u_IO + alpha_r v + beta_r)``, i.e. the held terms

.. math::

    \\alpha = (\\hat s - 1) (L_gL_f y)^{-1} + \\hat s\\,\\alpha_r, \\qquad
    \\beta = -(\\hat s - 1)(L_gL_f y)^{-1} L_f^2 y + \\hat s\\,\\beta_r \\;(+\\, \\hat b\\, \\dot q_a
    \\text{ with the damping}).

A plant whose masses and inertias are s times another's moves under u as the other does under u / s,
so with s_hat = s the inner correction acts on the plant divided by its mass scale: a correction
learned for the residual mismatch (per-link, payload, damping, lag) holds at every mass scale.  The
regressor uses the torque of the whole correction.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["AdaptiveSettings", "AdaptiveMassScale"]


@dataclass(frozen=True)
class AdaptiveSettings:
    """The estimator of :class:`AdaptiveMassScale`."""

    period: float = 0.01
    """Sampling period of the estimate and of the held correction [s] (the agent period of RabbitIO-v0)."""
    forgetting: float = 0.95
    """Forgetting factor lambda of the recursive least squares, in (0, 1] (0.95: about 20 periods remembered)."""
    p0: float = 10.0
    """Initial variance of theta = 1/s (large: the first periods decide)."""
    scale_min: float = 0.25
    """Smallest mass scale the controller applies."""
    scale_max: float = 10.0
    """Largest mass scale the controller applies."""
    min_excitation: float = 1e-6
    """Periods whose regressor ||phi||^2 is below this [rad^2/s^4] do not update the estimate."""
    damping: bool = False
    """Also estimate the joint damping b (viscous friction -b dq_i at q1..q4) and compensate it,
    u = s_hat u_IO + b_hat dq_a (the module docstring's two-parameter regression)."""
    damping_max: float = 20.0
    """Largest joint damping the controller compensates [N m s/rad]."""

    def __post_init__(self) -> None:
        if not (isinstance(self.period, (int, float)) and np.isfinite(self.period) and 1e-4 <= self.period <= 1.0):
            raise ValueError(f"AdaptiveSettings.period must lie in [1e-4, 1] s, got {self.period!r}")
        if not 0 < self.forgetting <= 1:
            raise ValueError(f"AdaptiveSettings.forgetting must lie in (0, 1], got {self.forgetting!r}")
        for name in ("p0", "scale_min", "scale_max"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"AdaptiveSettings.{name} must be a positive number, got {v!r}")
        if not self.scale_min < 1 < self.scale_max:
            raise ValueError("AdaptiveSettings: scale_min < 1 < scale_max is needed (the model is the start)")
        if not (np.isfinite(self.min_excitation) and self.min_excitation >= 0):
            raise ValueError(f"AdaptiveSettings.min_excitation must be non-negative, got {self.min_excitation!r}")
        if not isinstance(self.damping, bool):
            raise ValueError(f"AdaptiveSettings.damping must be True or False, got {self.damping!r}")
        if not (np.isfinite(self.damping_max) and self.damping_max > 0):
            raise ValueError(f"AdaptiveSettings.damping_max must be a positive number, got {self.damping_max!r}")


class AdaptiveMassScale:
    """The held correction ``hold(t, x)`` of the adaptive IO controller (see the module docstring).

    Stateful: one object per walk (a call at a time earlier than the last one starts a new walk
    from the model, s_hat = 1).

    Parameters
    ----------
    controller : IOController
        The nominal IO controller (its model's Lie derivatives, its psi_a).
    period : float
        The agent period T [s] at which the simulator samples the hold.
    torque_limit : float, array (4) or None
        The plant's symmetric torque limit [N m], applied to the torque in the regressor.
    settings : AdaptiveSettings, optional
    inner : callable, optional
        ``(t, x) -> [vec(alpha_r), beta_r]`` (20), sampled with the estimate: a correction of the
        normalized plant, scaled by s_hat (see the module docstring); None: none (the adaptive IO controller).
    """

    def __init__(self, controller, period: float, torque_limit: float | None = None,
                 settings: AdaptiveSettings | None = None, inner=None) -> None:
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"period must be a positive number of seconds, got {period!r}")
        if inner is not None and not callable(inner):
            raise ValueError(f"inner must be callable (t, x) -> [vec(alpha_r), beta_r] or None, got "
                             f"{type(inner).__name__}")
        self.inner = inner
        self.controller = controller
        self.period = float(period)
        self.limit = None if torque_limit is None else np.asarray(torque_limit, float)
        self.settings = settings or AdaptiveSettings()
        self.reset()

    def reset(self) -> None:
        """Start from the model: theta = 1 (and b = 0), variance p0, no previous sample."""
        self.theta = 1.0
        self.var = float(self.settings.p0)
        self.psi = 0.0  # b / s (with settings.damping)
        self._info = np.eye(2) / float(self.settings.p0)  # the inverse covariance of (theta, psi)
        self.updates = 0
        self._prev = None  # (t, dy, Lf2y, LgLfy @ u at the period start)
        self._w = None  # the correction held since the last sample
        self.history: list[tuple[float, float]] = []  # (t, s_hat) at each sample

    @property
    def scale(self) -> float:
        """The mass scale applied, 1 / theta clipped to [scale_min, scale_max]."""
        s = self.settings
        return float(np.clip(1.0 / self.theta, s.scale_min, s.scale_max)) if self.theta > 0 else s.scale_max

    @property
    def damping(self) -> float:
        """The joint damping compensated [N m s/rad]: psi / theta clipped to [0, damping_max] (0 without
        ``settings.damping``)."""
        if not self.settings.damping or not self.theta > 0:
            return 0.0
        return float(np.clip(self.psi / self.theta, 0.0, self.settings.damping_max))

    def _torque(self, ev: dict, w: np.ndarray) -> np.ndarray:
        u = ev["u_io"] + w[:16].reshape(4, 4, order="F") @ ev["v"] + w[16:20]
        return u if self.limit is None else np.clip(u, -self.limit, self.limit)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """The held input [vec(alpha), beta] (20) at a sampling instant, after the update on the period
        that ends here (with the inner correction's terms at ``x``, if one was given)."""
        return self.compose(t, x, None if self.inner is None else self.inner(t, x))

    def compose(self, t: float, x: np.ndarray, w_inner: np.ndarray | None = None) -> np.ndarray:
        """The held input [vec(alpha), beta] (20) at a sampling instant with the inner correction
        ``w_inner`` = [vec(alpha_r), beta_r] (20, or None: none), after the update on the period that
        ends here: ``u = s_hat (u_IO + alpha_r v + beta_r)`` (``+ b_hat dq_a`` with ``settings.damping``)."""
        t = float(t)
        if self._prev is not None and t < self._prev[0]:
            self.reset()  # a new walk
        ev = self.controller.evaluate(x)
        x = np.asarray(x, float)
        dq_a = x[7 + 2:7 + 6]  # the actuated joints' rates (q1..q4)
        if self._prev is not None and self._w is not None:
            t0, dy0, b0, phi0, fric0 = self._prev
            if abs((t - t0) - self.period) <= 1e-9 * max(1.0, self.period):  # a whole period, no impact in it
                z = (ev["dy"] - dy0) / (t - t0) - 0.5 * (b0 + ev["Lf2y"])
                phi = 0.5 * (phi0 + ev["LgLfy"] @ self._torque(ev, self._w))
                if self.settings.damping:
                    self._update2(z, np.column_stack([phi, -0.5 * (fric0 + ev["LgLfy"] @ dq_a)]))
                else:
                    self._update(z, phi)
        s_hat = self.scale
        a_inv = np.linalg.inv(ev["LgLfy"])
        alpha = (s_hat - 1.0) * a_inv
        beta = -(s_hat - 1.0) * (a_inv @ ev["Lf2y"]) + self.damping * dq_a
        w = np.concatenate([alpha.ravel(order="F"), beta])
        if w_inner is not None:
            wi = np.asarray(w_inner, float)
            if wi.shape != (20,) or not np.isfinite(wi).all():
                raise ValueError(f"the inner correction must be 20 finite numbers [vec(alpha_r), beta_r], got {wi!r}")
            w = w + s_hat * wi
        self._w = w
        self._prev = (t, ev["dy"].copy(), ev["Lf2y"].copy(), ev["LgLfy"] @ self._torque(ev, w), ev["LgLfy"] @ dq_a)
        self.history.append((t, s_hat))
        return w

    def _update(self, z: np.ndarray, phi: np.ndarray) -> None:
        """One recursive-least-squares step of z = theta phi (vector measurement, scalar theta)."""
        pp = float(phi @ phi)
        if not np.isfinite(pp) or pp < self.settings.min_excitation or not np.all(np.isfinite(z)):
            return
        lam = self.settings.forgetting
        gain = self.var / (lam + self.var * pp)
        self.theta += gain * float(phi @ (z - self.theta * phi))
        self.var = (self.var - gain * self.var * pp) / lam
        self.updates += 1

    def _update2(self, z: np.ndarray, phi: np.ndarray) -> None:
        """One recursive-least-squares step of z = phi (theta, psi) (phi 4 x 2), in information form:
        I <- lambda I + phi^T phi, (theta, psi) += I^-1 phi^T (z - phi (theta, psi))."""
        if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(z))) or float(np.sum(phi[:, 0] ** 2)) < \
                self.settings.min_excitation:
            return
        info = self.settings.forgetting * self._info + phi.T @ phi
        est = np.array([self.theta, self.psi])
        est = est + np.linalg.solve(info, phi.T @ (z - phi @ est))
        self._info = info
        self.theta, self.psi = float(est[0]), float(est[1])
        self.var = float(np.linalg.inv(info)[0, 0])
        self.updates += 1
