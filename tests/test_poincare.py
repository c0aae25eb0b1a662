"""Poincare analysis: a map with a known linearization, RABBIT's section and gait."""
import json
from pathlib import Path

import numpy as np
import pytest

from poincare import COORDINATES, PoincareError, PostImpactSection, ReturnMap, analyze, analyze_walking, fixed_point
from rabbit_hzd import Simulator
from rabbit_hzd.controller import IOController
from rabbit_hzd.gait import load_gait

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


def _known_map():
    """P(z) = z* + A (z - z*) + quadratic terms, A with eigenvalues 0.9, 0.5 +- 0.3i, -0.2."""
    rng = np.random.default_rng(0)
    V = rng.normal(size=(4, 4))
    Lam = np.array([[0.9, 0, 0, 0], [0, 0.5, 0.3, 0], [0, -0.3, 0.5, 0], [0, 0, 0, -0.2]])
    A = V @ Lam @ np.linalg.inv(V)
    z_star = np.array([1.0, -2.0, 0.5, 3.0])
    Q = rng.normal(size=(4, 4, 4)) * 0.1

    def P(z):
        d = np.asarray(z) - z_star
        return z_star + A @ d + np.einsum("ijk,j,k->i", Q, d, d)
    exact = np.array([0.9, 0.5 + 0.3j, 0.5 - 0.3j, -0.2])
    return P, z_star, exact


def test_known_map_eigenvalues_to_1e6():
    P, z_star, exact = _known_map()
    an = analyze(P, z_star + 0.05)
    assert np.abs(an.fixed_point - z_star).max() < 1e-10
    assert an.fixed_point_residual < 1e-11
    ev = an.eigenvalues
    assert abs(ev[0] - 0.9) < 1e-6
    assert min(abs(ev[1] - exact[1]), abs(ev[1] - exact[2])) < 1e-6
    assert abs(ev[1].conjugate() - ev[2]) < 1e-6
    assert abs(ev[3] + 0.2) < 1e-6
    assert np.all(np.diff(an.eigenvalue_magnitudes) <= 1e-12)  # sorted, largest first
    assert an.stable


def test_unstable_known_map_is_reported_unstable():
    A = np.diag([1.3, 0.2])
    an = analyze(lambda z: A @ (z - 1.0) + 1.0, np.array([1.2, 0.9]))
    assert not an.stable and abs(an.dominant - 1.3) < 1e-8


def test_newton_failure_is_loud():
    with pytest.raises(PoincareError, match="did not converge"):
        fixed_point(lambda z: z + 1.0, np.zeros(2), max_iter=3)


def test_post_impact_section_coordinates(model):
    gait = load_gait("nominal")
    sec = PostImpactSection(model, gait.x_plus)
    z = sec.to_coords(gait.x_plus)
    assert len(z) == len(COORDINATES) == 9
    assert np.abs(sec.to_state(z) - gait.x_plus).max() < 1e-12
    x = sec.to_state(z + 0.01)
    st, sw = model.foot_positions(x[:7])
    assert np.allclose(st, 0, atol=1e-12) and abs(sw[1]) < 1e-12
    assert np.abs(model.J_stance(x[:7]) @ x[7:]).max() < 1e-12


@pytest.fixture(scope="module")
def nominal_analysis():
    gait = load_gait("nominal")
    from rabbit_hzd import RabbitModel
    sim = Simulator(RabbitModel(), IOController(gait))
    an, P = analyze_walking(sim, gait.x_plus)
    return an, P, gait


def test_nominal_gait_is_locally_exponentially_stable(nominal_analysis):
    an, P, gait = nominal_analysis
    assert an.fixed_point_residual <= 1e-9
    assert an.stable and 0.3 < an.dominant < 0.95
    # the simulated fixed point is the gait's own post-impact state (to integrator accuracy)
    x_star = P.section.to_state(an.fixed_point)
    assert np.abs(x_star - gait.x_plus).max() < 1e-3


def test_learned_controller_path_gives_the_same_spectrum(nominal_analysis):
    an, P, gait = nominal_analysis
    from rabbit_hzd import RabbitModel
    sim = Simulator(RabbitModel(), IOController(gait, correction=True))
    P2 = ReturnMap(sim, P.section, hold=lambda t, x: np.zeros(20), control_period=2e-3)
    an2 = analyze(P2, an.fixed_point)
    assert abs(an2.dominant - an.dominant) < 1e-3


def test_cli_json_keys():
    r = run_cli("poincare", "--gait", "nominal", "--json", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    mags = d["eigenvalue_magnitudes"]
    assert d["stable"] is True and d["fixed_point_residual"] <= 1e-9
    assert len(mags) == 9 and mags == sorted(mags, reverse=True) and mags[0] < 1


def test_newton_reports_a_map_that_fails_everywhere_off_the_guess():
    def P(z):
        if np.abs(z - 0.3).max() > 1e-12:
            raise PoincareError("fell")
        return z * 0.5 + 0.2   # fixed point 0.4, but only z = 0.3 is evaluable
    with pytest.raises(PoincareError, match="failed at every damped trial"):
        fixed_point(P, np.array([0.3, 0.3]), h=1e-16)


def test_oracle_closed_loop_is_invariant_to_uniform_mass_scaling(nominal_analysis):
    """Scaling every mass and inertia by s scales D, C, G by s: the exactly linearized closed
    loop and the impact map do not change, so the oracle's spectrum must not either."""
    an, _, gait = nominal_analysis
    from rabbit_hzd import RabbitModel, RabbitParams
    plant = RabbitModel(RabbitParams().scaled(2.0))
    sim = Simulator(plant, IOController.oracle(gait, plant))
    an2, _ = analyze_walking(sim, gait.x_plus)
    assert abs(an2.dominant - an.dominant) < 1e-6
    assert np.abs(an2.fixed_point - an.fixed_point).max() < 1e-8


def test_high_accuracy_option_uses_the_8th_order_integrator():
    from poincare import ACCURACY, analyze_gait

    gait = load_gait("nominal")
    from poincare import integrator_settings
    from rabbit_hzd.walking import WalkConfig

    default, info_d = analyze_gait(gait, WalkConfig(scale=1.5))
    high, info_h = analyze_gait(gait, WalkConfig(scale=1.5, **integrator_settings("high")))
    assert info_d["method"] == "rk4" and info_d["newton_tol"] == 1e-11
    assert info_h["method"] == "dop853" and info_h["rtol"] == ACCURACY["high"]["rtol"]
    assert info_h["newton_tol"] == pytest.approx(100 * ACCURACY["high"]["rtol"])
    assert high.fixed_point_residual < info_h["newton_tol"] and high.stable
    # the spectrum agrees with the fixed-step one to the accuracy docs/benchmarks.md reports
    assert abs(high.dominant - default.dominant) < 2e-4
    np.testing.assert_allclose(high.eigenvalue_magnitudes[:3], default.eigenvalue_magnitudes[:3],
                               atol=2e-3)
    with pytest.raises(ValueError, match="accuracy must be one of"):
        integrator_settings("best")


def test_cli_accuracy_flag():
    out = run_cli("poincare", "--scale", "1.5", "--accuracy", "high", "--json", cwd=ROOT)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["method"] == "dop853" and d["stable"] and 0.5 < d["eigenvalue_magnitudes"][0] < 0.52


def test_the_clf_qp_closed_loop_has_a_stable_periodic_orbit():
    """The CLF-QP's sampled torque goes through the same return map: fixed point and eigenvalues."""
    from poincare.analysis import fixed_point, jacobian_fd, sorted_eigenvalues
    from poincare.rabbit import PostImpactSection, ReturnMap
    from rabbit_hzd.controllers import named_controller
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    loop = build_closed_loop(load_gait("nominal"), WalkConfig(controller=named_controller("clf-qp"), steps=5))
    warm = loop.run(record=False)
    assert warm.steps_completed == 5
    section = PostImpactSection(loop.simulator.plant, warm.post_impact_states[-1])
    P = ReturnMap(loop.simulator, section, **loop.run_kwargs())
    fp = fixed_point(P, section.to_coords(warm.post_impact_states[-1]), tol=1e-10)
    assert fp.residual < 1e-10
    J = jacobian_fd(P, fp.z, 3e-6)
    lam = np.abs(sorted_eigenvalues(J))
    assert 0.3 < lam[0] < 0.9  # python -m poincare --controller clf-qp: 0.627
