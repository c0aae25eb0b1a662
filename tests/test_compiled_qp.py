"""The CLF-QP inside the compiled integrator: csrc/qp.c's solver against qpOASES and exact
solutions, the sampled law against the Python-sampled one, failed and relaxed solves, contact rows."""
import ctypes

import numpy as np
import pytest

from rabbit_hzd import IOController
from rabbit_hzd.clf_qp import ClfQp, ClfQpError, ClfQpLaw, ClfQpSettings, _kkt_residual
from rabbit_hzd.controllers import named_controller
from rabbit_hzd.gait import load_gait
from rabbit_hzd.plant import PlantSpec
from rabbit_hzd.walking import WalkConfig, build_closed_loop

QUIET_QPOASES = ClfQpSettings(solver="qpoases")


@pytest.fixture(scope="module")
def gait():
    return load_gait("rl_trajectory1")


@pytest.fixture(scope="module")
def states(gait):
    """States of a 2-step oracle walk, each also perturbed (0.02 rad, 0.2 rad/s): the benchmark's kind."""
    loop = build_closed_loop(gait, WalkConfig(controller=named_controller("oracle"), steps=2))
    rng = np.random.default_rng(1)
    out = []
    for x in loop.run().x_local[::40]:
        d = np.zeros(14)
        d[2:6] = 0.02 * rng.standard_normal(4)
        d[9:13] = 0.2 * rng.standard_normal(4)
        out += [x.copy(), x + d]
    return out


def _solver(qp):
    _, solve, kkt = qp._compiled_solver
    return solve, kkt


def _call(solve, H, g, A, uba, lbx, ubx):
    m, n = A.shape
    z, la, lx = np.zeros(n), np.zeros(m), np.zeros(n)
    args = [np.ascontiguousarray(v, float) for v in (H.ravel(order="F"), g, A.ravel(order="F"), uba, lbx, ubx)]
    it = ctypes.c_int(0)
    st = solve(n, m, *[a.ctypes.data for a in args], z.ctypes.data, la.ctypes.data, lx.ctypes.data, ctypes.byref(it))
    return st, z, la, lx


@pytest.mark.parametrize("limit", [None, 45.0, 20.0])
def test_the_compiled_solver_equals_qpoases_on_the_clf_qp(gait, states, limit):
    ctl = IOController(gait)
    ours, ref = ClfQp(ctl), ClfQp(ctl, QUIET_QPOASES)
    assert ours.solver_name == "goldfarb-idnani"
    for x in states:
        a, b = ours.solve(x, limit), ref.solve(x, limit)
        assert a.ok and b.ok
        assert np.max(np.abs(a.u - b.u)) < 1e-8 * (1 + np.max(np.abs(b.u)))
        assert a.kkt_residual < 1e-9


def test_random_qps_with_rows_and_boxes_match_qpoases_and_infeasible_ones_are_reported(gait):
    """Strictly convex QPs in 5 variables with 1-4 general rows and finite or infinite bounds."""
    import casadi as ca

    qp = ClfQp(IOController(gait))
    solve, _ = _solver(qp)
    rng = np.random.default_rng(7)
    conics = {m: ca.conic("t", "qpoases", {"h": ca.Sparsity.dense(5, 5), "a": ca.Sparsity.dense(m, 5)},
                          {"printLevel": "none", "error_on_fail": False}) for m in (1, 2, 3, 4)}
    active = 0
    for _ in range(300):
        m = int(rng.integers(1, 5))
        M = rng.standard_normal((5, 5))
        H = M @ M.T + 0.05 * np.eye(5) * 10 ** rng.uniform(-1, 2)
        g = 5 * rng.standard_normal(5)
        A = rng.standard_normal((m, 5))
        uba = rng.standard_normal(m)
        lim = rng.uniform(0.2, 2.0, 5)
        lbx, ubx = -lim, lim.copy()
        lbx[rng.random(5) < 0.3] = -np.inf
        ubx[rng.random(5) < 0.3] = np.inf
        st, z, la, lx = _call(solve, H, g, A, uba, lbx, ubx)
        r = conics[m](h=H, g=g, a=A, lba=-np.inf * np.ones(m), uba=uba, lbx=lbx, ubx=ubx)
        ok_ref = conics[m].stats()["success"]
        if st == 1:  # infeasible: qpOASES must not find a feasible point either
            assert not ok_ref
            continue
        assert st == 0
        assert _kkt_residual(H, g, A, uba, lbx, ubx, z, la, lx) < 1e-10
        if ok_ref:
            assert np.allclose(z, np.array(r["x"]).ravel(), atol=1e-7, rtol=1e-7)
        active += int(np.any(la > 0) or np.any(lx != 0))
    assert active > 100  # most problems have active constraints
    # a plainly infeasible one: z0 <= -1 and z0 >= 1
    A = np.array([[1.0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0]])
    st, *_ = _call(solve, np.eye(5), np.zeros(5), A, np.array([-1.0, -1.0]), -np.inf * np.ones(5), np.inf * np.ones(5))
    assert st == 1
    st, *_ = _call(solve, -np.eye(5), np.zeros(5), A[:1], np.array([1.0]), -np.ones(5), np.ones(5))
    assert st == 2  # not convex: refused, not solved


def test_the_c_kkt_check_is_the_python_one(gait, states):
    qp = ClfQp(IOController(gait))
    solve, kkt = _solver(qp)
    rng = np.random.default_rng(3)
    for x in states[:10]:
        H, g, A, uba, lbx, ubx = (np.array(v, float) for v in qp._data(x, qp._p, np.full(4, 30.0), np.zeros(2))[:6])
        A = A.reshape(1, 5)
        st, z, la, lx = _call(solve, H, g, A, uba, lbx, ubx)
        for zz, ll, xx in ((z, la, lx), (z + 1e-3 * rng.standard_normal(5), la, lx), (z, la + 1.0, -lx)):
            args = [np.ascontiguousarray(v, float) for v in (H.ravel(order="F"), g, A.ravel(order="F"), uba, lbx,
                                                              ubx, zz, ll, xx)]
            c = kkt(5, 1, *[a.ctypes.data for a in args])
            assert c == pytest.approx(_kkt_residual(H, g, A, uba, lbx, ubx, zz, ll, xx), rel=1e-9, abs=1e-14)


def _walks(gait, steps, limit=None, plant=None, record_every=1):
    """The compiled loop and the Python-sampled qpOASES loop of the same experiment."""
    out = {}
    for solver in ("goldfarb-idnani", "qpoases"):
        spec = named_controller("clf-qp", clf=ClfQpSettings(solver=solver), torque_limit=limit)
        loop = build_closed_loop(gait, WalkConfig(controller=spec, steps=steps, plant=plant or PlantSpec(),
                                                  record_every=record_every))
        out[solver] = (loop, loop.run())
    return out


@pytest.mark.parametrize("record_every", [1, 7])
def test_the_compiled_loop_walks_as_the_python_sampled_one(gait, record_every):
    """Unbounded (the trajectories of two exact solvers stay together): the same samples, rows, states and torques."""
    w = _walks(gait, 3, record_every=record_every)
    (lc, a), (lp, b) = w["goldfarb-idnani"], w["qpoases"]
    assert isinstance(lc.simulator.law, ClfQpLaw) and not isinstance(lp.simulator.law, ClfQpLaw)
    assert a.steps_completed == b.steps_completed == 3
    same_phase = np.diff(a.phase) == 0  # no duplicated sample rows within a phase
    assert a.t.shape == b.t.shape and np.all(np.diff(a.t)[same_phase] > 0)
    assert np.allclose(a.t, b.t, atol=1e-12) and np.allclose(a.x, b.x, atol=1e-9) and np.allclose(a.u, b.u, atol=1e-7)
    qa, qb = a.stats["qp"], b.stats["qp"]
    assert qa["solves"] == qb["solves"] and qa["failed"] == qb["failed"] == 0
    assert qa["relaxed"] == qb["relaxed"] and qa["solver"] == "goldfarb-idnani"
    assert 0 < qa["solve_us_median"] <= qa["solve_us_max"]
    # one C call per stance phase, not one per sample
    assert a.stats["integrator_calls"] == 3 and b.stats["integrator_calls"] == qb["solves"]


def test_with_an_actuator_lag_the_motors_start_at_the_first_sampled_torque(gait):
    w = _walks(gait, 1, plant=PlantSpec(actuator_lag=0.005))
    (_, a), (_, b) = w["goldfarb-idnani"], w["qpoases"]
    assert a.steps_completed == b.steps_completed == 1
    assert np.allclose(a.u[0], b.u[0], atol=1e-7) and np.allclose(a.x, b.x, atol=1e-8)


def test_failed_solves_are_counted_and_fall_back_or_raise_in_the_compiled_loop(gait):
    never = ClfQpSettings(kkt_tol=1e-300)  # nearly every solve fails the check (a residual of exactly 0 passes)
    loop = build_closed_loop(gait, WalkConfig(controller=named_controller("clf-qp", clf=never, torque_limit=40.0),
                                              steps=1))
    res = loop.run(steps=1)
    q = res.stats["qp"]
    assert q["solves"] > q["failed"] > 0.8 * q["solves"]
    # the first sample: the same verdict and torque as the solver called from Python
    sol = loop.qp.solve(res.x_local[0], 40.0)
    assert np.allclose(res.u[0], sol.u, atol=1e-12)
    if not sol.ok:  # the saturated u_IO
        assert np.allclose(sol.u, np.clip(loop.controller.u_io(res.x_local[0]), -40, 40), atol=1e-9)
    strict = ClfQpSettings(kkt_tol=1e-300, strict=True)
    loop = build_closed_loop(gait, WalkConfig(controller=named_controller("clf-qp", clf=strict), steps=1))
    with pytest.raises(ClfQpError, match="KKT check at t = 0.000000"):
        loop.run()


def test_the_contact_rows_hold_the_models_cone_or_are_dropped_and_counted(gait, states):
    import casadi as ca

    from rabbit_hzd.dynamics import runtime_model

    ctl = IOController(gait)
    m = runtime_model()
    force = ca.Function("f", [m.x, m.body], [m.lam0, m.lam1])
    mu = 0.6
    qp = ClfQp(ctl, ClfQpSettings(contact=True, friction_fraction=0.8, normal_force_min=20.0))
    ref = ClfQp(ctl, ClfQpSettings(contact=True, friction_fraction=0.8, normal_force_min=20.0, solver="qpoases"))
    held = 0
    for x in states:
        sol = qp.solve(x, 45.0, mu)
        assert sol.ok
        l0, l1 = (np.array(v).ravel() if i == 0 else np.array(v) for i,
                  v in enumerate(force(x, ctl.model_params.body_vector())))
        lam = l0 + l1 @ sol.u
        if not sol.contact_dropped:
            held += 1
            assert lam[1] >= 20.0 - 1e-6 and abs(lam[0]) <= 0.8 * mu * lam[1] + 1e-6
            r = ref.solve(x, 45.0, mu)
            assert np.allclose(sol.u, r.u, atol=1e-6)
    assert held > len(states) // 2
    with pytest.raises(ValueError, match="friction coefficient"):
        qp.solve(states[0], 45.0)
    # a normal force no torque can give: every solve drops the rows, and equals the QP without them
    impossible = ClfQp(ctl, ClfQpSettings(contact=True, normal_force_min=1e6))
    plain = ClfQp(ctl)
    for x in states[:6]:
        a, b = impossible.solve(x, 45.0, mu), plain.solve(x, 45.0)
        assert a.contact_dropped and a.ok and np.allclose(a.u, b.u, atol=1e-9)
    loop = build_closed_loop(gait, WalkConfig(controller=named_controller(
        "clf-qp", clf=ClfQpSettings(contact=True, normal_force_min=1e6), torque_limit=45.0), steps=1))
    q = loop.run().stats["qp"]
    assert q["contact_dropped"] == q["solves"] > 0


@pytest.mark.parametrize("field, value", [("friction_fraction", 0.0), ("friction_fraction", 1.5),
                                          ("normal_force_min", -1.0), ("contact", 1)])
def test_bad_contact_settings_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"ClfQpSettings.{field}"):
        ClfQpSettings(**{field: value})


def test_the_exact_correction_read_as_the_qps_model_is_the_oracles_qp(gait):
    """u = u_IO + alpha* v + beta* is exact on a uniformly scaled plant; read as a model (A_hat^-1 =
    A^-1 + alpha*, A_hat^-1 b_hat = A^-1 b - beta*) it is the plant's: the RL-enhanced CLF-QP with the
    exact correction walks as the CLF-QP on the plant's own model."""
    from dataclasses import replace

    from rabbit_hzd.controller import exact_correction
    from rabbit_hzd.controllers import HeldCorrection

    nominal = IOController(gait)

    def hold(t, x):
        alpha, beta = exact_correction(nominal, x, 2.0)
        return np.r_[alpha.ravel(order="F"), beta]

    spec = replace(named_controller("clf-qp"), correction=HeldCorrection(hold, 1e-3, kind="exact"))
    assert spec.name == "clf-qp+exact"
    loop = build_closed_loop(gait, WalkConfig(scale=2.0, controller=spec, steps=2))
    assert isinstance(loop.simulator.law, ClfQpLaw) and loop.simulator.law.n_hold == 20
    a = loop.run()
    b = build_closed_loop(gait, WalkConfig(scale=2.0, controller=named_controller("clf-qp-oracle"), steps=2)).run()
    assert a.steps_completed == b.steps_completed == 2
    assert a.stats["qp"]["solves"] == b.stats["qp"]["solves"]
    assert np.allclose(a.x, b.x, atol=1e-7) and np.allclose(a.u, b.u, atol=1e-5)
    # the nominal model without the correction is another controller (scale 2 is a real mismatch)
    c = build_closed_loop(gait, WalkConfig(scale=2.0, controller=named_controller("clf-qp"), steps=2)).run()
    n = min(len(c.t), len(b.t))
    assert np.max(np.abs(c.x[:n] - b.x[:n])) > 1e-3


def test_policy_names_resolve_to_the_rl_enhanced_clf_qp():
    from rabbit_lab.controllers import check_controller_name, resolve

    spec = resolve("clf-qp+rl:scale3", torque_limit=155.0).spec
    assert spec.is_qp and spec.correction is not None and spec.name == "clf-qp+rl"
    assert spec.torque_limit == 155.0 and not spec.clf.contact
    assert spec.correction.period == 0.01 and spec.clf.period == 1e-3  # the policy's agent period; the QP's
    assert resolve("clf-qp-contact+rl:scale3").spec.name == "clf-qp-contact+rl"
    for bad, match in (("clf-qp-oracle+rl:scale3", "not the plant's own"), ("clf-qp+rl:", "empty name"),
                       ("clf-qp+scale3", r"e\.g\. clf-qp\+rl:scale3")):
        with pytest.raises(ValueError, match=match):
            check_controller_name(bad)
    check_controller_name("io+rl:scale3")  # the policy on the nominal model, written out (rl:scale3 is on its base)


def test_the_rl_enhanced_clf_qp_on_the_command_line():
    import json

    from .conftest import run_cli

    r = run_cli("rabbit_lab", "simulate", "--gait", "rl_trajectory1", "--scale", "3", "--controller", "clf-qp+rl",
                "--policy", "scale3-qp", "--steps", "2", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["controller"] == "clf-qp+rl" and s["steps_completed"] == 2 and s["qp_failed"] == 0
    assert s["qp_solver"] == "goldfarb-idnani"
    r = run_cli("rabbit_lab", "simulate", "--controller", "clf-qp+rl", "--steps", "1")
    assert r.returncode == 2 and "--controller clf-qp+rl needs --policy" in r.stderr


def test_pinned_variables_and_bad_data(gait):
    """A variable pinned by equal bounds is solved, not reported infeasible (a second reader's case: the full
    step met the bound to round-off only); NaN or wrong-side bounds are refused as bad data, and fail the check."""
    import casadi as ca

    qp = ClfQp(IOController(gait))
    solve, kkt = _solver(qp)
    rng = np.random.default_rng(5)
    conics = {n: ca.conic("t", "qpoases", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(1, n)},
                          {"printLevel": "none", "error_on_fail": False}) for n in range(2, 6)}
    for _ in range(2000):  # 10 of these failed before the fix (the first at the 48th)
        n = int(rng.integers(2, 6))
        M = rng.standard_normal((n, n))
        H, g = M @ M.T + 0.1 * np.eye(n), 1e3 * rng.standard_normal(n)
        lbx, ubx = -np.ones(n), np.ones(n)
        lbx[0] = ubx[0] = 0.3
        A, uba = np.zeros((1, n)), np.array([10.0])
        st, z, la, lx = _call(solve, H, g, A, uba, lbx, ubx)
        assert st == 0 and z[0] == 0.3
        r = conics[n](h=H, g=g, a=A, lba=-np.inf, uba=uba, lbx=lbx, ubx=ubx)
        assert np.allclose(z, np.array(r["x"]).ravel(), atol=1e-7)
    H, g, A = np.eye(5), np.zeros(5), np.zeros((1, 5))
    for uba, lbx, ubx in ((np.array([np.nan]), -np.ones(5), np.ones(5)), (np.array([-np.inf]), -np.ones(5), np.ones(5)),
                          (np.array([1.0]), np.r_[np.nan, -np.ones(4)], np.ones(5)),
                          (np.array([1.0]), np.r_[2.0, -np.ones(4)], np.ones(5))):
        st, z, la, lx = _call(solve, H, g, A, uba, lbx, ubx)
        assert st == 5
        args = [np.ascontiguousarray(v, float) for v in (H.ravel(order="F"), g, A.ravel(order="F"), uba, lbx, ubx,
                                                          np.zeros(5), np.zeros(1), np.zeros(5))]
        if np.isnan(uba).any() or np.isnan(lbx).any() or (uba == -np.inf).any():
            assert kkt(5, 1, *[a.ctypes.data for a in args]) == np.inf
            assert _kkt_residual(H, g, A, uba, lbx, ubx, np.zeros(5), np.zeros(1), np.zeros(5)) == np.inf


def test_a_policy_path_with_a_plus_and_shipping_checks_the_law(tmp_path):
    import importlib.util
    import shutil
    from pathlib import Path

    from rabbit_lab.controllers import resolve
    from rl.policy import POLICY_DIR

    for ext in (".pt", ".json"):
        shutil.copy(POLICY_DIR / f"scale3{ext}", tmp_path / f"my+pol{ext}")
    spec = resolve(f"rl:{tmp_path / 'my+pol.pt'}").spec
    assert not spec.is_qp and spec.correction is not None
    run = tmp_path / "run"
    run.mkdir()
    for ext in (".pt", ".json"):
        shutil.copy(POLICY_DIR / f"scale3{ext}", run / f"best{ext}")
    root = Path(__file__).resolve().parents[1]
    spec_ = importlib.util.spec_from_file_location("train_rabbit_policies",
                                                   root / "scripts" / "train_rabbit_policies.py")
    script = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(script)
    with pytest.raises(SystemExit, match="trained with law 'io', not scale3-qp's 'clf-qp'|trained with law None"):
        script.ship("scale3-qp", run, dest=tmp_path / "out")
    assert not (tmp_path / "out").exists()
