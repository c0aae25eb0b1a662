"""RABBIT hybrid model, HZD outputs, IO controller and hybrid simulator.

Public entry points::

    from rabbit_hzd import RabbitParams, RabbitModel, simulate
    plant = RabbitModel(RabbitParams().scaled(1.5))
    result = simulate(plant, controller, x0, max_steps=20)

    from rabbit_hzd import WalkConfig, parse, walk
    report = walk(gait, WalkConfig(scale=1.5, controller=parse("oracle@limit=105")))

Nothing is derived or compiled at import time: models build their compiled
functions on first use (and cache them on disk).
"""
from .controller import IOController, SingularDecouplingError
from .controllers import Controller, HeldCorrection, named_controller, parse
from .feedback import FeedbackLaw, HeldTorque, JointPD
from .model import ImpactResult, RabbitModel
from .params import RabbitParams
from .simulator import ControllerError, SimulationResult, Simulator, simulate
from .stance_field import FailureLimits, StanceField, Status
from .walking import ClosedLoop, WalkConfig, WalkReport, build_closed_loop, walk

__all__ = [
    "RabbitParams", "RabbitModel", "ImpactResult", "simulate", "Simulator", "SimulationResult",
    "FailureLimits", "Status", "StanceField", "ClosedLoop", "Controller", "parse", "named_controller", "HeldCorrection",
    "build_closed_loop", "FeedbackLaw", "HeldTorque", "JointPD",
    "IOController", "SingularDecouplingError", "WalkConfig", "WalkReport", "walk", "ControllerError",
]


def __getattr__(name: str):
    """``rabbit_hzd.ControllerSpec``, deprecated for one release (compose a :class:`Controller`)."""
    if name == "ControllerSpec":
        from . import walking

        return walking.ControllerSpec
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
