"""The compiled closed-loop vector field and its event-detecting stance integrator.

For a plant (:class:`~rabbit_hzd.model.RabbitModel`) and a
:class:`~rabbit_hzd.feedback.FeedbackLaw`, two CasADi functions are generated:

``rh_field(x, p, w) -> (xdot, u, lam, mon, u_cmd, obs)``
    ``u = clip(law(x, p_law, w), -u_max, u_max)``, ``xdot = [dq; f_p(x) + g_p(x) u]``
    with the plant's constrained dynamics, ``lam`` the stance contact force and
    ``mon = [g, dg, ahead]`` (swing-foot height above the stance foot, its rate,
    swing-foot x relative to the stance foot), ``u_cmd`` the torque before
    saturation (a non-finite command stops the run).
    ``p = [u_max (4), body (the plant's body vector), T (the lag's time constant, with a lag
    only), p_law]`` (:meth:`StanceField.parameter_layout`): the plant is a run-time input, so one
    library serves every plant of a structure (law structure, with or without a lag).
    ``obs = [y, dy, v, ydd, defect]`` (4 each, :data:`OBS_LAYOUT`) for a law with outputs
    (:meth:`~rabbit_hzd.feedback.FeedbackLaw.output_terms`): the outputs, their
    rates, the virtual input, the *plant's* output acceleration
    ``ydd = d/dt dy`` along ``xdot`` with the applied torque, exact (no finite
    differences), and the linearization defect ``W (v - ydd)`` in the law's loss
    metric ``W`` (:meth:`~rabbit_hzd.feedback.FeedbackLaw.loss_metric`; the identity
    by default, so the loss is the paper's ``||v - ydd||^2``); zeros otherwise.
``rh_monitor(x, p) -> mon``
    The guard quantities alone (cheap; used while locating an event).

They are compiled together with ``csrc/hybrid.c`` (RK4, guard location by
Illinois regula falsi on the integrator's own partial step, failure checks),
which :class:`StanceIntegrator` calls through ``ctypes``.  Without a compiler
the same algorithm runs in Python on the SX functions (slow, for portability).

For a :class:`~rabbit_hzd.feedback.SampledQpLaw` (the CLF-QP) a third function is generated,
``rh_qp_data(x, p, w, contact) -> (H, g, A, uba, lbx, ubx, V, required, u_fallback)``, and
``csrc/qp.c`` (a dense dual active-set solver and its KKT check) and ``csrc/sampled.c`` (the
sampling driver) are compiled with it: the QP is solved every control period inside the
compiled integrator, no Python per sample (:class:`QpSamplerState` holds its clock, its
held torque and its counts).  That path has no Python mirror: without a compiler the caller
samples the QP from Python (:class:`~rabbit_hzd.clf_qp.ClfQpSampler`).
"""
from __future__ import annotations

import ctypes
import enum
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .compiled import FastFunction, cse_function, shared_build, source_digest
from .dynamics import runtime_model
from .feedback import QP_OPTION_FIELDS, FeedbackLaw, SampledQpLaw
from .kinematics import NQ, NU, NX
from .model import RabbitModel, check_vector
from .params import N_BODY

__all__ = ["Status", "FailureLimits", "StanceField", "StanceIntegrator", "N_RECORD", "METHODS",
           "N_OBS", "N_OBS_OUT", "OBS_LAYOUT", "c_layout_header", "N_LIMITS", "ADAPTIVE", "N_INFO", "LIMIT_FIELDS",
           "INFO_FIELDS",
           "LIMIT_INDEX", "INFO_INDEX",
           "IntegrationInfo", "QpSamplerState", "QP_STAT_FIELDS", "N_QP_STATS", "sampled_layout_header"]

METHODS = ("rk4", "dopri5", "dop853")
"""Integration methods: fixed-step classical RK4, adaptive Dormand-Prince 5(4) and adaptive
Dormand-Prince 8(5,3) (the high-accuracy option: ``docs/benchmarks.md``)."""

ADAPTIVE = ("dopri5", "dop853")
"""The adaptive methods (error control ``atol + rtol |x_i|``; ``h`` is the initial step guess)."""

N_RECORD = 1 + NX + NU + 2
"""Columns of a recorded row: t, x (14), u (4), lambda (2)."""

OBS_LAYOUT: dict[str, Any] = {"y": slice(0, 4), "dy": slice(4, 8), "v": slice(8, 12), "ydd": slice(12, 16),
              "defect": slice(16, 20), "u": slice(20, 24), "loss": 24, "loss_integral": 25,
              "friction_use_max": 26, "normal_force_min": 27}
"""Entries of the integrator's observation vector (``NOBS_OUT`` in ``csrc/hybrid.c``):
outputs y [rad], rates dy [rad/s], virtual input v and plant output acceleration
ydd [rad/s^2], the defect W (v - ydd) in the law's loss metric (W = I: [rad/s^2]),
applied torque u [N m] at the final state, the loss ||W (v - ydd)||^2 there (W = I:
[rad^2/s^4]) and its integral over the call; over the call's step
points, the largest use of the friction cone |lam_x|/(mu lam_y) (1e6 where lam_y <= 0)
and the smallest stance normal force lam_y [N]."""

N_OBS = 20
"""Length of the ``obs`` output of ``rh_field``: [y, dy, v, ydd, defect]."""

N_OBS_OUT = 28
"""Length of the observation vector returned by :meth:`StanceIntegrator.integrate`."""

_I_LOSS_INT, _I_FUSE, _I_FY = (OBS_LAYOUT[k] for k in ("loss_integral", "friction_use_max",
                                                        "normal_force_min"))

LIMIT_FIELDS = ("hip_min", "torso_min", "torso_max", "mu", "lam_y_min", "event_time_tol", "guard",
                "check_contact_forces", "diverge_torque", "diverge_rate")
"""The entries of :meth:`FailureLimits.vector`, in order (``LIM_*`` in ``csrc/hybrid.c``)."""

N_LIMITS = len(LIMIT_FIELDS)
"""Length of :meth:`FailureLimits.vector`."""

LIMIT_INDEX = {name: i for i, name in enumerate(LIMIT_FIELDS)}
"""Position of each :data:`LIMIT_FIELDS` entry in the packed limit vector."""
_LIM = LIMIT_INDEX

INFO_FIELDS = ("steps", "evaluations", "final_guard", "event_bracket", "next_step", "rejected")
"""The entries of the integrator statistics vector ``info``, in order (``INFO_*`` in ``csrc/hybrid.c``):
accepted steps, field evaluations, final guard value g [m], width of the final event bracket [s],
next step size [s], rejected adaptive steps."""

N_INFO = len(INFO_FIELDS)
"""Length of the integrator statistics vector ``info``."""

INFO_INDEX = {name: i for i, name in enumerate(INFO_FIELDS)}
"""Position of each :data:`INFO_FIELDS` entry in the statistics vector."""
_INFO = INFO_INDEX


QP_STAT_FIELDS = ("solves", "failed", "relaxed", "bounded", "contact_dropped", "iterations_max",
                  "solve_ns_total", "solve_ns_max", "last_dropped", "last_failed")
"""The counts of a :class:`QpSamplerState` (``QPS_*`` in ``csrc/sampled.c``): solves, failed solves
(KKT check failed: the fallback torque was held), relaxed solutions (the relaxation above
``relax_fraction`` of the required decrease), bounded ones (a torque at its limit), solves whose
contact rows were dropped (infeasible with them), the most active-set iterations of a solve, the
solver's total and largest wall time [ns], and whether the latest sample dropped its contact rows
or failed (0/1: the torque held when a run stops); a histogram of the solve times follows."""

QP_HIST_NS = 25.0
"""Width of a bin of the solve-time histogram [ns]."""

QP_HIST_BINS = 2000
"""Bins of the solve-time histogram (0 to 50 us), and one more for longer solves."""

N_QP_STATS = len(QP_STAT_FIELDS) + QP_HIST_BINS + 1
"""Length of a :class:`QpSamplerState` ``stats`` vector."""


def sampled_layout_header(law: SampledQpLaw) -> str:
    """``rh_sampled.h``: the QP's size, the held torque's length, the option and count layouts
    of ``csrc/sampled.c``, generated from :data:`~rabbit_hzd.feedback.QP_OPTION_FIELDS` and
    :data:`QP_STAT_FIELDS` (the status codes are :func:`c_layout_header`'s)."""
    lines = ["/* Generated by rabbit_hzd.stance_field.sampled_layout_header(): do not edit. */",
             "#ifndef RH_SAMPLED_H", "#define RH_SAMPLED_H",
             f"#define QPN {law.n_qp}", f"#define QPM {law.n_rows}", f"#define NSAMPLED {law.n_sampled}",
             f"#define QP_HIST_NS {QP_HIST_NS!r}", f"#define QP_HIST_BINS {QP_HIST_BINS}",
             f"#define QP_HIST0 {len(QP_STAT_FIELDS)}"]
    lines += [f"#define QPO_{name.upper()} {i}" for i, name in enumerate(QP_OPTION_FIELDS)]
    lines += [f"#define QPS_{name.upper()} {i}" for i, name in enumerate(QP_STAT_FIELDS)]
    return "\n".join(lines + ["#endif", ""])


def c_layout_header(nx: int = NX) -> str:
    """The C array layouts of ``csrc/hybrid.c`` (``rh_layout.h``), generated from this module.

    ``NX`` (the integrated state: ``nx``, 14, or 18 with an actuator lag's motor torques),
    ``NXP`` (the robot's 14), ``NREC`` (1 + nx + 4 + 2), ``NOBS`` (:data:`N_OBS`), ``NOBS_OUT``
    (:data:`N_OBS_OUT`), ``NLIM``/``LIM_<FIELD>`` (:data:`LIMIT_FIELDS`), ``NINFO``/``INFO_<FIELD>``
    (:data:`INFO_FIELDS`), ``OBS_<ENTRY>`` (the start of each :data:`OBS_LAYOUT` entry) and the status codes
    ``RHS_<NAME>`` (:class:`Status`): the
    Python layout is the one source of truth, so the two cannot disagree.
    """
    lines = ["/* Generated by rabbit_hzd.stance_field.c_layout_header(): do not edit. */",
             "#ifndef RH_LAYOUT_H", "#define RH_LAYOUT_H",
             f"#define NX {nx}", f"#define NXP {NX}", f"#define NREC {1 + nx + NU + 2}",
             f"#define NOBS {N_OBS}",
             f"#define NOBS_OUT {N_OBS_OUT}", f"#define NLIM {N_LIMITS}", f"#define NINFO {N_INFO}"]
    lines += [f"#define LIM_{name.upper()} {i}" for i, name in enumerate(LIMIT_FIELDS)]
    lines += [f"#define INFO_{name.upper()} {i}" for i, name in enumerate(INFO_FIELDS)]
    for name, where in OBS_LAYOUT.items():
        start = where.start if isinstance(where, slice) else where
        lines.append(f"#define OBS_{name.upper()} {start}")
    lines += [f"#define RHS_{status.name} {status.value}" for status in Status]  # hybrid.c's status codes
    lines.append("#define RH_SEG_N 6")  # the accumulator of hybrid.c's rh_segment (checked there at compile time)
    return "\n".join(lines + ["#endif", ""])


class Status(enum.IntEnum):
    """Why :meth:`StanceIntegrator.integrate` returned."""

    END = 0
    IMPACT = 1
    NON_FINITE = 2
    HIP_TOO_LOW = 3
    TORSO_LIMIT = 4
    STANCE_FOOT_PULLING = 5
    FRICTION_CONE = 6
    SWING_FOOT_SCUFF = 7
    FIELD_ERROR = 8
    ALLOCATION = 9
    NON_FINITE_TORQUE = 10
    STEP_TOO_SMALL = 11
    RECORD_FULL = 12
    DIVERGED = 13
    QP_FAILED = 14
    SAMPLE_FAILED = 15

    @property
    def reason(self) -> str:
        """Snake-case stop reason used in simulation results."""
        return {
            Status.NON_FINITE: "non_finite_state",
            Status.HIP_TOO_LOW: "hip_too_low",
            Status.TORSO_LIMIT: "torso_limit",
            Status.STANCE_FOOT_PULLING: "stance_foot_pulling",
            Status.FRICTION_CONE: "friction_cone",
            Status.SWING_FOOT_SCUFF: "swing_foot_scuff",
            Status.FIELD_ERROR: "evaluation_error",
            Status.ALLOCATION: "out_of_memory",
            Status.NON_FINITE_TORQUE: "non_finite_torque",
            Status.STEP_TOO_SMALL: "step_size_underflow",
            Status.RECORD_FULL: "record_full",
            Status.DIVERGED: "numerical_divergence",
            Status.QP_FAILED: "qp_failed",
            Status.SAMPLE_FAILED: "sample_failed",
            Status.IMPACT: "impact",
            Status.END: "end",
        }[self]


@dataclass(frozen=True)
class FailureLimits:
    """When a stance phase counts as a fall or a failure."""

    hip_min: float = 0.5
    """Lowest hip height above the stance foot [m] (legs are 0.8 m)."""
    torso_min: float = -0.8
    """Most backward torso angle q5 [rad]."""
    torso_max: float = 1.0
    """Most forward torso angle q5 [rad]."""
    lam_y_min: float = 0.0
    """The stance normal force must stay above this [N] (else the foot pulls on the ground)."""
    mu: float | None = None
    """Friction coefficient of the check; None takes the plant's ``params.mu``."""
    event_time_tol: float = 1e-12
    """Width of the final bracket of a located guard crossing [s]."""
    guard: bool = True
    """Detect swing-foot touchdown; False lets the swing foot pass the ground (tests of the flow)."""
    check_contact_forces: bool = True
    """Check the stance force (normal force > lam_y_min, inside the friction cone); False pins the foot regardless."""
    diverge_torque: float = 1e6
    """A commanded torque beyond this [N m] means the integration diverged: a numerical failure,
    not a fall (stop reason 'numerical_divergence').  Far above any command of a working
    controller (RABBIT's joints give about 100-200 N m; psi_a with a small epsilon and a large
    error commands 1e4), and far below what a diverging RK step produces (1e12 and more)."""
    diverge_rate: float = 1e3
    """A joint rate or hip velocity beyond this [rad/s, m/s] means the integration diverged
    (also under saturation, where the torque stays bounded)."""

    def __post_init__(self) -> None:
        for name in ("diverge_torque", "diverge_rate"):
            if not (getattr(self, name) > 0):
                raise ValueError(f"FailureLimits.{name} must be positive, got {getattr(self, name)!r}")
        for name in ("hip_min", "torso_min", "torso_max", "lam_y_min", "event_time_tol"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f"FailureLimits.{name} must be finite, got {v!r}")
        if self.torso_min >= self.torso_max:
            raise ValueError("FailureLimits.torso_min must be below torso_max")
        if self.event_time_tol <= 0:
            raise ValueError("FailureLimits.event_time_tol must be positive")
        if self.mu is not None and not (np.isfinite(self.mu) and self.mu > 0):
            raise ValueError(f"FailureLimits.mu must be positive, got {self.mu!r}")

    def vector(self, plant_mu: float) -> np.ndarray:
        """Packed form passed to the C integrator, in :data:`LIMIT_FIELDS` order."""
        values = {name: getattr(self, name) for name in LIMIT_FIELDS}
        values["mu"] = plant_mu if self.mu is None else self.mu
        return np.array([float(values[name]) for name in LIMIT_FIELDS])


@dataclass(frozen=True)
class IntegrationInfo:
    """The integrator statistics vector ``info`` (:data:`INFO_FIELDS`) with names."""

    steps: int
    """Accepted integrator steps."""
    evaluations: int
    """Closed-loop field evaluations."""
    final_guard: float
    """Swing-foot height above the stance foot at the final state [m]."""
    event_bracket: float
    """Width of the final bracket of a located guard crossing [s] (0 without one)."""
    next_step: float
    """Step size the next call would start with [s]."""
    rejected: int
    """Rejected adaptive steps."""

    @classmethod
    def from_vector(cls, info: np.ndarray) -> IntegrationInfo:
        """Name the entries of a raw ``info`` vector."""
        v = np.asarray(info, dtype=float)
        if v.shape != (N_INFO,):
            raise ValueError(f"info must have {N_INFO} entries ({', '.join(INFO_FIELDS)}), got {v.shape}")
        counts = ("steps", "evaluations", "rejected")
        values: dict[str, Any] = {name: int(v[i]) if name in counts else float(v[i]) for name, i in _INFO.items()}
        return cls(**values)


class StanceField:
    """Plant dynamics + feedback law + saturation as compiled functions.

    Parameters
    ----------
    plant : RabbitModel
        The simulated robot (may differ from the controller's model).
    law : FeedbackLaw
        Torque law compiled into the vector field.
    actuator_lag : float
        Time constant T [s] of an unmodelled first-order lag between the (saturated) commanded
        torque and the torque the motors apply, dtau/dt = (clip(u_cmd) - tau) / T; 0: none.
        With a lag the integrated state is [x (14), tau (4)] (:attr:`nz` = 18) and ``u`` is tau.
    """

    def __init__(self, plant: RabbitModel, law: FeedbackLaw, actuator_lag: float = 0.0) -> None:
        if not isinstance(plant, RabbitModel):
            raise ValueError(f"plant must be a RabbitModel, got {type(plant).__name__}")
        if not isinstance(law, FeedbackLaw):
            raise ValueError(f"law must be a FeedbackLaw, got {type(law).__name__}")
        if not (np.isfinite(actuator_lag) and actuator_lag >= 0):
            raise ValueError(f"actuator_lag must be >= 0 seconds, got {actuator_lag!r}")
        self.plant = plant
        self.law = law
        self.actuator_lag = float(actuator_lag)
        self.nz = NX + (NU if self.actuator_lag > 0 else 0)
        """Length of the integrated state: 14, or 18 with the motor torques of a lag."""
        self.n_record = 1 + self.nz + NU + 2
        """Columns of a recorded row: t, the state (nz), u (4), lambda (2)."""
        self.sampled = isinstance(law, SampledQpLaw)
        """True for a law whose QP the compiled integrator samples (:class:`QpSamplerState`)."""
        self.n_sampled = law.n_sampled if isinstance(law, SampledQpLaw) else 0
        """Held inputs the compiled sampler writes (the first entries of the field's ``w``)."""
        self.nw = max(self.n_sampled + law.n_hold, 1)
        """Length of the field's held vector ``w``: the sampled torque, then the law's ``n_hold``."""

    @property
    def has_lag(self) -> bool:
        """True for the structure with an actuator lag (the motor torques are states)."""
        return self.actuator_lag > 0

    def parameter_layout(self) -> dict[str, slice]:
        """Where each block of the field's parameter vector p sits: ``u_max`` (4) [N m],
        ``body`` (the plant's body vector, :data:`~rabbit_hzd.params.N_BODY`), ``lag`` (the
        lag's time constant T [s], with a lag only) and ``law`` (``law.parameters()``)."""
        lag = 1 if self.has_lag else 0
        return {"u_max": slice(0, NU), "body": slice(NU, NU + N_BODY),
                **({"lag": slice(NU + N_BODY, NU + N_BODY + 1)} if lag else {}),
                "law": slice(NU + N_BODY + lag, NU + N_BODY + lag + self.law.n_params)}

    @property
    def n_p(self) -> int:
        """Length of the parameter vector p = [u_max (4), body, (T), p_law]."""
        return NU + N_BODY + (1 if self.has_lag else 0) + self.law.n_params

    def pack_parameters(self, u_max) -> np.ndarray:
        """The field's parameter vector p = [u_max (4) [N m], the plant's body vector, the lag's
        T [s] (with a lag), p_law (``law.parameters()``)] (:meth:`parameter_layout`)."""
        u_max = np.asarray(u_max, dtype=float)
        if u_max.shape != (NU,):
            raise ValueError(f"u_max must have {NU} entries (one torque limit per joint), got {u_max.shape}")
        lag = [self.actuator_lag] if self.has_lag else []
        p_law = self.law.parameters()
        if self.model_is_plant and not np.array_equal(p_law[self.law.model_slice()], self.plant.body):
            raise ValueError("the law's model no longer is the plant this closed loop was built for (its library "
                             "reads the model from the plant's entries): build a new StanceField / Simulator")
        return np.concatenate([u_max, self.plant.body, lag, p_law])

    def full_state(self, x, p, w) -> np.ndarray:
        """The integrated state at the robot's state ``x`` (14): ``x`` itself, or with an actuator
        lag ``[x, tau]`` with the motors delivering the saturated command of ``(p, w)`` there."""
        x = np.asarray(x, dtype=float)
        if self.nz == NX or x.shape == (self.nz,):
            return x
        e = self.field(np.concatenate([x, np.zeros(NU)]), p, w if len(w) else np.zeros(1))
        lim = self.torque_limits_of(p)
        return np.concatenate([x, np.clip(e[4], -lim, lim)])

    @staticmethod
    def torque_limits_of(p) -> np.ndarray:
        """The u_max entries (4) [N m] of a field parameter vector p."""
        return np.asarray(p, dtype=float)[:NU].copy()

    def casadi_functions(self) -> list[ca.Function]:
        """The SX functions ``rh_field`` and ``rh_monitor`` (the plant and the law's parameters
        are entries of ``p``, :meth:`parameter_layout`)."""
        s = runtime_model()
        lay = self.parameter_layout()
        x = ca.SX.sym("x", NX)
        p = ca.SX.sym("p", self.n_p)
        w = ca.SX.sym("w", self.nw)
        umax, body, p_law = p[lay["u_max"]], p[lay["body"]], p[lay["law"]]
        if self.model_is_plant:  # the law's model entries are the plant's: one computation of both
            sl = self.law.model_slice()
            assert sl is not None  # model_is_plant holds only for a law with a model
            p_law = ca.vertcat(p_law[:sl.start], body, p_law[sl.stop:])
        rel = s.swing_foot - s.stance_foot
        vrel = s.swing_velocity - ca.mtimes(s.J_stance, s.dq)
        assert s.body is not None  # the run-time model's body is a symbol
        plant = ca.Function("plant", [s.x, s.body],
                            [s.ddq_drift, s.ddq_gain, s.lam0, s.lam1, ca.vertcat(rel[1], vrel[1], rel[0])])
        drift, gain, lam0, lam1, mon = plant(x, body)
        w_law = w if self.sampled else (w[:self.law.n_hold] if self.law.n_hold else w)
        u_cmd = self.law.expression(x, p_law, w_law)
        u = ca.fmin(ca.fmax(u_cmd, -umax), umax)
        z = x
        if self.has_lag:  # the motors apply tau, which follows the saturated command
            tau = ca.SX.sym("tau", NU)
            z = ca.vertcat(x, tau)
            tau_dot = (u - tau) / p[lay["lag"].start]
            u = tau
        ddq = drift + ca.mtimes(gain, u)
        lam = lam0 + ca.mtimes(lam1, u)
        xdot = ca.vertcat(x[NQ:], ddq)
        zdot = xdot if not self.has_lag else ca.vertcat(xdot, tau_dot)
        terms = self.law.output_terms(x, p_law, w_law if self.sampled or self.law.n_hold else None)
        if terms is None:
            obs = ca.SX.zeros(N_OBS)
        else:
            y, dy, v = terms
            # the plant's output acceleration under the applied torque: d/dt dy(x) along xdot
            ydd = ca.jtimes(dy, x, xdot)
            metric = self.law.loss_metric(x, p_law)
            defect = v - ydd if metric is None else ca.mtimes(metric, v - ydd)
            obs = ca.vertcat(y, dy, v, ydd, defect)
        field = cse_function("rh_field", [z, p, w], [zdot, u, lam, mon, u_cmd, obs],
                             ["x", "p", "w"], ["xdot", "u", "lam", "mon", "u_cmd", "obs"])
        monitor = cse_function("rh_monitor", [z, p], [mon], ["x", "p"], ["mon"])
        if not self.sampled:
            return [field, monitor]
        assert isinstance(self.law, SampledQpLaw)
        contact = ca.SX.sym("contact", 2)
        terms = self.law.qp_terms(x, p_law, umax, w, contact)
        names = ["H", "g", "A", "uba", "lbx", "ubx", "V", "required", "u_fallback"]
        qp_data = cse_function("rh_qp_data", [x, p, w, contact], list(terms), ["x", "p", "w", "contact"], names)
        return [field, monitor, qp_data]

    @cached_property
    def model_is_plant(self) -> bool:
        """True when the law's model (:meth:`FeedbackLaw.model_slice`) has the plant's body vector:
        the oracle, or the nominal model on the nominal plant.  Its library reads the law's model
        from the plant's entries of ``p``, so common subexpression elimination computes the
        plant's and the model's dynamics once (one structure for every such plant)."""
        sl = self.law.model_slice()
        return sl is not None and bool(np.array_equal(self.law.parameters()[sl], self.plant.body))

    @property
    def structure_key(self) -> str:
        """Label of the library's structure: the law's structure, whether its model is the plant
        (:attr:`model_is_plant`) and whether there is a lag (the plant's parameters, the lag's
        value and the law's parameters are run-time inputs)."""
        law = type(self.law)  # a subclass that keeps its parent's key must not get the parent's code
        return (f"closed-loop-v2-{law.__module__}.{law.__qualname__}-{self.law.structure_key()}"
                + ("-model-is-plant" if self.model_is_plant else "") + ("-lag" if self.has_lag else ""))

    @property
    def cache_key(self) -> str:
        """Readable label of the compiled library (the same for every plant of the structure)."""
        return source_digest("rabbit_sim", self.structure_key)

    @cached_property
    def _built(self):
        csrc = Path(__file__).resolve().parent / "csrc"
        if not self.sampled:
            return shared_build("rabbit_sim", self.structure_key, self.casadi_functions,
                                [csrc / "hybrid.c", csrc / "held.c"],
                                headers=lambda: {"rh_layout.h": c_layout_header(self.nz)})
        return shared_build("rabbit_sim", self.structure_key, self.casadi_functions,
                            [csrc / "hybrid.c", csrc / "qp.c", csrc / "sampled.c"],
                            headers=lambda: {"rh_layout.h": c_layout_header(self.nz),
                                             "rh_sampled.h": sampled_layout_header(self.law)})

    @property
    def compiled(self) -> bool:
        """True when the compiled C path is used (False: SX fallback)."""
        return self._built[1] is not None

    @cached_property
    def field(self) -> FastFunction:
        """Buffer-bound closed-loop vector field (x, p, w) -> (xdot, u, lam, mon, u_cmd, obs)."""
        return FastFunction(self._built[0]["rh_field"])

    @cached_property
    def monitor(self) -> FastFunction:
        """Buffer-bound guard quantities x -> [g, dg, ahead]."""
        return FastFunction(self._built[0]["rh_monitor"])

    def integrator(self) -> StanceIntegrator:
        """A :class:`StanceIntegrator` on this closed loop."""
        return StanceIntegrator(self)


class StanceIntegrator:
    """RK4 (or DOPRI5) over one stance phase with guard location and failure checks.

    One call of :meth:`integrate` runs entirely in compiled code (when a
    compiler is available): a whole walking step for a compiled controller, or
    one controller period for a sampled one.  The inputs are copied into
    persistent buffers whose addresses are computed once, so a call from
    Python costs a few microseconds beyond the integration itself.
    """

    def __init__(self, loop: StanceField) -> None:
        self.loop = loop
        lib = loop._built[1]
        self._c = None
        if lib is not None:
            dll = ctypes.CDLL(str(lib))
            fn = dll.rh_integrate
            fn.restype = ctypes.c_int
            vp = ctypes.c_void_p
            fn.argtypes = [vp, vp, vp, vp, ctypes.c_double, ctypes.c_double, vp,
                           vp, ctypes.c_long, ctypes.c_long, vp, vp,
                           ctypes.c_int, ctypes.c_double, ctypes.c_double, vp]
            many = dll.rh_integrate_many
            many.restype = None
            many.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_long, vp, vp, vp, vp, vp, ctypes.c_double, vp,
                             ctypes.c_int, ctypes.c_double, ctypes.c_double, vp, vp, vp]
            self._many = many
            self._dll = dll  # keep the library loaded
            self._c = fn
            if not loop.sampled:
                held = dll.rh_integrate_held
                held.restype = ctypes.c_int
                held.argtypes = [vp, vp, vp, vp, ctypes.c_long, vp, ctypes.c_double, ctypes.c_double, vp,
                                 vp, ctypes.c_long, ctypes.c_long, vp, vp, ctypes.c_int, ctypes.c_double,
                                 ctypes.c_double, vp, vp, vp, vp, ctypes.c_long, vp, ctypes.c_long, vp, ctypes.c_long,
                                 ctypes.c_long, vp]
                self._held = held
            if loop.sampled:
                sampled = dll.rh_integrate_sampled
                sampled.restype = ctypes.c_int
                sampled.argtypes = [vp, vp, vp, vp, ctypes.c_long, vp, vp, ctypes.c_double, ctypes.c_double, vp,
                                    vp, ctypes.c_long, ctypes.c_long, vp, vp, ctypes.c_int, ctypes.c_double,
                                    ctypes.c_double, vp, vp, vp]
                self._sampled = sampled
        self._held_libraries: dict[tuple[Any, ...], tuple[Any, int, int]] = {}
        self._t = np.zeros(1)
        self._x = np.zeros(loop.nz)
        self._info = np.zeros(N_INFO)
        self._nrec = ctypes.c_long(0)
        self._p = np.zeros(loop.n_p)
        self._w = np.zeros(loop.nw)
        self._lim = np.zeros(N_LIMITS)
        self._obs = np.zeros(N_OBS_OUT)
        # addresses of the persistent buffers (they are never reallocated)
        self._addr = {name: getattr(self, name).ctypes.data
                      for name in ("_t", "_x", "_info", "_p", "_w", "_lim", "_obs")}
        self._addr["_nrec"] = ctypes.addressof(self._nrec)

    def integrate_many(self, t: np.ndarray, x: np.ndarray, p: np.ndarray, w: np.ndarray, t_end: np.ndarray,
                       h: float, limits: np.ndarray, method: str = "rk4", rtol: float = 1e-8, atol: float = 1e-10,
                       status: np.ndarray | None = None, info: np.ndarray | None = None,
                       obs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate n closed loops of this library in one call into C, without recording.

        Each row is one loop: ``t`` (n), ``x`` (n, nz), ``p`` (n, n_p: each loop its own plant
        and law parameters, :meth:`StanceField.pack_parameters`), ``w`` (n, max(n_hold, 1)),
        ``t_end`` (n), updated in place (``t``, ``x``) as :meth:`integrate` would each.  All
        arrays C-contiguous float64 (``status`` int32); ``status``, ``info`` (n, 6) and ``obs``
        (n, 28) may be given to be filled in place.  Returns ``(status, info, obs)``.  The compiled
        path only (the vector environment's); the inputs are the caller's, checked for shape and
        type here, not for values.
        """
        if self._c is None:
            raise ValueError("integrate_many needs the compiled path (no C compiler here)")
        if self.loop.sampled:
            raise ValueError("integrate_many: a sampled QP law is integrated one loop at a time (integrate)")
        n = len(t)
        nz, n_p, nw = self.loop.nz, self.loop.n_p, max(self.loop.law.n_hold, 1)
        for name, arr, shape in (("t", t, (n,)), ("x", x, (n, nz)), ("p", p, (n, n_p)), ("w", w, (n, nw)),
                                 ("t_end", t_end, (n,))):
            if arr.shape != shape or arr.dtype != np.float64 or not arr.flags.c_contiguous:
                raise ValueError(f"integrate_many: {name} must be a C-contiguous float64 array of shape {shape}")
        status = np.zeros(n, np.int32) if status is None else status
        info = np.zeros((n, N_INFO)) if info is None else info
        obs = np.zeros((n, N_OBS_OUT)) if obs is None else obs
        lim = np.ascontiguousarray(limits, dtype=float)
        self._many(n, n_p, nw, t.ctypes.data, x.ctypes.data, p.ctypes.data, w.ctypes.data, t_end.ctypes.data,
                   float(h), lim.ctypes.data, METHODS.index(method), float(rtol), float(atol), status.ctypes.data,
                   info.ctypes.data, obs.ctypes.data)
        return status, info, obs

    def bind_many(self, t: np.ndarray, x: np.ndarray, p: np.ndarray, w: np.ndarray, t_end: np.ndarray,
                  limits: np.ndarray, status: np.ndarray, info: np.ndarray, obs: np.ndarray,
                  method: str = "rk4", rtol: float = 1e-8, atol: float = 1e-10) -> Callable[[float], None]:
        """:meth:`integrate_many` on persistent arrays, checked once: returns ``call(h)``, which
        integrates the n rows in place with step ``h`` (the arrays' contents may change between calls,
        never their memory: the call holds them and their addresses)."""
        if self._c is None:
            raise ValueError("bind_many needs the compiled path (no C compiler here)")
        if self.loop.sampled:
            raise ValueError("bind_many: a sampled QP law is integrated one loop at a time (integrate)")
        n = len(t)
        nz, n_p, nw = self.loop.nz, self.loop.n_p, max(self.loop.law.n_hold, 1)
        arrays = (("t", t, (n,), np.float64), ("x", x, (n, nz), np.float64), ("p", p, (n, n_p), np.float64),
                  ("w", w, (n, nw), np.float64), ("t_end", t_end, (n,), np.float64),
                  ("limits", limits, (N_LIMITS,), np.float64), ("status", status, (n,), np.int32),
                  ("info", info, (n, N_INFO), np.float64), ("obs", obs, (n, N_OBS_OUT), np.float64))
        for name, arr, shape, dtype in arrays:
            if arr.shape != shape or arr.dtype != dtype or not arr.flags.c_contiguous:
                raise ValueError(f"bind_many: {name} must be a C-contiguous {np.dtype(dtype).name} array of "
                                 f"shape {shape}")
        many = self._many
        a = [arr.ctypes.data for _, arr, _, _ in arrays]
        keep = tuple(arr for _, arr, _, _ in arrays)
        m, r_tol, a_tol = METHODS.index(method), float(rtol), float(atol)

        def call(h: float) -> None:
            keep  # noqa: B018 (the arrays live as long as the call)
            many(n, n_p, nw, a[0], a[1], a[2], a[3], a[4], h, a[5], m, r_tol, a_tol, a[6], a[7], a[8])
        return call

    def check_hold(self, w) -> np.ndarray:
        """``w`` as a finite float64 vector of exactly ``law.n_hold`` entries, or ``ValueError``.

        A held input of the wrong length is refused (a short one would otherwise
        leave the previous call's trailing entries in the persistent buffer).
        """
        n = self.loop.law.n_hold
        try:
            arr = np.asarray(w, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"w (held inputs) must be {n} numbers: {exc}") from None
        if arr.ndim != 1 or arr.shape[0] != n:
            raise ValueError(f"w (held inputs) must have shape ({n},) for {type(self.loop.law).__name__}"
                             f" (n_hold = {n}), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"w (held inputs) contains non-finite values at indices "
                             f"{np.flatnonzero(~np.isfinite(arr)).tolist()}")
        return arr

    def integrate(self, t: float, x: np.ndarray, p: np.ndarray, w: np.ndarray, t_end: float,
                  h: float, limits: np.ndarray, record_every: int = 0, method: str = "rk4",
                  rtol: float = 1e-8, atol: float = 1e-10, obs_out: np.ndarray | None = None,
                  sampler: QpSamplerState | None = None,
                  ) -> tuple[Status, float, np.ndarray, np.ndarray | None, np.ndarray]:
        """Integrate from ``(t, x)`` until ``t_end``, a guard crossing or a failure.

        Parameters
        ----------
        t, x : float, ndarray (nz: 14, or 18 with an actuator lag)
            Initial time [s] and state (stance foot at the origin).
        p : ndarray
            Vector-field parameters [u_max (4), law parameters].
        w : ndarray (n_hold)
            Held inputs, exactly ``law.n_hold`` finite values (empty for a law
            without held inputs); see :meth:`check_hold`.
        t_end : float
            Final time [s].
        h : float
            RK4 step [s] (the last step is shortened to land on ``t_end``); for
            an adaptive method the initial step guess.
        limits : ndarray (10)
            :meth:`FailureLimits.vector` (:data:`LIMIT_FIELDS`).
        record_every : int
            Record every n-th step (0: record nothing).  The first and last
            points are always recorded when recording.
        method : {'rk4', 'dopri5', 'dop853'}
            Fixed-step classical RK4, or adaptive Dormand-Prince 5(4) / 8(5,3) with
            the error control ``atol + rtol |x_i|`` (compiled path only).
        rtol, atol : float
            Tolerances of the adaptive methods.
        obs_out : ndarray (28), optional
            Filled in place with the observation vector (:data:`OBS_LAYOUT`):
            y, dy, v, ydd, the defect W (v - ydd), the applied u and the loss
            ||W (v - ydd)||^2 at the final state, and the integral of the loss over
            the call (trapezoid rule on the integrator's steps).
        sampler : QpSamplerState
            For a sampled QP law (and only then): its sample clock, held torque and counts,
            updated in place (compiled path only).

        Returns
        -------
        status, t, x, rec, info
            ``rec`` is (n, 1 + nz + 6) rows [t, x, u, lambda] or None; ``info`` is the
            statistics vector of :data:`INFO_FIELDS` (named by
            :meth:`IntegrationInfo.from_vector`).
        """
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        x = check_vector(x, self.loop.nz, "x")
        p = np.asarray(p, dtype=float)
        if p.shape != (self.loop.n_p,):
            raise ValueError(f"p must have {self.loop.n_p} entries ([u_max (4), law parameters]), "
                             f"got shape {p.shape}")
        w = self.check_hold(w)
        lim = np.asarray(limits, dtype=float)
        if lim.shape != (N_LIMITS,):
            raise ValueError(f"limits must be FailureLimits.vector() ({N_LIMITS} entries), "
                             f"got shape {lim.shape}")
        if obs_out is not None and (not isinstance(obs_out, np.ndarray) or obs_out.shape != (N_OBS_OUT,)
                                    or obs_out.dtype != np.float64):
            raise ValueError(f"obs_out must be a float64 array of shape ({N_OBS_OUT},)")
        if self.loop.sampled != (sampler is not None) or (sampler is not None and (
                not isinstance(sampler, QpSamplerState) or sampler.law is not self.loop.law)):
            raise ValueError("sampler: a QpSamplerState of this loop's law is required for a sampled QP law, "
                             "and refused for any other")
        return self._integrate(float(t), x, p, w, float(t_end), float(h), lim, int(record_every),
                               method, float(rtol), float(atol), obs_out, sampler)

    @property
    def can_hold_compiled(self) -> bool:
        """True when a compiled held correction (:class:`rabbit_hzd.simulator.CompiledHold`) can be sampled in
        C here: a compiled library and a law that is not a sampled QP."""
        return self._c is not None and not self.loop.sampled

    def _integrate_held(self, t, x, p, w, t_end, h, lim, record_every, method, rtol, atol, obs_out, hold, clock):
        """:meth:`_integrate` with the compiled held correction ``hold`` sampled in C (``csrc/held.c``) on the
        clock ``clock`` = [next sample time, period] (in/out). Returns its five results and the samples' trace
        rows."""
        for name, arr in (("state", hold.state), ("params", hold.params)):
            if not (isinstance(arr, np.ndarray) and arr.dtype == np.float64 and arr.flags.c_contiguous
                    and arr.ndim == 1):
                raise ValueError(f"CompiledHold.{name} must be a contiguous 1-d float64 array")
        key = (str(hold.library), hold.symbol, hold.state.size, hold.params.size, hold.n_trace, hold.n_held)
        lib = self._held_libraries.get(key)
        if lib is None:  # the function's sizes checked once per library, symbol and sizes
            _check_held_function(hold, self.loop.nw)
            dll = ctypes.CDLL(str(hold.library))
            fn = ctypes.cast(getattr(dll, hold.symbol), ctypes.c_void_p).value
            work = ctypes.cast(getattr(dll, hold.symbol + "_work"), ctypes.c_void_p).value
            lib = self._held_libraries.setdefault(key, (dll, fn, work))
        # at most 4096 rows a call: a full buffer returns RECORD_FULL before its next sample, emptied in _call
        cap = int(min(np.ceil(max(t_end - t, 0.0) / hold.period) + 4, 4096))
        traces = []  # the trace rows of each C call
        held = (lib, hold, clock, np.zeros((cap, hold.n_trace)), ctypes.c_long(0), traces)
        status, t, x, rec, info = self._integrate(t, x, p, w, t_end, h, lim, record_every, method, rtol, atol,
                                                  obs_out, None, held)
        rows = np.concatenate(traces) if traces else np.zeros((0, hold.n_trace))
        return status, t, x, rec, info, rows

    def _integrate(self, t, x, p, w, t_end, h, lim, record_every, method, rtol, atol, obs_out, sampler=None,
                   held=None):
        """:meth:`integrate` on inputs already validated (the stepper's fast path)."""
        if sampler is not None and self._c is None:
            raise ValueError(f"{type(self.loop.law).__name__} samples its QP inside the compiled integrator, and "
                             "there is no compiled library here (no C compiler): sample it from Python "
                             "(rabbit_hzd.clf_qp.ClfQpSampler with HeldTorque)")
        if self._c is None:
            if method != "rk4":
                raise ValueError(f"method={method!r} needs the compiled path (no C compiler here); "
                                 "use method='rk4'")
            return _integrate_python(self.loop, t, x, p, w, t_end, h, lim, record_every, obs_out)
        chunks = []
        info_total = None
        loss_int, fuse, fy = 0.0, 0.0, np.inf
        while True:
            status, t, x, rec, info = self._call(t, x, p, w, t_end, h, lim, record_every,
                                                  METHODS.index(method), rtol, atol, sampler, held)
            loss_int += self._obs[_I_LOSS_INT]
            fuse = max(fuse, self._obs[_I_FUSE])
            fy = min(fy, self._obs[_I_FY])
            if info_total is None:
                info_total = info
            else:
                summed = [_INFO["steps"], _INFO["evaluations"], _INFO["rejected"]]
                latest = [_INFO["final_guard"], _INFO["event_bracket"], _INFO["next_step"]]
                info_total[summed] += info[summed]
                info_total[latest] = info[latest]
            if rec is not None:
                chunks.append(rec)  # a continuation starts at the point not yet recorded
            if status != Status.RECORD_FULL:
                break
            h = info[_INFO["next_step"]] if method in ADAPTIVE else h
            if held is not None:  # a continuation keeps the correction its last sample held
                w = self._w[self.loop.n_sampled:].copy()
        if obs_out is not None:
            obs_out[:] = self._obs
            obs_out[_I_LOSS_INT] = loss_int
            obs_out[_I_FUSE] = fuse
            obs_out[_I_FY] = fy
        if not chunks:
            out_rec = None
        else:
            out_rec = chunks[0] if len(chunks) == 1 else np.concatenate(chunks)
        return status, t, x, out_rec, info_total

    def _call(self, t, x, p, w, t_end, h, lim, record_every, method_id, rtol, atol, sampler=None, held=None):
        self._t[0] = t
        self._x[:] = x
        self._p[:] = p
        if len(w):
            self._w[self.loop.n_sampled:] = w
        self._lim[:] = lim
        rec = None
        self._nrec.value = 0
        cap = 0
        a = self._addr
        if record_every > 0:
            expected = max(t_end - t, 0.0) / h / record_every
            # at most 2**18 rows per call (a tiny step guess would ask for more): the C side stops
            # with RECORD_FULL and the call continues where it stopped
            cap = int(min(np.ceil(expected if method_id == 0 else 4 * expected), 2 ** 18)) + 8
            rec = np.empty((cap, self.loop.n_record))
        if held is not None:
            (_, fn, work), hold, clock, trace, n_traced, traces = held
            status = self._held(a["_t"], a["_x"], a["_p"], a["_w"], self.loop.nw, clock.ctypes.data, t_end, h,
                                a["_lim"], rec.ctypes.data if rec is not None else None, cap, max(record_every, 1),
                                a["_nrec"] if rec is not None else None, a["_info"], method_id, rtol, atol,
                                a["_obs"], fn, work, hold.state.ctypes.data, hold.state.size,
                                hold.params.ctypes.data, hold.n_held, trace.ctypes.data, hold.n_trace,
                                trace.shape[0], ctypes.addressof(n_traced))
            traces.append(trace[:n_traced.value].copy())
            n_traced.value = 0
        elif sampler is None:
            status = self._c(a["_t"], a["_x"], a["_p"], a["_w"], t_end, h, a["_lim"],
                             rec.ctypes.data if rec is not None else None, cap, max(record_every, 1),
                             a["_nrec"] if rec is not None else None, a["_info"], method_id,
                             rtol, atol, a["_obs"])
        else:
            status = self._sampled(a["_t"], a["_x"], a["_p"], a["_w"], self.loop.nw, sampler.held.ctypes.data,
                                   sampler.clock.ctypes.data, t_end, h, a["_lim"],
                                   rec.ctypes.data if rec is not None else None, cap, max(record_every, 1),
                                   a["_nrec"] if rec is not None else None, a["_info"], method_id,
                                   rtol, atol, a["_obs"], sampler.options.ctypes.data, sampler.stats.ctypes.data)
        out_rec = rec[:self._nrec.value] if rec is not None else None
        return Status(status), float(self._t[0]), self._x.copy(), out_rec, self._info.copy()


def _check_held_function(hold, nw: int) -> None:
    """Refuse a :class:`~rabbit_hzd.simulator.CompiledHold` whose sizes are not its function's: the C driver would
    read or write past its buffers (``t`` 1, ``x`` 14, ``s``, ``p``, ``w_inner`` -> ``w``, ``s_next``, ``trace``,
    ``ok`` 1; at most 64 held entries, and no more than the field's ``nw``)."""
    try:
        f = ca.external(hold.symbol, str(hold.library))
    except RuntimeError as exc:
        raise ValueError(f"CompiledHold: no function {hold.symbol!r} in {hold.library}: {exc}") from None
    n = hold.n_held
    want_in = (1, NX, hold.state.size, hold.params.size, n)
    want_out = (n, hold.state.size, hold.n_trace, 1)
    got_in = tuple(f.nnz_in(i) for i in range(f.n_in()))
    got_out = tuple(f.nnz_out(i) for i in range(f.n_out()))
    if got_in != want_in or got_out != want_out or not 1 <= n <= min(64, nw):
        raise ValueError(f"CompiledHold {hold.symbol!r}: the function takes {got_in} and gives {got_out} numbers, "
                         f"the hold says {want_in} and {want_out} (held entries 1..{min(64, nw)})")


class QpSamplerState:
    """The state of a sampled QP law over one simulation: the sample clock, the held torque and
    the counts of what happened at the samples (:data:`QP_STAT_FIELDS`), all updated in place by
    the compiled integrator.

    Parameters
    ----------
    law : SampledQpLaw
        The law (its :meth:`~rabbit_hzd.feedback.SampledQpLaw.sampler_options` are read once).
    """

    def __init__(self, law: SampledQpLaw) -> None:
        if not isinstance(law, SampledQpLaw):
            raise ValueError(f"QpSamplerState needs a SampledQpLaw, got {type(law).__name__}")
        self.law = law
        self.options = np.ascontiguousarray(law.sampler_options(), dtype=float)
        if self.options.shape != (len(QP_OPTION_FIELDS),):
            raise ValueError(f"{type(law).__name__}.sampler_options() must give {len(QP_OPTION_FIELDS)} numbers "
                             f"({', '.join(QP_OPTION_FIELDS)})")
        self.clock = np.array([-np.inf, 0.0])
        """[next sample time [s] (-inf: at once), set a lag's motors at the next sample (0/1)]."""
        self.held = np.zeros(law.n_sampled)
        """The held torque (4) [N m]."""
        self.stats = np.zeros(N_QP_STATS)
        """:data:`QP_STAT_FIELDS`, then the solve-time histogram (:data:`QP_HIST_BINS` + 1 bins)."""

    @property
    def period(self) -> float:
        """The control period [s]."""
        return float(self.options[QP_OPTION_FIELDS.index("period")])

    def new_phase(self) -> None:
        """Sample at the next call (a stance phase begins: the QP is solved at the post-impact state)."""
        self.clock[0] = -np.inf

    def summary(self, solver: str) -> dict:
        """Counts and solve times so far (JSON-safe): ``solver``, ``solves``, ``failed``, ``relaxed``,
        ``bounded``, ``contact_dropped``, ``iterations_max``, ``last_dropped`` and ``last_failed`` (the
        latest sample's, 0/1), ``solve_us_median`` (from the
        histogram: the centre of the median's 25 ns bin), ``solve_us_mean`` and ``solve_us_max``."""
        st = {name: self.stats[i] for i, name in enumerate(QP_STAT_FIELDS)}
        n = int(st["solves"])
        out = {"solver": solver, **{k: int(st[k]) for k in ("solves", "failed", "relaxed", "bounded",
                                                            "contact_dropped", "iterations_max", "last_dropped",
                                                            "last_failed")}}
        if n:
            hist = self.stats[len(QP_STAT_FIELDS):]
            k = int(np.searchsorted(np.cumsum(hist), 0.5 * n))
            out["solve_us_median"] = float((k + 0.5) * QP_HIST_NS * 1e-3 if k < QP_HIST_BINS
                                           else st["solve_ns_max"] * 1e-3)
            out["solve_us_mean"] = float(st["solve_ns_total"] / n * 1e-3)
            out["solve_us_max"] = float(st["solve_ns_max"] * 1e-3)
        else:
            out.update(solve_us_median=None, solve_us_mean=None, solve_us_max=None)
        return out


def _loss(e) -> float:
    """||W (v - ydd)||^2 of a field evaluation (the defect block of obs)."""
    d = e[5][16:20]
    return float(d @ d)


def _integrate_python(loop: StanceField, t, x, p, w, t_end, h, lim, record_every, obs_out=None):
    """Pure-Python mirror of ``rh_integrate`` (used without a C compiler)."""
    field, monitor = loop.field, loop.monitor
    n_eval = 0
    bad_torque = False
    loss_int = 0.0
    w = w if len(w) else np.zeros(1)
    contact = [0.0, np.inf]  # largest friction-cone use, smallest normal force

    def track(e):
        lam = e[2]
        use = abs(lam[0]) / (lim[_LIM["mu"]] * lam[1]) if lam[1] > 0 else 1e6
        contact[0] = max(contact[0], use)
        contact[1] = min(contact[1], lam[1])

    def f(xx):
        nonlocal n_eval, bad_torque
        n_eval += 1
        e = field(xx, p, w)
        if not np.all(np.isfinite(e[4])):
            bad_torque = True
        return e

    def rk4(x0, k1, hh):
        k2 = f(x0 + 0.5 * hh * k1)[0]
        k3 = f(x0 + 0.5 * hh * k2)[0]
        k4 = f(x0 + hh * k3)[0]
        return x0 + hh / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    def check(xx, e):
        xdot, _, lam, _, u_cmd = e[:5]
        if not np.all(np.isfinite(u_cmd)):
            return Status.NON_FINITE_TORQUE
        if (np.any(np.abs(u_cmd) > lim[_LIM["diverge_torque"]])
                or np.any(np.abs(xx[7:NX]) > lim[_LIM["diverge_rate"]])):
            return Status.DIVERGED
        if not (np.all(np.isfinite(xx)) and np.all(np.isfinite(xdot)) and np.all(np.isfinite(lam))):
            return Status.NON_FINITE
        if xx[1] < lim[_LIM["hip_min"]]:
            return Status.HIP_TOO_LOW
        if xx[6] < lim[_LIM["torso_min"]] or xx[6] > lim[_LIM["torso_max"]]:
            return Status.TORSO_LIMIT
        if lim[_LIM["check_contact_forces"]] != 0.0:
            if not lam[1] > lim[_LIM["lam_y_min"]]:
                return Status.STANCE_FOOT_PULLING
            if abs(lam[0]) > lim[_LIM["mu"]] * lam[1]:
                return Status.FRICTION_CONE
        return Status.END

    rows = []

    def rec(tt, xx, e):
        if record_every > 0:
            rows.append(np.concatenate([[tt], xx, e[1], e[2]]))

    x = np.array(x, float)
    e0 = f(x)
    track(e0)
    k = 0
    eps = 1e-12 * (1.0 + abs(t_end))
    status = Status.END
    while True:
        status = check(x, e0)
        at_end = t_end - t <= eps
        if record_every > 0 and (k % record_every == 0 or status != Status.END or at_end):
            rec(t, x, e0)
        if status != Status.END or at_end:
            break
        hs = t_end - t if t_end - t < h * (1 + 1e-9) else h
        x1 = rk4(x, e0[0], hs)
        e1 = f(x1)
        k += 1
        if bad_torque:
            status = Status.NON_FINITE_TORQUE
            break
        g0, d0 = e0[3][0], e0[3][1]
        g1, d1 = e1[3][0], e1[3][1]
        hi, xhi, ghi, bracket = hs, x1, g1, False
        if lim[_LIM["guard"]] == 0.0:
            pass
        elif g0 > 0 and g1 <= 0:
            bracket = True
        elif g0 > 0 and g1 > 0 and d0 < 0 and d1 > 0:
            tau, gm = _hermite_min(g0, d0, g1, d1, hs)
            if gm <= 0 and tau > 0:
                xm = rk4(x, e0[0], tau)
                gmv = monitor(xm, p)[0]
                if gmv <= 0:
                    bracket, hi, xhi, ghi = True, tau, xm, gmv
        if bracket:
            lo, glo, side = 0.0, g0, 0
            for _ in range(200):
                if hi - lo <= lim[_LIM["event_time_tol"]]:
                    break
                tau = (lo * ghi - hi * glo) / (ghi - glo)
                if not lo < tau < hi:
                    tau = 0.5 * (lo + hi)
                xm = rk4(x, e0[0], tau)
                gm = monitor(xm, p)[0]
                if gm > 0:
                    lo, glo = tau, gm
                    if side == -1:
                        ghi *= 0.5
                    side = -1
                else:
                    hi, ghi, xhi = tau, gm, xm
                    if side == 1:
                        glo *= 0.5
                    side = 1
                if gm == 0.0:
                    break
            x, t = xhi, t + hi
            loss0 = _loss(e0)
            e0 = f(x)
            loss_int += 0.5 * hi * (loss0 + _loss(e0))
            track(e0)
            status = Status.NON_FINITE_TORQUE if bad_torque else check(x, e0)
            if status == Status.END:
                status = Status.IMPACT if e0[3][2] > 0 else Status.SWING_FOOT_SCUFF
            rec(t, x, e0)
            break
        loss_int += 0.5 * hs * (_loss(e0) + _loss(e1))
        track(e1)
        x, e0 = x1, e1
        t = t_end if hs == t_end - t else t + hs
    info = np.zeros(N_INFO)  # the Python path does not report the event bracket
    info[[_INFO["steps"], _INFO["evaluations"], _INFO["final_guard"], _INFO["next_step"]]] = (
        k, n_eval, e0[3][0], h)
    if obs_out is not None:
        obs_out[:N_OBS] = e0[5]
        obs_out[N_OBS:N_OBS + NU] = e0[1]
        obs_out[N_OBS + NU] = _loss(e0)
        obs_out[_I_LOSS_INT] = loss_int
        obs_out[_I_FUSE], obs_out[_I_FY] = contact
    out = np.array(rows) if record_every > 0 else None
    return status, float(t), x, out, info


def _hermite_min(g0, d0, g1, d1, h):
    """Minimum over (0, h) of the cubic Hermite interpolant of g: (tau, g_min)."""
    a = 2 * g0 + h * d0 - 2 * g1 + h * d1
    b = -3 * g0 - 2 * h * d0 + 3 * g1 - h * d1
    c = h * d0
    cands = []
    if abs(a) > 1e-300:
        disc = 4 * b * b - 12 * a * c
        if disc >= 0:
            r = np.sqrt(disc)
            cands = [(-2 * b + r) / (6 * a), (-2 * b - r) / (6 * a)]
    elif abs(b) > 1e-300:
        cands = [-c / (2 * b)]
    best_s, best = 0.0, g0
    for s in cands:
        if 0 < s < 1:
            gs = ((a * s + b) * s + c) * s + g0
            if gs < best:
                best, best_s = gs, s
    return best_s * h, best
