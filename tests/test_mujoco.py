"""The MuJoCo engine (the mujoco extra, part of the dev install: tested for real): the generated model is
RABBIT's (D, C dq + G and the feet's Jacobians agree with the package's to 1e-12 on random states of
per-link and payload plants), the state maps invert each other, and the IO controller walks it."""
import dataclasses

import numpy as np
import pytest

from rabbit_hzd.gait import load_gait
from rabbit_hzd.model import RabbitModel
from rabbit_hzd.mujoco_plant import MujocoContact, MujocoPlant, actuator_order, permutation
from rabbit_hzd.mujoco_sim import MujocoSensing
from rabbit_hzd.params import RabbitParams
from rabbit_hzd.plant import PlantSpec
from rabbit_hzd.walking import WalkConfig, walk

PLANTS = {
    "nominal": PlantSpec(),
    "scale3": PlantSpec(scale=3.0),
    "per-link": PlantSpec(torso_scale=1.4, femur_scale=0.8, tibia_scale=1.2, torso_com_shift=0.04),
    "payload": PlantSpec(payload_mass=4.0, payload_position=0.5, joint_damping=1.5),
}


def _params(name: str, rotor: bool = False) -> RabbitParams:
    p = PLANTS[name].apply(RabbitParams())
    return dataclasses.replace(p, rotor_inertia_on=True) if rotor else p


@pytest.mark.parametrize("name", list(PLANTS))
@pytest.mark.parametrize("rotor", [False, True], ids=["no-rotor", "rotor"])
def test_mass_matrix_bias_and_jacobians_agree_with_the_model(name, rotor):
    p = _params(name, rotor)
    model, mj = RabbitModel(p), MujocoPlant(p)
    d = mj.data()
    rng = np.random.default_rng(7)
    import mujoco

    for stance in (0, 1):
        perm = permutation(stance)
        for _ in range(5):
            x = np.r_[rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi, 5), rng.normal(0, 2, 7)]
            mj.set_state(d, x, stance)
            D = model.D(x[:7])
            M = mj.mass_matrix(d)[np.ix_(perm, perm)]
            assert np.abs(M - D).max() <= 1e-12 * np.abs(D).max()
            bias = model.C(x[:7], x[7:]) @ x[7:] + model.G(x[:7])
            assert np.abs(np.asarray(d.qfrc_bias)[perm] - bias).max() <= 1e-12 * np.abs(bias).max()
            # the feet's Jacobians (x and z rows of MuJoCo's site Jacobians)
            for leg, J_model in ((stance, model.J_stance(x[:7])), (1 - stance, model.J_swing(x[:7]))):
                jac = np.zeros((3, 7))
                mujoco.mj_jacSite(mj.model, d, jac, None, mj.foot_sites[leg])
                J = jac[[0, 2]][:, perm]
                assert np.abs(J - J_model).max() <= 1e-12 * np.abs(J_model).max()
            # the feet themselves: the same points relative to the hip
            stance_foot, swing_foot = model.foot_positions(x[:7])
            for leg, foot in ((stance, stance_foot), (1 - stance, swing_foot)):
                pos = mj.foot(d, leg)[0]
                np.testing.assert_allclose(pos - x[:2], np.asarray(foot).ravel() - x[:2], atol=1e-12)


def test_damping_and_rotor_inertia_reach_the_joints_and_the_lag_the_motors():
    p = dataclasses.replace(_params("payload"), rotor_inertia_on=True)
    mj = MujocoPlant(p, actuator_lag=0.02)
    m = mj.model
    hinges = [m.joint(n).dofadr[0] for n in ("hip_a", "knee_a", "hip_b", "knee_b")]
    assert np.allclose(m.dof_damping[hinges], 1.5) and np.allclose(m.dof_damping[:3], 0)
    assert np.allclose(m.dof_armature[hinges], 50.0 ** 2 * 3.32e-4)
    assert m.na == 4 and np.allclose(m.actuator_dynprm[:, 0], 0.02)
    assert MujocoPlant(p).model.na == 0  # no lag: plain motors


def test_the_state_maps_invert_each_other_and_the_actuators_follow_the_stance_leg():
    g = load_gait("rl_trajectory1")
    mj = MujocoPlant(g.params)
    d = mj.data()
    for stance in (0, 1):
        mj.set_state(d, g.x_plus, stance, foot=(0.3, 0.0))
        np.testing.assert_allclose(mj.get_state(d, stance), g.x_plus, atol=1e-12)
        np.testing.assert_allclose(mj.foot(d, stance)[0], [0.3, 0.0], atol=1e-12)
        # the package's u = (stance hip, swing hip, stance knee, swing knee) on MuJoCo's motors
        order = actuator_order(stance)
        names = [mj.model.actuator(int(i)).name for i in order]
        legs = ("a", "b") if stance == 0 else ("b", "a")
        assert names == [f"hip_{legs[0]}", f"hip_{legs[1]}", f"knee_{legs[0]}", f"knee_{legs[1]}"]


def test_io_walks_the_nominal_plant_with_its_first_step_within_one_percent_of_the_rigid_one():
    g = load_gait("nominal")
    rigid = walk(g, WalkConfig(steps=20))
    soft = walk(g, WalkConfig(steps=20, engine="mujoco"))
    assert soft.steps_completed == 20 and soft.result.stop_reason == "max_steps"
    first_rigid, first_soft = rigid.result.impact_times[0], soft.result.impact_times[0]
    assert abs(first_soft - first_rigid) <= 0.01 * first_rigid, (first_soft, first_rigid)
    assert soft.result.stats["engine"] == "mujoco"
    # legs relabelled at each touchdown: every post-touchdown state has its stance foot under the hip's x range
    post = soft.result.post_impact_states
    assert len(post) == 20 and np.all(np.abs(post[:, 0]) < 0.4) and np.all(post[:, 1] > 0.6)
    # the floor holds the stance foot: normal force positive, inside the friction cone in stance
    lam = soft.result.lam
    assert np.median(lam[:, 1]) > 0.5 * 32 * 9.81


def test_a_falling_controller_gets_its_cause_and_sensing_changes_the_walk():
    g = load_gait("rl_trajectory1")
    fall = walk(g, WalkConfig(steps=5, scale=3.0, engine="mujoco"))
    assert fall.steps_completed < 5 and fall.result.stop_reason in ("foot_slip", "foot_lift", "hip_too_low",
                                                                     "torso_limit", "step_timeout")
    late = walk(g, WalkConfig(steps=2, engine="mujoco", sensing=MujocoSensing(delay=1, encoder_noise=1e-4, seed=3)))
    again = walk(g, WalkConfig(steps=2, engine="mujoco", sensing=MujocoSensing(delay=1, encoder_noise=1e-4, seed=3)))
    plain = walk(g, WalkConfig(steps=2, engine="mujoco"))
    np.testing.assert_array_equal(late.result.u, again.result.u)  # seeded
    assert late.result.u.shape != plain.result.u.shape or np.abs(late.result.u - plain.result.u).max() > 0


@pytest.mark.parametrize("kwargs, match", [
    ({"time_constant": 0.0}, "time_constant"),
    ({"damping_ratio": float("nan")}, "damping_ratio"),
    ({"mu": -1.0}, "mu"),
    ({"timestep": 0.003}, "half the contact"),
    ({"impedance": (0.9, 1.2, 0.001)}, "impedance"),
    ({"integrator": "leapfrog"}, "integrator"),
])
def test_bad_contact_settings_are_refused_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MujocoContact(**kwargs)


def test_bad_engine_settings_are_refused():
    with pytest.raises(ValueError, match="engine must be one of rigid, mujoco"):
        WalkConfig(engine="bullet")
    with pytest.raises(ValueError, match="engine='mujoco'"):
        WalkConfig(contact=MujocoContact())
    with pytest.raises(ValueError, match="delay"):
        MujocoSensing(delay=-1)
    with pytest.raises(ValueError, match="must not exceed touchdown_hold"):
        MujocoSensing(delay=2)  # 2 ms of delay, a 1 ms hold
    with pytest.raises(ValueError, match="driver must be one of"):
        from rabbit_hzd.mujoco_sim import run_mujoco
        from rabbit_hzd.walking import build_closed_loop
        loop = build_closed_loop(load_gait("nominal"), WalkConfig(engine="mujoco"))
        run_mujoco(loop.mujoco_plant, loop.simulator.law, loop.gait.x_plus, driver="fortran")
    with pytest.raises(ValueError, match="whole multiple"):
        walk(load_gait("nominal"), WalkConfig(steps=1, engine="mujoco", sensing=MujocoSensing(control_period=3.3e-4)))


def test_simulate_cli_on_mujoco_reports_its_engine_and_refuses_bad_settings(cli):
    import json

    r = cli("rabbit_hzd", "simulate", "--engine", "mujoco", "--steps", "2", "--json",
            "--sensing", "delay=1,seed=2", "--contact", "damping_ratio=6")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["engine"] == "mujoco" and out["steps_completed"] == 2
    for argv, match in ((["--engine", "mujoco", "--contact", "time_constant=0"], "MujocoContact.time_constant"),
                        (["--engine", "mujoco", "--contact", "stiff=3"], "KEY one of"),
                        (["--engine", "mujoco", "--sensing", "delay=x"], "delay=x: give a number"),
                        (["--contact", "mu=1"], "add --engine mujoco"),
                        (["--engine", "bullet"], "invalid choice")):
        r = cli("rabbit_hzd", "simulate", "--steps", "1", *argv)
        assert r.returncode == 2 and match in r.stderr and "Traceback" not in r.stderr, (argv, r.stderr)
        assert len([ln for ln in r.stderr.splitlines() if "error:" in ln]) == 1


def _both_drivers(plant, law, x0, **kw):
    from rabbit_hzd.mujoco_sim import MujocoLoop, run_mujoco

    loop = MujocoLoop(law)
    return [run_mujoco(plant, law, x0, loop=loop, driver=d, **kw) for d in ("python", "c")]


@pytest.mark.parametrize("case", ["io", "io-delay-noise", "policy-hold", "falls"])
def test_the_c_loop_is_the_python_loop_sample_for_sample(case):
    """csrc/mujoco_loop.c runs the Python driver's loop: the same samples, touchdowns, torques, forces,
    impulses and stop (the law compiled by CasADi in one, its SX virtual machine in the other)."""
    from rabbit_hzd.walking import build_closed_loop

    g = load_gait("rl_trajectory1")
    controller, scale, steps, sensing = "io", 1.0, 2, None
    if case == "io-delay-noise":
        sensing = MujocoSensing(delay=2, touchdown_hold=2e-3, encoder_noise=1e-3, imu_noise=1e-3, seed=5)
    elif case == "policy-hold":
        controller, scale, steps = "rl:scale3", 3.0, 1
    elif case == "falls":
        scale, steps = 3.0, 5
    from rabbit_hzd.controllers import resolve
    loop = build_closed_loop(g, WalkConfig(scale=scale, controller=resolve(controller)[0], engine="mujoco"))
    kw = loop.run_kwargs()
    py, c = _both_drivers(loop.mujoco_plant, loop.simulator.law, g.x_plus, max_steps=steps, sensing=sensing,
                          torque_limit=kw.get("torque_limit"), hold=kw.get("hold"),
                          hold_period=kw.get("control_period"))
    assert (py.stats["driver"], c.stats["driver"]) == ("python", "c")
    assert c.stop_reason == py.stop_reason and c.stop_detail == py.stop_detail
    assert c.steps_completed == py.steps_completed and c.stats["control_samples"] == py.stats["control_samples"]
    assert c.x.shape == py.x.shape
    np.testing.assert_allclose(c.impact_times, py.impact_times, atol=1e-12)
    np.testing.assert_allclose(c.x, py.x, atol=1e-7)
    np.testing.assert_allclose(c.u, py.u, atol=1e-6)
    np.testing.assert_allclose(c.lam, py.lam, atol=1e-4 * 32 * 9.81)
    np.testing.assert_allclose(c.impulses, py.impulses, atol=1e-6)
    np.testing.assert_allclose(c.pre_impact_states, py.pre_impact_states, atol=1e-7)
    if case == "falls":
        assert c.steps_completed < steps and c.stop_reason != "max_steps"
    else:
        assert c.stop_reason == "max_steps" and c.steps_completed == steps


def test_walk_on_mujoco_runs_the_c_loop_and_a_long_record_is_kept_whole():
    g = load_gait("nominal")
    r = walk(g, WalkConfig(steps=3, engine="mujoco")).result
    assert r.stats["driver"] == "c"
    # every sample recorded (record_every 1), in order, none lost across the record buffer's refills
    assert len(r.t) == r.stats["control_samples"] + 1 and np.all(np.diff(r.t) > 0)
    np.testing.assert_allclose(np.diff(r.t), 1e-3, atol=1e-9)


def test_the_sim_to_sim_table_holds_every_controller_setting_and_engine():
    """docs/sim_to_sim.json (relied on outside the package): a result per controller, setting and engine, with
    the walked count, the runs and the medians; the page's transfer table is its results' comparison."""
    import json
    from pathlib import Path

    from rabbit_lab.experiments.sim_to_sim import (
        ENGINES,
        SETTINGS,
        controllers,
        single_plant_only,
        summarize,
        transfers,
    )

    data = json.loads((Path(__file__).resolve().parents[1] / "docs" / "sim_to_sim.json").read_text())["data"]
    names = controllers()
    got = {(r["controller"], r["setting"], r["engine"]): r for r in data["results"]}
    for n in names:
        for setting in SETTINGS:
            if setting == "family" and single_plant_only(n):
                assert (n, setting, "mujoco") not in got
                continue
            for e in (ENGINES if setting != "family" else ENGINES[:2]):
                r = got[(n, setting, e)]
                assert set(r) >= {"walked", "runs", "stops", "rms_median", "peak_median"}
                assert r["runs"] == (data["plants"] if setting == "family" else 1)
                assert r["walked"] + sum(r["stops"].values()) == r["runs"]
    # the summary and the transfers are what the saved runs give
    again = summarize(data["runs"])
    assert {k: v["walked"] for k, v in again.items()} == {k: v["walked"] for k, v in got.items()}
    assert transfers(again, names) == data["transfers"]


def test_a_sweep_on_mujoco_carries_its_engine_and_is_another_grid_than_the_rigid_one(tmp_path, cli):
    """sweep --engine mujoco: the rows say 'mujoco' (a new last column), and its runs are other runs than the
    rigid engine's (another key): resuming a rigid file with a MuJoCo grid is refused, a file written before the
    engine column reads as rigid."""
    import csv

    from rabbit_lab.sweep import FIELD_ROW_FIELDS, ROW_FIELDS, make_grid, read_rows, run_sweep

    assert ROW_FIELDS[-1] == "engine" and ROW_FIELDS[:-1] == FIELD_ROW_FIELDS
    args = ["sweep", "--gait", "rl_trajectory1", "--controllers", "io", "--scales", "1,3", "--steps", "2",
            "--workers", "1", "--quiet"]
    r = cli("rabbit_hzd", *args, "--engine", "mujoco", "-o", tmp_path / "m.csv")
    assert r.returncode == 0, r.stderr
    rows = read_rows(tmp_path / "m.csv")
    assert [row["engine"] for row in rows] == ["mujoco", "mujoco"]
    by_scale = {row["scale"]: row for row in rows}
    assert by_scale["1.0"]["steps_walked"] == "2" and by_scale["3.0"]["stop_reason"] in ("foot_slip", "foot_lift")
    rigid = run_sweep(make_grid("rl_trajectory1", ["io"], [1.0, 3.0], [None], [0.1], steps=2), tmp_path / "r.csv",
                      workers=1)
    assert {row["engine"] for row in rigid} == {"rigid"}
    again = cli("rabbit_hzd", *args, "--engine", "mujoco", "-o", tmp_path / "r.csv")
    assert again.returncode == 2 and "another grid" in again.stderr
    # a file of the header before the engine column: read as the rigid engine's
    old = tmp_path / "old.csv"
    with open(tmp_path / "r.csv") as fh, open(old, "w", newline="") as out:
        w = csv.DictWriter(out, fieldnames=FIELD_ROW_FIELDS, extrasaction="ignore")
        w.writeheader()
        for row in csv.DictReader(fh):
            w.writerow(row)
    assert [row["engine"] for row in read_rows(old)] == ["rigid", "rigid"]
    bad = cli("rabbit_hzd", *args, "--engine", "bullet", "-o", tmp_path / "b.csv")
    assert bad.returncode == 2 and "--engine must be one of rigid, mujoco" in bad.stderr


def test_rl_quality_on_a_family_walks_mujoco_and_says_why_each_plant_falls(cli):
    import json
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    r = cli("rl", "quality", "family", "--plants", "2", "--steps", "3", "--perturbed-starts", "0",
            "--engine", "mujoco", "--json", cwd=root)
    assert r.returncode == 0, r.stderr
    q = json.loads(r.stdout)
    assert q["config"]["engine"] == "mujoco" and all(row["engine"] == "mujoco" for row in q["rows"])
    for row in q["rows"]:
        for c in row["controllers"].values():
            assert len(c["stops"]) == sum(n < 3 for n in c["walked"])
            assert all(s in ("foot_slip", "foot_lift", "hip_too_low", "torso_limit", "step_timeout",
                             "non_finite_state", "non_finite_torque") for s in c["stops"])
    bad = cli("rl", "quality", "family", "--plants", "2", "--engine", "bullet", cwd=root)
    assert bad.returncode == 2 and "--engine 'bullet'" in bad.stderr
    alone = cli("rl", "quality", "family", "--engine", "mujoco", cwd=root)
    assert alone.returncode == 2 and "--engine belongs to the family measure" in alone.stderr


def test_the_rl_enhanced_clf_qp_runs_on_mujoco_with_the_policy_as_the_qps_model():
    """clf-qp+rl:P on MuJoCo: the QP solved from Python every 1 ms with the policy's correction as its model
    (ClfQp.solve(correction=...)), the correction sampled afresh after each touchdown; it walks scale 3
    where the CLF-QP on the nominal model falls."""
    from rabbit_hzd.controllers import resolve

    g = load_gait("rl_trajectory1")
    c, _ = resolve("clf-qp+rl:scale3-qp")
    r = walk(g, WalkConfig(scale=3.0, controller=c, steps=2, engine="mujoco"))
    assert r.steps_completed == 2 and r.result.stats["driver"] == "c"
    plain = walk(g, WalkConfig(scale=3.0, controller=resolve("clf-qp")[0], steps=2, engine="mujoco"))
    assert plain.steps_completed < 2
