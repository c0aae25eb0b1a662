"""rabbit_hzd.adaptive: the IO controller with the mass scale estimated online (no learning)."""
import numpy as np
import pytest

from rabbit_hzd.adaptive import AdaptiveMassScale, AdaptiveSettings
from rabbit_hzd.gait import load_gait
from rabbit_hzd.plant import parse_plant
from rabbit_hzd.walking import ControllerSpec, HeldCorrection, WalkConfig, build_closed_loop


@pytest.fixture(scope="module")
def gait():
    return load_gait("rl_trajectory1")


def _loop(gait, text):
    """A loop whose held correction the run supplies (``run(hold=AdaptiveMassScale(...))``)."""
    ctl = ControllerSpec(correction=HeldCorrection(lambda t, x: np.zeros(20), 0.01, kind="adaptive-io"))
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
    from rabbit_hzd.walking import CONTROLLER_NAMES, WalkConfig, build_closed_loop, named_controller, walk

    assert "adaptive-io" in CONTROLLER_NAMES
    spec = named_controller("adaptive-io")
    assert spec.name == "adaptive-io" and spec.adaptive is not None
    rep = walk(gait, WalkConfig(plant=parse_plant("scale=3"), controller=spec, steps=5))
    assert rep.result.steps_completed == 5
    loop = build_closed_loop(gait, WalkConfig(plant=parse_plant("scale=3"), controller=spec, steps=3))
    a, b = loop.run(record=False), loop.run(record=False)
    assert np.array_equal(a.stats["final_state"], b.stats["final_state"])
    with pytest.raises(ValueError, match="ClosedLoop.run_kwargs"):
        spec.run_kwargs()
    with pytest.raises(ValueError, match="law 'io', model 'io'"):
        ControllerSpec(model="oracle", adaptive=AdaptiveSettings())
    from poincare import analyze_gait

    with pytest.raises(ValueError, match="estimate from step to step"):
        analyze_gait(gait, WalkConfig(controller=spec))
