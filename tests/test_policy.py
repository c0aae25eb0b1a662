"""Trained-policy files: safe loading, the policy as the simulator's held input, the CLIs."""
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from rabbit_hzd.controllers import Controller, HeldCorrection, IOLaw, TorqueLimit, named_controller
from rabbit_hzd.gait import load_gait
from rabbit_hzd.walking import WalkConfig, walk
from rl.ddpg import DDPGAgent, DDPGConfig
from rl.policy import PolicyError, load_policy, save_policy
from rl.rabbit_env import RabbitIOEnv

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


def _card(env: RabbitIOEnv) -> dict:
    return {"env_id": "RabbitIO-v0", "env_kwargs": env.resolved_kwargs(), "hidden": [16, 8],
            "steps": 0, "seed": 0, "command": "test"}


@pytest.fixture(scope="module")
def env():
    return RabbitIOEnv(init_noise=0.0)


@pytest.fixture(scope="module")
def zero_policy(tmp_path_factory, env):
    """A policy whose actor outputs zero: the RL-enhanced controller without a correction."""
    cfg = DDPGConfig(actor_hidden=(16, 8), critic_hidden=(16, 8), actor_zero_init=True)
    agent = DDPGAgent(14, -np.ones(20, np.float32), np.ones(20, np.float32), cfg)
    return save_policy(tmp_path_factory.mktemp("pol") / "zero", agent, _card(env))


def test_round_trip_matches_the_agent(tmp_path, env):
    cfg = DDPGConfig(actor_hidden=(16, 8), critic_hidden=(16, 8), seed=3)
    agent = DDPGAgent(14, -np.ones(20, np.float32), np.ones(20, np.float32), cfg)
    mean, std = env.gait.nodes_x.mean(0), env.gait.nodes_x.std(0) + 0.1
    path = save_policy(tmp_path / "p", agent, _card(env), obs_mean=mean, obs_std=std)
    pol = load_policy(path)
    x = env.gait.nodes_x[:5]
    with torch.no_grad():
        ref = agent.actor(torch.as_tensor((x - mean) / std, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(pol.act(x), ref, atol=1e-6)
    al, be = pol.correction(x[0])
    al_env, be_env = env.action_to_correction(np.clip(pol.act(x[0]), -1, 1))
    np.testing.assert_allclose(al, al_env, rtol=1e-14)
    np.testing.assert_allclose(be, be_env, rtol=1e-14)
    assert pol.gait == "nominal" and pol.epsilon == 0.1 and pol.agent_period == env.agent_period
    # by default the actor's own normalization is saved (the path the shipped policies took)
    agent.set_obs_normalization(mean, std)
    own = load_policy(save_policy(tmp_path / "own", agent, _card(env)))
    np.testing.assert_allclose(own.act(x), agent.act(x), atol=1e-6)
    np.testing.assert_allclose(own.obs_mean, mean, rtol=1e-6)


def test_zero_policy_walks_exactly_like_the_original_controller(zero_policy):
    gait = load_gait("nominal")
    pol = load_policy(zero_policy)
    spec = Controller(correction=HeldCorrection(pol.hold, pol.agent_period, kind="rl"))
    rl_run = walk(gait, WalkConfig(scale=1.5, steps=4, controller=spec))
    io_run = walk(gait, WalkConfig(scale=1.5, steps=4))
    assert rl_run.steps_completed == io_run.steps_completed == 4
    assert rl_run.summary()["controller"] == "rl" and io_run.summary()["controller"] == "io"
    np.testing.assert_allclose(rl_run.result.post_impact_states, io_run.result.post_impact_states,
                               atol=1e-9)
    with pytest.raises(ValueError, match="HeldCorrection.period"):
        HeldCorrection(pol.hold, 0.0, kind="rl")


def test_bad_policy_files_get_one_line_errors(tmp_path, zero_policy):
    text = tmp_path / "notes.pt"
    text.write_text("hello")
    text.with_suffix(".json").write_text(json.dumps({"env_id": "x", "env_kwargs": {}, "hidden": []}))
    torch.save({"a": torch.zeros(2)}, tmp_path / "other.pt")
    (tmp_path / "other.json").write_text(text.with_suffix(".json").read_text())
    nocard = tmp_path / "nocard.pt"
    nocard.write_bytes(Path(zero_policy).read_bytes())
    badcard = tmp_path / "badcard.pt"
    badcard.write_bytes(Path(zero_policy).read_bytes())
    badcard.with_suffix(".json").write_text("{not json")
    cases = [("no_such_policy", "not a shipped name"), (str(tmp_path), "no file"),
             (str(text), "not a policy file"), (str(tmp_path / "other.pt"), "no actor layers"),
             (str(nocard), "has no card"), (str(badcard), "not valid JSON")]
    for arg, msg in cases:
        with pytest.raises(PolicyError, match=msg) as info:
            load_policy(arg)
        assert "\n" not in str(info.value) and "weights_only=False" not in str(info.value)


def test_simulate_and_poincare_cli_with_a_policy(zero_policy):
    run = lambda *a: run_cli(*a, cwd=ROOT)
    p = run("rabbit_hzd", "simulate", "--controller", "rl", "--policy", str(zero_policy), "--steps",
            "3", "--scale", "1.5", "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["steps_completed"] == 3 and out["controller"] == "rl" and out["gait"] == "nominal"
    assert out["policy"] == "zero" and out["scale"] == 1.5 and out["epsilon"] == 0.1
    assert out["torque_limit"] is None
    p2 = run("rabbit_hzd", "simulate", "--steps", "3", "--scale", "1.5", "--json", "--perturb", "0.02",
             "--seed", "4")
    p3 = run("rabbit_hzd", "simulate", "--steps", "3", "--scale", "1.5", "--json", "--perturb", "0.02",
             "--seed", "4")
    assert p2.returncode == 0, p2.stderr
    o2, o3 = json.loads(p2.stdout), json.loads(p3.stdout)
    assert o2["perturb"] == 0.02 and o2["seed"] == 4 and o2 == {**o3, "wall_seconds": o2["wall_seconds"]}
    assert o2["tracking_error_per_step"][0] > out["tracking_error_per_step"][0]  # started off the orbit
    bad = run("rabbit_hzd", "simulate", "--controller", "rl")
    assert bad.returncode != 0 and "--policy" in bad.stderr
    pc = run("poincare", "--controller", "rl", "--policy", str(zero_policy), "--json")
    assert pc.returncode == 0, pc.stderr
    res = json.loads(pc.stdout)
    ref = json.loads(run("poincare", "--json").stdout)
    assert res["policy"] == "zero" and res["stable"]
    assert res["eigenvalue_magnitudes"][0] == pytest.approx(ref["eigenvalue_magnitudes"][0], abs=2e-3)


@pytest.mark.parametrize("name", sorted(__import__("rl.policy", fromlist=["x"]).shipped_policies()))
def test_shipped_policy_walks_its_setting(name):
    """Each shipped policy loads safely, states its setting, and walks 20 steps in it from x+."""
    pol = load_policy(name)
    card = pol.card
    assert card["name"] == name and card["env_id"] == "RabbitIO-v0"
    for key in ("steps", "seed", "wall_time_s", "command", "evaluation"):
        assert key in card, key
    assert card["command"] == f"python -m rl train --recipe {name} --seed {card['seed']}"
    kw = pol.env_kwargs
    gait = load_gait(kw["gait"])
    lim = kw.get("torque_limit")
    limit = None if lim is None else float(np.max(lim))
    spec = Controller(law=IOLaw(epsilon=pol.epsilon), limit=TorqueLimit(limit),
                      correction=HeldCorrection(pol.hold, pol.agent_period, kind="rl", source=name))
    cfg = WalkConfig(scale=kw["scale"], steps=20, controller=spec)
    rep = walk(gait, cfg)
    assert rep.steps_completed == 20, rep.result.stop_reason
    # and the original controller does not, in the same setting (what the policy is for)
    orig = walk(gait, WalkConfig(scale=cfg.scale, controller=named_controller("io", torque_limit=limit), steps=20))
    assert orig.steps_completed < 20
    if lim is not None:
        assert np.abs(rep.result.u).max() <= float(np.max(lim)) + 1e-9


def test_a_card_whose_gait_file_is_on_another_machine_still_loads(tmp_path):
    """The actor does not need the gait to act: a card naming a gait file that is not here loads (the
    commands that walk take --gait), while an unknown gait *name* is refused naming the card."""
    import json
    import shutil

    from rl.policy import POLICY_DIR, PolicyError, load_policy

    shutil.copy(POLICY_DIR / "scale3.pt", tmp_path / "p.pt")
    card = json.loads((POLICY_DIR / "scale3.json").read_text())
    card["env_kwargs"]["gait"] = "/elsewhere/gaits/my_gait.json"
    (tmp_path / "p.json").write_text(json.dumps(card))
    assert load_policy(tmp_path / "p.pt").card["env_kwargs"]["gait"] == "/elsewhere/gaits/my_gait.json"
    card["env_kwargs"]["gait"] = "nosuchgait"
    (tmp_path / "p.json").write_text(json.dumps(card))
    with pytest.raises(PolicyError, match="p.json.*nosuchgait"):
        load_policy(tmp_path / "p.pt")


def test_read_card_gives_the_card_of_load_policy_without_the_weights():
    from rl.policy import read_card

    assert read_card("scale3") == load_policy("scale3").card
    with pytest.raises(PolicyError, match="no policy 'nosuch'"):
        read_card("nosuch")
