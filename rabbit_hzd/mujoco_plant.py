"""RABBIT as a MuJoCo model, generated from the package's own parameters.

An independent engine for sim-to-sim checks: compliant point-foot contact, a physics step of its own, and
the motors' lag as MuJoCo's first-order actuator dynamics. The model is generated from
:class:`~rabbit_hzd.params.RabbitParams` (the result of :meth:`PlantSpec.apply <rabbit_hzd.plant.PlantSpec.apply>`,
so per-link scales, the torso's COM shift, a payload, joint damping and rotor inertia all carry over) and the
plant's actuator lag.

Coordinates. MuJoCo's world is x forward, z up; the package's y is MuJoCo's z. The joints, in MuJoCo's
order, are the hip's slides x and z, the torso's pitch (hinge about +y: clockwise in the x-z picture, the
model card's sign), then leg A's hip and knee and leg B's hip and knee, each about +y and relative to its
parent link, as the card's q1..q4. The package's state (stance-foot frame, legs named stance and swing)
maps to MuJoCo's by a fixed permutation per stance leg (:func:`permutation`); (x, y) is the hip minus the
stance foot's point.

Contact. Each foot is a sphere of radius ``foot_radius`` centred on the tibia's end; the floor plane lies
``foot_radius`` below z = 0, so a foot point touches at z = 0 whatever the tibia's angle, as in the rigid
model. Only the feet collide (with the floor). The contact is MuJoCo's soft constraint with
``solref = (time_constant, damping_ratio)`` and Coulomb friction mu (the plant's unless set), elliptic
cone.

``mujoco`` is an optional dependency (the ``mujoco`` extra, part of the dev install); it is imported only
when a model is built.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from .params import RabbitParams

__all__ = ["MujocoContact", "MujocoPlant", "mjcf", "permutation", "import_mujoco", "MUJOCO_JOINTS"]

MUJOCO_JOINTS = ("x", "z", "torso", "hip_a", "knee_a", "hip_b", "knee_b")
"""MuJoCo's joints, in qpos order: the hip's slides, the torso's pitch, leg A's hip and knee, leg B's."""

ACTUATED = ("hip_a", "knee_a", "hip_b", "knee_b")
"""The motors, in MuJoCo's actuator order (leg A's hip and knee, then leg B's)."""


def import_mujoco():
    """``import mujoco``, or a one-line error naming the extra to install."""
    try:
        import mujoco
    except ImportError:
        raise ImportError("the MuJoCo engine needs the mujoco package: pip install 'rabbit-hzd[mujoco]' "
                          "(or pip install mujoco)") from None
    return mujoco


@dataclass(frozen=True)
class MujocoContact:
    """The MuJoCo engine's contact, foot and physics-step settings."""

    time_constant: float = 0.001
    """Contact time constant [s] (MuJoCo's solref[0]): the stiffness, as the time a penetration takes to
    recover; shorter is stiffer and needs a shorter ``timestep``. Chosen by the sweep of
    ``scripts/mujoco_contact_report.py`` (IO on rl_trajectory1, 20 steps): 1 ms walks within 1.4 % of the rigid
    engine's step time and 4 % of its peak torque; 2 and 4 ms sink 1.5 and 2.8 mm and peak at 1.7 and 2.9 times
    the rigid torque."""
    damping_ratio: float = 5.0
    """Contact damping ratio (solref[1]): 1 is critical; an overdamped contact keeps the foot from bouncing at
    touchdown (the sweep: ratio 1 lets the foot travel 9 mm a step, 3 to 10 about 4 mm)."""
    mu: float | None = None
    """Coulomb friction coefficient of foot and floor (None: the plant's ``RabbitParams.mu``)."""
    foot_radius: float = 0.005
    """Radius of the spherical foot [m] (the rigid model's foot is a point; the sweep: 1 mm walks 0.1 % closer
    to the rigid step than 5 mm, a 20 mm foot rolls 13 mm a step)."""
    timestep: float = 2.5e-4
    """MuJoCo's physics step [s] (the sweep: 0.5 ms with the 1 ms contact lifts the foot after 16 steps; 0.125 ms
    changes the step time by 0.3 % at twice the cost)."""
    impedance: tuple[float, float, float] = (0.95, 0.99, 0.001)
    """MuJoCo's solimp (d0, d_width, width [m]): the constraint's impedance from d0 at no penetration to
    d_width at ``width``."""
    integrator: str = "implicitfast"
    """MuJoCo's integrator ('Euler', 'implicitfast', 'implicit' or 'RK4')."""

    def __post_init__(self) -> None:
        checks = {"time_constant": (1e-5, 1.0), "damping_ratio": (0.05, 100.0), "foot_radius": (1e-4, 0.1),
                  "timestep": (1e-6, 0.01)}
        for name, (lo, hi) in checks.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise ValueError(f"MujocoContact.{name} must be a number in [{lo:g}, {hi:g}], got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.mu is not None:
            if isinstance(self.mu, bool) or not isinstance(self.mu, (int, float)) or not 0 < self.mu <= 100:
                raise ValueError(f"MujocoContact.mu must be a friction coefficient in (0, 100] (or None: the "
                                 f"plant's), got {self.mu!r}")
            object.__setattr__(self, "mu", float(self.mu))
        if 2 * self.timestep > self.time_constant:
            raise ValueError(f"MujocoContact.timestep {self.timestep:g} s must be at most half the contact "
                             f"time_constant {self.time_constant:g} s (MuJoCo's own rule for a stable soft contact)")
        imp = tuple(self.impedance)
        if len(imp) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in imp) \
                or not (0 < imp[0] < 1 and 0 < imp[1] < 1 and imp[2] > 0):
            raise ValueError(f"MujocoContact.impedance must be (d0, d_width, width) with d0, d_width in (0, 1) and "
                             f"width > 0 [m], got {self.impedance!r}")
        object.__setattr__(self, "impedance", tuple(float(v) for v in imp))
        if self.integrator not in ("Euler", "implicitfast", "implicit", "RK4"):
            raise ValueError(f"MujocoContact.integrator must be one of Euler, implicitfast, implicit, RK4, got "
                             f"{self.integrator!r}")

    def friction(self, params: RabbitParams) -> float:
        """The friction coefficient of foot and floor: ``mu``, or the plant's."""
        return float(params.mu if self.mu is None else self.mu)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MujocoContact:
        """Build from a mapping, naming unknown keys."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ValueError(f"MujocoContact: unknown field(s) {', '.join(unknown)}; valid: {', '.join(names)}")
        return cls(**data)


def _f(v: float) -> str:
    return repr(float(v))


def mjcf(params: RabbitParams, actuator_lag: float = 0.0, contact: MujocoContact | None = None) -> str:
    """The MJCF (XML) of RABBIT with these parameters.

    Parameters
    ----------
    params : RabbitParams
        The robot (a plant's: ``PlantSpec.apply(gait.params)``): link masses, inertias about the COM
        (used as the link's inertia about the pitch axis; the other two axes, which planar motion never
        excites, get the same value), COM distances, lengths, joint damping [N m s/rad] (MuJoCo's joint
        ``damping``) and, with ``rotor_inertia_on``, the reflected rotor inertia n^2 I_rot (``armature``).
    actuator_lag : float
        Time constant [s] of the motors' first-order lag (MuJoCo's ``dyntype="filter"``; 0: a plain
        motor).
    contact : MujocoContact, optional
        Contact, foot and step settings (default: :class:`MujocoContact`).
    """
    c = contact or MujocoContact()
    p = params
    mu = c.friction(p)
    r = c.foot_radius
    arm = p.gear_ratio ** 2 * p.rotor_inertia if p.rotor_inertia_on else 0.0
    joint = f'damping="{_f(p.joint_damping)}" armature="{_f(arm)}" limited="false"'

    def inertial(mass: float, com: float, inertia: float) -> str:
        return (f'<inertial pos="0 0 {_f(com)}" mass="{_f(mass)}" '
                f'diaginertia="{_f(inertia)} {_f(inertia)} {_f(inertia)}"/>')

    def leg(name: str) -> str:
        return f"""
      <body name="femur_{name}" pos="0 0 0">
        <joint name="hip_{name}" type="hinge" axis="0 1 0" {joint}/>
        {inertial(p.m_femur, p.c_femur, p.I_femur)}
        <geom type="capsule" fromto="0 0 0 0 0 {_f(p.l_femur)}" size="0.02" contype="0" conaffinity="0"
              mass="0"/>
        <body name="tibia_{name}" pos="0 0 {_f(p.l_femur)}">
          <joint name="knee_{name}" type="hinge" axis="0 1 0" {joint}/>
          {inertial(p.m_tibia, p.c_tibia, p.I_tibia)}
          <geom type="capsule" fromto="0 0 0 0 0 {_f(p.l_tibia)}" size="0.015" contype="0" conaffinity="0"
                mass="0"/>
          <geom name="foot_{name}" type="sphere" pos="0 0 {_f(p.l_tibia)}" size="{_f(r)}" contype="1"
                conaffinity="0" condim="3" friction="{_f(mu)} 0 0" solref="{_f(c.time_constant)} {_f(c.damping_ratio)}"
                solimp="{' '.join(_f(v) for v in c.impedance)}" mass="0"/>
          <site name="foot_{name}" pos="0 0 {_f(p.l_tibia)}"/>
        </body>
      </body>"""

    if actuator_lag > 0:
        motor = (f'general dyntype="filter" dynprm="{_f(actuator_lag)}" gaintype="fixed" gainprm="1" '
                 'biastype="none"')
    else:
        motor = 'motor gear="1"'
    actuators = "\n    ".join(f'<{motor} name="{j}" joint="{j}" ctrllimited="false"/>' for j in ACTUATED)
    return f"""<mujoco model="rabbit">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="{_f(c.timestep)}" gravity="0 0 {_f(-p.g)}" integrator="{c.integrator}" cone="elliptic"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" pos="0 0 {_f(-r)}" contype="0" conaffinity="1" condim="3"
          friction="{_f(mu)} 0 0" solref="{_f(c.time_constant)} {_f(c.damping_ratio)}"
          solimp="{' '.join(_f(v) for v in c.impedance)}"/>
    <body name="torso" pos="0 0 0">
      <joint name="x" type="slide" axis="1 0 0" limited="false"/>
      <joint name="z" type="slide" axis="0 0 1" limited="false"/>
      <joint name="torso" type="hinge" axis="0 1 0" limited="false"/>
      {inertial(p.m_torso, p.c_torso, p.I_torso)}
      <geom type="capsule" fromto="0 0 0 0 0 {_f(p.l_torso)}" size="0.03" contype="0" conaffinity="0" mass="0"/>
      {leg("a")}
      {leg("b")}
    </body>
  </worldbody>
  <actuator>
    {actuators}
  </actuator>
</mujoco>
"""


def permutation(stance: int) -> np.ndarray:
    """Index map from the package's q (x, y, q1 .. q5) to MuJoCo's qpos: ``q = qpos[perm]``.

    ``stance`` 0: leg A is the stance leg (q1, q3 are A's hip and knee, q2, q4 B's); 1: leg B.
    """
    if stance == 0:
        return np.array([0, 1, 3, 5, 4, 6, 2])
    if stance == 1:
        return np.array([0, 1, 5, 3, 6, 4, 2])
    raise ValueError(f"stance must be 0 (leg A) or 1 (leg B), got {stance!r}")


def actuator_order(stance: int) -> np.ndarray:
    """MuJoCo's actuator index of each package input (stance hip, swing hip, stance knee, swing knee)."""
    return np.array([0, 2, 1, 3]) if stance == 0 else np.array([2, 0, 3, 1])


class MujocoPlant:
    """A MuJoCo model of RABBIT and its maps to and from the package's state.

    Parameters
    ----------
    params : RabbitParams
        The robot (a plant's parameters).
    actuator_lag : float
        Motor lag [s] (0: none).
    contact : MujocoContact, optional
        Contact, foot and physics-step settings.
    """

    def __init__(self, params: RabbitParams, actuator_lag: float = 0.0, contact: MujocoContact | None = None) -> None:
        if not (isinstance(actuator_lag, (int, float)) and math.isfinite(actuator_lag) and actuator_lag >= 0):
            raise ValueError(f"MujocoPlant: actuator_lag must be >= 0 [s], got {actuator_lag!r}")
        self.params = params
        self.actuator_lag = float(actuator_lag)
        self.contact = contact or MujocoContact()

    @cached_property
    def xml(self) -> str:
        """The model's MJCF."""
        return mjcf(self.params, self.actuator_lag, self.contact)

    @cached_property
    def model(self):
        """The compiled ``mujoco.MjModel``."""
        mujoco = import_mujoco()
        return mujoco.MjModel.from_xml_string(self.xml)

    def data(self):
        """A fresh ``mujoco.MjData`` of the model."""
        return import_mujoco().MjData(self.model)

    @cached_property
    def foot_sites(self) -> tuple[int, int]:
        """Site ids of leg A's and leg B's foot points."""
        mujoco = import_mujoco()
        return (mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "foot_a"),
                mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "foot_b"))

    @cached_property
    def foot_geoms(self) -> tuple[int, int]:
        """Geom ids of leg A's and leg B's feet."""
        mujoco = import_mujoco()
        return (mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "foot_a"),
                mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "foot_b"))

    def set_state(self, d, x: np.ndarray, stance: int, foot: tuple[float, float] = (0.0, 0.0)) -> None:
        """Put the package's state ``x`` (stance-foot frame; the stance foot at world ``foot`` (x, z), at
        rest) into ``d`` and run ``mj_forward``."""
        mujoco = import_mujoco()
        x = np.asarray(x, float)
        perm = permutation(stance)
        qpos = np.empty(7)
        qvel = np.empty(7)
        qpos[perm] = x[:7]
        qvel[perm] = x[7:]
        qpos[0] += foot[0]
        qpos[1] += foot[1]
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_forward(self.model, d)

    def foot(self, d, leg: int) -> tuple[np.ndarray, np.ndarray]:
        """World position (x, z) and velocity (x, z) of a foot point (``leg`` 0: A, 1: B) [m, m/s]."""
        mujoco = import_mujoco()
        site = self.foot_sites[leg]
        jac = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, d, jac, None, site)
        pos = d.site_xpos[site]
        vel = jac @ d.qvel
        return np.array([pos[0], pos[2]]), np.array([vel[0], vel[2]])

    def get_state(self, d, stance: int, foot: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The package's state (14, stance-foot frame: (x, y) the hip minus the stance foot point, their
        rates the hip's minus the foot's) of ``d`` with ``stance`` (0: A, 1: B) the stance leg (``foot``:
        the stance foot's :meth:`foot`, when the caller has it)."""
        perm = permutation(stance)
        q = np.asarray(d.qpos)[perm].copy()
        dq = np.asarray(d.qvel)[perm].copy()
        pos, vel = self.foot(d, stance) if foot is None else foot
        q[0] -= pos[0]
        q[1] -= pos[1]
        dq[0] -= vel[0]
        dq[1] -= vel[1]
        return np.concatenate([q, dq])

    def mass_matrix(self, d) -> np.ndarray:
        """MuJoCo's joint-space inertia (7 x 7, qpos order) at ``d``'s configuration."""
        mujoco = import_mujoco()
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, d, M)
        return M
