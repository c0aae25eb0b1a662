"""Closed-loop walks of RABBIT on the MuJoCo engine (:mod:`rabbit_hzd.mujoco_plant`).

The controller is the package's, unchanged: the same :class:`~rabbit_hzd.feedback.FeedbackLaw`, the same
held inputs (a policy's terms, an estimator's, a CLF-QP's torque) at their own period, the same torque
limit. What differs is the plant and how the controller sees it: MuJoCo integrates a compliant contact at
its own physics step, and the controller reads the state every ``control_period`` (zero-order hold between
samples), optionally ``delay`` samples late and with encoder and IMU noise.

Touchdown is bookkeeping: MuJoCo's contact makes the impact; the walk swaps the legs' names when the swing
foot's point reaches the floor (height <= ``touchdown_height``, descending, ahead of the stance foot, the
step at least ``min_step_time`` old). In the impact's first ``touchdown_hold`` seconds the controller
holds the torque it commanded before the touchdown (the IO controller would otherwise answer the contact's
transient with torque spikes); then it samples again with the new stance leg.

A run stops, with its cause, on: ``hip_too_low``, ``torso_limit`` (the rigid simulator's limits),
``foot_slip`` (the stance foot slid more than ``slip_distance`` since its touchdown), ``foot_lift`` (the
stance foot's point rose above ``lift_height``), ``step_timeout``, ``non_finite_state``, or the budget
(``max_steps``).
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .mujoco_plant import MujocoPlant, actuator_order, import_mujoco
from .simulator import SimulationResult
from .stance_field import FailureLimits

__all__ = ["MujocoSensing", "run_mujoco", "law_function", "check_mujoco_sampling"]


@dataclass(frozen=True)
class MujocoSensing:
    """How the controller sees the MuJoCo plant, and the touchdown and stop rules."""

    control_period: float = 1e-3
    """Sampling period of the controller [s] (a multiple of the physics step)."""
    delay: int = 0
    """Samples between a measurement and the torque computed from it (0: none)."""
    encoder_noise: float = 0.0
    """Standard deviation of the joint encoders' noise [rad] (q1..q4), and of their rates' [rad/s] times
    10 (a rate differentiated over 10 samples)."""
    imu_noise: float = 0.0
    """Standard deviation of the torso angle's noise [rad] (q5), its rate's [rad/s] times 10."""
    seed: int = 0
    """Seed of the sensor noise."""
    touchdown_height: float = 0.0
    """The swing foot's point at or below this height [m] is a touchdown."""
    min_step_time: float = 0.15
    """A touchdown needs the step to be at least this old [s] (the swing foot leaves the floor first)."""
    touchdown_hold: float = 1e-3
    """After a touchdown, the torque commanded before it is held this long [s]."""
    slip_distance: float = 0.02
    """The stance foot sliding further than this since its touchdown [m] stops the run (``foot_slip``)."""
    lift_height: float = 0.02
    """The stance foot's point above this height [m] stops the run (``foot_lift``)."""
    step_timeout: float = 3.0
    """A step lasting longer than this [s] stops the run."""

    def __post_init__(self) -> None:
        for name in ("control_period", "encoder_noise", "imu_noise", "touchdown_hold", "slip_distance",
                     "lift_height", "step_timeout", "min_step_time"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"MujocoSensing.{name} must be a finite number >= 0, got {v!r}")
        if not 1e-5 <= self.control_period <= 0.1:
            raise ValueError(f"MujocoSensing.control_period must be in [1e-5, 0.1] s, got {self.control_period!r}")
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or not 0 <= self.delay <= 1000:
            raise ValueError(f"MujocoSensing.delay must be a whole number of samples in [0, 1000], got {self.delay!r}")
        if not (isinstance(self.touchdown_height, (int, float)) and abs(self.touchdown_height) <= 0.05):
            raise ValueError(f"MujocoSensing.touchdown_height must be within 0.05 m of the floor, got "
                             f"{self.touchdown_height!r}")


def check_mujoco_sampling(sensing: MujocoSensing, contact) -> int:
    """The physics steps per control sample; a ValueError naming both fields unless the control period is a
    whole multiple of the physics step."""
    ts = contact.timestep
    n_sub = int(round(sensing.control_period / ts))
    if n_sub < 1 or abs(n_sub * ts - sensing.control_period) > 1e-9 * sensing.control_period + 1e-15:
        raise ValueError(f"MujocoSensing.control_period {sensing.control_period:g} s must be a whole multiple of "
                         f"the physics step MujocoContact.timestep {ts:g} s")
    return n_sub


def law_function(law) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``u(x, w)``: a FeedbackLaw's commanded torque (before saturation) as a numeric function of the state
    and the held inputs (its parameters fixed), compiled once by CasADi's SX virtual machine."""
    import casadi as ca

    x = ca.SX.sym("x", 14)
    p = ca.SX.sym("p", law.n_params)
    w = ca.SX.sym("w", law.n_hold)
    fn = ca.Function("u", [x, p, w], [law.expression(x, p, w)], ["x", "p", "w"], ["u"])
    params = np.asarray(law.parameters(), float)

    def u(xv: np.ndarray, wv: np.ndarray) -> np.ndarray:
        return np.asarray(fn(xv, params, wv), float).ravel()
    return u


def _foot_force(plant: MujocoPlant, d, leg: int) -> np.ndarray:
    """World force (x, z) of the floor on a foot [N]."""
    mujoco = import_mujoco()
    geom = plant.foot_geoms[leg]
    total = np.zeros(3)
    f6 = np.zeros(6)
    for i in range(d.ncon):
        con = d.contact[i]
        if geom not in (con.geom1, con.geom2):
            continue
        mujoco.mj_contactForce(plant.model, d, i, f6)
        frame = np.asarray(con.frame).reshape(3, 3)  # rows: the contact frame's axes (normal first)
        f = frame.T @ f6[:3]  # on geom2 from geom1 in MuJoCo's convention
        total += f if con.geom2 == geom else -f
    return np.array([total[0], total[2]])


def run_mujoco(plant: MujocoPlant, law, x0, *, max_steps: int = 10, torque_limit: float | None = None,
               hold: Callable | None = None, hold_period: float | None = None,
               sensing: MujocoSensing | None = None, limits: FailureLimits | None = None,
               record_every: int = 1, law_fn: Callable | None = None) -> SimulationResult:
    """Walk ``plant`` under ``law`` (with ``hold`` sampled every ``hold_period``) from the package's state
    ``x0`` (stance-foot frame, leg A the stance leg, the stance foot at the origin).

    Returns a :class:`~rabbit_hzd.simulator.SimulationResult` like the rigid simulator's: ``x`` with the
    hip's x in world coordinates and y above the stance foot, ``u`` the torques commanded to the motors
    (after saturation; with a lag the motors' own follow them), ``lam`` the floor's force on the stance foot,
    ``impulses`` the floor's force on the new stance foot integrated over the touchdown hold (the impact's
    impulse, sampled at the control period), and the stop reason. ``law_fn``: ``law``'s
    :func:`law_function`, when the caller keeps it across runs.
    """
    mujoco = import_mujoco()
    s = sensing or MujocoSensing()
    lim = limits or FailureLimits()
    n_sub = check_mujoco_sampling(s, plant.contact)
    if hold is not None and not (hold_period and hold_period > 0):
        raise ValueError("hold_period (the sampling period of hold, in seconds) is required with hold=")
    if hold is None and law.n_hold:
        raise ValueError(f"{type(law).__name__} takes {law.n_hold} held inputs: pass hold=(t, x) -> w")
    period = float(hold_period) if hold_period else 0.0
    u_of = law_function(law) if law_fn is None else law_fn
    m = plant.model
    d = plant.data()
    x0 = np.asarray(x0, float)
    if x0.shape != (14,) or not np.all(np.isfinite(x0)):
        raise ValueError("x0 must be 14 finite numbers (the package's state)")
    plant.set_state(d, x0, 0)
    rng = np.random.default_rng(s.seed)
    noise_sd = np.r_[0, 0, [s.encoder_noise] * 4, s.imu_noise, 0, 0, [10 * s.encoder_noise] * 4, 10 * s.imu_noise]
    limit = np.inf if torque_limit is None else float(torque_limit)

    stance = 0
    t = 0.0
    steps = 0
    step_start = 0.0
    feet = (plant.foot(d, 0), plant.foot(d, 1))  # each foot's (position, velocity), once per sample
    foot0 = feet[stance][0]
    w = law.default_hold()
    next_hold = 0.0
    hold_until = -1.0
    buf: deque = deque(maxlen=s.delay + 1)
    u_cmd = np.zeros(4)
    order = actuator_order(stance)
    rec_t, rec_x, rec_u, rec_lam, rec_phase, rec_foot = [], [], [], [], [], []
    impact_t, pre, post, impulses = [], [], [], []
    reason, detail = "max_steps", ""
    n_calls = 0

    def record(x_loc, stance_x):
        xw = x_loc.copy()
        xw[0] += stance_x
        rec_t.append(t)
        rec_x.append(xw)
        rec_u.append(u_cmd.copy())
        rec_lam.append(_foot_force(plant, d, stance))
        rec_phase.append(steps)
        rec_foot.append(stance_x)

    while True:
        x = plant.get_state(d, stance, feet[stance])
        foot_pos = feet[stance][0]
        if not np.all(np.isfinite(x)):
            reason, detail = "non_finite_state", f"t = {t:.4f} s"
            break
        if n_calls % record_every == 0 or steps >= max_steps:
            record(x, foot_pos[0])
        if steps >= max_steps:
            break
        # the stops
        if x[1] < lim.hip_min:
            reason, detail = "hip_too_low", f"hip {x[1]:.3f} m above the stance foot at t = {t:.3f} s"
            break
        if not lim.torso_min <= x[6] <= lim.torso_max:
            reason, detail = "torso_limit", f"torso {x[6]:.3f} rad at t = {t:.3f} s"
            break
        if abs(foot_pos[0] - foot0[0]) > s.slip_distance:
            reason, detail = "foot_slip", (f"the stance foot slid {foot_pos[0] - foot0[0]:+.4f} m since its "
                                           f"touchdown (t = {t:.3f} s)")
            break
        if foot_pos[1] > s.lift_height:
            reason, detail = "foot_lift", f"the stance foot rose to {foot_pos[1]:.4f} m at t = {t:.3f} s"
            break
        if t - step_start > s.step_timeout:
            reason, detail = "step_timeout", f"step {steps + 1} lasted over {s.step_timeout:g} s"
            break
        # the controller's sample
        seen_now = x + rng.normal(size=14) * noise_sd if s.encoder_noise or s.imu_noise else x
        buf.append(seen_now)
        seen = buf[0]
        if t >= hold_until:
            if hold is not None and t >= next_hold - 1e-12:
                w = np.asarray(hold(t, seen), float).ravel()
                if w.shape != (law.n_hold,) or not np.all(np.isfinite(w)):
                    raise ValueError(f"hold returned {w.shape} values (or non-finite ones) at t = {t:.6f} s; "
                                     f"{type(law).__name__} takes {law.n_hold}")
                next_hold = t + period
            u_cmd = np.clip(u_of(seen, w), -limit, limit)
            if not np.all(np.isfinite(u_cmd)):
                reason, detail = "non_finite_torque", f"t = {t:.4f} s"
                break
        ctrl = np.zeros(4)
        ctrl[order] = u_cmd
        d.ctrl[:] = ctrl
        if n_calls == 0 and plant.actuator_lag > 0:
            d.act[:] = ctrl  # the motors start at the first command (as the rigid simulator's)
        mujoco.mj_step(m, d, n_sub)
        t += s.control_period
        n_calls += 1
        feet = (plant.foot(d, 0), plant.foot(d, 1))
        # touchdown: the swing foot's point at the floor, descending, ahead, the step old enough
        swing = 1 - stance
        (sw_pos, sw_vel), st_pos = feet[swing], feet[stance][0]
        if (sw_pos[1] <= s.touchdown_height and sw_vel[1] < 0 and sw_pos[0] > st_pos[0]
                and t - step_start >= s.min_step_time):
            pre.append(plant.get_state(d, stance, feet[stance]))
            stance = swing
            order = actuator_order(stance)
            steps += 1
            step_start = t
            foot0 = sw_pos
            hold_until = t + s.touchdown_hold
            next_hold = t  # the held inputs are sampled afresh after the touchdown hold
            post.append(plant.get_state(d, stance, feet[stance]))
            impact_t.append(t)
            impulses.append(np.zeros(2))  # the floor's force on the new stance foot over the touchdown hold
        elif impulses and t <= hold_until + 1e-12:
            impulses[-1] = impulses[-1] + _foot_force(plant, d, stance) * s.control_period
    stats = {"engine": "mujoco", "control_samples": n_calls, "physics_steps": n_calls * n_sub}

    def arr(v, shape):
        return np.asarray(v, float).reshape(shape)
    return SimulationResult(t=np.asarray(rec_t), x=arr(rec_x, (-1, 14)), u=arr(rec_u, (-1, 4)),
                            lam=arr(rec_lam, (-1, 2)), phase=np.asarray(rec_phase, int),
                            stance_foot_x=np.asarray(rec_foot), impact_times=np.asarray(impact_t),
                            pre_impact_states=arr(pre, (-1, 14)), post_impact_states=arr(post, (-1, 14)),
                            impulses=arr(impulses, (-1, 2)), steps_completed=steps, stop_reason=reason,
                            stop_detail=detail, stats=stats)
