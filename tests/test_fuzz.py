"""Property-based fuzzing of the input surfaces (issue 44): the plant, family and gait parsers, controller names,
the environment's arguments and ``--env-kwargs``.

Each surface is fed drawn strings, numbers and structures; the property is "a valid value or a ValueError (the
package's one-line errors are ValueErrors: PolicyError, GaitFileError, ControllerDefinitionError ...), never
another exception". The draws are derandomized (the same examples on every machine) and the whole file stays
within a few seconds.
"""
from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

SETTINGS = settings(derandomize=True, max_examples=60, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])

FIELDS = ["scale", "torso_scale", "femur_scale", "tibia_scale", "torso_com_shift", "payload_mass",
          "payload_position", "joint_damping", "actuator_lag", "mass", "", " ", "scale2"]
NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12),
                    st.sampled_from(["nan", "inf", "-inf", "1e308", "1e-320", "0", "-0", "1_0", "0x10", "", "1,2"]))


def _text_number(v) -> str:
    return v if isinstance(v, str) else repr(v)


def _only_value_errors(call):
    """Run ``call``; a ValueError is a clear refusal, anything else a defect."""
    try:
        return call()
    except ValueError:
        return None


PLANT_TEXT = st.one_of(
    st.text(max_size=40),
    st.lists(st.tuples(st.sampled_from(FIELDS), NUMBERS), max_size=4).map(
        lambda pairs: ",".join(f"{k}={_text_number(v)}" for k, v in pairs)),
)


@SETTINGS
@given(PLANT_TEXT)
def test_the_plant_parser_returns_a_plant_or_refuses(text):
    from rabbit_hzd.plant import PlantSpec, parse_plant

    spec = _only_value_errors(lambda: parse_plant(text))
    if spec is not None:
        assert isinstance(spec, PlantSpec)
        assert all(math.isfinite(getattr(spec, f)) for f in ("scale", "torso_scale", "payload_mass", "actuator_lag"))


FAMILY_TEXT = st.one_of(
    st.text(max_size=40),
    st.lists(st.tuples(st.sampled_from(FIELDS), NUMBERS, NUMBERS, st.sampled_from([":", "|", ""])), max_size=3).map(
        lambda items: ",".join(f"{k}={_text_number(a)}{sep}{_text_number(b) if sep else ''}"
                               for k, a, b, sep in items)),
)


@SETTINGS
@given(FAMILY_TEXT, st.integers(0, 3), st.integers(-5, 2**40))
def test_the_family_parser_and_its_draws_return_plants_or_refuse(text, n, seed):
    from rabbit_hzd.plant import PlantSpec, parse_plant_family

    family = _only_value_errors(lambda: parse_plant_family(text))
    if family is not None:
        plants = _only_value_errors(lambda: family.sample(n, seed))
        if plants is not None:
            assert len(plants) == n and all(isinstance(p, PlantSpec) for p in plants)


NAME = st.one_of(
    st.text(max_size=30),
    st.builds(lambda base, opts: base + ("@" + ",".join(f"{k}={_text_number(v)}" for k, v in opts) if opts else ""),
              st.sampled_from(["io", "oracle", "clf-qp", "adaptive-io", "rl:scale3", "clf-qp+rl:scale3-qp", "rl:",
                               "clf-qp+", "io+rl:nosuch", "adaptive-io-inertial-s2+rl:family", "x:y", ":", "@"]),
              st.lists(st.tuples(st.sampled_from(["limit", "epsilon", "a", "loss", "period", "qp.period",
                                                  "est.period", "qp.nosuch", "", "limit@"]), NUMBERS), max_size=3)),
)


@SETTINGS
@given(NAME)
def test_controller_names_parse_to_a_controller_that_round_trips_or_refuse(name):
    from rabbit_hzd.controllers import Controller, parse

    c = _only_value_errors(lambda: parse(name))
    if c is not None:
        assert isinstance(c, Controller) and parse(str(c)) == c


JSON_VALUE = st.recursive(st.one_of(st.none(), st.booleans(), st.floats(allow_nan=False, allow_infinity=False),
                                    st.integers(-10**6, 10**6), st.text(max_size=8)),
                          lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                  st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                          max_leaves=6)
GAIT_KEYS = ["format", "schema_version", "name", "params", "alpha", "theta_plus", "theta_minus", "x_plus", "duration",
             "nodes_t", "nodes_x", "nodes_u", "speed"]


@pytest.fixture(scope="module")
def nominal_gait_dict():
    from rabbit_hzd.gait import load_gait

    return load_gait("nominal").to_dict()


@settings(derandomize=True, max_examples=40, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.sampled_from(GAIT_KEYS), st.one_of(JSON_VALUE, st.just("drop")))
def test_the_gait_reader_returns_a_gait_or_names_the_field(nominal_gait_dict, key, value):
    """One field of a valid gait file replaced by a drawn JSON value (or dropped)."""
    from rabbit_hzd.gait import Gait

    d = json.loads(json.dumps(nominal_gait_dict))
    if value == "drop":
        d.pop(key, None)
    else:
        d[key] = value
    g = _only_value_errors(lambda: Gait.from_dict(d, source="fuzz.json"))
    if g is not None:
        assert isinstance(g, Gait)


ENV_KEYS = ["scale", "torque_limit", "epsilon", "a", "agent_period", "gait", "episode", "max_steps", "init_noise",
            "loss_metric", "plant", "plant_family", "base", "law", "action_map", "nosuch"]


@SETTINGS
@given(st.dictionaries(st.sampled_from(ENV_KEYS), JSON_VALUE, max_size=2))
def test_the_environments_arguments_make_a_config_or_refuse(kwargs):
    """RabbitIO-v0's keyword arguments (what --env-kwargs gives): a checked EnvConfig or a ValueError, before any
    simulator is built."""
    from rl.env_config import EnvConfig

    cfg = _only_value_errors(lambda: EnvConfig.of(kwargs))
    if cfg is not None:
        assert isinstance(cfg, EnvConfig)


@SETTINGS
@given(st.one_of(st.text(max_size=40), JSON_VALUE.map(json.dumps)))
def test_env_kwargs_text_is_a_json_object_or_refused(text):
    """``--env-kwargs TEXT`` as the CLI reads it: a JSON object checked by the DDPG config, or argparse's one-line
    refusal (an ArgumentTypeError: exit 2 naming the flag)."""
    import argparse

    from rl.__main__ import _json_object
    from rl.ddpg_config import DDPGConfig

    try:
        obj = _json_object(text)
    except argparse.ArgumentTypeError:
        obj = None
    if obj is not None:
        assert isinstance(obj, dict)
        _only_value_errors(lambda: DDPGConfig(env_kwargs=obj))
