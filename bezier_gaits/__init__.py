"""Bezier HZD gaits for RABBIT: the trajectory optimizer, the independent gait check and the CLI.

The Bezier math, the :class:`Gait` type with its file format and the shipped gait
library live in :mod:`rabbit_hzd` (:mod:`rabbit_hzd.bezier`, :mod:`rabbit_hzd.gait`),
below the controller that consumes them; this package re-exports the names a gait user
needs (``from bezier_gaits import load_gait, Gait, bezier``).  Layers run one way:
:mod:`bezier_gaits` imports :mod:`rabbit_hzd`, never the reverse.  The
optimizer (CasADi + IPOPT) is loaded on first attribute access.
"""
from importlib import import_module as _import_module

from rabbit_hzd import bezier
from rabbit_hzd.gait import Gait, GaitFileError, available_gaits, load_gait

__all__ = ["bezier", "Gait", "GaitFileError", "load_gait", "available_gaits", "optimize_gait", "GaitSpec",
           "check_gait", "optimize_family_gait", "FamilyDesign", "plant_gait"]

_LAZY = {
    "optimize_gait": "bezier_gaits.optimizer",
    "GaitSpec": "bezier_gaits.optimizer",
    "check_gait": "bezier_gaits.check",
    "optimize_family_gait": "bezier_gaits.family",
    "FamilyDesign": "bezier_gaits.family",
    "plant_gait": "bezier_gaits.plant_gait",
}


def __getattr__(name):
    if name in _LAZY:
        return getattr(_import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'bezier_gaits' has no attribute {name!r}")
