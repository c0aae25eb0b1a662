"""What a learned correction does on the plant: ``python -m rl quality POLICY [--json]``.

A policy of ``RabbitIO-v0`` is judged on its card's own setting (gait, plant scale, torque
limit, epsilon, agent period), by walking, against two references built on the same plant:

* the **held exact correction** -- for a uniform mass/inertia scale s the correction that makes
  the IO controller exact, ``alpha* = (s-1)(L_gL_f y)^-1``, ``beta* = -(s-1)(L_gL_f y)^-1 L_f^2 y``
  (:func:`rl.rabbit_env.exact_correction`), sampled and held for the agent period exactly as a
  policy's action is;
* the **oracle** -- the IO controller built on the plant's own parameters (no learned term).

Any plant of :mod:`rabbit_hzd.plant` is measured (the card's, or ``--plant``): beyond the
uniform scale the held exact correction is the plant's, u_IO on the plant's model minus u_IO on
the nominal one (:func:`rabbit_hzd.controller.exact_correction_of_plant`); a plant with an
actuator lag has none (the loss and du keys are ``None``, ``exact_correction`` says why) and the
oracle, which knows the bodies but not the motors, is the reference.  Both references and the
policy walk one :func:`rabbit_hzd.walking.build_closed_loop` each.

The measures (JSON keys relied on outside the package):

==========================  ==========================================================  ======
key                         meaning                                                     goal
==========================  ==========================================================  ======
loss_ratio_exact            mean per-period ||v - ydd||^2 of the policy / that of the   <= 1
                            held exact correction (20-step walks from x+)
saturated_fraction          fraction of action components with |a| > 0.99              <= 0.1
mean_torque_ratio_oracle    mean |u_i| over the integration steps / the oracle's        <= 1.05
peak_torque_ratio_oracle    peak |u_i| / the oracle's                                   <= 1.1
min_torque_limit            smallest limit of the ladder at which it walks 50 steps     <= 1.1 x
                            [N m] (next to ``oracle_min_torque_limit``)                 oracle's
scale_band                  the plant scales of the ladder it walks 50 steps on         contiguous
untrained                   per untrained gait: steps walked (of 200), peak |u| / the
                            oracle's on that gait
added_torque_rel_error      median ||du - du*|| / ||du*|| along the policy's own walk,  <= 0.2
                            du = alpha(x) v(x) + beta(x), du* the exact one at the
                            same state and v
walking                     steps walked (of 200) from x+ and from 4 perturbed starts   all 200
                            on the card's setting (its training torque limit included)
rms_y_ratio_oracle          RMS ||y|| (in time) of the 20-step walk from x+ / that of   <= 1.5
                            the oracle's (``rms_y``, ``rms_y_oracle``); None unless     (law
                            both walks completed; the goal of a correction read as the  clf-qp)
                            CLF-QP's model (``law`` ``clf-qp[-contact]``: the oracle
                            is the CLF-QP of that law on the plant's model),
                            information for the IO law
==========================  ==========================================================  ======

``alpha_rel_error`` and ``beta_rel_error`` (median Frobenius / Euclidean relative errors) are
information only: the loss sees alpha and beta only through du, so they are not identified.
Without mismatch (s = 1) the exact correction is zero: the loss and du keys are ``None``.
"""
from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

__all__ = ["QualityConfig", "Rollout", "rollout", "quality", "GOALS", "format_quality",
           "exact_hold", "UNTRAINED_GAITS", "core_measures", "SCALE_BAND_GOALS", "QP_GOALS"]

UNTRAINED_GAITS = ("rl_trajectory2", "rl_trajectory3")
"""The paper's untrained trajectories 2 and 3 (its Fig. 4), for policies trained on trajectory 1."""

GOALS = {"loss_ratio_exact": 1.0, "saturated_fraction": 0.1, "mean_torque_ratio_oracle": 1.05,
         "peak_torque_ratio_oracle": 1.1, "min_torque_limit_ratio_oracle": 1.1,
         "added_torque_rel_error": 0.2}
"""Upper bounds of issue 19's goals on the keys of :func:`quality` (``min_torque_limit`` as a
ratio to the oracle's)."""


QP_GOALS = {"rms_y_ratio_oracle": 1.5}
"""Upper bound of issue 28's goal for a correction read as the CLF-QP's model (``law`` ``clf-qp`` or
``clf-qp-contact``): RMS ||y|| against the CLF-QP of the same law on the plant's model (``clf-qp-oracle``,
``clf-qp-oracle-contact``), the same walk."""


@dataclass(frozen=True)
class QualityConfig:
    """What :func:`quality` measures and on which ladders."""

    walk_steps: int = 20
    """Steps of the walks from x+ behind the loss, action, torque and du keys."""
    ladder_steps: int = 50
    """Steps a walk must reach to count in the torque-limit and scale ladders."""
    torque_ladder: tuple[float, ...] = tuple(sorted({float(v) for v in range(10, 401, 10)} | {45.0, 105.0, 155.0}))
    """Test-time torque limits tried [N m]: every 10 N m and the paper's 45, 105 and 155 (the smallest
    that walks is reported)."""
    scale_ladder: tuple[float, ...] = tuple(0.25 * k for k in range(2, 21))
    """Plant scales tried for ``scale_band``."""
    untrained_gaits: tuple[str, ...] = UNTRAINED_GAITS
    """Gaits the policy was not trained on (walked from their x+)."""
    untrained_steps: int = 200
    """Steps of the walks on the untrained gaits."""
    walking_perturbed: int = 4
    """Perturbed starts of the ``walking`` key (besides x+), as in training's evaluation."""
    saturation_threshold: float = 0.99
    """|a| above which an action component counts as at the box bound."""

    def __post_init__(self) -> None:
        for name in ("walk_steps", "ladder_steps", "untrained_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"QualityConfig.{name} must be a positive integer, got {v!r}")
        for name in ("torque_ladder", "scale_ladder"):
            v = tuple(float(x) for x in getattr(self, name))
            if not v or not all(np.isfinite(x) and x > 0 for x in v):
                raise ValueError(f"QualityConfig.{name} must be positive finite numbers, got {v!r}")
            object.__setattr__(self, name, tuple(sorted(set(v))))
        object.__setattr__(self, "untrained_gaits", tuple(str(g) for g in self.untrained_gaits))
        if not 0 < self.saturation_threshold <= 1:
            raise ValueError("QualityConfig.saturation_threshold must lie in (0, 1]")


@dataclass
class Rollout:
    """One walk under a held correction (or the oracle), period by period."""

    steps: int
    """Completed steps."""
    stop_reason: str
    """'walking' (the step budget was reached) or the fall."""
    mean_abs_torque: float
    """Mean of |u_i| over the recorded integration steps and the four joints [N m]."""
    peak_torque: float
    """Largest |u_i| [N m]."""
    loss: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Per-period mean ||v - ydd||^2 [rad^2/s^4] (periods of non-zero length)."""
    actions: np.ndarray = field(default_factory=lambda: np.zeros((0, 20)))
    """Actions in [-1, 1]^20 at each period start (policies only)."""
    du_rel: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """||du - du*|| / ||du*|| at each period start (policies with a mismatch)."""
    alpha_rel: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """||alpha - alpha*||_F / ||alpha*||_F at each period start."""
    beta_rel: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """||beta - beta*|| / ||beta*|| at each period start."""
    rms_y: float | None = None
    """RMS of ||y|| in time over the walk [rad] (None when not recorded)."""


def exact_hold(controller, scale: float) -> Callable[[np.ndarray], np.ndarray]:
    """The held input [vec(alpha*), beta*] (20) of the exact correction at a state (uniform scale)."""
    from rabbit_hzd.controller import exact_correction

    def hold(x):
        g, b = exact_correction(controller, x, scale)
        return np.concatenate([g.ravel(order="F"), b])
    return hold


EXACT = "exact"
"""``rollout(hold=EXACT)``: hold the plant's exact correction (:meth:`ClosedLoop.exact_correction`)."""


def rollout(gait, scale: float, *, steps: int, hold: Callable[..., np.ndarray] | str | None = None,
            action: Callable[[np.ndarray], np.ndarray] | None = None,
            torque_limit=None, epsilon: float = 0.1, a: float = 0.9, agent_period: float = 0.01,
            x0=None, measure: bool = False, record: bool = True, loss_metric: str = "output",
            plant=None, timed: bool = False, dt: float | None = None, law: str = "io",
            base: str = "io") -> Rollout:
    """Walk ``steps`` steps on a plant (from ``x0``, default the gait's x+).

    The plant is ``plant`` (a :class:`rabbit_hzd.plant.PlantSpec`, its text or dict; None: the
    model's) with the uniform ``scale``; the loop is :func:`rabbit_hzd.walking.build_closed_loop`'s.
    ``hold`` maps a state to the held input [vec(alpha), beta] (20) (``action``, if given, to
    the policy's action in [-1, 1]^20, recorded for the saturation count); ``hold=EXACT`` holds
    the plant's exact correction; without ``hold`` the oracle walks: the IO controller on the
    plant's parameters.  ``measure`` also records, at every period start, the relative errors of
    du, alpha and beta against the exact correction (a plant with one).  ``loss_metric`` is the
    metric of the recorded loss (:class:`rabbit_hzd.IOController`; the paper's ``"output"`` by
    default).  ``timed``: ``hold`` takes the time too, ``hold(t, x)`` (a stateful hold such as
    :class:`rabbit_hzd.adaptive.AdaptiveMassScale`).  ``dt`` is the RK4 step [s] (default 1 ms, or a
    shorter actuator lag: :meth:`rabbit_hzd.plant.PlantSpec.rk4_step`).  ``law``: the controller the
    held input enhances, ``"io"`` or the CLF-QP reading it as its model (``"clf-qp"``,
    ``"clf-qp-contact"``; without ``hold`` the CLF-QP on the plant's model walks).  ``base="adaptive"``:
    ``hold`` is the inner correction of a fresh adaptive IO controller sampled every ``agent_period``
    (:class:`rabbit_hzd.adaptive.AdaptiveMassScale`, ``u = s_hat (u_IO + alpha v + beta)``; a policy
    trained with ``RabbitIO-v0(base="adaptive")``; ``"adaptive-damping"``: the joint damping estimated too;
    ``"adaptive-inertial"``: :class:`rabbit_hzd.adaptive.AdaptiveInertial`; ``"adaptive-inertial-obs"``: the same,
    ``hold`` and ``action`` then see [x, the estimate's features]); ``"adaptive-clf-qp[-damping]"`` with a CLF-QP
    ``law`` and ``agent_period`` the QP's: inside the CLF-QP's estimated model
    (:class:`rabbit_hzd.adaptive_qp.AdaptiveQp`).
    """
    from rabbit_hzd.controllers import Controller, HeldCorrection, IOLaw, PlantModel, QpLaw
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.plant import parse_plant
    from rabbit_hzd.stance_field import OBS_LAYOUT
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    g = load_gait(gait) if isinstance(gait, str) else gait
    spec = parse_plant(plant, scale=scale)
    qp: dict = {}
    if law != "io":
        from rabbit_hzd.clf_qp import ClfQpSettings

        if law not in ("clf-qp", "clf-qp-contact"):
            raise ValueError(f"rollout: law must be 'io', 'clf-qp' or 'clf-qp-contact', got {law!r}")
        qp = {"settings": ClfQpSettings(contact=law == "clf-qp-contact")}
    if hold is None:
        ctl = Controller(law=QpLaw(epsilon=epsilon, a=a, **qp) if qp else IOLaw(epsilon=epsilon, a=a),
                         model=PlantModel())
    else:
        ctl = Controller(law=(QpLaw(epsilon=epsilon, a=a, loss_metric=loss_metric, **qp) if qp else
                              IOLaw(epsilon=epsilon, a=a, loss_metric=loss_metric)),
                         correction=HeldCorrection(None, agent_period, kind="rl", source="rl.quality"))
    if hold == EXACT and not spec.has_exact_correction:
        raise ValueError(f"rollout(hold=EXACT): the plant's actuator lag ({spec.actuator_lag:g} s) has no exact "
                         "correction")
    from rabbit_hzd.controllers import base_controller, estimator_of_base

    try:
        settings = estimator_of_base(base, agent_period)
        qp_base = settings is not None and base_controller(base).is_qp  # the CLF-QP's estimated model
    except ValueError as exc:
        raise ValueError(f"rollout: {exc}") from None
    if settings is not None and (hold is None or isinstance(hold, str) or (law != "io") != qp_base):
        need = "a CLF-QP law" if qp_base else "law 'io'"
        raise ValueError(f"rollout(base={base!r}) needs a held correction (the inner one) and {need}")
    loop = build_closed_loop(g, WalkConfig(plant=spec, controller=ctl, dt=spec.rk4_step() if dt is None else dt))
    fn: Any = hold  # the held terms: x -> w, or (t, x) -> w when timed
    if settings is not None:
        inner: Any = hold
        timed_inner = inner if timed else (lambda t, x: inner(x))
        if qp_base:  # fitted to the torques the loop's CLF-QP applies (rabbit_hzd.adaptive_qp)
            fn = loop.adaptive_qp(torque_limit, settings, inner=timed_inner)
        else:
            from rabbit_hzd.adaptive import adaptive_hold

            fn = adaptive_hold(loop.nominal, agent_period, torque_limit, settings, inner=timed_inner)
        timed = True
    st = loop.start(g.x_plus if x0 is None else x0, torque_limit=torque_limit, record=record)
    if fn is None:
        while st.steps < steps and not st.done:
            st.advance()
        return _finish(st, steps, record, loop.nominal)
    if fn == EXACT:
        def exact(x):
            gs, bs = loop.exact_correction(x)
            return np.concatenate([gs.ravel(order="F"), bs])

        fn = exact
    measure = measure and not spec.is_nominal and loop.has_exact_correction
    losses, acts, du_rel, al_rel, be_rel = [], [], [], [], []
    i_loss = OBS_LAYOUT["loss_integral"]
    while st.steps < steps and not st.done:
        x = st.x
        if action is not None:  # what the policy sees: x, and an observing base's estimate before this sample
            seen = (np.concatenate([x, fn.features()]) if settings is not None and settings.observe else x)
            acts.append(np.clip(np.asarray(action(seen), float), -1.0, 1.0))
        w = np.asarray(fn(st.t, x) if timed else fn(x), float)
        if measure:
            al, be = w[:16].reshape(4, 4, order="F"), w[16:20]
            gs, bs = loop.exact_correction(x)
            v = loop.nominal.evaluate(x)["v"]
            du, dus = al @ v + be, gs @ v + bs
            du_rel.append(np.linalg.norm(du - dus) / max(np.linalg.norm(dus), 1e-12))
            al_rel.append(np.linalg.norm(al - gs) / max(np.linalg.norm(gs), 1e-12))
            be_rel.append(np.linalg.norm(be - bs) / max(np.linalg.norm(bs), 1e-12))
        out = st.advance(w, agent_period, check=False)
        if out.duration > 0 and np.isfinite(out.obs[i_loss]):
            losses.append(out.obs[i_loss] / out.duration)
    r = _finish(st, steps, record, loop.nominal)
    r.loss = np.asarray(losses)
    r.actions = np.asarray(acts).reshape(-1, 20)
    r.du_rel, r.alpha_rel, r.beta_rel = (np.asarray(v) for v in (du_rel, al_rel, be_rel))
    return r


def _finish(st, steps: int, record: bool, outputs) -> Rollout:
    walking = st.steps >= steps and not st.done
    if st.steps >= steps and not st.done:
        st.stop("max_steps")
    res = st.result()
    u = np.abs(res.u) if record and len(res.u) else np.zeros((1, 4))
    rms_y = None
    if record and len(res.t) >= 2 and res.t[-1] > res.t[0]:  # RMS in time (trapezoid), as WalkReport's
        y2 = outputs.tracking_error(res.x_local) ** 2
        rms_y = float(np.sqrt(np.sum(0.5 * (y2[1:] + y2[:-1]) * np.diff(res.t)) / (res.t[-1] - res.t[0])))
    return Rollout(steps=int(st.steps if walking else res.steps_completed),
                   stop_reason="walking" if walking else res.stop_reason,
                   mean_abs_torque=float(u.mean()), peak_torque=float(u.max()), rms_y=rms_y)


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or not b > 0:
        return None
    return float(a / b)


def _min_walking(walk: Callable[[float], int], ladder: Sequence[float], need: int) -> tuple[float | None, list]:
    """Smallest ladder value whose walk reaches ``need`` steps, and every value's steps."""
    rows = []
    best = None
    for lim in ladder:
        n = walk(lim)
        rows.append([float(lim), int(n)])
        if n >= need and best is None:
            best = float(lim)
    return best, rows


def _setting(env_kwargs: dict) -> dict:
    from rabbit_hzd.plant import parse_plant

    kw = env_kwargs
    lim = kw.get("torque_limit")
    return {"gait": kw.get("gait", "nominal"), "scale": float(kw.get("scale", 1.0)),
            "plant": parse_plant(kw.get("plant")).text(scale=False),
            "torque_limit": None if lim is None else [float(v) for v in np.broadcast_to(lim, (4,))],
            "epsilon": float(kw.get("epsilon", 0.1)), "a": float(kw.get("a", 0.9)),
            "agent_period": float(kw.get("agent_period", 0.01)), "law": kw.get("law", "io"),
            "base": kw.get("base", "io")}


def _references(setting: dict, steps: int, cache: dict | None) -> tuple[Rollout | None, Rollout]:
    """(held exact correction, oracle) walks of a setting; kept in ``cache`` (the caller's) if given."""
    cache = {} if cache is None else cache
    key = json.dumps([setting, steps], sort_keys=True)
    if key not in cache:
        from rabbit_hzd.plant import parse_plant

        st = setting
        plant = parse_plant(st["plant"], scale=st["scale"])
        common = dict(epsilon=st["epsilon"], a=st["a"], agent_period=st["agent_period"],
                      torque_limit=st["torque_limit"], plant=st["plant"], law=st.get("law", "io"))
        re = None
        if not plant.is_nominal and plant.has_exact_correction:  # a lag has none: the oracle is the reference
            re = rollout(st["gait"], st["scale"], steps=steps, hold=EXACT, **common)
        cache[key] = (re, rollout(st["gait"], st["scale"], steps=steps, **common))
    return cache[key]


def core_measures(hold: Callable[[np.ndarray], np.ndarray], action: Callable[[np.ndarray], np.ndarray],
                  env_kwargs: dict, config: QualityConfig | None = None,
                  references: dict | None = None) -> dict[str, Any]:
    """The keys of one ``walk_steps`` walk from x+ (loss, saturation, torques, du errors).

    ``hold`` and ``action`` map a state to the held input (20) and to the action in
    [-1, 1]^20; ``env_kwargs`` give the setting (a card's or an environment's
    ``resolved_kwargs()``).  The references (held exact correction, oracle) are walked once
    per setting when the caller passes the same dict ``references`` each time (training does).
    Used by :func:`quality` and by the training's evaluations. ``core_goals_met``: the walk
    completed and, for the IO law, issue 19's goals (:data:`GOALS`) on its keys; for a correction
    read as the CLF-QP's model (``law`` ``clf-qp`` or ``clf-qp-contact``), ``rms_y_ratio_oracle`` <= 1.5
    (:data:`QP_GOALS`), RMS ||y|| against the CLF-QP of the same law on the plant's model (None, and the
    goal not met, when either walk fell: the RMS of a reference's fall is not the tracking it is compared with;
    the torque ratios are still taken against the oracle's walk as far as it went). ``oracle_walk_steps``:
    the steps the oracle's walk completed (of ``walk_steps``; a family's goals count only the plants it walks).
    """
    cfg = config or QualityConfig()
    st = _setting(env_kwargs)
    common = dict(epsilon=st["epsilon"], a=st["a"], agent_period=st["agent_period"],
                  torque_limit=st["torque_limit"], plant=st["plant"], law=st["law"])
    rp = rollout(st["gait"], st["scale"], steps=cfg.walk_steps, measure=True, hold=hold, action=action,
                 base=st["base"], **common)
    re, ro = _references(st, cfg.walk_steps, references)
    out: dict[str, Any] = {"setting": st, "walk": {"steps": rp.steps, "stop_reason": rp.stop_reason,
                                                   "of": cfg.walk_steps}}
    out["loss"] = float(rp.loss.mean()) if rp.loss.size else None
    if re is not None:
        out["loss_exact"] = float(re.loss.mean()) if re.loss.size else None
        out["loss_ratio_exact"] = _ratio(out["loss"], out["loss_exact"])
        out["added_torque_rel_error"] = float(np.median(rp.du_rel)) if rp.du_rel.size else None
        out["alpha_rel_error"] = float(np.median(rp.alpha_rel)) if rp.alpha_rel.size else None
        out["beta_rel_error"] = float(np.median(rp.beta_rel)) if rp.beta_rel.size else None
    else:
        out.update(loss_exact=None, loss_ratio_exact=None, added_torque_rel_error=None,
                   alpha_rel_error=None, beta_rel_error=None)
    out["saturated_fraction"] = (float(np.mean(np.abs(rp.actions) > cfg.saturation_threshold))
                                 if rp.actions.size else None)
    out["mean_torque"], out["peak_torque"] = rp.mean_abs_torque, rp.peak_torque
    out["mean_torque_oracle"], out["peak_torque_oracle"] = ro.mean_abs_torque, ro.peak_torque
    out["oracle_walk_steps"] = int(ro.steps)  # of walk_steps: a fallen oracle is no reference of the goals
    out["mean_torque_ratio_oracle"] = _ratio(rp.mean_abs_torque, ro.mean_abs_torque)
    out["peak_torque_ratio_oracle"] = _ratio(rp.peak_torque, ro.peak_torque)
    out["rms_y"], out["rms_y_oracle"] = rp.rms_y, ro.rms_y
    # a fall of either walk: no ratio (the reference's RMS of a fall is not the tracking the goal compares with)
    out["rms_y_ratio_oracle"] = (_ratio(rp.rms_y, ro.rms_y) if min(rp.steps, ro.steps) >= cfg.walk_steps
                                 else None)
    if st["law"] == "io":
        out["core_goals_met"] = bool(rp.steps >= cfg.walk_steps and all(
            out[k] is None or out[k] <= GOALS[k]
            for k in ("loss_ratio_exact", "saturated_fraction", "mean_torque_ratio_oracle",
                      "peak_torque_ratio_oracle", "added_torque_rel_error")))
    else:  # a model for the CLF-QP: issue 28's goal, tracking against the CLF-QP on the plant's model
        out["core_goals_met"] = bool(rp.steps >= cfg.walk_steps and out["rms_y_ratio_oracle"] is not None
                                     and out["rms_y_ratio_oracle"] <= QP_GOALS["rms_y_ratio_oracle"])
    return out


def quality(policy, config: QualityConfig | None = None, *, progress: Callable[[str], None] | None = None,
            plant=None) -> dict[str, Any]:
    """Measure a policy on its card's setting (see the module docstring for the keys).

    Parameters
    ----------
    policy : rl.policy.Policy or str
        A loaded policy, a shipped name or a ``.pt`` path.
    config : QualityConfig, optional
        Walk lengths and ladders.
    progress : callable (str) -> None, optional
        Called with a short line before each group of walks.
    plant : PlantSpec, str or dict, optional
        Measure on this plant (its uniform scale included) instead of the card's: any plant
        ``simulate --plant`` accepts. Beyond the uniform scale the exact correction is the
        plant's (u_IO on its model minus u_IO on the nominal one); with an actuator lag there is
        none (the loss keys are None) and the oracle is the reference. The scale ladder scales
        the plant's uniform scale, its other fields kept.

    Returns
    -------
    dict
        The keys of the module docstring, plus ``setting`` (what was measured), the references'
        own values (``loss_exact``, ``mean_torque_oracle``, ...), the ladders' rows and
        ``goals`` (each goal: the bound and whether it is met).
    """
    from .policy import load_policy

    cfg = config or QualityConfig()
    pol = load_policy(policy) if not hasattr(policy, "act") else policy
    say = progress or (lambda _m: None)
    kw = dict(pol.env_kwargs)
    if plant is not None:  # measure on another plant than the card's (rabbit_hzd.plant text, dict or spec)
        from rabbit_hzd.plant import parse_plant

        spec = parse_plant(plant)
        kw.pop("plant_family", None)
        kw.pop("plant_seed", None)
        kw["scale"], kw["plant"] = spec.scale, spec.text(scale=False)
    elif kw.get("plant_family") is not None:
        raise ValueError(f"the card of {pol.name!r} trains on a plant family ({kw['plant_family']}): rl quality "
                         "measures one plant; give it with --plant SPEC (quality over a family's plants is not "
                         "defined yet)")
    gait, scale = kw.get("gait", "nominal"), float(kw.get("scale", 1.0))
    limit = kw.get("torque_limit")
    common = dict(epsilon=float(kw.get("epsilon", 0.1)), a=float(kw.get("a", 0.9)),
                  agent_period=pol.agent_period, plant=kw.get("plant"), law=kw.get("law", "io"))
    act = dict(hold=lambda x: pol.hold(0.0, x), action=pol.act, base=pol.base, **common)

    say(f"walks of {cfg.walk_steps} steps from x+ (policy, exact correction, oracle)")
    out: dict[str, Any] = {"policy": pol.name}
    out.update(core_measures(act["hold"], pol.act, kw, cfg))
    say(f"torque-limit ladder ({len(cfg.torque_ladder)} limits, {cfg.ladder_steps} steps)")
    need = cfg.ladder_steps
    out["min_torque_limit"], out["torque_ladder"] = _min_walking(
        lambda lim: rollout(gait, scale, steps=need, torque_limit=lim, record=False, **act).steps,
        cfg.torque_ladder, need)
    out["oracle_min_torque_limit"], out["oracle_torque_ladder"] = _min_walking(
        lambda lim: rollout(gait, scale, steps=need, torque_limit=lim, record=False, **common).steps,
        cfg.torque_ladder, need)
    out["min_torque_limit_ratio_oracle"] = _ratio(out["min_torque_limit"], out["oracle_min_torque_limit"])

    say(f"scale ladder ({len(cfg.scale_ladder)} plants, {need} steps, torque limit {limit})")
    rows = [[s, rollout(gait, s, steps=need, torque_limit=limit, record=False, **act).steps]
            for s in cfg.scale_ladder]
    walked = [s for s, n in rows if n >= need]
    out["scale_ladder"] = rows
    out["scale_band"] = _band(walked, cfg.scale_ladder, scale)

    say(f"untrained gaits {', '.join(cfg.untrained_gaits)} ({cfg.untrained_steps} steps)")
    untrained = {}
    for g in cfg.untrained_gaits:
        if g == gait:
            continue
        rg = rollout(g, scale, steps=cfg.untrained_steps, torque_limit=limit, **act)
        og = rollout(g, scale, steps=cfg.untrained_steps, torque_limit=limit, **common)
        untrained[g] = {"steps": rg.steps, "of": cfg.untrained_steps, "stop_reason": rg.stop_reason,
                        "peak_torque": rg.peak_torque, "peak_torque_oracle": og.peak_torque,
                        "oracle_steps": og.steps,
                        "peak_torque_ratio_oracle": _ratio(rg.peak_torque, og.peak_torque)}
    out["untrained"] = untrained

    say(f"walks of 200 steps from x+ and {cfg.walking_perturbed} perturbed starts")
    from .walk_eval import walk_score

    score = walk_score(pol.act, dict(kw, v_noise=0.0), cfg.walking_perturbed)
    from rabbit_hzd.plant import parse_plant

    spec = parse_plant(out["setting"]["plant"], scale=scale)
    out["exact_correction"] = ("undefined: the plant's actuator lag (the oracle is the reference)"
                               if not spec.has_exact_correction else "none: the plant is the model"
                               if spec.is_nominal else "uniform scale" if spec.is_uniform else "the plant's")
    out["walking"] = {"walked": score["walked"], "reasons": score["reasons"],
                      "success": bool(score["success"])}
    out["goals"] = _goals(out)
    return out


def _band(walked: list[float], ladder: Sequence[float], scale: float) -> dict[str, Any]:
    """The contiguous run of walked ladder scales around the training scale."""
    lad = list(ladder)
    ok = set(walked)
    if not ok:
        return {"walked": [], "low": None, "high": None, "contiguous": False}
    i0 = min(range(len(lad)), key=lambda i: abs(lad[i] - scale))
    if lad[i0] not in ok:
        return {"walked": sorted(ok), "low": None, "high": None, "contiguous": False}
    lo = hi = i0
    while lo > 0 and lad[lo - 1] in ok:
        lo -= 1
    while hi < len(lad) - 1 and lad[hi + 1] in ok:
        hi += 1
    return {"walked": sorted(ok), "low": lad[lo], "high": lad[hi],
            "contiguous": len(ok) == hi - lo + 1}


SCALE_BAND_GOALS = {1.5: (1.0, 3.0), 3.0: (1.5, 4.0)}
"""Issue 19's band of plant scales a policy trained at a scale must walk 50 steps on."""


def _goals(q: dict[str, Any]) -> dict[str, Any]:
    goals = {}
    for key, bound in GOALS.items():
        v = q.get(key)
        goals[key] = {"bound": bound, "value": v, "met": None if v is None else bool(v <= bound)}
    band = SCALE_BAND_GOALS.get(q["setting"]["scale"]) if not q["setting"].get("plant") else None
    if band is not None:
        b = q["scale_band"]
        met = bool(b["contiguous"] and b["low"] is not None and b["low"] <= band[0] and b["high"] >= band[1])
        goals["scale_band"] = {"bound": list(band), "value": [b["low"], b["high"]], "met": met}
    u = q.get("untrained", {}).get("rl_trajectory2")
    if q["setting"]["scale"] == 3.0 and not q["setting"].get("plant") and u is not None:  # the paper's claim
        met = bool(u["steps"] >= u["of"] and u["peak_torque_ratio_oracle"] is not None
                   and u["peak_torque_ratio_oracle"] <= 1.2)
        goals["untrained_rl_trajectory2"] = {"bound": "200 steps, peak <= 1.2 x the oracle's",
                                             "value": [u["steps"], u["peak_torque_ratio_oracle"]], "met": met}
    if q["setting"].get("law", "io") != "io":  # a model for the CLF-QP: issue 28's goal
        v = q.get("rms_y_ratio_oracle")
        goals["rms_y_ratio_oracle"] = {"bound": QP_GOALS["rms_y_ratio_oracle"], "value": v,
                                       "met": None if v is None else bool(v <= QP_GOALS["rms_y_ratio_oracle"])}
    w = q.get("walking")
    if w is not None:
        goals["walking"] = {"bound": "every start 200 steps", "value": w["walked"], "met": bool(w["success"])}
    return goals


def format_quality(q: dict[str, Any]) -> str:
    """A plain-text table of :func:`quality`'s result."""
    def f(v, fmt="{:.3g}"):
        return "n/a" if v is None else fmt.format(v)

    s = q["setting"]
    lines = [f"policy {q['policy']}: gait {s['gait']}, scale {s['scale']:g}, torque limit {s['torque_limit']}, "
             f"epsilon {s['epsilon']:g}, agent period {s['agent_period']:g} s",
             f"walk from x+: {q['walk']['steps']} of {q['walk']['of']} steps ({q['walk']['stop_reason']})"]
    rows = [("loss_ratio_exact", f(q["loss_ratio_exact"]), f"loss {f(q['loss'])} vs exact {f(q['loss_exact'])} "
                                                           "rad^2/s^4"),
            ("saturated_fraction", f(q["saturated_fraction"]), ""),
            ("mean_torque_ratio_oracle", f(q["mean_torque_ratio_oracle"]),
             f"{f(q['mean_torque'])} vs {f(q['mean_torque_oracle'])} N m"),
            ("peak_torque_ratio_oracle", f(q["peak_torque_ratio_oracle"]),
             f"{f(q['peak_torque'])} vs {f(q['peak_torque_oracle'])} N m"),
            ("min_torque_limit", f(q["min_torque_limit"], "{:g}"),
             f"oracle {f(q['oracle_min_torque_limit'], '{:g}')} N m"),
            ("scale_band", f"[{f(q['scale_band']['low'], '{:g}')}, {f(q['scale_band']['high'], '{:g}')}]",
             "contiguous" if q["scale_band"]["contiguous"] else "not contiguous"),
            ("added_torque_rel_error", f(q["added_torque_rel_error"]),
             f"alpha {f(q['alpha_rel_error'])}, beta {f(q['beta_rel_error'])} (information)"),
            ("rms_y_ratio_oracle", f(q.get("rms_y_ratio_oracle")),
             f"RMS ||y|| {f(q.get('rms_y'))} vs {f(q.get('rms_y_oracle'))} rad"
             + ("" if s.get("law", "io") != "io" else " (information)"))]
    w = q["walking"]
    rows.append(("walking", f"{sum(n >= 200 for n in w['walked'])}/{len(w['walked'])}",
                 "starts walked 200 steps: " + ", ".join(str(n) for n in w["walked"])))
    for g, u in q["untrained"].items():
        rows.append((f"untrained {g}", f"{u['steps']}/{u['of']}",
                     f"peak {f(u['peak_torque_ratio_oracle'])} x oracle ({u['stop_reason']})"))
    width = max(len(r[0]) for r in rows)
    for k, v, note in rows:
        goal = q["goals"].get(k)
        mark = "" if goal is None or goal["met"] is None else ("  ok" if goal["met"] else "  MISSED")
        lines.append(f"  {k:<{width}}  {v:>10}  {note}{mark}")
    return "\n".join(lines)


def to_json(q: dict[str, Any]) -> str:
    """JSON text of :func:`quality`'s result."""
    return json.dumps(q, indent=2)


def _config_dict(cfg: QualityConfig) -> dict:
    return asdict(cfg)
