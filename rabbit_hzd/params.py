"""Physical parameters of RABBIT (the model card's nominal values) and scaled plants."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["RabbitParams", "BODY_FIELDS", "N_BODY"]

BODY_FIELDS = (
    "m_torso", "m_femur", "m_tibia",
    "mc_torso", "mc_femur", "mc_tibia",
    "J_torso", "J_femur", "J_tibia",
    "l_torso", "l_femur", "l_tibia",
    "g", "joint_damping", "rotor_reflected",
)
"""The body vector: the run-time parameters of every compiled function (:meth:`RabbitParams.body_vector`).

Per link type (torso, femur, tibia): the mass m [kg], its first moment about the link's proximal
joint m c [kg m] and its inertia about that joint J = I + m c^2 [kg m^2] (the dynamics are linear
in these); then the lengths l [m], gravity g [m/s^2], the joint damping b [N m s/rad] and the
reflected rotor inertia gear_ratio^2 rotor_inertia [kg m^2] (0 when ``rotor_inertia_on`` is off)."""

N_BODY = len(BODY_FIELDS)
"""Length of the body vector."""


@dataclass(frozen=True)
class RabbitParams:
    """Masses, geometry and inertias of the five-link planar biped RABBIT.

    Values follow ``shared/rabbit-model-card.md`` (FROST's RABBIT URDF, after
    Westervelt et al. 2007 and Chevallereau et al. 2003).  SI units throughout.
    All angles of the model are measured clockwise; see :mod:`rabbit_hzd.kinematics`.
    """

    m_torso: float = 12.0
    """Torso mass [kg]."""
    m_femur: float = 6.8
    """Mass of each femur [kg]."""
    m_tibia: float = 3.2
    """Mass of each tibia [kg]."""
    l_torso: float = 0.625
    """Torso length, hip to head [m] (geometry only; the dynamics use the COM offset)."""
    l_femur: float = 0.4
    """Femur length, hip to knee [m]."""
    l_tibia: float = 0.4
    """Tibia length, knee to (point) foot [m]."""
    I_torso: float = 1.33
    """Torso inertia about its COM [kg m^2]."""
    I_femur: float = 0.47
    """Femur inertia about its COM [kg m^2]."""
    I_tibia: float = 0.20
    """Tibia inertia about its COM [kg m^2]."""
    c_torso: float = 0.24
    """Torso COM distance from the hip along the torso [m]."""
    c_femur: float = 0.11
    """Femur COM distance from the hip along the femur [m]."""
    c_tibia: float = 0.24
    """Tibia COM distance from the knee along the tibia [m]."""
    g: float = 9.81
    """Gravitational acceleration along -y [m/s^2]."""
    gear_ratio: float = 50.0
    """Actuator gear ratio (used only when ``rotor_inertia_on`` is true)."""
    rotor_inertia: float = 3.32e-4
    """Rotor inertia of each actuator [kg m^2] (reflected as ``gear_ratio**2 * rotor_inertia``)."""
    rotor_inertia_on: bool = False
    """Add the reflected rotor inertia to the diagonal of D on q1..q4 (off by default)."""
    mu: float = 0.6
    """Ground Coulomb friction coefficient for contact-force feasibility checks."""
    joint_damping: float = 0.0
    """Viscous friction at the four actuated joints, torque -b dq_i on q1..q4 [N m s/rad] (0: none)."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "rotor_inertia_on":
                if isinstance(v, np.bool_):
                    v = bool(v)
                    object.__setattr__(self, f.name, v)
                if not isinstance(v, bool):
                    raise ValueError(f"RabbitParams.rotor_inertia_on must be a bool, got {v!r}")
                continue
            if isinstance(v, (np.floating, np.integer)):  # numpy scalars are numbers too
                v = float(v)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float)):
                raise ValueError(f"RabbitParams.{f.name} must be a real number, got {v!r}")
            if not math.isfinite(v):
                raise ValueError(f"RabbitParams.{f.name} must be finite, got {v!r}")
            if f.name.startswith("c_"):
                if v < 0:
                    raise ValueError(f"RabbitParams.{f.name} (COM offset) must be >= 0, got {v!r}")
            elif f.name in ("rotor_inertia", "joint_damping"):
                if v < 0:
                    raise ValueError(f"RabbitParams.{f.name} must be >= 0, got {v!r}")
            elif v <= 0:
                raise ValueError(f"RabbitParams.{f.name} must be positive, got {v!r}")
            object.__setattr__(self, f.name, float(v))

    # ------------------------------------------------------------------
    def scaled(self, scale: float) -> RabbitParams:
        """Return the model-plant-mismatch plant: every link mass and inertia times ``scale``.

        Parameters
        ----------
        scale : float
            Positive multiplier (the paper uses 1.5 and 3).  Lengths and COM
            positions are kept, as are the rotor model and the joint damping.

        Returns
        -------
        RabbitParams
        """
        if isinstance(scale, (np.floating, np.integer)):
            scale = float(scale)
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale):
            raise ValueError(f"scale must be a finite positive number, got {scale!r}")
        if scale <= 0:
            raise ValueError(f"scale must be positive (e.g. 1.5 or 3), got {scale!r}")
        s = float(scale)
        return dataclasses.replace(
            self,
            m_torso=self.m_torso * s, m_femur=self.m_femur * s, m_tibia=self.m_tibia * s,
            I_torso=self.I_torso * s, I_femur=self.I_femur * s, I_tibia=self.I_tibia * s,
        )

    @property
    def total_mass(self) -> float:
        """Total mass of the robot [kg]."""
        return self.m_torso + 2.0 * (self.m_femur + self.m_tibia)

    @property
    def link_masses(self) -> tuple[float, float, float, float, float]:
        """Link masses [kg] in :data:`rabbit_hzd.kinematics.LINKS` order (torso, stance femur,
        stance tibia, swing femur, swing tibia)."""
        return (self.m_torso, self.m_femur, self.m_tibia, self.m_femur, self.m_tibia)

    @property
    def link_inertias(self) -> tuple[float, float, float, float, float]:
        """Link inertias about their centres of mass [kg m^2], in the order of :attr:`link_masses`."""
        return (self.I_torso, self.I_femur, self.I_tibia, self.I_femur, self.I_tibia)

    @property
    def leg_length(self) -> float:
        """Length of a straight leg, hip to foot [m]."""
        return self.l_femur + self.l_tibia

    def body_vector(self) -> np.ndarray:
        """The run-time parameter vector of the compiled model (:data:`BODY_FIELDS` order).

        A plant is data, not code: every compiled function of the package (dynamics, impact
        map, closed-loop field, controller terms) takes this vector as an input, so one compiled
        library serves every set of parameters (pinocchio's ``Model``, python-control's
        ``params``).  The inertial entries are the barycentric ones, (m, m c, I + m c^2) per link
        type, in which the Lagrangian is linear.
        """
        mc = (self.m_torso * self.c_torso, self.m_femur * self.c_femur, self.m_tibia * self.c_tibia)
        J = (self.I_torso + self.m_torso * self.c_torso ** 2,
             self.I_femur + self.m_femur * self.c_femur ** 2,
             self.I_tibia + self.m_tibia * self.c_tibia ** 2)
        rotor = self.gear_ratio ** 2 * self.rotor_inertia if self.rotor_inertia_on else 0.0
        return np.array([self.m_torso, self.m_femur, self.m_tibia, *mc, *J,
                         self.l_torso, self.l_femur, self.l_tibia, self.g, self.joint_damping, rotor])

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (JSON-serializable), the inverse of :meth:`from_dict`."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RabbitParams:
        """Build from a mapping, rejecting unknown keys with a message naming them."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown RabbitParams field(s) {unknown}; valid fields: {sorted(names)}")
        return cls(**dict(data))

    def digest(self) -> str:
        """Stable short hash of the values (keys the compiled-function cache)."""
        blob = json.dumps(self.to_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]
