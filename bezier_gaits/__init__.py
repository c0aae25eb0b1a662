"""Bezier HZD gaits for RABBIT: Bezier math, gait files and the trajectory optimizer.

Only :mod:`bezier_gaits.bezier` is imported eagerly, because :mod:`rabbit_hzd`
(which sits *below* the optimizer in the layering) uses the Bezier math.  The
gait container and the optimizer are loaded on first attribute access, so
``import rabbit_hzd`` never imports the optimizer (no import cycle).
"""
from importlib import import_module as _import_module

from . import bezier

__all__ = ["bezier", "Gait", "load_gait", "available_gaits", "optimize_gait", "GaitSpec"]

_LAZY = {
    "Gait": "bezier_gaits.gait",
    "load_gait": "bezier_gaits.gait",
    "available_gaits": "bezier_gaits.gait",
    "optimize_gait": "bezier_gaits.optimizer",
    "GaitSpec": "bezier_gaits.optimizer",
}


def __getattr__(name):
    if name in _LAZY:
        return getattr(_import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'bezier_gaits' has no attribute {name!r}")
