"""The observation of ``RabbitIO-v0``: the 14 states in the stance-foot frame, and an observing base's estimate.

With an observing base (``base="adaptive-inertial-obs"``) :data:`rabbit_hzd.adaptive.N_FEATURES` more entries
follow the state: the base's estimate as of the sample before
(:meth:`rabbit_hzd.adaptive.AdaptiveMassScale.features`).  The slices of the compiled loop's observation vector
that the environment reports are here too.
"""
from __future__ import annotations

import numpy as np

from rabbit_hzd.controllers import ControllerDefinitionError, estimator_of_base
from rabbit_hzd.stance_field import OBS_LAYOUT

__all__ = ["observed_features", "observation", "SLICES"]

SLICES = {k: OBS_LAYOUT[k] for k in ("y", "dy", "v", "ydd", "u", "loss", "loss_integral", "friction_use_max",
                                      "normal_force_min")}
"""Where the period's outputs, virtual input, output acceleration, torque, loss and contact margins sit in the
loop's observation vector (:data:`rabbit_hzd.stance_field.OBS_LAYOUT`)."""


def observed_features(base: str) -> int:
    """How many entries of the base's estimate follow the 14 states in the observation (0 or
    :data:`rabbit_hzd.adaptive.N_FEATURES`)."""
    from rabbit_hzd.adaptive import N_FEATURES

    try:
        est = estimator_of_base(base, 0.01)
    except ControllerDefinitionError as exc:
        raise ValueError(str(exc)) from None
    return N_FEATURES if est is not None and est.observe else 0


def observation(estimator, x: np.ndarray) -> np.ndarray:
    """The observation of state ``x``: ``x`` itself, and the estimate of an observing base's ``estimator``."""
    if estimator is None or not estimator.settings.observe:
        return x
    return np.concatenate([x, estimator.features()])
