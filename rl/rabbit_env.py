"""``RabbitIO-v0``: learning the correction of RABBIT's input-output linearizing controller.

The environment of Castañeda et al. (L4DC 2020), sections 3 and 4.3: the agent
observes RABBIT's state and chooses the learned terms of

.. math::

    u = \\underbrace{(L_gL_f y)^{-1}(-L_f^2 y + v)}_{u_{IO}\\text{ (nominal model)}}
        + \\alpha(x)\\, v + \\beta(x), \\qquad v = \\psi_a(y, \\epsilon\\dot y)/\\epsilon^2,

held over one agent period, on a plant whose masses and inertias are scaled
(model-plant mismatch) and whose torques may saturate.  The simulation goes
through :meth:`rabbit_hzd.Simulator.start` (compiled stance integration, impact
map, failure checks); one agent period is one call into C.
"""
from __future__ import annotations

import dataclasses

import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rabbit_hzd import IOController, RabbitModel
from rabbit_hzd.controller import exact_correction, exact_correction_of_plant  # noqa: F401 (re-exported)
from rabbit_hzd.stance_field import OBS_LAYOUT
from rabbit_hzd.gait import Gait, load_gait
from rabbit_hzd.controller import check_psi_parameters
from rabbit_hzd.controllers import BASE_NAMES, CORRECTABLE_LAWS, estimator_of_base
from rabbit_hzd.kinematics import NU, NX
from rabbit_hzd.model import check_vector
from rabbit_hzd.simulator import torque_limit_vector
from rabbit_hzd.states import parse_sigma, perturb_post_impact, project_to_stance

from .env_config import DEFAULT_AGENT_PERIOD, EnvConfig  # noqa: F401 (re-exported)

__all__ = ["RabbitIOEnv", "EnvConfig", "EPISODES", "DEFAULT_AGENT_PERIOD", "correction_scales",
           "box_reference_scale", "exact_correction", "exact_correction_of_plant", "N_ACTIONS", "MIN_BOX_MISMATCH",
           "LOSS_TRANSFORMS", "ACTION_MAPS", "correction_from_action", "MIN_AGENT_PERIOD", "MIN_DT",
           "action_scale_vector", "FAMILY_REFERENCE_PLANTS", "period_rewards", "LAWS", "BASES", "observed_features",
           "base_settings"]

ACTION_MAPS = ("alpha_beta", "alpha_du")
"""How the last four action components are read: ``"alpha_beta"`` beta itself (the paper's),
``"alpha_du"`` the added torque du = alpha v + beta at the period start, beta = du - alpha v(x)."""

LOSS_TRANSFORMS = ("clip", "log", "sqrt")
"""How the period loss enters the reward: ``"clip"`` -min(l/c, l_max) (linear), ``"log"``
-log10(min(l/c, l_max) + l_floor) (every factor of ten toward zero loss is worth the same),
``"sqrt"`` -sqrt(min(l/c, l_max)) (the RMS tracking defect: a cone in the added torque, whose
slope does not vanish at the optimum as the loss's own does)."""

EPISODES = ("step", "walk")
"""Episode kinds: one walking step (the paper's), or a walk of ``max_steps`` steps."""

LAWS = CORRECTABLE_LAWS
"""The controllers a correction enhances (``law``; :data:`rabbit_hzd.controllers.CORRECTABLE_LAWS`): the IO
controller (the paper's), or the CLF-QP reading the correction as its model (without, or with its contact rows)."""

BASES = tuple(BASE_NAMES)
"""The controllers an action can correct (``EnvConfig.base``; :data:`rabbit_hzd.controllers.BASE_NAMES`)."""


def base_settings(base: str, period: float):
    """The estimator of a base of :data:`BASES` sampled every ``period`` [s], None for ``"io"``
    (:func:`rabbit_hzd.controllers.estimator_of_base`, where the bases are defined)."""
    try:
        return estimator_of_base(base, period)
    except ValueError:
        raise ValueError(f"base must be one of {BASES}, got {base!r}") from None


def observed_features(base: str) -> int:
    """How many entries of the base's estimate follow the 14 states in the observation (0 or
    :data:`rabbit_hzd.adaptive.N_FEATURES`)."""
    if base not in BASES:
        raise ValueError(f"base must be one of {BASES}, got {base!r}")
    from rabbit_hzd.adaptive import N_FEATURES

    est = estimator_of_base(base, 0.01)
    return N_FEATURES if est is not None and est.observe else 0


MIN_AGENT_PERIOD = 1e-4
"""Shortest agent period accepted [s] (shorter ones make an episode millions of calls)."""

MIN_DT = 1e-6
"""Shortest RK4 step accepted [s]."""

N_ACTIONS = NU * NU + NU
"""Action dimension: vec(alpha) (16, column-major) and beta (4)."""

FAMILY_REFERENCE_PLANTS = 8
"""With ``plant_family``: the first plants of its stream that size the action box (the largest
half-widths over them) and the loss scale (the median of their uncorrected losses)."""

MIN_BOX_MISMATCH = 0.5
"""The default action box is sized for a mismatch |s - 1| of at least this (s = 1.5, the paper's
smallest), so a plant without mismatch (the saturation experiments) still gets a usable box."""

_Y, _DY, _V, _YDD, _U = (OBS_LAYOUT[k] for k in ("y", "dy", "v", "ydd", "u"))
_LOSS, _LOSS_INT = OBS_LAYOUT["loss"], OBS_LAYOUT["loss_integral"]
_FUSE, _FY = OBS_LAYOUT["friction_use_max"], OBS_LAYOUT["normal_force_min"]


def period_rewards(env, loss: np.ndarray, fell: np.ndarray, friction_use: np.ndarray, normal_force: np.ndarray,
                   penalty: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """The rewards of agent periods, arrays over a vector environment's sub-environments: the
    vector form of :class:`RabbitIOEnv`'s Reward (its ``_conclude``: the same operations in the same
    order, tested equal bit for bit), with the reward settings of ``env`` (``loss_scale``,
    ``loss_clip``, ``loss_transform``, ``loss_floor``, ``alive_bonus``, ``fall_penalty``,
    ``contact_weight``, ``contact_margin``), the period losses [rad^2/s^4 or N^2 m^2], falls, the
    contact margins, the action penalties and F_0 [N]."""
    with np.errstate(invalid="ignore", over="ignore"):
        ell = np.where(np.isfinite(loss), np.minimum(loss / env.loss_scale, env.loss_clip), env.loss_clip)
        if env.loss_transform == "log":
            reward = -np.log10(ell + env.loss_floor)
        elif env.loss_transform == "sqrt":
            reward = -np.sqrt(ell)
        else:
            reward = -ell
        reward = reward + (np.where(fell, -env.fall_penalty, env.alive_bonus) - penalty)
        if env.contact_weight:
            m = env.contact_margin
            df = np.maximum(friction_use - m, 0.0) / (1.0 - m)
            dn = np.maximum(f0 - normal_force, 0.0) / f0
            pf, pn = np.minimum(df * df, 4.0), np.minimum(dn * dn, 4.0)
            both = pf + pn
            reward = np.where(np.isfinite(both), reward - env.contact_weight * both, reward)
    return reward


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
    states = [gait.nodes_x] + ([gait.mid_x] if getattr(gait, "mid_x", None) is not None else [])
    amax = np.zeros((NU, NU))
    bmax = np.zeros(NU)
    for x in np.concatenate(states):
        al, be = exact_correction(controller, x, reference_scale) if exact is None else exact(x)
        amax = np.maximum(amax, np.abs(al))
        bmax = np.maximum(bmax, np.abs(be))
    return np.concatenate([margin * amax.ravel(order="F"), np.maximum(margin * bmax, beta_floor)])


def _resolve_gait(gait: Any):
    if isinstance(gait, Gait):
        return gait
    if isinstance(gait, (str, os.PathLike)):
        try:
            return load_gait(gait)
        except (OSError, ValueError) as exc:
            raise ValueError(f"gait: {exc}") from None
    raise ValueError(f"gait must be a shipped gait name, a path to a gait file or a Gait, "
                     f"got {type(gait).__name__}")


def _positive(name: str, value: Any, allow_zero: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if ok:
        value = float(value)
        ok = np.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        kind = "a non-negative" if allow_zero else "a positive"
        raise ValueError(f"{name} must be {kind} finite number, got {value!r}")
    return value


class RabbitIOEnv(gym.Env):
    """RABBIT walking under the RL-enhanced IO controller ``u = u_IO + alpha(x) v + beta(x)``.

    ``gymnasium.make("RabbitIO-v0", **kwargs)`` (registered on ``import rl``;
    ``"rl:RabbitIO-v0"`` works without importing it first).

    **Action space** -- ``Box(-1, 1, (20,), float32)``, mapped linearly (zero
    action = the original IO controller) to the learned terms, held for one
    agent period (actions outside the box are clipped):

    =====  ==================================  ======================
    index  meaning                             unit (after scaling)
    =====  ==================================  ======================
    0-15   vec(alpha), column-major 4 x 4      N m s^2/rad
    16-19  beta (hip st., hip sw., knee st.,   N m
           knee sw.)
    =====  ==================================  ======================

    ``alpha = a[:16] * action_scale[:16]`` (reshaped column-major), ``beta =
    a[16:] * action_scale[16:]`` (``action_map="alpha_beta"``, the paper's).  With
    ``action_map="alpha_du"`` the last four components are instead the torque the learned
    term adds at the period start, ``du = a[16:] * action_scale[16:]``, and ``beta = du -
    alpha v(x)`` (:func:`correction_from_action`): the same controller, but the loss, which
    sees alpha and beta only through du, then depends on four action components, not on a
    16-dimensional mixture of all twenty.  The default ``action_scale`` is 1.5 times the
    largest entries of the exact correction for this plant along the gait
    (:func:`correction_scales`; for a mismatch below 0.5 that of scale 1.5,
    :func:`box_reference_scale`), so the exact correction needs at most 2/3 of
    the box and the box's corners are still near it: a learner that pushes
    actions to the bounds (as DDPG's critic extrapolation does early on) stays
    within 1.5 times the right correction; ``box_fraction`` in (0, 1] shrinks that
    default box (a smaller residual, for a base that holds most of the correction
    already).  Pass the 20 numbers of a trained
    policy's card to keep its map on another gait.  Use
    :meth:`action_to_correction` / :meth:`correction_to_action`.

    **Observation space** -- ``Box(-inf, inf, (14,), float64)``: the state in
    the stance-foot frame (model card order).

    =====  ===================================================  ======
    index  meaning                                              unit
    =====  ===================================================  ======
    0      hip x, relative to the stance foot                   m
    1      hip y, relative to the stance foot                   m
    2, 3   q1, q2: stance / swing femur relative to the torso   rad
    4, 5   q3, q4: stance / swing knee                          rad
    6      q5: absolute torso angle (clockwise from up)         rad
    7-13   the rates of 0-6                                     m/s, rad/s
    =====  ===================================================  ======

    With an observing base (``base="adaptive-inertial-obs"``) four more entries follow, the base's estimate as
    of the sample before (:meth:`rabbit_hzd.adaptive.AdaptiveMassScale.features`): 14 log s_hat, 15 b_hat / 2
    N m s/rad, 16 lag / 10 ms, 17 the estimate's age (min(updates, 10) / 10).

    After an impact the legs are relabelled and the observation is the
    post-impact state of the new stance leg.  After a numerical failure
    (non-finite state) it is the last finite state.

    **Reward** -- per agent period of length T, with the period loss
    :math:`\\ell = \\frac{1}{c\\,T}\\int_t^{t+T} \\|v - \\ddot y\\|^2\\,d\\tau`,

    .. math::

        r = -\\phi(\\ell) + R_e - w_c (p_f + p_n) - w_a \\|a_{0:16}\\|^2 - w_b \\|a_{16:20}\\|^2 - w_u \\|du / b_\\beta\\|^2,

    with :math:`\\phi(\\ell) = \\min(\\ell, \\ell_{max})` (``loss_transform="clip"``, the
    default), :math:`\\log_{10}(\\min(\\ell, \\ell_{max}) + \\ell_{floor})` (``"log"``) or
    :math:`\\sqrt{\\min(\\ell, \\ell_{max})}` (``"sqrt"``), and
    :math:`w_a` = ``action_penalty`` on the 16 alpha components of the action (a prior toward
    the smallest alpha on the part of the action the loss does not see) and :math:`w_b` =
    ``beta_penalty`` on its last 4 components, beta (du under ``action_map="alpha_du"``): a prior
    toward the base controller, since along the orbit v is about 0 and beta is the torque the
    correction adds (issue 27's residuals inside an adaptive base); and :math:`w_u` = ``du_penalty`` on the
    torque the correction adds at the period start, :math:`\\|(\\alpha v(x) + \\beta) / b_\\beta\\|^2` with
    :math:`b_\\beta` beta's box (where v is not near 0, as on a lagging plant, alpha v adds torque too).

    the paper's loss ``||v - W_theta||^2`` with ``ydd`` the *plant's* output
    acceleration under the applied torque, computed exactly from the plant's
    constrained dynamics in the compiled vector field (the limit of the
    paper's finite difference), integrated by the trapezoid rule on the RK4
    steps.  ``c = loss_scale`` (default: the mean loss of the uncorrected
    controller over its first step from x+ on this plant, at least 1
    rad^2/s^4, so the original controller scores about -1 per period),
    ``l_max = loss_clip``, ``l_floor = loss_floor``.  ``R_e = alive_bonus`` while walking and
    ``-fall_penalty`` on the period that ends in a fall.
    The contact terms (off by default, ``contact_weight`` = w_c = 0: the paper's
    reward) penalize a stance force near the end of its feasible set over the
    period: with the largest use of the friction cone ``f = max |F_x|/(mu F_y)`` and
    the smallest normal force ``F_y``, ``p_f = min(((f - m)/(1 - m))_+^2, 4)``
    (``m = contact_margin``) and ``p_n = min(((F_0 - F_y)/F_0)_+^2, 4)`` with ``F_0 =
    0.2 m g`` (a fifth of the robot's weight).

    **Exploration in v** (``v_noise`` = sigma_v > 0, off by default) -- each period a
    Gaussian ``w_v ~ N(0, sigma_v^2 I)`` [rad/s^2] is added to the virtual input,
    ``v = psi_a/eps^2 + w_v``, in u_IO, in alpha v and in the loss
    (:class:`~rabbit_hzd.controller.IOController` ``v_offset``).  At a state the loss sees
    alpha and beta only through ``alpha v + beta``, and with v a function of the state a
    16-dimensional set of actions scores the same; with random ``w_v`` the expected loss
    gains ``sigma_v^2 ||I - L_gL_f y_p ((L_gL_f y_m)^-1 + alpha)||_F^2``, zero only at the
    exact alpha, so the loss identifies alpha as well (as in Westenbroek et al.'s training on
    random virtual inputs).

    **Start state** -- the gait's post-impact state x+ with Gaussian noise
    (``init_noise``: std of the joint angles [rad] and joint rates [rad/s]),
    projected back onto the post-impact surface (stance foot pinned and at
    rest, swing foot on the ground and lifting;
    :func:`rabbit_hzd.states.perturb_post_impact`).  ``reset(options={"x0":
    x})`` starts from a given state instead (projected onto the stance
    constraint).

    **Episode end** -- ``terminated`` on a fall: any failure of the simulator
    (hip too low, torso limit, stance foot pulling or slipping, swing-foot
    scuff, inadmissible impact, no impact within ``step_timeout``, numerical
    failure); the fall is named in ``info["stop_reason"]``.  ``truncated``
    when the episode's budget is reached while the robot still walks: in
    ``"step"`` episodes (the paper's) at the first impact, in ``"walk"``
    episodes at the ``max_steps``-th impact.  A truncated episode ends on a
    walking robot, so a learner must bootstrap from the final observation.

    **info** -- ``y``, ``dy``, ``v``, ``ydd``, ``u`` (applied torque, after
    saturation) at the end of the period (before an impact map), ``loss`` (the
    period-mean ``||v - ydd||^2`` [rad^2/s^4]), ``friction_use`` and ``normal_force``
    (largest cone use and smallest normal force [N] over the period), ``stop_reason`` ('running',
    'impact' or the fall), ``steps`` (completed steps), ``t`` [s], ``plant`` (the episode's plant,
    :meth:`rabbit_hzd.plant.PlantSpec.text`, '' for the model). ``reset(options={"plant": spec})``
    runs that episode on a given plant (the next reset returns to the configured plant or family).

    **Arguments** -- all keyword, the fields of :class:`EnvConfig` (each documented there, once;
    names are a stable interface): ``gymnasium.make("RabbitIO-v0", **fields)``, or
    ``RabbitIOEnv(config=EnvConfig(...))``.  The plant, controller and simulator of an
    environment are :func:`rabbit_hzd.walking.build_closed_loop`'s (``env.loop``).
    """

    metadata = {"render_modes": []}

    def __init__(self, config: "EnvConfig | None" = None, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode: RabbitIO-v0 does not render, got {render_mode!r}")
        if config is None:
            config = EnvConfig.of(kwargs)
        elif kwargs:
            raise ValueError("RabbitIO-v0: give an EnvConfig or keyword arguments, not both")
        elif not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
        self.config = config
        """The environment's arguments (:class:`EnvConfig`), validated."""
        c = config
        gait, scale, plant, plant_family, plant_seed = c.gait, c.scale, c.plant, c.plant_family, c.plant_seed
        torque_limit, epsilon, a, agent_period, episode = c.torque_limit, c.epsilon, c.a, c.agent_period, c.episode
        max_steps, init_noise, torque_noise, dt, step_timeout = (c.max_steps, c.init_noise, c.torque_noise, c.dt,
                                                                 c.step_timeout)
        action_scale, loss_scale, loss_clip, alive_bonus = c.action_scale, c.loss_scale, c.loss_clip, c.alive_bonus
        fall_penalty, contact_weight, contact_margin = c.fall_penalty, c.contact_weight, c.contact_margin
        loss_transform, loss_floor, action_penalty = c.loss_transform, c.loss_floor, c.action_penalty
        beta_penalty, du_penalty = c.beta_penalty, c.du_penalty
        self.box_fraction = box_fraction = _positive("box_fraction", c.box_fraction)
        if box_fraction > 1.0:
            raise ValueError(f"box_fraction must be in (0, 1] (the default box is sized for the exact correction; "
                             f"give action_scale for a larger one), got {c.box_fraction!r}")
        v_noise, action_map, loss_metric, check = c.v_noise, c.action_map, c.loss_metric, c.check
        if c.law not in LAWS:
            raise ValueError(f"law must be one of {LAWS}, got {c.law!r}")
        self.law = c.law
        if self.law != "io" and (v_noise or c.torque_noise or action_map != "alpha_beta"):
            raise ValueError(f"law {self.law!r} (the correction read as the CLF-QP's model) takes the paper's "
                             "action map, no v_noise (the QP's virtual input is not psi_a's) and no torque_noise "
                             "(it would perturb the QP's model, not the torque)")
        if c.base not in BASES:
            raise ValueError(f"base must be one of {BASES}, got {c.base!r}")
        self.base = c.base
        if self.base != "io" and (self.law != "io" or v_noise or c.torque_noise or action_map != "alpha_beta"):
            raise ValueError(f"base {self.base!r} (the correction scaled by the adaptive controller's mass scale) takes "
                             "law 'io', the paper's action map, no v_noise and no torque_noise")
        self.gait = _resolve_gait(gait)
        if check:
            from rabbit_hzd.walking import gait_consistency

            failed = gait_consistency(self.gait)
            if failed:
                raise ValueError(f"gait {self.gait.name!r} fails its consistency checks: "
                                 + "; ".join(failed) + " (check=False to use it anyway)")
        from rabbit_hzd.plant import parse_plant, parse_plant_family

        self.scale = _positive("scale", scale)
        self.plant_family = None
        if plant_family is None and plant_seed != 0:
            raise ValueError(f"plant_seed = {plant_seed!r} seeds a plant_family's stream: give plant_family too")
        if plant_family is not None:
            if plant is not None or self.scale != 1.0:
                raise ValueError("plant_family draws each episode's plant (its scale too): give plant_family, "
                                 "or plant / scale, not both")
            try:
                self.plant_family = parse_plant_family(plant_family)
                self._plants = self.plant_family.stream(plant_seed)
            except ValueError as exc:
                raise ValueError(f"plant_family: {exc}") from None
            self.plant_seed = int(plant_seed)
            self._reference_plants = self.plant_family.sample(FAMILY_REFERENCE_PLANTS, self.plant_seed)
            plant = self._reference_plants[0]
        try:
            self.plant_spec = parse_plant(plant, scale=self.scale)
        except ValueError as exc:
            raise ValueError(f"plant: {exc}") from None
        self.scale = self.plant_spec.scale
        self.torque_limit = None if torque_limit is None else torque_limit_vector(torque_limit)
        check_psi_parameters(epsilon, a)
        self.epsilon, self.a = float(epsilon), float(a)
        self.agent_period = _positive("agent_period", agent_period)
        if episode not in EPISODES:
            raise ValueError(f"episode must be one of {EPISODES}, got {episode!r}")
        self.episode = episode
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        self.max_steps = int(max_steps)
        try:
            self.init_noise = parse_sigma(init_noise)
        except ValueError:
            raise ValueError(f"init_noise must be a non-negative number or a pair (angles [rad], "
                             f"rates [rad/s]), got {init_noise!r}") from None
        self.torque_noise = _positive("torque_noise", torque_noise, allow_zero=True)
        self.dt = _positive("dt", dt)
        if self.agent_period < MIN_AGENT_PERIOD:
            raise ValueError(f"agent_period must be at least {MIN_AGENT_PERIOD:g} s (one step of RABBIT "
                             f"would take over {0.4 / MIN_AGENT_PERIOD:.0f} agent periods), got {agent_period!r}")
        if self.dt < MIN_DT:
            raise ValueError(f"dt must be at least {MIN_DT:g} s (the RK4 step), got {dt!r}")
        if self.dt > self.agent_period:
            raise ValueError(f"dt ({self.dt:g} s, the RK4 step) must not exceed agent_period "
                             f"({self.agent_period:g} s, the hold of each action): pass dt <= agent_period")
        self.step_timeout = _positive("step_timeout", step_timeout)
        self.loss_clip = _positive("loss_clip", loss_clip)
        self.alive_bonus = float(alive_bonus)
        if not np.isfinite(self.alive_bonus):
            raise ValueError(f"alive_bonus must be finite, got {alive_bonus!r}")
        self.fall_penalty = _positive("fall_penalty", fall_penalty, allow_zero=True)
        self.contact_weight = _positive("contact_weight", contact_weight, allow_zero=True)
        self.contact_margin = _positive("contact_margin", contact_margin, allow_zero=True)
        if not self.contact_margin < 1:
            raise ValueError(f"contact_margin must lie in [0, 1), got {contact_margin!r}")
        if loss_transform not in LOSS_TRANSFORMS:
            raise ValueError(f"loss_transform must be one of {LOSS_TRANSFORMS}, got {loss_transform!r}")
        self.loss_transform = loss_transform
        self.loss_floor = _positive("loss_floor", loss_floor)
        self.action_penalty = _positive("action_penalty", action_penalty, allow_zero=True)
        self.beta_penalty = _positive("beta_penalty", beta_penalty, allow_zero=True)
        self.du_penalty = _positive("du_penalty", du_penalty, allow_zero=True)
        self.v_noise = _positive("v_noise", v_noise, allow_zero=True)
        if action_map not in ACTION_MAPS:
            raise ValueError(f"action_map must be one of {ACTION_MAPS}, got {action_map!r}")
        self.action_map = action_map
        from rabbit_hzd.controller import LOSS_METRICS

        if loss_metric not in LOSS_METRICS:
            raise ValueError(f"loss_metric must be one of {LOSS_METRICS}, got {loss_metric!r}")
        self.loss_metric = loss_metric

        self.model = RabbitModel(self.gait.params)
        self._use_plant(self.plant_spec)
        self._configured_plant = self.plant_spec

        if action_scale is None:
            if self.plant_family is None:
                self.action_scale = self._default_action_scale()
            else:  # a box for the family: every reference plant's correction fits it
                boxes = []
                for spec in self._reference_plants:
                    self._use_plant(spec)
                    boxes.append(self._default_action_scale())
                self.action_scale = np.max(boxes, axis=0)
            self.action_scale = self.action_scale * box_fraction
        else:
            arr = action_scale_vector(action_scale)
            if arr is None:
                raise ValueError(f"action_scale must be None or {N_ACTIONS} positive numbers "
                                 f"(vec(alpha) column-major, then beta), got {action_scale!r}")
            self.action_scale = arr
        self.action_space = spaces.Box(-1.0, 1.0, (N_ACTIONS,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (NX + observed_features(self.base),), np.float64)
        if loss_scale is not None:
            self.loss_scale = _positive("loss_scale", loss_scale)
        elif self.plant_family is None:
            self.loss_scale = self._uncorrected_loss()
        else:  # the median over the family's reference plants
            losses = []
            for spec in self._reference_plants:
                self._use_plant(spec)
                losses.append(self._uncorrected_loss())
            self.loss_scale = float(np.median(losses))
        if self.plant_family is not None:
            self._use_plant(self._reference_plants[0])
            plants = {"plant_family": self.plant_family.text(), "plant_seed": self.plant_seed}
        else:
            plants = {"scale": self.scale,
                      **({} if self.plant_spec.is_uniform else {"plant": self.plant_spec.text(scale=False)})}
        resolved = {"torque_limit": None if self.torque_limit is None else [float(v) for v in self.torque_limit],
                    "init_noise": list(self.init_noise)}
        derived = {"gait", "scale", "plant", "plant_family", "plant_seed", "action_scale", "loss_scale", "check"}
        self._given = {"gait": gait if isinstance(gait, str) else str(gait) if isinstance(gait, os.PathLike)
                       else self.gait.name, **plants,
                       **{f.name: resolved.get(f.name, getattr(self, f.name)) for f in dataclasses.fields(EnvConfig)
                          if f.name not in derived}}
        self._stepper = None
        self._w = np.zeros(self.simulator.law.n_hold)

    # -------------------------------------------------------------- plants
    def _use_plant(self, spec) -> None:
        """Build the closed loop of a plant (the one assembly, :func:`rabbit_hzd.walking.build_closed_loop`:
        about 2 ms, nothing compiled) and point the environment at it."""
        from rabbit_hzd.controllers import HeldCorrection, parse
        from rabbit_hzd.walking import WalkConfig, build_closed_loop

        # the agent supplies the held terms period by period
        try:
            law = dataclasses.replace(parse(self.law).law, epsilon=self.epsilon, a=self.a, loss_metric=self.loss_metric)
            ctl = dataclasses.replace(parse(self.law), law=law, correction=HeldCorrection(
                None, self.agent_period, kind="rl", source="RabbitIO-v0", v_offset=self.v_noise > 0))
            dt = spec.rk4_step(self.dt)  # a lag shorter than dt is stepped at its lag (as sweeps and families do)
            config = WalkConfig(controller=ctl, plant=spec, dt=dt, steps=self.max_steps)
        except ValueError as exc:  # name the environment's arguments, not the config's fields
            raise ValueError(str(exc).replace("WalkConfig.", "").replace("IOLaw.", "").replace("QpLaw.", "")
                             .replace("PlantSpec.actuator_lag", "plant actuator_lag")) from None
        self.plant_spec = spec
        self.scale = spec.scale
        self.loop = build_closed_loop(self.gait, config)
        """The :class:`rabbit_hzd.walking.ClosedLoop` of the current plant (plant, controller, simulator)."""
        self.plant = self.loop.plant
        self.controller = self.loop.controller
        self._original = self.loop.nominal
        rigid = dataclasses.replace(spec, actuator_lag=0.0)  # what an exact correction can undo
        self._oracle = None if rigid.is_uniform else self.loop.oracle
        self.simulator = self.loop.simulator
        self._f0 = 0.2 * self.plant.params.total_mass * self.plant.params.g  # [N]
        limit = np.full(NU, np.inf) if self.torque_limit is None else self.torque_limit
        self._p_field = self.simulator.loop.pack_parameters(limit)
        self._w_zero = np.zeros(self.simulator.law.n_hold)
        self._plant_text = spec.text()
        self._adaptive = None
        if self.base != "io":  # the estimator, on the nominal model's terms (reset with each episode)
            from rabbit_hzd.adaptive import adaptive_hold

            self._adaptive = adaptive_hold(self._original, self.agent_period, self.torque_limit,
                                               base_settings(self.base, self.agent_period))

    def _default_action_scale(self) -> np.ndarray:
        if self.base != "io":  # a correction of the plant divided by its mass scale: a 50 % mismatch's box
            return correction_scales(self._original, box_reference_scale(1.0))
        box = correction_scales(self._original, box_reference_scale(self.scale))
        if self._oracle is not None:  # the plant's own correction, at least the uniform floor
            box = np.maximum(box, correction_scales(self._original, 1.0, exact=self._rigid_correction))
        return box

    # ----------------------------------------------------------- action map
    def action_to_correction(self, action, x=None) -> tuple[np.ndarray, np.ndarray]:
        """(gain alpha(x) (4 x 4) [N m s^2/rad], beta (4) [N m]) of an action (no clipping);
        ``action_map="alpha_du"`` needs the state ``x`` (for v(x))."""
        a = check_vector(action, N_ACTIONS, "action")
        v = None if self.action_map == "alpha_beta" or x is None else self._original.evaluate(x)["v"]
        return correction_from_action(a, self.action_scale, self.action_map, v)

    def correction_to_action(self, gain, beta, *, x=None) -> np.ndarray:
        """The action (20, not clipped) whose correction is the gain alpha(x) ``gain`` (4 x 4) and
        ``beta`` (4) (``action_map="alpha_du"``: at the state ``x``)."""
        al = np.asarray(gain, dtype=float)
        if al.shape != (NU, NU) or not np.all(np.isfinite(al)):
            raise ValueError(f"gain must be a finite {NU} x {NU} array, got shape {al.shape}")
        be = check_vector(beta, NU, "beta")
        if self.action_map == "alpha_du":
            if x is None:
                raise TypeError("correction_to_action: action_map 'alpha_du' needs the state x")
            be = be + al @ self._original.evaluate(x)["v"]
        return np.concatenate([al.ravel(order="F"), be]) / self.action_scale

    def exact_correction(self, x) -> tuple[np.ndarray, np.ndarray]:
        """The exact correction for this env's plant at ``x`` (:func:`exact_correction`, or
        :func:`exact_correction_of_plant` for a plant beyond the uniform scale)."""
        if not self.plant_spec.has_exact_correction:
            raise ValueError(f"the plant's actuator lag ({self.plant_spec.actuator_lag:g} s) has no exact "
                             "correction alpha(x) v + beta(x): it would need the motors' torques, which "
                             "are not in the observation")
        return self._rigid_correction(x)

    def _rigid_correction(self, x) -> tuple[np.ndarray, np.ndarray]:
        """The exact correction of the plant's bodies and joint friction (its lag aside)."""
        if self._oracle is not None:
            return exact_correction_of_plant(self._original, self._oracle, x)
        return exact_correction(self._original, x, self.scale)

    def resolved_kwargs(self) -> dict:
        """The keyword arguments that rebuild this environment exactly (JSON-safe).

        The given arguments plus the derived ``action_scale`` and ``loss_scale``,
        so that a policy evaluated on another gait keeps its action map and its
        reward scale.  :func:`rl.train.train` stores them in the checkpoint.
        """
        out = dict(self._given)
        out["action_scale"] = [float(v) for v in self.action_scale]
        out["loss_scale"] = float(self.loss_scale)
        return out

    # ------------------------------------------------------------ internals
    def _contact_refusal(self, x) -> str:
        """Why a start state is refused ("" if not): the stance force under the uncorrected torque."""
        loop = self.simulator.loop
        w = self._w_zero
        if loop.sampled:  # the QP's torque is not known before its first sample: the saturated u_IO's force
            limit = np.full(NU, np.inf) if self.torque_limit is None else self.torque_limit
            w = np.concatenate([np.clip(self._original.u_io(x), -limit, limit), w])
            # (with a lag the motors deliver that torque too, as full_state sets them for the IO law)
            lam = loop.field(np.concatenate([x, w[:loop.nz - NX]]), self._p_field, w)[2]
        else:
            lam = loop.field(loop.full_state(x, self._p_field, w), self._p_field, w)[2]
        mu = self.plant.params.mu
        if not lam[1] > 0:
            return f"the stance foot would pull on the ground (normal force {lam[1]:.3g} N)"
        if abs(lam[0]) > mu * lam[1]:
            return (f"the stance force is outside the friction cone (|Fx|/Fy = "
                    f"{abs(lam[0]) / lam[1]:.3f} > {mu})")
        return ""

    def _start(self, x0):
        return self.simulator.start(x0, torque_limit=self.torque_limit,
                                    step_timeout=self.step_timeout, record=False)

    def _uncorrected_loss(self) -> float:
        """Mean ||v - ydd||^2 of the uncorrected controller over its first step from x+ (>= 1)."""
        st = self._start(self.gait.x_plus)
        zero = self._w_zero
        total, time = 0.0, 0.0
        while True:
            out = st.advance(zero, self.agent_period)
            if np.isfinite(out.obs[_LOSS_INT]):  # a numerical failure ends with a non-finite loss
                total += out.obs[_LOSS_INT]
                time += out.duration
            if out.status != "running":
                break
        return max(total / time if time > 0 else 0.0, 1.0)

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"x0", "plant"}
        if unknown:
            raise ValueError(f"reset options: unknown keys {sorted(unknown)} (known: 'x0', 'plant')")
        if "plant" in options:  # this episode's plant, given (e.g. an evaluation on a chosen plant)
            from rabbit_hzd.plant import parse_plant

            try:
                self._use_plant(parse_plant(options["plant"]))
            except ValueError as exc:
                raise ValueError(f"reset options['plant']: {exc}") from None
        elif self.plant_family is not None:  # the next plant of the family's stream
            self._use_plant(next(self._plants))
        elif self.plant_spec != self._configured_plant:  # a given plant lasts one episode
            self._use_plant(self._configured_plant)
        if "x0" in options:
            x0 = project_to_stance(self.model, check_vector(options["x0"], NX, "options['x0']"),
                                   swing_on_ground=False)
            height = self.model.foot_positions(x0[:7])[1][1]
            if height < -1e-9:
                raise ValueError(f"options['x0']: the swing foot is {-height:.4g} m below the ground; "
                                 "start from a stance state with the swing foot on or above it")
            refused = self._contact_refusal(x0)
            if refused:
                raise ValueError(f"options['x0']: {refused} under the original controller's torque")
        else:
            x0 = perturb_post_impact(self.model, self.gait.x_plus, self.init_noise, self.np_random,
                                     accept=self._contact_refusal)
        self._stepper = self._start(x0)
        if self._adaptive is not None:
            self._adaptive.reset()
        return self._observe(self._stepper.x), {"stop_reason": "running", "steps": 0, "t": 0.0,
                                                "plant": self._plant_text}

    def _observe(self, x: np.ndarray) -> np.ndarray:
        """The observation of state x: x, and the base's estimate with an observing base."""
        if self._adaptive is None or not self._adaptive.settings.observe:
            return x
        return np.concatenate([x, self._adaptive.features()])

    def step(self, action):
        w, penalty = self._held_input(action)
        x_prev = self._stepper._x
        out = self._stepper.advance(w, self.agent_period, check=False)  # w: finite float64 (n_hold) built here
        return self._conclude(out, x_prev, penalty)

    def _held_input(self, action) -> tuple[np.ndarray, float]:
        """The held input w of an action (clipped, scaled, mapped, noise added) and the action penalty."""
        st = self._stepper
        if st is None or st.done:
            raise RuntimeError("call reset() before step() (and after an episode ends)")
        a = np.asarray(action, dtype=float)
        if a.shape != (N_ACTIONS,):
            raise ValueError(f"action must have shape ({N_ACTIONS},), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action contains non-finite values: {a}")
        w = self._w
        wa = w[:N_ACTIONS]
        np.minimum(a, 1.0, out=wa)
        np.maximum(wa, -1.0, out=wa)
        penalty = self.action_penalty * float(wa[:NU * NU] @ wa[:NU * NU]) if self.action_penalty else 0.0
        if self.beta_penalty:
            penalty += self.beta_penalty * float(wa[NU * NU:] @ wa[NU * NU:])
        wa *= self.action_scale
        if self.du_penalty:  # the added torque at the period start, in beta's box
            du = (wa[NU * NU:] if self.action_map == "alpha_du" else
                  wa[:NU * NU].reshape(NU, NU, order="F") @ self._original.evaluate(st._x[:NX])["v"] + wa[NU * NU:])
            r = du / self.action_scale[NU * NU:]
            penalty += self.du_penalty * float(r @ r)
        if self.action_map == "alpha_du":  # beta = du - alpha v(x) at the period start
            wa[NU * NU:] -= wa[:NU * NU].reshape(NU, NU, order="F") @ self._original.evaluate(st._x[:NX])["v"]
        if self._adaptive is not None:  # u = s_hat (u_IO + alpha v + beta), after the estimate's update
            wa[:] = self._adaptive.compose(st.t, st.x, wa.copy())
        if self.torque_noise:
            w[NU * NU:N_ACTIONS] += self.torque_noise * self.np_random.standard_normal(NU)
        if self.v_noise:
            w[N_ACTIONS:] = self.v_noise * self.np_random.standard_normal(NU)
        return w, penalty

    def _conclude(self, out, x_prev: np.ndarray, penalty: float):
        """(observation, reward, terminated, truncated, info) of a period's :class:`~rabbit_hzd.simulator.Advance`."""
        st = self._stepper
        obs = out.obs
        loss = obs[_LOSS_INT] / out.duration if out.duration > 0 else obs[_LOSS]
        fell = out.done
        # the reward (its vector form, for a vector environment's sub-environments, is period_rewards:
        # the same operations, tested equal bit for bit)
        ell = min(loss / self.loss_scale, self.loss_clip) if np.isfinite(loss) else self.loss_clip
        if self.loss_transform == "log":
            reward = -np.log10(ell + self.loss_floor)
        elif self.loss_transform == "sqrt":
            reward = -np.sqrt(ell)
        else:
            reward = -ell
        reward += (-self.fall_penalty if fell else self.alive_bonus) - penalty
        if self.contact_weight:
            m = self.contact_margin
            df = max(obs[_FUSE] - m, 0.0) / (1.0 - m)
            dn = max(self._f0 - obs[_FY], 0.0) / self._f0
            pf, pn = min(df * df, 4.0), min(dn * dn, 4.0)
            if np.isfinite(pf + pn):
                reward -= self.contact_weight * (pf + pn)
        truncated = (not fell and out.status == "impact"
                     and (self.episode == "step" or st.steps >= self.max_steps))
        x = out.x
        if fell and not np.isfinite(x).all():
            x = x_prev[:NX].copy()  # the stance state (a lag plant's x_prev holds the motors' too)
        # out.obs is this call's own copy: its slices need no further copies
        info = {"y": obs[_Y], "dy": obs[_DY], "v": obs[_V], "ydd": obs[_YDD], "u": obs[_U],
                "loss": float(loss), "friction_use": float(obs[_FUSE]), "normal_force": float(obs[_FY]),
                "stop_reason": out.status, "steps": st.steps, "t": out.t, "plant": self._plant_text}
        if truncated:
            st.stop("episode_end")
        return self._observe(x), float(reward), fell, truncated, info
