"""The hybrid simulator: constraint, guard location, grazing, sampling, saturation, failures."""
import json

import numpy as np
import pytest

from rabbit_hzd import FailureLimits, IOController, JointPD, RabbitModel, RabbitParams, Simulator, simulate
from rabbit_hzd.feedback import HeldTorque
from rabbit_hzd.stance_field import INFO_INDEX, StanceField, Status, _integrate_python
from rabbit_hzd.states import project_velocity

from .conftest import run_cli


def lean_state(model, q2=np.pi - 0.45, dq=None):
    """Standing on the stance leg, swing leg lifted forward, torso leaning forward."""
    q = np.array([0.0, 0.0, np.pi - 0.1, q2, 0.05, 0.5, 0.1])
    stance, _ = model.foot_positions(q)
    q[:2] -= stance
    v = np.zeros(7) if dq is None else np.asarray(dq, float)
    v = project_velocity(model, q, v)
    return np.r_[q, v]


def hold_posture(x0):
    return JointPD(x0[2:6], kp=300.0, kd=30.0)


@pytest.mark.parametrize("method", ["rk4", "dop853"])
def test_pd_fall_onto_swing_foot_ends_in_impact(model, method):
    x0 = lean_state(model)
    res = simulate(model, hold_posture(x0), x0, max_steps=1, method=method)
    assert res.steps_completed == 1 and res.stop_reason == "max_steps"
    assert len(res.impact_times) == 1 and 0.3 < res.impact_times[0] < 1.5
    # swing foot touched down ahead of the stance foot
    st, sw = model.foot_positions(res.pre_impact_states[0][:7])
    assert sw[0] > st[0] + 0.1 and abs(sw[1] - st[1]) < 1e-9


@pytest.mark.parametrize("method", ["rk4", "dop853"])
def test_stance_constraint_holds_along_a_step(model, method):
    x0 = lean_state(model)
    res = simulate(model, hold_posture(x0), x0, max_steps=1, method=method)
    feet = np.array([model.foot_positions(x[:7])[0] for x in res.x_local[res.phase == 0]])
    assert np.abs(feet).max() < 1e-8


def test_guard_located_to_1e9_on_integrators_own_solution(model):
    x0 = lean_state(model)
    law = hold_posture(x0)
    sim = Simulator(model, law, dt=1e-3)
    p = sim.loop.pack_parameters(np.full(4, np.inf))
    lim = sim.limits.vector(model.params.mu)
    st, t_imp, x_imp, _, info = sim.integrator.integrate(0.0, x0, p, np.zeros(0), 2.0, 1e-3, lim)
    assert st == Status.IMPACT
    assert info[INFO_INDEX["event_bracket"]] < 1e-9  # final bracket width [s]
    # the integrator's own solution just before / after the located time
    lim_off = lim.copy()
    lim_off[6] = 0.0
    _, _, xb, _, _ = sim.integrator.integrate(0.0, x0, p, np.zeros(0), t_imp - 1e-9, 1e-3, lim)
    _, _, xa, _, _ = sim.integrator.integrate(0.0, x0, p, np.zeros(0), t_imp + 1e-9, 1e-3, lim_off)
    g = lambda x: model.foot_positions(x[:7])[1][1] - model.foot_positions(x[:7])[0][1]
    assert g(xb) > 0 > g(xa)
    assert abs(g(x_imp)) < 1e-9


def test_impact_time_converges_with_step_size(model):
    x0 = lean_state(model)
    law = hold_posture(x0)
    t_coarse = simulate(model, law, x0, max_steps=1, dt=2e-3, record=False).impact_times[0]
    t_ref = simulate(model, law, x0, max_steps=1, dt=1e-4, record=False).impact_times[0]
    t_mid = simulate(model, law, x0, max_steps=1, dt=1e-3, record=False).impact_times[0]
    assert abs(t_mid - t_ref) < 1e-7
    # fourth order: halving the step shrinks the error by about 16
    assert abs(t_coarse - t_ref) > 8 * abs(t_mid - t_ref)


def _swing_through(model, knee):
    """Swing leg behind, swinging forward fast; the knee bend sets the clearance at mid-swing."""
    q = np.array([0.0, 0.0, np.pi, np.pi + 0.4, 0.05, knee, 0.05])
    stance, _ = model.foot_positions(q)
    q[:2] -= stance
    dq = np.zeros(7)
    dq[3] = -4.0
    dq = project_velocity(model, q, dq)
    law = JointPD([np.pi, np.pi - 0.5, 0.05, knee], kp=[300, 60, 300, 300], kd=[30, 3, 30, 30])
    return np.r_[q, dq], law


def _run(model, knee, dt, t_end=0.25, guard=True, record=0):
    x0, law = _swing_through(model, knee)
    sim = Simulator(model, law, dt=dt)
    p = sim.loop.pack_parameters(np.full(4, np.inf))
    lim = sim.limits.vector(model.params.mu)
    lim[6] = float(guard)
    return sim.integrator.integrate(0.0, x0, p, np.zeros(0), t_end, dt, lim, record_every=record)


def _lowest_point(model, knee):
    """Minimum swing-foot height (fine step of 10 us, guard off, read every 0.1 ms), its time and first
    crossing time."""
    _, _, _, rec, _ = _run(model, knee, 1e-5, guard=False, record=10)
    g = np.array([model.foot_positions(r[1:8])[1][1] for r in rec])
    i = int(np.argmin(g))
    below = np.flatnonzero(g <= 0)
    return g[i], rec[i, 0], (rec[below[0], 0] if len(below) else None)


def test_grazing_touchdown_is_neither_missed_nor_doubled(model):
    """The swing foot dips ~50 um below the ground for ~2 ms, inside one coarse RK4 step."""
    lo, hi = 0.1, 0.2  # knee bends on either side of tangency
    assert _lowest_point(model, lo)[0] < 0 < _lowest_point(model, hi)[0]
    for _ in range(20):  # to 1e-7 in the knee angle, far below the offsets dk >= 1e-3 used below
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _lowest_point(model, mid)[0] < 0 else (lo, mid)
    k_star = 0.5 * (lo + hi)
    dk = 1e-3
    while _lowest_point(model, k_star - dk)[0] > -5e-5:
        dk *= 1.3
    g_touch, t_min, t_cross = _lowest_point(model, k_star - dk)
    g_miss, _, _ = _lowest_point(model, k_star + dk)
    assert g_touch < -4e-5 and g_miss > 4e-5 and t_cross is not None
    # a coarse step whose grid puts the lowest point mid-step: both ends are above ground
    n = int(t_min / 8e-3)
    coarse = t_min / (n + 0.5)
    st, t_hit, x_hit, _, _ = _run(model, k_star - dk, coarse)
    assert st == Status.IMPACT  # foot ahead of the stance foot
    assert abs(t_hit - t_cross) < 2e-4
    stance, swing = model.foot_positions(x_hit[:7])
    assert abs(swing[1] - stance[1]) < 1e-9
    st_miss, t_end, _, _, _ = _run(model, k_star + dk, coarse)
    assert st_miss == Status.END and t_end == pytest.approx(0.25)


def test_lift_off_after_impact_does_not_retrigger(model):
    x0 = lean_state(model)
    res = simulate(model, hold_posture(x0), x0, max_steps=1)
    xp = res.post_impact_states[0]
    # the new swing foot starts on the ground; the guard must not fire at t = 0+
    lift = JointPD(xp[2:6] + np.array([0.0, -0.3, 0.0, 0.6]), kp=400.0, kd=40.0)
    sim = Simulator(model, lift)
    r2 = sim.run(xp, max_steps=1, step_timeout=0.05)
    assert r2.steps_completed == 0 and r2.stop_reason != "swing_foot_scuff"
    assert r2.t[-1] > 0.04 or r2.stop_reason in ("stance_foot_pulling", "friction_cone")


def test_python_fallback_matches_compiled_integrator(model):
    x0 = lean_state(model)
    law = hold_posture(x0)
    loop = StanceField(model, law)
    integ = loop.integrator()
    p = loop.pack_parameters(np.full(4, 80.0))
    lim = FailureLimits().vector(model.params.mu)
    c = integ.integrate(0.0, x0, p, np.zeros(0), 2.0, 2e-3, lim, record_every=5)
    py = _integrate_python(loop, 0.0, x0, p, np.zeros(1), 2.0, 2e-3, lim, 5)
    assert c[0] == py[0] == Status.IMPACT
    assert c[1] == pytest.approx(py[1], abs=1e-12)
    assert np.allclose(c[2], py[2], atol=1e-10)
    assert c[3].shape == py[3].shape and np.allclose(c[3], py[3], atol=1e-9)


def test_sampled_controller_is_held_between_samples(model):
    x0 = lean_state(model)
    calls = []
    ref = x0[2:6]

    def pd(t, x):
        calls.append(t)
        return 300 * (ref - x[2:6]) - 30 * x[9:13]

    T = 4e-3
    res = simulate(model, pd, x0, max_steps=1, control_period=T, dt=1e-3)
    assert res.steps_completed == 1
    t_imp = res.impact_times[0]
    assert len(calls) == pytest.approx(t_imp / T, abs=2)
    assert np.allclose(np.diff(calls), T, atol=1e-9)
    # within a sample interval the applied torque is constant
    k = np.searchsorted(res.t, calls[3], side="right")
    seg = res.u[k:k + 3]
    assert np.allclose(seg, seg[0])
    # and the sampled and compiled PD agree closely at a fast rate
    fast = simulate(model, pd, x0, max_steps=1, control_period=1e-3, dt=1e-3)
    comp = simulate(model, hold_posture(x0), x0, max_steps=1, dt=1e-3)
    assert fast.impact_times[0] == pytest.approx(comp.impact_times[0], abs=5e-3)


def test_torque_saturation_clips_what_reaches_the_plant(model):
    x0 = lean_state(model)
    law = JointPD(x0[2:6] + 0.3, kp=800.0, kd=40.0)
    res = simulate(model, law, x0, max_steps=1, torque_limit=25.0)
    assert np.abs(res.u).max() <= 25.0 + 1e-12
    assert np.isclose(np.abs(res.u).max(), 25.0)
    with pytest.raises(ValueError, match="torque_limit must be None, a positive number"):
        simulate(model, law, x0, max_steps=1, torque_limit=-1.0)


def test_falls_are_detected_and_named(model):
    x0 = lean_state(model, q2=np.pi + 0.3)
    res = simulate(model, lambda t, x: np.zeros(4), x0, max_steps=3)
    assert res.steps_completed == 0
    assert res.stop_reason in ("hip_too_low", "torso_limit", "swing_foot_scuff",
                               "stance_foot_pulling", "friction_cone")
    assert res.fell


def test_bad_input_is_refused(model):
    x0 = lean_state(model)
    with pytest.raises(ValueError, match="x0 contains non-finite"):
        simulate(model, hold_posture(x0), np.full(14, np.nan))
    with pytest.raises(ValueError, match=r"x0 must have shape \(14,\)"):
        simulate(model, hold_posture(x0), x0[:7])
    with pytest.raises(ValueError, match="dt must be a positive"):
        simulate(model, hold_posture(x0), x0, dt=0.0)
    with pytest.raises(ValueError, match="plant must be a RabbitModel"):
        simulate("rabbit", hold_posture(x0), x0)
    from rabbit_hzd.simulator import ControllerError

    # a controller bug raises (it is never counted as a fall)
    with pytest.raises(ControllerError, match="must return 4 values"):
        simulate(model, lambda t, x: np.zeros(3), x0, max_steps=1)
    with pytest.raises(ControllerError, match="returned None"):
        simulate(model, lambda t, x: None, x0, max_steps=1)
    with pytest.raises(ControllerError, match="non-finite"):
        simulate(model, lambda t, x: np.full(4, np.nan), x0, max_steps=1)


def test_dopri5_matches_fine_rk4_reference(model):
    x0 = lean_state(model)
    law = hold_posture(x0)
    ref = simulate(model, law, x0, max_steps=1, dt=1e-5, record=False)
    ad = simulate(model, law, x0, max_steps=1, method="dopri5", rtol=1e-10, atol=1e-12,
                  record=False)
    assert abs(ad.impact_times[0] - ref.impact_times[0]) < 1e-9
    assert np.abs(ad.pre_impact_states[0] - ref.pre_impact_states[0]).max() < 1e-8
    # fewer evaluations than RK4 at the same accuracy on this smooth problem
    rk = simulate(model, law, x0, max_steps=1, dt=2.5e-4, record=False)
    assert abs(rk.impact_times[0] - ref.impact_times[0]) < 1e-9
    assert ad.stats["field_evaluations"] < rk.stats["field_evaluations"]


def test_dopri5_recording_continues_when_the_buffer_fills(model):
    x0 = lean_state(model)
    law = hold_posture(x0)
    # a huge initial step guess makes the first buffer far too small
    res = simulate(model, law, x0, max_steps=1, method="dopri5", dt=0.5)
    quiet = simulate(model, law, x0, max_steps=1, method="dopri5", dt=0.5, record=False)
    assert res.impact_times[0] == quiet.impact_times[0]
    assert np.all(np.diff(res.t) >= 0) and len(res.t) > 50
    assert res.t[-1] == pytest.approx(res.impact_times[0])


def test_dopri5_walks_the_nominal_gait(model):
    from rabbit_hzd.controller import IOController
    from rabbit_hzd.gait import load_gait
    gait = load_gait("nominal")
    res = Simulator(model, IOController(gait), method="dopri5").run(gait.x_plus, max_steps=10,
                                                                     record=False)
    assert res.steps_completed == 10
    assert np.abs(res.post_impact_states[-1] - gait.x_plus).max() < 1e-3
    with pytest.raises(ValueError, match="method must be one of"):
        Simulator(model, IOController(gait), method="euler")


def test_dop853_tableau_is_the_published_one():
    """The coefficients in csrc/hybrid.c are Hairer's DOP853 (as tabulated in scipy)."""
    import re
    from pathlib import Path

    import scipy.integrate._ivp.dop853_coefficients as d

    src = (Path(__file__).resolve().parents[1] / "rabbit_hzd" / "csrc" / "hybrid.c").read_text()

    def table(name):
        body = re.search(rf"static const double {name}\[[^=]*= \{{(.*?)\}};", src, re.S).group(1)
        return np.array([float(v) for v in re.findall(r"-?\d[\d.e+-]*", body)])

    np.testing.assert_array_equal(table("D8_C"), d.C[:12])
    np.testing.assert_array_equal(table("D8_A").reshape(12, 12), d.A[:12, :12])
    np.testing.assert_array_equal(table("D8_B"), d.B)
    np.testing.assert_array_equal(table("D8_E3"), d.E3)
    np.testing.assert_array_equal(table("D8_E5"), d.E5)
    # consistency of the tableau itself: row sums are the nodes, the weights sum to one
    np.testing.assert_allclose(d.A[:12, :12].sum(axis=1), d.C[:12], atol=1e-15)
    assert d.B.sum() == pytest.approx(1.0, abs=1e-15)


def test_dop853_matches_fine_rk4_reference_with_fewer_evaluations(model):
    x0 = lean_state(model)
    law = hold_posture(x0)
    ref = simulate(model, law, x0, max_steps=1, dt=1e-5, record=False)
    d8 = simulate(model, law, x0, max_steps=1, method="dop853", rtol=1e-10, atol=1e-12, record=False)
    d5 = simulate(model, law, x0, max_steps=1, method="dopri5", rtol=1e-10, atol=1e-12, record=False)
    for res in (d8, d5):
        assert res.stop_reason == "max_steps" and res.steps_completed == 1
        assert abs(res.impact_times[0] - ref.impact_times[0]) < 1e-9
        assert np.abs(res.pre_impact_states[0] - ref.pre_impact_states[0]).max() < 1e-8
    # the 8th-order pair needs fewer field evaluations than the 5th-order one at this accuracy
    assert d8.stats["field_evaluations"] < 0.7 * d5.stats["field_evaluations"]
    # and the error falls with the tolerance (an error-controlled method, not a fixed step)
    errs = []
    for rtol in (1e-5, 1e-7, 1e-9):
        r = simulate(model, law, x0, max_steps=1, method="dop853", rtol=rtol, atol=rtol * 1e-2,
                     record=False)
        errs.append(np.abs(r.pre_impact_states[0] - ref.pre_impact_states[0]).max())
    assert errs[0] > errs[1] > errs[2]


@pytest.mark.parametrize("method", ["rk4", "dopri5", "dop853"])
def test_guard_located_to_1e9_with_every_method(model, method):
    x0 = lean_state(model)
    law = hold_posture(x0)
    sim = Simulator(model, law, dt=1e-3, method=method, rtol=1e-9, atol=1e-11)
    p = sim.loop.pack_parameters(np.full(4, np.inf))
    lim = sim.limits.vector(model.params.mu)
    st, t_imp, x_imp, _, info = sim.integrator.integrate(0.0, x0, p, np.zeros(0), 2.0, 1e-3, lim,
                                                          method=method, rtol=1e-9, atol=1e-11)
    assert st == Status.IMPACT
    assert info[INFO_INDEX["event_bracket"]] < 1e-9  # final bracket width [s]
    g = model.foot_positions(x_imp[:7])[1][1] - model.foot_positions(x_imp[:7])[0][1]
    assert abs(g) < 1e-9
    # the fall checks are the same for every method: a hip limit crossed mid-step is found at
    # an accepted step point just past the crossing, not at the start
    free = Simulator(model, law, method=method, rtol=1e-9, atol=1e-11).run(x0, max_steps=1)
    hip = free.x_local[:, 1]
    assert hip[0] - hip.min() > 0.005
    limit = float(hip[0] - 0.004)
    res = Simulator(model, law, method=method, rtol=1e-9, atol=1e-11,
                    limits=FailureLimits(hip_min=limit)).run(x0, max_steps=1)
    assert res.stop_reason == "hip_too_low" and res.fell
    t_cross = free.t[np.argmax(hip < limit)]
    assert res.t[-1] > 0.01 and res.t[-1] <= t_cross + 1e-12
    assert res.x_local[-1, 1] < limit <= res.x_local[-2, 1]


def test_dop853_walks_and_records_across_a_buffer_refill(model):
    from rabbit_hzd.controller import IOController
    from rabbit_hzd.gait import load_gait

    gait = load_gait("nominal")
    ctl = IOController(gait)
    res = Simulator(model, ctl, method="dop853", rtol=1e-9, atol=1e-11).run(gait.x_plus, max_steps=5)
    ref = Simulator(model, ctl, dt=2.5e-4).run(gait.x_plus, max_steps=5, record=False)
    assert res.steps_completed == 5
    np.testing.assert_allclose(res.impact_times, ref.impact_times, atol=1e-7)
    np.testing.assert_allclose(res.post_impact_states[-1], ref.post_impact_states[-1], atol=1e-6)
    assert np.all(np.diff(res.t) >= 0) and res.t[-1] == pytest.approx(res.impact_times[-1])
    # a huge first step guess makes the first record buffer far too small: the call continues
    x0 = lean_state(model)
    big = simulate(model, hold_posture(x0), x0, max_steps=1, method="dop853", dt=0.5)
    quiet = simulate(model, hold_posture(x0), x0, max_steps=1, method="dop853", dt=0.5, record=False)
    assert big.impact_times[0] == quiet.impact_times[0]
    # the first buffer holds 4 * (2 s timeout / 0.5 s) + 8 = 24 rows; the step takes ~70
    assert big.stats["integrator_calls"] == 1 and len(big.t) > 24
    assert np.all(np.diff(big.t) > 0)


def test_sampled_history_repeats_only_impact_times(model):
    x0 = lean_state(model)
    ref = x0[2:6]

    def pd(t, x):
        return 300 * (ref - x[2:6]) - 30 * x[9:13]

    res = simulate(model, pd, x0, max_steps=2, control_period=4e-3)
    assert res.steps_completed >= 1
    repeats = np.flatnonzero(np.diff(res.t) == 0)
    # one repeated time per completed impact (its pre- and post-impact rows), however the run ended
    assert len(repeats) == len(res.impact_times) == res.steps_completed
    assert np.allclose(res.t[repeats], res.impact_times[:len(repeats)])
    thin = simulate(model, pd, x0, max_steps=1, control_period=4e-3, record_every=8)
    full = simulate(model, pd, x0, max_steps=1, control_period=4e-3)
    assert len(full.t) / 10 < len(thin.t) < len(full.t) / 6
    assert thin.t[-1] == full.t[-1]


class _NaNBelowHip(HeldTorque):
    """Torque sqrt(y - 0.79) - NaN once the hip drops below 0.79 m."""

    n_hold = 0

    def structure_key(self):
        return "test-nan-below-hip"

    def expression(self, x, p, w):
        import casadi as ca
        return ca.vertcat(*([ca.sqrt(x[1] - 0.79)] * 4))


@pytest.mark.parametrize("method", ["rk4", "dopri5", "dop853"])
def test_nan_torque_is_not_hidden_by_saturation(model, method):
    # the adaptive methods reject a trial step whose stage saw a NaN torque, but stop at an
    # accepted point that has one
    x0 = lean_state(model)
    assert x0[1] > 0.79
    res = simulate(model, _NaNBelowHip(), x0, max_steps=1, torque_limit=25.0, method=method)
    assert res.stop_reason == "non_finite_torque"
    assert np.all(np.isfinite(res.u)) and res.x_local[:, 1].min() >= 0.79 - 1e-3


def test_cache_command_lists_and_clears(tmp_path, monkeypatch):
    import hashlib

    lib = tmp_path / ("rabbit_model_" + "0" * 24 + ".so")  # a library as compile_library publishes it
    lib.write_bytes(b"x")
    (tmp_path / (lib.name + ".sha256")).write_text(hashlib.sha256(b"x").hexdigest() + "\n")
    monkeypatch.setenv("RABBIT_HZD_CACHE", str(tmp_path))
    r = run_cli("rabbit_hzd", "cache", "--clear")
    assert r.returncode == 0 and "1 libraries" in r.stdout and not lib.exists()


def test_compile_cache_is_keyed_by_the_generated_code(tmp_path, monkeypatch):
    """Same name and label but different code: a new library, never the stale one; LRU cap."""
    import casadi as ca

    from rabbit_hzd.compiled import compile_library, load_functions

    monkeypatch.setenv("RABBIT_HZD_CACHE", str(tmp_path))
    x = ca.SX.sym("x")

    def build(k):
        f = ca.Function("f", [x], [k * x], ["x"], ["y"])
        lib = compile_library("t", [f], "same-label")
        return lib, float(load_functions(lib, ["f"])["f"](1.0))

    lib2, y2 = build(2.0)
    lib3, y3 = build(3.0)
    assert (y2, y3) == (2.0, 3.0) and lib2 != lib3
    assert build(2.0)[0] == lib2  # same code: the cached library
    import os
    import time

    now = time.time()
    os.utime(lib2, (now - 7200, now - 7200))
    os.utime(lib3, (now - 3600, now - 3600))
    build(2.0)  # a cache hit: lib2 is now the most recently used, lib3 the least
    monkeypatch.setenv("RABBIT_HZD_CACHE_MAX", "2")
    lib4, _ = build(4.0)
    assert set(tmp_path.glob("*.so")) == {lib2, lib4}  # lib3 (least recently used) was evicted
    lib5, _ = build(5.0)  # over the cap again, but lib2 and lib4 were used just now: kept
    assert set(tmp_path.glob("*.so")) == {lib2, lib4, lib5}
    monkeypatch.setenv("RABBIT_HZD_CACHE_MAX", "zero")
    with pytest.raises(ValueError, match="RABBIT_HZD_CACHE_MAX"):
        build(6.0)


def test_numerical_divergence_is_not_a_fall():
    from rabbit_hzd import IOController
    from rabbit_hzd.gait import load_gait

    gait = load_gait("nominal")
    r = Simulator(RabbitModel(), IOController(gait), dt=0.5).run(gait.x_plus, max_steps=1)
    assert r.stop_reason == "numerical_divergence" and r.numerical_failure and not r.fell
    r = Simulator(RabbitModel(), IOController(gait, epsilon=1e-5)).run(gait.x_plus, max_steps=1)
    assert r.stop_reason == "numerical_divergence" and r.t[-1] <= 2e-3
    ok = Simulator(RabbitModel(), IOController(gait)).run(gait.x_plus, max_steps=1)
    assert not ok.numerical_failure and not ok.fell
    # a large command of a working controller under saturation is not a divergence: psi_a with
    # a small epsilon far from the orbit commands about 1e4 N m, clipped to 45
    from rabbit_hzd.states import perturb_post_impact

    g1 = load_gait("rl_trajectory1")
    x0 = perturb_post_impact(RabbitModel(), g1.x_plus, 0.1, np.random.default_rng(2))
    big = Simulator(RabbitModel(), IOController(g1, epsilon=0.02)).run(x0, max_steps=1, torque_limit=45.0)
    assert big.stop_reason != "numerical_divergence" and np.abs(big.u).max() <= 45.0 + 1e-9


def test_simulate_cli_refuses_coarse_steps_and_flags_numerical_failures():
    run = lambda *a: run_cli("rabbit_hzd", "simulate", *a)
    p = run("--dt", "0.5", "--steps", "1")
    assert p.returncode == 2 and "--dt" in p.stderr and "--epsilon" in p.stderr
    assert "WalkConfig" not in p.stderr
    # a loose tolerance on a very stiff law diverges (at rtol 1e-8 the same run walks: a stage of
    # a rejected trial step no longer counts as a non-finite torque)
    p = run("--method", "dopri5", "--dt", "0.5", "--epsilon", "1e-5", "--rtol", "0.5", "--steps", "1",
            "--json")
    assert p.returncode == 3 and "numerical failure" in p.stderr
    assert json.loads(p.stdout)["stop_reason"] in ("numerical_divergence", "non_finite_torque",
                                                   "step_size_underflow")


def test_a_damaged_cached_library_is_rebuilt_not_loaded(tmp_path, monkeypatch):
    """A truncated or overwritten library (dlopen of which can kill the process with SIGBUS) fails
    its checksum and is rebuilt, with a warning; a bad cache limit is refused before any build."""
    import casadi as ca

    from rabbit_hzd.compiled import compile_library, load_functions

    monkeypatch.setenv("RABBIT_HZD_CACHE", str(tmp_path))
    x = ca.SX.sym("x")
    f = ca.Function("twice", [x], [2 * x], ["x"], ["y"])
    lib = compile_library("dmg", [f], "k")
    assert (tmp_path / (lib.name + ".sha256")).exists()
    for damage in (lambda b: b[:1000], lambda b: b"\0" * len(b)):
        lib.write_bytes(damage(lib.read_bytes()))
        with pytest.warns(RuntimeWarning, match="checksum"):
            again = compile_library("dmg", [f], "k")
        assert again == lib and float(load_functions(lib, ["twice"])["twice"](3.0)) == 6.0
    monkeypatch.setenv("RABBIT_HZD_CACHE_MAX", "abc")
    g = ca.Function("thrice", [x], [3 * x], ["x"], ["y"])
    with pytest.raises(ValueError, match="RABBIT_HZD_CACHE_MAX"):
        compile_library("dmg2", [g], "k")
    assert not list(tmp_path.glob("dmg2_*"))


def test_a_law_subclass_keeping_its_parents_key_gets_its_own_code(model):
    """The process's library memo is keyed by structure: a subclass that changes the expression
    but not structure_key() must not be served its parent's library."""
    from rabbit_hzd.stance_field import StanceField

    class Doubled(JointPD):
        def expression(self, x, p, w):
            return 2 * super().expression(x, p, w)

    x0 = lean_state(model)
    q = x0[2:6] + 0.1
    base, twice = (StanceField(model, law(q, kp=300.0, kd=30.0)) for law in (JointPD, Doubled))
    u = [loop.field(x0, loop.pack_parameters(np.full(4, np.inf)), np.zeros(1))[4] for loop in (base, twice)]
    assert np.allclose(u[1], 2 * u[0]) and np.abs(u[0]).max() > 1


def test_a_closed_loop_whose_model_was_the_plant_refuses_a_changed_model(model):
    from rabbit_hzd.gait import load_gait

    law = IOController(load_gait("nominal"))
    sim = Simulator(model, law)
    assert sim.loop.model_is_plant
    law.model_params = RabbitParams().scaled(2.0)
    with pytest.raises(ValueError, match="no longer is the plant"):
        sim.loop.pack_parameters(np.full(4, np.inf))
