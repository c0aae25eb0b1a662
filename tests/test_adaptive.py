"""rabbit_hzd.adaptive: the IO controller with the mass scale estimated online (no learning)."""
import numpy as np
import pytest

from rabbit_hzd.adaptive import AdaptiveMassScale, AdaptiveSettings
from rabbit_hzd.controllers import Controller, ControllerDefinitionError, EstimatedModel, HeldCorrection, PlantModel
from rabbit_hzd.gait import load_gait
from rabbit_hzd.plant import parse_plant
from rabbit_hzd.walking import WalkConfig, build_closed_loop


@pytest.fixture(scope="module")
def gait():
    return load_gait("rl_trajectory1")


def _loop(gait, text):
    """A loop whose held correction the run supplies (``run(hold=AdaptiveMassScale(...))``)."""
    ctl = Controller(correction=HeldCorrection(lambda t, x: np.zeros(20), 0.01, kind="adaptive-io"))
    return build_closed_loop(gait, WalkConfig(plant=parse_plant(text), controller=ctl))


@pytest.mark.parametrize("scale", [1.5, 3.0])
def test_the_estimate_is_the_plants_mass_scale_and_the_walk_holds_where_io_falls(gait, scale):
    """On a uniformly scaled plant ydd = Lf2y + (1/s) LgLfy u holds exactly, so the least squares on the
    periods' mean accelerations (exact) and trapezoids of the model terms find s to well under 1 %."""
    loop = _loop(gait, f"scale={scale}")
    ad = AdaptiveMassScale(loop.nominal, 0.01)
    res = loop.run(steps=10, record=False, hold=ad)
    assert res.steps_completed == 10 and res.stop_reason == "max_steps"
    assert abs(ad.scale - scale) < 0.01 * scale and ad.updates > 100
    assert abs(ad.history[10][1] - scale) < 0.02 * scale  # within ten periods of the start
    io = build_closed_loop(gait, WalkConfig(plant=parse_plant(f"scale={scale}"))).run(steps=10, record=False)
    assert io.steps_completed == 0  # the paper's IO controller falls in its first step


def test_a_new_walk_starts_from_the_model_and_a_lag_plant_runs(gait):
    loop = _loop(gait, "scale=2,actuator_lag=0.005,payload_mass=3")
    ad = AdaptiveMassScale(loop.nominal, 0.01)
    first = loop.run(steps=3, record=False, hold=ad)
    assert first.steps_completed == 3 and ad.scale > 1.5  # the least-squares scale of a plant it cannot model
    n = len(ad.history)
    ad(0.0, gait.x_plus)  # an earlier time: a new walk
    assert len(ad.history) == 1 < n and ad.updates == 0 and ad.history[0][1] == 1.0


@pytest.mark.parametrize("kw, field", [({"forgetting": 0.0}, "forgetting"), ({"forgetting": 1.5}, "forgetting"),
                                       ({"p0": -1.0}, "p0"), ({"scale_min": 2.0}, "scale_min < 1"),
                                       ({"min_excitation": -1.0}, "min_excitation")])
def test_bad_settings_are_refused_naming_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        AdaptiveSettings(**kw)


def test_a_bad_period_is_refused(gait):
    loop = _loop(gait, "scale=2")
    with pytest.raises(ValueError, match="period"):
        AdaptiveMassScale(loop.nominal, 0.0)
    with pytest.raises(ValueError, match="period"):
        AdaptiveMassScale(loop.nominal, float("nan"))


def test_adaptive_io_is_a_named_controller_of_walks_and_sweeps(gait):
    """``adaptive-io`` wherever the core's controllers are named: a fresh estimator per run (two runs of one loop
    are the same walk), the torque limit in its regressor, and no Poincare map (its estimate is a state of its own)."""
    from rabbit_hzd.controllers import NAMES, named_controller
    from rabbit_hzd.walking import WalkConfig, build_closed_loop, walk

    assert "adaptive-io" in NAMES
    spec = named_controller("adaptive-io")
    assert spec.name == "adaptive-io" and spec.adaptive is not None
    rep = walk(gait, WalkConfig(plant=parse_plant("scale=3"), controller=spec, steps=5))
    assert rep.result.steps_completed == 5
    loop = build_closed_loop(gait, WalkConfig(plant=parse_plant("scale=3"), controller=spec, steps=3))
    a, b = loop.run(record=False), loop.run(record=False)
    assert np.array_equal(a.stats["final_state"], b.stats["final_state"])
    with pytest.raises(ValueError, match="ClosedLoop.run_kwargs: this loop runs 'adaptive-io', not 'io'"):
        loop.run_kwargs(named_controller("io"))
    with pytest.raises(ControllerDefinitionError, match="estimated model runs the IO law"):
        Controller(law=named_controller("clf-qp").law, model=EstimatedModel(AdaptiveSettings()))
    assert PlantModel() != EstimatedModel()
    from poincare import analyze_gait

    with pytest.raises(ValueError, match="estimate from step to step"):
        analyze_gait(gait, WalkConfig(controller=spec))


def test_an_inner_correction_is_scaled_with_the_estimate(gait):
    """u = s_hat (u_IO + alpha_r v + beta_r) at each sample: the held terms of the composition, against the
    torque computed from the model's terms at the sample state."""
    loop = _loop(gait, "scale=2.5")
    rng = np.random.default_rng(3)
    w_r = 0.1 * rng.standard_normal(20)
    ad = AdaptiveMassScale(loop.nominal, 0.01, inner=lambda t, x: w_r)
    res = loop.run(steps=2, record=False, hold=ad)
    assert res.steps_completed == 2 and abs(ad.scale - 2.5) < 0.05  # the estimate is not disturbed by the inner one
    x = gait.x_plus
    s_hat = ad.scale
    w = ad.compose(ad.last_sample_time + 0.01, x, w_r)  # one more sample, at x
    s_hat = ad.history[-1][1]
    ev = loop.nominal.evaluate(x)
    u = ev["u_io"] + w[:16].reshape(4, 4, order="F") @ ev["v"] + w[16:]
    u_r = ev["u_io"] + w_r[:16].reshape(4, 4, order="F") @ ev["v"] + w_r[16:]
    assert np.allclose(u, s_hat * u_r, rtol=1e-10, atol=1e-9)
    with pytest.raises(ValueError, match="inner correction must be 20 finite"):
        ad.compose(ad.last_sample_time + 0.01, x, np.full(20, np.nan))
    with pytest.raises(ValueError, match="inner must be callable"):
        AdaptiveMassScale(loop.nominal, 0.01, inner=3.0)


def test_a_correction_inside_the_adaptive_controller_is_a_controller_spec(gait):
    """Controller(model=EstimatedModel(...), correction=...) runs the correction as the estimator's inner one; its
    period must be the estimator's."""
    w_r = np.zeros(20)
    w_r[16:] = [2.0, -1.0, 0.5, 0.0]
    corr = HeldCorrection(lambda t, x: w_r, 0.01, kind="rl")
    spec = Controller(model=EstimatedModel(AdaptiveSettings()), correction=corr)
    assert spec.name == "adaptive-io+rl"
    loop = build_closed_loop(gait, WalkConfig(plant=parse_plant("scale=2"), controller=spec))
    kw = loop.run_kwargs()
    assert kw["hold"].inner is not None
    res = loop.run(steps=3, record=False, **kw)
    ref_loop = _loop(gait, "scale=2")
    ref = ref_loop.run(steps=3, record=False, hold=AdaptiveMassScale(ref_loop.nominal, 0.01,
                                                                     inner=lambda t, x: w_r))
    assert res.steps_completed == ref.steps_completed == 3
    assert np.allclose(res.post_impact_states, ref.post_impact_states, atol=1e-12)
    with pytest.raises(ValueError, match="its period is the estimator's"):
        Controller(model=EstimatedModel(AdaptiveSettings()), correction=HeldCorrection(lambda t, x: w_r, 0.02,
                                                                                       kind="rl"))


@pytest.mark.parametrize("damping", [2.0])
def test_the_joint_damping_is_estimated_and_compensated(gait, damping):
    """ydd = Lf2y + (1/s) LgLfy (u - b dq_a) is linear in (1/s, b/s): the two-parameter least squares finds
    the plant's mass scale and damping, and compensating the friction brings the loss (against the held
    exact correction) to that of the same mass scale without friction, where the mass scale alone reads the
    friction as mass."""
    from rabbit_hzd.controllers import named_controller
    from rl.quality import EXACT, rollout

    def ratio(text, d):
        loop = _loop(gait, text)
        ad = AdaptiveMassScale(loop.nominal, 0.01, settings=AdaptiveSettings(damping=d))
        r = rollout(gait, 2.0, plant=text, steps=20, hold=ad, timed=True)
        assert r.steps == 20
        return r.loss.mean() / rollout(gait, 2.0, plant=text, steps=20, hold=EXACT).loss.mean(), ad

    text = f"scale=2,joint_damping={damping}"
    frictionless, _ = ratio("scale=2", True)
    with_b, ad = ratio(text, True)
    assert abs(ad.damping - damping) < 0.05 * damping and abs(ad.scale - 2.0) < 0.02
    without_b, ad0 = ratio(text, False)
    assert ad0.damping == 0.0 and ad0.scale > 2.04  # the friction read as mass
    assert with_b < 1.25 * frictionless and without_b > 2.0 * frictionless
    spec = named_controller("adaptive-io-damping")
    assert spec.adaptive.damping and spec.name == "adaptive-io-damping"
