"""The action of ``RabbitIO-v0`` and its box: an action in [-1, 1]^20 as the learned terms alpha (4 x 4) and beta (4).

``w = action * action_scale``; ``alpha = w[:16]`` (column-major) and ``beta = w[16:]`` (the paper's
``"alpha_beta"``), or the added torque ``du`` at the period start (``"alpha_du"``, beta = du - alpha v).  The
default box (:func:`correction_scales`) is 1.5 times the largest entries of the exact correction along the
gait.  Used by :mod:`rl.rabbit_env`; nothing here builds an environment.
"""
from __future__ import annotations

import numpy as np

from rabbit_hzd.controller import IOController, exact_correction
from rabbit_hzd.kinematics import NU

__all__ = ["ACTION_MAPS", "N_ACTIONS", "MIN_BOX_MISMATCH", "correction_from_action", "action_scale_vector",
           "box_reference_scale", "correction_scales"]

ACTION_MAPS = ("alpha_beta", "alpha_du")
"""How the last four action components are read: ``"alpha_beta"`` beta itself (the paper's),
``"alpha_du"`` the added torque du = alpha v + beta at the period start, beta = du - alpha v(x)."""

N_ACTIONS = NU * NU + NU
"""Action dimension: vec(alpha) (16, column-major) and beta (4)."""

MIN_BOX_MISMATCH = 0.5
"""The default action box is sized for a mismatch |s - 1| of at least this (s = 1.5, the paper's
smallest), so a plant without mismatch (the saturation experiments) still gets a usable box."""


def correction_from_action(action, action_scale, action_map: str = "alpha_beta",
                           v=None) -> tuple[np.ndarray, np.ndarray]:
    """The gain alpha (4 x 4) [N m s^2/rad] and beta (4) [N m] of an action (no clipping).

    ``w = action * action_scale``; ``alpha = w[:16]`` (column-major).  With ``"alpha_beta"``
    ``beta = w[16:]``; with ``"alpha_du"`` ``w[16:]`` is the added torque ``du`` at the state
    whose virtual input is ``v`` [rad/s^2], and ``beta = du - alpha v``.  Either way the
    applied correction is ``alpha v + beta`` of the paper, a function of the state.
    """
    w = np.asarray(action, float) * np.asarray(action_scale, float)
    gain = w[:NU * NU].reshape(NU, NU, order="F")
    tail = w[NU * NU:NU * NU + NU].copy()
    if action_map == "alpha_beta":
        return gain, tail
    if action_map == "alpha_du":
        if v is None:
            raise ValueError("action_map 'alpha_du' needs the virtual input v at the state")
        return gain, tail - gain @ np.asarray(v, float)
    raise ValueError(f"action_map must be one of {ACTION_MAPS}, got {action_map!r}")


def action_scale_vector(value) -> np.ndarray | None:
    """``value`` as the 20 positive finite half-widths of the action box, or None if it is not."""
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    if arr.shape != (N_ACTIONS,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        return None
    return arr


def box_reference_scale(scale: float) -> float:
    """The plant scale whose exact correction sizes the default action box for ``scale``.

    ``scale`` itself, unless the mismatch is smaller than :data:`MIN_BOX_MISMATCH`:
    then ``1 +- MIN_BOX_MISMATCH`` (the exact correction is linear in s - 1).
    """
    d = scale - 1.0
    return 1.0 + (d if abs(d) >= MIN_BOX_MISMATCH else MIN_BOX_MISMATCH * (1.0 if d >= 0 else -1.0))


def correction_scales(controller: IOController, reference_scale: float,
                      margin: float = 1.5, beta_floor: float = 5.0, exact=None) -> np.ndarray:
    """Half-widths of the action box from the exact correction along the gait.

    Over the gait's collocation nodes (and midpoints), the largest ``|alpha*_ij|``
    and ``|beta*_i|`` of :func:`exact_correction` at ``reference_scale``, times
    ``margin``; beta's at least ``beta_floor`` [N m].  With the default margin the
    exact correction of ``reference_scale`` needs at most 2/3 of the box. ``exact`` (a callable
    x -> (alpha*, beta*)) replaces the uniform scale's correction (a plant of
    :class:`rabbit_hzd.plant.PlantSpec`).

    Returns
    -------
    ndarray (20)
        [vec(alpha) column-major (16) [N m s^2/rad], beta (4) [N m]].
    """
    gait = controller.gait
    states: list[np.ndarray] = [gait.nodes_x] + ([gait.mid_x] if gait.mid_x is not None else [])
    amax = np.zeros((NU, NU))
    bmax = np.zeros(NU)
    for x in np.concatenate(states):
        al, be = exact_correction(controller, x, reference_scale) if exact is None else exact(x)
        amax = np.maximum(amax, np.abs(al))
        bmax = np.maximum(bmax, np.abs(be))
    return np.concatenate([margin * amax.ravel(order="F"), np.maximum(margin * bmax, beta_floor)])
