"""Input-output linearizing HZD controller with the finite-time feedback psi_a.

For the outputs y(q) of :mod:`rabbit_hzd.outputs` (relative degree two) and the
constrained stance dynamics of the *controller's model* ddq = f_m(x) + g_m(x) u,

.. math::

    \\ddot y = L_f^2 y(x) + L_g L_f y(x)\\, u, \\qquad
    L_f^2 y = \\frac{\\partial \\dot y}{\\partial x}\\begin{bmatrix}\\dot q\\ f_m\\end{bmatrix},
    \\qquad L_g L_f y = \\frac{\\partial y}{\\partial q} g_m,

and the linearizing law (paper eq. 3, with the learned term of eq. 6)

.. math::

    u = (L_g L_f y)^{-1}(-L_f^2 y + v) + \\alpha(x) v + \\beta(x),
    \\qquad v = \\frac{1}{\\epsilon^2}\\psi_a(y, \\epsilon\\dot y),

with (paper eq. 4, elementwise)

.. math::

    \\psi_a(y, \\epsilon\\dot y) = -\\mathrm{sign}(\\epsilon\\dot y)|\\epsilon\\dot y|^a
        - \\mathrm{sign}(\\phi_a)|\\phi_a|^{a/(2-a)}, \\qquad
    \\phi_a = y + \\tfrac{1}{2-a}\\mathrm{sign}(\\epsilon\\dot y)|\\epsilon\\dot y|^{2-a}.

Defaults: a = 0.9 and epsilon = 0.1 (Westervelt et al. 2007 use this pair for
RABBIT).  For a -> 1, v tends to the critically damped PD -y/eps^2 - 2 dy/eps
(bandwidth 1/eps = 10 rad/s, a time constant of a fifth of a nominal step); a < 1
makes the convergence finite-time.  epsilon is a parameter of the compiled law,
so a sweep recompiles nothing.

The *plant* may differ from the controller's model (``RabbitParams().scaled(s)``);
the oracle controller uses the plant's own parameters.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .compiled import FastFunction, cse_function, shared_build
from .dynamics import runtime_model
from .feedback import FeedbackLaw
from .gait import Gait, load_gait
from .kinematics import NQ, NU, NX
from .model import RabbitModel, check_vector
from .outputs import output_jacobian, outputs
from .params import N_BODY, RabbitParams

__all__ = ["IOController", "CorrectedLaw", "psi_a", "finite_time_feedback", "check_psi_parameters",
           "DecouplingReport", "SingularDecouplingError", "LOSS_METRICS", "exact_correction",
           "exact_correction_of_plant"]

LOSS_METRICS = ("output", "torque")
"""Metrics of the linearization loss (:class:`IOController` ``loss_metric``)."""


class SingularDecouplingError(RuntimeError):
    """L_gL_f y is singular (or numerically so) where the controller must act."""


def psi_a(y, edy, a):
    """The finite-time feedback psi_a(y, eps*dy) of paper eq. (4), elementwise (CasADi)."""
    phi = y + 1.0 / (2.0 - a) * ca.sign(edy) * ca.fabs(edy) ** (2.0 - a)
    return -ca.sign(edy) * ca.fabs(edy) ** a - ca.sign(phi) * ca.fabs(phi) ** (a / (2.0 - a))


def finite_time_feedback(y, dy, eps, a):
    """v = psi_a(y, eps dy)/eps^2 (paper eq. 4)."""
    return psi_a(y, eps * dy, a) / eps ** 2


MAX_EPSILON = 100.0
"""Largest psi_a epsilon accepted [s]."""


def check_psi_parameters(epsilon: float, a: float, owner: str = "") -> None:
    """Raise ``ValueError`` unless epsilon > 0 [s] and 0 < a < 1 (the domain of psi_a).

    The one check of the two parameters, for the controller, :class:`~rabbit_hzd.walking.WalkConfig`
    and the RL environment; ``owner`` prefixes the field names in the message (e.g.
    ``"WalkConfig."``).
    """
    def real(v):  # a real scalar (0-d arrays too), not a bool
        if isinstance(v, (bool, np.bool_)) or np.ndim(v) != 0:
            return False
        return np.issubdtype(np.asarray(v).dtype, np.number) and np.isrealobj(v)

    if not (real(epsilon) and np.isfinite(epsilon) and epsilon > 0):
        raise ValueError(f"{owner}epsilon must be positive (seconds), got {epsilon!r}")
    if epsilon > MAX_EPSILON:
        raise ValueError(f"{owner}epsilon = {epsilon:g} s is more than {MAX_EPSILON:g} s (psi_a's time scale: a step "
                         "lasts about 0.5 s, and psi_a's gains 1/epsilon^2 underflow); give 0.01 to 1 s, e.g. 0.1")
    if not (real(a) and np.isfinite(a) and 0 < a < 1):
        raise ValueError(f"{owner}a must lie in (0, 1) (the exponent of psi_a), got {a!r}")


@dataclass(frozen=True)
class DecouplingReport:
    """Conditioning of L_gL_f y along a gait's nodes."""

    min_singular_value: float
    """Smallest singular value over the nodes."""
    max_condition_number: float
    """Largest 2-norm condition number over the nodes."""
    condition_numbers: np.ndarray
    """Condition number at each node."""


class IOController(FeedbackLaw):
    """Input-output linearizing controller on a (possibly mismatched) model.

    Parameters
    ----------
    gait : Gait or str or path
        The virtual constraints: Bezier coefficients ``alpha``, theta+ and theta- (a shipped
        gait name or a gait file path is loaded with :func:`rabbit_hzd.gait.load_gait`).
    model_params : RabbitParams, optional
        The controller's model (nominal RABBIT by default; pass the plant's
        parameters for the oracle controller).
    epsilon : float
        Convergence-rate parameter of psi_a [s] (default 0.1).
    a : float
        Exponent of psi_a, in (0, 1) (default 0.9).
    correction : bool
        Add the learned term alpha(x) v + beta(x) (paper eq. 6) from held
        inputs w = [vec(alpha) (16, column-major), beta (4)] supplied by a
        Python callable each controller period.
    v_offset : bool
        With ``correction``: four more held inputs ``w_v`` [rad/s^2] added to the
        virtual input, ``v = psi_a(y, eps dy)/eps^2 + w_v``, everywhere v appears
        (u_IO, alpha v, and the loss ``||v - ydd||^2`` of the closed loop).  Random
        ``w_v`` is exploration in v: it makes alpha identifiable from the loss
        (``rl.RabbitIOEnv(v_noise=...)``).  Zero ``w_v`` is the plain correction.
    loss_metric : {"output", "torque"}
        The metric of the linearization loss the closed loop integrates (it does not change
        the torque): ``"output"`` the paper's ``||v - ydd||^2`` [rad^2/s^4]; ``"torque"``
        ``||(L_gL_f y)^-1 (v - ydd)||^2`` [N^2 m^2] with the *model's* decoupling matrix, the
        defect in torque units.  On a uniformly scaled plant (scale s) and without saturation
        the latter is exactly ``||du* - du||^2 / s^2``, the error of the added torque, whatever
        the conditioning of L_gL_f y (the output metric weighs torque errors by its singular
        values, which span a factor of about 40 on RABBIT's gait); in general it is
        ``||s u_IO - u||^2 / s^2`` with u the applied (possibly saturated) torque.
    """

    def __init__(self, gait: Gait | str | os.PathLike, model_params: RabbitParams | None = None,
                 epsilon: float = 0.1, a: float = 0.9, correction: bool = False,
                 v_offset: bool = False, loss_metric: str = "output") -> None:
        if isinstance(gait, (str, os.PathLike)):
            gait = load_gait(gait)
        if not isinstance(gait, Gait):
            raise ValueError(f"gait must be a Gait (rabbit_hzd.gait.Gait), a shipped gait name or a gait "
                             f"file path, got {type(gait).__name__}")
        check_psi_parameters(epsilon, a)
        self.gait = gait
        self.model_params = model_params or RabbitParams()
        self.epsilon = float(epsilon)
        self.a = float(a)
        self.correction = bool(correction)
        self.v_offset = bool(v_offset)
        if loss_metric not in LOSS_METRICS:
            raise ValueError(f"loss_metric must be one of {LOSS_METRICS}, got {loss_metric!r}")
        self.loss_metric_name = loss_metric
        if self.v_offset and not self.correction:
            raise ValueError("v_offset=True needs correction=True (the offset is a held input)")
        if not isinstance(self.model_params, RabbitParams):
            raise ValueError(f"model_params must be a RabbitParams, got {type(self.model_params).__name__}")
        self.degree = int(np.asarray(gait.alpha).shape[1] - 1)
        self.n_params = NU * (self.degree + 1) + 4 + N_BODY
        self.n_hold = (NU * NU + NU + (NU if self.v_offset else 0)) if self.correction else 0

    @classmethod
    def oracle(cls, gait, plant: RabbitModel | RabbitParams, **kw) -> IOController:
        """The IO controller built on the plant's true parameters."""
        params = plant.params if isinstance(plant, RabbitModel) else plant
        return cls(gait, model_params=params, **kw)

    def __repr__(self) -> str:
        return (f"IOController(gait={getattr(self.gait, 'name', '?')!r}, epsilon={self.epsilon}, "
                f"a={self.a}, correction={self.correction}, model={self.model_params.digest()})")

    # -------------------------------------------------------------- symbolic
    def structure_key(self) -> str:
        vo = "-voff" if self.v_offset else ""
        lm = "-lossT" if self.loss_metric_name == "torque" else ""
        return f"io-v2-M{self.degree}-corr{int(self.correction)}{vo}{lm}"

    def parameter_layout(self) -> dict[str, slice]:
        """Where each parameter sits in :meth:`parameters`: ``alpha`` (vec of the 4 x (M+1)
        Bezier coefficients, column-major), ``theta_plus``, ``theta_minus`` [rad], ``epsilon`` [s],
        ``a`` (the psi_a exponent) and ``model``, the body vector of the controller's model
        (:meth:`~rabbit_hzd.params.RabbitParams.body_vector`): the model is a run-time input, so
        the nominal controller and the oracle of any plant share one compiled library."""
        n = NU * (self.degree + 1)
        names = ("theta_plus", "theta_minus", "epsilon", "a")
        return {"alpha": slice(0, n), **{k: slice(n + i, n + i + 1) for i, k in enumerate(names)},
                "model": slice(n + 4, n + 4 + N_BODY)}

    def parameters(self) -> np.ndarray:
        """The law's parameter vector p_law, laid out as :meth:`parameter_layout` says."""
        g = self.gait
        return np.concatenate([np.asarray(g.alpha, float).T.ravel(),
                               [g.theta_plus, g.theta_minus, self.epsilon, self.a],
                               self.model_params.body_vector()])

    def unpack_parameters(self, p) -> dict[str, np.ndarray | float]:
        """Name the entries of a numeric p_law: ``alpha`` (4 x (M+1)), the four scalars and
        ``model`` (the body vector, :data:`~rabbit_hzd.params.N_BODY`)."""
        p = check_vector(p, self.n_params, "p")
        lay = self.parameter_layout()
        out: dict[str, np.ndarray | float] = {k: float(p[s][0]) for k, s in lay.items()
                                               if k not in ("alpha", "model")}
        out["alpha"] = p[lay["alpha"]].reshape(self.degree + 1, NU).T.copy()
        out["model"] = p[lay["model"]].copy()
        return out

    def _unpack(self, p):
        """Symbolic (alpha, theta+, theta-, epsilon, a) of a p_law (:meth:`parameter_layout`)."""
        lay = self.parameter_layout()
        alpha = ca.reshape(p[lay["alpha"]], NU, self.degree + 1)
        return (alpha, *(p[lay[k].start] for k in ("theta_plus", "theta_minus", "epsilon", "a")))

    def model_slice(self) -> slice:
        """The ``model`` entries of :meth:`parameter_layout` (the controller model's body vector)."""
        return self.parameter_layout()["model"]

    def model_body(self, p):
        """The controller model's body vector inside a (symbolic or numeric) p_law."""
        return p[self.parameter_layout()["model"]]

    def terms(self, x, p, v_offset=None):
        """Symbolic (y, dy, Lf2y, LgLfy, v, u_io) for state x and parameters p
        (``v_offset``, if given, is added to psi_a's virtual input)."""
        s = runtime_model()  # the run-time form: the model's body vector is an entry of p
        affine = ca.Function("affine", [s.x, s.body], [s.ddq_drift, s.ddq_gain])
        f_m, g_m = affine(x, self.model_body(p))
        q, dq = x[:NQ], x[NQ:]
        alpha, th_p, th_m, eps, a = self._unpack(p)
        y, dy = outputs(q, dq, alpha, th_p, th_m)
        Jy = output_jacobian(q, alpha, th_p, th_m)
        Lf2 = ca.jtimes(dy, x, ca.vertcat(dq, f_m))
        LgLf = ca.mtimes(Jy, g_m)
        v = finite_time_feedback(y, dy, eps, a)
        if v_offset is not None:
            v = v + v_offset
        u_io = ca.solve(LgLf, -Lf2 + v)
        return y, dy, Lf2, LgLf, v, u_io

    def output_terms(self, x, p, w=None):
        """(y, dy, v): the virtual-constraint outputs, their rates and the virtual input
        (psi_a's, plus the held offset with ``v_offset``)."""
        y, dy, _, _, v, _ = self.terms(x, p, self._v_offset(w))
        return y, dy, v

    def loss_metric(self, x, p):
        """The model's (L_gL_f y)^-1 with ``loss_metric="torque"``; None (identity) otherwise."""
        if self.loss_metric_name != "torque":
            return None
        _, _, _, LgLf, _, _ = self.terms(x, p)
        return ca.inv(LgLf)

    def _v_offset(self, w):
        if not self.v_offset or w is None:
            return None
        return w[NU * NU + NU:NU * NU + 2 * NU]

    def expression(self, x, p, w):
        _, _, _, _, v, u_io = self.terms(x, p, self._v_offset(w))
        if not self.correction:
            return u_io
        A = ca.reshape(w[:NU * NU], NU, NU)
        beta = w[NU * NU:NU * NU + NU]
        return u_io + ca.mtimes(A, v) + beta

    # -------------------------------------------------------------- numeric
    def _io_terms_functions(self) -> list[ca.Function]:
        x = ca.SX.sym("x", NX)
        p = ca.SX.sym("p", self.n_params)
        y, dy, Lf2, LgLf, v, u_io = self.terms(x, p)
        return [cse_function("io_terms", [x, p], [u_io, v, y, dy, Lf2, LgLf],
                             ["x", "p"], ["u_io", "v", "y", "dy", "Lf2y", "LgLfy"])]

    @cached_property
    def _numeric(self) -> FastFunction:
        """io_terms(x, p) from the library of this structure (shared by every model and gait)."""
        fns, _ = shared_build("rabbit_io", "io-terms-" + self.structure_key(), self._io_terms_functions)
        return FastFunction(fns["io_terms"])


    def evaluate(self, x) -> dict[str, np.ndarray]:
        """Numeric u_IO(x), v(x), y, dy, Lf2y, LgLfy at state ``x`` (stance-foot frame).

        Raises
        ------
        SingularDecouplingError
            If L_gL_f y is singular at ``x`` (the torque would be infinite).
        """
        x = check_vector(x, NX, "x")
        u, v, y, dy, Lf2, LgLf = self._numeric(x, self.parameters())
        if not np.all(np.isfinite(u)) or np.linalg.cond(LgLf) > 1e12:
            raise SingularDecouplingError(
                f"L_gL_f y is singular at x (condition number {np.linalg.cond(LgLf):.3g})")
        return {"u_io": u, "v": v, "y": y, "dy": dy, "Lf2y": Lf2, "LgLfy": LgLf}

    def u_io(self, x) -> np.ndarray:
        """Linearizing torque u_IO(x) = (L_gL_f y)^-1 (-L_f^2 y + v) [N m] (no saturation)."""
        return self.evaluate(x)["u_io"]

    def v(self, x) -> np.ndarray:
        """Finite-time virtual input v(x) = psi_a(y, eps dy)/eps^2 [rad/s^2]."""
        return self.evaluate(x)["v"]

    _BATCH = 1024

    @cached_property
    def _y_norm_batch(self) -> FastFunction:
        """||y|| for a block of states (14 x _BATCH), gait parameters broadcast (SX VM)."""
        x = ca.SX.sym("x", NX)
        p = ca.SX.sym("p", self.n_params)
        alpha, th_p, th_m, _, _ = self._unpack(p)
        y, _ = outputs(x[:NQ], x[NQ:], alpha, th_p, th_m)
        f = ca.Function("y_norm", [x, p], [ca.norm_2(y)], ["x", "p"], ["y_norm"])
        return FastFunction(f.map("y_norm_map", "serial", self._BATCH, [1], []))  # p not repeated

    def tracking_error(self, X: np.ndarray) -> np.ndarray:
        """||y|| along an array of states (N x 14) [rad], evaluated in blocks."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.ndim != 2 or X.shape[1] != NX:
            raise ValueError(f"states must have shape (N, {NX}), got {X.shape}")
        if not np.all(np.isfinite(X)):
            rows = np.flatnonzero(~np.all(np.isfinite(X), axis=1))
            raise ValueError(f"states contain non-finite values in rows {rows[:10].tolist()}"
                             + (" ..." if len(rows) > 10 else "") + ": refusing to evaluate")
        p = self.parameters()
        out = np.empty(len(X))
        B = self._BATCH
        block = np.zeros((NX, B), order="F")
        for i in range(0, len(X), B):
            n = min(B, len(X) - i)
            block[:, :n] = X[i:i + n].T
            out[i:i + n] = np.ravel(self._y_norm_batch(block, p))[:n]
        return out

    def decoupling_report(self, states=None, max_condition: float = 1e6) -> DecouplingReport:
        """Conditioning of L_gL_f y along the gait nodes (or given states).

        Raises
        ------
        SingularDecouplingError
            If any condition number exceeds ``max_condition``.
        """
        X = self.gait.nodes_x if states is None else np.atleast_2d(states)
        p = self.parameters()
        values, smin = [], np.inf
        for x in X:
            LgLf = self._numeric(x, p)[5]
            sv = np.linalg.svd(LgLf, compute_uv=False)
            values.append(sv[0] / sv[-1] if sv[-1] > 0 else np.inf)
            smin = min(smin, sv[-1])
        conds = np.array(values)
        if not np.all(conds < max_condition):
            k = int(np.argmax(conds))
            raise SingularDecouplingError(
                f"L_gL_f y is ill-conditioned along the gait: condition number {conds[k]:.3g} at "
                f"node {k} (limit {max_condition:g})")
        return DecouplingReport(min_singular_value=float(smin),
                                max_condition_number=float(conds.max()), condition_numbers=conds)


def exact_correction(controller: IOController, x, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The correction that makes the IO controller exact on a uniformly scaled plant.

    With every mass and inertia of the plant ``scale`` times the model's, the
    plant's constrained dynamics are ``ddq = f_m + g_m u / s`` (the drift is
    unchanged), so ``u = s u_IO`` linearizes exactly:

    .. math::

        \\alpha^* = (s - 1)(L_gL_f y)^{-1}, \\qquad
        \\beta^* = -(s - 1)(L_gL_f y)^{-1} L_f^2 y

    with the Lie derivatives of the controller's (nominal) model at ``x``.

    Parameters
    ----------
    controller : IOController
        The original controller (its model is the nominal one).
    x : array_like (14)
        State, stance-foot frame.
    scale : float
        Plant mass/inertia scale s.

    Returns
    -------
    gain : ndarray (4, 4) [N m s^2/rad]
        The gain alpha*(x).
    beta : ndarray (4) [N m]
    """
    e = controller.evaluate(x)
    inv = np.linalg.inv(e["LgLfy"])
    return (scale - 1.0) * inv, -(scale - 1.0) * inv @ e["Lf2y"]


def exact_correction_of_plant(controller: IOController, oracle: IOController, x) -> tuple[np.ndarray, np.ndarray]:
    """The correction that makes the IO controller exact on any plant of rigid-body parameters.

    The oracle is the IO controller on the plant's parameters (:class:`rabbit_hzd.plant.PlantSpec`
    changes all of them and the joint damping), so ``u_IO,plant - u_IO,model`` is the exact
    correction, affine in v:

    .. math::

        \\alpha^* = A_p^{-1} - A_m^{-1}, \\qquad
        \\beta^* = A_m^{-1} L_f^2 y_m - A_p^{-1} L_f^2 y_p

    with :math:`A = L_gL_f y` of the plant (p) and of the model (m) at ``x``. For a uniform scale
    s it is :func:`exact_correction` (A_p = A_m / s, L_f^2 y_p = L_f^2 y_m; that needs a model
    without rotor inertia and joint damping, which ``RabbitParams.scaled`` leaves unscaled, as
    in every shipped gait).

    Returns
    -------
    gain : ndarray (4, 4) [N m s^2/rad]
    beta : ndarray (4) [N m]
    """
    em, ep = controller.evaluate(x), oracle.evaluate(x)
    inv_m, inv_p = np.linalg.inv(em["LgLfy"]), np.linalg.inv(ep["LgLfy"])
    return inv_p - inv_m, inv_m @ em["Lf2y"] - inv_p @ ep["Lf2y"]


class CorrectedLaw(FeedbackLaw):
    """A learned correction on top of any law: ``u = u_base(x, p_base, w_base) + alpha v + beta``.

    ``v`` is psi_a's virtual input of ``io`` (an :class:`IOController` without its own correction: the
    gait's outputs on the nominal model), so that the correction reads as the paper's
    alpha(x) v + beta(x) whatever the base law is.  The held vector is ``[vec(alpha) (16), beta (4),
    w_base (base.n_hold)]`` and the parameters ``[p_base, p_io]``; the outputs the closed loop measures
    (its loss ||v - ydd||^2) are ``io``'s.  A user's plain-callable base is a
    :class:`~rabbit_hzd.feedback.HeldTorque` whose torque is held in ``w_base``.
    """

    def __init__(self, base: FeedbackLaw, io: IOController) -> None:
        if not isinstance(base, FeedbackLaw) or isinstance(base, CorrectedLaw):
            raise ValueError("CorrectedLaw.base must be a FeedbackLaw (not itself corrected), got "
                             f"{type(base).__name__}")
        if not isinstance(io, IOController) or io.correction:
            raise ValueError("CorrectedLaw.io must be an IOController without its own correction")
        self.base, self.io = base, io
        self.n_params = base.n_params + io.n_params
        self.n_hold = NU * NU + NU + base.n_hold

    def structure_key(self) -> str:
        return f"corrected-v1[{self.base.structure_key()}]+{self.io.structure_key()}"

    def parameters(self) -> np.ndarray:
        return np.concatenate([np.asarray(self.base.parameters(), float), self.io.parameters()])

    def default_hold(self) -> np.ndarray:
        return np.concatenate([np.zeros(NU * NU + NU), np.asarray(self.base.default_hold(), float)])

    def _split(self, p, w):
        nb = self.base.n_params
        return p[:nb], p[nb:], (w[NU * NU + NU:] if self.base.n_hold else ca.SX.zeros(1))

    def expression(self, x, p, w):
        p_base, p_io, w_base = self._split(p, w)
        _, _, _, _, v, _ = self.io.terms(x, p_io)
        A = ca.reshape(w[:NU * NU], NU, NU)
        return self.base.expression(x, p_base, w_base) + ca.mtimes(A, v) + w[NU * NU:NU * NU + NU]

    def output_terms(self, x, p, w=None):
        return self.io.output_terms(x, p[self.base.n_params:])

    def model_slice(self) -> slice:
        sl = self.io.model_slice()
        nb = self.base.n_params
        return slice(sl.start + nb, sl.stop + nb)

    def loss_metric(self, x, p):
        return self.io.loss_metric(x, p[self.base.n_params:])
