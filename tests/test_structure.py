"""Package structure: one-way layers, C/Python layouts that agree, one home per concept, old names kept."""
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from rabbit_hzd import FailureLimits, IOController, RabbitModel, RabbitParams, Simulator
from rabbit_hzd.closed_loop import (INFO_FIELDS, LIMIT_FIELDS, N_INFO, N_LIMITS, N_OBS, N_OBS_OUT,
                                    N_RECORD, OBS_LAYOUT, IntegrationInfo, Status)
from rabbit_hzd.controller import check_psi_parameters
from rabbit_hzd.gait import load_gait
from rabbit_hzd.kinematics import hip_from_stance_foot, relabel, relabel_indices, stance_leg_angle
from rabbit_hzd.simulator import STOP_REASONS
from rabbit_hzd.states import project_velocity

ROOT = Path(__file__).resolve().parents[1]
HYBRID_C = ROOT / "rabbit_hzd" / "csrc" / "hybrid.c"


# ------------------------------------------------------------------ layers
def test_import_graph_has_no_cycle():
    """scripts/import_graph.py: every import (lazy ones too) between the four packages runs one way."""
    proc = subprocess.run([sys.executable, "scripts/import_graph.py", "--json"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    import json

    out = json.loads(proc.stdout)
    assert out["package_cycles"] == [] and out["module_cycles"] == []
    # the layers of the README: rabbit_hzd at the bottom imports none of the others
    assert out["packages"]["rabbit_hzd"] == {}
    assert set(out["packages"]["bezier_gaits"]) == {"rabbit_hzd"}
    assert "rl" not in out["packages"]["poincare"]


def test_import_graph_sees_lazy_imports(tmp_path, monkeypatch):
    """The checker is not blind to function-level imports or importlib (else the test above could not fail)."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import import_graph
    finally:
        sys.path.pop(0)
    pkg = tmp_path / "rabbit_hzd"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "lazy.py").write_text("def f():\n    from rl.policy import load_policy\n"
                                 "def g():\n    import importlib\n    importlib.import_module('bezier_gaits.cli')\n")
    (tmp_path / "rl").mkdir()
    (tmp_path / "rl" / "__init__.py").write_text("")
    (tmp_path / "rl" / "policy.py").write_text("import rabbit_hzd.lazy\n")
    (tmp_path / "bezier_gaits").mkdir()
    (tmp_path / "bezier_gaits" / "__init__.py").write_text("")
    (tmp_path / "bezier_gaits" / "cli.py").write_text("")
    (tmp_path / "poincare").mkdir()
    (tmp_path / "poincare" / "__init__.py").write_text("")
    monkeypatch.setattr(import_graph, "ROOT", tmp_path)
    graph = import_graph.module_graph()
    assert graph["rabbit_hzd.lazy"] == {"rl.policy", "bezier_gaits.cli"}
    assert import_graph.cycles(graph) == [["rabbit_hzd.lazy", "rl.policy"]]


def test_rabbit_hzd_sources_never_name_the_packages_above():
    for path in (ROOT / "rabbit_hzd").rglob("*.py"):
        text = path.read_text()
        for pkg in ("bezier_gaits", "rl", "poincare"):
            assert not re.search(rf"^\s*(from|import) {pkg}\b", text, re.M), f"{path} imports {pkg}"


def test_old_import_paths_keep_working():
    import bezier_gaits
    import bezier_gaits.cli
    import bezier_gaits.gait
    import rabbit_hzd.bezier
    import rabbit_hzd.cli
    import rabbit_hzd.gait
    import rabbit_hzd.plotting
    import rabbit_hzd.states
    from bezier_gaits import Gait, bezier, load_gait  # noqa: F401  (the issue's example)
    from poincare import analyze_gait
    from poincare.cli import analyze_gait as old_analyze_gait

    assert bezier is rabbit_hzd.bezier and bezier_gaits.bezier.bezier is rabbit_hzd.bezier.bezier
    assert bezier_gaits.gait.Gait is rabbit_hzd.gait.Gait is Gait
    assert bezier_gaits.gait.load_gait is rabbit_hzd.gait.load_gait
    assert bezier_gaits.cli.plot_gait is rabbit_hzd.plotting.plot_gait
    assert rabbit_hzd.cli.standing_state is rabbit_hzd.states.standing_state
    assert old_analyze_gait is analyze_gait
    assert isinstance(load_gait("nominal"), rabbit_hzd.gait.Gait)


def test_shipped_gait_library_lives_in_rabbit_hzd():
    """The library moved to rabbit_hzd/data (byte for byte: checked by sha256 when it moved, see
    docs/gaits.md); nothing is left in the old folder."""
    from rabbit_hzd.gait import available_gaits

    names = available_gaits()
    assert {"nominal", "rl_trajectory1", "trajectory2", "trajectory3"} <= set(names)
    assert not (ROOT / "bezier_gaits" / "data").exists()
    for name in names:
        assert (ROOT / "rabbit_hzd" / "data" / f"{name}.json").is_file()


def test_console_scripts_for_every_cli():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    scripts = meta["project"]["scripts"]
    targets = {v.split(":")[0] for v in scripts.values()}
    assert targets == {"bezier_gaits.cli", "rabbit_hzd.cli", "poincare.cli", "rl.__main__"}
    import importlib

    for value in scripts.values():
        module, _, func = value.partition(":")
        assert callable(getattr(importlib.import_module(module), func))
    assert meta["project"]["entry-points"]["rabbit_hzd.policy_sources"] == {"rl": "rl.policy:policy_source"}


# ----------------------------------------------------------- policy plug-in
def test_policy_source_plugin():
    from rabbit_hzd.policies import PolicySourceError, installed_sources, load_policy, policy_source

    assert "rl" in installed_sources()
    src = policy_source()
    assert {"scale3", "scale1.5", "sat45"} <= set(src.available())
    pol = load_policy("scale1.5")
    assert pol.name == "scale1.5" and pol.hold(0.0, load_gait(pol.gait).x_plus).shape == (20,)
    with pytest.raises(src.errors):
        src.load("no-such-policy")
    with pytest.raises(PolicySourceError, match="installed: .*rl"):
        policy_source("no-such-source")
    old = policy_source("rl.policy:load_policy")  # the older "module:function" form
    assert old.load("scale1.5").name == "scale1.5"
    with pytest.raises(PolicySourceError, match="no_such_module"):
        policy_source("no_such_module:thing")


# --------------------------------------------------------- C / Python layouts
def _c_defines() -> dict[str, str]:
    text = HYBRID_C.read_text()
    return dict(re.findall(r"^#define (\w+) (\([^)]*\)|\S+)", text, re.M))


def _c_int(defs: dict[str, str], name: str) -> int:
    expr = defs[name]
    for key in sorted(defs, key=len, reverse=True):
        expr = re.sub(rf"\b{key}\b", f"({defs[key]})", expr)
    return int(eval(expr, {"__builtins__": {}}))  # only integers and + here


def test_c_and_python_layouts_agree():
    defs = _c_defines()
    assert _c_int(defs, "NX") == 14
    assert _c_int(defs, "NREC") == N_RECORD
    assert _c_int(defs, "NOBS") == N_OBS
    assert _c_int(defs, "NOBS_OUT") == N_OBS_OUT
    assert _c_int(defs, "NLIM") == N_LIMITS == len(LIMIT_FIELDS)
    assert _c_int(defs, "NINFO") == N_INFO == len(INFO_FIELDS)
    lim_c = {"hip_min": "LIM_HIP_MIN", "torso_min": "LIM_TORSO_MIN", "torso_max": "LIM_TORSO_MAX",
             "mu": "LIM_MU", "lam_y_min": "LIM_LAM_Y_MIN", "event_time_tol": "LIM_EVENT_TOL",
             "guard": "LIM_GUARD", "check_contact_forces": "LIM_CHECK_CONTACT",
             "diverge_torque": "LIM_DIVERGE_TORQUE", "diverge_rate": "LIM_DIVERGE_RATE"}
    assert [_c_int(defs, lim_c[name]) for name in LIMIT_FIELDS] == list(range(N_LIMITS))
    info_c = {"steps": "INFO_STEPS", "evaluations": "INFO_EVALS", "final_guard": "INFO_GUARD",
              "event_bracket": "INFO_BRACKET", "next_step": "INFO_NEXT_H", "rejected": "INFO_REJECTED"}
    assert [_c_int(defs, info_c[name]) for name in INFO_FIELDS] == list(range(N_INFO))
    assert _c_int(defs, "OBS_U") == OBS_LAYOUT["u"].start
    for name, key in (("OBS_LOSS", "loss"), ("OBS_LOSS_INT", "loss_integral"),
                      ("OBS_FUSE_MAX", "friction_use_max"), ("OBS_FY_MIN", "normal_force_min")):
        assert _c_int(defs, name) == OBS_LAYOUT[key]
    # no raw numeric index into lim[] / info[] is left in the C source
    text = HYBRID_C.read_text()
    assert not re.search(r"\b(lim|info)\[\d", text)
    enum = dict((k, int(v)) for k, v in re.findall(r"\b(RH_\w+) = (\d+)", text))
    c_of_status = {"END": "RH_END", "IMPACT": "RH_IMPACT", "NON_FINITE": "RH_NONFINITE",
                   "HIP_TOO_LOW": "RH_HIP_LOW", "TORSO_LIMIT": "RH_TORSO",
                   "STANCE_FOOT_PULLING": "RH_PULL", "FRICTION_CONE": "RH_SLIP",
                   "SWING_FOOT_SCUFF": "RH_SCUFF", "FIELD_ERROR": "RH_FIELD_ERROR",
                   "ALLOCATION": "RH_ALLOC", "NON_FINITE_TORQUE": "RH_BAD_TORQUE",
                   "STEP_TOO_SMALL": "RH_STEP_TOO_SMALL", "RECORD_FULL": "RH_REC_FULL",
                   "DIVERGED": "RH_DIVERGED"}
    assert len(enum) == len(Status) == len(c_of_status)
    for status in Status:
        assert enum[c_of_status[status.name]] == status.value, status


def test_failure_limits_vector_is_named():
    lim = FailureLimits(hip_min=0.4, mu=0.7, check_contact_forces=False, guard=False)
    vec = lim.vector(plant_mu=0.5)
    named = dict(zip(LIMIT_FIELDS, vec))
    assert named["hip_min"] == 0.4 and named["mu"] == 0.7 and named["check_contact_forces"] == 0.0
    assert named["guard"] == 0.0 and named["diverge_rate"] == lim.diverge_rate
    assert dict(zip(LIMIT_FIELDS, FailureLimits().vector(0.5)))["mu"] == 0.5
    old = FailureLimits(contact=False)  # the older keyword
    assert old.check_contact_forces is False and old == FailureLimits(check_contact_forces=False)
    assert old.contact is False and FailureLimits().contact is True  # read-only older name
    import dataclasses
    import pickle

    moved = dataclasses.replace(old, hip_min=0.1)
    assert moved.check_contact_forces is False and moved.hip_min == 0.1
    assert pickle.loads(pickle.dumps(old)) == old and hash(old) == hash(FailureLimits(contact=False))
    with pytest.raises(TypeError, match="not both"):
        FailureLimits(contact=False, check_contact_forces=True)


def test_integration_info_and_stop_reasons(model):
    gait = load_gait("nominal")
    sim = Simulator(model, IOController(gait))
    st = sim.start(gait.x_plus, record=False)
    adv = st.advance(duration=0.01)
    assert adv.status == "running"
    raw = np.array([3, 12, 0.05, 0.0, 1e-3, 0])
    info = IntegrationInfo.from_vector(raw)
    assert (info.steps, info.evaluations, info.final_guard, info.next_step) == (3, 12, 0.05, 1e-3)
    with pytest.raises(ValueError, match="steps"):
        IntegrationInfo.from_vector(raw[:5])
    for status in Status:  # every reason a stance phase can stop with is listed
        if status not in (Status.END, Status.IMPACT, Status.RECORD_FULL):
            assert status.reason in STOP_REASONS
    with pytest.raises(ValueError, match="stop reason must be one of"):
        st.stop("tired")
    st.stop("episode_end")
    assert st.result().stop_reason == "episode_end"


def test_simulator_and_simulate_name_the_controller_alike(model):
    ctl = IOController("nominal")
    assert Simulator(model, ctl).controller is ctl
    assert Simulator(model, law=ctl).law is ctl  # the older keyword
    assert Simulator(model, controller=ctl).law is ctl
    with pytest.raises(TypeError, match="not both"):
        Simulator(model, ctl, law=ctl)


def test_controller_parameters_are_named():
    ctl = IOController("nominal", epsilon=0.07, a=0.8)
    lay = ctl.parameter_layout()
    p = ctl.parameters()
    named = ctl.unpack_parameters(p)
    np.testing.assert_array_equal(named["alpha"], ctl.gait.alpha)
    assert named["epsilon"] == 0.07 and named["a"] == 0.8
    assert named["theta_plus"] == ctl.gait.theta_plus and named["theta_minus"] == ctl.gait.theta_minus
    assert lay["a"].start == len(p) - 1
    sim = Simulator(RabbitModel(RabbitParams()), ctl)
    pf = sim.loop.pack_parameters(np.full(4, 45.0))
    np.testing.assert_array_equal(sim.loop.torque_limits_of(pf), 45.0)
    np.testing.assert_array_equal(pf[4:], p)
    with pytest.raises(ValueError, match="u_max"):
        sim.loop.pack_parameters([1.0, 2.0])


def test_psi_parameters_checked_in_one_place():
    from rabbit_hzd.walking import WalkConfig

    check_psi_parameters(0.1, 0.9)
    for eps, a, match in ((0.0, 0.9, "epsilon must be positive"), (0.1, 1.0, r"a must lie in \(0, 1\)"),
                          (float("nan"), 0.9, "epsilon"), (True, 0.9, "epsilon")):
        with pytest.raises(ValueError, match=match):
            check_psi_parameters(eps, a)
        with pytest.raises(ValueError, match=match):
            IOController("nominal", epsilon=eps, a=a)
        with pytest.raises(ValueError, match="WalkConfig." + match.split()[0]):
            WalkConfig(epsilon=eps, a=a)


# ------------------------------------------------------- one home per concept
def test_relabel_is_the_impact_maps_coordinate_part(model):
    gait = load_gait("nominal")
    x = gait.x_minus
    q, dq = x[:7], x[7:]
    foot = model.foot_positions(q)[1]
    res = model.impact_details(x)
    q_new, _ = relabel(q, dq, foot)
    np.testing.assert_allclose(q_new, res.x_plus[:7], atol=1e-12)
    # symbolic and numeric paths agree, and relabelling twice (foot at 0) is the identity
    qs = ca.SX.sym("q", 7)
    dqs = ca.SX.sym("dq", 7)
    f = ca.Function("f", [qs, dqs], list(relabel(qs, dqs, (qs[0] * 0.1, qs[1] * 0.2))))
    qa, dqa = f(q, dq)
    qn, dqn = relabel(q, dq, (q[0] * 0.1, q[1] * 0.2))
    np.testing.assert_allclose(qa.full().ravel(), qn, atol=1e-15)
    np.testing.assert_allclose(dqa.full().ravel(), dqn, atol=1e-15)
    q2, dq2 = relabel(*relabel(q, dq, (0.0, 0.0)), (0.0, 0.0))
    np.testing.assert_array_equal(q2, q)
    np.testing.assert_array_equal(dq2, dq)
    assert relabel_indices() == [0, 1, 3, 2, 5, 4, 6]


def test_hip_from_stance_foot_and_theta(model):
    rng = np.random.default_rng(3)
    Q = np.column_stack([np.zeros((5, 2)), np.pi + rng.uniform(-0.4, 0.4, (5, 2)),
                         rng.uniform(0, 0.6, (5, 2)), rng.uniform(-0.2, 0.2, 5)])
    hx, hy = hip_from_stance_foot(Q.T, model.params)
    for q, x, y in zip(Q, hx, hy):
        q = q.copy()
        q[:2] = x, y
        np.testing.assert_allclose(model.foot_positions(q)[0], 0.0, atol=1e-14)
        assert stance_leg_angle(q) == q[6] + q[2] + 0.5 * q[4]
    np.testing.assert_array_equal(stance_leg_angle(Q.T), Q[:, 6] + Q[:, 2] + 0.5 * Q[:, 4])
    from rabbit_hzd.outputs import theta_jacobian

    np.testing.assert_array_equal(np.array(theta_jacobian()).ravel(), [0, 0, 1, 0, 0.5, 0, 1])


def test_project_velocity(model):
    rng = np.random.default_rng(0)
    q = np.array([0.0, 0.0, np.pi - 0.1, np.pi + 0.3, 0.2, 0.4, 0.05])
    q[:2] -= model.foot_positions(q)[0]
    dq = rng.normal(size=7)
    v = project_velocity(model, q, dq)
    J = model.J_stance(q)
    np.testing.assert_allclose(J @ v, 0.0, atol=1e-12)
    np.testing.assert_allclose(project_velocity(model, q, v), v, atol=1e-12)  # a projection
    assert np.dot(dq - v, v) == pytest.approx(0.0, abs=1e-10)  # orthogonal
    with pytest.raises(ValueError, match="dq"):
        project_velocity(model, q, [np.nan] * 7)


def test_link_masses_in_one_place():
    p = RabbitParams().scaled(1.5)
    assert sum(p.link_masses) == pytest.approx(p.total_mass)
    assert p.link_inertias == (p.I_torso, p.I_femur, p.I_tibia, p.I_femur, p.I_tibia)
