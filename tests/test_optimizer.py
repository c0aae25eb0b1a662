"""The HZD gait optimizer, the gait check and the shipped gait library."""
import json
from pathlib import Path

import numpy as np
import pytest

from bezier_gaits.check import TOLERANCES, check_gait
from bezier_gaits.optimizer import TORQUE_RELABEL, GaitOptimizationError, GaitSpec, optimize_gait
from rabbit_hzd import RabbitModel, RabbitParams, WalkConfig, walk
from rabbit_hzd.gait import available_gaits, load_gait
from rabbit_hzd.plant import PlantSpec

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


# ------------------------------------------------------------------ gaits for a plant and for a family (issue 42)
FAMILY = "torso_scale=0.7:1.3,femur_scale=0.7:1.3,torso_com_shift=-0.05:0.05,payload_mass=0:5,actuator_lag=0:0.01"
"""A family whose pool the first gait's oracle falls on (light legs under a payload)."""
FAMILY_PLANTS = [PlantSpec(scale=2.0),
                 PlantSpec(torso_scale=1.3, payload_mass=3.0, femur_scale=0.8, joint_damping=1.0)]


@pytest.fixture(scope="module")
def family_gait():
    spec = GaitSpec(speed=0.6, nodes=11, held_torque_mu=0.5, torque_limit=400.0, impulse_mu=0.45)
    return spec, optimize_gait(spec, plants=[p.apply(RabbitParams()) for p in FAMILY_PLANTS],
                               family={"plants": len(FAMILY_PLANTS)})


def test_a_family_gait_holds_every_constraint_on_every_plants_own_orbit(family_gait):
    spec, gait = family_gait
    assert gait.solver["status"] == "Solve_Succeeded" and gait.solver["constraint_violation"] <= 1e-8
    figures = gait.solver["plants"]
    assert len(figures) == 2 and gait.solver["family"] == {"plants": 2}
    for f in figures:
        assert f["stance_friction_ratio"] <= spec.mu + 1e-8
        assert f["impulse_friction_ratio"] <= 0.45 + 1e-8
        assert f["min_normal_force"] >= spec.min_normal_force - 1e-6
        assert f["peak_torque"] <= 400.0 + 1e-6
    # the design model stays exactly periodic through the compiled impact map
    model = RabbitModel(gait.params)
    assert np.abs(model.impact(gait.nodes_x[-1]) - gait.nodes_x[0]).max() < 1e-8
    assert check_gait(gait).passed
    # a uniform scale moves no orbit (impact-invariant: the impulse's direction does not depend on the mass
    # scale); a changed mass distribution leaves the surface at impact
    uniform, other = figures
    assert uniform["impact_invariance_defect"] < 0.01 < other["impact_invariance_defect"]
    assert uniform["duration"] == pytest.approx(gait.duration, rel=2e-3)


def test_each_plants_orbit_is_the_one_the_oracle_walks_on_that_plant(family_gait):
    """The plant's own collocated orbit (its start the post-impact state projected on the surface at its
    angular momentum) against the walk of the IO controller on the plant's exact model: the steady step time
    within 1.5 % (the design model's own walk differs from its collocation by 0.4 % at 11 nodes)."""
    _, gait = family_gait
    walks = [walk(gait, WalkConfig(plant=p, controller="oracle", steps=8, method="dop853"), check=False)
             for p in (PlantSpec(), *FAMILY_PLANTS)]
    steps = [np.diff(r.result.impact_times)[-1] for r in walks]
    assert all(r.result.steps_completed == 8 for r in walks)
    assert steps[0] == pytest.approx(gait.duration, rel=6e-3)
    # the uniform scale walks the design model's orbit exactly
    np.testing.assert_allclose(walks[1].result.impact_times, walks[0].result.impact_times, rtol=1e-9)
    for step, f in zip(steps[1:], gait.solver["plants"]):
        assert step == pytest.approx(f["duration"], rel=1.5e-2)
        # the plant walks inside the physical cone (0.6) that the design kept 0.5 for
        lam = walks[2].result.lam
        assert np.max(np.abs(lam[:, 0]) / lam[:, 1]) < 0.6


def test_the_held_torque_cone_keeps_the_start_force_in_the_cone_under_the_pre_impact_torques(family_gait):
    """A motor with a lag holds its torque through the impact: the stance force at x+ under the last torques
    (mapped through the leg swap) is inside the design cone and above the minimum normal force."""
    spec, gait = family_gait
    model = RabbitModel(gait.params)
    _, lam = model.forward_dynamics(gait.x_plus, gait.nodes_u[-1][TORQUE_RELABEL])
    assert lam[1] >= spec.min_normal_force - 1e-6 and abs(lam[0]) <= spec.held_torque_mu * lam[1] + 1e-6
    # on a plant of the family, at its own post-impact state (off the surface): the figure against the oracle's
    # walk on that plant, its torque before the second impact held into the state after it
    plant = FAMILY_PLANTS[1]
    f = gait.solver["plants"][1]
    assert f["held_friction_ratio"] <= spec.held_torque_mu + 1e-8 and f["held_normal_force"] >= 20.0 - 1e-6
    res = walk(gait, WalkConfig(plant=plant, controller="oracle", steps=3, method="dop853"), check=False).result
    k = int(np.flatnonzero(res.t == res.impact_times[1])[0])  # the pre-impact row (impact times appear twice)
    _, lam = RabbitModel(plant.apply(gait.params)).forward_dynamics(res.post_impact_states[1], res.u[k][TORQUE_RELABEL])
    assert abs(lam[0]) / lam[1] == pytest.approx(f["held_friction_ratio"], abs=0.03)


def test_a_family_plant_must_share_the_design_models_lengths():
    import dataclasses

    longer = dataclasses.replace(RabbitParams(), l_femur=0.5)
    with pytest.raises(ValueError, match=r"plants\[0\] changes l_femur"):
        optimize_gait(GaitSpec(nodes=9), plants=[longer])
    with pytest.raises(ValueError, match=r"plants\[1\] must be a RabbitParams"):
        optimize_gait(GaitSpec(nodes=9), plants=[RabbitParams(), PlantSpec()])  # type: ignore[list-item]


def test_cli_optimizes_for_a_plant_and_for_a_family(tmp_path):
    out = tmp_path / "p.json"
    r = _cli("optimize", "--speed", "0.6", "--nodes", "9", "--plant", "payload_mass=2,actuator_lag=0.005",
             "--quiet", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert "the actuator lag (0.005 s)" in r.stderr
    gait = load_gait(str(out))
    assert gait.params == PlantSpec(payload_mass=2.0).apply(RabbitParams())
    out = tmp_path / "f.json"
    r = _cli("optimize", "--speed", "1.26", "--torque-limit", "300", "--nodes", "9", "--plant-family", FAMILY,
             "--family-plants", "1", "--family-seed", "3", "--family-rounds", "1", "--family-pool", "2",
             "--family-pool-steps", "2", "--family-per-round", "2", "--held-torque-mu", "0.5", "--impulse-mu",
             "0.45", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert "round 0: 1 plants" in r.stdout and "of 2 pool plants" in r.stdout
    gait = load_gait(str(out))
    fam = gait.solver["family"]
    from rabbit_hzd.plant import parse_plant_family

    assert fam["family"] == parse_plant_family(FAMILY).text() and fam["seed"] == 3
    assert fam["design"] == {"plants": 1, "seed": 3, "rounds": 1, "pool": 2, "pool_steps": 2, "per_round": 2}
    assert fam["rounds"][0]["round"] == 0
    assert gait.spec["held_torque_mu"] == 0.5 and gait.spec["impulse_mu"] == 0.45
    assert "--plant-family" in gait.command and "--family-rounds 1" in gait.command


def test_constraint_generation_adds_the_pool_plants_the_oracle_falls_on_until_it_walks_them(tmp_path):
    """One sampled plant, a pool of 8 (seed 2): the oracle falls on 3 of them in 20 steps on the first solve;
    the two that fall first join the NLP, and on the second solve it walks the whole pool, the third included."""
    from bezier_gaits.family import FamilyDesign, optimize_family_gait, oracle_falls
    from rabbit_hzd.plant import parse_plant_family

    family = parse_plant_family(FAMILY)
    design = FamilyDesign(plants=1, seed=1, rounds=2, pool=8, pool_steps=20, per_round=2)
    gait = optimize_family_gait(GaitSpec(speed=1.26, nodes=9, torque_limit=300.0), family, design)
    fam = gait.solver["family"]
    first, second = fam["rounds"]
    pool = family.sample(8, 2)
    assert first["pool_falls"] == len(first["falls"]) >= 3 and second["pool_falls"] == 0
    by_time = sorted(first["falls"], key=lambda f: (f["steps"], [p.text() for p in pool].index(f["plant"])))
    assert list(first["added"]) == [f["plant"] for f in by_time[:2]]
    assert fam["plants"] == 3 and list(fam["plant_specs"][1:]) == list(first["added"])
    assert fam["plant_specs"][0] == family.sample(1, 1)[0].text()
    assert oracle_falls(gait, pool, 20) == []  # the recorded last walk is the walk


@pytest.mark.parametrize("argv, message", [
    (["--plant", "payload_mass=1", "--plant-family", "payload_mass=0:1"], "give one"),
    (["--family-plants", "3"], "--family-plants chooses the plants of a --plant-family"),
    (["--plant-family", "payload_mass=0:1", "--family-plants", "0"], "--family-plants: must be an integer >= 1"),
    (["--plant-family", "payload_mass=0:1", "--family-seed", "-1"], "--family-seed: must be an integer >= 0"),
    (["--plant-family", "mass=0:1"], "--plant-family:"),
    (["--plant", "payload=1"], "--plant:"),
    # the first draw holds physical bodies, 4 of the pool's 100 do not: refused before the first solve
    (["--plant-family", "torso_com_shift=-0.245:0", "--family-rounds", "1"], "--plant-family: PlantSpec.torso_com"),
    (["--impulse-mu", "-1"], "GaitSpec.impulse_mu must be a positive"),
])
def test_cli_refuses_a_bad_plant_or_family_in_one_line(tmp_path, argv, message):
    r = _cli("optimize", "--nodes", "9", *argv, "-o", str(tmp_path / "g.json"))
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "g.json").exists()
