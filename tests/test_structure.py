"""Package structure: one-way layers, C layouts generated from Python, one home per concept."""
import re
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import tomllib

from rabbit_hzd import FailureLimits, IOController, RabbitModel, RabbitParams, Simulator
from rabbit_hzd.controller import check_psi_parameters
from rabbit_hzd.gait import load_gait
from rabbit_hzd.kinematics import hip_from_stance_foot, relabel, relabel_indices, stance_leg_angle
from rabbit_hzd.simulator import STOP_REASONS
from rabbit_hzd.stance_field import (
    INFO_FIELDS,
    LIMIT_FIELDS,
    N_INFO,
    N_LIMITS,
    N_OBS,
    N_OBS_OUT,
    N_RECORD,
    OBS_LAYOUT,
    IntegrationInfo,
    Status,
)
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
    assert out["package_cycles"] == [] and out["module_cycles"] == [] and out["upward_imports"] == []
    # the layers of the README: the core at the bottom imports none of the others; its one
    # upward import is the entry point python -m rabbit_hzd (the applications' command line)
    assert out["packages"]["rabbit_hzd"] == {}
    assert set(out["packages"]["bezier_gaits"]) == {"rabbit_hzd"}
    assert set(out["packages"]["poincare"]) == {"rabbit_hzd"}
    # rl: the family measure's gait-oracle optimizes each plant's own gait (bezier_gaits.plant_gait)
    assert set(out["packages"]["rl"]) == {"rabbit_hzd", "bezier_gaits"}
    assert set(out["packages"]["rabbit_lab"]) == {"rabbit_hzd", "bezier_gaits", "poincare", "rl"}
    assert out["entry_points"]["rabbit_hzd.__main__"] == ["rabbit_lab"]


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
    """The core imports none of the packages above (nor Ray), knows no policies, and names no
    controller 'rl': only its entry point ``__main__`` runs the applications' command line."""
    for path in (ROOT / "rabbit_hzd").rglob("*.py"):
        text = path.read_text()
        if path.name == "__main__.py":
            continue
        for pkg in ("bezier_gaits", "rl", "poincare", "rabbit_lab", "ray"):
            assert not re.search(rf"^\s*(from|import) {pkg}\b", text, re.M), f"{path} imports {pkg}"
        if path.name == "controllers.py":  # the one parser: the grammar's rl:POLICY, resolved by an entry point string
            assert "import rl" not in text and "from rl" not in text
            continue
        assert not re.search(r"[\"']rl[\"':]", text), f"{path} names the controller 'rl'"
    assert not (ROOT / "rabbit_hzd" / "policies.py").exists()
    assert not (ROOT / "rabbit_hzd" / "sweep.py").exists()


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
    assert targets == {"bezier_gaits.cli", "rabbit_lab.cli", "rl.__main__"}
    import importlib

    for value in scripts.values():
        module, _, func = value.partition(":")
        assert callable(getattr(importlib.import_module(module), func))
    assert "entry-points" not in meta["project"]  # no plug-in indirection left


# --------------------------------------------------------- C / Python layouts
def test_c_layouts_are_generated_from_the_python_layout():
    """csrc/hybrid.c defines no layout itself: the header it includes is generated from
    LIMIT_FIELDS, INFO_FIELDS and OBS_LAYOUT, and every name it uses is defined there."""
    from rabbit_hzd.stance_field import c_layout_header

    text = HYBRID_C.read_text()
    assert '#include "rh_layout.h"' in text
    assert not re.search(r"^#define (NX|NREC|NOBS|NOBS_OUT|NLIM|NINFO|LIM_\w+|INFO_\w+|OBS_\w+)\b", text, re.M)
    header = c_layout_header()
    defs = {k: int(v) for k, v in re.findall(r"^#define (\w+) (\d+)$", header, re.M)}
    assert (defs["NX"], defs["NREC"], defs["NOBS"], defs["NOBS_OUT"]) == (14, N_RECORD, N_OBS, N_OBS_OUT)
    assert defs["NLIM"] == N_LIMITS == len(LIMIT_FIELDS) and defs["NINFO"] == N_INFO == len(INFO_FIELDS)
    assert [defs[f"LIM_{n.upper()}"] for n in LIMIT_FIELDS] == list(range(N_LIMITS))
    assert [defs[f"INFO_{n.upper()}"] for n in INFO_FIELDS] == list(range(N_INFO))
    for name, where in OBS_LAYOUT.items():
        assert defs[f"OBS_{name.upper()}"] == (where.start if isinstance(where, slice) else where)
    used = set(re.findall(r"\b((?:LIM|INFO|OBS)_[A-Z_]+|NOBS_OUT|NOBS|NREC|NLIM|NINFO)\b", text))
    assert used - {"OBS_LAYOUT", "INFO_FIELDS"} <= set(defs), used - set(defs)
    # no raw numeric index into lim[] / info[] is left in the C source
    assert not re.search(r"\b(lim|info)\[\d", text)
    enum = dict((k, int(v)) for k, v in re.findall(r"\b(RH_\w+) = (\d+)", text))
    c_of_status = {"END": "RH_END", "IMPACT": "RH_IMPACT", "NON_FINITE": "RH_NONFINITE",
                   "HIP_TOO_LOW": "RH_HIP_LOW", "TORSO_LIMIT": "RH_TORSO",
                   "STANCE_FOOT_PULLING": "RH_PULL", "FRICTION_CONE": "RH_SLIP",
                   "SWING_FOOT_SCUFF": "RH_SCUFF", "FIELD_ERROR": "RH_FIELD_ERROR",
                   "ALLOCATION": "RH_ALLOC", "NON_FINITE_TORQUE": "RH_BAD_TORQUE",
                   "STEP_TOO_SMALL": "RH_STEP_TOO_SMALL", "RECORD_FULL": "RH_REC_FULL",
                   "DIVERGED": "RH_DIVERGED", "QP_FAILED": "RH_QP_FAILED",
                   "SAMPLE_FAILED": "RH_SAMPLE_FAILED"}
    assert len(enum) == len(Status) == len(c_of_status)
    for status in Status:
        assert enum[c_of_status[status.name]] == status.value, status


def test_the_sampled_drivers_layouts_and_status_codes_are_generated_too():
    """csrc/sampled.c defines no layout or status code itself: rh_sampled.h, generated from
    QP_OPTION_FIELDS, QP_STAT_FIELDS and Status, holds them, and every name it uses is defined."""
    from rabbit_hzd import IOController
    from rabbit_hzd.clf_qp import ClfQp, ClfQpLaw, ClfQpSettings
    from rabbit_hzd.feedback import QP_OPTION_FIELDS
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.stance_field import QP_STAT_FIELDS, Status, c_layout_header, sampled_layout_header

    text = (ROOT / "rabbit_hzd" / "csrc" / "sampled.c").read_text()
    assert '#include "rh_sampled.h"' in text and '#include "rh_layout.h"' in text
    assert not re.search(r"^#define (RH\w*|QP\w*|NSAMPLED)\b", text, re.M)
    for contact in (False, True):
        law = ClfQpLaw(ClfQp(IOController(load_gait("nominal")), ClfQpSettings(contact=contact)))
        headers = sampled_layout_header(law) + c_layout_header()
        defs = {k: float(v) for k, v in re.findall(r"^#define (\w+) ([\d.]+)$", headers, re.M)}
        assert (defs["QPN"], defs["QPM"], defs["NSAMPLED"]) == (5, 4 if contact else 1, 4)
        assert [defs[f"QPO_{n.upper()}"] for n in QP_OPTION_FIELDS] == list(range(len(QP_OPTION_FIELDS)))
        assert [defs[f"QPS_{n.upper()}"] for n in QP_STAT_FIELDS] == list(range(len(QP_STAT_FIELDS)))
        assert all(defs[f"RHS_{s.name}"] == s.value for s in Status)
    used = set(re.findall(r"\b((?:QPO|QPS|RHS)_[A-Z_]+|QP_HIST\w*|QPN|QPM|NSAMPLED)\b", text))
    assert used <= set(defs), used - set(defs)
    assert not re.search(r"\b(opt|stats)\[\d", text)  # no raw index into the option or count vectors


def test_failure_limits_vector_is_named():
    lim = FailureLimits(hip_min=0.4, mu=0.7, check_contact_forces=False, guard=False)
    vec = lim.vector(plant_mu=0.5)
    named = dict(zip(LIMIT_FIELDS, vec))
    assert named["hip_min"] == 0.4 and named["mu"] == 0.7 and named["check_contact_forces"] == 0.0
    assert named["guard"] == 0.0 and named["diverge_rate"] == lim.diverge_rate
    assert dict(zip(LIMIT_FIELDS, FailureLimits().vector(0.5)))["mu"] == 0.5
    with pytest.raises(TypeError):
        FailureLimits(contact=False)  # the older keyword is gone (CHANGELOG)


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


def test_controller_parameters_are_named():
    ctl = IOController("nominal", epsilon=0.07, a=0.8)
    lay = ctl.parameter_layout()
    p = ctl.parameters()
    named = ctl.unpack_parameters(p)
    np.testing.assert_array_equal(named["alpha"], ctl.gait.alpha)
    assert named["epsilon"] == 0.07 and named["a"] == 0.8
    assert named["theta_plus"] == ctl.gait.theta_plus and named["theta_minus"] == ctl.gait.theta_minus
    np.testing.assert_array_equal(named["model"], RabbitParams().body_vector())
    assert lay["model"].stop == len(p)  # the slices tile p
    assert sorted((s.start, s.stop) for s in lay.values())[0][0] == 0
    plant = RabbitModel(RabbitParams().scaled(2.0))
    sim = Simulator(plant, ctl)
    pf = sim.loop.pack_parameters(np.full(4, 45.0))
    np.testing.assert_array_equal(sim.loop.torque_limits_of(pf), 45.0)
    flay = sim.loop.parameter_layout()
    np.testing.assert_array_equal(pf[flay["body"]], plant.body)
    np.testing.assert_array_equal(pf[flay["law"]], p)
    assert "lag" not in flay and flay["law"].stop == len(pf) == sim.loop.n_p
    with pytest.raises(ValueError, match="u_max"):
        sim.loop.pack_parameters([1.0, 2.0])


def test_psi_parameters_checked_in_one_place():
    from rabbit_hzd.controllers import IOLaw, QpLaw

    check_psi_parameters(0.1, 0.9)
    for eps, a, match in ((0.0, 0.9, "epsilon must be positive"), (0.1, 1.0, r"a must lie in \(0, 1\)"),
                          (float("nan"), 0.9, "epsilon"), (True, 0.9, "epsilon")):
        with pytest.raises(ValueError, match=match):
            check_psi_parameters(eps, a)
        with pytest.raises(ValueError, match=match):
            IOController("nominal", epsilon=eps, a=a)
        for law in (IOLaw, QpLaw):
            with pytest.raises(ValueError, match=f"{law.__name__}." + match.split()[0]):
                law(epsilon=eps, a=a)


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
