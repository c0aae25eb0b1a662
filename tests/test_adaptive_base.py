"""RabbitIO-v0(base="adaptive"): the action's correction inside the adaptive IO controller's estimated mass
scale, u = s_hat (u_IO + alpha v + beta), in the environment, in a policy's controller and in its rollouts."""
import numpy as np
import pytest

from rabbit_hzd.adaptive import AdaptiveMassScale, AdaptiveSettings
from rabbit_hzd.controllers import Controller, EstimatedModel, HeldCorrection
from rabbit_hzd.gait import load_gait
from rabbit_hzd.plant import parse_plant
from rabbit_hzd.walking import WalkConfig, build_closed_loop
from rl.policy import Policy
from rl.quality import rollout
from rl.rabbit_env import RabbitIOEnv

GAIT = "rl_trajectory1"
PLANT = "scale=2.5,femur_scale=1.2,payload_mass=2"


def _stepped_reference(gait, plant, periods, inner=None, damping=False, base=None):
    """The adaptive IO controller stepped period by period on the loop, as the environment steps it."""
    from rabbit_hzd.adaptive import adaptive_hold
    from rl.rabbit_env import base_settings

    ctl = Controller(correction=HeldCorrection(None, 0.01, kind="rl"))
    loop = build_closed_loop(gait, WalkConfig(plant=parse_plant(plant), controller=ctl))
    settings = AdaptiveSettings(damping=damping) if base is None else base_settings(base, 0.01)
    ad = adaptive_hold(loop.nominal, 0.01, inner=inner, settings=settings)
    st = loop.start(gait.x_plus, record=False)
    xs = []
    for _ in range(periods):
        st.advance(ad(st.t, st.x), 0.01, check=False)
        xs.append(st.x)
    return np.array(xs), ad


@pytest.mark.parametrize("base", ["adaptive", "adaptive-damping", "adaptive-inertial"])
def test_the_zero_action_is_the_adaptive_io_controller(base):
    gait = load_gait(GAIT)
    plant = PLANT + ",joint_damping=1"
    env = RabbitIOEnv(gait=GAIT, plant=plant, base=base, episode="walk", max_steps=5)
    env.reset(seed=0, options={"x0": gait.x_plus})
    obs = [env.step(np.zeros(20))[0] for _ in range(60)]
    ref, ad = _stepped_reference(gait, plant, 60, base=base)
    assert np.allclose(np.array(obs), ref, atol=1e-10)
    assert env._adaptive.scale == pytest.approx(ad.scale, abs=1e-12) and ad.scale > 2.0
    assert env._adaptive.damping == pytest.approx(ad.damping, abs=1e-12)
    assert (ad.damping > 0.5) == (base != "adaptive")


def _feature_policy(base="adaptive-inertial-obs"):
    """A policy whose action is a function of the base's estimate alone (the observation's last 4 entries)."""
    from rabbit_hzd.adaptive import N_FEATURES

    env = RabbitIOEnv(gait=GAIT, base=base)
    n = 14 + N_FEATURES
    W1 = np.zeros((8, n))
    W1[:N_FEATURES, 14:] = np.eye(N_FEATURES)
    W2 = np.zeros((20, 8))
    W2[16:, :N_FEATURES] = [[0.3, 0.2, 0.1, 0.1], [-0.2, 0.1, 0.0, 0.0], [0.1, 0.0, 0.2, -0.1], [0.2, -0.1, 0.1, 0.0]]
    card = {"env_kwargs": env.resolved_kwargs()}
    return Policy([(W1, np.zeros(8)), (W2, np.zeros(20))], np.zeros(n), np.ones(n), card, name="sees-estimate")


def test_an_observing_base_shows_the_policy_its_estimate_in_every_front_end():
    """base adaptive-inertial-obs: the environment's observation is [x, features] with the features of the
    sample before; the environment stepped with the policy, the stepped estimator with the policy as its inner
    correction, rl:POLICY and rollout(base=...) walk the plant identically; the estimate changes the action."""
    from rabbit_lab.controllers import resolve

    gait = load_gait(GAIT)
    plant = PLANT + ",joint_damping=1,actuator_lag=0.004"
    pol = _feature_policy()
    env = RabbitIOEnv(gait=GAIT, plant=plant, base="adaptive-inertial-obs", episode="walk", max_steps=5)
    assert env.observation_space.shape == (18,)
    obs, _ = env.reset(seed=0, options={"x0": gait.x_plus})
    assert np.array_equal(obs[14:], np.zeros(4))  # the model: log 1, no damping, no lag, no data
    xs, acts = [], []
    for _ in range(40):
        acts.append(pol.act(obs))
        obs = env.step(acts[-1])[0]
        xs.append(obs)
    xs = np.array(xs)
    assert np.allclose(xs[-1, 14:], env._adaptive.features()) and xs[-1, 14] > 0.5 and xs[-1, 15] > 0.2
    assert xs[-1, 17] == 1.0
    assert np.ptp(np.array(acts)[:, 16:], axis=0).max() > 0.05  # the action follows the estimate
    ref, _ = _stepped_reference(gait, plant, 40, inner=pol.hold, base="adaptive-inertial-obs")
    assert np.allclose(xs[:, :14], ref, atol=1e-10)
    spec = resolve("rl:sees-estimate", policies={"sees-estimate": pol}).spec
    assert spec.name == "adaptive-io-inertial-obs+rl" and spec.adaptive.observe
    loop = build_closed_loop(gait, WalkConfig(plant=parse_plant(plant), controller=spec))
    res = loop.run(steps=2, record=True, **loop.run_kwargs())
    r = rollout(GAIT, 1.0, plant=plant, steps=2, hold=lambda x: pol.hold(0.0, x), action=pol.act,
                base="adaptive-inertial-obs", record=True)
    assert res.steps_completed == r.steps == 2 and r.peak_torque == pytest.approx(np.abs(res.u).max(), rel=1e-9)
    assert r.actions.shape[1] == 20 and np.ptp(r.actions[:, 16:], axis=0).max() > 0.05
    # a reused estimator: a new walk (an earlier time) shows the inner correction the model's estimate
    from rabbit_hzd.adaptive import adaptive_hold
    from rl.rabbit_env import base_settings

    seen = []
    ad = adaptive_hold(loop.nominal, 0.01, inner=lambda t, o: (seen.append(o[14:].copy()), np.zeros(20))[1],
                       settings=base_settings("adaptive-inertial-obs", 0.01))
    loop.run(steps=1, record=False, hold=ad)
    assert seen[-1][3] == 1.0 and seen[-1][0] > 0.5
    ad(0.0, gait.x_plus)
    assert np.array_equal(seen[-1], np.zeros(4))
    with pytest.raises(ValueError, match="observes 18 numbers"):
        pol.act(np.zeros(14))


def test_an_action_is_the_inner_correction_scaled_with_the_estimate():
    gait = load_gait(GAIT)
    env = RabbitIOEnv(gait=GAIT, plant=PLANT, base="adaptive", episode="walk", max_steps=5)
    a = np.zeros(20)
    a[16:] = [0.2, -0.1, 0.05, 0.1]
    w_r = a * env.action_scale
    env.reset(seed=0, options={"x0": gait.x_plus})
    obs = [env.step(a)[0] for _ in range(30)]
    ref, _ = _stepped_reference(gait, PLANT, 30, inner=lambda t, x: w_r)
    assert np.allclose(np.array(obs), ref, atol=1e-10)
    # the box is a 50 % mismatch's, whatever the plant's scale
    box = RabbitIOEnv(gait=GAIT, scale=4.0, base="adaptive").action_scale
    assert np.allclose(box, env.action_scale)


@pytest.mark.parametrize("kw, what", [({"law": "clf-qp"}, "law 'io'"), ({"v_noise": 1.0}, "no v_noise"),
                                      ({"action_map": "alpha_du"}, "action map"), ({"base": "mpc"}, "base must")])
def test_bad_combinations_are_refused(kw, what):
    with pytest.raises(ValueError, match=what):
        RabbitIOEnv(gait=GAIT, base=kw.pop("base", "adaptive"), **kw)


def _zero_policy(base, bias=None):
    """A policy of constant action tanh(bias) (zero by default) on a base's card."""
    env = RabbitIOEnv(gait=GAIT, base=base)
    layers = [(np.zeros((8, 14)), np.zeros(8)), (np.zeros((20, 8)), np.zeros(20) if bias is None else bias)]
    card = {"env_kwargs": env.resolved_kwargs()}
    return Policy(layers, np.zeros(14), np.ones(14), card, name="zero-adaptive")


def test_a_policy_inside_the_estimator_is_scaled_with_it_in_every_front_end():
    """A constant, non-zero action: rl:POLICY (resolve, run_kwargs), rollout(base=...) and the stepped
    estimator with the same inner correction walk the same plant identically."""
    from rabbit_lab.controllers import resolve

    gait = load_gait(GAIT)
    bias = np.zeros(20)
    bias[16:] = [0.3, -0.2, 0.1, 0.2]
    pol = _zero_policy("adaptive-damping", bias)
    w_r = np.tanh(bias) * pol.action_scale
    assert np.allclose(pol.hold(0.0, gait.x_plus), w_r)
    plant = PLANT + ",joint_damping=1"
    spec = resolve("rl:zero-adaptive", policies={"zero-adaptive": pol}).spec
    loop = build_closed_loop(gait, WalkConfig(plant=parse_plant(plant), controller=spec))
    res = loop.run(steps=2, record=True, **loop.run_kwargs())
    ctl = Controller(correction=HeldCorrection(lambda t, x: np.zeros(20), 0.01, kind="rl"))  # run(hold=) sets it
    ref_loop = build_closed_loop(gait, WalkConfig(plant=parse_plant(plant), controller=ctl))
    ref = ref_loop.run(steps=2, record=True, hold=AdaptiveMassScale(
        ref_loop.nominal, 0.01, inner=lambda t, x: w_r, settings=AdaptiveSettings(damping=True)))
    plain = ref_loop.run(steps=2, record=True, hold=AdaptiveMassScale(
        ref_loop.nominal, 0.01, settings=AdaptiveSettings(damping=True)))
    assert res.steps_completed == ref.steps_completed == 2
    assert np.allclose(res.post_impact_states, ref.post_impact_states, atol=1e-12)
    assert not np.allclose(res.post_impact_states, plain.post_impact_states, atol=1e-6)  # the inner term acts
    r = rollout(GAIT, 1.0, plant=plant, steps=2, hold=lambda x: pol.hold(0.0, x), base="adaptive-damping")
    assert r.steps == 2 and r.peak_torque == pytest.approx(np.abs(ref.u).max(), rel=1e-9)


def test_the_vector_environment_steps_an_adaptive_base_as_the_single_one():
    import gymnasium as gym

    gait = load_gait(GAIT)
    kw = dict(gait=GAIT, plant=PLANT, base="adaptive", episode="walk", max_steps=5)
    venv = gym.make_vec("RabbitIO-v0", num_envs=2, **kw)
    single = RabbitIOEnv(**kw)
    venv.reset(seed=0, options={"x0": gait.x_plus})
    single.reset(seed=0, options={"x0": gait.x_plus})
    for _ in range(30):
        obs, *_ = venv.step(np.zeros((2, 20)))
        o1, *_ = single.step(np.zeros(20))
    assert np.allclose(obs[0], o1, atol=1e-10) and np.allclose(obs[1], o1, atol=1e-10)
    venv.close()


def test_a_policy_on_the_adaptive_base_runs_inside_it_everywhere():
    """rl:POLICY of a base-adaptive card resolves to the adaptive IO controller with the policy inside; its
    rollouts (the quality measures) go through the same composition."""
    from rabbit_lab.controllers import resolve

    gait = load_gait(GAIT)
    pol = _zero_policy("adaptive")
    assert pol.base == "adaptive" and _zero_policy("io").base == "io"
    spec = resolve("rl:zero-adaptive", policies={"zero-adaptive": pol}).spec
    assert spec.name == "adaptive-io+rl" and spec.adaptive.period == pol.agent_period
    loop = build_closed_loop(gait, WalkConfig(plant=parse_plant(PLANT), controller=spec))
    res = loop.run(steps=3, record=False, **loop.run_kwargs())
    ref = build_closed_loop(gait, WalkConfig(plant=parse_plant(PLANT), controller=Controller(
        model=EstimatedModel(spec.adaptive)))).run(steps=3, record=False)
    assert res.steps_completed == ref.steps_completed == 3
    assert np.allclose(res.post_impact_states, ref.post_impact_states, atol=1e-12)
    r_ad = rollout(GAIT, 1.0, plant=PLANT, steps=3, hold=lambda x: pol.hold(0.0, x), base="adaptive")
    r_io = rollout(GAIT, 1.0, plant=PLANT, steps=3, hold=lambda x: pol.hold(0.0, x))
    assert r_ad.steps == 3 and r_io.steps == 0  # the mass scale estimated walks; the nominal model falls
    with pytest.raises(ValueError, match="base='adaptive'"):
        rollout(GAIT, 1.0, steps=1, base="adaptive")


def test_a_policy_of_an_adaptive_base_is_not_read_as_a_clf_qp_model():
    from rabbit_lab.controllers import resolve

    pol = _zero_policy("adaptive")
    with pytest.raises(ValueError, match="not a model the CLF-QP can read; use rl:zero-adaptive"):
        resolve("clf-qp+rl:zero-adaptive", policies={"zero-adaptive": pol})


def test_the_s2_base_is_the_named_controller_adaptive_io_inertial_s2():
    """base adaptive-inertial-s2 estimates as the controller adaptive-io-inertial-s2 (the same settings at the
    agent period), and its zero action starts from the model scaled by 2, not from the model."""
    from rabbit_hzd.controllers import named_controller
    from rl.rabbit_env import base_settings, observed_features

    named = named_controller("adaptive-io-inertial-s2").adaptive
    assert base_settings("adaptive-inertial-s2", named.period) == named
    assert base_settings("adaptive-inertial", named.period).initial_scale == 1.0
    obs = base_settings("adaptive-inertial-s2-obs", named.period)
    assert obs.observe and obs.initial_scale == 2.0 and obs.parameters == "inertial"
    assert observed_features("adaptive-inertial-s2-obs") == observed_features("adaptive-inertial-obs") > 0
    assert observed_features("adaptive-inertial-s2") == 0
    gait = load_gait(GAIT)
    steps = {}
    for base in ("adaptive-inertial", "adaptive-inertial-s2"):
        env = RabbitIOEnv(gait=GAIT, plant=PLANT, base=base, episode="walk", max_steps=5)
        env.reset(seed=0, options={"x0": gait.x_plus})
        steps[base] = env.step(np.zeros(20))[0]
    assert not np.allclose(steps["adaptive-inertial"], steps["adaptive-inertial-s2"], atol=1e-6)
