"""Hybrid closed-loop simulation of RABBIT: stance phases, impacts, falls.

:func:`simulate` alternates compiled stance integration
(:class:`~rabbit_hzd.stance_field.StanceIntegrator`) with the rigid impact map
and leg relabelling, for a controller that is either

* a :class:`~rabbit_hzd.feedback.FeedbackLaw` compiled into the vector field
  (the IO controller): a whole step is one call into C; or
* a Python callable ``(t, x) -> u`` sampled every ``control_period`` and held
  (zero-order hold), the integration between samples still in C (``x`` in the
  stance-foot frame); or
* a FeedbackLaw with held inputs plus a callable ``hold(t, x) -> w`` (e.g. the
  learned correction ``alpha(x) v + beta(x)`` of the RL-enhanced controller); or
* a :class:`~rabbit_hzd.feedback.SampledQpLaw` (the CLF-QP), whose QP the compiled
  integrator solves every control period and holds: a whole step is again one call into C.

Sampling restarts at every impact (a held value computed for the old leg
labels is never applied after the legs swap names).

Internally each stance phase is integrated with the stance foot at the origin;
the result's ``x`` has the hip's x in world coordinates (the plant as it moved).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .feedback import FeedbackLaw, HeldTorque, SampledQpLaw
from .kinematics import NU, NX
from .model import RabbitModel, check_vector
from .stance_field import (
    INFO_INDEX,
    METHODS,
    N_OBS_OUT,
    FailureLimits,
    QpSamplerState,
    StanceField,
    StanceIntegrator,
    Status,
)

_MOTOR_RELABEL = [1, 0, 3, 2]
"""The motors' torques (on q1..q4) after the legs are relabelled at an impact (q1<->q2, q3<->q4)."""

__all__ = ["simulate", "SimulationResult", "Simulator", "Stepper", "Advance", "Impact", "STOP_REASONS", "advance_many",
           "ControllerError", "NUMERICAL_FAILURES", "torque_limit_vector"]


class ControllerError(ValueError):
    """A sampled controller (``hold`` or a Python controller) returned a wrong shape or non-finite values."""

STOP_REASONS = (
    "max_steps", "max_time", "step_timeout", "non_finite_state", "hip_too_low", "torso_limit",
    "stance_foot_pulling", "friction_cone", "swing_foot_scuff", "inadmissible_impact",
    "evaluation_error", "out_of_memory", "non_finite_torque", "numerical_divergence",
    "step_size_underflow", "episode_end", "qp_failed", "foot_slip", "foot_lift",
)
"""Every value :attr:`SimulationResult.stop_reason` can take."""

NUMERICAL_FAILURES = ("numerical_divergence", "non_finite_state", "non_finite_torque",
                      "step_size_underflow", "evaluation_error", "out_of_memory")
"""Stop reasons that are failures of the computation, not falls of the robot."""


@dataclass(frozen=True)
class SimulationResult:
    """Time history and outcome of a hybrid simulation."""

    t: np.ndarray
    """Sample times (N) [s], non-decreasing; only impact times appear twice (pre- and post-impact rows)."""
    x: np.ndarray
    """States (N x 14), model card order; hip x in world coordinates."""
    u: np.ndarray
    """Torques that reached the plant (N x 4) [N m] (after saturation)."""
    lam: np.ndarray
    """Stance contact force (N x 2) [N]."""
    phase: np.ndarray
    """Index of the stance phase (step) each sample belongs to (N)."""
    stance_foot_x: np.ndarray
    """World x of the stance foot for each sample (N) [m]."""
    impact_times: np.ndarray
    """Times of the impacts (K) [s]."""
    pre_impact_states: np.ndarray
    """States just before each impact, stance-foot frame (K x 14)."""
    post_impact_states: np.ndarray
    """States just after each impact, relabelled, stance-foot frame (K x 14)."""
    impulses: np.ndarray
    """Impact impulses (K x 2) [N s]."""
    steps_completed: int
    """Number of steps that ended in an admissible impact."""
    stop_reason: str
    """Why the simulation stopped (one of :data:`STOP_REASONS`)."""
    stop_detail: str = ""
    """Human-readable detail of the stop."""
    stats: dict = field(default_factory=dict)
    """Integrator statistics (RK4 steps, field evaluations, integrator calls)."""

    @property
    def x_local(self) -> np.ndarray:
        """States with x measured from the current stance foot (N x 14)."""
        out = self.x.copy()
        out[:, 0] -= self.stance_foot_x
        return out

    @property
    def fell(self) -> bool:
        """True when the robot fell: a failure that is not a budget and not a numerical one."""
        return self.stop_reason not in ("max_steps", "max_time") and not self.numerical_failure

    @property
    def numerical_failure(self) -> bool:
        """True when the run stopped because the integration failed, not the robot."""
        return self.stop_reason in NUMERICAL_FAILURES


class Simulator:
    """Reusable hybrid simulator for one plant and one feedback law.

    Building compiles (or loads from cache) the closed-loop library once;
    :meth:`run` can then be called many times (Poincare analysis, RL).

    Parameters
    ----------
    plant : RabbitModel
        Simulated robot.
    law : FeedbackLaw
        Torque law compiled into the vector field (e.g. an
        :class:`~rabbit_hzd.controller.IOController`).
    dt : float
        RK4 step [s] (initial step guess for the adaptive methods).
    limits : FailureLimits
        Fall and failure criteria.
    method : {'rk4', 'dopri5', 'dop853'}
        Fixed-step classical RK4 (default: predictable cost per control period,
        what RL and the Poincare analysis use by default), adaptive Dormand-Prince 5(4),
        or adaptive Dormand-Prince 8(5,3), the high-accuracy option (about 10x fewer field
        evaluations than RK4 below 1e-7: ``docs/benchmarks.md``).
    rtol, atol : float
        Error tolerances of the adaptive methods (ignored by ``rk4``).
    actuator_lag : float
        Time constant [s] of a first-order lag between the saturated commanded torque and the
        torque the motors apply (0: none; :class:`~rabbit_hzd.stance_field.StanceField`). The
        motors' torques are then states: they start at the saturated command of the first held
        input at ``x0``, carry over impacts (relabelled with the legs) and are recorded as ``u``.
    """

    def __init__(self, plant: RabbitModel, law: FeedbackLaw, dt: float = 1e-3,
                 limits: FailureLimits | None = None, method: str = "rk4",
                 rtol: float = 1e-8, atol: float = 1e-10, actuator_lag: float = 0.0) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive step size in seconds, got {dt!r}")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        for name, v in (("rtol", rtol), ("atol", atol)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v!r}")
        self.plant = plant
        self.law = law
        """The compiled feedback law."""
        self.dt = float(dt)
        self.method = method
        self.rtol = float(rtol)
        self.atol = float(atol)
        self.limits = limits or FailureLimits()
        self.loop = StanceField(plant, law, actuator_lag=actuator_lag)
        if self.loop.actuator_lag > 0 and self.loop.actuator_lag < self.dt:
            raise ValueError(f"actuator_lag = {actuator_lag:g} s is shorter than the step dt = {dt:g} s: "
                             "use a smaller dt (RK4 needs dt well below the lag's time constant)")
        self.integrator: StanceIntegrator = self.loop.integrator()
        self._lim = self.limits.vector(plant.params.mu)

    def start(self, x0, *, torque_limit=None, step_timeout: float = 2.0, t_max: float | None = None,
              record: bool = True, record_every: int = 1) -> Stepper:
        """A resumable :class:`Stepper` at ``x0`` (stance foot on the ground).

        Parameters
        ----------
        x0 : array_like (14, or 18 with an actuator lag's motor torques)
            Initial state; the stance foot is moved to the origin. With a lag and 14 entries the
            motors start at the saturated first command.
        torque_limit : float or array_like (4), optional
            Symmetric saturation |u_i| <= limit [N m] of the torque reaching the
            plant; None means unlimited.
        step_timeout : float
            A stance phase longer than this is a failure [s].
        t_max : float, optional
            Stop (reason ``max_time``) at this simulated time [s].
        record : bool
            Record the time history (off: only impacts, faster).
        record_every : int
            Keep every n-th integrator step of the history.
        """
        return Stepper(self, x0, torque_limit=torque_limit, step_timeout=step_timeout, t_max=t_max,
                       record=record, record_every=record_every)

    def run(self, x0, *, max_steps: int = 10, torque_limit=None, hold: Callable | None = None,
            control_period: float | None = None, step_timeout: float = 2.0,
            t_max: float | None = None, record: bool = True, record_every: int = 1,
            ) -> SimulationResult:
        """Simulate from ``x0`` (stance foot on the ground) for up to ``max_steps`` steps.

        A loop over :meth:`start` / :meth:`Stepper.advance`: one call per
        stance phase for a compiled law, one per ``control_period`` with
        ``hold``.

        Parameters
        ----------
        x0 : array_like (14, or 18 with an actuator lag's motor torques)
            Initial state; the stance foot is moved to the origin.
        max_steps : int
            Stop after this many completed steps.
        torque_limit : float or array_like (4), optional
            Symmetric saturation |u_i| <= limit [N m]; None means unlimited.
        hold : callable (t, x) -> w, optional
            Held inputs of the law, sampled every ``control_period`` and at each
            impact.  ``x`` is given in the stance-foot frame (hip x measured from
            the stance foot), like the state the compiled laws see.
        control_period : float, optional
            Sampling period of ``hold`` [s]; required with ``hold``.
        step_timeout : float
            A stance phase longer than this is a failure [s].
        t_max : float, optional
            Stop (reason ``max_time``) at this simulated time [s].
        record : bool
            Record the time history (off: only impacts, faster).
        record_every : int
            Keep every n-th integrator step of the history.
        """
        if int(max_steps) != max_steps or max_steps < 0:
            raise ValueError(f"max_steps must be a non-negative integer, got {max_steps!r}")
        if hold is not None:
            if control_period is None or not (np.isfinite(control_period) and control_period > 0):
                raise ValueError("control_period (the sampling period of hold, in seconds) is "
                                 f"required with hold= and must be positive, got {control_period!r}")
        elif self.law.n_hold:
            raise ValueError(f"{type(self.law).__name__} takes {self.law.n_hold} held inputs "
                             "(e.g. IOController(correction=True): vec(alpha), beta): pass hold=(t, x) "
                             "-> w and control_period=")
        st = self.start(x0, torque_limit=torque_limit, step_timeout=step_timeout, t_max=t_max,
                        record=record, record_every=record_every)
        while st.steps < max_steps and not st.done:
            if hold is None:
                st.advance()
                continue
            t = st.t
            try:
                w = _hold_vector(hold(t, st.x), self.law.n_hold)
            except ValueError as exc:
                # a bug in the caller's code, never a fall of the robot
                raise ControllerError(f"the sampled controller at t = {t:.6f} s (step "
                                      f"{st.steps + 1}): {exc}") from None
            st.advance(w, control_period, check=False)  # checked just above
        return st.result()


@dataclass(frozen=True)
class Impact:
    """One swing-foot touchdown handled by a :class:`Stepper`."""

    t: float
    """Impact time [s]."""
    x_minus: np.ndarray
    """State just before the impact, stance-foot frame (14)."""
    x_plus: np.ndarray
    """State just after, legs relabelled, new stance foot at the origin (14)."""
    impulse: np.ndarray
    """Impulse on the touching foot (x, y) [N s]."""
    step_length: float
    """Horizontal distance from the old to the new stance foot [m]."""


@dataclass(frozen=True)
class Advance:
    """Outcome of one :meth:`Stepper.advance` call."""

    status: str
    """'running' (the duration elapsed), 'impact' (an admissible impact ended the call; the
    walk goes on from the relabelled state), or the stop reason (one of :data:`STOP_REASONS`)."""
    t: float
    """Time at the end of the call [s]."""
    x: np.ndarray
    """State at the end of the call (after the impact map on 'impact'), stance-foot frame (14)."""
    impact: Impact | None
    """The impact that ended the call, if any."""
    obs: np.ndarray
    """Observation vector at the end of the call, before any impact map
    (:data:`~rabbit_hzd.stance_field.OBS_LAYOUT`: y, dy, v, ydd, applied u, loss, loss integral)."""
    duration: float
    """Simulated time covered by the call [s]."""

    @property
    def done(self) -> bool:
        """True when the simulation cannot continue (a failure or the time budget)."""
        return self.status not in ("running", "impact")


class Stepper:
    """A hybrid simulation advanced one held input at a time (see :meth:`Simulator.start`).

    The event logic of a walk lives here once: the stance integration in C, the
    step timeout, the time budget, the impact map with its admissibility check,
    the leg relabelling and the bookkeeping of the stance-foot frame and the
    recorded history.  :meth:`Simulator.run`, the RL environment and the
    Poincare map all go through it.

    Attributes
    ----------
    t : float
        Current time [s].
    x : ndarray (14)
        Current state, stance-foot frame (a copy on each access).
    steps : int
        Completed steps (admissible impacts).
    stop_reason : str or None
        Why the simulation ended (None while it can go on).
    """

    def __init__(self, sim: Simulator, x0, *, torque_limit=None, step_timeout: float = 2.0,
                 t_max: float | None = None, record: bool = True, record_every: int = 1) -> None:
        nz = sim.loop.nz
        given_tau = nz > NX and np.shape(x0) == (nz,)
        x = check_vector(x0, nz if given_tau else NX, "x0").copy()
        if not (np.isfinite(step_timeout) and step_timeout > 0):
            raise ValueError(f"step_timeout must be positive seconds, got {step_timeout!r}")
        if t_max is not None and not (np.isfinite(t_max) and t_max >= 0):
            raise ValueError(f"t_max must be a non-negative number of seconds or None, got {t_max!r}")
        self.sim = sim
        self._integ = sim.integrator
        self.p = sim.loop.pack_parameters(torque_limit_vector(torque_limit))
        self._w_default = sim.law.default_hold()
        stance = sim.plant.foot_positions(x[:7])[0]
        x[0] -= stance[0]
        x[1] -= stance[1]
        self._x = x
        self.t = 0.0
        self.step_timeout = float(step_timeout)
        self.t_max = None if t_max is None else float(t_max)
        if isinstance(record_every, bool) or not isinstance(record_every, (int, np.integer)) or record_every < 1:
            raise ValueError(f"record_every must be a whole number >= 1 (record every n-th integration step), got "
                             f"{record_every!r}")
        self.rec_every = int(record_every) if record else 0
        self.offset = 0.0
        self.steps = 0
        self.phase_start = 0.0
        self.stop_reason: str | None = None
        self.stop_detail = ""
        self._h = sim.dt
        self._phase_rows: list[np.ndarray] = []
        self._phase_thin = 1
        self._chunks: list[np.ndarray] = []
        self._phases: list[np.ndarray] = []
        self._offsets: list[np.ndarray] = []
        self.impacts: list[Impact] = []
        self._stats = [0, 0, 0]
        self._obs = np.zeros(N_OBS_OUT)
        self._nz = nz
        self._tau_pending = nz > NX and not given_tau  # the motors start at the first held command
        self.sampler = QpSamplerState(sim.law) if isinstance(sim.law, SampledQpLaw) else None
        """The sample clock, held torque and counts of a sampled QP law (None for other laws)."""

    @property
    def actuator_torque(self) -> np.ndarray | None:
        """The motors' applied torques (4) [N m] of a plant with an actuator lag, else None."""
        return self._x[NX:].copy() if self._nz > NX else None

    @property
    def x(self) -> np.ndarray:
        """Current state, stance-foot frame (14), a copy."""
        return self._x[:NX].copy()

    @property
    def done(self) -> bool:
        """True once a stop reason is set."""
        return self.stop_reason is not None

    def advance(self, w=None, duration: float | None = None, *, check: bool = True) -> Advance:
        """Integrate with the held input ``w`` for ``duration`` seconds or until an event.

        Parameters
        ----------
        w : array_like (n_hold), optional
            Held inputs of the law (exactly ``law.n_hold`` finite values);
            default: :meth:`FeedbackLaw.default_hold`.
        duration : float, optional
            Length of the hold [s]; None runs to the end of the stance phase
            (impact, failure, step timeout or ``t_max``).
        check : bool
            Validate ``w`` (:meth:`StanceIntegrator.check_hold`); a caller that
            builds ``w`` itself as a finite float64 vector of the right length
            (the RL environment) may skip it.

        Returns
        -------
        Advance
            'running' when the duration elapsed, 'impact' when an admissible
            impact ended the call (the impact map is applied, legs relabelled,
            sampling restarts from the new stance phase), otherwise the stop
            reason.
        """
        w, t_end, rec_every, t_phase_end = self._begin(w, duration, check)
        t0 = self.t
        sim = self.sim
        status, t, x, rows, info = self._integ._integrate(
            t0, self._x, self.p, w, t_end, self._h, sim._lim, rec_every, sim.method, sim.rtol,
            sim.atol, self._obs, self.sampler)
        return self._end(t0, t_phase_end, status, t, x, rows, info)

    def _begin(self, w, duration, check: bool):
        """The first half of :meth:`advance`: the held input, the end time of the call, the
        recording step and the end of the phase's time budget (and the lag's first torques)."""
        if self.stop_reason is not None:
            raise RuntimeError(f"the simulation has stopped ({self.stop_reason}); start a new one")
        if w is None:
            w = self._w_default
        elif check:
            w = self._integ.check_hold(w)
        t_phase_end = self.phase_start + self.step_timeout
        if self.t_max is not None:
            t_phase_end = min(t_phase_end, self.t_max)
        if duration is None and not self._phase_rows and self.sampler is None:
            t_end = t_phase_end
            rec_every, self._phase_thin = self.rec_every, 1
        elif duration is None and self.sampler is not None:
            # the samples split the call into pieces in C: record every step, thin the phase afterwards
            t_end = t_phase_end
            rec_every = 1 if self.rec_every else 0
            self._phase_thin = max(self.rec_every, 1)
        elif duration is None:
            # the rest of a phase already sampled in pieces: keep recording every step
            t_end = t_phase_end
            rec_every = 1 if self.rec_every else 0
        else:
            if not (0 < duration < np.inf):
                raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
            t_end = min(self.t + duration, t_phase_end)
            # several calls per phase: record every step in C, thin the merged phase afterwards
            rec_every = 1 if self.rec_every else 0
            self._phase_thin = max(self.rec_every, 1)
        if self._tau_pending:  # the lag's state: the saturated command of the first held input
            if self.sampler is not None:  # set by the compiled sampler at its first sample
                self._x = np.concatenate([self._x, np.zeros(NU)])
                self.sampler.clock[1] = 1.0
            else:
                self._x = self.sim.loop.full_state(self._x, self.p, w)
            self._tau_pending = False
        return w, t_end, rec_every, t_phase_end

    def _end(self, t0: float, t_phase_end: float, status, t: float, x: np.ndarray, rows, info) -> Advance:
        """The second half of :meth:`advance`, on the integrator's result (``self._obs`` holds its
        observation vector): the time budget, the impact map with its admissibility check, the leg
        relabelling, the recorded history."""
        sim = self.sim
        if sim.method != "rk4":
            self._h = float(info[INFO_INDEX["next_step"]])  # carry the adapted step size across calls
        self._stats[0] += int(info[INFO_INDEX["steps"]])
        self._stats[1] += int(info[INFO_INDEX["evaluations"]])
        self._stats[2] += 1
        if rows is not None and len(rows):
            self._phase_rows.append(rows)
        self.t, self._x = t, x
        x = x[:NX]
        obs = self._obs.copy()
        if status == Status.QP_FAILED:  # a strict sampled law: a failed solve is an error, not a fall
            self._finish("qp_failed", f"the QP failed at t = {t:.6f} s during step {self.steps + 1}")
            assert isinstance(sim.law, SampledQpLaw)  # only a sampled QP law reports QP_FAILED
            raise sim.law.failed_solve_error(t, x.copy())
        impact = None
        if status == Status.END:
            if t < t_phase_end - 1e-12:
                return Advance("running", t, x.copy(), None, obs, t - t0)
            if self.t_max is not None and t >= self.t_max - 1e-12:
                self._finish("max_time", "")
            else:
                self._finish("step_timeout", f"no impact within {self.step_timeout} s")
        elif status != Status.IMPACT:
            self._finish(status.reason, f"at t = {t:.6f} s during step {self.steps + 1}")
        else:
            res = sim.plant.impact_details(x)
            if not res.admissible:
                self._finish("inadmissible_impact", "; ".join(res.reasons))
            else:
                swing = sim.plant.foot_positions(x[:7])[1]
                impact = Impact(t=t, x_minus=x.copy(), x_plus=res.x_plus.copy(),
                                impulse=res.impulse.copy(), step_length=float(swing[0]))
                self._close_phase()
                self.impacts.append(impact)
                self.offset += swing[0]
                tau = self._x[NX:]
                self._x = np.concatenate([res.x_plus, tau[_MOTOR_RELABEL]]) if len(tau) else res.x_plus.copy()
                self.steps += 1
                self.phase_start = t
                if self.sampler is not None:
                    self.sampler.new_phase()
                return Advance("impact", t, self._x[:NX].copy(), impact, obs, t - t0)
        assert self.stop_reason is not None  # every branch above that does not return stopped the walk
        return Advance(self.stop_reason, t, self._x[:NX].copy(), None, obs, t - t0)

    def _solver_name(self) -> str:
        law = self.sim.law
        assert isinstance(law, SampledQpLaw)
        return law.solver_name

    def stop(self, reason: str, detail: str = "") -> None:
        """End the simulation with ``reason`` (e.g. a controller error, or a budget reached).

        Raises
        ------
        ValueError
            If ``reason`` is not one of :data:`STOP_REASONS`.
        """
        if reason not in STOP_REASONS:
            raise ValueError(f"stop reason must be one of {STOP_REASONS}, got {reason!r}")
        if self.stop_reason is None:
            self._finish(reason, detail)

    def _finish(self, reason: str, detail: str) -> None:
        self._close_phase()
        self.stop_reason, self.stop_detail = reason, detail

    def _close_phase(self) -> None:
        if self._phase_rows:
            rows = _merge_phase(self._phase_rows, self._phase_thin)
            self._chunks.append(rows)
            self._phases.append(np.full(len(rows), self.steps))
            self._offsets.append(np.full(len(rows), self.offset))
        self._phase_rows = []

    def result(self) -> SimulationResult:
        """The :class:`SimulationResult` so far (a running simulation is reported as 'max_steps').

        Calling it does not change the simulation: it may be called mid-walk and again later.
        """
        reason, detail = self.stop_reason, self.stop_detail
        if reason is None:
            reason, detail = "max_steps", f"{self.steps} steps"
        chunks, phases, offsets = list(self._chunks), list(self._phases), list(self._offsets)
        if self._phase_rows:  # the open phase, merged without closing it
            rows = _merge_phase(self._phase_rows, self._phase_thin)
            chunks.append(rows)
            phases.append(np.full(len(rows), self.steps))
            offsets.append(np.full(len(rows), self.offset))
        if chunks:
            allrows = np.concatenate(chunks)
            ph = np.concatenate(phases)
            off = np.concatenate(offsets)
        else:
            allrows = np.zeros((0, self.sim.loop.n_record))
            ph = np.zeros(0, int)
            off = np.zeros(0)
        nz = self._nz
        xs = allrows[:, 1:1 + NX].copy()
        xs[:, 0] += off
        imp = self.impacts
        return SimulationResult(
            t=allrows[:, 0], x=xs, u=allrows[:, 1 + nz:1 + nz + NU], lam=allrows[:, 1 + nz + NU:],
            phase=ph, stance_foot_x=off,
            impact_times=np.array([i.t for i in imp]),
            pre_impact_states=np.array([i.x_minus for i in imp]).reshape(-1, NX),
            post_impact_states=np.array([i.x_plus for i in imp]).reshape(-1, NX),
            impulses=np.array([i.impulse for i in imp]).reshape(-1, 2),
            steps_completed=self.steps, stop_reason=reason, stop_detail=detail,
            stats={"rk4_steps": int(self._stats[0]), "field_evaluations": int(self._stats[1]),
                   "integrator_calls": int(self._stats[2]), "compiled": self.sim.loop.compiled,
                   "final_state": self._x.copy(), "final_time": self.t,
                   **({"qp": self.sampler.summary(self._solver_name())} if self.sampler is not None else {})},
        )


def advance_many(steppers: list[Stepper], ws: np.ndarray, duration: float, check: bool = True) -> list[Advance]:
    """:meth:`Stepper.advance` of every stepper for ``duration`` with its row of ``ws`` (the held
    inputs, checked by the caller), the stance integrations in one call into C.

    The steppers may run different plants and laws' parameters but must share one compiled
    library (one structure, e.g. the sub-environments of a vector environment), the method, the
    step, the failure limits and no recording.  The event logic (time budget, impacts, falls) is
    :meth:`Stepper.advance`'s own, run per stepper on the result.  ``check=False`` skips the
    check of those conditions (a caller that built its steppers so).
    """
    first = steppers[0]
    sim0 = first.sim
    integ = first._integ
    n = len(steppers)
    nz = sim0.loop.nz
    t = np.empty(n)
    x = np.empty((n, nz))
    p = np.empty((n, sim0.loop.n_p))
    t_end = np.empty(n)
    w = np.ascontiguousarray(ws, dtype=float).reshape(n, -1)
    phase_end = np.empty(n)
    if check:
        if sim0.method != "rk4":
            raise ValueError("advance_many: fixed-step RK4 only (each adaptive stepper carries its own step)")
        for st in steppers:
            if (st.rec_every or st._integ._c is None or st.sim.loop._built[1] != sim0.loop._built[1]
                    or st.sim.dt != sim0.dt or st.sim.method != "rk4" or not np.array_equal(st.sim._lim, sim0._lim)):
                raise ValueError("advance_many: the steppers must share one compiled library, RK4 step and "
                                 "limits, and not record")
    for i, st in enumerate(steppers):
        _, t_end[i], _, phase_end[i] = st._begin(w[i][:st.sim.law.n_hold], duration, check=False)
        t[i] = st.t
        x[i] = st._x
        p[i] = st.p
    status, info, obs = integ.integrate_many(t, x, p, w, t_end, first._h, sim0._lim, sim0.method, sim0.rtol,
                                             sim0.atol)
    out = []
    for i, st in enumerate(steppers):
        st._obs[:] = obs[i]
        out.append(st._end(st.t, float(phase_end[i]), Status(int(status[i])), float(t[i]), x[i].copy(), None,
                           info[i]))
    return out


def _merge_phase(chunks: list[np.ndarray], thin: int) -> np.ndarray:
    """Join the recordings of one stance phase made by successive integrator calls.

    Each call records its first and last point; the last row of a call and the
    first row of the next share the time and state, and the later one carries
    the newly held torque, so the earlier is dropped.  ``thin`` keeps every
    n-th row (and always the last).
    """
    rows = np.concatenate([c[:-1] for c in chunks[:-1]] + [chunks[-1]])
    if thin > 1 and len(rows) > 1:
        idx = np.unique(np.r_[np.arange(0, len(rows), thin), len(rows) - 1])
        rows = rows[idx]
    return rows


def torque_limit_vector(torque_limit) -> np.ndarray:
    """Per-joint limits (4) [N m] of None (inf), a positive number or 4; ValueError naming it."""
    if torque_limit is None:
        return np.full(NU, np.inf)
    try:
        arr = np.atleast_1d(np.asarray(torque_limit, dtype=float))
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.ndim != 1 or arr.shape[0] not in (1, NU) or np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise ValueError(f"torque_limit must be None, a positive number or {NU} positive numbers "
                         f"[N m] (one per joint q1..q4), got {torque_limit!r}")
    return np.broadcast_to(arr, (NU,)).copy()


def _hold_vector(value, n: int) -> np.ndarray:
    if value is None:
        raise ValueError(f"it returned None instead of {n} values")
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"it must return {n} numbers: {exc}") from None
    if arr.shape[0] != n:
        raise ValueError(f"the sampled controller must return {n} values, got shape {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"the sampled controller returned non-finite values: {arr}")
    return arr


def simulate(plant: RabbitModel, controller, x0, max_steps: int = 10, *,
             control_period: float = 1e-3, hold: Callable | None = None, dt: float = 1e-3,
             torque_limit=None, limits: FailureLimits | None = None, step_timeout: float = 2.0,
             t_max: float | None = None, record: bool = True, record_every: int = 1,
             method: str = "rk4", rtol: float = 1e-8, atol: float = 1e-10,
             ) -> SimulationResult:
    """Simulate RABBIT's hybrid closed loop.

    Parameters
    ----------
    plant : RabbitModel
        The robot being simulated.
    controller : FeedbackLaw or callable
        A law compiled into the vector field (e.g. the IO controller), or a
        Python callable ``(t, x) -> u`` (4 torques) sampled every
        ``control_period`` seconds and at each impact, and held in between;
        ``x`` is the state in the stance-foot frame.
    x0 : array_like (14)
        Initial state; the stance foot is placed at the origin.
    max_steps : int
        Number of steps (impacts) to simulate at most.
    control_period : float
        Sampling period of a Python controller or of ``hold`` [s].
    hold : callable (t, x) -> w, optional
        Held inputs of a FeedbackLaw with ``n_hold > 0`` (e.g. the learned
        correction), sampled every ``control_period``.
    dt : float
        RK4 step [s] (initial step for the adaptive methods).
    torque_limit : float or array_like (4), optional
        Symmetric saturation of the torque reaching the plant [N m].
    limits : FailureLimits, optional
        Fall and failure criteria.
    step_timeout, t_max : float
        Per-step and total time limits [s].
    record, record_every
        Time-history recording (see :meth:`Simulator.run`).
    method, rtol, atol
        Integration method and the adaptive methods' tolerances (see :class:`Simulator`).

    Returns
    -------
    SimulationResult
        With ``t``, ``x``, ``u``, ``impact_times``, ``steps_completed``,
        ``stop_reason`` among others.

    Notes
    -----
    For repeated runs with the same plant and law build a :class:`Simulator`
    once and call :meth:`Simulator.run`.
    """
    if not isinstance(plant, RabbitModel):
        raise ValueError(f"plant must be a RabbitModel, got {type(plant).__name__}")
    if isinstance(controller, FeedbackLaw):
        law = controller
    elif callable(controller):
        if hold is not None:
            raise ValueError("pass either a callable controller or hold=, not both")
        law = HeldTorque()
        hold = controller
    else:
        raise ValueError("controller must be a FeedbackLaw or a callable (t, x) -> u, "
                         f"got {type(controller).__name__}")
    sim = Simulator(plant, law, dt=dt, limits=limits, method=method, rtol=rtol, atol=atol)
    return sim.run(x0, max_steps=max_steps, torque_limit=torque_limit, hold=hold,
                   control_period=control_period if hold is not None else None,
                   step_timeout=step_timeout, t_max=t_max, record=record, record_every=record_every)
