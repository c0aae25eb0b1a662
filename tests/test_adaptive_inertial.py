"""rabbit_hzd.adaptive.AdaptiveInertial: the nine inertial parameters, the damping and the lag estimated online."""
import dataclasses

import numpy as np
import pytest

from rabbit_hzd.adaptive import AdaptiveInertial, AdaptiveSettings, adaptive_hold, inertial_regressor
from rabbit_hzd.controllers import NAMES as CONTROLLER_NAMES
from rabbit_hzd.controllers import named_controller
from rabbit_hzd.gait import load_gait
from rabbit_hzd.model import RabbitModel
from rabbit_hzd.params import RabbitParams
from rabbit_hzd.plant import parse_plant
from rabbit_hzd.walking import WalkConfig, build_closed_loop

PLANT = "scale=2.5,femur_scale=1.2,tibia_scale=0.8,torso_com_shift=0.04,payload_mass=3,joint_damping=1.5"
"""A plant of issue 27's family that no mass scale describes (per-link scales, COM, payload, damping)."""


@pytest.fixture(scope="module")
def gait():
    return load_gait("rl_trajectory1")


def test_the_regressors_are_the_pinned_stance_dynamics():
    """dM/dt + F = B_a (u - b dq_act) along the constrained dynamics of a plant with damping and rotor inertia,
    with M = Y_M pi + M_rest and F = Y_F pi + F_rest (dM/dt by a central difference along xdot)."""
    params = dataclasses.replace(parse_plant(PLANT).apply(RabbitParams()), rotor_inertia_on=True)
    model = RabbitModel(params)
    body = params.body_vector()
    pi = body[:9]
    reg = inertial_regressor()
    rng = np.random.default_rng(0)
    gait = load_gait("rl_trajectory1")
    B = np.asarray(model.B)[2:]
    for _ in range(3):
        x = gait.x_plus.copy()
        x[2:7] += 0.1 * rng.standard_normal(5)
        x[9:14] += 0.5 * rng.standard_normal(5)
        J = model.J_stance(x[:7])
        x[7:9] = -J[:, 2:] @ x[9:14]  # the hip velocity of a fixed stance foot
        u = 20.0 * rng.standard_normal(4)
        ddq, _ = model.forward_dynamics(x, u)
        xdot = np.r_[x[7:], ddq]

        def momentum(xx):
            YM, _, M0, _ = reg(xx, body)
            return YM @ pi + M0

        h = 1e-6
        dM = (momentum(x + h * xdot) - momentum(x - h * xdot)) / (2 * h)
        _, YF, _, F0 = reg(x, body)
        lhs = dM + YF @ pi + F0
        rhs = B @ (u - params.joint_damping * x[9:13])
        assert np.allclose(lhs, rhs, atol=1e-5 * max(1.0, np.abs(rhs).max())), (lhs, rhs)


def test_on_a_plant_no_mass_scale_describes_the_estimate_is_its_held_exact_correction(gait):
    """Per-link scales, a COM shift, a payload and damping: the estimated model's IO controller walks, its loss
    over the second half of 20 steps is the held exact correction's (to 10 %), and the damping is found to 5 %,
    where the mass-scale-and-damping estimator stays above twice the exact loss."""
    from rl.quality import EXACT, rollout

    spec = parse_plant(PLANT)
    exact = rollout(gait, spec.scale, plant=spec, steps=20, hold=EXACT)
    nominal = build_closed_loop(gait, WalkConfig(plant=spec)).nominal
    late = slice(len(exact.loss) // 2, None)
    out = {}
    for name in ("adaptive-io-inertial", "adaptive-io-damping"):
        ad = adaptive_hold(nominal, 0.01, None, named_controller(name).adaptive)
        r = rollout(gait, spec.scale, plant=spec, steps=20, hold=ad, timed=True)
        assert r.steps == 20
        out[name] = (r.loss[late].mean() / exact.loss[late].mean(), ad)
    ratio, ad = out["adaptive-io-inertial"]
    assert isinstance(ad, AdaptiveInertial) and ad.updates > 500
    assert ratio < 1.1, ratio
    assert abs(ad.damping - 1.5) < 0.05 * 1.5 and ad.lag < 1e-3  # no lag on this plant
    assert abs(ad.scale - spec.scale) < 0.15 * spec.scale
    # the parameters the walk excites: the torso's and the tibia's first moments and inertias
    true = spec.apply(RabbitParams()).body_vector()
    for i in (3, 5, 6, 8):
        assert abs(ad.body[i] / true[i] - 1) < 0.05, (i, ad.body[i] / true[i])
    assert out["adaptive-io-damping"][0] > 2.0 * ratio


def test_the_lag_is_estimated_and_a_new_walk_starts_from_the_model(gait):
    """A first-order motor lag of 8 ms, ``u_applied ~ u - T du/dt``: its regressor column is the change of the
    command over the period; the estimate lands within 30 % and the walk holds."""
    spec = parse_plant("scale=2,actuator_lag=0.008")
    loop = build_closed_loop(gait, WalkConfig(plant=spec, controller=named_controller("adaptive-io-inertial")))
    ad = loop.run_kwargs()["hold"]
    res = loop.run(steps=5, record=False, hold=ad)
    assert res.steps_completed == 5
    assert abs(ad.lag - 0.008) < 0.3 * 0.008, ad.estimate
    ad(0.0, gait.x_plus)  # an earlier time: a new walk from the model
    assert ad.updates == 0 and np.array_equal(ad.estimate, np.r_[np.ones(9), 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        ad(0.01, np.full(14, np.nan))


def test_the_inertial_controller_is_named_and_its_settings_checked(gait):
    assert "adaptive-io-inertial" in CONTROLLER_NAMES
    spec = named_controller("adaptive-io-inertial")
    assert spec.name == "adaptive-io-inertial" and spec.adaptive.parameters == "inertial"
    with pytest.raises(ValueError, match="damping=True"):
        AdaptiveSettings(parameters="inertial")
    with pytest.raises(ValueError, match="parameters must be one of"):
        AdaptiveSettings(parameters="masses", damping=True)
    with pytest.raises(ValueError, match="ridge"):
        AdaptiveSettings(parameters="inertial", damping=True, ridge=0.0)
    with pytest.raises(ValueError, match="observe must be True or False"):
        AdaptiveSettings(observe=1)
    with pytest.raises(ValueError, match="initial_scale"):
        AdaptiveSettings(parameters="inertial", damping=True, initial_scale=50.0)
    s2 = named_controller("adaptive-io-inertial-s2")
    assert s2.name == "adaptive-io-inertial-s2" and s2.adaptive.initial_scale == 2.0
    ad = adaptive_hold(build_closed_loop(gait, WalkConfig()).nominal, 0.01, None, s2.adaptive)
    assert np.array_equal(ad.estimate[:9], np.full(9, 2.0)) and ad.scale == pytest.approx(2.0)
    nominal = build_closed_loop(gait, WalkConfig()).nominal
    with pytest.raises(ValueError, match="parameters='inertial'"):
        AdaptiveInertial(nominal, 0.01, settings=AdaptiveSettings())


def test_the_estimate_is_clipped_and_kept_physical(gait):
    """Data that ask for a torso lighter than its own first moment allows, a femur 50 x the model's, negative
    damping and a 1 s lag: each ratio within [scale_min, scale_max], the damping in [0, damping_max], the lag in
    [0, 50 ms], and every link's inertia about its COM, J - (m c)^2 / m, positive."""
    nominal = build_closed_loop(gait, WalkConfig()).nominal
    ad = AdaptiveInertial(nominal, 0.01, settings=named_controller("adaptive-io-inertial").adaptive)
    target = np.zeros(12)
    target[0] = 1.0  # the uniform scale
    target[1 + 6] = -0.95  # J_torso at 5 % of the model's: below (m c)^2 / m
    target[1 + 1] = 49.0  # m_femur 50 x
    target[10], target[11] = -1.0, 1.0  # damping, lag
    phi = 100.0 * np.eye(12)
    ad._update_inertial(phi @ target, phi)
    st = ad.settings
    assert np.all(ad.estimate[:9] >= st.scale_min) and np.all(ad.estimate[:9] <= st.scale_max)
    assert ad.estimate[1] == st.scale_max and ad.damping == 0.0 and ad.lag == 0.05
    b = ad.body
    m, mc, J = b[:3], b[3:6], b[6:9]
    assert np.all(J - mc ** 2 / m > 0)
    assert ad.estimate[6] > st.scale_min  # the clipped torso inertia (0.25 x) was still below (m c)^2 / m: raised
    assert ad.updates == 1
