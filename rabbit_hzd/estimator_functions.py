"""The adaptive estimators' one-sample updates as CasADi functions, compiled once and run from C or Python.

Each estimator of :mod:`rabbit_hzd.adaptive` is a state machine sampled every period: at a sample it reads
the robot's state, updates its least squares on the period just ended and returns the held correction
[vec(alpha), beta] (20) of the period that begins.  Its whole memory is one vector ``s`` (the layout of
:func:`state_layout`), so one function

.. math::

    (w, s^+, \\text{trace}, \\text{ok}) = \\text{sample}(t, x, s, p_s, w_r)

holds the estimator: ``p_s`` = [p_law of the nominal IO controller, the torque limit (4, inf for none), the
settings of :data:`SETTING_FIELDS`] and ``w_r`` the inner correction (20; zeros for none), added as
``scale * w_r``.  ``trace`` is what the history records at the sample (t, the applied mass scale, and for the
inertial estimator its 11 estimates); ``ok`` is 0 where the model's decoupling matrix is numerically singular
(the sample's torque is then undefined).

The compiled closed loop (``csrc/held.c``) calls the generated C of this function at every sample between
impacts, so an adaptive walk makes no Python call per period; :class:`rabbit_hzd.adaptive.AdaptiveMassScale`
calls the same compiled function from Python where a Python correction or engine samples it.  One
implementation serves both.

Conventions: torques are clipped to the limit as the plant saturates them; a matrix is numerically singular
where its 1-norm condition number ``||A||_1 ||A^-1||_1`` exceeds the bound (1e12 for the model's decoupling
matrix, 1e10 for the estimated model's, whose correction is then zero: the model's controller).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from .kinematics import NU, NX

if TYPE_CHECKING:
    from .compiled import FastFunction
    from .controller import IOController

__all__ = ["ESTIMATOR_KINDS", "SETTING_FIELDS", "state_layout", "state_size", "trace_size",
           "sample_functions", "estimator_kind", "N_HELD", "inertial_regressor", "inertial_update"]

ESTIMATOR_KINDS = ("scale", "scale-damping", "inertial")
"""The estimators' structures: the mass scale, the mass scale and the joint damping, the nine inertial
parameters with the damping and the lag (:class:`rabbit_hzd.adaptive.AdaptiveSettings`)."""

SETTING_FIELDS = ("period", "forgetting", "scale_min", "scale_max", "min_excitation", "damping_max", "ridge",
                  "initial_scale")
"""The numeric settings at the end of ``p_s``, in order (:class:`rabbit_hzd.adaptive.AdaptiveSettings`)."""

N_HELD = NU * NU + NU
"""Length of the held correction [vec(alpha), beta]."""

N_INERTIAL = 9
"""The inertial entries (m, m c, J of torso, femur, tibia) at the head of the body vector."""

_LAYOUTS: dict[str, tuple[tuple[str, int], ...]] = {
    "scale": (("t_prev", 1), ("has_prev", 1), ("w", N_HELD), ("dy0", NU), ("lf2y0", NU), ("phi0", NU),
              ("fric0", NU), ("theta", 1), ("var", 1), ("psi", 1), ("info", 4), ("updates", 1)),
    "inertial": (("t_prev", 1), ("has_prev", 1), ("w", N_HELD), ("estimate", N_INERTIAL + 2),
                 ("info", (N_INERTIAL + 3) ** 2), ("rhs", N_INERTIAL + 3), ("updates", 1), ("YM0", 5 * N_INERTIAL),
                 ("YF0", 5 * N_INERTIAL), ("M00", 5), ("F00", 5), ("Bu0", 5), ("qa0", NU), ("Bm0", 5),
                 ("minus_ok", 1)),
}
_LAYOUTS["scale-damping"] = _LAYOUTS["scale"]


def estimator_kind(parameters: str, damping: bool) -> str:
    """The structure (:data:`ESTIMATOR_KINDS`) of an estimator's settings."""
    if parameters == "inertial":
        return "inertial"
    return "scale-damping" if damping else "scale"


def state_layout(kind: str) -> dict[str, slice]:
    """Where each entry of the estimator's state vector ``s`` sits (``info`` column-major)."""
    if kind not in _LAYOUTS:
        raise ValueError(f"estimator kind must be one of {ESTIMATOR_KINDS}, got {kind!r}")
    out, i = {}, 0
    for name, n in _LAYOUTS[kind]:
        out[name] = slice(i, i + n)
        i += n
    return out


def state_size(kind: str) -> int:
    """Length of the state vector ``s`` of ``kind``."""
    return max(s.stop for s in state_layout(kind).values())


def trace_size(kind: str) -> int:
    """Length of a sample's trace: t and the applied mass scale, then the 11 estimates of the inertial one."""
    return 2 + (N_INERTIAL + 2 if kind == "inertial" else 0)


def _cond1_over(A: ca.SX, A_inv: ca.SX, bound: float) -> ca.SX:
    """1 where the 1-norm condition number of A exceeds ``bound`` (or is not finite), else 0."""
    n1 = ca.mmax(ca.sum1(ca.fabs(A)))
    n2 = ca.mmax(ca.sum1(ca.fabs(A_inv)))
    c = n1 * n2
    return ca.logic_or(ca.logic_not(_finite(c)), c > bound)


def _finite(e: ca.SX) -> ca.SX:
    """1 where every entry of ``e`` is finite (neither inf nor NaN)."""
    flat = ca.vec(e)
    ok = ca.SX(1)
    for k in range(flat.numel()):
        v = flat[k]
        ok = ca.logic_and(ok, ca.logic_and(v == v, ca.fabs(v) < np.inf))
    return ok


def _settings(ps: ca.SX, start: int) -> dict[str, ca.SX]:
    return {name: ps[start + i] for i, name in enumerate(SETTING_FIELDS)}


def _torque(u_io, v, w, lim):
    """The torque of the held correction ``w`` at a sample, saturated as the plant saturates it."""
    u = u_io + ca.mtimes(ca.reshape(w[:NU * NU], NU, NU), v) + w[NU * NU:N_HELD]
    return ca.fmin(ca.fmax(u, -lim), lim)


def _inv4(A: ca.SX) -> ca.SX:
    """Inverse of a 4 x 4 matrix (CasADi's symbolic solve against the identity; a singular or nearly singular
    matrix is caught by the condition bound)."""
    return ca.solve(A, ca.SX.eye(A.shape[0]))


def _scale_function(ctl: IOController, damping: bool) -> ca.Function:
    lay = state_layout("scale")
    ns, n_law = state_size("scale"), ctl.n_params
    t, x = ca.SX.sym("t"), ca.SX.sym("x", NX)
    s, ps, wr = ca.SX.sym("s", ns), ca.SX.sym("p", n_law + NU + len(SETTING_FIELDS)), ca.SX.sym("w_inner", N_HELD)
    p_law, lim = ps[:n_law], ps[n_law:n_law + NU]
    st = _settings(ps, n_law + NU)
    get = {k: s[sl] for k, sl in lay.items()}
    _, dy, lf2, A, v, u_io = ctl.terms(x, p_law)
    dq_a = x[7 + 2:7 + 6]
    T = t - get["t_prev"]
    period = st["period"]
    whole = ca.logic_and(get["has_prev"] > 0.5, ca.fabs(T - period) <= 1e-9 * ca.fmax(1.0, period))
    z = (dy - get["dy0"]) / T - 0.5 * (get["lf2y0"] + lf2)
    phi = 0.5 * (get["phi0"] + ca.mtimes(A, _torque(u_io, v, get["w"], lim)))
    theta, var, psi, info = get["theta"], get["var"], get["psi"], ca.reshape(get["info"], 2, 2)
    lam = st["forgetting"]
    if damping:
        Phi = ca.horzcat(phi, -0.5 * (get["fric0"] + ca.mtimes(A, dq_a)))
        ok = ca.logic_and(ca.logic_and(whole, _finite(Phi)), ca.logic_and(_finite(z),
                          ca.sumsqr(Phi[:, 0]) >= st["min_excitation"]))
        info1 = lam * info + ca.mtimes(Phi.T, Phi)
        est = ca.vertcat(theta, psi)
        r = ca.mtimes(Phi.T, z - ca.mtimes(Phi, est))
        det = info1[0, 0] * info1[1, 1] - info1[0, 1] * info1[1, 0]
        step = ca.vertcat(info1[1, 1] * r[0] - info1[0, 1] * r[1], -info1[1, 0] * r[0] + info1[0, 0] * r[1]) / det
        est1 = est + step
        theta1, psi1, var1 = est1[0], est1[1], info1[1, 1] / det
        info_new = ca.vec(info1)
    else:
        pp = ca.dot(phi, phi)
        ok = ca.logic_and(ca.logic_and(whole, _finite(pp)), ca.logic_and(_finite(z), pp >= st["min_excitation"]))
        gain = var / (lam + var * pp)
        theta1 = theta + gain * ca.dot(phi, z - theta * phi)
        var1 = (var - gain * var * pp) / lam
        psi1, info_new = psi, get["info"]
    theta = ca.if_else(ok, theta1, theta)
    var = ca.if_else(ok, var1, var)
    psi = ca.if_else(ok, psi1, psi)
    info_out = ca.if_else(ok, info_new, get["info"])
    updates = get["updates"] + ca.if_else(ok, 1, 0)
    s_hat = ca.if_else(theta > 0, ca.fmin(ca.fmax(1.0 / theta, st["scale_min"]), st["scale_max"]), st["scale_max"])
    b_hat = (ca.if_else(theta > 0, ca.fmin(ca.fmax(psi / theta, 0.0), st["damping_max"]), 0.0) if damping
             else ca.SX(0))
    a_inv = _inv4(A)
    alpha = (s_hat - 1.0) * a_inv
    beta = -(s_hat - 1.0) * ca.mtimes(a_inv, lf2) + b_hat * dq_a
    w = ca.vertcat(ca.vec(alpha), beta) + s_hat * wr
    good = ca.logic_and(_finite(u_io), ca.logic_not(_cond1_over(A, a_inv, 1e12)))
    new = {"t_prev": t, "has_prev": ca.SX(1), "w": w, "dy0": dy, "lf2y0": lf2,
           "phi0": ca.mtimes(A, _torque(u_io, v, w, lim)), "fric0": ca.mtimes(A, dq_a), "theta": theta,
           "var": var, "psi": psi, "info": info_out, "updates": updates}
    s_out = ca.vertcat(*[new[name] for name, _ in _LAYOUTS["scale"]])
    trace = ca.vertcat(t, s_hat)
    return ca.Function("rh_estimator_sample", [t, x, s, ps, wr], [w, s_out, trace, good],
                       ["t", "x", "s", "p", "w_inner"], ["w", "s_next", "trace", "ok"])


def inertial_update(info, rhs, est, z, phi, ok, st: dict, prior) -> tuple:
    """The inertial estimator's least-squares step (symbolic): the forgetting-weighted normal equations with
    the fixed ridge at the prior, the bounds and the physical projection; unchanged where ``ok`` is 0.
    Returns (info, rhs, est, updated)."""
    from .dynamics import ldl_solve

    n = N_INERTIAL + 3
    good = ca.logic_and(ca.logic_and(ok, _finite(phi)),
                        ca.logic_and(_finite(z), ca.sumsqr(phi) >= st["min_excitation"]))
    lam = st["forgetting"]
    info1 = lam * info + ca.mtimes(phi.T, phi)
    rhs1 = lam * rhs + ca.mtimes(phi.T, z)
    r = st["ridge"]
    ridge_diag = ca.vertcat(1e-6 * r, r * ca.SX.ones(n - 1))
    sol = ldl_solve(info1 + ca.diag(ridge_diag), rhs1 + ridge_diag * prior)
    e = ca.vertcat(sol[0] + sol[1:1 + N_INERTIAL], sol[1 + N_INERTIAL:])
    ratios = ca.fmin(ca.fmax(e[:N_INERTIAL], st["scale_min"]), st["scale_max"])
    b = ca.fmin(ca.fmax(e[N_INERTIAL], 0.0), st["damping_max"])
    tau = ca.fmin(ca.fmax(e[N_INERTIAL + 1], 0.0), 0.05)
    return info1, rhs1, ca.vertcat(ratios, b, tau), good


def _project(est, pi0):
    """Each link kept physical: J > (m c)^2 / m (plus 5 % of the model's margin), on the ratios ``est``."""
    pi = pi0 * est[:N_INERTIAL]
    m, mc, J = pi[:3], pi[3:6], pi[6:9]
    J = ca.fmax(J, mc ** 2 / m + 0.05 * (pi0[6:9] - pi0[3:6] ** 2 / pi0[:3]))
    return ca.vertcat(est[:6], J / pi0[6:9], est[N_INERTIAL:])


def _inertial_function(ctl: IOController) -> ca.Function:
    from .dynamics import input_matrix
    from .params import BODY_FIELDS

    lay = state_layout("inertial")
    ns, n_law = state_size("inertial"), ctl.n_params
    n = N_INERTIAL + 3
    t, x = ca.SX.sym("t"), ca.SX.sym("x", NX)
    s, ps, wr = ca.SX.sym("s", ns), ca.SX.sym("p", n_law + NU + len(SETTING_FIELDS)), ca.SX.sym("w_inner", N_HELD)
    p_law, lim = ps[:n_law], ps[n_law:n_law + NU]
    st = _settings(ps, n_law + NU)
    get = {k: s[sl] for k, sl in lay.items()}
    msl = ctl.model_slice()
    body0 = p_law[msl]
    pi0 = body0[:N_INERTIAL]
    Ba = ca.DM(np.asarray(input_matrix())[2:, :])
    _, dy, lf2, A, v, u_io = ctl.terms(x, p_law)
    regressor = _inertial_regressor_functions()[0]
    YM, YF, M0, F0 = regressor(x, body0)
    T = t - get["t_prev"]
    period = st["period"]
    has = get["has_prev"] > 0.5
    whole = ca.logic_and(has, ca.fabs(T - period) <= 1e-9 * ca.fmax(1.0, period))
    use = ca.logic_and(whole, get["minus_ok"] > 0.5)
    YM0, YF0 = ca.reshape(get["YM0"], 5, N_INERTIAL), ca.reshape(get["YF0"], 5, N_INERTIAL)
    u1 = _torque(u_io, v, get["w"], lim)
    ratios = ca.mtimes((YM - YM0) + 0.5 * T * (YF0 + YF), ca.diag(pi0))
    phi = ca.horzcat(ca.sum2(ratios), ratios, ca.mtimes(Ba, x[2:6] - get["qa0"]), ca.mtimes(Ba, u1) - get["Bm0"])
    z = 0.5 * T * (get["Bu0"] + ca.mtimes(Ba, u1)) - (M0 - get["M00"]) - 0.5 * T * (get["F00"] + F0)
    prior = ca.vertcat(st["initial_scale"], ca.SX.zeros(n - 1))
    info = ca.reshape(get["info"], n, n)
    info1, rhs1, est1, good = inertial_update(info, get["rhs"], get["estimate"], z, phi, use, st, prior)
    est1 = _project(est1, pi0)
    est = ca.if_else(good, est1, get["estimate"])
    info_out = ca.if_else(good, ca.vec(info1), get["info"])
    rhs_out = ca.if_else(good, rhs1, get["rhs"])
    updates = get["updates"] + ca.if_else(good, 1, 0)
    # the IO controller of the estimated model, held: alpha = hat A^-1 - A^-1, beta = A^-1 Lf2y - hat A^-1 hat Lf2y
    body = ca.vertcat(pi0 * est[:N_INERTIAL], body0[N_INERTIAL:])
    jd = BODY_FIELDS.index("joint_damping")
    body = ca.vertcat(body[:jd], est[N_INERTIAL], body[jd + 1:])
    p_hat = ca.vertcat(p_law[:msl.start], body, p_law[msl.stop:])
    _, _, lf2_hat, A_hat, _, _ = ctl.terms(x, p_hat)
    a_hat, a_m = _inv4(A_hat), _inv4(A)
    bad = ca.logic_or(ca.logic_not(ca.logic_and(_finite(A_hat), _finite(lf2_hat))), _cond1_over(A_hat, a_hat, 1e10))
    held = ca.vertcat(ca.vec(a_hat - a_m), ca.mtimes(a_m, lf2) - ca.mtimes(a_hat, lf2_hat))
    held = ca.if_else(bad, ca.SX.zeros(N_HELD), held)
    m = pi0[:3] * est[:3]
    scale = (m[0] + 2 * m[1] + 2 * m[2]) / (pi0[0] + 2 * pi0[1] + 2 * pi0[2])
    w = held + scale * wr
    first = ca.logic_not(has)
    u_minus = _torque(u_io, v, ca.if_else(first, w, get["w"]), lim)
    new = {"t_prev": t, "has_prev": ca.SX(1), "w": w, "estimate": est, "info": info_out, "rhs": rhs_out,
           "updates": updates, "YM0": ca.vec(YM), "YF0": ca.vec(YF), "M00": M0, "F00": F0,
           "Bu0": ca.mtimes(Ba, _torque(u_io, v, w, lim)), "qa0": x[2:6], "Bm0": ca.mtimes(Ba, u_minus),
           "minus_ok": ca.if_else(ca.logic_or(first, whole), 1, 0)}
    s_out = ca.vertcat(*[new[name] for name, _ in _LAYOUTS["inertial"]])
    good_model = ca.logic_and(_finite(u_io), ca.logic_not(_cond1_over(A, a_m, 1e12)))
    trace = ca.vertcat(t, scale, est)
    return ca.Function("rh_estimator_sample", [t, x, s, ps, wr], [w, s_out, trace, good_model],
                       ["t", "x", "s", "p", "w_inner"], ["w", "s_next", "trace", "ok"])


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


def _functions(ctl: IOController, kind: str) -> Sequence[ca.Function]:
    from .compiled import cse_function

    f = _inertial_function(ctl) if kind == "inertial" else _scale_function(ctl, kind == "scale-damping")
    ins = [f.sx_in(i) for i in range(f.n_in())]
    return [cse_function(f.name(), ins, f.call(ins), f.name_in(), f.name_out())]


def _label(structure: str, kind: str) -> str:
    return f"estimator-sample-v1-{kind}-{structure}"


def sample_functions(ctl: IOController, kind: str):
    """The compiled ``rh_estimator_sample`` of an estimator ``kind`` on the controller's structure (any gait of
    its degree, any model: p_law is a run-time input): ``(functions, library path or None)`` of
    :func:`~rabbit_hzd.compiled.shared_build`."""
    from .compiled import shared_build

    if kind not in ESTIMATOR_KINDS:
        raise ValueError(f"estimator kind must be one of {ESTIMATOR_KINDS}, got {kind!r}")
    return shared_build("rabbit_estimator", _label(ctl.structure_key(), kind), lambda: _functions(ctl, kind))
