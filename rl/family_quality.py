"""What a policy does on a family of plants: ``python -m rl quality POLICY --plants N --plant-seed S``.

N plants are drawn from a :class:`rabbit_hzd.plant.PlantFamily` (the card's ``plant_family``, or
``--plant-family``) with a seed; on each plant the policy, the policies named in ``--against``
and the references walk from the gait's x+ and from ``perturbed`` perturbed starts:

* ``oracle``: the IO controller on the plant's rigid-body parameters (no learned term);
* ``io``: the paper's original IO controller (the nominal model);
* ``clf-qp``: the torque-bounded RES-CLF-QP on the nominal model;
* ``adaptive-io``: the IO controller with the plant's mass scale estimated online by least
  squares from the loop's own output accelerations (:mod:`rabbit_hzd.adaptive`, no learning);
* ``adaptive-io-damping``: the same with the joint damping estimated and compensated too;
* ``adaptive-io-inertial``: the IO controller of the model whose nine inertial parameters, joint damping
  and motor lag are estimated online (:class:`rabbit_hzd.adaptive.AdaptiveInertial`);
* ``adaptive-io-inertial-s2``: the same started from a uniform scale of 2 (the middle of scales 1 to 4).

A controller *walks* a plant when it walks ``steps`` steps from every start (a fall from x+ skips
the perturbed starts).  On a 20-step walk from x+ the policies and the adaptive controller are also
measured against the plant's held exact correction (the loss in the paper's output metric, plants
without an actuator lag) and the oracle (peak |u|), and the policies' action saturation.

The measures (JSON keys relied on outside the package), for the policy at the top level and for
each ``--against`` policy and the adaptive references under ``against`` / ``adaptive_io`` /
``adaptive_io_damping`` / ``adaptive_io_inertial`` / ``adaptive_io_inertial_s2``:

===================================  ==========================================================
key                                  meaning
===================================  ==========================================================
walk_rate                            fraction of the plants it walks
walk_rate_where_oracle_walks         the same over the plants the oracle walks
oracle_walk_rate, io_walk_rate,      the references' walk rates (top level)
clf_qp_walk_rate
gait_oracle_walk_rate                the oracle on each plant's own gait (``gait_oracle``; absent without)
loss_ratio_exact_median / _p90       per plant, mean per-period ||v - ydd||^2 / the held exact
                                     correction's (20 steps from x+; plants without a lag)
peak_torque_ratio_oracle_median /    per plant, peak |u_i| / the oracle's (20 steps from x+;
_p90                                 plants where both walk them)
saturated_fraction                   fraction of action components with |a| > 0.99 (20 steps)
fall_causes                          per controller (top level: every controller by name), the plants it
                                     does not walk by the stop reason of their first fall
                                     (friction_cone, inadmissible_impact, torso_fell, ...)
added_references, added_against      the references and policies added to a saved result by
                                     :func:`add_reference` / :func:`add_against` (absent if none)
stops_added                          the controllers :func:`add_stops` walked again for the stop reasons
                                     of a result saved without them, and the walks that ended elsewhere
===================================  ==========================================================

Every ``--against`` policy walks in the policy's setting (gait, epsilon, a, agent period, torque limit) and
the IO law: another one is refused, not walked in a setting it was not trained for.
"""
from __future__ import annotations

import collections
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["FamilyQualityConfig", "family_quality", "plant_measures", "format_family_quality", "add_reference",
           "add_against",
           "add_stops", "MAX_PLANTS", "REFERENCES", "summarize", "UNCERTAIN_ROBOT", "ADAPTIVE", "GAIT_ORACLE"]

UNCERTAIN_ROBOT = ("scale=1:4,torso_scale=0.7:1.3,femur_scale=0.7:1.3,tibia_scale=0.7:1.3,"
                   "torso_com_shift=-0.05:0.05,payload_mass=0:5,joint_damping=0:2,actuator_lag=0:0.01")
"""Issue 27's family: a robot whose masses are known to a factor of 4 and each link to 30 %, its
torso COM to 5 cm, with a payload up to 5 kg, joint damping up to 2 N m s/rad and a motor lag up to
10 ms."""

MAX_PLANTS = 10_000
"""Largest ``--plants`` accepted (each plant is several 200-step walks per controller)."""

REFERENCES = ("oracle", "io", "clf-qp", "adaptive-io", "adaptive-io-damping", "adaptive-io-inertial",
              "adaptive-io-inertial-s2")
"""The reference controllers walked on every plant."""

ADAPTIVE = ("adaptive-io", "adaptive-io-damping", "adaptive-io-inertial", "adaptive-io-inertial-s2")
"""The references measured like a policy (the 20-step loss and torque keys), each under its own key."""


@dataclass(frozen=True)
class FamilyQualityConfig:
    """What :func:`family_quality` walks."""

    steps: int = 200
    """Steps a controller must walk from every start to walk a plant."""
    perturbed: int = 2
    """Perturbed starts besides x+ (std rl.walk_eval.PERTURB_EVAL)."""
    measure_steps: int = 20
    """Steps of the walk from x+ behind the loss, torque and saturation keys."""
    references: tuple[str, ...] = REFERENCES
    """The reference controllers walked (a subset of :data:`REFERENCES`)."""
    saturation_threshold: float = 0.99
    """|a| above which an action component counts as at the box bound."""
    controllers: tuple[str, ...] = ()
    """Other controllers walked on every plant, by name (``--against-controllers``: any name of the registry or
    a user's law ``module:attribute``), measured with :func:`controller_measures`."""
    engine: str = "rigid"
    """The engine of the walks: 'rigid' or 'mujoco' (MuJoCo's default contact and sensing). On MuJoCo only the
    walks are measured (the 20-step loss and torque keys are the rigid engine's rollouts: None)."""
    gait_oracle: bool = False
    """Also walk the ``gait-oracle``: the oracle on the plant's own gait (:func:`bezier_gaits.plant_gait.plant_gait`:
    the gait's request optimized on the plant's rigid-body model, cached), from its x+ and the same perturbations:
    the plant's own optimum beside one gait's friction margin.  Not a ceiling: the optimum rides its cones, and on
    16 validation plants it walked 13 where the oracle on ``family_trajectory1`` walked 16 (the module
    :mod:`bezier_gaits.plant_gait` says how)."""

    def __post_init__(self) -> None:
        from rabbit_hzd.walking import ENGINES

        if self.engine not in ENGINES:
            raise ValueError(f"FamilyQualityConfig.engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        for name in ("steps", "measure_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"FamilyQualityConfig.{name} must be a positive integer, got {v!r}")
        if isinstance(self.perturbed, bool) or not isinstance(self.perturbed, int) or not 0 <= self.perturbed <= 1000:
            raise ValueError(f"FamilyQualityConfig.perturbed must be an integer from 0 to 1000, got {self.perturbed!r}")
        refs = tuple(self.references)
        unknown = [r for r in refs if r not in REFERENCES]
        if unknown or "oracle" not in refs:
            raise ValueError(f"FamilyQualityConfig.references must include 'oracle' and be among {REFERENCES}, "
                             f"got {refs}")
        object.__setattr__(self, "references", refs)
        from rabbit_hzd.controllers import parse

        names = tuple(self.controllers)
        for n in names:
            if not isinstance(n, str):
                raise ValueError(f"FamilyQualityConfig.controllers holds names, got {type(n).__name__} (a "
                                 "Controller's name: str(c); a user's factory: its module:attribute)")
            parse(n)  # a bad name refused here, not in a worker
        again = sorted({n for n in names if names.count(n) > 1 or n in refs})
        if again:
            raise ValueError(f"FamilyQualityConfig.controllers: {', '.join(again)} is given twice or is a reference "
                             f"already measured ({', '.join(refs)})")
        object.__setattr__(self, "controllers", names)


def _policy_setting(pol) -> dict:
    kw = pol.env_kwargs
    lim = kw.get("torque_limit")
    return {"gait": kw.get("gait", "nominal"), "epsilon": float(kw.get("epsilon", 0.1)),
            "a": float(kw.get("a", 0.9)), "agent_period": float(pol.agent_period),
            "torque_limit": None if lim is None else float(np.max(lim))}


def _check_walkable(pol, setting: dict, who: str) -> None:
    """Refuse a policy the family walks would misread: another setting (gait, epsilon, a, agent period,
    torque limit) than ``setting``, or a correction of the CLF-QP (the walks run the IO law)."""
    if _policy_setting(pol) != setting:
        raise ValueError(f"{who}: {pol.name!r} walks in the setting {_policy_setting(pol)}, the measurement in "
                         f"{setting}: measure it with `rl quality {pol.name} --plants N` instead")
    law = pol.env_kwargs.get("law", "io")
    if law != "io":
        raise ValueError(f"{who}: {pol.name!r} is a model for the CLF-QP (law {law!r}); the family walks run the IO "
                         "law")


def _starts(loop, n_perturbed: int, seed: int, index: int) -> list[np.ndarray]:
    """x+ and the perturbed starts of plant ``index`` (seeded by the family seed and the index)."""
    from rabbit_hzd.states import perturb_post_impact

    from .walk_eval import PERTURB_EVAL

    out = [loop.gait.x_plus]
    for k in range(n_perturbed):
        rng = np.random.default_rng([int(seed), int(index), k])
        out.append(perturb_post_impact(loop.plant, loop.gait.x_plus, PERTURB_EVAL, rng))
    return out


def _walks(run: Callable[[np.ndarray], Any], starts: Sequence[np.ndarray], steps: int,
           stops: list[str] | None = None) -> list[int]:
    """Steps walked from each start (a fall from x+ ends the list there). ``run`` returns a
    :class:`~rabbit_hzd.simulator.SimulationResult`; ``stops`` (given) collects the stop reason of each start that
    falls."""
    walked = []
    for k, x0 in enumerate(starts):
        r = run(x0)
        n = int(r.steps_completed)
        walked.append(n)
        if n < steps and stops is not None:
            stops.append(str(r.stop_reason))
        if k == 0 and n < steps:
            break
    return walked


def _loop_factory(gait, spec, setting: dict, engine: str) -> Callable[..., Any]:
    """``loop_of(name, hold=None, base="io")``: the closed loop on plant ``spec`` of a reference by its core name
    (an adaptive one sampled at the agent period), or of a policy's held terms ``hold`` inside its ``base``, with the
    walks' epsilon, a, agent period and torque limit (``setting``)."""
    from dataclasses import replace

    from rabbit_hzd.controllers import (
        Controller,
        EstimatedModel,
        HeldCorrection,
        IOLaw,
        NominalModel,
        TorqueLimit,
        estimator_of_base,
        named_controller,
    )
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    lim, period = setting["torque_limit"], setting["agent_period"]
    common = dict(epsilon=setting["epsilon"], a=setting["a"], torque_limit=lim)
    dt = spec.rk4_step()

    def loop_of(name: str, hold=None, base: str = "io"):
        if hold is None:
            ctl = named_controller(name, **common)
            if ctl.adaptive is not None and not ctl.is_qp:  # (the CLF-QP's estimator samples with the QP)
                ctl = replace(ctl, model=EstimatedModel(replace(ctl.adaptive, period=period)))
        else:
            if base.startswith("adaptive-clf-qp"):  # (refused before: _check_walkable) not an IO estimator's
                raise ValueError(f"the family measure walks policies of the IO law; base {base!r} is the CLF-QP's")
            est = estimator_of_base(base, period)
            ctl = Controller(law=IOLaw(epsilon=setting["epsilon"], a=setting["a"]),
                             model=NominalModel() if est is None else EstimatedModel(est),
                             correction=HeldCorrection(hold, period, kind="rl", source=name), limit=TorqueLimit(lim))
        return build_closed_loop(gait, WalkConfig(plant=spec, controller=ctl, dt=dt, engine=engine))

    return loop_of


def plant_measures(spec, policies: dict[str, Any], setting: dict, config: FamilyQualityConfig, seed: int,
                   index: int) -> dict[str, Any]:
    """Every controller on one plant: steps walked from each start, and the 20-step measures.

    ``policies`` maps a name to a loaded :class:`rl.policy.Policy`; ``setting`` holds the gait,
    epsilon, a, the agent period and the torque limit of the walks (the main policy's card).
    """
    from dataclasses import replace

    from rabbit_hzd.adaptive import adaptive_hold
    from rabbit_hzd.controllers import named_controller
    from rabbit_hzd.gait import load_gait

    from .quality import EXACT, rollout

    cfg = config
    gait = load_gait(setting["gait"])
    lim, period = setting["torque_limit"], setting["agent_period"]
    common = dict(epsilon=setting["epsilon"], a=setting["a"], torque_limit=lim)
    dt = spec.rk4_step()
    loop_of = _loop_factory(gait, spec, setting, cfg.engine)
    ref_loop = loop_of("oracle")
    starts = _starts(ref_loop, cfg.perturbed, seed, index)
    row: dict[str, Any] = {"index": int(index), "plant": spec.text(), "controllers": {}, "engine": cfg.engine}

    def run_steps(loop):  # each run its own estimator, for adaptive-io (ClosedLoop.run_kwargs)
        def run(x0):
            return loop.run(x0, steps=cfg.steps, record=False)
        return run

    def walks(loop) -> dict[str, Any]:
        stops: list[str] = []
        walked = _walks(run_steps(loop), starts, cfg.steps, stops)
        return {"walked": walked, "walks": len(walked) == len(starts) and min(walked) >= cfg.steps, "stops": stops}

    for name in cfg.references:
        row["controllers"][name] = walks(loop_of(name))
    if cfg.gait_oracle:
        row["controllers"][GAIT_ORACLE] = _gait_oracle_walks(gait, spec, cfg, seed, index, dt, common)
    for name in cfg.controllers:  # others by name (a user's law too): walked like the references
        row["controllers"][name] = walks(loop_of(name))
    for name, pol in policies.items():
        row["controllers"][name] = walks(loop_of(name, hold=pol.hold, base=pol.base))

    if cfg.engine != "rigid":  # the measures below are the rigid engine's rollouts
        row["oracle_peak_torque"] = row["exact_loss"] = None
        return row
    # the 20-step measures from x+: the references (exact correction, oracle), then each corrected controller
    m = cfg.measure_steps
    meas = dict(epsilon=setting["epsilon"], a=setting["a"], agent_period=period, torque_limit=lim, plant=spec, dt=dt)
    oracle = rollout(gait, spec.scale, steps=m, **meas)
    exact = (rollout(gait, spec.scale, steps=m, hold=EXACT, **meas)
             if spec.has_exact_correction and not spec.is_nominal else None)
    row["oracle_peak_torque"] = oracle.peak_torque if oracle.steps >= m else None
    row["exact_loss"] = (float(exact.loss.mean()) if exact is not None and exact.loss.size and exact.steps >= m
                         else None)  # the reference must itself walk the measured steps
    nominal = loop_of("io").nominal
    corrected = {name: (None, None) for name in ADAPTIVE if name in cfg.references}
    corrected.update({name: (pol, pol.act) for name, pol in policies.items()})
    for name, (pol, act) in corrected.items():
        if pol is None:
            estimator = named_controller(name).adaptive
            assert estimator is not None  # ADAPTIVE holds the estimated-model references
            settings = replace(estimator, period=period)
            ad = adaptive_hold(nominal, period, lim, settings)
            r = rollout(gait, spec.scale, steps=m, hold=ad, timed=True, **meas)
        else:
            r = rollout(gait, spec.scale, steps=m, hold=lambda x, p=pol: p.hold(0.0, x), action=act, base=pol.base,
                        **meas)
        loss = float(r.loss.mean()) if r.loss.size else None
        c = row["controllers"][name]
        c["walk_20"] = r.steps
        c["loss"] = loss
        c["loss_ratio_exact"] = (loss / row["exact_loss"] if loss is not None and row["exact_loss"]
                                 and r.steps >= m else None)
        c["peak_torque_ratio_oracle"] = (r.peak_torque / row["oracle_peak_torque"]
                                         if row["oracle_peak_torque"] and r.steps >= m else None)
        if pol is not None:
            c["saturated_fraction"] = (float(np.mean(np.abs(r.actions) > cfg.saturation_threshold))
                                       if r.actions.size else None)
    for name in cfg.controllers:
        c = row["controllers"][name]
        c.update(controller_measures(loop_of(name), m, nominal, ref_loop.oracle))
        c["loss_ratio_exact"] = (c["loss"] / row["exact_loss"] if c["loss"] is not None and row["exact_loss"]
                                 else None)
        c["peak_torque_ratio_oracle"] = (c["peak_torque"] / row["oracle_peak_torque"]
                                         if c["peak_torque"] is not None and row["oracle_peak_torque"] else None)
    return row


GAIT_ORACLE = "gait-oracle"
"""The name of :attr:`FamilyQualityConfig.gait_oracle`'s walks in the rows."""


def _gait_oracle_walks(gait, spec, cfg: FamilyQualityConfig, seed: int, index: int, dt: float,
                       common: dict[str, Any]) -> dict[str, Any]:
    """The oracle on the plant's own gait (the lag kept on the plant), from its x+ and the perturbations of
    :func:`_starts`, with the walks' epsilon, a and torque limit (``common``, the oracle reference's); a plant
    for which IPOPT finds no gait does not walk (stop ``gait_optimization_failed``)."""
    from bezier_gaits.optimizer import GaitOptimizationError
    from bezier_gaits.plant_gait import plant_gait
    from rabbit_hzd.controllers import named_controller
    from rabbit_hzd.plant import PlantSpec
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    try:
        own = plant_gait(gait, spec)
    except GaitOptimizationError:
        return {"walked": [0], "walks": False, "stops": ["gait_optimization_failed"]}
    loop = build_closed_loop(own, WalkConfig(plant=PlantSpec(actuator_lag=spec.actuator_lag), dt=dt,
                                             controller=named_controller("oracle", **common), engine=cfg.engine))
    stops: list[str] = []
    walked = _walks(lambda x0: loop.run(x0, steps=cfg.steps, record=False), _starts(loop, cfg.perturbed, seed, index),
                    cfg.steps, stops)
    return {"walked": walked, "walks": min(walked) >= cfg.steps and len(walked) == cfg.perturbed + 1, "stops": stops}


def controller_measures(loop, steps: int, nominal, oracle) -> dict[str, Any]:
    """A controller's 20-step measures from x+ without its own outputs: steps walked (``walk_20``), the peak
    |u_i| that reached the plant [N m], and the linearization loss the nominal IO controller's virtual input
    asks, ``mean ||v_nominal(x) - ydd||^2`` [rad^2/s^4], with ``ydd = L_f^2 y + L_gL_f y u`` on the plant's own
    rigid-body model (``oracle``) at every recorded sample (the time mean by the trapezoid rule). ``loss``
    and ``peak_torque`` are None unless it walks every step."""
    res = loop.run(steps=steps, record=True)
    out: dict[str, Any] = {"walk_20": int(res.steps_completed), "loss": None, "peak_torque": None}
    if res.steps_completed < steps or len(res.t) < 2:
        return out
    x = res.x_local
    e = np.empty(len(res.t))
    for k in range(len(res.t)):
        ev_p = oracle.evaluate(x[k][:14])
        ydd = ev_p["Lf2y"] + ev_p["LgLfy"] @ res.u[k]
        d = nominal.evaluate(x[k][:14])["v"] - ydd
        e[k] = float(d @ d)
    t = res.t
    out["loss"] = float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(t)) / (t[-1] - t[0]))
    out["peak_torque"] = float(np.abs(res.u).max())
    return out


def _worker_init() -> None:
    from rabbit_hzd.processes import die_with_parent

    die_with_parent()


def _plant_task(args) -> dict:
    spec, names, setting, config, seed, index = args
    from rabbit_hzd.plant import parse_plant

    from .policy import load_policy

    pols = {n: load_policy(p) for n, p in names.items()}
    config = dict(config, references=tuple(config["references"]))
    return plant_measures(parse_plant(spec), pols, setting, FamilyQualityConfig(**config), seed, index)


def _measure_plants(tasks: list, workers: int, progress: Callable[[str], None] | None,
                    label: Callable[[int], str], task: Callable[[Any], Any] | None = None) -> list[Any]:
    """``task`` (default :func:`_plant_task`) of each task, in order, here (one worker or one task) or in spawned
    worker processes; ``progress(label(i))`` after each."""
    say = progress or (lambda _m: None)
    fn = task or _plant_task
    rows: list[Any] = []
    if workers == 1 or len(tasks) < 2:
        for i, t in enumerate(tasks):
            rows.append(fn(t))
            say(label(i))
        return rows
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                             initializer=_worker_init) as ex:
        for i, r in enumerate(ex.map(fn, tasks)):
            rows.append(r)
            say(label(i))
    return rows


def _quantile(values: list[float], q: float) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.quantile(v, q)) if v else None


def summarize(rows: list[dict], name: str, oracle: str = "oracle") -> dict[str, Any]:
    """The family keys of one controller over the plant rows."""
    walks = [r["controllers"][name]["walks"] for r in rows]
    where = [r["controllers"][name]["walks"] for r in rows if r["controllers"][oracle]["walks"]]
    causes = collections.Counter(r["controllers"][name]["stops"][0] for r in rows
                                 if not r["controllers"][name]["walks"] and r["controllers"][name].get("stops"))
    out: dict[str, Any] = {"walk_rate": float(np.mean(walks)) if walks else None,
                           "walk_rate_where_oracle_walks": float(np.mean(where)) if where else None,
                           "plants_where_oracle_walks": len(where),
                           "fall_causes": dict(sorted(causes.items(), key=lambda kv: (-kv[1], kv[0])))}
    c0 = rows[0]["controllers"][name] if rows else {}
    if "loss_ratio_exact" in c0:
        lr = [r["controllers"][name]["loss_ratio_exact"] for r in rows]
        pk = [r["controllers"][name]["peak_torque_ratio_oracle"] for r in rows]
        out.update(loss_ratio_exact_median=_quantile(lr, 0.5), loss_ratio_exact_p90=_quantile(lr, 0.9),
                   peak_torque_ratio_oracle_median=_quantile(pk, 0.5), peak_torque_ratio_oracle_p90=_quantile(pk, 0.9),
                   loss_plants=sum(v is not None for v in lr), peak_plants=sum(v is not None for v in pk))
    if "saturated_fraction" in c0:
        sf = [r["controllers"][name]["saturated_fraction"] for r in rows
              if r["controllers"][name]["saturated_fraction"] is not None]
        out["saturated_fraction"] = float(np.mean(sf)) if sf else None
    return out


def family_quality(policy, *, plants: int, plant_seed: int, family=None, against: Sequence[str] = (),
                   config: FamilyQualityConfig | None = None, workers: int = 1,
                   progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Measure a policy (and ``against``) with the references on ``plants`` plants of a family.

    Parameters
    ----------
    policy : str
        A shipped policy name or a ``.pt`` path (workers load it by name).
    plants, plant_seed : int
        How many plants, drawn by :meth:`rabbit_hzd.plant.PlantFamily.sample` with this seed.
    family : PlantFamily, str or dict, optional
        The family (default: the card's ``plant_family``).
    against : sequence of str
        Other policies measured on the same plants and starts.
    config : FamilyQualityConfig, optional
    workers : int
        Worker processes (1: this process).
    """
    from rabbit_hzd.plant import parse_plant_family

    from .policy import load_policy

    cfg = config or FamilyQualityConfig()
    if isinstance(plants, bool) or not isinstance(plants, int) or not 1 <= plants <= MAX_PLANTS:
        raise ValueError(f"plants must be an integer from 1 to {MAX_PLANTS}, got {plants!r}")
    if isinstance(plant_seed, bool) or not isinstance(plant_seed, int) or plant_seed < 0:
        raise ValueError(f"plant_seed must be a non-negative integer, got {plant_seed!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 64:
        raise ValueError(f"workers must be an integer from 1 to 64, got {workers!r}")
    pol = load_policy(policy)
    if family is None:
        family = pol.env_kwargs.get("plant_family")
        if family is None:
            raise ValueError(f"the card of {pol.name!r} names no plant family: give one (--plant-family FAMILY)")
    fam = parse_plant_family(family)
    names = {pol.name: str(policy)}
    setting = _policy_setting(pol)
    _check_walkable(pol, setting, "the policy")
    for other in against:
        p = load_policy(other)
        if p.name in names:
            raise ValueError(f"--against {other!r}: {p.name!r} is measured already")
        _check_walkable(p, setting, f"--against {other!r}")
        names[p.name] = str(other)
    specs = fam.sample(plants, plant_seed)
    tasks = [(s.to_dict(), names, setting, asdict(cfg), plant_seed, i) for i, s in enumerate(specs)]
    rows = _measure_plants(tasks, workers, progress, lambda i: f"plant {i + 1}/{len(tasks)}: {specs[i].text()}")
    out: dict[str, Any] = {"policy": pol.name, "family": fam.text(), "plants": plants, "plant_seed": plant_seed,
                           "setting": setting, "config": asdict(cfg)}
    out.update(summarize(rows, pol.name))
    for ref in cfg.references:
        if ref in ADAPTIVE:
            out[ref.replace("-", "_")] = summarize(rows, ref)
        else:
            out[ref.replace("-", "_") + "_walk_rate"] = summarize(rows, ref)["walk_rate"]
    if cfg.gait_oracle:
        out["gait_oracle_walk_rate"] = summarize(rows, GAIT_ORACLE)["walk_rate"]
    out["against"] = {n: summarize(rows, n) for n in names if n != pol.name}
    if cfg.controllers:
        out["against_controllers"] = {n: summarize(rows, n) for n in cfg.controllers}
    out["fall_causes"] = {n: summarize(rows, n)["fall_causes"] for n in rows[0]["controllers"]} if rows else {}
    out["rows"] = rows
    return out


def _saved_plants(q: dict[str, Any], who: str, workers: int):
    """The plant specs of a saved :func:`family_quality` result, after checking it is one."""
    from rabbit_hzd.plant import parse_plant_family

    rows = q.get("rows") or []
    if not rows:
        raise ValueError(f"{who}: the saved result has no rows (not an `rl quality --plants` result)")
    missing = [k for k in ("family", "plants", "plant_seed", "setting", "config") if k not in q]
    if missing or len(rows) != q.get("plants"):
        raise ValueError(f"{who}: the saved result lacks {missing} or has {len(rows)} rows for "
                         f"{q.get('plants')} plants")
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 64:
        raise ValueError(f"workers must be an integer from 1 to 64, got {workers!r}")
    return parse_plant_family(q["family"]).sample(int(q["plants"]), int(q["plant_seed"]))


def _merged(q: dict[str, Any], new: list[dict], name: str, who: str) -> dict[str, Any]:
    """A copy of ``q`` with controller ``name``'s entries of the rows ``new`` (measured with the oracle on the
    same plants and starts) added; the oracle's walks and the references' measures must be the saved ones."""
    out = json.loads(json.dumps(q))
    for row, r in zip(out["rows"], new):
        oracle_now = {k: v for k, v in r["controllers"]["oracle"].items() if k in row["controllers"]["oracle"]}
        for what, saved, now in (("plant", row["plant"], r["plant"]),
                                 ("oracle's walks", row["controllers"]["oracle"], oracle_now),
                                 ("held exact correction's loss", row.get("exact_loss"), r.get("exact_loss")),
                                 ("oracle's peak torque", row.get("oracle_peak_torque"), r.get("oracle_peak_torque"))):
            same = (saved == now if not isinstance(saved, float) or not isinstance(now, float)
                    else abs(saved - now) <= 1e-9 * max(1.0, abs(saved)))
            if not same:
                raise ValueError(f"{who}: plant {row['index']} ({row['plant']}): the {what} is {now!r} now, "
                                 f"the saved result says {saved!r}: not the same plants, starts or code")
        row["controllers"][name] = r["controllers"][name]
    return out


def add_reference(q: dict[str, Any], name: str, workers: int = 1,
                  progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Measure one more reference of :data:`REFERENCES` (or the :data:`GAIT_ORACLE`) on the plants and starts of a saved
    :func:`family_quality` result ``q`` and return the result with its rows and keys added (``q`` itself is
    not changed): what :func:`family_quality` with the reference in ``config.references`` gives, without
    walking the other controllers again.  The oracle is walked again and must walk as it did.

    Raises
    ------
    ValueError
        If ``name`` is no reference, is measured already, or the oracle's walks differ from the saved ones
        (another version of the code or of the plants).
    """
    own_gait = name == GAIT_ORACLE
    if not own_gait and (name not in REFERENCES or name == "oracle"):
        raise ValueError(f"add_reference: {name!r} is not one of the references {REFERENCES[1:]} or {GAIT_ORACLE!r}")
    specs = _saved_plants(q, "add_reference", workers)
    if name in q["rows"][0]["controllers"]:
        raise ValueError(f"add_reference: {name!r} is measured already")
    cfg = dict(q["config"], references=("oracle",) if own_gait else ("oracle", name), gait_oracle=own_gait)
    tasks: list[tuple[Any, ...]] = [(s.to_dict(), {}, q["setting"], cfg, int(q["plant_seed"]), i)
                                    for i, s in enumerate(specs)]
    new = _measure_plants(tasks, workers, progress, lambda i: f"{name}: plant {i + 1}/{len(tasks)}")
    out = _merged(q, new, name, "add_reference")
    if own_gait:
        out["config"]["gait_oracle"] = True
    else:
        out["config"]["references"] = list(out["config"]["references"]) + [name]
    out["added_references"] = list(out.get("added_references", [])) + [name]  # not of the original command
    key = name.replace("-", "_")
    if name in ADAPTIVE:
        out[key] = summarize(out["rows"], name)
    else:
        out[key + "_walk_rate"] = summarize(out["rows"], name)["walk_rate"]
    out["fall_causes"] = {n: summarize(out["rows"], n)["fall_causes"] for n in out["rows"][0]["controllers"]}
    return out


def add_against(q: dict[str, Any], policy: str, workers: int = 1,
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Measure one more policy (a shipped name or a ``.pt`` path) on the plants and starts of a saved
    :func:`family_quality` result ``q``, as its ``against`` policies are, and return the result with its rows
    and ``against`` entry added (``q`` itself is not changed): what ``--against`` with it gives, without
    walking the other controllers again.  The oracle is walked again and must walk as it did.

    Raises
    ------
    ValueError
        If the policy is measured already, its card's setting (gait, epsilon, a, agent period, torque limit)
        is not the saved result's, or the oracle's walks differ from the saved ones.
    """
    from .policy import load_policy

    specs = _saved_plants(q, "add_against", workers)
    pol = load_policy(policy)
    if pol.name in q["rows"][0]["controllers"]:
        raise ValueError(f"add_against: {pol.name!r} is measured already")
    _check_walkable(pol, q["setting"], "add_against")
    cfg = dict(q["config"], references=("oracle",))
    tasks = [(s.to_dict(), {pol.name: str(policy)}, q["setting"], cfg, int(q["plant_seed"]), i)
             for i, s in enumerate(specs)]
    new = _measure_plants(tasks, workers, progress, lambda i: f"{pol.name}: plant {i + 1}/{len(tasks)}")
    out = _merged(q, new, pol.name, "add_against")
    out["against"][pol.name] = summarize(out["rows"], pol.name)
    out["added_against"] = list(out.get("added_against", [])) + [pol.name]  # not of the original command
    out["fall_causes"] = {n: summarize(out["rows"], n)["fall_causes"] for n in out["rows"][0]["controllers"]}
    return out


def _stops_task(args) -> dict[str, dict[str, list]]:
    """Each named controller walked again on one plant from the starts it fell from: ``{name: {"stops": [...],
    "walked": [...]}}`` (the stop reason and the steps of each such start, in the order of :func:`_starts`)."""
    spec_d, entries, policies, setting, config, seed, index = args
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.plant import parse_plant

    from .policy import load_policy

    spec = parse_plant(spec_d)
    steps, engine = int(config["steps"]), str(config.get("engine", "rigid"))
    loop_of = _loop_factory(load_gait(setting["gait"]), spec, setting, engine)
    starts = _starts(loop_of("oracle"), int(config["perturbed"]), seed, index)
    out: dict[str, dict[str, list]] = {}
    for name, walked in entries.items():
        if name in policies:
            pol = load_policy(policies[name])
            loop = loop_of(name, hold=pol.hold, base=pol.base)
        else:
            loop = loop_of(name)
        stops: list[str] = []
        now: list[int] = []
        for k, n in enumerate(walked):
            if n >= steps:
                continue
            r = loop.run(starts[k], steps=steps, record=False)
            now.append(int(r.steps_completed))
            stops.append(str(r.stop_reason))
        out[name] = {"stops": stops, "walked": now}
    return out


def add_stops(q: dict[str, Any], workers: int = 1, progress: Callable[[str], None] | None = None,
              policies: dict[str, str] | None = None) -> dict[str, Any]:
    """The stop reasons of a saved :func:`family_quality` result measured before its rows carried them: every
    controller entry without ``stops`` gets them, by walking the controller again on the plant from each start it
    fell from (the walks it finished need none), and every ``fall_causes`` (the top level's and each controller
    summary's) is counted from them; ``q`` itself is not changed.

    Each walk again must end where the saved one did (its steps). One that ends elsewhere is a sign of other code
    than the saved result's: its entry keeps empty ``stops`` (it is not counted as a cause) and gets
    ``stops_differ`` (the steps and stop reasons now), and the result's ``stops_added`` lists it beside the
    controllers walked again.

    Parameters
    ----------
    q : dict
        A saved :func:`family_quality` result.
    workers : int
        Worker processes (one plant a task).
    progress : callable (str) -> None, optional
        Called after each plant.
    policies : dict, optional
        The file (or shipped name) of each policy of the rows, by its name there; the default is the name itself
        (a shipped policy's). Each is loaded once here and must walk in the result's setting.

    Raises
    ------
    ValueError
        If ``q`` is no saved result, its plants are not the ones its family and seed draw, every entry carries its
        stops already, a controller without stops is none of its references or policies, or a policy does not load
        or walk in the result's setting.
    """
    from .policy import PolicyError, load_policy

    specs = _saved_plants(q, "add_stops", workers)
    for row, spec in zip(q["rows"], specs):
        if spec.text() != row["plant"]:
            raise ValueError(f"add_stops: plant {row['index']} is {row['plant']!r} in the saved result, "
                             f"{spec.text()!r} drawn now: not the same family, seed or code")
    if all("stops" in c for r in q["rows"] for c in r["controllers"].values()):
        raise ValueError("add_stops: every controller entry of the saved result carries its stops already")
    names = [q["policy"], *q.get("against", {})]
    sources = {n: str((policies or {}).get(n, n)) for n in names}
    falling = {n for r in q["rows"] for n, c in r["controllers"].items() if "stops" not in c and not c["walks"]}
    for name in sorted(falling & set(names)):  # loaded and checked once, before any walk
        try:
            _check_walkable(load_policy(sources[name]), q["setting"], "add_stops")
        except PolicyError as exc:
            raise ValueError(f"add_stops: policy {name!r} of the rows: {exc} (give its file with "
                             "policies={name: path})") from None
    known = set(REFERENCES) | set(names) | set(q["config"].get("controllers", []))
    unknown = sorted(falling - known)
    if unknown:
        raise ValueError(f"add_stops: {unknown} without stops are no references or policies of the saved result")
    tasks, where = [], []
    for i, (row, spec) in enumerate(zip(q["rows"], specs)):
        entries = {n: list(c["walked"]) for n, c in row["controllers"].items() if "stops" not in c and not c["walks"]}
        if entries:
            tasks.append((spec.to_dict(), entries, {n: sources[n] for n in entries if n in sources}, q["setting"],
                          dict(q["config"]), int(q["plant_seed"]), i))
            where.append(i)
    found = _measure_plants(tasks, workers, progress, lambda k: f"stops: plant {where[k] + 1} ({k + 1}/{len(tasks)})",
                            task=_stops_task)
    out = json.loads(json.dumps(q))
    walked_again: set[str] = set()
    differ = []
    for i, got in zip(where, found):
        for name, again in got.items():
            c = out["rows"][i]["controllers"][name]
            walked_again.add(name)
            saved = [n for n in c["walked"] if n < int(q["config"]["steps"])]
            if again["walked"] == saved:
                c["stops"] = again["stops"]
            else:
                c["stops"] = []
                c["stops_differ"] = again
                differ.append({"plant": i, "controller": name, "saved": saved, "now": again["walked"]})
    for row in out["rows"]:
        for c in row["controllers"].values():
            c.setdefault("stops", [])  # a controller that walks the plant has no stop
    out["stops_added"] = {"controllers": sorted(walked_again), "differ": differ}
    out["fall_causes"] = {n: summarize(out["rows"], n)["fall_causes"] for n in out["rows"][0]["controllers"]}
    for name, summary in out.get("against", {}).items():
        summary["fall_causes"] = out["fall_causes"][name]
    for name in ADAPTIVE:
        key = name.replace("-", "_")
        if isinstance(out.get(key), dict) and name in out["fall_causes"]:
            out[key]["fall_causes"] = out["fall_causes"][name]
    return out


def format_family_quality(q: dict[str, Any]) -> str:
    """A plain-text table of :func:`family_quality`'s result (one line per controller)."""
    def f(v):
        return "n/a" if v is None else f"{v:.3g}"

    lines = [f"policy {q['policy']} on {q['plants']} plants of {q['family']} (seed {q['plant_seed']}), "
             f"{q['config']['steps']} steps from x+ and {q['config']['perturbed']} perturbed starts"]
    head = ("controller", "walk rate", "where oracle walks", "loss/exact med", "p90", "peak/oracle med", "p90",
            "saturated")
    table = []
    for name, s in [(q["policy"], q)] + list(q["against"].items()) + [
            (ref, q[ref.replace("-", "_")]) for ref in ADAPTIVE if ref.replace("-", "_") in q] + list(
            q.get("against_controllers", {}).items()):
        table.append((name, f(s["walk_rate"]), f(s["walk_rate_where_oracle_walks"]),
                      f(s.get("loss_ratio_exact_median")), f(s.get("loss_ratio_exact_p90")),
                      f(s.get("peak_torque_ratio_oracle_median")), f(s.get("peak_torque_ratio_oracle_p90")),
                      f(s.get("saturated_fraction"))))
    for ref in ("oracle", GAIT_ORACLE, "io", "clf-qp"):
        key = ref.replace("-", "_") + "_walk_rate"
        if key in q:
            table.append((ref, f(q[key]), "", "", "", "", "", ""))
    widths = [max(len(r[i]) for r in [head] + table) for i in range(len(head))]
    for r in [head] + table:
        lines.append("  " + "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))))
    causes = q.get("fall_causes") or {}
    if causes:
        lines.append("  falls (the first stop reason on each plant not walked):")
        width = max(len(n) for n in causes)
        for name, c in causes.items():
            lines.append(f"    {name.ljust(width)}  " + (", ".join(f"{k} {v}" for k, v in c.items()) or "none"))
    return "\n".join(lines)


def to_json(q: dict[str, Any]) -> str:
    """JSON text of :func:`family_quality`'s result."""
    return json.dumps(q)
