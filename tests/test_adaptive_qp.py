"""The CLF-QP on an estimated model (rabbit_hzd.adaptive_qp, adaptive-clf-qp...): its estimate, its tracking against the
QP on the plant's model, its names and its refusals."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rabbit_hzd.adaptive import AdaptiveSettings
from rabbit_hzd.adaptive_qp import AdaptiveQp
from rabbit_hzd.clf_qp import ClfQpSettings
from rabbit_hzd.controllers import (
    COMPOSITION_RULES,
    Controller,
    ControllerDefinitionError,
    EstimatedModel,
    QpLaw,
    TorqueLimit,
    parse,
)
from rabbit_hzd.gait import load_gait
from rabbit_hzd.plant import PlantSpec
from rabbit_hzd.walking import WalkConfig, build_closed_loop

GAIT = "rl_trajectory1"
NAMES = ("adaptive-clf-qp", "adaptive-clf-qp-contact", "adaptive-clf-qp-damping", "adaptive-clf-qp-damping-contact")


def _run(name: str, plant: PlantSpec, steps: int):
    """A walk of ``name`` on ``plant`` and the estimator that ran it."""
    loop = build_closed_loop(load_gait(GAIT), WalkConfig(controller=parse(name), plant=plant, steps=steps))
    kw = loop.run_kwargs()
    res = loop.run(**kw)
    return loop.report(res), kw["hold"]


def test_the_estimate_is_the_plants_scale_and_the_qp_tracks_as_the_qp_on_the_plants_model():
    """Fitted to the torques the QP applied, the mass scale of a uniform plant is found to 1e-3 within a step, and
    the QP on it tracks as the QP on the plant's model: RMS ||y|| over 3 steps within 10 % (1.07 measured, the first
    step's transient included; issue 42 item 6's goal is 1.5x; docs/qp_range.md: 20 steps on scales 2-3.5 at
    140-170 N m)."""
    steps, scale = 3, 3.0
    rep, hold = _run("adaptive-clf-qp-contact@limit=155", PlantSpec(scale=scale), steps)
    oracle = build_closed_loop(load_gait(GAIT), WalkConfig(controller=parse("clf-qp-oracle-contact@limit=155"),
                                                           plant=PlantSpec(scale=scale), steps=steps))
    ro = oracle.report(oracle.run())
    assert rep.steps_completed == ro.steps_completed == steps
    assert hold.scale == pytest.approx(scale, abs=1e-3) and hold.updates > 1000
    step1 = next(s for t, s in hold.history if t > 0.45)  # after the first step
    assert step1 == pytest.approx(scale, abs=1e-3)
    ratio = rep.tracking_error_over(steps) / ro.tracking_error_over(steps)
    assert 0.95 <= ratio <= 1.1, ratio


def test_the_io_estimators_torque_would_bias_it():
    """Why the regression takes the QP's torque: the IO controller's estimator (which assumes the saturated IO
    torque) read as the QP's model, sampled at the same 1 ms, settles elsewhere on a torque-limited plant (2.94
    after 2 steps of scale 3 at 140 N m; 2.86 after 8, where that QP fell, 4 steps before the QP on the plant's
    model)."""
    from rabbit_hzd.adaptive import adaptive_hold
    from rabbit_hzd.controller import IOController
    from rabbit_hzd.controllers import HeldCorrection
    from rabbit_hzd.params import RabbitParams

    gait = load_gait(GAIT)
    est = adaptive_hold(IOController(gait, RabbitParams(), correction=True), 0.001, 140.0,
                        AdaptiveSettings(period=0.001))
    c = Controller(law=QpLaw(ClfQpSettings(contact=True)), correction=HeldCorrection(est, 0.001, kind="est"),
                   limit=TorqueLimit(140.0))
    loop = build_closed_loop(gait, WalkConfig(controller=c, plant=PlantSpec(scale=3.0), steps=2))
    loop.run()
    _, ours = _run("adaptive-clf-qp-contact@limit=140", PlantSpec(scale=3.0), 2)
    assert abs(ours.scale - 3.0) < 1e-3 and abs(est.scale - 3.0) > 0.03, est.scale


def test_the_damping_is_estimated_and_in_the_qps_model():
    """On a plant of scale 2 with joint damping 1 N m s/rad, -damping finds both (to 2 %) and the QP walks; without
    it, the damping is read as a larger scale."""
    rep, hold = _run("adaptive-clf-qp-damping", PlantSpec(scale=2.0, joint_damping=1.0), 2)
    assert rep.steps_completed == 2
    assert hold.scale == pytest.approx(2.0, rel=0.02) and hold.damping == pytest.approx(1.0, rel=0.02)
    _, plain = _run("adaptive-clf-qp", PlantSpec(scale=2.0, joint_damping=1.0), 2)
    assert plain.damping == 0.0 and abs(plain.scale - 2.0) > abs(hold.scale - 2.0)


def test_a_new_walk_starts_from_the_prior():
    """The hold of a loop is reused across runs (a sweep's): a walk that starts again resets the estimate."""
    loop = build_closed_loop(load_gait(GAIT), WalkConfig(controller=parse("adaptive-clf-qp"),
                                                         plant=PlantSpec(scale=2.0), steps=1))
    kw = loop.run_kwargs()
    loop.run(**kw)
    hold = kw["hold"]
    assert hold.scale == pytest.approx(2.0, abs=1e-3)
    first = hold(0.0, loop.gait.x_plus)  # time went back: a new walk
    assert hold.scale == 1.0 and hold.updates == 0 and np.allclose(first, 0.0)


@pytest.mark.parametrize("name", NAMES)
def test_the_names_round_trip_and_the_estimator_samples_with_the_qp(name):
    c = parse(name)
    assert str(c) == name and parse(str(c)) == c and isinstance(c.model, EstimatedModel)
    assert c.adaptive.period == c.clf.period == 0.001 and c.adaptive.damping == ("damping" in name)
    assert c.clf.contact == name.endswith("-contact")
    d = parse(f"{name}@limit=140,qp.period=0.002,est.forgetting=0.9")
    assert d.adaptive.period == 0.002 and d.adaptive.forgetting == 0.9
    assert parse(str(d)) == d and str(d) == f"{name}@limit=140,qp.period=0.002,est.forgetting=0.9"


@settings(max_examples=60, deadline=None)
@given(st.booleans(), st.booleans(), st.floats(1e-4, 0.05), st.floats(0.5, 1.0),
       st.one_of(st.none(), st.floats(1, 500)))
def test_every_qp_on_an_estimated_model_round_trips(contact, damping, period, forgetting, limit):
    c = Controller(law=QpLaw(ClfQpSettings(contact=contact, period=period)),
                   model=EstimatedModel(AdaptiveSettings(period=period, damping=damping, forgetting=forgetting)),
                   limit=TorqueLimit(limit))
    assert parse(str(c)) == c and str(parse(str(c))) == str(c)


@pytest.mark.parametrize("text", ["adaptive-clf-qp@est.period=0.01", "adaptive-clf-qp@qp.solver=osqp"])
def test_what_the_qp_on_an_estimated_model_refuses(text):
    """Each refusal by its own condition: the rule holds with that one part changed back."""
    with pytest.raises(ControllerDefinitionError, match="an estimated model runs the IO law, or the CLF-QP"):
        parse(text)
    fixed = {"adaptive-clf-qp@est.period=0.01": "adaptive-clf-qp@est.period=0.001",
             "adaptive-clf-qp@qp.solver=osqp": "adaptive-clf-qp"}
    assert parse(fixed[text]) == parse("adaptive-clf-qp")


def test_a_held_correction_inside_it_is_sampled_with_the_qp():
    from rabbit_hzd.controllers import HeldCorrection

    c = parse("adaptive-clf-qp-contact")
    ok = Controller(law=c.law, model=c.model, correction=HeldCorrection(lambda t, x: np.zeros(20), 0.001, kind="rl"))
    assert ok.name == "adaptive-clf-qp-contact+rl"
    for held in (HeldCorrection(lambda t, x: np.zeros(20), 0.01, kind="rl"),
                 HeldCorrection(lambda t, x: np.zeros(20), 0.001, kind="rl", v_offset=True)):
        with pytest.raises(ControllerDefinitionError, match="a correction .+rl:POLICY. only one held at that period"):
            Controller(law=c.law, model=c.model, correction=held)
    # a shipped policy of the IO law is no model for it
    with pytest.raises(ControllerDefinitionError, match="needs law 'clf-qp', base 'adaptive-clf-qp'"):
        build_closed_loop(load_gait(GAIT), WalkConfig(controller=parse("adaptive-clf-qp+rl:scale3")))


def test_the_rules_other_conditions_and_options():
    from dataclasses import replace

    rule = next(f for t, f in COMPOSITION_RULES if t.startswith("an estimated model"))
    good = parse("adaptive-clf-qp")
    assert rule(good)
    for model in (AdaptiveSettings(period=0.001, parameters="inertial", damping=True),
                  AdaptiveSettings(period=0.001, observe=True)):
        with pytest.raises(ControllerDefinitionError, match="an estimated model runs the IO law, or the CLF-QP"):
            replace(good, model=EstimatedModel(model))
    with pytest.raises(ControllerDefinitionError, match="unknown option 'est.initial_scale'"):
        parse("adaptive-clf-qp@est.initial_scale=2")
    # a new QP period carries the estimator's (as a name's qp.period does)
    c = good.with_options(clf=ClfQpSettings(period=0.002))
    assert c.adaptive.period == c.clf.period == 0.002 and parse(str(c)) == c


def test_the_hold_refuses_an_estimator_of_another_period_or_kind():
    from rabbit_hzd.clf_qp import ClfQp
    from rabbit_hzd.controller import IOController
    from rabbit_hzd.params import RabbitParams

    qp = ClfQp(IOController(load_gait(GAIT), RabbitParams()))
    with pytest.raises(ValueError, match="the QP's 0.001 s"):
        AdaptiveQp(qp, None, 0.6, AdaptiveSettings(period=0.01))
    with pytest.raises(ValueError, match="parameters='scale'"):
        AdaptiveQp(qp, None, 0.6, AdaptiveSettings(period=0.001, parameters="inertial", damping=True))


def test_the_poincare_analysis_refuses_it_and_the_io_law_is_no_base_for_it():
    """Its estimate is carried from step to step (no return map of the state alone); RabbitIO-v0 takes it as a base
    only under a CLF-QP law."""
    from rl.rabbit_env import RabbitIOEnv

    with pytest.raises(ValueError, match="takes a CLF-QP law"):
        RabbitIOEnv(base="adaptive-clf-qp")
    from poincare.rabbit import analyze_gait

    with pytest.raises(ValueError, match="adaptive-clf-qp .an estimated model. carries its estimate"):
        analyze_gait(load_gait(GAIT), WalkConfig(controller=parse("adaptive-clf-qp")))


def test_the_family_measure_walks_it_at_the_qps_period():
    """rl quality --against-controllers adaptive-clf-qp...: the family measure's loops sample an IO estimator at the
    agent period, and leave the CLF-QP's at the QP's (its rule refuses another)."""
    from rl.family_quality import _loop_factory

    setting = {"torque_limit": 155.0, "agent_period": 0.01, "epsilon": 0.1, "a": 0.9}
    loop_of = _loop_factory(load_gait(GAIT), PlantSpec(scale=2.0), setting, "rigid")
    qp, io = loop_of("adaptive-clf-qp-contact"), loop_of("adaptive-io")
    assert qp.config.controller.adaptive.period == 0.001 and io.config.controller.adaptive.period == 0.01
    assert qp.config.controller.torque_limit == 155.0


def test_the_environment_learns_inside_the_qps_estimated_model():
    """RabbitIO-v0(law='clf-qp-contact', base='adaptive-clf-qp-damping', agent_period=0.001): the agent's correction
    is composed inside the estimated model (a correction of the plant divided by its estimated scale); with the zero
    action it walks as adaptive-clf-qp-damping-contact does (the same estimates, the same impact times)."""
    from rl.rabbit_env import RabbitIOEnv

    kw = dict(gait=GAIT, scale=2.5, torque_limit=155.0, law="clf-qp-contact", base="adaptive-clf-qp-damping",
              agent_period=0.001, dt=0.001, episode="walk", max_steps=1, init_noise=0.0, loss_metric="torque")
    env = RabbitIOEnv(**kw)
    env.reset(seed=0, options={"x0": env.gait.x_plus})
    while True:
        _, _, term, trunc, info = env.step(np.zeros(20, np.float32))
        if term or trunc:
            break
    assert info["steps"] == 1
    rep, hold = _run("adaptive-clf-qp-damping-contact@limit=155", PlantSpec(scale=2.5), 1)
    assert env._stepper.t == pytest.approx(rep.result.t[-1], abs=1e-12)
    assert env._adaptive.scale == pytest.approx(hold.scale, abs=1e-9) and abs(hold.scale - 2.5) < 1e-3
    assert env._adaptive.damping == pytest.approx(hold.damping, abs=1e-9)
    # an inner correction enters scaled by the estimate
    w0 = env._adaptive.compose(env._stepper.t + 0.001, env._stepper.x[:14], None)
    wi = np.full(20, 1e-3)
    w1 = env._adaptive.compose(env._stepper.t + 0.001, env._stepper.x[:14], wi)  # (a period shorter: no update)
    np.testing.assert_allclose(w1 - w0, env._adaptive.scale * wi, atol=1e-12)
    for bad, match in ((dict(kw, law="io"), "takes a CLF-QP law"), (dict(kw, agent_period=0.01), "the QP's period"),
                       (dict(kw, base="adaptive-clf-qp-contact"), "the law gives the contact rows")):
        with pytest.raises(ValueError, match=match):
            RabbitIOEnv(**bad)


def _qp_policy(tmp_path, **env_kw):
    """A small random policy trained (nominally) inside the CLF-QP's estimated model: its card's law, base, period."""
    from rl.ddpg import DDPGAgent, DDPGConfig
    from rl.policy import save_policy
    from rl.rabbit_env import RabbitIOEnv

    kw = dict(gait=GAIT, law="clf-qp-contact", base="adaptive-clf-qp-damping", agent_period=0.001, dt=0.001,
              loss_metric="torque", init_noise=0.0, episode="walk", max_steps=1, **env_kw)
    env = RabbitIOEnv(**kw)
    agent = DDPGAgent(14, -np.ones(20, np.float32), np.ones(20, np.float32),
                      DDPGConfig(actor_hidden=(8, 8), critic_hidden=(8, 8), seed=3))
    card = {"env_id": "RabbitIO-v0", "env_kwargs": env.resolved_kwargs(), "hidden": [8, 8], "steps": 0, "seed": 3,
            "command": "test"}
    return env, save_policy(tmp_path / "aqp", agent, card)


def test_a_policy_learned_inside_the_estimated_qp_walks_by_its_name_as_in_its_environment(tmp_path):
    """adaptive-clf-qp-damping-contact+rl:P: the policy's terms composed inside the estimated model, in walk() as in
    the environment it was made in (the same estimate, the same impact); rl:P alone and another base are refused
    with the name to write."""
    from rl.policy import load_policy

    env, path = _qp_policy(tmp_path, scale=2.0, torque_limit=155.0)
    pol = load_policy(path)
    obs, _ = env.reset(seed=0, options={"x0": env.gait.x_plus})
    while True:
        obs, _, term, trunc, info = env.step(pol.act(obs))
        if term or trunc:
            break
    name = f"adaptive-clf-qp-damping-contact+rl:{path}"
    assert str(parse(name)) == name and parse(str(parse(name))) == parse(name)
    rep, hold = _run(f"{name}@limit=155", PlantSpec(scale=2.0), 1)
    assert hold.inner is not None and rep.result.stop_reason == info["stop_reason"]  # (a random policy: it falls)
    assert rep.result.t[-1] == pytest.approx(env._stepper.t, abs=1e-12) and rep.result.t[-1] > 0.05
    assert hold.scale == pytest.approx(env._adaptive.scale, abs=1e-9)
    with pytest.raises(ControllerDefinitionError, match=r"write adaptive-clf-qp-damping-contact\+rl:"):
        build_closed_loop(load_gait(GAIT), WalkConfig(controller=parse(f"rl:{path}"), plant=PlantSpec(scale=2.0)))
    with pytest.raises(ControllerDefinitionError, match="needs law 'clf-qp', base 'adaptive-clf-qp'"):
        build_closed_loop(load_gait(GAIT), WalkConfig(controller=parse(f"adaptive-clf-qp+rl:{path}")))


def test_the_quality_rollout_walks_such_a_policy_as_its_name_does(tmp_path):
    """rl.quality.rollout(base='adaptive-clf-qp-damping', law='clf-qp-contact'): the measures of `rl quality P` walk a
    policy learned inside the estimated QP model as walk() does by its name (same stop, same time)."""
    from rl.policy import load_policy
    from rl.quality import rollout

    _, path = _qp_policy(tmp_path, scale=2.0)
    pol = load_policy(path)
    r = rollout(GAIT, 2.0, steps=1, hold=lambda x: pol.hold(0.0, x), action=pol.act, agent_period=0.001,
                law="clf-qp-contact", base="adaptive-clf-qp-damping", loss_metric="torque")
    rep, _ = _run(f"adaptive-clf-qp-damping-contact+rl:{path}", PlantSpec(scale=2.0), 1)
    assert (r.steps, r.stop_reason) == (rep.steps_completed, rep.result.stop_reason)
    assert r.rms_y == pytest.approx(rep.tracking_error_over(1), rel=1e-6)
    with pytest.raises(ValueError, match="needs a held correction .the inner one. and a CLF-QP law"):
        rollout(GAIT, 2.0, steps=1, hold=lambda x: pol.hold(0.0, x), agent_period=0.001,
                base="adaptive-clf-qp-damping")


def test_an_exact_inner_correction_makes_the_qps_model_the_plants():
    """The composition's physics: with s_hat = 2 and, inside, the exact correction of the plant divided by 2 (femurs
    x 1.2), the QP's model is the plant's own (scale 2, femurs x 1.2): its torque is the clf-qp-oracle's to 1e-9 N m."""
    from rabbit_hzd.clf_qp import ClfQp
    from rabbit_hzd.controller import IOController
    from rabbit_hzd.params import RabbitParams
    from rabbit_hzd.walking import exact_correction_of_plant

    gait = load_gait(GAIT)
    big = build_closed_loop(gait, WalkConfig(controller=parse("clf-qp-oracle"),
                                             plant=PlantSpec(scale=2.0, femur_scale=1.2)))
    small = build_closed_loop(gait, WalkConfig(controller=parse("oracle"), plant=PlantSpec(femur_scale=1.2)))
    x = gait.x_plus.copy()
    x[7:] *= 1.1
    gs, bs = exact_correction_of_plant(small.nominal, small.oracle, x)
    qp = ClfQp(IOController(gait, RabbitParams()))
    est = AdaptiveQp(qp, None, 0.6, AdaptiveSettings(period=0.001))
    est._theta = np.array([0.5])  # s_hat = 2
    w = est.compose(0.0, x, np.concatenate([gs.ravel(order="F"), bs]))
    u, u_oracle = qp.solve(x, None, 0.6, correction=w).u, big.qp.solve(x, None, 0.6).u
    np.testing.assert_allclose(u, u_oracle, atol=1e-9)
    assert np.abs(u - qp.solve(x, None, 0.6, correction=est.compose(0.0, x, None)).u).max() > 1.0  # it matters


def test_such_a_policy_is_refused_under_any_other_name(tmp_path):
    env, path = _qp_policy(tmp_path, scale=2.0)
    for name in (f"io+rl:{path}", f"adaptive-io+rl:{path}", f"clf-qp-contact+rl:{path}"):
        with pytest.raises(ControllerDefinitionError, match=r"write adaptive-clf-qp-damping-contact\+rl:"):
            build_closed_loop(load_gait(GAIT), WalkConfig(controller=parse(name)))
    from rabbit_lab.experiments.sim_to_sim import single_plant_only

    assert single_plant_only(f"adaptive-clf-qp-damping-contact+rl:{path}")
