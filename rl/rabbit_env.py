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

The parts, each readable on its own: the arguments (:mod:`rl.env_config`), the action map and its box
(:mod:`rl.env_actions`), the controller corrected, from the registry (:mod:`rl.env_controller`), the plants
and start states a reset draws (:mod:`rl.env_plants`), the observation (:mod:`rl.env_observation`) and the
reward (:mod:`rl.env_reward`); this module is the step.

RABBIT walking under the RL-enhanced IO controller ``u = u_IO + alpha(x) v + beta(x)``.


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

    r = -\\phi(\\ell) + R_e - w_c (p_f + p_n) - w_a \\|a_{0:16}\\|^2 - w_b \\|a_{16:20}\\|^2 - w_u \\|du /
    b_\\beta\\|^2,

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

**Base** -- ``base`` (:mod:`rl.env_controller`) is the controller the action corrects: the paper's IO
controller (``"io"``), an estimated model (``"adaptive"``, ``"adaptive-inertial-s2"`` or the registry's
``adaptive-io-...`` names: u = s_hat (u_IO + alpha v + beta)), or a user's law ``module:attribute``
(:class:`rabbit_hzd.controllers.UserLaw`): u = u_user + alpha v + beta, with v psi_a's virtual input of the
nominal IO controller and a plain-callable law sampled at the period start and held. Under a CLF-QP law
(``law="clf-qp"`` or ``"clf-qp-contact"``) the base may be the CLF-QP's estimated model (``"adaptive-clf-qp"``,
``"adaptive-clf-qp-damping"``, :class:`rabbit_hzd.adaptive_qp.AdaptiveQp`), with ``agent_period`` the QP's: the
action corrects the plant divided by its estimated scale, inside the QP's model.
"""
from __future__ import annotations

import dataclasses
import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rabbit_hzd import RabbitModel
from rabbit_hzd.controller import exact_correction, exact_correction_of_plant
from rabbit_hzd.controllers import BASE_NAMES, CORRECTABLE_LAWS, ControllerDefinitionError, estimator_of_base
from rabbit_hzd.kinematics import NU, NX
from rabbit_hzd.model import check_vector
from rabbit_hzd.simulator import Stepper, torque_limit_vector

from . import env_controller, env_plants
from .env_actions import (
    ACTION_MAPS,
    MIN_BOX_MISMATCH,
    N_ACTIONS,
    action_scale_vector,
    box_reference_scale,
    correction_from_action,
    correction_scales,
)
from .env_config import DEFAULT_AGENT_PERIOD, EPISODES, MIN_AGENT_PERIOD, MIN_DT, EnvConfig, checked_settings
from .env_observation import SLICES, observation, observed_features
from .env_plants import FAMILY_REFERENCE_PLANTS
from .env_reward import LOSS_TRANSFORMS, period_reward, period_rewards

__all__ = ["RabbitIOEnv", "EnvConfig", "EPISODES", "DEFAULT_AGENT_PERIOD", "correction_scales",
           "box_reference_scale", "exact_correction", "exact_correction_of_plant", "N_ACTIONS", "MIN_BOX_MISMATCH",
           "LOSS_TRANSFORMS", "ACTION_MAPS", "correction_from_action", "MIN_AGENT_PERIOD", "MIN_DT",
           "action_scale_vector", "FAMILY_REFERENCE_PLANTS", "period_rewards", "LAWS", "BASES", "observed_features",
           "base_settings"]

LAWS = CORRECTABLE_LAWS
"""The controllers a correction enhances (``law``; :data:`rabbit_hzd.controllers.CORRECTABLE_LAWS`)."""

BASES = tuple(BASE_NAMES)
"""The card names of the bases (``EnvConfig.base``; :data:`rabbit_hzd.controllers.BASE_NAMES`); a base may also
be a registered IO controller or a user's law (:func:`rabbit_hzd.controllers.base_controller`)."""


def base_settings(base: str, period: float):
    """The estimator of a base sampled every ``period`` [s], None for the nominal model
    (:func:`rabbit_hzd.controllers.estimator_of_base`, where the bases are defined)."""
    try:
        return estimator_of_base(base, period)
    except ControllerDefinitionError as exc:
        raise ValueError(str(exc)) from None


_Y, _DY, _V, _YDD, _U = (SLICES[k] for k in ("y", "dy", "v", "ydd", "u"))
_LOSS, _LOSS_INT = SLICES["loss"], SLICES["loss_integral"]
_FUSE, _FY = SLICES["friction_use_max"], SLICES["normal_force_min"]


class RabbitIOEnv(gym.Env):
    """RABBIT walking under the RL-enhanced IO controller ``u = u_IO + alpha(x) v + beta(x)`` (the action,
    observation, reward, start state, episode end, info and base tables: this module's docstring).

    ``gymnasium.make("RabbitIO-v0", **kwargs)`` (registered on ``import rl``), or
    ``RabbitIOEnv(config=EnvConfig(...))``; the arguments are the fields of :class:`EnvConfig`.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    # the validated settings of the config (rl.env_config.checked_settings), set by __init__
    box_fraction: float
    epsilon: float
    a: float
    agent_period: float
    episode: str
    max_steps: int
    init_noise: tuple[float, float]
    torque_noise: float
    dt: float
    step_timeout: float
    loss_clip: float
    alive_bonus: float
    fall_penalty: float
    contact_weight: float
    contact_margin: float
    loss_transform: str
    loss_floor: float
    action_penalty: float
    beta_penalty: float
    du_penalty: float
    v_noise: float
    action_map: str
    loss_metric: str

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None, **kwargs: Any) -> None:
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
        settings = checked_settings(c)
        self.base_controller = env_controller.check_law_and_base(c.law, c.base, settings)
        """The controller the action corrects (:func:`rabbit_hzd.controllers.base_controller` of ``base``)."""
        self.law, self.base = c.law, c.base
        for name, value in settings.items():
            setattr(self, name, value)
        self.gait = env_plants.resolve_gait(c.gait)
        if c.check:
            from rabbit_hzd.walking import gait_consistency

            failed = gait_consistency(self.gait)
            if failed:
                raise ValueError(f"gait {self.gait.name!r} fails its consistency checks: "
                                 + "; ".join(failed) + " (check=False to use it anyway)")
        plants = env_plants.configured_plants(c.scale, c.plant, c.plant_family, c.plant_seed)
        self.plant_family, self.plant_spec = plants["plant_family"], plants["plant_spec"]
        if self.plant_family is not None:
            self._plants, self.plant_seed = plants["plants"], plants["plant_seed"]
            self._reference_plants = plants["reference_plants"]
        self.scale = self.plant_spec.scale
        self.torque_limit = None if c.torque_limit is None else torque_limit_vector(c.torque_limit)

        self.model = RabbitModel(self.gait.params)
        self._use_plant(self.plant_spec)
        self._configured_plant = self.plant_spec
        self.action_scale = self._action_box(c.action_scale)
        self.action_space = spaces.Box(-1.0, 1.0, (N_ACTIONS,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (NX + observed_features(self.base),), np.float64)
        self.loss_scale = self._loss_scale(c.loss_scale)
        if self.plant_family is not None:
            self._use_plant(self._reference_plants[0])
        self._given = self._given_kwargs(c.gait)
        self._stepper: Stepper | None = None
        self._w = np.zeros(self.simulator.law.n_hold)

    def _action_box(self, action_scale) -> np.ndarray:
        """The action box: the given half-widths, or the default box of the plant (of the family's
        reference plants: every one's correction fits it) times ``box_fraction``."""
        if action_scale is not None:
            arr = action_scale_vector(action_scale)
            if arr is None:
                raise ValueError(f"action_scale must be None or {N_ACTIONS} positive numbers "
                                 f"(vec(alpha) column-major, then beta), got {action_scale!r}")
            return arr
        if self.plant_family is None:
            box = env_controller.default_action_scale(self)
        else:
            boxes = []
            for spec in self._reference_plants:
                self._use_plant(spec)
                boxes.append(env_controller.default_action_scale(self))
            box = np.max(boxes, axis=0)
        return box * self.box_fraction

    def _loss_scale(self, loss_scale) -> float:
        """c of the reward: the given one, or the uncorrected controller's mean loss over its first step (the
        median over a family's reference plants)."""
        from .env_config import positive

        if loss_scale is not None:
            return positive("loss_scale", loss_scale)
        if self.plant_family is None:
            return self._uncorrected_loss()
        losses = []
        for spec in self._reference_plants:
            self._use_plant(spec)
            losses.append(self._uncorrected_loss())
        return float(np.median(losses))

    def _given_kwargs(self, gait) -> dict:
        """The given arguments, JSON-safe (:meth:`resolved_kwargs` adds the derived ones)."""
        if self.plant_family is not None:
            plants = {"plant_family": self.plant_family.text(), "plant_seed": self.plant_seed}
        else:
            plants = {"scale": self.scale,
                      **({} if self.plant_spec.is_uniform else {"plant": self.plant_spec.text(scale=False)})}
        resolved = {"torque_limit": None if self.torque_limit is None else [float(v) for v in self.torque_limit],
                    "init_noise": list(self.init_noise)}
        derived = {"gait", "scale", "plant", "plant_family", "plant_seed", "action_scale", "loss_scale", "check"}
        return {"gait": gait if isinstance(gait, str) else str(gait) if isinstance(gait, os.PathLike)
                else self.gait.name, **plants,
                **{f.name: resolved.get(f.name, getattr(self, f.name)) for f in dataclasses.fields(EnvConfig)
                   if f.name not in derived}}

    # -------------------------------------------------------------- plants
    def _use_plant(self, spec) -> None:
        """Build the closed loop of a plant (:func:`rl.env_controller.build_plant_loop`) and point the
        environment at it."""
        self.loop = env_controller.build_plant_loop(self, spec)
        """The :class:`rabbit_hzd.walking.ClosedLoop` of the current plant (plant, controller, simulator)."""
        self.plant_spec = spec
        self.scale = spec.scale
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
        self._adaptive = env_controller.estimator(self)  # (reset with each episode)

    def _zero_hold(self, t: float, x: np.ndarray) -> np.ndarray:
        """The held vector of the zero action at ``(t, x)``: zeros, and a user's callable base's torque."""
        u = env_controller.base_torque(self, t, x)
        if u is None:
            return self._w_zero
        w = self._w_zero.copy()
        w[N_ACTIONS:N_ACTIONS + NU] = u
        return w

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
        """Why a start state is refused ("" if not) (:func:`rl.env_plants.contact_refusal`)."""
        return env_plants.contact_refusal(self, x)

    def _start(self, x0):
        return self.simulator.start(x0, torque_limit=self.torque_limit,
                                    step_timeout=self.step_timeout, record=False)

    def _uncorrected_loss(self) -> float:
        """Mean ||v - ydd||^2 of the uncorrected controller over its first step from x+ (>= 1)."""
        st = self._start(self.gait.x_plus)
        total, time = 0.0, 0.0
        while True:
            out = st.advance(self._zero_hold(st.t, st.x), self.agent_period)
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
        plant = env_plants.episode_plant(self, options)
        if plant is not None:
            self._use_plant(plant)
        x0 = env_plants.start_state(self, options)
        self._stepper = stepper = self._start(x0)
        if self._adaptive is not None:
            self._adaptive.reset()
        return self._observe(stepper.x), {"stop_reason": "running", "steps": 0, "t": 0.0,
                                                "plant": self._plant_text}

    def _observe(self, x: np.ndarray) -> np.ndarray:
        """The observation of state x: x, and the base's estimate with an observing base."""
        return observation(self._adaptive, x)

    def step(self, action):
        w, penalty = self._held_input(action)
        st = self._running()
        x_prev = st._x
        out = st.advance(w, self.agent_period, check=False)  # w: finite float64 (n_hold) built here
        return self._conclude(out, x_prev, penalty)

    def _held_input(self, action) -> tuple[np.ndarray, float]:
        """The held input w of an action (clipped, scaled, mapped, noise added) and the action penalty."""
        st = self._running()
        if st.done:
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
        u_base = env_controller.base_torque(self, st.t, st.x)
        if u_base is not None:  # a user's callable base, held over the period: u = u_user + alpha v + beta
            w[N_ACTIONS:N_ACTIONS + NU] = u_base
        if self.torque_noise:
            w[NU * NU:N_ACTIONS] += self.torque_noise * self.np_random.standard_normal(NU)
        if self.v_noise:
            w[N_ACTIONS:] = self.v_noise * self.np_random.standard_normal(NU)
        return w, penalty

    def _running(self) -> Stepper:
        """The episode's stepper (an error before the first reset)."""
        if self._stepper is None:
            raise RuntimeError("call reset() before step() (and after an episode ends)")
        return self._stepper

    def _conclude(self, out, x_prev: np.ndarray, penalty: float):
        """(observation, reward, terminated, truncated, info) of a period's :class:`~rabbit_hzd.simulator.Advance`."""
        st = self._running()
        obs = out.obs
        loss = obs[_LOSS_INT] / out.duration if out.duration > 0 else obs[_LOSS]
        fell = out.done
        # the reward (its vector form, for a vector environment's sub-environments, is period_rewards:
        # the same operations, tested equal bit for bit)
        reward = period_reward(self, loss, fell, penalty, obs[_FUSE], obs[_FY])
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
