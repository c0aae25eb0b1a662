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

**The inertial parameters** (``AdaptiveSettings(parameters="inertial", damping=True)``, the controller
``adaptive-io-inertial``): the nine barycentric parameters pi = (m, m c, J) of the torso, femur and tibia
(:data:`~rabbit_hzd.params.BODY_FIELDS`; every plant of a family of per-link scales, COM offsets and
payloads is a point of this space) and the joint damping b, estimated from the pinned stance dynamics,
which are linear in them.  With the stance foot fixed, the angles q_a = q1..q5 are coordinates; the
momentum M = dT/d(dq_a) and the force F = -dT/dq_a + dV/dq_a satisfy
``dM/dt + F = B_a (u - b dq_act)`` (B_a the angle rows of B), so over a period, with the regressors
``M = Y_M pi + M_rest`` and ``F = Y_F pi + F_rest`` of the compiled function ``inertial_regressor`` (the
rest: the reflected rotor inertia, known; moved to the right-hand side),

.. math::

    \\big(Y_M(t_k) - Y_M(t_{k-1}) + \\tfrac{T}{2}(Y_F(t_{k-1}) + Y_F(t_k))\\big)\\,\\pi
    + B_a(q_{act}(t_k) - q_{act}(t_{k-1}))\\, b
    + B_a (u(t_k^-) - u(t_{k-1}^-))\\, \\tau
    = \\tfrac{T}{2} B_a (u(t_{k-1}) + u(t_k)) :

five equations a period (the torso row is unactuated), exact in the momentum change and the damping,
trapezoids in the rest.  The last term is an unmodelled first-order motor lag tau: the applied torque is
``u - tau du_applied/dt``, whose integral over the period is the commanded one less tau times the change
of the command just before each sample (``u(t^-)``, held terms of the period before).  The unknowns are a
uniform scale s, the nine ratios' deviations d from it (ratio pi_i / pi_model_i = s + d_i), b and tau:
the forgetting-weighted least squares with a fixed ridge ``ridge`` pulling d, b and tau to 0 (it does not
forget, so nothing winds up) and a negligible one (1e-6 ridge) pulling s to 1, so a single period fixes the
mass scale and the links follow
as the data excite them.  Then each ratio is clipped to [scale_min, scale_max], b to [0, damping_max], tau
to [0, 50 ms], and each link kept physical (J > (m c)^2 / m).  The lag is estimated so that it does not
bias pi, not compensated (the oracle does not compensate it either).  The period after an impact is not used
(the motors then hold the pre-impact command relabelled, which the post-impact state does not give).

The controller is the IO controller of the estimated model, held:

.. math::

    \\alpha = \\hat A^{-1} - A^{-1}, \\qquad \\beta = A^{-1} L_f^2 y - \\hat A^{-1} \\widehat{L_f^2 y},

(A = L_gL_f y of the model, hat: of the estimate, whose drift holds the damping), so
``u = hat A^-1 (v - hat L_f^2 y)`` at each sample: the held exact correction of the estimated plant.
An inner correction is scaled by the estimated total mass over the model's.

A walk starts from the model scaled by ``initial_scale`` (1: the model itself; 2, the controller
``adaptive-io-inertial-s2``: the geometric middle of a robot whose masses are known to a factor of 4, so
that the first period, run before any data, is off by at most a factor of 2 either way).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .params import BODY_FIELDS

if TYPE_CHECKING:
    from .compiled import FastFunction

__all__ = ["AdaptiveSettings", "AdaptiveMassScale", "AdaptiveInertial", "PARAMETERS", "adaptive_hold",
           "inertial_regressor", "N_FEATURES"]

N_FEATURES = 4
"""Length of :meth:`AdaptiveMassScale.features`, what an observing inner correction sees of the estimate."""

PARAMETERS = ("scale", "inertial")
"""What :class:`AdaptiveSettings` estimates: the mass scale (with the damping, optionally) or the nine
inertial parameters and the damping."""

N_INERTIAL = 9
"""The inertial entries (m, m c, J of torso, femur, tibia) at the head of the body vector."""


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
    parameters: str = "scale"
    """What is estimated (:data:`PARAMETERS`): ``"scale"`` the mass scale (:class:`AdaptiveMassScale`) or
    ``"inertial"`` the nine inertial parameters and the damping (:class:`AdaptiveInertial`, needs ``damping``)."""
    initial_scale: float = 1.0
    """With ``"inertial"``: the uniform scale a walk starts from, and the one the ridge's negligible pull on s
    goes to (1: the model itself; the geometric middle of a robot known to a factor of 4 is 2)."""
    observe: bool = False
    """The inner correction sees the estimate: it is called with [x, features] (14 + :data:`N_FEATURES`,
    :meth:`AdaptiveMassScale.features`, as of the sample before) instead of x."""
    ridge: float = 1e-3
    """With ``"inertial"``: the weight of the fixed prior that the ratios' deviations from the uniform scale,
    the damping [N m s/rad] and the lag [s] are 0, against the periods' equations [N m s] (squared)."""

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
        if self.parameters not in PARAMETERS:
            raise ValueError(f"AdaptiveSettings.parameters must be one of {PARAMETERS}, got {self.parameters!r}")
        if self.parameters == "inertial" and not self.damping:
            raise ValueError("AdaptiveSettings(parameters='inertial') estimates the damping with the inertial "
                             "parameters: set damping=True")
        if (isinstance(self.initial_scale, bool) or not isinstance(self.initial_scale, (int, float))
                or not (np.isfinite(self.initial_scale) and self.scale_min <= self.initial_scale <= self.scale_max)):
            raise ValueError(f"AdaptiveSettings.initial_scale must lie in [scale_min, scale_max], got "
                             f"{self.initial_scale!r}")
        if self.initial_scale != 1.0 and self.parameters != "inertial":
            raise ValueError("AdaptiveSettings.initial_scale other than 1 is the inertial estimator's "
                             "(parameters='inertial'); the mass-scale estimator starts from the model")
        if not isinstance(self.observe, bool):
            raise ValueError(f"AdaptiveSettings.observe must be True or False, got {self.observe!r}")
        if not (isinstance(self.ridge, (int, float)) and np.isfinite(self.ridge) and self.ridge > 0):
            raise ValueError(f"AdaptiveSettings.ridge must be a positive number, got {self.ridge!r}")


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
        self._prev: tuple[Any, ...] | None = None  # (t, dy, Lf2y, LgLfy @ u at the period start)
        self._w: np.ndarray | None = None  # the correction held since the last sample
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
        if self.inner is None:
            return self.compose(t, x, None)
        if self._prev is not None and float(t) < self._prev[0]:
            self.reset()  # a new walk: the inner correction sees the starting estimate
        obs = np.concatenate([np.asarray(x, float), self.features()]) if self.settings.observe else x
        return self.compose(t, x, self.inner(t, obs))

    def features(self) -> np.ndarray:
        """The estimate as an observation (:data:`N_FEATURES`): log s_hat, b_hat / (2 N m s/rad), lag / 10 ms
        (the family's ranges map to about [0, 1.4], [0, 1], [0, 1]) and its age, min(updates, 10) / 10 (0 at the
        start of a walk: no data yet, the estimate is the starting one)."""
        return np.array([np.log(self.scale), self.damping / 2.0, self.lag / 0.01, min(self.updates, 10) / 10.0])

    @property
    def lag(self) -> float:
        """The estimated motor lag [s] (0: this estimator has none)."""
        return 0.0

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
        w = self._with_inner(np.concatenate([alpha.ravel(order="F"), beta]), w_inner, s_hat)
        self._w = w
        self._prev = (t, ev["dy"].copy(), ev["Lf2y"].copy(), ev["LgLfy"] @ self._torque(ev, w), ev["LgLfy"] @ dq_a)
        self.history.append((t, s_hat))
        return w

    @staticmethod
    def _with_inner(w: np.ndarray, w_inner: np.ndarray | None, scale: float) -> np.ndarray:
        """The held terms w plus ``scale`` times the inner correction (checked: 20 finite numbers), if one is given."""
        if w_inner is None:
            return w
        wi = np.asarray(w_inner, float)
        if wi.shape != (20,) or not np.isfinite(wi).all():
            raise ValueError(f"the inner correction must be 20 finite numbers [vec(alpha_r), beta_r], got {wi!r}")
        return w + scale * wi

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


def _inertial_regressor_functions():
    """``inertial_regressor(x, body) -> (Y_M, Y_F, M_rest, F_rest)``: the pinned stance dynamics' momentum and
    force regressors (5 x 9) in the inertial entries of the body vector, and their parts that do not
    depend on them (the reflected rotor inertia)."""
    import casadi as ca

    from .compiled import cse_function
    from .dynamics import runtime_model
    from .kinematics import NQ, NX

    s = runtime_model()
    x = ca.SX.sym("x", NX)
    th, dth = x[2:NQ], x[NQ + 2:]
    energy = ca.Function("energy", [s.q, s.dq, s.body], [s.kinetic, s.potential, s.stance_foot])
    q0 = ca.vertcat(0, 0, th)
    _, _, r = energy(q0, ca.SX.zeros(NQ), s.body)  # the stance foot from the hip, as a function of the angles
    q_pin = ca.vertcat(-r, th)  # the stance foot at the origin
    dq_pin = ca.jtimes(q_pin, th, dth)
    T, V, _ = energy(q_pin, dq_pin, s.body)
    M = ca.gradient(T, dth)
    F = -ca.gradient(T, th) + ca.gradient(V, th)
    inert = s.body[:N_INERTIAL]
    YM, YF = ca.jacobian(M, inert), ca.jacobian(F, inert)
    zero = ca.vertcat(ca.SX.zeros(N_INERTIAL), s.body[N_INERTIAL:])
    M0, F0 = ca.substitute([M, F], [s.body], [zero])
    return [cse_function("inertial_regressor", [x, s.body], [YM, YF, M0, F0],
                         ["x", "body"], ["Y_M", "Y_F", "M_rest", "F_rest"])]


def inertial_regressor() -> FastFunction:
    """The compiled ``inertial_regressor(x, body)`` (:class:`~rabbit_hzd.compiled.FastFunction`; the library is
    built once per process and cache directory, :func:`~rabbit_hzd.compiled.shared_build`): at a stance state x, the
    pinned momentum ``M = Y_M pi + M_rest`` and force
    ``F = Y_F pi + F_rest`` (5 each, over q1..q5) with pi the body vector's nine inertial entries
    (the regressors are exact: the Lagrangian is linear in them; lengths and g from ``body``)."""
    from .compiled import FastFunction, shared_build

    fns, _ = shared_build("rabbit_adaptive", "inertial-regressor-v1", _inertial_regressor_functions)
    return FastFunction(fns["inertial_regressor"])


class AdaptiveInertial(AdaptiveMassScale):
    """The held correction ``hold(t, x)`` of the adaptive IO controller that estimates the nine inertial
    parameters and the joint damping (the module docstring's last paragraph); the interface of
    :class:`AdaptiveMassScale` (``scale`` is the estimated total mass over the model's).

    ``estimate`` holds the nine ratios pi_i / pi_model_i (:data:`~rabbit_hzd.params.BODY_FIELDS` order), the
    damping b [N m s/rad] and the lag tau [s]; ``history_body`` the same at each sample.

    Parameters
    ----------
    controller, period, torque_limit, inner
        As :class:`AdaptiveMassScale`.
    settings : AdaptiveSettings
        With ``parameters="inertial"`` and ``damping=True``.
    """

    def __init__(self, controller, period: float, torque_limit: float | None = None,
                 settings: AdaptiveSettings | None = None, inner=None) -> None:
        settings = settings or AdaptiveSettings(parameters="inertial", damping=True)
        if not isinstance(settings, AdaptiveSettings) or settings.parameters != "inertial":
            got = settings.parameters if isinstance(settings, AdaptiveSettings) else type(settings).__name__
            raise ValueError(f"AdaptiveInertial needs AdaptiveSettings(parameters='inertial', damping=True), got "
                             f"{got!r}")
        self._body0 = np.asarray(controller.model_params.body_vector(), float)
        self._pi0 = self._body0[:N_INERTIAL].copy()
        self._p_law = np.asarray(controller.parameters(), float)
        self._model = controller.model_slice()
        from .dynamics import input_matrix

        self._Ba = np.asarray(input_matrix())[2:, :]  # the angle rows of B (5 x 4)
        self._regressor = inertial_regressor()
        super().__init__(controller, period, torque_limit, settings, inner)

    def reset(self) -> None:
        """Start from the model scaled by ``initial_scale`` (every ratio that scale), no damping, no lag, no data."""
        super().reset()
        n = N_INERTIAL + 3  # the uniform scale s, the ratios' deviations from it, b, the lag
        s0 = float(self.settings.initial_scale)
        self.estimate = np.r_[np.full(N_INERTIAL, s0), 0.0, 0.0]  # ratios to the model's pi, b [N m s/rad], lag [s]
        self._prior = np.r_[s0, np.zeros(N_INERTIAL), 0.0, 0.0]
        self._info = np.zeros((n, n))
        self._rhs = np.zeros(n)
        self._reg_prev: tuple[Any, ...] | None = None
        self.history_body: list[np.ndarray] = []

    @property
    def body(self) -> np.ndarray:
        """The estimated model's body vector (the model's lengths, g and rotor; the estimated pi and b)."""
        b = self._body0.copy()
        b[:N_INERTIAL] = self._pi0 * self.estimate[:N_INERTIAL]
        b[BODY_FIELDS.index("joint_damping")] = self.estimate[N_INERTIAL]
        return b

    @property
    def scale(self) -> float:
        """The estimated total mass over the model's (torso + 2 femurs + 2 tibias)."""
        m = self._pi0[:3] * self.estimate[:3]
        return float((m[0] + 2 * m[1] + 2 * m[2]) / (self._pi0[0] + 2 * self._pi0[1] + 2 * self._pi0[2]))

    @property
    def damping(self) -> float:
        """The joint damping compensated [N m s/rad]."""
        return float(self.estimate[N_INERTIAL])

    @property
    def lag(self) -> float:
        """The estimated first-order motor lag [s] (in the regression only)."""
        return float(self.estimate[N_INERTIAL + 1])

    def compose(self, t: float, x: np.ndarray, w_inner: np.ndarray | None = None) -> np.ndarray:
        """The held input [vec(alpha), beta] (20) at a sampling instant, after the update on the period that
        ends here: the IO controller of the estimated model, plus ``scale * w_inner`` if given."""
        t = float(t)
        if self._prev is not None and t < self._prev[0]:
            self.reset()  # a new walk
        x = np.asarray(x, float)
        if not np.all(np.isfinite(x)):
            raise ValueError("AdaptiveInertial: the state must be finite")
        ev = self.controller.evaluate(x)
        YM, YF, M0, F0 = self._regressor(x, self._body0)
        whole = False  # this sample ends a whole period (no impact in it)
        if self._prev is not None and self._w is not None and self._reg_prev is not None:
            t0 = self._prev[0]
            T = t - t0
            whole = abs(T - self.period) <= 1e-9 * max(1.0, self.period)
            YM0, YF0, M00, F00, Bu0, qa0, Bm0, minus_ok = self._reg_prev
            if whole and minus_ok:  # and the command before its start is known (not an impact sample)
                u1 = self._torque(ev, self._w)
                ratios = ((YM - YM0) + 0.5 * T * (YF0 + YF)) * self._pi0
                phi = np.column_stack([ratios.sum(axis=1), ratios, self._Ba @ (x[2:6] - qa0), self._Ba @ u1 - Bm0])
                z = 0.5 * T * (Bu0 + self._Ba @ u1) - (M0 - M00) - 0.5 * T * (F00 + F0)
                self._update_inertial(z, phi)
        w = self._with_inner(self._held(x, ev), w_inner, self.scale)
        # the command just before the sample: the old hold here after a whole period, the first command at the
        # start of a walk; after an impact the motors hold the pre-impact command relabelled, which this state
        # does not give, so the period that follows is not used
        first = self._w is None
        u_minus = self._torque(ev, w if self._w is None else self._w)
        self._w = w
        self._prev = (t,)
        self._reg_prev = (YM, YF, M0, F0, self._Ba @ self._torque(ev, w), x[2:6].copy(), self._Ba @ u_minus,
                          first or whole)
        self.history.append((t, self.scale))
        self.history_body.append(self.estimate.copy())
        return w

    def _held(self, x: np.ndarray, ev: dict) -> np.ndarray:
        """[vec(alpha), beta] that turn the model's u_IO into the estimated model's at x (zero if the
        estimated model's decoupling matrix is singular there: the model's controller)."""
        p = self._p_law.copy()
        p[self._model] = self.body
        _, _, _, _, lf2, A = self.controller._numeric(x, p)
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(lf2))) or np.linalg.cond(A) > 1e10:
            return np.zeros(20)
        a_hat, a_m = np.linalg.inv(A), np.linalg.inv(ev["LgLfy"])
        alpha = a_hat - a_m
        beta = a_m @ ev["Lf2y"] - a_hat @ lf2
        return np.concatenate([alpha.ravel(order="F"), beta])

    def _update_inertial(self, z: np.ndarray, phi: np.ndarray) -> None:
        """The forgetting-weighted least squares with the fixed ridge at the model, then the bounds."""
        if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(z))) or float(np.sum(phi ** 2)) < \
                self.settings.min_excitation:
            return
        st = self.settings
        lam = st.forgetting
        self._info = lam * self._info + phi.T @ phi
        self._rhs = lam * self._rhs + phi.T @ z
        ridge = st.ridge * np.eye(N_INERTIAL + 3)
        ridge[0, 0] = 1e-6 * st.ridge  # the uniform scale: the data decide
        sol = np.linalg.solve(self._info + ridge, self._rhs + ridge @ self._prior)
        est = np.r_[sol[0] + sol[1:1 + N_INERTIAL], sol[1 + N_INERTIAL:]]
        est[:N_INERTIAL] = np.clip(est[:N_INERTIAL], st.scale_min, st.scale_max)
        est[N_INERTIAL] = float(np.clip(est[N_INERTIAL], 0.0, st.damping_max))
        est[N_INERTIAL + 1] = float(np.clip(est[N_INERTIAL + 1], 0.0, 0.05))
        pi = self._pi0 * est[:N_INERTIAL]
        m, mc, J = pi[:3], pi[3:6], pi[6:9]
        J = np.maximum(J, mc ** 2 / m + 0.05 * (self._pi0[6:9] - self._pi0[3:6] ** 2 / self._pi0[:3]))
        est[6:9] = J / self._pi0[6:9]
        self.estimate = est
        self.updates += 1


def adaptive_hold(controller, period: float, torque_limit: float | None = None,
                  settings: AdaptiveSettings | None = None, inner=None) -> AdaptiveMassScale:
    """The adaptive controller's hold for ``settings.parameters``: :class:`AdaptiveMassScale` ("scale") or
    :class:`AdaptiveInertial` ("inertial")."""
    settings = settings or AdaptiveSettings()
    if not isinstance(settings, AdaptiveSettings):
        raise ValueError(f"adaptive_hold: settings must be an AdaptiveSettings, got {type(settings).__name__}")
    cls = AdaptiveInertial if settings.parameters == "inertial" else AdaptiveMassScale
    return cls(controller, period, torque_limit, settings, inner=inner)
