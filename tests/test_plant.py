"""rabbit_hzd.plant: mismatched plants against an independent assembly of D, C, G; friction; the front ends."""
import json

import numpy as np
import pytest

from rabbit_hzd import RabbitModel, RabbitParams
from rabbit_hzd.plant import PlantSpec, parse_plant
from rabbit_hzd.states import project_velocity
from rabbit_hzd.walking import WalkConfig, build_plant

from .conftest import run_cli

NOMINAL = RabbitParams()


def _bodies(model: RabbitModel, q, base: RabbitParams, spec: PlantSpec):
    """Point positions and angles of every body of the plant from the joint positions alone:
    [(mass, inertia, com(2), angle)], the payload as a separate point mass (no parallel-axis
    theorem here)."""
    pts = np.asarray(model.points(q))  # hip, head, stance knee, stance foot, swing knee, swing foot
    hip, head, k1, f1, k2, f2 = (pts[:, i] for i in range(6))
    s = spec.scale

    def along(a, b, frac):
        return a + frac * (b - a)

    def angle(a, b):
        d = b - a
        return np.arctan2(d[0], d[1])

    p = base
    c_t = p.c_torso + spec.torso_com_shift
    out = [(p.m_torso * s * spec.torso_scale, p.I_torso * s * spec.torso_scale,
            along(hip, head, c_t / p.l_torso), angle(hip, head))]
    for knee, foot in ((k1, f1), (k2, f2)):
        out.append((p.m_femur * s * spec.femur_scale, p.I_femur * s * spec.femur_scale,
                    along(hip, knee, p.c_femur / p.l_femur), angle(hip, knee)))
        out.append((p.m_tibia * s * spec.tibia_scale, p.I_tibia * s * spec.tibia_scale,
                    along(knee, foot, p.c_tibia / p.l_tibia), angle(knee, foot)))
    if spec.payload_mass > 0:
        out.append((spec.payload_mass, 0.0, along(hip, head, spec.payload_position / p.l_torso),
                    angle(hip, head)))
    return out


def _jac(f, q, h=1e-6):
    cols = []
    for i in range(len(q)):
        e = np.zeros(len(q))
        e[i] = h
        cols.append((np.asarray(f(q + e)) - np.asarray(f(q - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def _independent_D_G(model, q, base, spec):
    n = len(q)
    D, G = np.zeros((n, n)), np.zeros(n)
    for k in range(len(_bodies(model, q, base, spec))):
        m, inertia = _bodies(model, q, base, spec)[k][:2]
        Jc = _jac(lambda qq: _bodies(model, qq, base, spec)[k][2], q)
        Ja = _jac(lambda qq: np.array([_bodies(model, qq, base, spec)[k][3]]), q)
        D += m * Jc.T @ Jc + inertia * Ja.T @ Ja
        G += m * base.g * Jc[1]
    return D, G


def _random_specs(n, seed):
    """Plants with every body field changed at once (drawn here, independently of PlantFamily)."""
    rng = np.random.default_rng(seed)
    return [PlantSpec(scale=rng.uniform(1, 4), torso_scale=rng.uniform(0.7, 1.3),
                      femur_scale=rng.uniform(0.7, 1.3), tibia_scale=rng.uniform(0.7, 1.3),
                      torso_com_shift=rng.uniform(-0.05, 0.05), payload_mass=rng.uniform(0, 5),
                      payload_position=rng.uniform(0.1, 0.6), joint_damping=rng.uniform(0, 2))
            for _ in range(n)]


SPECS = [PlantSpec(torso_scale=1.5), PlantSpec(femur_scale=0.8, tibia_scale=1.3),
         PlantSpec(scale=2.0, torso_com_shift=0.05), PlantSpec(payload_mass=5.0, payload_position=0.5),
         PlantSpec(joint_damping=3.0), *_random_specs(3, seed=11)]


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.text())
def test_mismatched_plants_D_C_G_match_an_independent_assembly(spec):
    # through the run-time path: the one compiled library, the plant's body vector as its input
    plant = RabbitModel(spec.apply(NOMINAL))
    D_f, G_f, C_f = plant.D, plant.G, plant.C
    geometry = RabbitModel(NOMINAL)  # joint positions only (lengths are not changed by a PlantSpec)
    rng = np.random.default_rng(1)
    for _ in range(2):
        q = np.r_[0.0, 0.0, np.pi + rng.uniform(-0.3, 0.3, 2), rng.uniform(0, 0.4, 2), rng.uniform(-0.2, 0.2)]
        dq = rng.uniform(-1, 1, 7)
        D_ind, G_ind = _independent_D_G(geometry, q, NOMINAL, spec)
        assert np.allclose(D_f(q), D_ind, rtol=1e-6, atol=1e-6)
        assert np.allclose(G_f(q), G_ind, rtol=1e-6, atol=1e-6)
        dDdq = _jac(lambda qq: _independent_D_G(geometry, qq, NOMINAL, spec)[0].ravel(), q, 1e-5)
        dD = (dDdq @ dq).reshape(7, 7)
        grad_T = np.array([dq @ M @ dq for M in np.moveaxis(dDdq.reshape(7, 7, 7), -1, 0)])
        Cdq_ind = dD @ dq - 0.5 * grad_T  # C dq = dD/dt dq - 1/2 d(dq' D dq)/dq
        assert np.allclose(C_f(q, dq) @ dq, Cdq_ind, rtol=1e-4, atol=1e-4)


def test_payload_is_the_parallel_axis_composition_and_damping_leaves_the_bodies_alone():
    p = PlantSpec(payload_mass=4.0, payload_position=0.6).apply(NOMINAL)
    m = NOMINAL.m_torso + 4.0
    c = (NOMINAL.m_torso * NOMINAL.c_torso + 4.0 * 0.6) / m
    assert (p.m_torso, p.c_torso) == pytest.approx((m, c))
    assert p.I_torso == pytest.approx(NOMINAL.I_torso + NOMINAL.m_torso * (NOMINAL.c_torso - c) ** 2
                                      + 4.0 * (0.6 - c) ** 2)
    d = PlantSpec(joint_damping=2.0).apply(NOMINAL)
    assert d.joint_damping == 2.0 and dict(d.to_dict(), joint_damping=0.0) == NOMINAL.to_dict()
    assert PlantSpec(scale=1.5).apply(NOMINAL) == NOMINAL.scaled(1.5)  # the paper's, bit for bit
    assert PlantSpec().apply(NOMINAL) is NOMINAL


def test_joint_damping_dissipates_b_times_the_squared_joint_rates():
    """Unactuated swing with the stance foot pinned: dE/dt = -b ||dq_1..4||^2 exactly."""
    from rabbit_hzd import FailureLimits, simulate

    b = 2.0
    model = RabbitModel(PlantSpec(joint_damping=b).apply(NOMINAL))
    q = np.array([0.0, 0.0, np.pi - 0.05, np.pi - 0.6, 0.1, 1.4, 0.05])
    stance, _ = model.foot_positions(q)
    q[:2] -= stance
    dq = project_velocity(model, q, np.array([0.2, 0.0, 0.3, -0.5, 0.2, 0.4, -0.1]))
    loose = FailureLimits(hip_min=-10, torso_min=-10, torso_max=10, check_contact_forces=False, guard=False)
    res = simulate(model, lambda t, x: np.zeros(4), np.r_[q, dq], max_steps=1, t_max=0.4, dt=2.5e-4,
                   limits=loose, control_period=0.4, method="dop853", rtol=1e-11, atol=1e-13)
    X = res.x_local
    E = np.array([sum(model.energy(x)) for x in X])
    power = -b * np.sum(X[:, 9:13] ** 2, axis=1)
    dissipated = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(res.t))])
    assert E[-1] < E[0] - 0.05  # it does dissipate
    assert np.max(np.abs(E - E[0] - dissipated)) < 1e-3 * abs(dissipated[-1])


@pytest.mark.parametrize("kw, fragment", [
    ({"torso_scale": 0.0}, "PlantSpec.torso_scale must be positive"),
    ({"payload_mass": -1.0}, "PlantSpec.payload_mass must be >= 0"),
    ({"joint_damping": float("nan")}, "PlantSpec.joint_damping must be a finite number"),
])
def test_bad_plant_fields_are_named(kw, fragment):
    with pytest.raises(ValueError, match=fragment):
        PlantSpec(**kw)


def test_plant_text_file_and_scale(tmp_path):
    spec = parse_plant("torso_scale=1.5; joint_damping=2", scale=3.0)
    assert spec == PlantSpec(scale=3.0, torso_scale=1.5, joint_damping=2.0)
    assert parse_plant(spec.text()) == spec and spec.text(scale=False) == "torso_scale=1.5,joint_damping=2"
    f = tmp_path / "plant.json"
    f.write_text(json.dumps({"payload_mass": 3}))
    assert parse_plant(str(f)).payload_mass == 3.0
    for text, fragment in (("torso=2", "unknown PlantSpec field"), ("torso_scale", "key=value"),
                           ("torso_scale=big", "not a number"), (str(tmp_path / "none.json"), "plant file"),
                           ("scale=2", "given twice"), ("torso_scale=1.2,torso_scale=1.3", "torso_scale twice")):
        with pytest.raises(ValueError, match=fragment):
            parse_plant(text, scale=3.0)
    with pytest.raises(ValueError, match="behind the hip"):
        PlantSpec(torso_com_shift=-1.0).apply(NOMINAL)
    f.write_text("{oops")
    with pytest.raises(ValueError, match="not JSON"):
        parse_plant(str(f))


def test_walk_config_takes_the_scale_once_and_builds_the_plant():
    from rabbit_hzd.gait import load_gait

    g = load_gait("nominal")
    assert WalkConfig(scale=3.0).plant == PlantSpec(scale=3.0)
    assert WalkConfig(plant=PlantSpec(scale=2.0)).scale == 2.0
    with pytest.raises(ValueError, match="give the plant's scale once"):
        WalkConfig(scale=3.0, plant=PlantSpec(scale=2.0))
    plant = build_plant(g, WalkConfig(plant=PlantSpec(torso_scale=2.0)))
    assert plant.params.m_torso == 2 * g.params.m_torso


def test_oracle_knows_the_plant_and_the_env_corrects_towards_it():
    """The oracle IO controller (the plant's parameters) linearizes every mismatch exactly: from x+
    the outputs stay zero through the first step (after it, the plant's own impact map leaves the
    gait's orbit, which is not the changed plant's); the env's exact correction is the oracle's
    torque minus the original's."""
    from rabbit_hzd.controllers import named_controller
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.walking import walk
    from rl.rabbit_env import RabbitIOEnv

    g = load_gait("nominal")
    for spec in SPECS[:1]:  # a body change (the physics of every spec: above)
        rep = walk(g, WalkConfig(plant=spec, controller=named_controller("oracle"), steps=2))
        assert rep.steps_completed == 2 and rep.per_step_max_error[0] < 1e-5, spec
        io = walk(g, WalkConfig(plant=spec, controller=named_controller("io"), steps=1))
        assert io.per_step_max_error[0] > 1e2 * rep.per_step_max_error[0], spec  # the mismatch shows
    env = RabbitIOEnv(gait="nominal", plant="torso_scale=1.5")
    x = g.nodes_x[4]
    al, be = env.exact_correction(x)
    v = env._original.evaluate(x)["v"]
    from rabbit_hzd import IOController

    oracle = IOController(g, model_params=env.plant.params)
    assert np.allclose(env._original.u_io(x) + al @ v + be, oracle.u_io(x), rtol=1e-9, atol=1e-9)
    again = RabbitIOEnv(**env.resolved_kwargs())
    assert again.plant.params == env.plant.params and again.resolved_kwargs() == env.resolved_kwargs()
    assert "plant" not in RabbitIOEnv(gait="nominal", scale=1.5).resolved_kwargs()  # the paper's cards


def test_plant_on_the_command_lines(tmp_path):
    r = run_cli("rabbit_hzd", "simulate", "--plant", "torso_scale=1.5", "--steps", "2", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["plant"] == {"torso_scale": 1.5} and s["steps_completed"] == 2
    r = run_cli("rabbit_hzd", "simulate", "--plant", "torso_scale=-1", "--steps", "2")
    assert r.returncode == 2 and "--plant torso_scale must be positive" in r.stderr
    out = tmp_path / "s.csv"
    r = run_cli("rabbit_hzd", "sweep", "--controllers", "io", "--scales", "1",
                "--plant", "torso_scale=1.5", "--plant-axis", "joint_damping=0,3", "--steps", "2",
                "--workers", "1", "--quiet", "-o", str(out))
    assert r.returncode == 0, r.stderr
    from rabbit_lab.sweep import read_rows

    rows = read_rows(out)
    assert sorted(x["plant"] for x in rows) == ["torso_scale=1.5", "torso_scale=1.5,joint_damping=3"]
    assert len({x["rms_tracking_error"] for x in rows}) == 2  # each plant its own run
    r = run_cli("rabbit_hzd", "sweep", "--plant-axis", "scale=1,2", "-o", str(tmp_path / "t.csv"))
    assert r.returncode == 2 and "--plant-axis" in r.stderr


def test_rl_quality_measures_any_plant_against_its_own_exact_correction_or_its_oracle():
    import copy

    from rl.policy import load_policy
    from rl.quality import EXACT, QualityConfig, quality, rollout

    small = QualityConfig(walk_steps=3, ladder_steps=2, torque_ladder=(100.0,), scale_ladder=(1.0,),
                          untrained_gaits=(), walking_perturbed=0)
    pol = copy.copy(load_policy("sat45"))
    pol.card = {**pol.card, "env_kwargs": {**pol.env_kwargs, "plant": "torso_scale=1.5"}}
    q = quality(pol, small)
    assert q["setting"]["plant"] == "torso_scale=1.5" and q["exact_correction"] == "the plant's"
    assert q["loss_exact"] is not None and q["loss_ratio_exact"] == pytest.approx(q["loss"] / q["loss_exact"])
    assert "scale_band" not in q["goals"]  # the band's goal is the uniform scale's
    # the held exact correction of a non-uniform plant is u_IO of the plant's model: the loss left is
    # the hold's, far below the uncorrected controller's
    zero = lambda x: np.zeros(20)  # noqa: E731
    kw = dict(steps=3, plant="scale=2,torso_scale=1.3,tibia_scale=1.2")
    exact, bare = rollout("rl_trajectory1", 1.0, hold=EXACT, **kw), rollout("rl_trajectory1", 1.0, hold=zero, **kw)
    assert exact.steps == 3 and exact.loss.mean() < 0.01 * bare.loss.mean()  # measured: 45 against 13 108
    # with an actuator lag there is no exact correction: the oracle is the only reference
    lag = quality(load_policy("sat45"), small, plant="actuator_lag=0.005")
    assert lag["setting"]["plant"] == "actuator_lag=0.005" and lag["exact_correction"].startswith("undefined")
    assert lag["loss_ratio_exact"] is None and lag["peak_torque_ratio_oracle"] is not None


def test_actuator_lag_step_response_and_the_motors_over_an_impact():
    """dtau/dt = (u - tau)/T: from rest, a held step u gives tau = u (1 - exp(-t/T)) (RK4 at
    dt = T/20: to 1e-6 of u); the lag's torques are states that carry over an impact, relabelled."""
    from rabbit_hzd import FailureLimits, HeldTorque, Simulator

    T = 0.02
    model = RabbitModel(NOMINAL)
    q = np.array([0.0, 0.0, np.pi - 0.05, np.pi - 0.6, 0.1, 1.4, 0.05])
    q[:2] -= model.foot_positions(q)[0]
    x0 = np.r_[q, np.zeros(7)]
    loose = FailureLimits(hip_min=-10, torso_min=-10, torso_max=10, check_contact_forces=False, guard=False)
    sim = Simulator(model, HeldTorque(), dt=T / 20, limits=loose, actuator_lag=T)
    step = np.array([10.0, -5.0, 3.0, 1.0])
    st = sim.start(np.r_[x0, np.zeros(4)], t_max=5 * T)  # the motors at rest: tau(0) = 0
    st.advance(step, 5 * T)
    res = st.result()
    expected = step[None, :] * (1 - np.exp(-res.t[:, None] / T))
    assert np.max(np.abs(res.u - expected)) < 1e-6 * np.max(np.abs(step))
    assert np.allclose(st.actuator_torque, step * (1 - np.exp(-5)), rtol=1e-6)
    with pytest.raises(ValueError, match="shorter than the step"):
        Simulator(model, HeldTorque(), dt=1e-3, actuator_lag=5e-4)

    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.walking import walk

    g = load_gait("nominal")
    rep = walk(g, WalkConfig(plant=PlantSpec(actuator_lag=0.01), steps=2))
    r = rep.result
    assert rep.steps_completed == 2 and 1e-3 < rep.max_tracking_error < 0.1  # the lag shows, it walks
    k = np.flatnonzero(np.diff(r.phase))[0]  # the last row before the first impact
    assert np.allclose(r.u[k + 1], r.u[k][[1, 0, 3, 2]])  # each motor keeps its torque, legs relabelled


def test_actuator_lag_has_no_exact_correction_and_its_return_map_holds_the_motors():
    from poincare import analyze_gait
    from rabbit_hzd.gait import load_gait
    from rl.rabbit_env import RabbitIOEnv

    env = RabbitIOEnv(gait="nominal", plant="actuator_lag=0.01")
    assert env.resolved_kwargs()["plant"] == "actuator_lag=0.01"
    with pytest.raises(ValueError, match="actuator lag .* has no exact correction"):
        env.exact_correction(env.gait.x_plus)
    obs, _ = env.reset(seed=0)
    assert env.step(np.zeros(20))[0].shape == (14,)
    an, info = analyze_gait(load_gait("nominal"), WalkConfig(plant=PlantSpec(actuator_lag=0.01)),
                            warmup_steps=5)
    # 9 coordinates of the robot and the 4 motor torques; python -m poincare --plant actuator_lag=0.01: 0.623
    assert len(an.eigenvalues) == 13 and 0.3 < an.dominant < 0.9, info
    from poincare import PoincareError, PostImpactSection, ReturnMap
    from rabbit_hzd.walking import build_closed_loop

    loop = build_closed_loop(load_gait("nominal"), WalkConfig(plant=PlantSpec(actuator_lag=0.01)))
    with pytest.raises(PoincareError, match="the section has 14 states but the simulator integrates 18"):
        ReturnMap(loop.simulator, PostImpactSection(loop.plant, load_gait("nominal").x_plus))


FAMILY = "scale=1:4,torso_scale=0.7:1.3,femur_scale=0.7:1.3,tibia_scale=0.7:1.3,torso_com_shift=-0.05:0.05," \
         "payload_mass=0:5,joint_damping=0:2,actuator_lag=0|0.005"

_FRESH_WALKS = r"""
import json, sys
from rabbit_hzd.gait import load_gait
from rabbit_hzd.plant import parse_plant_family
from rabbit_hzd.controllers import named_controller
from rabbit_hzd.walking import WalkConfig, build_closed_loop
gait = load_gait("rl_trajectory1")
plants = parse_plant_family(sys.argv[1]).sample(int(sys.argv[2]), int(sys.argv[3]))
out = {}
for k in reversed(range(len(plants))):  # the other order: nothing carries over from plant to plant
    for name in ("io", "oracle"):
        r = build_closed_loop(gait, WalkConfig(plant=plants[k], steps=3, controller=named_controller(name))).run(
            record=False)
        out[f"{k} {name}"] = [r.steps_completed, r.stop_reason, r.stats["final_time"], r.stats["final_state"].tolist()]
print(json.dumps(out))
"""


def _cache_count() -> int:
    r = run_cli("rabbit_hzd", "cache")
    assert r.returncode == 0, r.stderr
    return int(r.stdout.split(":")[1].split("libraries")[0])


def test_fifty_plants_from_one_library_each_walk_as_in_a_fresh_process(tmp_path, monkeypatch):
    """A new plant is data: after the first build of each structure (io / oracle, with / without a
    lag), 50 plants of a family and their oracles compile nothing and walk bit for bit as in a
    fresh process that builds them in the reverse order.  The test's own copy of the compile cache:
    the suite's other worker may build other libraries into the shared one meanwhile."""
    import shutil
    import subprocess
    import sys

    from rabbit_hzd import compiled
    from rabbit_hzd.controllers import named_controller
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.plant import parse_plant_family
    from rabbit_hzd.walking import build_closed_loop

    own = tmp_path / "cache"
    own.mkdir()
    shared = compiled.cache_dir()
    for f in (list(shared.glob("*.so")) + list(shared.glob("*.so.sha256"))) if shared.is_dir() else []:
        shutil.copy2(f, own / f.name)
    monkeypatch.setenv("RABBIT_HZD_CACHE", str(own))
    gait = load_gait("rl_trajectory1")
    plants = parse_plant_family(FAMILY).sample(50, 3)
    assert {p.actuator_lag for p in plants} == {0.0, 0.005}
    for lag in (0.0, 0.005):  # the first build of each structure
        for name in ("io", "oracle"):
            build_closed_loop(gait, WalkConfig(plant=PlantSpec(scale=2.0, actuator_lag=lag), steps=1,
                                               controller=named_controller(name))).run(record=False)
    before = _cache_count()
    here = {}
    for k, spec in enumerate(plants):
        for name in ("io", "oracle"):
            loop = build_closed_loop(gait, WalkConfig(plant=spec, steps=3, controller=named_controller(name)))
            assert loop.plant.params == spec.apply(gait.params)
            r = loop.run(record=False)
            here[f"{k} {name}"] = [r.steps_completed, r.stop_reason, r.stats["final_time"],
                                   r.stats["final_state"].tolist()]
    assert _cache_count() == before
    # the plants differ, and so do their walks (the oracle walks most; IO falls on the heavy ones)
    assert len({tuple(v[3]) for v in here.values()}) == len(here)
    assert sum(v[0] == 3 for k, v in here.items() if k.endswith("oracle")) > 25
    fresh = subprocess.run([sys.executable, "-c", _FRESH_WALKS, FAMILY, "50", "3"], capture_output=True,
                           text=True, timeout=600)
    assert fresh.returncode == 0, fresh.stderr
    assert json.loads(fresh.stdout) == here


def test_plant_family_forms_sampling_and_errors(tmp_path):
    from rabbit_hzd.plant import PlantFamily, parse_plant_family

    fam = parse_plant_family("scale=1:4,actuator_lag=0|0.005|0.01,payload_position=0.5")
    assert fam.varied == ("scale", "actuator_lag") and fam.base == PlantSpec(payload_position=0.5)
    assert parse_plant_family(fam.text()) == fam == PlantFamily.from_dict(fam.to_dict())
    path = tmp_path / "family.json"
    path.write_text(json.dumps(fam.to_dict()))
    assert parse_plant_family(str(path)) == fam
    # the stream: top 53 bits of PCG64(seed)'s raw words, one per varied field in PlantSpec order
    bits = np.random.PCG64(0)
    u = [(int(bits.random_raw()) >> 11) * 2.0 ** -53 for _ in range(6)]
    plants = fam.sample(3, 0)
    assert [p.scale for p in plants] == [1 + 3 * u[0], 1 + 3 * u[2], 1 + 3 * u[4]]
    assert [p.actuator_lag for p in plants] == [(0.0, 0.005, 0.01)[int(3 * v)] for v in u[1::2]]
    # pinned values: the same draws on every machine and NumPy version (the bit generator's stream)
    assert [round(p.scale, 12) for p in plants] == [2.910885061964, 1.122920571809, 3.439810717601]
    assert fam.sample(3, 0) == plants and fam.sample(3, 1) != plants and fam.sample(0, 0) == []
    assert all(p.payload_position == 0.5 for p in plants)
    for text, fragment in [("scale=4:1", "range 4:1 is empty"), ("nosuch=1:2", "unknown plant family field"),
                           ("scale=0:2", "PlantSpec.scale must be positive"), ("scale=1:2,scale=3", "twice"),
                           ("scale=1_5:2", "not a number"), ("payload_mass=-1|2", "payload_mass"),
                           ("", "empty"), ("scale", "field=low:high")]:
        with pytest.raises(ValueError, match=fragment):
            parse_plant_family(text)
    with pytest.raises(ValueError, match="set"):
        PlantFamily.from_dict({"scale": {"values": [1, 2]}})
    with pytest.raises(ValueError, match="both varied and fixed"):
        PlantFamily(ranges=(("scale", 1.0, 2.0),), base=PlantSpec(scale=3.0))
    odd = parse_plant_family("scale=1.1234567890123457:2.718281828459045")
    assert parse_plant_family(odd.text()) == odd  # the text is exact
    assert fam.sample(np.int64(2), 0) == fam.sample(2, 0)
    with pytest.raises(ValueError, match="seed"):
        fam.sample(2, -1)
    with pytest.raises(ValueError, match="number of plants"):
        fam.sample(2.5, 0)


def test_a_read_only_cache_of_built_libraries_still_loads(monkeypatch):
    """A cache directory that takes no new files (a container image, a shared install) serves the libraries
    it holds; only a build needs to write, and the command lines accept it."""
    import tempfile

    from rabbit_hzd import compiled
    from rabbit_hzd.cli import cache_problem

    def read_only(*a, **k):
        raise OSError(30, "Read-only file system")

    RabbitModel(RabbitParams())  # the model library is built (or was)
    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    assert cache_problem() is None
    with pytest.raises(compiled.CacheDirError, match="Read-only"):
        compiled.check_cache_dir()
    compiled._SHARED.clear()  # load again from the cache, without the per-process memo
    try:
        m = RabbitModel(RabbitParams().scaled(1.7))
        assert m.library is not None and m.library.exists()  # the compiled library, not the SX fallback
        assert np.isfinite(m.D(np.zeros(7))).all()
    finally:
        compiled._SHARED.clear()
