"""The resumable stepper of the simulator, its observation vector, held-input checks, state projection."""
import numpy as np
import pytest

from poincare.rabbit import PostImpactSection
from rabbit_hzd import IOController, RabbitModel, RabbitParams, Simulator
from rabbit_hzd.gait import load_gait
from rabbit_hzd.stance_field import N_OBS_OUT, OBS_LAYOUT, Status, _integrate_python
from rabbit_hzd.states import StateProjectionError, perturb_post_impact, project_to_stance


@pytest.fixture(scope="module")
def gait():
    return load_gait("nominal")


@pytest.fixture(scope="module")
def corrected(gait):
    """Scale-1.5 plant under the IO controller with the learned-term inputs."""
    plant = RabbitModel(RabbitParams().scaled(1.5))
    return Simulator(plant, IOController(gait, correction=True))


def test_short_held_input_is_refused(corrected, gait):
    """A too-short w no longer reuses the previous call's trailing entries."""
    integ = corrected.integrator
    p = corrected.loop.pack_parameters(np.full(4, np.inf))
    lim = corrected.limits.vector(corrected.plant.params.mu)
    w = np.zeros(20)
    w[16:] = 50.0
    integ.integrate(0.0, gait.x_plus, p, w, 0.01, 1e-3, lim)
    for bad in (np.zeros(16), np.zeros(21), np.zeros((4, 5)), [0.0] * 19 + [np.nan], "abc"):
        with pytest.raises(ValueError, match="w \\(held inputs\\)"):
            integ.integrate(0.0, gait.x_plus, p, bad, 0.01, 1e-3, lim)
    # (the bug: 16 values after the beta = 50 call used to run with beta = 50 from the stale
    # buffer; the loop above shows they are refused).  A full zero w is the plain controller:
    _, _, xa, _, _ = integ.integrate(0.0, gait.x_plus, p, np.zeros(20), 0.05, 1e-3, lim)
    plain = Simulator(corrected.plant, IOController(gait))
    _, _, xb, _, _ = plain.integrator.integrate(0.0, gait.x_plus, p[:plain.loop.n_p], np.zeros(0),
                                                0.05, 1e-3, lim)
    np.testing.assert_allclose(xa, xb, atol=1e-12)
    with pytest.raises(ValueError, match="shape \\(0,\\)"):
        plain.integrator.integrate(0.0, gait.x_plus, p[:plain.loop.n_p], np.zeros(1), 0.05, 1e-3, lim)


def test_sampled_run_matches_an_independent_loop(corrected, gait):
    """Simulator.run with hold equals integrate-per-period plus the impact map, written out here."""
    hold = lambda t, x: np.r_[0.001 * np.arange(16), [2.0, -1.0, 0.5, 1.5]] * np.cos(7 * t)
    res = corrected.run(gait.x_plus, max_steps=2, hold=hold, control_period=6e-3, record=False)
    integ, plant = corrected.integrator, corrected.plant
    p = corrected.loop.pack_parameters(np.full(4, np.inf))
    lim = corrected.limits.vector(plant.params.mu)
    t, x, phase_start, impacts, posts = 0.0, gait.x_plus.copy(), 0.0, [], []
    while len(impacts) < 2:
        t_end = min(t + 6e-3, phase_start + 2.0)
        status, t, x, _, _ = integ.integrate(t, x, p, hold(t, x), t_end, 1e-3, lim)
        if status == Status.IMPACT:
            imp = plant.impact_details(x)
            assert imp.admissible
            impacts.append(t)
            x = imp.x_plus
            posts.append(x)
            phase_start = t
        else:
            assert status == Status.END
    np.testing.assert_array_equal(res.impact_times, impacts)
    np.testing.assert_array_equal(res.post_impact_states, posts)


def test_run_is_a_loop_over_the_stepper(corrected, gait):
    hold = lambda t, x: np.r_[np.zeros(16), 0.5 * np.sin(10 * t) * np.ones(4)]
    res = corrected.run(gait.x_plus, max_steps=3, hold=hold, control_period=4e-3, record_every=3)
    st = corrected.start(gait.x_plus, record_every=3)
    statuses = []
    while st.steps < 3:
        out = st.advance(hold(st.t, st.x), 4e-3)
        statuses.append(out.status)
        assert not out.done
    manual = st.result()
    assert statuses.count("impact") == 3 and set(statuses) == {"running", "impact"}
    for name in ("t", "x", "u", "lam", "phase", "stance_foot_x", "impact_times", "post_impact_states"):
        np.testing.assert_array_equal(getattr(res, name), getattr(manual, name))
    assert res.stop_reason == manual.stop_reason == "max_steps"


def test_advance_reports_impact_and_refuses_after_a_stop(gait):
    plant = RabbitModel(RabbitParams().scaled(3.0))
    sim = Simulator(plant, IOController(gait))
    st = sim.start(gait.x_plus)
    out = st.advance()  # whole stance phase in one call
    assert out.status == "inadmissible_impact" and out.done and st.done
    with pytest.raises(RuntimeError, match="stopped"):
        st.advance()
    sim1 = Simulator(RabbitModel(), IOController(gait))
    st = sim1.start(gait.x_plus)
    out = st.advance()
    assert out.status == "impact" and out.impact is not None and st.steps == 1
    np.testing.assert_allclose(out.x, sim1.plant.impact(out.impact.x_minus), atol=1e-12)
    assert out.impact.step_length == pytest.approx(gait.step_length, abs=1e-3)
    with pytest.raises(ValueError, match="duration"):
        st.advance(None, -1.0)


def test_result_mid_walk_does_not_change_the_history(corrected, gait):
    hold = np.zeros(20)
    ref = corrected.run(gait.x_plus, max_steps=2, hold=lambda t, x: hold, control_period=5e-3,
                        record_every=3)
    st = corrected.start(gait.x_plus, record_every=3)
    k = 0
    while st.steps < 2:
        st.advance(hold, 5e-3)
        k += 1
        if k % 17 == 0:
            st.result()
    out = st.result()
    np.testing.assert_array_equal(out.t, ref.t)
    np.testing.assert_array_equal(out.x, ref.x)
    # finishing a phase with one call after sampled ones keeps the thinning of the phase
    st = corrected.start(gait.x_plus, record_every=3)
    for _ in range(10):
        st.advance(hold, 5e-3)
    st.advance(hold)
    mixed = st.result()
    sel = mixed.phase == 0
    np.testing.assert_allclose(mixed.t[sel], ref.t[ref.phase == 0], rtol=0, atol=1e-12)


def test_step_timeout_and_time_budget(gait):
    sim = Simulator(RabbitModel(), IOController(gait))
    st = sim.start(gait.x_plus, step_timeout=0.1)
    out = st.advance(None, 0.06)
    assert out.status == "running" and out.t == pytest.approx(0.06)
    out = st.advance(None, 0.06)
    assert out.status == "step_timeout" and out.t == pytest.approx(0.1)
    st = sim.start(gait.x_plus, t_max=0.05)
    assert st.advance().status == "max_time"


def test_observation_vector_matches_the_controller_and_finite_differences(corrected, gait):
    integ = corrected.integrator
    p = corrected.loop.pack_parameters(np.full(4, np.inf))
    lim = corrected.limits.vector(corrected.plant.params.mu)
    A = 0.05 * np.arange(16.0).reshape(4, 4) - 0.3  # not symmetric: w holds it column-major
    w = np.r_[A.ravel(order="F"), [1.0, -2.0, 0.5, 0.0]]
    obs = np.zeros(N_OBS_OUT)
    _, t, x, _, _ = integ.integrate(0.0, gait.x_plus, p, w, 0.1, 1e-3, lim, obs_out=obs)
    e = IOController(gait).evaluate(x)
    np.testing.assert_allclose(obs[OBS_LAYOUT["y"]], e["y"], atol=1e-12)
    np.testing.assert_allclose(obs[OBS_LAYOUT["v"]], e["v"], rtol=1e-9, atol=1e-9)
    # applied torque: u_IO + alpha v + beta
    u = e["u_io"] + A @ e["v"] + w[16:]
    np.testing.assert_allclose(obs[OBS_LAYOUT["u"]], u, rtol=1e-9, atol=1e-9)
    # plant's output acceleration: central difference of dy along the plant's flow
    h = 1e-5
    dys = []
    for t_end in (t - h, t + h):
        _, _, xs, _, _ = integ.integrate(0.0, gait.x_plus, p, w, t_end, 1e-3, lim)
        dys.append(IOController(gait).evaluate(xs)["dy"])
    fd = (dys[1] - dys[0]) / (2 * h)
    np.testing.assert_allclose(obs[OBS_LAYOUT["ydd"]], fd, rtol=1e-4, atol=1e-3)
    d = obs[OBS_LAYOUT["v"]] - obs[OBS_LAYOUT["ydd"]]
    assert obs[OBS_LAYOUT["loss"]] == pytest.approx(d @ d, rel=1e-12)


def test_loss_integral_c_matches_python_mirror(corrected, gait):
    integ = corrected.integrator
    p = corrected.loop.pack_parameters(np.full(4, np.inf))
    lim = corrected.limits.vector(corrected.plant.params.mu)
    w = np.zeros(20)
    oc, op = np.zeros(N_OBS_OUT), np.zeros(N_OBS_OUT)
    st_c, t_c, x_c, _, _ = integ.integrate(0.0, gait.x_plus, p, w, 2.0, 1e-3, lim, obs_out=oc)
    st_p, t_p, x_p, _, _ = _integrate_python(corrected.loop, 0.0, gait.x_plus, p, w, 2.0, 1e-3, lim, 0,
                                             op)
    assert st_c == st_p == Status.IMPACT and t_c == pytest.approx(t_p, abs=1e-10)
    np.testing.assert_allclose(oc, op, rtol=1e-8, atol=1e-8)
    # the integral over the step is the sum over shorter calls
    total, t, x = 0.0, 0.0, gait.x_plus
    while True:
        status, t, x, _, _ = integ.integrate(t, x, p, w, t + 0.01, 1e-3, lim, obs_out=op)
        total += op[OBS_LAYOUT["loss_integral"]]
        if status != Status.END:
            break
    assert total == pytest.approx(oc[OBS_LAYOUT["loss_integral"]], rel=1e-3)


def test_project_to_stance_and_perturbed_starts(model, gait):
    x = project_to_stance(model, gait.x_plus)
    np.testing.assert_allclose(x, gait.x_plus, atol=1e-10)
    section = PostImpactSection(model, gait.x_plus)
    np.testing.assert_allclose(section.to_state(section.to_coords(gait.x_plus)), x, atol=1e-14)
    rng = np.random.default_rng(0)
    for _ in range(10):
        xp = perturb_post_impact(model, gait.x_plus, (0.05, 0.3), rng)
        stance, swing = model.foot_positions(xp[:7])
        assert np.abs(stance).max() < 1e-12 and abs(swing[1]) < 1e-12
        assert np.abs(model.J_stance(xp[:7]) @ xp[7:]).max() < 1e-12
        assert model.swing_foot_velocity(xp)[1] > 0
    bad = gait.x_plus.copy()
    bad[3] += 2.0  # swing femur pointing up: the swing foot cannot reach the ground
    with pytest.raises(StateProjectionError, match="swing-knee"):
        project_to_stance(model, bad)
    with pytest.raises(StateProjectionError, match="smaller sigma"):
        perturb_post_impact(model, bad, (1e-3, 1e-3), rng, max_tries=5)
    with pytest.raises(ValueError, match="sigma"):
        perturb_post_impact(model, gait.x_plus, -1.0, rng)


def test_contact_margins_over_a_call(corrected, gait):
    """The largest friction-cone use and smallest normal force are those of the step points."""
    integ = corrected.integrator
    p = corrected.loop.pack_parameters(np.full(4, np.inf))
    lim = corrected.limits.vector(corrected.plant.params.mu)
    obs = np.zeros(N_OBS_OUT)
    _, _, _, rec, _ = integ.integrate(0.0, gait.x_plus, p, np.zeros(20), 0.2, 1e-3, lim,
                                      record_every=1, obs_out=obs)
    lam = rec[:, -2:]
    mu = corrected.plant.params.mu
    assert obs[OBS_LAYOUT["friction_use_max"]] == pytest.approx(np.max(np.abs(lam[:, 0]) / (mu * lam[:, 1])),
                                                                rel=1e-12)
    assert obs[OBS_LAYOUT["normal_force_min"]] == pytest.approx(lam[:, 1].min(), rel=1e-12)
    assert 0 < obs[OBS_LAYOUT["friction_use_max"]] < 1 and obs[OBS_LAYOUT["normal_force_min"]] > 0


def test_hold_is_resampled_right_after_each_impact(corrected, gait):
    """The first sample of a step is taken at the impact time, from the relabelled state."""
    calls = []

    def hold(t, x):
        calls.append((t, x.copy()))
        return np.zeros(20)

    res = corrected.run(gait.x_plus, max_steps=2, hold=hold, control_period=7e-3, record=False)
    times = np.array([t for t, _ in calls])
    for t_imp, x_plus in zip(res.impact_times[:-1], res.post_impact_states[:-1]):  # no step after the last
        k = int(np.flatnonzero(times == t_imp)[0])
        np.testing.assert_array_equal(calls[k][1], x_plus)
        assert times[k] - times[k - 1] < 7e-3 - 1e-9  # the hold before it was cut by the impact
        assert times[k + 1] == t_imp + 7e-3  # and the sampling grid restarts at the impact


def test_dopri5_and_the_python_fallback_with_a_hold(corrected, gait):
    """The sampled learned-term path is the same physics with adaptive steps and without C."""
    hold = lambda t, x: np.r_[np.zeros(16), [3.0, -2.0, 1.0, 0.5]]
    ref = corrected.run(gait.x_plus, max_steps=1, hold=hold, control_period=5e-3)
    ad = Simulator(corrected.plant, corrected.law, method="dopri5", rtol=1e-9, atol=1e-11).run(
        gait.x_plus, max_steps=1, hold=hold, control_period=5e-3)
    assert ad.steps_completed == ref.steps_completed == 1
    assert ad.impact_times[0] == pytest.approx(ref.impact_times[0], abs=1e-5)
    np.testing.assert_allclose(ad.post_impact_states[0], ref.post_impact_states[0], atol=1e-4)
    # the Python mirror of the C integrator on the same held input, one period
    integ = corrected.integrator
    p = corrected.loop.pack_parameters(np.full(4, np.inf))
    lim = corrected.limits.vector(corrected.plant.params.mu)
    w = hold(0.0, gait.x_plus)
    oc, op = np.zeros(N_OBS_OUT), np.zeros(N_OBS_OUT)
    c = integ.integrate(0.0, gait.x_plus, p, w, 5e-3, 1e-3, lim, obs_out=oc)
    py = _integrate_python(corrected.loop, 0.0, gait.x_plus, p, w, 5e-3, 1e-3, lim, 0, op)
    np.testing.assert_allclose(c[2], py[2], atol=1e-12)
    np.testing.assert_allclose(oc, op, rtol=1e-10, atol=1e-10)


def test_saturation_applies_to_u_io_plus_the_correction(corrected, gait):
    """The limit clips the total command u_IO + alpha v + beta, not its parts."""
    integ = corrected.integrator
    limit = np.array([40.0, 20.0, 3.0, 0.5])
    p = corrected.loop.pack_parameters(limit)
    lim = corrected.limits.vector(corrected.plant.params.mu)
    A = 0.02 * np.arange(16.0).reshape(4, 4)
    w = np.r_[A.ravel(order="F"), [15.0, -25.0, 12.0, -4.0]]
    obs = np.zeros(N_OBS_OUT)
    _, _, x, _, _ = integ.integrate(0.0, gait.x_plus, p, w, 0.03, 1e-3, lim, obs_out=obs)
    e = IOController(gait).evaluate(x)
    total = e["u_io"] + A @ e["v"] + w[16:]
    np.testing.assert_allclose(obs[OBS_LAYOUT["u"]], np.clip(total, -limit, limit), rtol=1e-9, atol=1e-9)
    assert np.any(np.abs(total) > limit)  # the case exercises the clip


def test_divergence_branch_of_the_python_mirror(corrected, gait):
    """A diverging RK step is flagged the same way by C and by the Python mirror."""
    integ = corrected.integrator
    p = corrected.loop.pack_parameters(np.full(4, np.inf))
    lim = corrected.limits.vector(corrected.plant.params.mu)
    w = np.zeros(20)
    c = integ.integrate(0.0, gait.x_plus, p, w, 2.0, 0.5, lim)
    py = _integrate_python(corrected.loop, 0.0, gait.x_plus, p, w, 2.0, 0.5, lim, 0)
    assert c[0] == py[0] == Status.DIVERGED and c[1] == py[1]


def test_advance_many_is_advance_of_each_and_refuses_what_it_cannot_batch(corrected, gait):
    from rabbit_hzd.simulator import advance_many

    hold = np.r_[0.001 * np.arange(16), [2.0, -1.0, 0.5, 1.5]]
    batch = [corrected.start(gait.x_plus, record=False) for _ in range(3)]
    alone = [corrected.start(gait.x_plus, record=False) for _ in range(3)]
    ws = np.array([hold * k for k in (0.0, 0.3, 0.6)])
    for _ in range(200):  # through the first impact
        if any(st.done for st in batch) or all(st.steps >= 1 for st in batch):
            break
        outs = advance_many(batch, ws, 5e-3)
        for st, w, out in zip(alone, ws, outs):
            ref = st.advance(w, 5e-3)
            assert ref.status == out.status and ref.t == out.t and np.array_equal(ref.x, out.x)
            assert np.array_equal(ref.obs, out.obs)
    assert all(st.steps >= 1 for st in batch) and [st.steps for st in batch] == [st.steps for st in alone]
    assert [st.t for st in batch] == [st.t for st in alone]
    with pytest.raises(ValueError, match="not record"):
        advance_many([corrected.start(gait.x_plus)], ws[:1], 5e-3)


def test_bind_many_is_integrate_many_on_persistent_arrays_and_checks_them_once(corrected, gait):
    from rabbit_hzd.stance_field import N_INFO, N_LIMITS, N_OBS_OUT

    loop = corrected.loop
    integ = corrected.integrator
    n, nz, nw = 3, loop.nz, max(loop.law.n_hold, 1)
    p = np.array([corrected.start(gait.x_plus, record=False).p] * n)
    x = np.array([gait.x_plus[:nz]] * n)
    w = np.zeros((n, nw))
    w[:, 16:20] = [[0.0] * 4, [1.0, -1.0, 0.5, 0.0], [2.0, 0.0, 0.0, -2.0]]
    lim = np.array(corrected._lim, dtype=float)
    t, t_end = np.zeros(n), np.full(n, 0.01)
    status, info, obs = np.zeros(n, np.int32), np.zeros((n, N_INFO)), np.zeros((n, N_OBS_OUT))
    call = integ.bind_many(t, x, p, w, t_end, lim, status, info, obs)
    t_ref, x_ref = t.copy(), x.copy()
    for _ in range(3):  # the arrays' contents change between calls, their memory does not
        s_ref, i_ref, o_ref = integ.integrate_many(t_ref, x_ref, p, w, t_ref + 0.01, 1e-3, lim)
        np.add(t, 0.01, out=t_end)
        call(1e-3)
        assert np.array_equal(t, t_ref) and np.array_equal(x, x_ref) and np.array_equal(status, s_ref)
        assert np.array_equal(info, i_ref) and np.array_equal(obs, o_ref)
    assert t[0] > 0.029 and lim.shape == (N_LIMITS,)
    with pytest.raises(ValueError, match="status must be a C-contiguous int32"):
        integ.bind_many(t, x, p, w, t_end, lim, status.astype(float), info, obs)
    with pytest.raises(ValueError, match="x must be"):
        integ.bind_many(t, x[:, :5], p, w, t_end, lim, status, info, obs)
