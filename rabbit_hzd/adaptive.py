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

**Where it runs.** Each estimator's sample (the update on the period just ended and the held correction of the
next) is one compiled CasADi function over an explicit state vector (:mod:`rabbit_hzd.estimator_functions`):
the classes below call it from Python, and the compiled closed loop calls the same code at every sample of a
stance phase (``csrc/held.c``, :class:`rabbit_hzd.simulator.CompiledHold`), so a walk of an adaptive reference
makes no Python call per period and walks bit for bit as the Python-sampled one.  An inner correction (a
Python callable, e.g. a policy) is sampled from Python.

A walk starts from the model scaled by ``initial_scale`` (1: the model itself; 2, the controller
``adaptive-io-inertial-s2``: the geometric middle of a robot whose masses are known to a factor of 4, so
that the first period, run before any data, is off by at most a factor of 2 either way).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .estimator_functions import inertial_regressor
from .params import BODY_FIELDS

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
    from the model, s_hat = 1).  Its memory is one vector (:func:`rabbit_hzd.estimator_functions.state_layout`)
    updated at each sample by the compiled ``rh_estimator_sample``; the compiled closed loop runs the same
    function at every sample of a walk without calling Python (:meth:`compiled_sampler`), and ``history``
    holds every sample's (t, s_hat) either way.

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
        from .compiled import FastFunction
        from .estimator_functions import SETTING_FIELDS, estimator_kind, sample_functions, state_layout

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
        st = self.settings
        self.kind = estimator_kind(st.parameters, st.damping)
        """The estimator's structure (:data:`~rabbit_hzd.estimator_functions.ESTIMATOR_KINDS`)."""
        self._layout = state_layout(self.kind)
        self._i_t, self._i_has = self._layout["t_prev"].start, self._layout["has_prev"].start
        fns, self._library = sample_functions(controller, self.kind)
        self._sample = FastFunction(fns["rh_estimator_sample"])
        lim = np.full(4, np.inf) if self.limit is None else np.broadcast_to(self.limit, (4,)).astype(float)
        self._params = np.concatenate([np.asarray(controller.parameters(), float), lim,
                                       [float(getattr(st, k) if k != "period" else self.period)
                                        for k in SETTING_FIELDS]])
        self._zero_inner = np.zeros(20)
        self.state: np.ndarray = self._initial_state()
        """The estimator's memory (:func:`~rabbit_hzd.estimator_functions.state_layout`), updated in place."""
        self.reset()

    # ------------------------------------------------------------------ state
    def _initial_state(self) -> np.ndarray:
        from .estimator_functions import state_layout, state_size

        s = np.zeros(state_size(self.kind))
        lay = state_layout(self.kind)
        p0 = float(self.settings.p0)
        s[lay["theta"]] = 1.0
        s[lay["var"]] = p0
        s[lay["info"]] = (np.eye(2) / p0).ravel(order="F")
        return s

    def _get(self, name: str) -> np.ndarray:
        return self.state[self._layout[name]]

    def reset(self) -> None:
        """Start from the model: theta = 1 (and b = 0), variance p0, no previous sample."""
        self.state[:] = self._initial_state()  # in place: a compiled sampler holds this array
        self.history: list[tuple[float, float]] = []  # (t, s_hat) at each sample

    @property
    def theta(self) -> float:
        """The estimate of 1 / s."""
        return float(self._get("theta")[0])

    @property
    def psi(self) -> float:
        """The estimate of b / s (with ``settings.damping``)."""
        return float(self._get("psi")[0])

    @property
    def var(self) -> float:
        """The variance of theta's estimate."""
        return float(self._get("var")[0])

    @property
    def updates(self) -> int:
        """Periods that updated the estimate since the walk began."""
        return int(round(float(self._get("updates")[0])))

    @property
    def last_sample_time(self) -> float | None:
        """Time of the latest sample [s] (None before the first of a walk)."""
        return float(self._get("t_prev")[0]) if self._get("has_prev")[0] > 0.5 else None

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

    @property
    def lag(self) -> float:
        """The estimated motor lag [s] (0: this estimator has none)."""
        return 0.0

    def features(self) -> np.ndarray:
        """The estimate as an observation (:data:`N_FEATURES`): log s_hat, b_hat / (2 N m s/rad), lag / 10 ms
        (the family's ranges map to about [0, 1.4], [0, 1], [0, 1]) and its age, min(updates, 10) / 10 (0 at the
        start of a walk: no data yet, the estimate is the starting one)."""
        return np.array([np.log(self.scale), self.damping / 2.0, self.lag / 0.01, min(self.updates, 10) / 10.0])

    # ------------------------------------------------------------------ sampling
    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """The held input [vec(alpha), beta] (20) at a sampling instant, after the update on the period
        that ends here (with the inner correction's terms at ``x``, if one was given)."""
        if self.inner is None:
            return self.compose(t, x, None)
        st = self.state
        if st[self._i_has] > 0.5 and float(t) < st[self._i_t]:
            self.reset()  # a new walk: the inner correction sees the starting estimate
        obs = np.concatenate([np.asarray(x, float), self.features()]) if self.settings.observe else x
        return self.compose(t, x, self.inner(t, obs))

    def compose(self, t: float, x: np.ndarray, w_inner: np.ndarray | None = None) -> np.ndarray:
        """The held input [vec(alpha), beta] (20) at a sampling instant with the inner correction
        ``w_inner`` = [vec(alpha_r), beta_r] (20, or None: none), after the update on the period that
        ends here (the module docstring's terms, one call of the compiled sample function)."""
        from .controller import SingularDecouplingError
        from .model import check_vector

        t = float(t)
        st = self.state
        if st[self._i_has] > 0.5 and t < st[self._i_t]:
            self.reset()  # a new walk
        x = check_vector(x, 14, "x")
        if w_inner is None:
            wi = self._zero_inner
        else:
            wi = np.asarray(w_inner, float)
            if wi.shape != (20,) or not np.isfinite(wi).all():
                raise ValueError(f"the inner correction must be 20 finite numbers [vec(alpha_r), beta_r], got {wi!r}")
        w, s_next, trace, ok = self._sample(np.array([t]), x, self.state, self._params, wi)
        if not ok[0] > 0.5 or not np.all(np.isfinite(w)):  # as the compiled loop's driver: nothing stored
            raise SingularDecouplingError(f"{type(self).__name__}: the correction is undefined at the sample "
                                          f"t = {t:.6f} s (L_gL_f y singular there, or a non-finite term)")
        self.state[:] = s_next
        self.record_trace(trace[None, :])
        return w

    def record_trace(self, rows: np.ndarray) -> None:
        """Append samples' traces (rows of t, s_hat[, the inertial estimates]) to the history (the compiled loop's
        samples come here)."""
        for r in rows:
            self.history.append((float(r[0]), float(r[1])))

    def compiled_sampler(self, period: float):
        """The compiled sample function for the closed loop's C driver (:class:`rabbit_hzd.simulator.CompiledHold`),
        or None where it must be sampled from Python: an inner correction (a Python callable), another sampling
        period than its own, or no compiled library (no C compiler)."""
        if self.inner is not None or self._library is None or abs(float(period) - self.period) > 1e-12:
            return None
        from .simulator import CompiledHold

        return CompiledHold(library=self._library, symbol="rh_estimator_sample", state=self.state,
                            params=self._params, period=self.period, n_trace=self._trace_size(),
                            on_trace=self.record_trace, n_held=20)

    def _trace_size(self) -> int:
        from .estimator_functions import trace_size

        return trace_size(self.kind)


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
        super().__init__(controller, period, torque_limit, settings, inner)

    def _initial_state(self) -> np.ndarray:
        from .estimator_functions import state_layout, state_size

        s = np.zeros(state_size(self.kind))
        s0 = float(self.settings.initial_scale)
        s[state_layout(self.kind)["estimate"]] = np.r_[np.full(N_INERTIAL, s0), 0.0, 0.0]
        return s

    def reset(self) -> None:
        """Start from the model scaled by ``initial_scale`` (every ratio that scale), no damping, no lag, no data."""
        super().reset()
        self.history_body: list[np.ndarray] = []

    @property
    def estimate(self) -> np.ndarray:
        """The nine ratios to the model's pi, the damping b [N m s/rad] and the lag [s] (a copy)."""
        return self._get("estimate").copy()

    @property
    def theta(self) -> float:
        """1 / the estimated total mass scale."""
        return 1.0 / self.scale

    @property
    def psi(self) -> float:
        """Not an estimate of this estimator (the mass-scale one's b / s)."""
        raise AttributeError("AdaptiveInertial estimates the damping itself (.damping), not psi = b / s")

    @property
    def var(self) -> float:
        """Not an estimate of this estimator (the mass-scale one's variance of 1 / s)."""
        raise AttributeError("AdaptiveInertial keeps the information matrix of its 12 unknowns, not var")

    @property
    def body(self) -> np.ndarray:
        """The estimated model's body vector (the model's lengths, g and rotor; the estimated pi and b)."""
        est = self._get("estimate")
        b = self._body0.copy()
        b[:N_INERTIAL] = self._pi0 * est[:N_INERTIAL]
        b[BODY_FIELDS.index("joint_damping")] = est[N_INERTIAL]
        return b

    @property
    def scale(self) -> float:
        """The estimated total mass over the model's (torso + 2 femurs + 2 tibias)."""
        m = self._pi0[:3] * self._get("estimate")[:3]
        return float((m[0] + 2 * m[1] + 2 * m[2]) / (self._pi0[0] + 2 * self._pi0[1] + 2 * self._pi0[2]))

    @property
    def damping(self) -> float:
        """The joint damping compensated [N m s/rad]."""
        return float(self._get("estimate")[N_INERTIAL])

    @property
    def lag(self) -> float:
        """The estimated first-order motor lag [s] (in the regression only)."""
        return float(self._get("estimate")[N_INERTIAL + 1])

    def record_trace(self, rows: np.ndarray) -> None:
        for r in rows:
            self.history.append((float(r[0]), float(r[1])))
            self.history_body.append(np.array(r[2:], float))

    def _update_inertial(self, z: np.ndarray, phi: np.ndarray) -> None:
        """One least-squares step on the equations ``phi est = z`` (k x 12; a period gives 5), with the bounds and
        the physical projection: the symbolic step of the compiled sample
        (:func:`~rabbit_hzd.estimator_functions.inertial_update`), evaluated here for a test of its bounds."""
        import casadi as ca

        from .estimator_functions import SETTING_FIELDS, _project, inertial_update

        n = N_INERTIAL + 3
        st = {k: float(getattr(self.settings, k)) for k in SETTING_FIELDS if k != "period"}
        info0, rhs0, est0 = ca.SX.sym("info", n, n), ca.SX.sym("rhs", n), ca.SX.sym("est", n - 1)
        z, phi = np.asarray(z, float).reshape(-1), np.asarray(phi, float)
        zs, ph = ca.SX.sym("z", z.size), ca.SX.sym("phi", z.size, n)
        prior = ca.DM(np.r_[self.settings.initial_scale, np.zeros(n - 1)])
        info1, rhs1, est1, good1 = inertial_update(info0, rhs0, est0, zs, ph, 1.0, st, prior)
        f = ca.Function("inertial_update", [info0, rhs0, est0, zs, ph],
                        [info1, rhs1, _project(est1, ca.DM(self._pi0)), good1])
        info, rhs, est, good = f(self._get("info").reshape(n, n, order="F"), self._get("rhs"), self._get("estimate"),
                                 z, phi)
        if not float(good) > 0.5:
            return
        self._get("info")[:] = np.asarray(info).ravel(order="F")
        self._get("rhs")[:] = np.asarray(rhs).ravel()
        self._get("estimate")[:] = np.asarray(est).ravel()
        self._get("updates")[:] += 1


def adaptive_hold(controller, period: float, torque_limit: float | None = None,
                  settings: AdaptiveSettings | None = None, inner=None) -> AdaptiveMassScale:
    """The adaptive controller's hold for ``settings.parameters``: :class:`AdaptiveMassScale` ("scale") or
    :class:`AdaptiveInertial` ("inertial")."""
    settings = settings or AdaptiveSettings()
    if not isinstance(settings, AdaptiveSettings):
        raise ValueError(f"adaptive_hold: settings must be an AdaptiveSettings, got {type(settings).__name__}")
    cls = AdaptiveInertial if settings.parameters == "inertial" else AdaptiveMassScale
    return cls(controller, period, torque_limit, settings, inner=inner)
