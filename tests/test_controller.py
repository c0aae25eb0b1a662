"""The IO linearizing controller: zero dynamics, finite-time convergence, walking, the RL hook."""
import numpy as np
import pytest

from rabbit_hzd import RabbitModel, RabbitParams, Simulator
from rabbit_hzd.controller import IOController, SingularDecouplingError
from rabbit_hzd.controllers import ControllerDefinitionError, named_controller
from rabbit_hzd.gait import load_gait
from rabbit_hzd.states import project_velocity
from rabbit_hzd.walking import WalkConfig, walk


@pytest.fixture(scope="module")
def gait():
    return load_gait("nominal")


def test_zero_dynamics_surface_is_invariant(gait, model):
    ctl = IOController(gait)
    assert np.linalg.norm(ctl.evaluate(gait.x_plus)["y"]) < 1e-10
    # RK4 at 5e-4 s: the integration error stays below 1e-8 rad over the step (at 1e-3 s: ~3e-8)
    res = Simulator(model, ctl, dt=5e-4).run(gait.x_plus, max_steps=1)
    assert res.steps_completed == 1
    ynorm = ctl.tracking_error(res.x_local[res.phase == 0])
    assert ynorm.max() <= 1e-8


def _scalar_reference(y0, dy0, eps, a, T, dt=1e-5):
    """ydd = psi_a(y, eps yd)/eps^2 for one output, RK4 at a fine step."""
    def f(s):
        y, yd = s
        e = eps * yd
        phi = y + np.sign(e) * abs(e) ** (2 - a) / (2 - a)
        psi = -np.sign(e) * abs(e) ** a - np.sign(phi) * abs(phi) ** (a / (2 - a))
        return np.array([yd, psi / eps ** 2])
    s = np.array([y0, dy0], float)
    ts, ys = [0.0], [s[0]]
    for k in range(int(round(T / dt))):
        k1 = f(s)
        k2 = f(s + dt / 2 * k1)
        k3 = f(s + dt / 2 * k2)
        k4 = f(s + dt * k3)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ts.append((k + 1) * dt)
        ys.append(s[0])
    return np.array(ts), np.array(ys)


def test_finite_time_convergence_matches_psi_a_prediction(gait, model):
    eps, a = 0.05, 0.9   # eps = 0.05 so that the predicted settling falls inside one step
    ctl = IOController(gait, epsilon=eps, a=a)
    x0 = gait.x_plus.copy()
    x0[4] += 0.02  # perturb the stance knee: y3(0) ~ 0.02 rad off the surface
    st, _ = model.foot_positions(x0[:7])
    x0[:2] -= st
    x0[7:] = project_velocity(model, x0[:7], x0[7:])  # stance foot at rest
    res = Simulator(model, ctl, dt=5e-4).run(x0, max_steps=1)
    ev = [ctl.evaluate(x) for x in res.x_local[res.phase == 0]]
    y = np.array([e["y"] for e in ev])
    t = res.t[res.phase == 0]
    # with the exact model each output obeys ydd = v exactly: compare with the scalar law
    ts, ys = _scalar_reference(y[0, 2], ev[0]["dy"][2], eps, a, 0.45)
    y_ref = np.interp(t[t < 0.45], ts, ys)
    assert np.abs(y[t < 0.45, 2] - y_ref).max() < 1e-5
    # settling time predicted by psi_a: first time |y| < 1e-6 on the scalar reference
    t_settle = ts[np.flatnonzero(np.abs(ys) < 1e-6)[0]]
    assert 0.05 < t_settle < 0.4 < t[-1]
    after = t > t_settle + 0.01
    assert np.linalg.norm(y[after], axis=1).max() < 1e-5
    assert abs(y[t < t_settle / 2, 2]).max() > 1e-3   # it was really off Z


def test_nominal_walking_converges_to_the_gait(gait):
    rep = walk(gait, WalkConfig(steps=20, record_every=10))
    r = rep.result
    assert r.steps_completed == 20 and r.stop_reason == "max_steps"
    assert np.abs(r.post_impact_states[-1] - r.post_impact_states[-2]).max() < 1e-6
    assert np.abs(r.post_impact_states[-1] - gait.x_plus).max() < 1e-3
    assert rep.per_step_max_error[1:].max() < 1e-4


def test_oracle_tracks_on_a_heavier_plant_and_the_original_does_not(gait):
    orig = walk(gait, WalkConfig(scale=1.5, steps=5, record_every=5))
    oracle = walk(gait, WalkConfig(scale=1.5, steps=5, controller="oracle", record_every=5))
    assert oracle.steps_completed == 5 and oracle.max_tracking_error < 1e-4
    assert orig.max_tracking_error > 100 * oracle.max_tracking_error


def test_saturation_limits_torque(gait):
    rep = walk(gait, WalkConfig(steps=3, controller=named_controller("io", torque_limit=12.0)))
    assert rep.peak_torque <= 12.0 + 1e-12
    free = walk(gait, WalkConfig(steps=3))
    assert free.peak_torque > 12.0


def test_learned_term_hook_with_zero_correction_is_the_original(gait):
    plant = RabbitModel(RabbitParams().scaled(1.5))
    base = Simulator(plant, IOController(gait)).run(gait.x_plus, max_steps=3, record=False)
    hooked = Simulator(plant, IOController(gait, correction=True)).run(
        gait.x_plus, max_steps=3, record=False, hold=lambda t, x: np.zeros(20),
        control_period=1e-3)
    assert np.abs(hooked.post_impact_states - base.post_impact_states).max() < 1e-9


def test_oracle_correction_through_the_hook_walks_like_the_oracle(gait):
    plant = RabbitModel(RabbitParams().scaled(1.5))
    nominal = IOController(gait)
    oracle = IOController.oracle(gait, plant)

    def correction(t, x):
        # alpha = (LgLf_p)^-1 - (LgLf_m)^-1, beta = (LgLf_m)^-1 Lf2_m - (LgLf_p)^-1 Lf2_p
        m, p = nominal.evaluate(x), oracle.evaluate(x)  # x in the stance-foot frame
        Am, Ap = np.linalg.inv(m["LgLfy"]), np.linalg.inv(p["LgLfy"])
        alpha = Ap - Am
        beta = Am @ m["Lf2y"] - Ap @ p["Lf2y"]
        return np.concatenate([alpha.T.ravel(), beta])

    hooked = Simulator(plant, IOController(gait, correction=True)).run(
        gait.x_plus, max_steps=5, hold=correction, control_period=1e-3)
    ref = Simulator(plant, oracle).run(gait.x_plus, max_steps=5)
    assert hooked.steps_completed == 5
    assert np.abs(hooked.post_impact_states[-1] - ref.post_impact_states[-1]).max() < 5e-3
    y = IOController(gait).tracking_error(hooked.x_local)
    assert y.max() < 0.02  # the original controller sits at ~0.2 rad on this plant


def test_decoupling_matrix_conditioning_is_checked(gait):
    ctl = IOController(gait)
    rep = ctl.decoupling_report()
    assert 1 < rep.max_condition_number < 1e3 and rep.min_singular_value > 0
    assert len(rep.condition_numbers) == gait.n_nodes
    with pytest.raises(SingularDecouplingError, match="ill-conditioned"):
        ctl.decoupling_report(max_condition=1.0)


def test_controller_rejects_bad_parameters_and_states(gait):
    with pytest.raises(ValueError, match="epsilon must be positive"):
        IOController(gait, epsilon=0.0)
    with pytest.raises(ValueError, match=r"a must lie in \(0, 1\)"):
        IOController(gait, a=1.5)
    with pytest.raises(ValueError, match="x contains non-finite"):
        IOController(gait).evaluate(np.full(14, np.nan))
    with pytest.raises(ControllerDefinitionError, match="unknown base 'pid'"):
        named_controller("pid")
    with pytest.raises(ValueError, match="WalkConfig.controller: controller must be a Controller, a name"):
        WalkConfig(controller=3)
    assert WalkConfig(controller="oracle").controller == named_controller("oracle")


def test_input_checks_name_what_is_wrong():
    from rabbit_hzd import RabbitModel
    from rabbit_hzd.gait import load_gait

    gait = load_gait("nominal")
    ctl = IOController("nominal")  # a shipped name is loaded
    assert ctl.gait == gait
    with pytest.raises(ValueError, match="gait must be a Gait"):
        IOController(3.0)
    with pytest.raises(ValueError, match="non-finite values in rows \\[1\\]"):
        ctl.tracking_error(np.vstack([gait.x_plus, np.full(14, np.nan)]))
    sim = Simulator(RabbitModel(), IOController(gait, correction=True))
    with pytest.raises(ValueError, match="pass hold="):
        sim.run(gait.x_plus, max_steps=1)
    with pytest.raises(ValueError, match="control_period .* is required with hold="):
        sim.run(gait.x_plus, max_steps=1, hold=lambda t, x: np.zeros(20))
    plain = Simulator(RabbitModel(), ctl)
    for bad in ([1, 2, 3], [[1, 2], [3, 4]], "x", -1.0):
        with pytest.raises(ValueError, match="torque_limit must be None, a positive number or 4"):
            plain.run(gait.x_plus, max_steps=1, torque_limit=bad)
    res = plain.run(gait.x_plus, max_steps=1, torque_limit=[30, 30, 25, 25])
    assert np.all(np.abs(res.u) <= np.array([30, 30, 25, 25]) + 1e-12)
