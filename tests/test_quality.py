"""rl.quality: the measures of a learned correction on the plant, and the shipped policies' goals."""
import json
from pathlib import Path

import numpy as np
import pytest

from rabbit_hzd import IOController, RabbitModel, Simulator
from rabbit_hzd.gait import load_gait
from rl.policy import load_policy
from rl.quality import GOALS, QualityConfig, exact_hold, quality, rollout
from rl.rabbit_env import RabbitIOEnv

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
GAIT = "rl_trajectory1"

# the goals' own points (the CLI's defaults walk every 10 N m from 10 to 400 N m and every 0.25
# of scale from 0.5 to 5: minutes, not seconds; docs/rl_results.md holds those)
LADDERS = {
    "scale1.5": QualityConfig(torque_ladder=(105.0,), scale_ladder=(1.25, 1.5, 1.75),
                              untrained_gaits=(), untrained_steps=1, walking_perturbed=1),
    # the untrained gait's 200-step walk is tests/test_paper.py's (Fig. 4, against docs/rl_results.md): 20 here
    "scale3": QualityConfig(torque_ladder=(155.0,), scale_ladder=(1.5, 3.0, 4.0),
                            untrained_gaits=("rl_trajectory2",), untrained_steps=20, walking_perturbed=1),
    "sat45": QualityConfig(torque_ladder=(45.0,), scale_ladder=(1.0,),
                           untrained_gaits=(), untrained_steps=1, walking_perturbed=1),
}


@pytest.fixture(scope="module")
def measured():
    return {name: quality(name, cfg) for name, cfg in LADDERS.items()}


# ------------------------------------------------------------------ the measures themselves
def test_rollout_loss_is_the_environments_loss():
    """Two paths to the per-period loss agree: the Stepper walk of rl.quality and RabbitIO-v0."""
    pol = load_policy("scale3")
    env = pol.make_env(episode="walk", max_steps=3, init_noise=0.0)
    obs, _ = env.reset(seed=0, options={"x0": env.gait.x_plus})
    env_loss = []
    while True:
        obs, _, term, trunc, info = env.step(pol.act(obs))
        env_loss.append(info["loss"])
        if term or trunc:
            break
    r = rollout(GAIT, 3.0, steps=3, hold=lambda x: pol.hold(0.0, x), action=pol.act,
                loss_metric=pol.env_kwargs.get("loss_metric", "output"))
    assert r.steps == 3 and r.stop_reason == "walking"
    np.testing.assert_allclose(r.loss, env_loss, rtol=1e-9)
    assert r.actions.shape == (len(env_loss), 20)


def test_exact_hold_has_no_added_torque_error_and_a_small_loss():
    """Held exact correction: du = du* at every period start (error 0); its loss is the hold's alone."""
    g = load_gait(GAIT)
    ctl = IOController(g)
    r = rollout(GAIT, 3.0, steps=3, hold=exact_hold(ctl, 3.0), measure=True)
    assert r.steps == 3
    assert np.max(r.du_rel) < 1e-12 and np.max(r.alpha_rel) < 1e-12 and np.max(r.beta_rel) < 1e-12
    none = rollout(GAIT, 3.0, steps=1, hold=lambda x: np.zeros(20))  # the original controller
    assert none.stop_reason != "walking" or none.loss.mean() > 100 * r.loss.mean()
    assert r.loss.mean() < 0.01 * none.loss[:20].mean()


def test_oracle_rollout_is_the_plant_model_controller():
    g = load_gait(GAIT)
    plant = RabbitModel(g.params.scaled(3.0))
    res = Simulator(plant, IOController.oracle(g, plant)).run(g.x_plus, max_steps=2)
    r = rollout(GAIT, 3.0, steps=2)
    assert r.steps == 2 and r.peak_torque == pytest.approx(np.abs(res.u).max(), rel=1e-12)
    assert r.mean_abs_torque == pytest.approx(np.abs(res.u).mean(), rel=1e-12)


def test_torque_metric_loss_is_the_added_torque_error():
    """loss_metric='torque': ||(LgLf y)^-1 (v - ydd)||^2 = ||du* - du||^2 / s^2 on a uniform scale."""
    s = 3.0
    env = RabbitIOEnv(gait=GAIT, scale=s, loss_metric="torque", init_noise=(0.02, 0.2))
    x, _ = env.reset(seed=3)  # off the orbit: v != 0, so the alpha v term counts
    assert np.abs(env._original.evaluate(x)["v"]).max() > 0.1
    g, b = env.exact_correction(x)
    rng = np.random.default_rng(0)
    dg, db = rng.normal(size=(4, 4)), rng.normal(scale=5.0, size=4)
    w = np.concatenate([(g + dg).ravel(order="F"), b + db])
    obs = env.simulator.loop.field(x, env._p_field, w)[5]
    v = env._original.evaluate(x)["v"]
    err = dg @ v + db
    np.testing.assert_allclose(obs[16:20] @ obs[16:20], err @ err / s**2, rtol=1e-9)
    out = env.simulator.loop.field(x, env._p_field, np.concatenate([g.ravel(order="F"), b]))[5]
    assert out[16:20] @ out[16:20] < 1e-18


# ------------------------------------------------------------------ the shipped policies
@pytest.mark.parametrize("name", ["scale1.5", "scale3"])
def test_loss_ratio_exact(measured, name):
    q = measured[name]
    assert q["loss_exact"] > 0 and q["loss"] > 0
    assert q["loss_ratio_exact"] == pytest.approx(q["loss"] / q["loss_exact"])
    assert q["loss_ratio_exact"] <= GOALS["loss_ratio_exact"]


@pytest.mark.parametrize("name", ["scale1.5", "scale3", "sat45"])
def test_saturated_fraction(measured, name):
    assert 0 <= measured[name]["saturated_fraction"] <= GOALS["saturated_fraction"]


@pytest.mark.parametrize("name", ["scale1.5", "scale3"])
def test_torque_ratios_to_the_oracle(measured, name):
    q = measured[name]
    assert q["mean_torque_ratio_oracle"] <= GOALS["mean_torque_ratio_oracle"]
    assert q["peak_torque_ratio_oracle"] <= GOALS["peak_torque_ratio_oracle"]


@pytest.mark.parametrize("name,limit", [("scale1.5", 105.0), ("scale3", 155.0), ("sat45", 45.0)])
def test_min_torque_limit(measured, name, limit):
    """The paper's test-time limits (105 / 155 N m; sat45 trained at 45) are walked 50 steps."""
    q = measured[name]
    assert q["min_torque_limit"] is not None and q["min_torque_limit"] <= limit
    walked = dict((lim, n) for lim, n in q["torque_ladder"])
    assert walked[limit] >= 50


@pytest.mark.parametrize("name,lo,hi", [("scale1.5", 1.25, 1.75), ("scale3", 1.5, 4.0)])
def test_scale_band(measured, name, lo, hi):
    """scale3 holds the goal's band [1.5, 4]; scale1.5 holds [1.25, 1.75], short of the goal's
    [1, 3] (docs/rl_results.md, section 8: the exact correction of one plant is wrong on others)."""
    band = measured[name]["scale_band"]
    assert band["contiguous"] and band["low"] <= lo and band["high"] >= hi


def test_untrained_trajectory2(measured):
    """scale3 walks the untrained trajectory 2 (the paper's claim: 200 steps in tests/test_paper.py, 20 here); its
    peak torque there is reported, and misses the goal of 1.2 x the oracle's (docs/rl_results.md, section 8)."""
    u = measured["scale3"]["untrained"]["rl_trajectory2"]
    assert u["steps"] == u["of"] == 20 and u["oracle_steps"] == 20
    assert u["peak_torque_ratio_oracle"] > 0 and u["peak_torque"] >= u["peak_torque_oracle"] * 0.5


@pytest.mark.parametrize("name", ["scale1.5", "scale3"])
def test_added_torque_rel_error(measured, name):
    q = measured[name]
    assert q["added_torque_rel_error"] <= GOALS["added_torque_rel_error"]
    assert q["alpha_rel_error"] >= 0 and q["beta_rel_error"] >= 0  # information only


def test_no_mismatch_has_no_exact_correction_keys(measured):
    q = measured["sat45"]
    assert q["loss_ratio_exact"] is None and q["added_torque_rel_error"] is None
    assert q["goals"]["loss_ratio_exact"]["met"] is None


def test_cli_json_keys(tmp_path):
    """``python -m rl quality POLICY --json`` prints the contract keys (relied on outside)."""
    r = run_cli("rl", "quality", "sat45", "--json", "--torque-ladder", "45,50", "--scale-ladder", "1",
                "--untrained", "none", "--perturbed-starts", "0", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    q = json.loads(r.stdout)
    for key in ("loss_ratio_exact", "saturated_fraction", "mean_torque_ratio_oracle",
                "peak_torque_ratio_oracle", "min_torque_limit", "oracle_min_torque_limit",
                "scale_band", "untrained", "added_torque_rel_error", "alpha_rel_error",
                "beta_rel_error"):
        assert key in q, key
    assert q["min_torque_limit"] == 45.0 and [lim for lim, _ in q["torque_ladder"]] == [45.0, 50.0]
    assert q["untrained"] == {} and len(q["walking"]["walked"]) == 1  # x+ alone
    bad = run_cli("rl", "quality", "nosuch", cwd=ROOT)
    assert bad.returncode == 2 and "nosuch" in bad.stderr and "Traceback" not in bad.stderr
    for args, msg in ((["--torque-ladder", "45,x"], "--torque-ladder"), (["--scale-ladder", "-1"], "--scale-ladder"),
                      (["--untrained", "no_such_gait"], "--untrained"), (["--perturbed-starts", "-1"],
                                                                         "--perturbed-starts")):
        bad = run_cli("rl", "quality", "sat45", *args, cwd=ROOT)
        assert bad.returncode == 2 and msg in bad.stderr and "Traceback" not in bad.stderr, bad.stderr


@pytest.mark.parametrize("name", ["scale1.5", "scale3", "sat45"])
def test_walking_from_x_plus_and_perturbed_starts(measured, name):
    """200 steps from x+ and a perturbed start on the card's setting (sat45: at 45 N m); the
    training evaluation and `python -m rl quality` use 4 (docs/rl_results.md, section 8)."""
    w = measured[name]["walking"]
    assert w["success"] and w["walked"] == [200] * 2
