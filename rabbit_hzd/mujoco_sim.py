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

Two drivers run the loop, sample for sample the same: ``"c"`` (``csrc/mujoco_loop.c``, the default when a C
compiler and MuJoCo's headers are there: the law is compiled by CasADi and called inside the C loop around
``mj_step``; a held input returns to Python only when one is due) and ``"python"`` (the loop in Python, the
law by CasADi's SX virtual machine). After each sample's physics steps the loop refreshes MuJoCo's
positions (``mj_kinematics``, ``mj_comPos``: ``mj_step`` leaves them at the state before its integration),
so the feet and the state the controller reads are the new state's; the floor's force on a foot is the
last physics step's contact force.

A run stops, with its cause, on: ``hip_too_low``, ``torso_limit`` (the rigid simulator's limits),
``foot_slip`` (the stance foot slid more than ``slip_distance`` since its touchdown), ``foot_lift`` (the
stance foot's point rose above ``lift_height``), ``step_timeout``, ``non_finite_state``, or the budget
(``max_steps``).
"""
from __future__ import annotations

import ctypes
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .mujoco_plant import MujocoPlant, actuator_order, import_mujoco
from .simulator import SimulationResult
from .stance_field import FailureLimits

__all__ = ["MujocoSensing", "run_mujoco", "law_function", "check_mujoco_sampling", "MujocoLoop", "DRIVERS",
           "C_REASONS"]

DRIVERS = ("auto", "c", "python")
"""The loop's drivers: 'c' (compiled), 'python', or 'auto' ('c' when it builds, else 'python' with a warning)."""

C_REASONS = ("max_steps", "non_finite_state", "hip_too_low", "torso_limit", "foot_slip", "foot_lift",
             "step_timeout", "non_finite_torque")
"""Stop reasons by the C loop's code (``csrc/mujoco_loop.c``)."""

# the C loop's st[] and cfg[] layouts (csrc/mujoco_loop.c)
_ST = dict(T=0, STANCE=1, STEPS=2, STEP_START=3, FOOT0=4, HOLD_UNTIL=5, NCALLS=6, NOISE_POS=11, NREC=12, NEV=13,
           REASON=14, D1=15, D2=16, MIN_Z=18, U=20, SEEN=24, W_OK=38, SIZE=40)
_CFG = ("NSUB", "PERIOD", "DELAY", "NOISE", "TD_HEIGHT", "MIN_STEP", "TD_HOLD", "SLIP", "LIFT", "TIMEOUT",
        "HIP_MIN", "TORSO_MIN", "TORSO_MAX", "LIMIT", "MAX_STEPS", "REC_EVERY", "HAS_HOLD", "HOLD_PERIOD", "LAG",
        "SITE_A", "SITE_B", "GEOM_A", "GEOM_B", "NP", "NW")
_REC_WIDTH, _EV_WIDTH = 23, 31
_HOLD, _REC_FULL, _NOISE, _EVENTS = 1, 2, 3, 4
_NOISE_ROWS = 4096


@dataclass(frozen=True)
class MujocoSensing:
    """How the controller sees the MuJoCo plant, and the touchdown and stop rules."""

    control_period: float = 1e-3
    """Sampling period of the controller [s] (a multiple of the physics step)."""
    delay: int = 0
    """Samples between a measurement and the torque computed from it (0: none). At most the touchdown hold's
    samples: a measurement older than the hold would be in the previous step's leg labels."""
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
        if self.delay * self.control_period > self.touchdown_hold + 1e-12:
            raise ValueError(f"MujocoSensing.delay of {self.delay} samples ({self.delay * self.control_period:g} s) "
                             f"must not exceed touchdown_hold ({self.touchdown_hold:g} s): raise touchdown_hold with "
                             "it (a measurement older than the hold is in the previous step's leg labels)")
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


class MujocoLoop:
    """A feedback law made ready for the MuJoCo loop: its numeric function for the Python driver, and its
    compiled C loop (``csrc/mujoco_loop.c`` with the law generated by CasADi), both built on first use and
    kept (a loop built for one law serves every plant: the law's parameters are run-time inputs)."""

    def __init__(self, law) -> None:
        self.law = law

    @cached_property
    def python(self) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """:func:`law_function` of the law."""
        return law_function(self.law)

    @cached_property
    def c(self):
        """The C loop's ``rh_mj_run`` (a ctypes function), or None (with a warning) when it does not build:
        no C compiler, or no MuJoCo headers."""
        import casadi as ca

        from .compiled import shared_build

        mujoco = import_mujoco()
        base = Path(mujoco.__file__).resolve().parent
        libs = sorted(base.glob("libmujoco.so*")) + sorted(base.glob("libmujoco*.dylib"))
        if not (base / "include" / "mujoco" / "mujoco.h").is_file() or not libs:
            import warnings

            warnings.warn(f"rabbit_hzd: the mujoco package at {base} has no C headers or library; the MuJoCo "
                          "loop runs in Python (slower)", RuntimeWarning, stacklevel=2)
            return None
        law = self.law

        def make():
            x = ca.SX.sym("x", 14)
            p = ca.SX.sym("p", law.n_params)
            w = ca.SX.sym("w", law.n_hold)
            return [ca.Function("rh_mj_law", [x, p, w], [law.expression(x, p, w)], ["x", "p", "w"], ["u"])]

        src = Path(__file__).parent / "csrc" / "mujoco_loop.c"
        _, lib = shared_build("rabbit_mujoco", f"{law.structure_key()}|{law.n_params}|{law.n_hold}|{libs[0].name}",
                              make, extra_sources=[src], compile_args=["-I", str(base / "include")],
                              link_args=[str(libs[0]), f"-Wl,-rpath,{base}"])
        if lib is None:
            return None
        dll = ctypes.CDLL(str(lib))
        if dll.rh_mj_version() != mujoco.mj_version():  # pragma: no cover - a broken install
            raise RuntimeError(f"the MuJoCo library linked by {lib.name} is version {dll.rh_mj_version()}, the "
                               f"mujoco package's {mujoco.mj_version()}: clear the cache (python -m rabbit_hzd "
                               "cache --clear)")
        fn = dll.rh_mj_run
        vp = ctypes.c_void_p
        fn.restype = ctypes.c_int
        fn.argtypes = [vp, vp, vp, vp, vp, vp, vp, vp, ctypes.c_long, vp, ctypes.c_long, vp, ctypes.c_long]
        fn._dll = dll  # keep the library loaded with the function
        return fn


def _foot_force(plant: MujocoPlant, d, leg: int) -> np.ndarray:
    """World force (x, z) of the floor on a foot [N]."""
    mujoco = import_mujoco()
    geom = plant.foot_geoms[leg]
    total = np.zeros(3)
    f6 = np.zeros(6)
    for i in range(d.ncon):
        con = d.contact[i]
        g1, g2 = con.geom
        if geom not in (g1, g2):
            continue
        mujoco.mj_contactForce(plant.model, d, i, f6)
        frame = np.asarray(con.frame).reshape(3, 3)  # rows: the contact frame's axes (normal first)
        f = frame.T @ f6[:3]  # on geom[1] from geom[0] in MuJoCo's convention
        total += f if g2 == geom else -f
    return np.array([total[0], total[2]])


def run_mujoco(plant: MujocoPlant, law, x0, *, max_steps: int = 10, torque_limit: float | None = None,
               hold: Callable | None = None, hold_period: float | None = None,
               sensing: MujocoSensing | None = None, limits: FailureLimits | None = None,
               record_every: int = 1, law_fn: Callable | None = None, loop: MujocoLoop | None = None,
               driver: str = "auto") -> SimulationResult:
    """Walk ``plant`` under ``law`` (with ``hold`` sampled every ``hold_period``) from the package's state
    ``x0`` (stance-foot frame, leg A the stance leg, the stance foot at the origin).

    Returns a :class:`~rabbit_hzd.simulator.SimulationResult` like the rigid simulator's: ``x`` with the
    hip's x in world coordinates and y above the stance foot, ``u`` the torques commanded to the motors
    (after saturation; with a lag the motors' own follow them), ``lam`` the floor's force on the stance foot,
    ``impulses`` the floor's force on the new stance foot integrated over the touchdown hold (the impact's
    impulse, sampled at the control period), and the stop reason; ``stats["driver"]`` names the driver and
    ``stats["stance_foot_min_z"]`` is the stance foot point's lowest height [m] (below 0: the sphere sinks into
    the floor).

    ``hold`` may have a ``touchdown()`` method: it is called before the first sample of each new step (a hold
    with inner samples of its own, e.g. a CLF-QP sampler with a policy's correction, restarts them).

    ``loop``: ``law``'s :class:`MujocoLoop`, when the caller keeps it across runs (``law_fn``, a
    :func:`law_function`, is the older form: it runs the Python driver). ``driver``: one of :data:`DRIVERS`.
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
    if driver not in DRIVERS:
        raise ValueError(f"run_mujoco: driver must be one of {', '.join(DRIVERS)}, got {driver!r}")
    if record_every is None or isinstance(record_every, bool) or not isinstance(record_every, int) \
            or record_every < 1:
        raise ValueError(f"run_mujoco: record_every must be a whole number >= 1, got {record_every!r}")
    if loop is None:
        loop = MujocoLoop(law)
        if law_fn is not None:
            loop.__dict__["python"] = law_fn
            driver = "python" if driver == "auto" else driver
    elif loop.law is not law:
        raise ValueError("run_mujoco: loop= was made for another law")
    c_fn = loop.c if driver in ("auto", "c") else None
    if driver == "c" and c_fn is None:
        raise RuntimeError("run_mujoco: the C driver does not build here (see the warning); use driver='python'")
    m = plant.model
    d = plant.data()
    x0 = np.asarray(x0, float)
    if x0.shape != (14,) or not np.all(np.isfinite(x0)):
        raise ValueError("x0 must be 14 finite numbers (the package's state)")
    plant.set_state(d, x0, 0)
    rng = np.random.default_rng(s.seed)
    noise_sd = np.r_[0, 0, [s.encoder_noise] * 4, s.imu_noise, 0, 0, [10 * s.encoder_noise] * 4, 10 * s.imu_noise]
    limit = np.inf if torque_limit is None else float(torque_limit)
    if c_fn is not None:
        return _run_c(c_fn, plant, law, d, s, lim, n_sub, hold, period, limit, max_steps, record_every, rng,
                      noise_sd)
    u_of = loop.python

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
    min_z = np.inf
    hold_steps = 0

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
        min_z = min(min_z, float(foot_pos[1]))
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
                if steps != hold_steps and hasattr(hold, "touchdown"):
                    hold.touchdown()  # a hold that keeps its own inner samples starts them afresh
                hold_steps = steps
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
        mujoco.mj_kinematics(m, d)  # mj_step leaves the positions at the state before its integration
        mujoco.mj_comPos(m, d)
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
    stats = {"engine": "mujoco", "driver": "python", "control_samples": n_calls, "physics_steps": n_calls * n_sub,
             "stance_foot_min_z": min_z}
    return _result(rec_t, rec_x, rec_u, rec_lam, rec_phase, rec_foot, impact_t, pre, post, impulses, steps, reason,
                   detail, stats)


def _result(rec_t, rec_x, rec_u, rec_lam, rec_phase, rec_foot, impact_t, pre, post, impulses, steps, reason,
            detail, stats) -> SimulationResult:
    def arr(v, shape):
        return np.asarray(v, float).reshape(shape)
    return SimulationResult(t=np.asarray(rec_t), x=arr(rec_x, (-1, 14)), u=arr(rec_u, (-1, 4)),
                            lam=arr(rec_lam, (-1, 2)), phase=np.asarray(rec_phase, int),
                            stance_foot_x=np.asarray(rec_foot), impact_times=np.asarray(impact_t),
                            pre_impact_states=arr(pre, (-1, 14)), post_impact_states=arr(post, (-1, 14)),
                            impulses=arr(impulses, (-1, 2)), steps_completed=steps, stop_reason=reason,
                            stop_detail=detail, stats=stats)


def _detail(reason: str, st: np.ndarray, s: MujocoSensing) -> str:
    """The Python driver's stop detail from the C loop's two detail slots."""
    d1, d2 = st[_ST["D1"]], st[_ST["D2"]]
    return {"max_steps": "", "non_finite_state": f"t = {d1:.4f} s", "non_finite_torque": f"t = {d1:.4f} s",
            "hip_too_low": f"hip {d1:.3f} m above the stance foot at t = {d2:.3f} s",
            "torso_limit": f"torso {d1:.3f} rad at t = {d2:.3f} s",
            "foot_slip": f"the stance foot slid {d1:+.4f} m since its touchdown (t = {d2:.3f} s)",
            "foot_lift": f"the stance foot rose to {d1:.4f} m at t = {d2:.3f} s",
            "step_timeout": f"step {int(d1)} lasted over {s.step_timeout:g} s"}[reason]


def _run_c(fn, plant: MujocoPlant, law, d, s: MujocoSensing, lim: FailureLimits, n_sub: int, hold, period: float,
           limit: float, max_steps: int, record_every: int, rng, noise_sd) -> SimulationResult:
    """:func:`run_mujoco` by the C loop (``csrc/mujoco_loop.c``): Python only samples the held inputs and
    empties (refills) the record buffer, the event buffer and the noise rows."""
    m = plant.model
    st = np.zeros(_ST["SIZE"])
    st[_ST["HOLD_UNTIL"]] = -1.0
    st[_ST["MIN_Z"]] = np.inf
    st[_ST["FOOT0"]] = plant.foot(d, 0)[0][0]
    noisy = bool(s.encoder_noise or s.imu_noise)
    vals = dict(NSUB=n_sub, PERIOD=s.control_period, DELAY=s.delay, NOISE=float(noisy), TD_HEIGHT=s.touchdown_height,
                MIN_STEP=s.min_step_time, TD_HOLD=s.touchdown_hold, SLIP=s.slip_distance, LIFT=s.lift_height,
                TIMEOUT=s.step_timeout, HIP_MIN=lim.hip_min, TORSO_MIN=lim.torso_min, TORSO_MAX=lim.torso_max,
                LIMIT=limit, MAX_STEPS=max_steps, REC_EVERY=record_every, HAS_HOLD=float(hold is not None),
                HOLD_PERIOD=period, LAG=float(plant.actuator_lag > 0), SITE_A=plant.foot_sites[0],
                SITE_B=plant.foot_sites[1], GEOM_A=plant.foot_geoms[0], GEOM_B=plant.foot_geoms[1],
                NP=law.n_params, NW=law.n_hold)
    cfg = np.array([float(vals[k]) for k in _CFG])
    params = np.ascontiguousarray(law.parameters(), float).reshape(-1)
    params = params if params.size else np.zeros(1)
    w = np.zeros(max(law.n_hold, 1))
    w[:law.n_hold] = law.default_hold()
    dbuf = np.zeros((s.delay + 1) * 14)
    noise = np.zeros((1, 14))
    n_noise = 0
    rec = np.zeros((min(max(1024, 8 * max_steps), 65536), _REC_WIDTH))
    chunks: list[np.ndarray] = []
    ev = np.zeros((max_steps + 1 if max_steps < 4096 else 4096, _EV_WIDTH))
    hold_steps = 0
    while True:
        code = fn(m._address, d._address, st.ctypes.data, cfg.ctypes.data, params.ctypes.data, w.ctypes.data,
                  dbuf.ctypes.data, noise.ctypes.data, n_noise, rec.ctypes.data, len(rec), ev.ctypes.data, len(ev))
        if code == 0:
            break
        if code == _HOLD:
            t = float(st[_ST["T"]])
            seen = st[_ST["SEEN"]:_ST["SEEN"] + 14].copy()
            if int(st[_ST["STEPS"]]) != hold_steps and hasattr(hold, "touchdown"):
                hold.touchdown()  # a hold that keeps its own inner samples starts them afresh
            hold_steps = int(st[_ST["STEPS"]])
            wv = np.asarray(hold(t, seen), float).ravel()
            if wv.shape != (law.n_hold,) or not np.all(np.isfinite(wv)):
                raise ValueError(f"hold returned {wv.shape} values (or non-finite ones) at t = {t:.6f} s; "
                                 f"{type(law).__name__} takes {law.n_hold}")
            w[:law.n_hold] = wv
            st[_ST["W_OK"]] = 1.0
        elif code == _REC_FULL:
            chunks.append(rec.copy())
            st[_ST["NREC"]] = 0
        elif code == _NOISE:
            noise = np.ascontiguousarray(rng.normal(size=(_NOISE_ROWS, 14)) * noise_sd)
            n_noise = _NOISE_ROWS
            st[_ST["NOISE_POS"]] = 0
        elif code == _EVENTS:
            ev = np.concatenate([ev, np.zeros_like(ev)])
        else:
            raise RuntimeError(f"the MuJoCo C loop failed (code {code})")
    chunks.append(rec[:int(st[_ST["NREC"]])])
    r = np.concatenate(chunks)
    e = ev[:int(st[_ST["NEV"]])]
    reason = C_REASONS[int(st[_ST["REASON"]])]
    n_calls = int(st[_ST["NCALLS"]])
    stats = {"engine": "mujoco", "driver": "c", "control_samples": n_calls, "physics_steps": n_calls * n_sub,
             "stance_foot_min_z": float(st[_ST["MIN_Z"]])}
    return _result(r[:, 0], r[:, 1:15], r[:, 15:19], r[:, 19:21], r[:, 21].astype(int), r[:, 22], e[:, 0],
                   e[:, 1:15], e[:, 15:29], e[:, 29:31], int(st[_ST["STEPS"]]), reason, _detail(reason, st, s), stats)
