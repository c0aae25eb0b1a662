"""Fast tests of the hand-written DDPG (``rl`` package)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from rl.ddpg import Actor, Batch, DDPGAgent, DDPGConfig, GaussianNoise, OrnsteinUhlenbeckNoise, ReplayBuffer, td_target
from rl.optim import Adam
from rl.testing import PlainDDPG
from rl.train import agent_from_checkpoint, load_checkpoint, train

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]

# Tiny networks and budgets: Pendulum episodes are 200 steps long.
TINY = DDPGConfig(env_id="Pendulum-v1", total_steps=400, learning_starts=100, batch_size=32,
                  actor_hidden=(32, 32), critic_hidden=(32, 32), eval_every=0, eval_episodes=1,
                  log_every=50, progress=False, torch_threads=1)


def _weights(agent: DDPGAgent) -> list[torch.Tensor]:
    nets = (agent.actor, agent.critic, agent.actor_target, agent.critic_target)
    return [t.detach().clone() for n in nets for t in n.state_dict().values()]


def _assert_same_weights(a: DDPGAgent, b: DDPGAgent) -> None:
    wa, wb = _weights(a), _weights(b)
    assert len(wa) == len(wb)
    for x, y in zip(wa, wb):
        assert torch.equal(x, y)


# --------------------------------------------------------------------- config
def test_config_rejects_bad_values_naming_the_field():
    for kwargs, name in [({"gamma": 1.5}, "gamma"), ({"batch_size": 0}, "batch_size"),
                         ({"tau": 0.0}, "tau"), ({"noise_type": "pink"}, "noise_type"),
                         ({"actor_hidden": ()}, "actor_hidden"), ({"actor_lr": -1.0}, "actor_lr"),
                         ({"grad_clip": -1.0}, "grad_clip"), ({"learning_starts": -1}, "learning_starts")]:
        with pytest.raises(ValueError, match=name):
            DDPGConfig(**kwargs)
    cfg = DDPGConfig(actor_hidden=[8, 4])
    assert cfg.actor_hidden == (8, 4)
    assert DDPGConfig.from_dict(cfg.to_dict()) == cfg


def test_import_rl_is_light():
    code = "import sys, rl; assert 'torch' not in sys.modules, 'torch imported'; print(rl.__all__[0])"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


# --------------------------------------------------------------- components
def test_actor_output_within_bounds_and_numpy_path_matches_torch():
    low, high = np.array([-2.0, 0.0, 10.0]), np.array([1.0, 5.0, 10.5])
    cfg = DDPGConfig(actor_hidden=(16, 16), seed=3)
    agent = DDPGAgent(4, low, high, cfg)
    with torch.no_grad():  # make the pre-tanh activations saturate both ways
        agent.actor.net[-1].weight.mul_(100.0)
    obs = np.random.default_rng(0).standard_normal((500, 4)).astype(np.float32) * 10
    a = agent.act_torch(obs)
    assert np.all(a >= low.astype(np.float32)) and np.all(a <= high.astype(np.float32))
    assert np.any(np.isclose(a, low, atol=1e-3)) and np.any(np.isclose(a, high, atol=1e-3))
    np.testing.assert_allclose(agent.act(obs), a, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(agent.act(obs[0]), a[0], rtol=1e-5, atol=1e-5)
    assert isinstance(agent.actor.action_scale, torch.Tensor)
    assert "action_scale" in dict(agent.actor.named_buffers())
    with pytest.raises(ValueError):
        Actor(2, [1.0], [0.0])


def test_numpy_act_tracks_updates():
    agent = DDPGAgent(3, -np.ones(2), np.ones(2), replace(TINY, seed=1))
    obs = np.ones(3, dtype=np.float32)
    before = agent.act(obs).copy()
    buf = _random_buffer(64, 3, 2)
    for _ in range(5):
        agent.update(buf.sample(16, np.random.default_rng(0)))
    after = agent.act(obs)
    assert not np.allclose(before, after)
    np.testing.assert_allclose(after, agent.act_torch(obs), rtol=1e-5, atol=1e-6)


def test_replay_buffer_wraparound_and_state():
    buf = ReplayBuffer(5, obs_dim=2, action_dim=1)
    for i in range(7):
        buf.add([i, -i], [i / 10], float(i), [i + 1, -i - 1], i == 6)
    assert len(buf) == 5 and buf.pos == 2
    np.testing.assert_array_equal(buf.obs[:, 0], [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buf.rewards[:, 0], [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buf.terminated[:, 0], [0, 1, 0, 0, 0])
    b = buf.gather(np.array([1, 0]))
    assert b.obs.dtype == torch.float32 and b.reward.shape == (2, 1)
    np.testing.assert_array_equal(b.next_obs.numpy(), [[7, -7], [6, -6]])
    other = ReplayBuffer(5, 2, 1)
    other.load_state_dict(buf.state_dict())
    assert other.pos == 2 and len(other) == 5
    np.testing.assert_array_equal(other.obs, buf.obs)


def test_noise_processes():
    rng = np.random.default_rng(0)
    g = GaussianNoise(0.1, np.array([2.0, 0.5]))
    x = np.array([g(rng) for _ in range(20000)])
    np.testing.assert_allclose(x.std(axis=0), [0.2, 0.05], rtol=0.05)
    ou = OrnsteinUhlenbeckNoise(0.5, 0.15, 1e-2, np.array([1.0]))
    y = np.array([ou(rng)[0] for _ in range(2000)])
    lag1 = np.corrcoef(y[:-1], y[1:])[0, 1]
    assert lag1 > 0.9  # temporally correlated, unlike Gaussian noise
    ou.reset()
    assert ou.x[0] == 0.0


# ------------------------------------------------------------------- target
def test_td_target_bootstraps_unless_terminated():
    r = torch.tensor([[1.0], [1.0]])
    done = torch.tensor([[1.0], [0.0]])  # terminated, truncated-or-running
    q = torch.tensor([[10.0], [10.0]])
    torch.testing.assert_close(td_target(r, done, q, 0.9), torch.tensor([[1.0], [10.0]]))


def _random_buffer(n: int, obs_dim: int, act_dim: int, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(n, obs_dim, act_dim)
    for _ in range(n):
        buf.add(rng.standard_normal(obs_dim), rng.uniform(-1, 1, act_dim), rng.standard_normal(),
                rng.standard_normal(obs_dim), rng.random() < 0.3)
    return buf


@pytest.mark.parametrize("terminated", [0.0, 1.0])
def test_update_uses_termination_flag_in_target(terminated):
    cfg = replace(TINY, gamma=0.9)
    agent = DDPGAgent(3, -np.ones(2), np.ones(2), cfg)
    g = torch.Generator().manual_seed(0)
    obs, nxt = torch.randn(8, 3, generator=g), torch.randn(8, 3, generator=g)
    act, rew = torch.rand(8, 2, generator=g) * 2 - 1, torch.randn(8, 1, generator=g)
    term = torch.full((8, 1), terminated)
    with torch.no_grad():
        q = agent.critic(obs, act)
        next_q = agent.critic_target(nxt, agent.actor_target(nxt))
        expected = torch.mean((q - (rew + 0.9 * (1 - terminated) * next_q)) ** 2)
        wrong = torch.mean((q - (rew + 0.9 * terminated * next_q)) ** 2)
    critic_loss, _ = agent.update(Batch(obs, act, rew, nxt, term))
    torch.testing.assert_close(critic_loss, expected)
    assert not torch.isclose(critic_loss, wrong)


class _TerminatingEnv(gym.Env):
    """1-D toy task that terminates after 5 steps (and is truncated after 7 by TimeLimit)."""

    observation_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, terminate: bool = True) -> None:
        self.terminate = terminate
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        obs = np.array([self.t, float(action[0])], np.float32)
        return obs, -float(action[0] ** 2), self.terminate and self.t == 5, False, {}


def test_training_stores_termination_not_truncation():
    gym.register("TestTerminating-v0", entry_point=_TerminatingEnv, max_episode_steps=7,
                 kwargs={"terminate": True})
    gym.register("TestTruncating-v0", entry_point=_TerminatingEnv, max_episode_steps=7,
                 kwargs={"terminate": False})
    cfg = replace(TINY, total_steps=70, learning_starts=20)
    res = train(replace(cfg, env_id="TestTerminating-v0"))
    term = res.buffer.terminated[:70, 0]
    assert np.all(term[4::5] == 1.0) and term.sum() == 14  # every 5th step terminates
    res = train(replace(cfg, env_id="TestTruncating-v0"))
    assert res.episode_steps == list(range(7, 71, 7))  # truncated episodes ended...
    assert res.buffer.terminated[:70].sum() == 0.0  # ...but still bootstrap


# --------------------------------------------------------------- training
def test_smoke_train_pendulum(tmp_path):
    res = train(TINY, out_dir=tmp_path)
    assert res.steps == 400 and len(res.episode_returns) == 2
    assert all(np.isfinite(c) and np.isfinite(a) for _, c, a in res.losses)
    assert [s for s, _, _ in res.losses] == list(range(150, 401, 50))
    assert res.final_eval is not None and np.isfinite(res.final_eval[0])
    for name in ("episodes.csv", "losses.csv", "evals.csv", "checkpoint.pt", "summary.json"):
        assert (tmp_path / name).exists(), name
    lines = (tmp_path / "episodes.csv").read_text().splitlines()
    assert lines[0] == "step,episode,return,length" and lines[1].startswith("200,1,")


def test_checkpoint_roundtrip_weights_only(tmp_path):
    res = train(TINY, out_dir=tmp_path)
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert ckpt["step"] == 400 and ckpt["config"]["actor_hidden"] == [32, 32]
    agent = agent_from_checkpoint(load_checkpoint(tmp_path / "checkpoint.pt"))
    _assert_same_weights(agent, res.agent)
    obs = np.random.default_rng(0).standard_normal((10, 3)).astype(np.float32)
    np.testing.assert_array_equal(agent.act(obs), res.agent.act(obs))
    for k, v in res.agent.actor_opt.state_dict()["state"][0].items():
        assert torch.equal(agent.actor_opt.state_dict()["state"][0][k], v)


def test_same_seed_same_learning_curve_different_seed_differs():
    a, b = train(TINY), train(TINY)
    assert a.episode_returns == b.episode_returns
    assert a.losses == b.losses
    _assert_same_weights(a.agent, b.agent)
    c = train(replace(TINY, seed=1))
    assert c.episode_returns != a.episode_returns
    assert c.losses != a.losses


@pytest.mark.parametrize("noise_type", ["gaussian", "ou"])
def test_resume_equals_straight(tmp_path, noise_type):
    cfg = replace(TINY, noise_type=noise_type, noise_sigma=0.3)
    straight = train(cfg, out_dir=tmp_path / "straight")
    train(cfg, out_dir=tmp_path / "resumed", total_steps=200)
    resumed = train(cfg, out_dir=tmp_path / "resumed", resume=tmp_path / "resumed" / "checkpoint.pt")
    assert resumed.steps == 400
    _assert_same_weights(straight.agent, resumed.agent)
    straight_losses = [row for row in straight.losses if row[0] > 200]
    assert straight_losses and resumed.losses == straight_losses
    assert resumed.episode_returns == straight.episode_returns[1:]
    assert ((tmp_path / "straight" / "episodes.csv").read_text()
            == (tmp_path / "resumed" / "episodes.csv").read_text())


def test_fast_update_matches_plain_reference():
    cfg = DDPGConfig(actor_hidden=(32, 24), critic_hidden=(32, 24), batch_size=16, seed=5, grad_clip=0.0)
    ours = DDPGAgent(5, -2 * np.ones(3), 2 * np.ones(3), cfg)
    plain = PlainDDPG(ours.actor.__class__(5, -2 * np.ones(3), 2 * np.ones(3), (32, 24)),
                            ours.critic.__class__(5, 3, (32, 24)), cfg)
    plain.actor.load_state_dict(ours.actor.state_dict())
    plain.critic.load_state_dict(ours.critic.state_dict())
    plain.actor_target.load_state_dict(ours.actor.state_dict())
    plain.critic_target.load_state_dict(ours.critic.state_dict())
    w0 = ours.actor.net[0].weight.detach().clone()
    buf = _random_buffer(200, 5, 3, seed=2)
    rng = np.random.default_rng(7)
    for _ in range(40):
        idx = rng.integers(0, len(buf), 16)
        c_ref, a_ref = plain.update(buf.obs[idx], buf.actions[idx], buf.rewards[idx],
                                    buf.next_obs[idx], buf.terminated[idx])
        c, a = ours.update(buf.gather(idx))
        assert c.item() == pytest.approx(c_ref, rel=1e-4, abs=1e-6)
        assert a.item() == pytest.approx(a_ref, rel=1e-4, abs=1e-6)
    for net, ref in ((ours.actor, plain.actor), (ours.critic, plain.critic),
                     (ours.actor_target, plain.actor_target), (ours.critic_target, plain.critic_target)):
        for x, y in zip(net.state_dict().values(), ref.state_dict().values()):
            torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-5)
    # The networks did learn (the comparison is not between untouched weights).
    assert (ours.actor.net[0].weight - w0).abs().max() > 1e-3


def test_grad_clip_bounds_update():
    buf = _random_buffer(64, 3, 2)
    idx = np.arange(32)
    free = DDPGAgent(3, -np.ones(2), np.ones(2), replace(TINY, actor_lr=0.1, critic_lr=0.1))
    clipped = DDPGAgent(3, -np.ones(2), np.ones(2), replace(TINY, actor_lr=0.1, critic_lr=0.1, grad_clip=1e-6))
    free.update(buf.gather(idx))
    clipped.update(buf.gather(idx))
    # Adam normalises the step size, so clipping shows in the second-moment state.
    v_free = free.critic_opt.state_dict()["state"][0]["exp_avg_sq"]
    v_clip = clipped.critic_opt.state_dict()["state"][0]["exp_avg_sq"]
    assert v_clip.max() < 1e-12 < v_free.max()


# --------------------------------------------------------------------- CLI
def test_cli_train_and_evaluate_json(tmp_path):
    out = tmp_path / "run"
    cmd = ["rl", "train", "--env", "Pendulum-v1", "--steps", "250", "--seed", "0",
           "--out", str(out), "--learning-starts", "100", "--batch-size", "16", "--actor-hidden", "16",
           "16", "--critic-hidden", "16", "16", "--eval-episodes", "1", "--no-progress"]
    proc = run_cli(*cmd, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert (out / "checkpoint.pt").exists()
    proc = run_cli("rl", "evaluate", str(out / "checkpoint.pt"), "--episodes", "2", "--json", cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert {"mean_return", "std_return"} <= set(res) and len(res["returns"]) == 2
    assert res["mean_return"] == pytest.approx(np.mean(res["returns"]))
    bad = run_cli("rl", "train", "--gamma", "2", cwd=ROOT)
    assert bad.returncode != 0 and "gamma" in bad.stderr


def test_the_agents_adam_is_torchs_fused_adam_bit_for_bit_and_shares_its_checkpoints(tmp_path):
    """rl.optim.Adam (the agent's, no torch.optim.Optimizer) gives the updates of torch.optim.Adam(fused=True)
    exactly, before and after a save and load; either's state_dict loads into the other."""
    cfg = replace(TINY, seed=4)
    fast = DDPGAgent(3, -np.ones(2), np.ones(2), cfg)
    slow = DDPGAgent(3, -np.ones(2), np.ones(2), cfg)
    assert isinstance(fast.actor_opt, Adam) and fast.actor_opt.fused and fast.critic_opt.fused
    slow.actor_opt = torch.optim.Adam(slow.actor_params, lr=cfg.actor_lr, fused=True)
    slow.critic_opt = torch.optim.Adam(slow.critic_params, lr=cfg.critic_lr, fused=True)
    buf = _random_buffer(64, 3, 2)
    rng = np.random.default_rng(0)
    for _ in range(10):
        idx = rng.integers(0, 64, 16)
        assert torch.equal(fast.update(buf.gather(idx))[0], slow.update(buf.gather(idx))[0])
    _assert_same_weights(fast, slow)
    ours, theirs = fast.critic_opt.state_dict(), slow.critic_opt.state_dict()
    assert ours["param_groups"] == theirs["param_groups"] and ours["state"].keys() == theirs["state"].keys()
    for i, entry in theirs["state"].items():
        for key, value in entry.items():
            assert torch.equal(ours["state"][i][key], value), (i, key)
    # a checkpoint of the agent (our Adam's state) and torch's Adam state both load into a fresh agent
    torch.save(fast.state_dict(), tmp_path / "a.pt")
    fresh = DDPGAgent(3, -np.ones(2), np.ones(2), replace(cfg, seed=9))
    fresh.load_state_dict(torch.load(tmp_path / "a.pt", weights_only=True))
    other = DDPGAgent(3, -np.ones(2), np.ones(2), replace(cfg, seed=9))
    other.load_state_dict(slow.state_dict())
    for _ in range(5):
        idx = rng.integers(0, 64, 16)
        batch = buf.gather(idx)
        loss = slow.update(batch)[0]
        assert torch.equal(fresh.update(batch)[0], loss) and torch.equal(other.update(batch)[0], loss)
    _assert_same_weights(fresh, slow)
    slow.actor_opt.load_state_dict(fresh.actor_opt.state_dict())  # and ours into torch's


def test_the_unfused_adam_is_torchs_foreach_adam_to_rounding_and_bad_states_are_refused():
    torch.manual_seed(0)
    net = torch.nn.Linear(5, 3)
    twin = torch.nn.Linear(5, 3)
    twin.load_state_dict(net.state_dict())
    ours = Adam(list(net.parameters()), lr=1e-2, fused=False)
    ref = torch.optim.Adam(twin.parameters(), lr=1e-2, foreach=True)
    for _ in range(20):
        x = torch.randn(8, 5)
        for m, opt in ((net, ours), (twin, ref)):
            for p in m.parameters():
                p.grad = None
            m(x).pow(2).sum().backward()
            opt.step()
    for a, b in zip(net.parameters(), twin.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)
    with pytest.raises(ValueError, match="2 parameters, this optimiser 1"):
        Adam([torch.nn.Parameter(torch.zeros(3))], lr=1e-3).load_state_dict(ours.state_dict())
    with pytest.raises(ValueError, match="shape"):
        Adam([torch.nn.Parameter(torch.zeros(3)), torch.nn.Parameter(torch.zeros(2))],
             lr=1e-3).load_state_dict(ours.state_dict())
    with pytest.raises(ValueError, match="lr"):
        Adam(net.parameters(), lr=float("nan"))
    with pytest.raises(ValueError, match="gradient"):
        Adam([torch.nn.Parameter(torch.zeros(3))], lr=1e-3).step()


def test_zero_init_actor_warmup_from_the_actor_and_on_eval_hook():
    """actor_zero_init starts at the box centre; warmup_random=False explores around it; on_eval stops."""
    cfg = replace(TINY, actor_zero_init=True, warmup_random=False, noise_type="none",
                  total_steps=300, learning_starts=250, eval_every=100)
    agent = DDPGAgent(3, -2 * np.ones(1, np.float32), 2 * np.ones(1, np.float32), cfg)
    assert np.all(agent.act(np.random.default_rng(0).normal(size=(5, 3))) == 0.0)
    calls = []
    res = train(cfg, on_eval=lambda step, ag: calls.append(step) or step >= 200)
    # no noise and a zero actor: every warm-up action is the box centre (random warm-up is not)
    assert np.all(res.buffer.actions[:250] == 0.0)
    assert calls == [100, 200, 200] and res.steps == 200  # stopped early at 200, then final call
    res_random = train(replace(cfg, warmup_random=True, eval_every=0))
    assert np.abs(res_random.buffer.actions[:250]).max() > 0.5


def test_normalize_obs_fixes_the_statistics_of_the_warmup_observations():
    cfg = replace(TINY, normalize_obs=True, total_steps=150, learning_starts=100)
    res = train(cfg)
    obs = res.buffer.obs[:100]
    for net in (res.agent.actor, res.agent.critic, res.agent.actor_target, res.agent.critic_target):
        np.testing.assert_allclose(net.obs_mean.numpy(), obs.mean(0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(net.obs_std.numpy(), np.maximum(obs.std(0), 1e-2), rtol=1e-5)
    x = np.random.default_rng(0).normal(size=(4, 3)).astype(np.float32)
    np.testing.assert_allclose(res.agent.act(x), res.agent.act_torch(x), atol=1e-5)
    plain = train(replace(cfg, normalize_obs=False))
    assert np.all(plain.agent.actor.obs_mean.numpy() == 0) and np.all(plain.agent.actor.obs_std.numpy() == 1)


def test_init_from_starts_from_a_checkpoints_networks(tmp_path):
    first = train(replace(TINY, normalize_obs=True, total_steps=150, learning_starts=100), out_dir=tmp_path)
    cfg = replace(TINY, normalize_obs=True, init_from=str(tmp_path / "checkpoint.pt"), total_steps=1,
                  learning_starts=100)
    second = train(cfg)
    _assert_same_weights(first.agent, second.agent)  # no update yet: the loaded networks
    assert torch.equal(second.agent.actor.obs_mean, first.agent.actor.obs_mean)
    assert second.agent.n_updates == 0  # counters and optimisers start fresh
    # past learning_starts the loaded normalization is kept, not recomputed from the new run
    third = train(replace(cfg, total_steps=150))
    assert third.agent.n_updates > 0
    assert torch.equal(third.agent.actor.obs_mean, first.agent.actor.obs_mean)
    with pytest.raises(ValueError, match="init_from"):
        DDPGConfig(init_from=3)


def test_cli_errors_are_one_line_and_runs_are_not_lost(tmp_path):
    """Missing/bad checkpoints, unknown ids, --out and --resume edges: one line, a clear fix."""
    def rl(*args, cwd=ROOT):
        return run_cli("rl", *args, cwd=cwd)

    def one_line_error(proc, text):
        assert proc.returncode == 2, proc.stderr
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and text in lines[0] and "Traceback" not in proc.stderr, proc.stderr
        assert "weights_only=False" not in proc.stderr

    text = tmp_path / "notes.pt"
    text.write_text("hello")
    torch.save({"a": torch.zeros(2)}, tmp_path / "tensor.pt")
    one_line_error(rl("evaluate", str(tmp_path / "missing.pt")), "no such checkpoint")
    one_line_error(rl("evaluate", str(tmp_path)), "is a directory")
    one_line_error(rl("evaluate", str(text)), "not a checkpoint")
    one_line_error(rl("evaluate", str(tmp_path / "tensor.pt")), "not a checkpoint")
    one_line_error(rl("train", "--env", "Pendulm-v1", "--steps", "10"), "Pendulum-v1")

    small = ["--learning-starts", "100", "--batch-size", "16", "--actor-hidden", "16", "16",
             "--critic-hidden", "16", "16", "--eval-episodes", "1", "--no-progress"]
    out = tmp_path / "run"
    first = rl("train", "--env", "Pendulum-v1", "--steps", "200", "--out", str(out), *small)
    assert first.returncode == 0, first.stderr
    # a non-empty --out is not overwritten without --force
    one_line_error(rl("train", "--env", "Pendulum-v1", "--steps", "200", "--out", str(out), *small),
                   "--force")
    # --steps is the total: a resume that is already there stops with a message
    one_line_error(rl("train", "--resume", str(out / "checkpoint.pt"), "--steps", "150", "--out",
                      str(out), "--no-progress"), "already at step 200")
    # fewer steps than learning starts: trained nothing, said so
    warn = rl("train", "--env", "Pendulum-v1", "--steps", "50", "--out", str(tmp_path / "w"), *small)
    assert warn.returncode == 0 and "no gradient step" in warn.stderr
    # an evaluation with another observation size is refused by name
    one_line_error(rl("evaluate", str(out / "checkpoint.pt"), "--env", "MountainCarContinuous-v0"),
                   "observations")
    # no --out: a default run directory is made and printed
    default = rl("train", "--env", "Pendulum-v1", "--steps", "120", *small, cwd=tmp_path)
    assert default.returncode == 0, default.stderr
    made = list((tmp_path / "runs").glob("Pendulum-v1-s0-*"))
    assert len(made) == 1 and (made[0] / "checkpoint.pt").exists()
    assert "runs/Pendulum-v1-s0-" in default.stderr


def test_a_resume_from_an_older_checkpoint_drops_the_rows_written_after_it(tmp_path):
    """44: a run interrupted after its last checkpoint had written rows past it; `--resume` appended them again
    (an episode twice). The logs are cut back to the checkpoint's step first."""
    import shutil

    straight = tmp_path / "straight"
    train(TINY, out_dir=straight)
    run = tmp_path / "run"
    train(TINY, out_dir=run, total_steps=200)
    shutil.copy(run / "checkpoint.pt", tmp_path / "at200.pt")
    train(TINY, out_dir=run, resume=run / "checkpoint.pt")  # on to 400: rows past the step-200 checkpoint
    shutil.copy(tmp_path / "at200.pt", run / "checkpoint.pt")  # as if killed right after step 200's checkpoint
    train(TINY, out_dir=run, resume=run / "checkpoint.pt")
    for name in ("episodes.csv", "losses.csv"):
        assert (run / name).read_text() == (straight / name).read_text(), name
    steps = [line.split(",")[0] for line in (run / "evals.csv").read_text().splitlines()[1:]]
    assert steps == ["200", "400"]  # the 200-step run's own final evaluation, then the resumed run's: none twice


def test_a_diverged_or_edited_checkpoint_is_refused_and_divergence_is_an_error(tmp_path):
    """44: learning rates of 1e30 ended in an 'action contains non-finite values' traceback and a diverged run
    saved a NaN checkpoint with exit 0; edited checkpoints (NaN weights, step -5, version 99) were accepted."""
    from rl.__main__ import main
    from rl.train import CheckpointError, TrainingDiverged, load_checkpoint

    with pytest.raises(TrainingDiverged, match="diverged"):
        train(replace(TINY, actor_lr=1e30, critic_lr=1e30), out_dir=tmp_path / "div")
    assert not (tmp_path / "div" / "checkpoint.pt").exists()  # nothing saved from a diverged agent
    train(TINY, out_dir=tmp_path / "ok", total_steps=200)
    good = torch.load(tmp_path / "ok" / "checkpoint.pt", weights_only=True)
    for name, edit, fragment in (
            ("nan", lambda c: c["agent"]["actor"].__setitem__(next(iter(c["agent"]["actor"])), torch.tensor(
                [float("nan")])), "non-finite"),
            ("step", lambda c: c.__setitem__("step", -5), "step -5"),
            ("version", lambda c: c.__setitem__("version", 99), "format version 99")):
        ckpt = torch.load(tmp_path / "ok" / "checkpoint.pt", weights_only=True)
        edit(ckpt)
        path = tmp_path / f"{name}.pt"
        torch.save(ckpt, path)
        with pytest.raises(CheckpointError, match=fragment):
            load_checkpoint(path)
        assert main(["evaluate", str(path), "--episodes", "1"]) == 2
    assert good["step"] == 200


def test_a_run_started_from_a_policy_acts_as_the_policy_until_it_learns():
    """init_actor_from: the actor and its target start as a shipped policy's actor (its observation normalization
    kept, not recomputed), the critic fresh; a run that has not updated yet acts as the policy. An environment whose
    action box is not the policy's, an actor of other layers, a policy that does not load and init_from beside it
    are refused."""
    from rl.ddpg_config import DDPGConfig
    from rl.policy import load_policy

    pol = load_policy("scale3")
    kw = dict(pol.env_kwargs, episode="step")  # the card's action box
    # learning_starts = total_steps: the step at which a run would set its observation normalization is reached
    base = dict(env_id="RabbitIO-v0", total_steps=2, learning_starts=2, warmup_random=False,
                normalize_obs=True, eval_every=1_000, eval_episodes=1, progress=False, init_actor_from="scale3")
    res = train(DDPGConfig(env_kwargs=kw, **base))
    assert res.steps == 2
    obs = pol.obs_mean + pol.obs_std * np.random.default_rng(0).normal(size=(8, pol.obs_mean.size))
    np.testing.assert_allclose(res.agent.act(obs), pol.act(obs), atol=1e-5)  # float32 actor against float64
    for net in (res.agent.actor, res.agent.critic, res.agent.actor_target, res.agent.critic_target):
        np.testing.assert_allclose(net.obs_mean.numpy(), pol.obs_mean, rtol=1e-6)  # kept, not recomputed
    for cfg_kw, match in ((dict(env_kwargs=dict(kw, action_scale=[1.0] * 20)), "action box"),
                          (dict(env_kwargs=dict(kw, law="clf-qp")), "acts in law"),
                          (dict(env_kwargs=kw, actor_hidden=(64, 64)), "do not fit"),
                          (dict(env_kwargs=kw, init_actor_from="no-such-policy"), "no-such-policy")):
        with pytest.raises(ValueError, match=match):
            train(DDPGConfig(**{**base, **cfg_kw}))
    with pytest.raises(ValueError, match="give one"):
        DDPGConfig(**{**base, "init_from": "a.pt"}, env_kwargs=kw)
