"""Physics of the symbolic model: inertia, Coriolis, gravity, constraints, impact, energy."""
import casadi as ca
import numpy as np
import pytest

from rabbit_hzd import RabbitModel, RabbitParams
from rabbit_hzd.kinematics import relabel_indices
from rabbit_hzd.plant import PlantSpec
from rabbit_hzd.states import project_velocity

from .conftest import random_state

OTHER_BODY = PlantSpec(scale=2.3, torso_scale=1.2, femur_scale=0.8, tibia_scale=1.25, torso_com_shift=0.04,
                       payload_mass=3.0, payload_position=0.4).apply(RabbitParams())
"""A plant unlike the nominal one in every body parameter: the physics checks run on both, through
the one compiled library (the body vector is its run-time input)."""


@pytest.fixture(params=["nominal", "other body"], scope="module")
def any_model(request, model):
    return model if request.param == "nominal" else RabbitModel(OTHER_BODY)


def test_inertia_matrix_symmetric_positive_definite(any_model):
    model = any_model
    rng = np.random.default_rng(0)
    for _ in range(50):
        x = random_state(rng, model)
        D = model.D(x[:7])
        assert np.allclose(D, D.T, atol=1e-12)
        assert np.linalg.eigvalsh(D).min() > 1e-3
        # the translational block is the total mass
        assert np.allclose(D[:2, :2], model.params.total_mass * np.eye(2), atol=1e-12)


def test_Ddot_minus_2C_is_skew_symmetric(any_model):
    model = any_model
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = random_state(rng, model)
        q, dq = x[:7], x[7:]
        h = 1e-6
        Ddot = (model.D(q + h * dq) - model.D(q - h * dq)) / (2 * h)
        N = Ddot - 2 * model.C(q, dq)
        assert np.abs(N + N.T).max() < 1e-6 * max(1.0, np.abs(N).max())
        assert np.abs(N).max() > 1e-3  # the skew part is not trivially zero


def test_gravity_is_gradient_of_potential(any_model):
    model = any_model
    rng = np.random.default_rng(2)
    x = random_state(rng, model)
    q = x[:7]
    G = model.G(q)
    h = 1e-6
    for i in range(7):
        e = np.zeros(7)
        e[i] = h
        Vp = model.energy(np.r_[q + e, np.zeros(7)])[1]
        Vm = model.energy(np.r_[q - e, np.zeros(7)])[1]
        assert G[i] == pytest.approx((Vp - Vm) / (2 * h), abs=1e-5)
    # vertical component is the weight
    assert G[1] == pytest.approx(model.params.total_mass * model.params.g)


def test_compiled_functions_match_sx_virtual_machine(model):
    assert model.library is not None, "a C compiler is expected on this machine"
    sx = {f.name(): f for f in model.casadi_functions()}
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = random_state(rng, model)
        u = rng.normal(scale=20, size=4)
        ddq, lam = model.forward_dynamics(x, u)
        ref = sx["forward_dynamics"](x, u, model.body)
        assert np.allclose(ddq, np.array(ref[0]).ravel(), rtol=1e-10, atol=1e-9)
        assert np.allclose(lam, np.array(ref[1]).ravel(), rtol=1e-10, atol=1e-9)
        assert np.allclose(model.C(x[:7], x[7:]), np.array(sx["C"](x[:7], x[7:], model.body)), atol=1e-10)


def test_forward_dynamics_solves_constrained_equations(any_model):
    model = any_model
    rng = np.random.default_rng(4)
    B = model.B
    assert B.shape == (7, 4) and np.array_equal(B[2:6], np.eye(4)) and not B[[0, 1, 6]].any()
    for _ in range(10):
        x = random_state(rng, model)
        q, dq = x[:7], x[7:]
        u = rng.normal(scale=30, size=4)
        ddq, lam = model.forward_dynamics(x, u)
        J = model.J_stance(q)
        res = model.D(q) @ ddq + model.C(q, dq) @ dq + model.G(q) - B @ u - J.T @ lam
        assert np.abs(res).max() < 1e-8
        assert np.abs(J @ ddq + model.dJdq_stance(q, dq)).max() < 1e-9
        drift, gain, lam0, lam1 = model.control_affine(x)
        assert np.allclose(drift + gain @ u, ddq, atol=1e-9)
        assert np.allclose(lam0 + lam1 @ u, lam, atol=1e-7)


def test_stance_jacobian_matches_finite_differences(model):
    rng = np.random.default_rng(5)
    q = random_state(rng, model)[:7]
    J = model.J_stance(q)
    h = 1e-7
    for i in range(7):
        e = np.zeros(7)
        e[i] = h
        fd = (model.foot_positions(q + e)[0] - model.foot_positions(q - e)[0]) / (2 * h)
        assert np.allclose(J[:, i], fd, atol=1e-7)


def test_kinematics_follow_the_model_card(model):
    p = model.params
    # upright torso, straight legs hanging: feet directly below the hip
    q = np.array([0.0, 0.8, np.pi, np.pi, 0.0, 0.0, 0.0])
    stance, swing = model.foot_positions(q)
    assert np.allclose(stance, [0, 0], atol=1e-12) and np.allclose(swing, [0, 0], atol=1e-12)
    # clockwise-positive: a forward-leaning torso moves the head to +x
    pts = model.points(np.array([0.0, 0.8, np.pi, np.pi, 0.0, 0.0, 0.3]))
    assert pts[0, 1] == pytest.approx(p.l_torso * np.sin(0.3))
    # swing femur angle below pi puts the swing foot ahead (+x)
    _, swing = model.foot_positions(np.array([0.0, 0.8, np.pi, np.pi - 0.3, 0.0, 0.0, 0.0]))
    assert swing[0] > 0.2


@pytest.mark.parametrize("method", ["rk4", "dop853"])
def test_energy_conserved_in_unactuated_swing(any_model, method):
    model = any_model
    from rabbit_hzd import FailureLimits, simulate
    q = np.array([0.0, 0.0, np.pi - 0.05, np.pi - 0.6, 0.1, 1.4, 0.05])
    stance, _ = model.foot_positions(q)
    q[:2] -= stance
    dq = np.array([0.2, 0.0, 0.3, -0.5, 0.2, 0.4, -0.1])
    dq = project_velocity(model, q, dq)  # consistent with the pinned stance foot
    x0 = np.r_[q, dq]
    # pin the stance foot whatever the force, so only the dynamics are tested
    loose = FailureLimits(hip_min=-10, torso_min=-10, torso_max=10, check_contact_forces=False,
                          guard=False)
    res = simulate(model, lambda t, x: np.zeros(4), x0, max_steps=1, t_max=0.5, dt=5e-4,
                   limits=loose, control_period=0.5, method=method, rtol=1e-11, atol=1e-13)
    assert res.stop_reason == "max_time" and res.t[-1] == pytest.approx(0.5)
    E = np.array([sum(model.energy(x)) for x in res.x_local])
    assert np.ptp(E) / abs(E[0]) < 1e-8
    assert np.ptp(E) < 1e-6 * np.ptp([model.energy(x)[0] for x in res.x_local]) + 1e-9


def _pre_impact_state(model, rng):
    """A configuration with the swing foot on the ground ahead of the stance foot, moving down."""
    for _ in range(1000):
        q1 = np.pi + rng.uniform(0.15, 0.3)
        q3 = rng.uniform(0.0, 0.3)
        q5 = rng.uniform(-0.1, 0.2)
        q4 = rng.uniform(0.0, 0.3)
        # choose q2 so the swing foot is at the stance foot's height (solve by bisection)
        def height(q2):
            q = np.array([0, 1.0, q1, q2, q3, q4, q5])
            st, sw = model.foot_positions(q)
            return sw[1] - st[1]
        lo, hi = np.pi - 0.6 - q5, np.pi - q5
        if height(lo) * height(hi) > 0:
            continue
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if height(lo) * height(mid) <= 0:
                hi = mid
            else:
                lo = mid
        q = np.array([0, 1.0, q1, 0.5 * (lo + hi), q3, q4, q5])
        st, _ = model.foot_positions(q)
        q[:2] -= st
        dq = np.array([0.6, -0.1, -1.0, 2.0, 0.5, -0.5, 0.1]) * rng.uniform(0.5, 1.5)
        x = np.r_[q, dq]
        # stance foot at rest (project dq onto the constraint), swing foot moving down
        dq = project_velocity(model, q, dq)
        x = np.r_[q, dq]
        if model.swing_foot_velocity(x)[1] < -0.1:
            return x
    raise AssertionError("no pre-impact state found")


def test_impact_conserves_angular_momentum_about_impact_point(any_model):
    model = any_model
    rng = np.random.default_rng(6)
    for _ in range(5):
        x = _pre_impact_state(model, rng)
        point = model.foot_positions(x[:7])[1]
        H_minus = model.angular_momentum(x, point)
        res = model.impact_details(x)
        # undo the re-centring and relabelling to compare in the same frame
        xp = res.x_plus.copy()
        q_new = xp[:7]
        perm = relabel_indices()
        q_old_order = np.empty(7)
        q_old_order[perm] = q_new  # perm is an involution on the angles
        dq_old = np.empty(7)
        dq_old[perm] = xp[7:]
        q_old_order[0] += point[0]
        q_old_order[1] += point[1]
        assert np.allclose(q_old_order[2:], x[2:7])
        H_plus = model.angular_momentum(np.r_[x[:7], dq_old], point)
        assert H_plus == pytest.approx(H_minus, rel=1e-10, abs=1e-10)
        # new stance foot (the impacting one) is at rest, at the origin
        assert np.abs(model.J_stance(xp[:7]) @ xp[7:]).max() < 1e-10
        assert np.allclose(model.foot_positions(xp[:7])[0], 0.0, atol=1e-12)
        # impulse points up into the robot for a downward-moving foot
        assert res.impulse[1] > 0


def test_relabelling_twice_is_identity():
    perm = relabel_indices()
    q = np.arange(7.0)
    assert np.array_equal(q[perm][perm], q)
    assert not np.array_equal(q[perm], q)


def test_impact_admissibility_flags(model):
    rng = np.random.default_rng(7)
    x = _pre_impact_state(model, rng)
    d = model.impact_details(x)
    F, v = d.impulse, d.trailing_foot_velocity
    expected = bool(F[1] > 0 and abs(F[0]) <= model.params.mu * F[1] and v[1] > 0)
    assert d.admissible is expected and (len(d.reasons) == 0) is expected
    # a foot moving *up* at "impact" gets a non-positive vertical impulse: inadmissible
    x_up = x.copy()
    x_up[7:] = -x[7:]
    bad = model.impact_details(x_up)
    assert not bad.admissible and any("impulse" in r for r in bad.reasons)


def test_bad_inputs_raise_clear_errors(model):
    with pytest.raises(ValueError, match=r"q must have shape \(7,\)"):
        model.D(np.zeros(6))
    with pytest.raises(ValueError, match="x contains non-finite"):
        model.forward_dynamics(np.full(14, np.nan), np.zeros(4))
    with pytest.raises(ValueError, match=r"u must have shape \(4,\)"):
        model.forward_dynamics(np.zeros(14), np.zeros(3))
    with pytest.raises(ValueError, match="scale must be positive"):
        RabbitParams().scaled(-1.0)
    with pytest.raises(ValueError, match="m_torso must be positive"):
        RabbitParams(m_torso=0.0)
    with pytest.raises(ValueError, match="I_femur must be finite"):
        RabbitParams(I_femur=float("nan"))
    with pytest.raises(ValueError, match="params must be a RabbitParams"):
        RabbitModel("nominal")


def test_scaled_plant_scales_masses_and_inertias_only():
    p = RabbitParams()
    s = p.scaled(1.5)
    assert s.m_torso == pytest.approx(18.0) and s.I_tibia == pytest.approx(0.3)
    assert s.l_femur == p.l_femur and s.c_tibia == p.c_tibia
    assert s.total_mass == pytest.approx(1.5 * p.total_mass)
    assert s.digest() != p.digest()


def test_rotor_inertia_adds_reflected_inertia():
    base = RabbitModel(RabbitParams())
    rot = RabbitModel(RabbitParams(rotor_inertia_on=True))
    q = np.array([0, 0.8, 3.0, 3.3, 0.2, 0.3, 0.1])
    dD = rot.D(q) - base.D(q)
    refl = 50.0 ** 2 * 3.32e-4
    assert np.allclose(dD, np.diag([0, 0, refl, refl, refl, refl, 0]), atol=1e-12)


def test_symbolic_C_is_christoffel_form(model):
    # C(q, dq) dq equals the Coriolis vector from the Lagrangian: dD/dt dq - dT/dq
    s = model.symbolic
    T = s.kinetic
    cor = ca.jtimes(ca.mtimes(s.D, s.dq), s.q, s.dq) - ca.gradient(T, s.q)
    f = ca.Function("f", [s.q, s.dq], [cor - ca.mtimes(s.C, s.dq)])
    rng = np.random.default_rng(8)
    x = random_state(rng, model)
    assert np.abs(np.array(f(x[:7], x[7:]))).max() < 1e-10


def test_impact_map_is_invariant_to_uniform_mass_scaling(model, heavy_model):
    rng = np.random.default_rng(9)
    x = _pre_impact_state(model, rng)
    a, b = model.impact_details(x), heavy_model.impact_details(x)
    assert np.allclose(a.x_plus, b.x_plus, atol=1e-12)
    assert np.allclose(1.5 * a.impulse, b.impulse, rtol=1e-10)


def test_impulse_outside_the_friction_cone_is_inadmissible():
    """The original IO controller on the 3x plant lands with |F_x| > mu F_y (docs/results.md)."""
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.walking import WalkConfig, walk

    rep = walk(load_gait("nominal"), WalkConfig(scale=3.0, steps=1))
    r = rep.result
    assert r.stop_reason == "inadmissible_impact" and "friction cone" in r.stop_detail
    plant = rep.extra["plant"]
    d = plant.impact_details(r.stats["final_state"])
    assert not d.admissible and abs(d.impulse[0]) > plant.params.mu * d.impulse[1] > 0
