"""The adaptive estimators sampled inside the compiled loop (csrc/held.c) walk exactly as when Python samples them."""
import numpy as np
import pytest

from rabbit_hzd.controllers import named_controller
from rabbit_hzd.gait import load_gait
from rabbit_hzd.plant import parse_plant
from rabbit_hzd.simulator import CompiledHold
from rabbit_hzd.walking import WalkConfig, build_closed_loop

LAG_PLANT = "scale=2,payload_mass=3,joint_damping=1,actuator_lag=0.005"


def _walk(loop, compiled: bool, steps: int):
    kw = loop.run_kwargs()
    hold = kw["hold"]
    if not compiled:
        hold.compiled_sampler = lambda period: None  # force the Python samples
    else:
        assert isinstance(hold.compiled_sampler(kw["control_period"]), CompiledHold)
    return loop.run(steps=steps, record=True, **kw), hold


@pytest.mark.parametrize("name", ["adaptive-io", "adaptive-io-damping", "adaptive-io-inertial-s2"])
def test_the_compiled_samples_walk_bit_for_bit_as_the_python_ones(name):
    spec = parse_plant(LAG_PLANT)
    loop = build_closed_loop(load_gait("rl_trajectory1"),
                             WalkConfig(plant=spec, controller=named_controller(name), dt=spec.rk4_step()))
    (rp, hp), (rc, hc) = _walk(loop, False, 6), _walk(loop, True, 6)
    assert rp.steps_completed == rc.steps_completed == 6
    assert rp.x.shape == rc.x.shape and np.array_equal(rp.x, rc.x) and np.array_equal(rp.u, rc.u)
    assert np.array_equal(rp.impact_times, rc.impact_times)
    assert hp.history == hc.history and len(hc.history) > 200  # every sample traced, impacts resampled
    assert np.array_equal(hp.state, hc.state) and hc.updates > 150
    assert 1.5 < hc.scale < 3.5  # it estimates a heavier robot than the model (the mass scale is 2, plus the payload)
    if name == "adaptive-io-inertial-s2":
        assert len(hc.history_body) == len(hc.history)
        assert np.array_equal(np.array(hp.history_body), np.array(hc.history_body))


def test_a_hold_the_loop_cannot_run_in_c_is_sampled_from_python():
    """An inner correction (a Python callable) or another period than the estimator's: no compiled sampler."""
    from rabbit_hzd.adaptive import AdaptiveMassScale

    loop = build_closed_loop(load_gait("rl_trajectory1"), WalkConfig(controller=named_controller("adaptive-io")))
    ad = AdaptiveMassScale(loop.nominal, 0.01, inner=lambda t, x: np.zeros(20))
    assert ad.compiled_sampler(0.01) is None
    plain = AdaptiveMassScale(loop.nominal, 0.01)
    assert plain.compiled_sampler(0.02) is None and plain.compiled_sampler(0.01) is not None
    res = loop.run(steps=2, record=False, hold=ad, control_period=0.01)
    assert res.steps_completed == 2 and len(ad.history) > 50


def test_advance_held_on_a_lag_plant_needs_the_first_sample_from_python():
    spec = parse_plant("actuator_lag=0.005")
    loop = build_closed_loop(load_gait("rl_trajectory1"),
                             WalkConfig(plant=spec, controller=named_controller("adaptive-io"), dt=spec.rk4_step()))
    kw = loop.run_kwargs()
    st = loop.start(torque_limit=kw["torque_limit"])
    with pytest.raises(ValueError, match="first sample of a walk with an actuator lag"):
        st.advance_held(kw["hold"].compiled_sampler(0.01))
    hold = kw["hold"]
    w = hold(st.t, st.x)
    adv = st.advance_held(hold.compiled_sampler(0.01), w)
    assert adv.status == "impact" and hold.updates > 30


def test_a_phase_of_more_samples_than_one_trace_buffer_holds_continues_and_keeps_every_sample():
    """At 0.1 ms a phase has about 4300 samples, past the 4096 rows a C call traces: it continues, bit for bit."""
    from dataclasses import replace

    from rabbit_hzd.adaptive import AdaptiveSettings
    from rabbit_hzd.controllers import EstimatedModel

    ctl = replace(named_controller("adaptive-io"), model=EstimatedModel(AdaptiveSettings(period=1e-4)))
    loop = build_closed_loop(load_gait("rl_trajectory1"), WalkConfig(plant=parse_plant("scale=1.5"), controller=ctl))
    (rp, hp), (rc, hc) = _walk(loop, False, 1), _walk(loop, True, 1)
    assert rp.steps_completed == rc.steps_completed == 1 and len(hc.history) > 4096
    assert hp.history == hc.history and np.array_equal(rp.impact_times, rc.impact_times)
    assert np.array_equal(hp.state, hc.state)


def test_one_mass_scale_update_is_the_recursive_least_squares_step_written_out():
    """Two samples a period apart, against the module docstring's regression computed here with numpy."""
    from rabbit_hzd.adaptive import AdaptiveMassScale

    gait = load_gait("rl_trajectory1")
    loop = build_closed_loop(gait, WalkConfig(controller=named_controller("adaptive-io")))
    nom = loop.nominal
    ad = AdaptiveMassScale(nom, 0.01)
    x0 = gait.x_plus
    w0 = ad(0.0, x0)
    assert np.allclose(w0, 0.0) and ad.updates == 0  # the model at first: s_hat = 1, no correction
    x1 = loop.run(x0, steps=1, record=True, hold=lambda t, x: np.zeros(20), control_period=0.01).x_local[10][:14]
    ad(0.01, x1)
    e0, e1 = nom.evaluate(x0), nom.evaluate(x1)
    z = (e1["dy"] - e0["dy"]) / 0.01 - 0.5 * (e0["Lf2y"] + e1["Lf2y"])
    phi = 0.5 * (e0["LgLfy"] @ e0["u_io"] + e1["LgLfy"] @ e1["u_io"])
    p0, lam = ad.settings.p0, ad.settings.forgetting
    gain = p0 / (lam + p0 * phi @ phi)
    theta = 1.0 + gain * phi @ (z - phi)
    assert ad.updates == 1 and ad.theta == pytest.approx(theta, rel=1e-9)
    assert ad.var == pytest.approx((p0 - gain * p0 * phi @ phi) / lam, rel=1e-9)
