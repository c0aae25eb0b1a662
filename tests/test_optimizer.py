"""The HZD gait optimizer, the gait check and the shipped gait library."""
import json
from pathlib import Path

import numpy as np
import pytest

from bezier_gaits.check import TOLERANCES, check_gait
from bezier_gaits.optimizer import GaitOptimizationError, GaitSpec, optimize_gait
from rabbit_hzd.gait import available_gaits, load_gait

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def quick_gait():
    lines = []
    gait = optimize_gait(GaitSpec(speed=0.6, nodes=11), progress=lines.append)
    return gait, lines


def test_quick_optimization_converges_to_a_periodic_hzd_orbit(quick_gait, model):
    gait, lines = quick_gait
    assert gait.solver["status"] == "Solve_Succeeded"
    assert gait.solver["constraint_violation"] <= 1e-8
    assert gait.speed == pytest.approx(0.6, abs=1e-9)
    assert gait.step_length == pytest.approx(gait.speed * gait.duration, abs=1e-9)
    # progress lines: iteration, objective, infeasibility
    assert len(lines) == gait.solver["iterations"] + 1 and "infeasibility" in lines[-1]
    # periodicity through the compiled impact map (independent of the NLP's own equations)
    assert np.abs(model.impact(gait.nodes_x[-1]) - gait.nodes_x[0]).max() < 1e-8
    assert np.array_equal(gait.x_plus, gait.nodes_x[0])
    # theta increases, the swing foot ends on the ground ahead
    th = gait.nodes_x[:, 6] + gait.nodes_x[:, 2] + 0.5 * gait.nodes_x[:, 4]
    assert np.all(np.diff(th) > 0)
    assert th[0] == pytest.approx(gait.theta_plus) and th[-1] == pytest.approx(gait.theta_minus)
    st, sw = model.foot_positions(gait.nodes_x[-1][:7])
    assert abs(sw[1] - st[1]) < 1e-9 and sw[0] - st[0] == pytest.approx(gait.step_length)
    assert np.abs(gait.nodes_u).max() <= 150.0 + 1e-6


def test_quick_gait_passes_the_independent_check(quick_gait):
    gait, _ = quick_gait
    c = check_gait(gait)
    assert c.virtual_constraints < 1e-8 and c.periodicity < 1e-8
    assert c.interval_position < TOLERANCES["interval_position"]
    assert c.interval_velocity < TOLERANCES["interval_velocity"]
    assert c.impact_admissible and c.min_normal_force > 0 and c.max_friction_ratio < 0.6
    assert c.passed


def test_check_detects_a_corrupted_gait(quick_gait):
    import dataclasses
    gait, _ = quick_gait
    bad_u = gait.nodes_u.copy()
    bad_u[3] += 15.0  # torques that do not produce the node trajectory
    bad = dataclasses.replace(gait, nodes_u=bad_u)
    c = check_gait(bad)
    assert not c.passed and c.interval_velocity > TOLERANCES["interval_velocity"]


@pytest.mark.parametrize("name", ["nominal", "trajectory2", "trajectory3", "slow", "fast", "demanding"])
def test_shipped_gaits_pass_check(name):
    gait = load_gait(name)
    c = check_gait(gait)
    assert c.passed, c.report()
    assert gait.n_nodes == 21 and gait.degree == 5
    assert gait.command.startswith("python -m bezier_gaits optimize")


def test_shipped_library_has_the_papers_trajectories():
    names = available_gaits()
    for n in ("nominal", "trajectory2", "trajectory3", "demanding"):
        assert n in names
    nom, t2, t3 = load_gait("nominal"), load_gait("trajectory2"), load_gait("trajectory3")
    assert nom.speed == pytest.approx(0.75)
    # trajectories 2 and 3 differ from nominal in maximum hip height: 2 close, 3 far
    d2 = nom.max_hip_height - t2.max_hip_height
    d3 = nom.max_hip_height - t3.max_hip_height
    assert 0.005 < d2 < d3 and d3 > 0.04
    assert load_gait("demanding").peak_torque > 1.5 * 45.0


def test_infeasible_request_fails_loudly():
    with pytest.raises(GaitOptimizationError, match="IPOPT status") as err:
        optimize_gait(GaitSpec(speed=1.5, torque_limit=3.0, nodes=9, max_iter=60))
    assert "largest violations" in str(err.value)


def test_spec_validation_names_the_field():
    with pytest.raises(ValueError, match="GaitSpec.speed must be a positive"):
        GaitSpec(speed=-1.0)
    with pytest.raises(ValueError, match="GaitSpec.nodes"):
        GaitSpec(nodes=2)
    with pytest.raises(ValueError, match="step_length / duration must equal speed"):
        GaitSpec(speed=0.75, step_length=0.4, duration=1.0)


def _cli(*args, cwd=ROOT):
    return run_cli("bezier_gaits", *args, cwd=cwd)


def test_cli_optimize_check_and_plot(tmp_path):
    out = tmp_path / "g.json"
    r = _cli("optimize", "--speed", "0.6", "--nodes", "11", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert "iter" in r.stdout and "max torque" in r.stdout and out.exists()
    r = _cli("check", str(out), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["passed"] is True and d["periodicity"] < 1e-8
    png = tmp_path / "g.png"
    r = _cli("plot", str(out), "-o", str(png))
    assert r.returncode == 0 and png.stat().st_size > 10000


def test_cli_rejects_a_malformed_gait_file(tmp_path):
    gait = load_gait("nominal")
    d = gait.to_dict()
    d["nodes_x"] = [row[:13] for row in d["nodes_x"]]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    r = _cli("check", str(bad))
    assert r.returncode == 2
    assert "nodes_x" in r.stderr and "bad.json" in r.stderr
