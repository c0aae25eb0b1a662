"""RABBIT hybrid model, HZD outputs, IO controller and hybrid simulator.

Public entry points::

    from rabbit_hzd import RabbitParams, RabbitModel, simulate
    plant = RabbitModel(RabbitParams().scaled(1.5))
    result = simulate(plant, controller, x0, max_steps=20)

    from rabbit_hzd import ControllerSpec, WalkConfig, walk
    report = walk(gait, WalkConfig(scale=1.5, controller=ControllerSpec("oracle", torque_limit=105)))

Nothing is derived or compiled at import time: models build their compiled
functions on first use (and cache them on disk).
"""
from .stance_field import FailureLimits, StanceField, Status
from .controller import IOController, SingularDecouplingError
from .feedback import FeedbackLaw, HeldTorque, JointPD
from .model import ImpactResult, RabbitModel
from .params import RabbitParams
from .simulator import ControllerError, SimulationResult, Simulator, simulate
from .walking import (ClosedLoop, ControllerSpec, HeldCorrection, WalkConfig, WalkReport, build_closed_loop,
                      walk)

__all__ = [
    "RabbitParams", "RabbitModel", "ImpactResult", "simulate", "Simulator", "SimulationResult",
    "FailureLimits", "Status", "StanceField", "ClosedLoop", "ControllerSpec", "HeldCorrection",
    "build_closed_loop", "FeedbackLaw", "HeldTorque", "JointPD",
    "IOController", "SingularDecouplingError", "WalkConfig", "WalkReport", "walk", "ControllerError",
]
