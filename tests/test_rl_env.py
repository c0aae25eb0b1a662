"""RabbitIO-v0: the RL-enhanced IO controller as a gymnasium environment.

The tests check the physics the environment stands for (the zero correction is
the original closed loop, the exact correction of a uniform scale linearizes
the plant), not only that it runs.
"""
import json
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest

import rl  # noqa: F401  (registers RabbitIO-v0)
from rabbit_hzd import IOController, RabbitModel, RabbitParams, Simulator
from rabbit_hzd.gait import load_gait
from rabbit_hzd.stance_field import N_OBS_OUT
from rl.rabbit_env import N_ACTIONS, RabbitIOEnv

from .conftest import run_cli


@pytest.fixture(scope="module")
def env3():
    return RabbitIOEnv(scale=3.0, episode="walk", max_steps=3, init_noise=0.0)


def run_episode(env, policy, seed=0, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    rewards, infos, observations = [], [], [obs]
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        rewards.append(r)
        infos.append(info)
        observations.append(obs)
        if term or trunc:
            return np.array(rewards), infos, np.array(observations), term, trunc


def test_registered_and_made_by_id():
    from gymnasium.envs.registration import registry

    assert "RabbitIO-v0" in registry
    env = gym.make("rl:RabbitIO-v0", scale=1.5)
    assert env.action_space.shape == (20,) and env.observation_space.shape == (14,)
    assert env.unwrapped.scale == 1.5
    env.close()


def test_gymnasium_env_checker_passes():
    from gymnasium.utils.env_checker import check_env

    env = RabbitIOEnv(scale=1.5, torque_noise=1.0)
    with warnings.catch_warnings():
        # unbounded observations (rates) are intended, as in gymnasium's MuJoCo envs
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum).*")
        check_env(env, skip_render_check=True)


def test_sb3_env_checker_passes():
    sb3_check = pytest.importorskip("stable_baselines3.common.env_checker").check_env
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sb3_check(RabbitIOEnv(scale=1.5), warn=True)


def test_zero_correction_reproduces_the_original_io_closed_loop():
    """alpha = beta = 0 held per period is the original controller's run, to 1e-9."""
    gait = load_gait("nominal")
    env = RabbitIOEnv(scale=1.5, episode="walk", max_steps=3, init_noise=0.0)
    _, infos, obs, term, trunc = run_episode(env, lambda o: np.zeros(N_ACTIONS),
                                             options={"x0": gait.x_plus})
    assert trunc and not term and infos[-1]["steps"] == 3
    plant = RabbitModel(RabbitParams().scaled(1.5))
    res = Simulator(plant, IOController(gait)).run(gait.x_plus, max_steps=3)
    assert res.steps_completed == 3
    # the post-impact observations of the env are the simulator's post-impact states
    impact_rows = [i + 1 for i, info in enumerate(infos) if info["stop_reason"] == "impact"]
    assert len(impact_rows) == 3
    np.testing.assert_allclose(obs[impact_rows], res.post_impact_states, atol=1e-9, rtol=0)
    np.testing.assert_allclose([infos[i - 1]["t"] for i in impact_rows], res.impact_times, atol=1e-9)


def test_action_map_round_trip(env3):
    rng = np.random.default_rng(0)
    alpha, beta = rng.normal(size=(4, 4)), rng.normal(size=4)
    a = env3.correction_to_action(alpha, beta)
    al2, be2 = env3.action_to_correction(a)
    np.testing.assert_allclose(al2, alpha, rtol=1e-14)
    np.testing.assert_allclose(be2, beta, rtol=1e-14)
    # column-major: entry (1, 0) of alpha is action 1
    e = np.zeros(N_ACTIONS)
    e[1] = 1.0
    al, be = env3.action_to_correction(e)
    assert al[1, 0] == env3.action_scale[1] and np.count_nonzero(al) == 1 and not be.any()


def test_exact_correction_linearizes_the_scaled_plant(env3):
    """The exact correction fits the action box, cuts the loss and completes the walk."""
    # at a state, u_IO + alpha* v + beta* = s u_IO, the torque of the plant's own IO controller
    x = env3.gait.nodes_x[7]
    alpha, beta = env3.exact_correction(x)
    e = env3._original.evaluate(x)
    np.testing.assert_allclose(e["u_io"] + alpha @ e["v"] + beta, 3.0 * e["u_io"], rtol=1e-10, atol=1e-9)

    def exact(obs):
        a = env3.correction_to_action(*env3.exact_correction(obs))
        assert np.abs(a).max() <= 1.0
        return a

    opts = {"x0": env3.gait.x_plus}
    r_ex, i_ex, _, term, trunc = run_episode(env3, exact, options=opts)
    assert trunc and not term and i_ex[-1]["steps"] == 3
    r_zero, i_zero, _, term0, _ = run_episode(env3, lambda o: np.zeros(N_ACTIONS), options=opts)
    assert term0  # the original controller falls at scale 3 (first impact)
    n = len(i_zero) - 1  # compare over the periods the original survived
    loss_ex = np.mean([i["loss"] for i in i_ex[:n]])
    loss_zero = np.mean([i["loss"] for i in i_zero[:n]])
    # held over 10 ms the correction is exact only at the samples: measured ratio 4e-4
    assert loss_ex < 2e-3 * loss_zero
    assert np.all(r_ex > 0.99)  # reward per period: 1 - loss/E0 with the loss about 1e-4 E0


def test_fall_terminates_with_the_penalty():
    env = RabbitIOEnv(scale=3.0, init_noise=0.0, fall_penalty=20.0)
    rewards, infos, obs, term, trunc = run_episode(env, lambda o: np.zeros(N_ACTIONS))
    assert term and not trunc
    assert infos[-1]["stop_reason"] == "inadmissible_impact"
    assert rewards[-1] <= -20.0 and np.all(rewards[:-1] > -20.0)
    assert np.all(np.isfinite(obs))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(N_ACTIONS))


def test_step_episode_truncates_at_the_first_impact():
    env = RabbitIOEnv(scale=1.0, init_noise=0.0)
    _, infos, obs, term, trunc = run_episode(env, lambda o: np.zeros(N_ACTIONS))
    assert trunc and not term and infos[-1]["stop_reason"] == "impact" and infos[-1]["steps"] == 1
    gait = env.gait
    np.testing.assert_allclose(obs[-1], gait.x_plus, atol=1e-3)  # back on the periodic orbit


def test_torque_limit_applies_to_the_total_torque():
    limit = np.array([3.0, 2.5, 2.0, 1.5])
    big_beta = [1.0] * 16 + [100.0] * 4  # beta's half-range far beyond u_IO on the orbit
    env = RabbitIOEnv(scale=1.0, torque_limit=limit, init_noise=0.0, action_scale=big_beta)
    env.reset(seed=0)
    # beta at +1 of its range pushes every joint past its limit
    a = np.zeros(N_ACTIONS, np.float32)
    a[16:] = 1.0
    _, _, _, _, info = env.step(a)
    np.testing.assert_allclose(np.abs(info["u"]), limit)
    env2 = RabbitIOEnv(scale=1.0, torque_limit=25.0, init_noise=0.0, action_scale=big_beta)
    env2.reset(seed=0)
    _, _, _, _, info = env2.step(a)
    assert np.all(np.abs(info["u"]) <= 25.0 + 1e-12) and np.isclose(np.abs(info["u"]).max(), 25.0)


def test_same_seed_same_episode():
    env = RabbitIOEnv(scale=1.5, init_noise=(0.02, 0.1), torque_noise=2.0)
    rng = np.random.default_rng(3)
    actions = rng.uniform(-0.2, 0.2, size=(400, N_ACTIONS))
    k = iter(range(400))
    r1, _, o1, *_ = run_episode(env, lambda o: actions[next(k)], seed=7)
    k = iter(range(400))
    r2, _, o2, *_ = run_episode(env, lambda o: actions[next(k)], seed=7)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    x_a, _ = env.reset(seed=7)
    x_b, _ = env.reset(seed=8)
    assert not np.allclose(x_a, x_b)


def test_perturbed_start_states_are_consistent():
    """Feet placed and at rest, swing foot lifting, stance force feasible: no fall at t = 0."""
    env = RabbitIOEnv(init_noise=(0.05, 0.5))
    model = env.model
    p = env._p_field
    for seed in range(40):
        x, _ = env.reset(seed=seed)
        stance, swing = model.foot_positions(x[:7])
        np.testing.assert_allclose(stance, 0.0, atol=1e-12)
        assert abs(swing[1]) < 1e-12  # swing foot on the ground
        np.testing.assert_allclose(model.J_stance(x[:7]) @ x[7:], 0.0, atol=1e-12)
        assert model.swing_foot_velocity(x)[1] > 0  # and lifting off
        lam = env.simulator.loop.field(x, p, np.zeros(N_ACTIONS))[2]
        assert lam[1] > 0 and abs(lam[0]) <= env.plant.params.mu * lam[1]
        _, _, term, _, info = env.step(np.zeros(N_ACTIONS))
        assert not (term and info["t"] < 1e-9), info["stop_reason"]


def test_reset_from_a_given_state_refuses_a_foot_in_the_ground():
    env = RabbitIOEnv()
    x = env.gait.x_plus.copy()
    x[5] -= 0.3  # swing knee bent back: the swing foot dips below the ground
    with pytest.raises(ValueError, match="below the ground"):
        env.reset(options={"x0": x})
    obs, _ = env.reset(options={"x0": env.gait.x_plus})
    np.testing.assert_allclose(obs, env.gait.x_plus, atol=1e-10)


def test_non_finite_end_state_gives_the_last_finite_observation(monkeypatch):
    """A numerical failure terminates with a finite observation and a finite reward."""
    from rabbit_hzd.simulator import Advance, Stepper

    env = RabbitIOEnv(init_noise=0.0)
    x0, _ = env.reset(seed=0)

    def blow_up(self, w=None, duration=None, *, check=True):
        self.stop_reason = "non_finite_state"
        obs = np.full(N_OBS_OUT, np.nan)
        return Advance("non_finite_state", 0.004, np.full(14, np.nan), None, obs, 0.004)

    monkeypatch.setattr(Stepper, "advance", blow_up)
    obs, r, term, trunc, info = env.step(np.zeros(N_ACTIONS))
    assert term and not trunc and info["stop_reason"] == "non_finite_state"
    np.testing.assert_array_equal(obs, x0)
    assert r == pytest.approx(-env.loss_clip - env.fall_penalty)


@pytest.mark.parametrize("kwargs, name", [
    ({"scale": -1.0}, "scale"), ({"scale": "big"}, "scale"),
    ({"torque_limit": [1, 2, 3]}, "torque_limit"), ({"torque_limit": 0}, "torque_limit"),
    ({"epsilon": 0.0}, "epsilon"), ({"a": 1.2}, "a"), ({"agent_period": 0}, "agent_period"),
    ({"episode": "forever"}, "episode"), ({"max_steps": 0}, "max_steps"),
    ({"init_noise": -0.1}, "init_noise"), ({"init_noise": [1, 2, 3]}, "init_noise"),
    ({"torque_noise": float("nan")}, "torque_noise"), ({"gait": "no_such_gait"}, "gait"),
    ({"gait": 3}, "gait"), ({"action_scale": [1.0] * 19}, "action_scale"),
    ({"loss_scale": -1}, "loss_scale"), ({"box_fraction": 0.0}, "box_fraction"),
    ({"box_fraction": 1.5}, "box_fraction"), ({"box_fraction": float("nan")}, "box_fraction"),
])
def test_bad_kwargs_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        RabbitIOEnv(**kwargs)


def test_box_fraction_shrinks_the_default_box_and_is_stored(env3):
    """box_fraction f multiplies every half-width of the default box; the stored action_scale is the shrunk box,
    so an env rebuilt from the resolved kwargs has the same box (and does not shrink it twice)."""
    small = RabbitIOEnv(scale=3.0, box_fraction=0.25)
    np.testing.assert_allclose(small.action_scale, 0.25 * env3.action_scale, rtol=1e-12)
    again = RabbitIOEnv(**small.resolved_kwargs())
    np.testing.assert_array_equal(again.action_scale, small.action_scale)


def test_bad_actions_and_reset_options_are_refused(env3):
    env3.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env3.step(np.zeros(16))
    with pytest.raises(ValueError, match="non-finite"):
        env3.step(np.full(N_ACTIONS, np.nan))
    with pytest.raises(ValueError, match="unknown keys"):
        env3.reset(options={"x_0": 1})
    with pytest.raises(ValueError, match="non-finite"):
        env3.reset(options={"x0": np.full(14, np.nan)})


def test_default_loss_scale_is_the_uncorrected_loss():
    """loss_scale is the time mean of ||v - ydd||^2 of the original controller over its first step.

    Checked independently of the integrator's observation vector: on a plant of
    uniform scale s under u = u_IO, ydd = Lf2y + (v - Lf2y)/s, so
    v - ydd = (1 - 1/s)(v - Lf2y), from the controller's own Lie derivatives along
    the recorded trajectory.
    """
    s = 1.5
    env = RabbitIOEnv(scale=s, init_noise=0.0)
    gait = env.gait
    res = Simulator(env.plant, IOController(gait)).run(gait.x_plus, max_steps=1)
    ctl = IOController(gait)
    loss = []
    for x in res.x_local[res.phase == 0]:
        e = ctl.evaluate(x)
        d = (1 - 1 / s) * (e["v"] - e["Lf2y"])
        loss.append(d @ d)
    t = res.t[res.phase == 0]
    mean = np.sum(0.5 * (np.array(loss[1:]) + loss[:-1]) * np.diff(t)) / (t[-1] - t[0])
    assert env.loss_scale == pytest.approx(mean, rel=1e-6)


def test_train_cli_stores_env_kwargs_and_evaluate_rebuilds_the_env(tmp_path):
    out = tmp_path / "run"
    cmd = ["rl", "train", "--no-recipe", "--env", "RabbitIO-v0", "--env-kwargs",
           '{"scale": 3.0, "init_noise": 0.0}', "--steps", "120", "--learning-starts", "60",
           "--batch-size", "32", "--eval-every", "0", "--eval-episodes", "1", "--no-progress",
           "--seed", "1", "--out", str(out), "--json"]
    proc = run_cli(*cmd)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    kw = summary["env_kwargs"]
    assert kw["scale"] == 3.0 and kw["init_noise"] == [0.0, 0.0]
    # the derived action map and reward scale are stored, so evaluation elsewhere keeps them
    env = RabbitIOEnv(scale=3.0, init_noise=0.0)
    np.testing.assert_allclose(kw["action_scale"], env.action_scale, rtol=1e-15)
    assert kw["loss_scale"] == pytest.approx(env.loss_scale, rel=1e-15)
    proc = run_cli("rl", "evaluate", str(out / "checkpoint.pt"), "--episodes", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["env_id"] == "RabbitIO-v0" and res["env_kwargs"] == kw
    # the evaluation return is the one the final training evaluation reported (same env, same seed)
    assert res["mean_return"] == pytest.approx(summary["mean_return"], rel=1e-12)
    bad = run_cli(*cmd[:6], "[1, 2]", "--steps", "10")
    assert bad.returncode == 2 and "JSON object" in bad.stderr
    # another gait: the stored action map is kept, not recomputed from that gait
    other = RabbitIOEnv(**dict(kw, gait="trajectory3"))
    np.testing.assert_array_equal(other.action_scale, env.action_scale)
    assert not np.allclose(RabbitIOEnv(gait="trajectory3", scale=3.0).action_scale, env.action_scale)


def test_contact_terms_of_the_reward():
    """w_c = 0 is the paper's reward; w_c > 0 subtracts the documented contact penalties."""
    kw = dict(scale=3.0, init_noise=0.0)
    plain, shaped = RabbitIOEnv(**kw), RabbitIOEnv(**kw, contact_weight=2.0, contact_margin=0.3)
    r0, i0, *_ = run_episode(plain, lambda o: np.zeros(N_ACTIONS), options={"x0": plain.gait.x_plus})
    r1, i1, *_ = run_episode(shaped, lambda o: np.zeros(N_ACTIONS), options={"x0": plain.gait.x_plus})
    assert len(r0) == len(r1)
    f0 = 0.2 * shaped.plant.params.total_mass * shaped.plant.params.g
    pen = []
    for info in i1:
        pf = min((max(info["friction_use"] - 0.3, 0) / 0.7) ** 2, 4)
        pn = min((max(f0 - info["normal_force"], 0) / f0) ** 2, 4)
        pen.append(2.0 * (pf + pn))
    np.testing.assert_allclose(r0 - r1, pen, rtol=1e-12, atol=1e-12)
    assert max(pen) > 0  # the original controller at scale 3 nears the edge of the cone
    with pytest.raises(ValueError, match="^contact_margin"):
        RabbitIOEnv(contact_margin=1.0)


def test_an_inconsistent_gait_is_refused(tmp_path):
    from rabbit_hzd.gait import Gait

    d = load_gait("nominal").to_dict()
    alpha = np.array(d["alpha"])
    alpha[1, 0] -= 0.2
    d["alpha"] = alpha.tolist()
    path = Gait.from_dict(d).save(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="^gait .*consistency"):
        RabbitIOEnv(gait=str(path))
    assert RabbitIOEnv(gait=str(path), check=False).gait.name == "nominal"


# ------------------------------------------------------------ issue 19: reward and action options
def test_loss_transforms_and_the_alpha_penalty():
    """The reward is -phi(l/c) - w_a ||a_alpha||^2 - w_b ||a_beta||^2 with phi of loss_transform (alive/fall off)."""
    base = dict(gait="rl_trajectory1", scale=3.0, alive_bonus=0.0, fall_penalty=0.0, init_noise=0.0)
    rng = np.random.default_rng(1)
    a = np.clip(rng.normal(scale=0.3, size=N_ACTIONS), -1, 1)
    for transform, phi in (("clip", lambda v: v), ("log", lambda v: np.log10(v + 1e-4)),
                           ("sqrt", np.sqrt)):
        env = RabbitIOEnv(loss_transform=transform, action_penalty=0.2, beta_penalty=0.7, **base)
        env.reset(seed=0, options={"x0": env.gait.x_plus})
        _, r, _, _, info = env.step(a)
        ell = min(info["loss"] / env.loss_scale, env.loss_clip)
        assert r == pytest.approx(-phi(ell) - 0.2 * float(a[:16] @ a[:16]) - 0.7 * float(a[16:] @ a[16:]),
                                  rel=1e-12)
    with pytest.raises(ValueError, match="loss_transform"):
        RabbitIOEnv(loss_transform="exp")
    with pytest.raises(ValueError, match="action_penalty"):
        RabbitIOEnv(action_penalty=-1.0)
    with pytest.raises(ValueError, match="beta_penalty"):
        RabbitIOEnv(beta_penalty=-1.0)


def test_exploration_in_v_identifies_alpha():
    """With a held offset w_v on v, the exact correction still linearizes (defect 0) and a wrong
    alpha shows in the defect in proportion to w_v: the loss sees alpha, not only alpha v + beta."""
    env = RabbitIOEnv(gait="rl_trajectory1", scale=3.0, v_noise=1.0, init_noise=(0.02, 0.2))
    assert env.controller.n_hold == N_ACTIONS + 4
    x, _ = env.reset(seed=3)  # off the orbit: v != 0
    assert np.abs(env._original.evaluate(x)["v"]).max() > 0.1
    g, b = env.exact_correction(x)
    exact = np.concatenate([g.ravel(order="F"), b])
    for wv in (np.zeros(4), np.array([3.0, -2.0, 1.0, 5.0])):
        obs = env.simulator.loop.field(x, env._p_field, np.concatenate([exact, wv]))[5]
        assert np.abs(obs[16:20]).max() < 1e-8
    # a wrong alpha with the beta that gives the same added torque at w_v = 0
    v = env._original.evaluate(x)["v"]
    g2 = g + np.eye(4)
    b2 = b - np.eye(4) @ v
    wrong = np.concatenate([g2.ravel(order="F"), b2])
    d0 = env.simulator.loop.field(x, env._p_field, np.concatenate([wrong, np.zeros(4)]))[5][16:20]
    d1 = env.simulator.loop.field(x, env._p_field, np.concatenate([wrong, np.ones(4)]))[5][16:20]
    assert np.abs(d0).max() < 1e-8 and np.abs(d1).max() > 1e-3


def test_alpha_du_action_map_is_the_same_controller():
    """action_map 'alpha_du': the last four components are the added torque at the period start."""
    from rl.rabbit_env import correction_from_action

    env = RabbitIOEnv(gait="rl_trajectory1", scale=3.0, action_map="alpha_du", init_noise=(0.02, 0.2))
    x, _ = env.reset(seed=3)  # off the orbit: v != 0
    assert np.abs(env._original.evaluate(x)["v"]).max() > 0.1
    g, b = env.exact_correction(x)
    a = env.correction_to_action(g, b, x=x)
    g2, b2 = env.action_to_correction(a, x=x)
    np.testing.assert_allclose(g2, g, rtol=1e-12)
    np.testing.assert_allclose(b2, b, rtol=1e-10, atol=1e-10)
    v = env._original.evaluate(x)["v"]
    du = a[16:] * env.action_scale[16:]
    np.testing.assert_allclose(g @ v + b, du, rtol=1e-10, atol=1e-10)
    ga, ba = correction_from_action(a, env.action_scale, "alpha_beta")
    assert not np.allclose(ba, b)  # the same action read the paper's way is another correction
    with pytest.raises(TypeError, match="needs the state"):
        env.correction_to_action(g, b)


def test_a_plant_family_env_draws_a_plant_per_episode():
    import gymnasium as gym

    from rabbit_hzd.plant import parse_plant, parse_plant_family

    fam = "scale=1:3,femur_scale=0.8:1.2,joint_damping=0:1"
    env = gym.make("RabbitIO-v0", gait="rl_trajectory1", plant_family=fam, plant_seed=5)
    inner = env.unwrapped
    # the family's box (the largest over its reference plants) is shrunk once by box_fraction
    half = gym.make("RabbitIO-v0", gait="rl_trajectory1", plant_family=fam, plant_seed=5, box_fraction=0.5).unwrapped
    np.testing.assert_allclose(half.action_scale, 0.5 * inner.action_scale, rtol=1e-12)
    expected = parse_plant_family(fam).sample(3, 5)
    for k, spec in enumerate(expected):
        _, info = env.reset(seed=k)
        assert info["plant"] == spec.text() and inner.plant.params == spec.apply(inner.gait.params)
        _, _, _, _, info = env.step(np.zeros(20))
        assert info["plant"] == spec.text()
        # the loop is the plant's: its exact correction makes u the plant's own IO torque
        x = inner._stepper.x
        al, be = inner.exact_correction(x)
        e = inner._original.evaluate(x)
        assert np.allclose(e["u_io"] + al @ e["v"] + be, inner.loop.oracle.evaluate(x)["u_io"], rtol=1e-9, atol=1e-8)
    kw = inner.resolved_kwargs()
    assert kw["plant_family"] == parse_plant_family(fam).text() and kw["plant_seed"] == 5 and "scale" not in kw
    again = gym.make("RabbitIO-v0", **kw).unwrapped  # the card's arguments rebuild the same environment
    assert np.array_equal(again.action_scale, inner.action_scale) and again.loss_scale == inner.loss_scale
    _, info = env.reset(options={"plant": "scale=2,torso_scale=1.1"})  # a given plant
    assert info["plant"] == parse_plant("scale=2,torso_scale=1.1").text()
    with pytest.raises(ValueError, match="plant_family"):
        gym.make("RabbitIO-v0", plant_family=fam, scale=2.0)
    with pytest.raises(ValueError, match="plant_family: unknown plant family field"):
        gym.make("RabbitIO-v0", plant_family="mass=1:2")


def test_the_vector_env_steps_its_sub_envs_in_one_call_as_separate_envs_would():
    """make_vec: one plant per sub-environment (structures with and without a lag mixed), one C call
    per structure and step, and the same observations, rewards and ends as the separate
    environments stepped one by one, autoresets included."""
    import gymnasium as gym

    from rl.vector_env import RabbitIOVectorEnv

    kw = dict(gait="rl_trajectory1", plant_family="scale=1:4,femur_scale=0.7:1.3,actuator_lag=0|0.005",
              plant_seed=3, episode="walk", max_steps=2, contact_weight=1.0, loss_transform="log",
              action_penalty=0.1, beta_penalty=0.3)  # every term of the reward, in its vector form
    venv = gym.make_vec("RabbitIO-v0", num_envs=4, **kw)
    assert isinstance(venv.unwrapped, RabbitIOVectorEnv)
    inner = venv.unwrapped.envs
    singles = [gym.make("RabbitIO-v0", **dict(kw, action_scale=list(inner[0].action_scale),
                                              loss_scale=inner[0].loss_scale, plant_seed=3 + i)).unwrapped
               for i in range(4)]
    obs, info = venv.reset(seed=0)
    assert np.array_equal(obs, np.array([e.reset(seed=i)[0] for i, e in enumerate(singles)]))
    assert len({p for p in info["plant"]}) == 4 and {e.simulator.loop.has_lag for e in inner} == {True, False}
    rng = np.random.default_rng(0)
    done = np.zeros(4, bool)
    ends = 0
    for _ in range(80):
        a = rng.uniform(-0.3, 0.3, (4, 20))
        o, r, te, tr, inf = venv.step(a)
        for i, e in enumerate(singles):
            if done[i]:
                oi, ii = e.reset()
                ri, tei, tri = 0.0, False, False
            else:
                oi, ri, tei, tri, ii = e.step(a[i])
            assert np.array_equal(oi, o[i]) and ri == r[i] and (tei, tri) == (te[i], tr[i])
            for k in ("plant", "stop_reason", "steps", "t", "loss", "y", "u", "friction_use"):
                assert inf["_" + k][i] == (k in ii)
                if k in ii:
                    assert np.array_equal(inf[k][i], ii[k]), k
        done = te | tr
        ends += int(done.sum())
        for i, e in enumerate(singles):  # the steppers' own state and counts, kept by the vector arrays
            if not done[i]:
                a_st, b_st = inner[i]._stepper.result().stats, e._stepper.result().stats
                for key in ("rk4_steps", "field_evaluations", "integrator_calls", "final_time"):
                    assert a_st[key] == b_st[key] and type(a_st[key]) is type(b_st[key]), key
                assert np.array_equal(a_st["final_state"], b_st["final_state"])
    assert ends >= 4  # episodes ended (walks of 2 steps, falls) and were reset along the way
    # with noise drawn per period the sub-environments step one by one: the same numbers again
    noisy = gym.make_vec("RabbitIO-v0", num_envs=2, **dict(kw, torque_noise=1.0))
    assert not noisy.unwrapped._fast
    ref = [gym.make("RabbitIO-v0", **dict(kw, torque_noise=1.0, plant_seed=3 + i,
                                          action_scale=list(noisy.unwrapped.envs[0].action_scale),
                                          loss_scale=noisy.unwrapped.envs[0].loss_scale)).unwrapped for i in range(2)]
    o, _ = noisy.reset(seed=0)
    assert np.array_equal(o, np.array([e.reset(seed=i)[0] for i, e in enumerate(ref)]))
    for _ in range(10):
        a = rng.uniform(-0.3, 0.3, (2, 20))
        o, r, te, tr, _ = noisy.step(a)
        if (te | tr).any():
            break
        for i, e in enumerate(ref):
            oi, ri, _, _, _ = e.step(a[i])
            assert np.array_equal(oi, o[i]) and ri == r[i]
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 20)))


def test_the_arguments_are_one_config_documented_once():
    import dataclasses
    import inspect

    import gymnasium as gym

    from rl.rabbit_env import EnvConfig, RabbitIOEnv

    fields = [f.name for f in dataclasses.fields(EnvConfig)]
    src = inspect.getsource(EnvConfig)
    for name in fields:  # every field has its docstring line right below it
        assert re.search(rf"\n    {name}: .*\n    \"\"\"\S", src), name
    cfg = EnvConfig(scale=1.5, torque_limit=100.0)
    a, b = RabbitIOEnv(config=cfg), gym.make("RabbitIO-v0", scale=1.5, torque_limit=100.0).unwrapped
    assert a.config == b.config == cfg and a.resolved_kwargs() == b.resolved_kwargs()
    with pytest.raises(ValueError, match=r"unknown argument\(s\) \['scal'\]; valid: gait, scale"):
        gym.make("RabbitIO-v0", scal=1.5)
    with pytest.raises(ValueError, match="not both"):
        RabbitIOEnv(config=cfg, scale=2.0)


def test_a_given_plant_lasts_one_episode_and_family_cards_are_refused_by_quality():
    import copy

    import gymnasium as gym

    from rl.policy import load_policy
    from rl.quality import quality
    from rl.rabbit_env import EnvConfig
    from rl.vector_env import RabbitIOVectorEnv

    env = gym.make("RabbitIO-v0", scale=1.5).unwrapped
    _, info = env.reset(options={"plant": "scale=3,torso_scale=1.2"})
    assert info["plant"] == "scale=3,torso_scale=1.2" and env.scale == 3.0
    _, info = env.reset()
    assert info["plant"] == "scale=1.5" and env.scale == 1.5 == env.resolved_kwargs()["scale"]
    with pytest.raises(ValueError, match="plant_seed"):
        gym.make("RabbitIO-v0", plant_seed=3)
    pol = copy.copy(load_policy("sat45"))
    pol.card = {**pol.card, "env_kwargs": {**pol.env_kwargs, "plant_family": "scale=1:2"}}
    with pytest.raises(ValueError, match="plant family.*--plant"):
        quality(pol)
    cfg = EnvConfig(gait="rl_trajectory1", plant_family="scale=1:2", plant_seed=4)
    venv = RabbitIOVectorEnv(3, config=cfg)  # a config, as the single environment takes
    assert [e.config.plant_seed for e in venv.envs] == [4, 5, 6]
    assert all(np.array_equal(e.action_scale, venv.envs[0].action_scale) for e in venv.envs)


def test_with_the_clf_qp_in_the_loop_the_zero_action_is_the_nominal_clf_qp_and_the_exact_one_its_oracle():
    """law="clf-qp": the action's correction is the QP's model. The zero correction is the CLF-QP on the
    nominal model, period by period; the exact correction of a uniform scale is the plant's model, so the
    loss (the model's error on the plant) falls by orders of magnitude and the robot walks."""
    from rabbit_hzd.clf_qp import ClfQpLaw
    from rabbit_hzd.controllers import named_controller
    from rabbit_hzd.walking import WalkConfig, build_closed_loop
    from rl.vector_env import RabbitIOVectorEnv

    gait = load_gait("rl_trajectory1")
    kw = dict(gait="rl_trajectory1", scale=2.0, episode="walk", max_steps=2, init_noise=0.0, law="clf-qp")
    env = RabbitIOEnv(**kw)
    assert isinstance(env.simulator.law, ClfQpLaw) and env.simulator.law.n_hold == N_ACTIONS
    _, infos, obs, term, trunc = run_episode(env, lambda o: np.zeros(N_ACTIONS), options={"x0": gait.x_plus})
    ref = build_closed_loop(gait, WalkConfig(scale=2.0, controller=named_controller("clf-qp"), steps=2)).run()
    assert infos[-1]["steps"] == min(ref.steps_completed, 2)
    for k in (1, 5):  # the states at the period ends are the nominal CLF-QP's
        i = int(np.argmin(np.abs(ref.t - infos[k - 1]["t"])))
        assert abs(ref.t[i] - infos[k - 1]["t"]) < 1e-12
        np.testing.assert_allclose(obs[k], ref.x_local[i], atol=1e-9)
    zero_loss = np.mean([i["loss"] for i in infos])

    def exact(o):
        g, b = env.exact_correction(o)
        return np.clip(env.correction_to_action(g, b), -1, 1)
    _, infos_e, _, term_e, trunc_e = run_episode(env, exact, options={"x0": gait.x_plus})
    assert trunc_e and not term_e and infos_e[-1]["steps"] == 2
    # (not zero: the exact terms are held for 10 ms while the state moves; measured 0.5 % of the zero's)
    assert np.mean([i["loss"] for i in infos_e]) < 0.02 * zero_loss
    # the vector environment steps it period by period, with the same numbers
    venv = RabbitIOVectorEnv(num_envs=2, **kw)
    assert not venv._fast
    o, _ = venv.reset(seed=0)
    o1, r1, *_ = venv.step(np.zeros((2, N_ACTIONS)))
    e1 = RabbitIOEnv(**kw)
    o_single, _ = e1.reset(seed=0)
    os1, rs1, *_ = e1.step(np.zeros(N_ACTIONS))
    np.testing.assert_allclose(o1[0], os1, atol=1e-12)
    assert r1[0] == pytest.approx(rs1, abs=1e-12)
    with pytest.raises(ValueError, match="law 'clf-qp'.*no v_noise"):
        RabbitIOEnv(**dict(kw, v_noise=1.0))
    with pytest.raises(ValueError, match="law must be one of"):
        RabbitIOEnv(**dict(kw, law="mpc"))


def test_the_added_torque_penalty_is_alpha_v_plus_beta_in_betas_box():
    """du_penalty w_u ||(alpha v(x) + beta) / box_beta||^2 at the period start, beside the other terms: the
    same step with and without it differs by exactly that (v of the state the period starts from), and
    the vector environment, which cannot vectorize v(x), steps its sub-environments one by one."""
    import gymnasium as gym

    base = dict(gait="rl_trajectory1", scale=3.0, alive_bonus=0.0, fall_penalty=0.0, init_noise=0.0,
                action_penalty=0.1, beta_penalty=2.0)
    rng = np.random.default_rng(4)
    a = np.clip(rng.normal(scale=0.3, size=N_ACTIONS), -1, 1)
    rewards = []
    for w in (0.0, 3.0):
        env = RabbitIOEnv(du_penalty=w, **base)
        obs, _ = env.reset(seed=0, options={"x0": env.gait.x_plus})
        v = env._original.evaluate(obs[:14])["v"]
        rewards.append(env.step(a)[1])
    box = env.action_scale
    du = (a[:16] * box[:16]).reshape(4, 4, order="F") @ v + a[16:] * box[16:]
    assert rewards[0] - rewards[1] == pytest.approx(3.0 * float(np.sum((du / box[16:]) ** 2)), rel=1e-9)
    with pytest.raises(ValueError, match="du_penalty"):
        RabbitIOEnv(du_penalty=-1.0)
    venv = gym.make_vec("RabbitIO-v0", num_envs=2, du_penalty=1.0, **base)
    assert not venv.unwrapped._fast
    for kw in ({"du_penalty": 1.0}, {"action_map": "alpha_du"}):  # v of the stance state on a plant with motor states
        env = RabbitIOEnv(**dict(base, plant="actuator_lag=0.005", **kw))
        env.reset(seed=0, options={"x0": env.gait.x_plus})
        assert np.isfinite(env.step(a)[1])
