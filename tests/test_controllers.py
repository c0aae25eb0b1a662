"""Controllers as values (rabbit_hzd.controllers): parts, composition rules, names that round-trip,
the registry, and a user's own law through walk, ClosedLoop, sweeps and the command lines."""
from __future__ import annotations

import json
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from rabbit_hzd.adaptive import AdaptiveSettings
from rabbit_hzd.clf_qp import QP_SOLVERS, ClfQpSettings
from rabbit_hzd.controllers import (
    NAMES,
    REGISTRY,
    Controller,
    ControllerDefinitionError,
    EstimatedModel,
    HeldCorrection,
    IOLaw,
    NominalModel,
    PlantModel,
    PolicyBase,
    PolicyCorrection,
    QpLaw,
    TorqueLimit,
    UserLaw,
    as_controller,
    estimator_of_base,
    named_controller,
    parse,
    resolve,
)
from rabbit_hzd.gait import load_gait
from rabbit_hzd.walking import WalkConfig, build_closed_loop, walk

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]

LEGACY_NAMES = ("io", "oracle", "clf-qp", "clf-qp-oracle", "clf-qp-contact", "clf-qp-oracle-contact", "adaptive-io",
                "adaptive-io-damping", "adaptive-io-inertial", "adaptive-io-inertial-s2")
"""The names relied on outside the package (issue 41)."""


# ------------------------------------------------------------------------------------------ the names
def test_every_registered_name_round_trips_and_is_described():
    for name in NAMES:
        c = parse(name)
        assert str(c) == name and parse(str(c)) == c and c.name == name
        assert REGISTRY[name] and "\n" not in REGISTRY[name]
    assert set(LEGACY_NAMES) <= set(NAMES)


def test_the_names_keep_their_meaning():
    """Each name of the former ``named_controller`` is the same law, model, estimator and QP settings."""
    assert parse("io") == Controller(IOLaw(0.1, 0.9), NominalModel())
    assert parse("oracle") == Controller(IOLaw(0.1, 0.9), PlantModel())
    assert parse("clf-qp") == Controller(QpLaw(ClfQpSettings(), 0.1), NominalModel())
    assert parse("clf-qp-oracle-contact") == Controller(QpLaw(ClfQpSettings(contact=True), 0.1), PlantModel())
    assert parse("adaptive-io").adaptive == AdaptiveSettings()
    assert parse("adaptive-io-damping").adaptive == AdaptiveSettings(damping=True)
    assert parse("adaptive-io-inertial").adaptive == AdaptiveSettings(damping=True, parameters="inertial")
    assert parse("adaptive-io-inertial-s2").adaptive == AdaptiveSettings(damping=True, parameters="inertial",
                                                                         initial_scale=2.0)
    for base in ("adaptive", "adaptive-damping", "adaptive-inertial", "adaptive-inertial-s2-obs"):
        assert estimator_of_base(base, 0.02).period == 0.02
    assert estimator_of_base("io", 0.01) is None
    # the policy names: a correction alone runs on its policy's base, with its epsilon
    assert parse("rl:scale3") == Controller(IOLaw(None), PolicyBase(), PolicyCorrection("scale3"))
    assert parse("clf-qp+rl:scale3").law == QpLaw(ClfQpSettings(), None)
    assert parse("clf-qp-contact+rl:x.pt").clf.contact
    for name in ("rl:scale3", "clf-qp+rl:scale3", "clf-qp-contact+rl:scale3", "io@limit=45", "oracle@limit=105,a=0.8"):
        assert str(parse(name)) == name


def test_options_and_bad_names_name_the_fix():
    c = parse("clf-qp@limit=50,qp.period=0.002,qp.solver=daqp,epsilon=0.05")
    assert c.torque_limit == 50 and c.clf.period == 0.002 and c.clf.solver == "daqp" and c.epsilon == 0.05
    assert parse(str(c)) == c
    assert parse("adaptive-io@est.period=0.02").adaptive.period == 0.02
    for bad, match in (("lqr", "unknown base 'lqr'"), ("", "give a name"), ("io@", "nothing after"),
                       ("io@limit", "key=value"), ("io@limit=-5", "TorqueLimit.value"), ("io@period=1",
                                                                                         "unknown option"),
                       ("io@limit=1,limit=2", "twice"), ("oracle+rl:x", "not the plant's own"),
                       ("io+pid", "correction is written"), ("adaptive-io-s2", "unknown base"),
                       ("adaptive-io-inertial-sx", "unknown base"), ("io@epsilon=0", "epsilon"),
                       ("clf-qp@qp.period=abc", "give a number"), ("rl:", "empty name"),
                       ("rl:a@b", "nothing after|key=value"), ("io@a=1.5", "a")):
        with pytest.raises(ControllerDefinitionError, match=match):
            parse(bad)


# --------------------------------------------------------------------- property-based: the grammar's values
def _floats(lo, hi):
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


laws = st.one_of(
    st.builds(IOLaw, epsilon=st.one_of(st.none(), _floats(0.01, 1.0)), a=_floats(0.05, 0.99),
              loss_metric=st.sampled_from(("output", "torque"))),
    st.builds(QpLaw, settings=st.builds(ClfQpSettings, relaxation_weight=_floats(1.0, 1e7),
                                        rate=st.one_of(st.none(), _floats(0.1, 10.0)), period=_floats(1e-4, 0.05),
                                        solver=st.sampled_from(QP_SOLVERS), strict=st.booleans(),
                                        contact=st.booleans(), friction_fraction=_floats(0.1, 1.0)),
              epsilon=st.one_of(st.none(), _floats(0.01, 1.0)), a=_floats(0.05, 0.99)),
    st.builds(UserLaw, factory=st.sampled_from(("tests.user_controllers:pd_law", "tests.user_controllers:pd_callable",
                                                "mypkg.sub:make")),
              period=st.one_of(st.none(), _floats(1e-4, 0.1))),
)
estimators = st.builds(
    lambda kind, s, obs, period, forgetting: AdaptiveSettings(
        period=period, forgetting=forgetting, damping=kind != "scale", parameters="inertial" if kind == "inertial"
        else "scale", initial_scale=s if kind == "inertial" else 1.0, observe=obs),
    st.sampled_from(("scale", "damping", "inertial")), _floats(0.3, 8.0), st.booleans(), _floats(1e-4, 1.0),
    _floats(0.5, 1.0))
models = st.one_of(st.just(NominalModel()), st.just(PlantModel()), st.builds(EstimatedModel, estimators),
                   st.just(PolicyBase()))
policies = st.builds(PolicyCorrection, st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_./-+:", min_size=1,
                                               max_size=20).filter(lambda s: s == s.strip()))
limits = st.builds(TorqueLimit, st.one_of(st.none(), _floats(0.5, 1e4)))


def _controller(law, model, correction, limit):
    try:
        return Controller(law=law, model=model, correction=correction, limit=limit)
    except ControllerDefinitionError:
        return None


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(laws, models, st.one_of(st.none(), policies), limits)
def test_every_composition_the_grammar_allows_round_trips(law, model, correction, limit):
    c = _controller(law, model, correction, limit)
    assume(c is not None)
    text = str(c)
    assert parse(text) == c, text
    assert str(parse(text)) == text


@settings(max_examples=200, deadline=None)
@given(laws, models, st.one_of(st.none(), policies), limits)
def test_a_refused_composition_names_its_rule(law, model, correction, limit):
    from rabbit_hzd.controllers import COMPOSITION_RULES

    try:
        Controller(law=law, model=model, correction=correction, limit=limit)
    except ControllerDefinitionError as exc:
        assert any(text in str(exc) for text, _ in COMPOSITION_RULES)


def test_held_corrections_compose_but_have_no_name():
    held = HeldCorrection(lambda t, x: np.zeros(20), 0.01, kind="rl")
    c = Controller(correction=held)
    assert c.name == "rl" and not c.nameable
    assert Controller(law=QpLaw(), correction=held).name == "clf-qp+rl"
    assert Controller(model=EstimatedModel(parse("adaptive-io-inertial-s2").adaptive), correction=held).name == \
        "adaptive-io-inertial-s2+rl"
    with pytest.raises(ControllerDefinitionError, match="estimator's instants"):
        Controller(model=EstimatedModel(), correction=replace(held, period=0.02))
    with pytest.raises(ControllerDefinitionError, match="compiled solver"):
        Controller(law=QpLaw(ClfQpSettings(solver="daqp")), correction=held)
    with pytest.raises(ControllerDefinitionError, match="HeldCorrection.kind"):
        HeldCorrection(None, 0.01, kind="clf-qp-oracle")


def test_the_deprecated_spec_warns_and_is_the_same_controller():
    from rabbit_hzd import walking

    with pytest.warns(DeprecationWarning, match="ControllerSpec is deprecated"):
        old = walking.ControllerSpec(model="oracle", torque_limit=105.0)
    assert old == parse("oracle@limit=105")
    with pytest.warns(DeprecationWarning, match="named_controller is deprecated"):
        assert walking.named_controller("clf-qp") == parse("clf-qp")
    with pytest.warns(DeprecationWarning):
        assert set(walking.CONTROLLER_NAMES) == set(LEGACY_NAMES)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        with pytest.raises(ValueError, match="ControllerSpec.model"):
            walking.ControllerSpec(model="pid")


# --------------------------------------------------------------------------------------- a user's law
@pytest.fixture(scope="module")
def gait():
    return load_gait("nominal")


def test_a_user_feedback_law_runs_compiled_and_matches_the_builtin(gait):
    """tests/user_controllers.py:io_copy returns the package's own IOController (a FeedbackLaw): through the
    user path it is the built-in io, sample for sample."""
    ref = walk(gait, WalkConfig(scale=1.5, steps=3, controller="io"))
    mine = walk(gait, WalkConfig(scale=1.5, steps=3, controller="tests.user_controllers:io_copy"))
    assert mine.steps_completed == ref.steps_completed == 3
    np.testing.assert_allclose(mine.result.u, ref.result.u, rtol=0, atol=1e-9)
    assert mine.summary()["controller"] == "tests.user_controllers:io_copy"


def test_a_user_callable_is_held_every_control_period(gait):
    from tests.user_controllers import pd_callable

    loop = build_closed_loop(gait, WalkConfig(steps=1, controller=pd_callable))  # the factory object itself
    assert loop.config.controller.law.entry == "tests.user_controllers:pd_callable"
    r = loop.run(record_every=1)
    assert r.steps_completed == 0 and r.fell  # a joint PD does not walk
    t, u = r.t, r.u
    changes = int(np.sum(np.any(np.diff(u, axis=0) != 0, axis=1)))
    windows = int(t[-1] / 0.005) + 1  # its period attribute, 5 ms: one torque per window, not one per 1 ms step
    assert len(t) > 3 * windows and windows - 2 <= changes <= windows


def test_a_user_law_that_returns_garbage_fails_loud(gait):
    with pytest.raises(ValueError, match="4 finite torques"):
        build_closed_loop(gait, WalkConfig(steps=1, controller="tests.user_controllers:nan_callable")).run()
    with pytest.raises(ControllerDefinitionError, match="returned int"):
        build_closed_loop(gait, WalkConfig(steps=1, controller="tests.user_controllers:not_a_law"))
    with pytest.raises(ValueError, match="no attribute 'nosuch'"):
        WalkConfig(controller="tests.user_controllers:nosuch").controller.law.load()


def test_resolve_loads_a_policy_on_its_base():
    c, found = resolve(parse("rl:scale3"))
    assert isinstance(c.correction, HeldCorrection) and c.correction.source == "scale3" and found.base == "io"
    assert c.epsilon == found.epsilon and c.name == "rl"
    assert as_controller(c) is c and named_controller("io", torque_limit=45).torque_limit == 45


def _cli(flag, module, *args):
    """``python -m MODULE ARGS`` in this process (:func:`tests.conftest.run_cli`); the sweep's workers are
    processes of their own, which import the user's module by its path."""
    assert flag == "-m"
    return run_cli(module, *args, cwd=ROOT)


def test_the_command_lines_take_a_users_law(tmp_path):
    r = _cli("-m", "rabbit_hzd", "simulate", "--controller", "tests.user_controllers:io_copy", "--steps", "2",
             "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["controller"] == "tests.user_controllers:io_copy" and out["steps_completed"] == 2
    for bad, text in (("tests.user_controllers:nosuch", "has no attribute 'nosuch'"),
                      ("nosuchmodule_x:f", "cannot import module 'nosuchmodule_x'")):
        r = _cli("-m", "rabbit_hzd", "simulate", "--controller", bad, "--steps", "1")
        assert r.returncode == 2 and text in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = _cli("-m", "rabbit_hzd", "sweep", "--controllers", "io,tests.user_controllers:io_copy", "--scales", "1.5",
             "--steps", "2", "--workers", "2", "--quiet", "-o", str(tmp_path / "s.csv"))
    assert r.returncode == 0, r.stderr
    import csv

    rows = list(csv.DictReader(open(tmp_path / "s.csv")))
    by = {row["controller"]: row for row in rows}
    assert by["io"]["steps_walked"] == by["tests.user_controllers:io_copy"]["steps_walked"] == "2"
    assert float(by["io"]["peak_torque"]) == pytest.approx(float(by["tests.user_controllers:io_copy"]["peak_torque"]))
    r = _cli("-m", "poincare", "--controller", "tests.user_controllers:io_copy", "--scale", "1.5", "--json")
    assert r.returncode == 0, r.stderr
    ref = json.loads(_cli("-m", "poincare", "--controller", "io", "--scale", "1.5", "--json").stdout)
    key = "dominant_eigenvalue_magnitude"
    assert json.loads(r.stdout)[key] == pytest.approx(ref[key], abs=1e-6)


def test_the_controllers_command_lists_the_registry():
    r = _cli("-m", "rabbit_hzd", "controllers", "--json")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert isinstance(rows, list) and all({"name", "description"} <= set(row) for row in rows)
    names = {row["name"] for row in rows}
    assert set(NAMES) <= names and {"rl:POLICY", "clf-qp+rl:POLICY", "module:attribute", "rl:scale3"} <= names
    text = _cli("-m", "rabbit_hzd", "controllers").stdout
    assert all(n in text for n in NAMES)


# ----------------------------------------------------------------------- the environment's base, from the registry
def _episode(env, steps=30):
    obs, _ = env.reset(seed=0)
    out = [obs]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(np.zeros(20))
        out.append(np.concatenate([obs, [r, info["loss"]], info["u"]]))
        if term or trunc:
            break
    return out


def test_the_environment_takes_its_base_from_the_registry_and_a_users_law():
    from rl.rabbit_env import RabbitIOEnv

    kw = dict(gait="rl_trajectory1", scale=1.5, loss_scale=1.0, action_scale=np.ones(20))
    io = _episode(RabbitIOEnv(**kw))
    user = _episode(RabbitIOEnv(base="tests.user_controllers:io_copy", **kw))  # the IO law, as a user's FeedbackLaw
    assert len(io) == len(user) > 10
    np.testing.assert_allclose(np.concatenate(user[1:]), np.concatenate(io[1:]), rtol=0, atol=1e-8)
    card = _episode(RabbitIOEnv(base="adaptive-inertial-s2", **kw))
    named = _episode(RabbitIOEnv(base="adaptive-io-inertial-s2", **kw))  # the registry's name of the same base
    np.testing.assert_array_equal(np.concatenate(card[1:]), np.concatenate(named[1:]))
    pd = RabbitIOEnv(base="tests.user_controllers:pd_callable", **kw)
    obs, _ = pd.reset(seed=0)
    _, _, _, _, info = pd.step(np.zeros(20))
    np.testing.assert_allclose(info["u"], pd.loop.user[0](0.0, obs), atol=1e-9)  # the PD's torque, held
    # a correction on top of the user's base: beta adds to the user's torque
    a = np.zeros(20)
    a[16:] = 0.5
    pd.reset(seed=0)
    _, _, _, _, info2 = pd.step(a)
    assert np.allclose(info2["u"] - info["u"], 0.5 * pd.action_scale[16:], atol=1e-9)
    for bad, match in (("clf-qp", "base must be the IO law"), ("io@limit=4", "base must be the IO law"),
                       ("nosuch", "base must be one of")):
        with pytest.raises(ValueError, match=match):
            RabbitIOEnv(base=bad, **kw)
    with pytest.raises(ValueError, match="takes law 'io'"):
        RabbitIOEnv(base="tests.user_controllers:io_copy", law="clf-qp", **kw)


def test_the_family_measure_walks_a_users_controller_beside_the_references():
    """``rl quality P --plants N --against-controllers NAMES``: the same walks and 20-step measures as the
    references, from the same starts; io as a user's FeedbackLaw scores as the built-in io does."""
    from rl.family_quality import FamilyQualityConfig, family_quality

    cfg = FamilyQualityConfig(steps=3, perturbed=0, measure_steps=3, references=("oracle", "io"),
                              controllers=("tests.user_controllers:io_copy", "oracle@limit=150"))
    q = family_quality("family", plants=2, plant_seed=5, family="scale=1:1.6", config=cfg)
    for row in q["rows"]:
        c = row["controllers"]
        assert c["tests.user_controllers:io_copy"]["walked"] == c["io"]["walked"]
        mine = c["oracle@limit=150"]
        if c["oracle"]["walks"] and row["oracle_peak_torque"] <= 150:
            assert mine["peak_torque_ratio_oracle"] == pytest.approx(1.0, rel=1e-9)
        if mine["loss_ratio_exact"] is not None:
            assert mine["loss_ratio_exact"] < 1e-12  # the oracle linearizes exactly: ydd = v at every sample
    assert set(q["against_controllers"]) == {"tests.user_controllers:io_copy", "oracle@limit=150"}
    with pytest.raises(ValueError, match="is given twice or is a reference"):
        FamilyQualityConfig(controllers=("io",))
    with pytest.raises(ValueError, match="unknown base"):
        FamilyQualityConfig(controllers=("pid",))
