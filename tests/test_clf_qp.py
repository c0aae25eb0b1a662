"""rabbit_hzd.clf_qp: the CLF of the output double integrator, the QP's solution, failed solves, walking."""
import numpy as np
import pytest

from rabbit_hzd import IOController
from rabbit_hzd.clf_qp import ClfQp, ClfQpError, ClfQpSettings, clf_matrices
from rabbit_hzd.controllers import NAMES as CONTROLLER_NAMES
from rabbit_hzd.controllers import (
    Controller,
    ControllerDefinitionError,
    HeldCorrection,
    PlantModel,
    QpLaw,
    named_controller,
)
from rabbit_hzd.gait import load_gait
from rabbit_hzd.walking import WalkConfig, build_closed_loop, walk


@pytest.fixture(scope="module")
def gait():
    return load_gait("rl_trajectory1")


@pytest.fixture(scope="module")
def states(gait):
    """Perturbed states along the gait (joint angles 0.02 rad, rates 0.2 rad/s)."""
    rng = np.random.default_rng(0)
    out = []
    for x in gait.nodes_x[::3]:
        d = np.zeros(14)
        d[2:6] = 0.02 * rng.standard_normal(4)
        d[9:13] = 0.2 * rng.standard_normal(4)
        out.append(x + d)
    return out


def test_the_lyapunov_matrix_solves_the_riccati_equation():
    P, Pe, gamma = clf_matrices(0.1)
    F = np.zeros((8, 8))
    F[:4, 4:] = np.eye(4)
    G = np.vstack([np.zeros((4, 4)), np.eye(4)])
    assert np.allclose(F.T @ P + P @ F - P @ G @ G.T @ P + np.eye(8), 0, atol=1e-10)
    assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)
    # the double integrator's P: [[sqrt 3, 1], [1, sqrt 3]] per output; gamma = 1 / lambda_max(P)
    assert np.allclose(P[:4, :4], np.sqrt(3) * np.eye(4)) and np.allclose(P[:4, 4:], np.eye(4))
    assert gamma == pytest.approx(1 / (1 + np.sqrt(3)))
    E = np.diag([10.0] * 4 + [1.0] * 4)
    assert np.allclose(Pe, E @ P @ E)
    assert clf_matrices(0.1, rate=2.0)[2] == 2.0


def _decrease(ctl, x, u, eps, Pe):
    """dV/dt and V at x under torque u, from the IO controller's terms (numpy, independent of the QP data)."""
    e = ctl.evaluate(x)
    eta = np.r_[e["y"], e["dy"]]
    mu = e["Lf2y"] + e["LgLfy"] @ u
    deta = np.r_[e["dy"], mu]
    return 2 * eta @ Pe @ deta, eta @ Pe @ eta


def test_unbounded_solution_meets_the_decrease_condition_without_relaxation(gait, states):
    ctl = IOController(gait)
    qp = ClfQp(ctl)
    _, Pe, _ = clf_matrices(ctl.epsilon)
    assert qp.rate == 1.0  # the default c
    for x in states:
        sol = qp.solve(x)
        assert sol.ok and sol.kkt_residual < 1e-8
        dV, V = _decrease(ctl, x, sol.u, ctl.epsilon, Pe)
        assert V == pytest.approx(sol.V, rel=1e-9)
        assert sol.delta <= 1e-4 * sol.required_decrease
        assert dV <= -qp.rate / ctl.epsilon * V * (1 - 1e-4) + 1e-9


def test_bounded_solution_keeps_the_bounds_and_the_solvers_agree(gait, states):
    ctl = IOController(gait)
    ref = ClfQp(ctl, ClfQpSettings(solver="qpoases"))
    qp = ClfQp(ctl)
    relaxed = 0
    for x in states:
        a, b = qp.solve(x, 20.0), ref.solve(x, 20.0)
        assert a.ok and b.ok
        assert np.all(np.abs(a.u) <= 20.0)
        assert np.allclose(a.u, b.u, atol=1e-4 * 20)
        relaxed += a.delta > 0.01 * a.required_decrease
    assert relaxed > 0  # 20 N m cannot deliver the decrease everywhere: the relaxation is used


def test_a_failed_solve_is_counted_and_falls_back_or_raises(gait, states):
    ctl = IOController(gait)
    never = ClfQpSettings(kkt_tol=1e-300)  # no solution passes: every solve is a failure
    sampler = ClfQp(ctl, never).sampler(30.0)
    u = sampler(0.0, states[0])
    assert np.allclose(u, np.clip(ctl.u_io(states[0]), -30, 30))
    assert sampler.stats["failed"] == sampler.stats["solves"] == 1
    with pytest.raises(ClfQpError, match="KKT"):
        ClfQp(ctl, ClfQpSettings(kkt_tol=1e-300, strict=True)).solve(states[0])


@pytest.mark.parametrize("field, value", [("relaxation_weight", 0.0), ("regularization", -1.0), ("rate", 0.0),
                                          ("period", float("nan")), ("solver", "cplex"), ("kkt_tol", -1.0)])
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"ClfQpSettings.{field}"):
        ClfQpSettings(**{field: value})


def test_named_controllers_and_bad_specs():
    assert [named_controller(n).name for n in CONTROLLER_NAMES] == list(CONTROLLER_NAMES)
    assert named_controller("clf-qp-oracle").model == PlantModel()
    with pytest.raises(ValueError, match="use one of"):
        named_controller("lqr")
    with pytest.raises(ControllerDefinitionError, match="Controller.law must be one of"):
        Controller(law="mpc")
    corr = HeldCorrection(lambda t, x: np.zeros(20), 0.01)
    assert Controller(law=QpLaw(), correction=corr).name == "clf-qp+corrected"  # the RL-enhanced CLF-QP
    for bad in ({"model": PlantModel()}, {"law": QpLaw(ClfQpSettings(solver="daqp"))},
                {"correction": HeldCorrection(lambda t, x: np.zeros(24), 0.01, v_offset=True)}):
        with pytest.raises(ValueError, match="not the plant's own|needs the nominal or its estimated model, no "
                                             "v_offset and the compiled"):
            Controller(**{"law": QpLaw(), "correction": corr, **bad})


def test_walking_under_the_clf_qp_counts_its_solves_at_the_control_rate(gait):
    rep = walk(gait, WalkConfig(controller=named_controller("clf-qp"), steps=3))
    s = rep.summary()
    assert s["steps_completed"] == 3 and s["controller"] == "clf-qp"
    assert s["qp_failed"] == 0 and s["qp_solver"] == "goldfarb-idnani"
    # one solve per millisecond, plus one at each impact (the hold restarts there)
    assert abs(s["qp_solves"] - round(s["simulated_time"] / 1e-3)) <= 3 + 1
    u = rep.result.u
    assert np.max(np.abs(u)) == pytest.approx(s["peak_torque"])


def test_oracle_clf_qp_on_a_uniformly_scaled_plant_is_the_nominal_walk_with_scaled_torque(gait):
    """D, C, G scale by s: with no regulariser the oracle's QP is the nominal one in u/s."""
    clf = ClfQpSettings(regularization=0.0)
    runs = [walk(gait, WalkConfig(scale=s, controller=named_controller("clf-qp-oracle", clf=clf), steps=2))
            for s in (1.0, 2.0)]
    a, b = (r.result for r in runs)
    assert a.steps_completed == b.steps_completed == 2
    assert np.allclose(a.x, b.x, atol=1e-7)
    assert np.allclose(b.u, 2.0 * a.u, atol=1e-5)


def test_the_loop_builds_a_sampler_per_torque_limit(gait):
    daqp = ClfQpSettings(solver="daqp")  # a CasADi plugin: sampled from Python
    loop = build_closed_loop(gait, WalkConfig(controller=named_controller("clf-qp", clf=daqp), steps=1))
    kw = loop.run_kwargs(named_controller("clf-qp", torque_limit=50.0, clf=daqp))
    assert kw["hold"].torque_limit == 50.0 and kw["control_period"] == 1e-3
    # the compiled solver samples inside the integrator: only the limit
    loop = build_closed_loop(gait, WalkConfig(controller=named_controller("clf-qp"), steps=1))
    assert loop.run_kwargs(named_controller("clf-qp", torque_limit=50.0)) == {"torque_limit": 50.0}
    with pytest.raises(ValueError, match="this loop runs 'clf-qp', not 'io'"):
        loop.run_kwargs(named_controller("io"))


def test_simulate_cli_reports_the_qp(tmp_path):
    import json

    from .conftest import run_cli

    r = run_cli("rabbit_hzd", "simulate", "--controller", "clf-qp-oracle", "--gait", "rl_trajectory1",
                "--scale", "1.5", "--torque-limit", "105", "--steps", "2", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["controller"] == "clf-qp-oracle" and s["steps_completed"] == 2 and s["qp_failed"] == 0
    assert s["peak_torque"] <= 105.0
    r = run_cli("rabbit_hzd", "simulate", "--controller", "clf-qp", "--steps", "1")
    assert r.returncode == 0 and "CLF-QP (goldfarb-idnani, every 1 ms)" in r.stdout and "0 failed" in r.stdout


def test_the_kkt_check_refuses_a_bound_multiplier_away_from_its_bound():
    """min 1/2 |z|^2 - c'z on the box [-1, 1]^5 (the constraint slack): z = c is the solution. A
    wrong point z = c/2 made stationary by a bound multiplier while no bound is active is
    feasible and stationary, and only the sign / complementarity of lam_x tells it apart."""
    from rabbit_hzd.clf_qp import _kkt_residual

    H, c = np.eye(5), np.array([0.4, -0.2, 0.1, 0.3, 0.2])
    a, uba = np.zeros((1, 5)), np.array([1.0])
    lbx, ubx = -np.ones(5), np.ones(5)
    ok = _kkt_residual(H, -c, a, uba, lbx, ubx, c, np.zeros(1), np.zeros(5))
    z = 0.5 * c
    lam_x = -(H @ z - c)  # makes H z + g + lam_x = 0 exactly
    wrong = _kkt_residual(H, -c, a, uba, lbx, ubx, z, np.zeros(1), lam_x)
    assert ok < 1e-15 and wrong > 1e-2
    # at an active upper bound a positive multiplier is right: c outside the box
    c2 = np.array([2.0, 0, 0, 0, 0])
    z2 = np.array([1.0, 0, 0, 0, 0])
    assert _kkt_residual(H, -c2, a, uba, lbx, ubx, z2, np.zeros(1), c2 - z2) < 1e-15


def test_a_non_finite_solution_fails_the_kkt_check():
    from rabbit_hzd.clf_qp import _kkt_residual

    H, g = np.eye(5), np.zeros(5)
    z = np.array([np.nan, 0, 0, 0, 0])
    assert _kkt_residual(H, g, np.zeros((1, 5)), np.array([1.0]), -np.ones(5), np.ones(5), z,
                         np.zeros(1), np.zeros(5)) == float("inf")


def test_a_correction_as_the_qps_model_is_the_plants_qp_when_it_is_the_exact_one(gait, states):
    """ClfQp.solve(correction=): the QP of the nominal model with the exact correction of a uniform scale s,
    alpha* = (s - 1) (LgLf y)^-1, beta* = (1 - s) (LgLf y)^-1 Lf^2 y, is the QP of the plant's own model; a
    zero correction is no correction."""
    from rabbit_hzd import RabbitModel

    s = 1.5
    nominal = IOController(gait)
    oracle = IOController.oracle(gait, RabbitModel(gait.params.scaled(s)))
    qp, ref = ClfQp(nominal), ClfQp(oracle)
    for x in states[:4]:
        ev = nominal.evaluate(x)
        A_inv = np.linalg.inv(ev["LgLfy"])
        corr = np.concatenate([((s - 1) * A_inv).ravel(order="F"), (1 - s) * A_inv @ ev["Lf2y"]])
        got, want = qp.solve(x, 80.0, correction=corr), ref.solve(x, 80.0)
        assert got.ok and want.ok
        np.testing.assert_allclose(got.u, want.u, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(qp.solve(x, 80.0, correction=np.zeros(20)).u, qp.solve(x, 80.0).u, atol=1e-9)
