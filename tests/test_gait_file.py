"""Tests of the Gait container and its JSON gait files (rabbit_hzd.gait)."""
from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rabbit_hzd.gait import Gait, GaitFileError, available_gaits, load_gait
from rabbit_hzd.params import RabbitParams


def make_gait(n: int = 21, degree: int = 5, mid: bool = True, seed: int = 0) -> Gait:
    """A synthetic, internally consistent gait (random numbers, no optimizer)."""
    rng = np.random.default_rng(seed)
    duration = 0.37 + 0.1 * rng.random()
    t = np.linspace(0.0, duration, n)
    x = rng.normal(size=(n, 14))
    x[:, 1] = 0.75 + 0.02 * rng.random(n)
    u = 30.0 * rng.normal(size=(n, 4))
    kwargs: dict[str, Any] = {}
    if mid:
        kwargs.update(
            mid_t=0.5 * (t[:-1] + t[1:]),
            mid_x=np.column_stack([rng.normal(size=(n - 1, 1)), 0.8 + 0.01 * rng.random((n - 1, 1)),
                                   rng.normal(size=(n - 1, 12))]),
            mid_u=40.0 * rng.normal(size=(n - 1, 4)),
        )
    step_length = 0.4 + 0.1 * rng.random()
    return Gait(
        name="synthetic",
        description="random but consistent test gait",
        params=RabbitParams().scaled(1.5),
        alpha=rng.normal(size=(4, degree + 1)),
        theta_plus=2.9 + 0.01 * rng.random(),
        theta_minus=3.4 + 0.01 * rng.random(),
        x_plus=x[0].copy(),
        duration=duration,
        step_length=step_length,
        speed=step_length / duration,
        nodes_t=t,
        nodes_x=x,
        nodes_u=u,
        nodes_lambda=rng.normal(size=(n, 2)),
        cost=float(rng.random() * 100),
        solver={"status": "Solve_Succeeded", "iterations": 123, "solve_seconds": 4.56,
                "constraint_violation": 1.2e-10, "extra": [1, 2.5, None]},
        command="bezier-gaits optimize --speed 0.8 --out x.json",
        spec={"speed": 0.8, "step_length": None, "max_hip_height": None, "torque_limit": 150.0,
              "degree": degree, "nodes": n},
        **kwargs,
    )


@pytest.fixture
def gait() -> Gait:
    return make_gait()


def _write(path: Path, data: Any) -> Path:
    path.write_text(json.dumps(data))
    return path


# ----------------------------------------------------------------------
# round trip and immutability
# ----------------------------------------------------------------------
@pytest.mark.parametrize("mid", [True, False])
def test_round_trip_exact(tmp_path: Path, mid: bool) -> None:
    g = make_gait(mid=mid, seed=3)
    path = g.save(tmp_path / "gait.json")
    h = Gait.load(path)
    for f in dataclasses.fields(Gait):
        a, b = getattr(g, f.name), getattr(h, f.name)
        if isinstance(a, np.ndarray):
            assert isinstance(b, np.ndarray) and b.dtype == np.float64
            assert np.array_equal(a, b), f.name
        else:
            assert a == b, f.name
    assert g == h
    assert h.to_dict() == g.to_dict()
    assert json.loads(path.read_text())["schema_version"] == 1
    assert json.loads(path.read_text())["format"] == "rabbit-hzd-gait"
    if not mid:
        assert h.mid_t is None and h.mid_x is None and h.mid_u is None


def test_dict_round_trip_is_json(gait: Gait) -> None:
    d = gait.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert Gait.from_dict(json.loads(text)) == gait
    assert isinstance(d["solver"], dict) and isinstance(d["spec"], dict)


def test_arrays_read_only(gait: Gait) -> None:
    for name in ("alpha", "x_plus", "nodes_t", "nodes_x", "nodes_u", "nodes_lambda", "mid_t", "mid_x", "mid_u"):
        arr = getattr(gait, name)
        assert not arr.flags.writeable, name
        with pytest.raises(ValueError):
            arr[...] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        gait.speed = 2.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        gait.spec["speed"] = 3.0  # type: ignore[index]


def test_constructor_copies_inputs() -> None:
    alpha = np.zeros((4, 6))
    g = dataclasses.replace(make_gait(), alpha=alpha)
    alpha[0, 0] = 1.0
    assert g.alpha[0, 0] == 0.0


def test_copy(gait: Gait) -> None:
    import copy

    for c in (copy.copy(gait), copy.deepcopy(gait)):
        assert c == gait and c is not gait
        assert not c.nodes_x.flags.writeable


def test_properties(gait: Gait) -> None:
    assert gait.degree == 5
    assert gait.n_nodes == 21
    assert np.array_equal(gait.x_minus, gait.nodes_x[-1])
    assert gait.peak_torque == max(np.abs(gait.nodes_u).max(), np.abs(gait.mid_u).max())
    assert gait.max_hip_height == max(gait.nodes_x[:, 1].max(), gait.mid_x[:, 1].max())
    no_mid = make_gait(mid=False)
    assert no_mid.peak_torque == np.abs(no_mid.nodes_u).max()
    assert no_mid.max_hip_height == no_mid.nodes_x[:, 1].max()
    assert gait.phase(gait.theta_plus) == 0.0
    assert gait.phase(gait.theta_minus) == pytest.approx(1.0)


def test_constructor_validates() -> None:
    with pytest.raises(GaitFileError, match="nodes_u"):
        dataclasses.replace(make_gait(), nodes_u=np.zeros((21, 3)))
    with pytest.raises(GaitFileError, match="theta_minus"):
        g = make_gait()
        dataclasses.replace(g, theta_minus=g.theta_plus)


# ----------------------------------------------------------------------
# malformed files
# ----------------------------------------------------------------------
def _mutated(gait: Gait, fn: Callable[[dict], None]) -> dict:
    d = gait.to_dict()
    fn(d)
    return d


def _set(key: str, value: Any) -> Callable[[dict], None]:
    def fn(d: dict) -> None:
        d[key] = value
    return fn


def _del(key: str) -> Callable[[dict], None]:
    def fn(d: dict) -> None:
        del d[key]
    return fn


def _nan_at(key: str, i: int, j: int) -> Callable[[dict], None]:
    def fn(d: dict) -> None:
        d[key][i][j] = float("nan")
    return fn


def _nodes_t_repeat(d: dict) -> None:
    d["nodes_t"][5] = d["nodes_t"][4]


def _nodes_x_13(d: dict) -> None:
    d["nodes_x"] = [row[:13] for row in d["nodes_x"]]


CASES = [
    ("missing field", _del("nodes_u"), ["nodes_u", "missing"]),
    ("missing params", _del("params"), ["params", "missing"]),
    ("wrong shape", _nodes_x_13, ["nodes_x", "(N, 14)", "N = 21", "(21, 13)"]),
    ("alpha 3 rows", lambda d: d.__setitem__("alpha", d["alpha"][:3]), ["alpha", "(4, M+1)"]),
    ("alpha 1 column", lambda d: d.__setitem__("alpha", [r[:1] for r in d["alpha"]]), ["alpha", "M+1 >= 2"]),
    ("x_plus shape", lambda d: d.__setitem__("x_plus", d["x_plus"][:7]), ["x_plus", "(14,)", "(7,)"]),
    ("nodes_lambda N", lambda d: d.__setitem__("nodes_lambda", d["nodes_lambda"][:-1]), ["nodes_lambda", "N = 21"]),
    ("mid_x N", lambda d: d.__setitem__("mid_x", d["mid_x"][:-1]), ["mid_x", "(N-1, 14)"]),
    ("mid partial", _set("mid_u", None), ["mid_u", "together"]),
    ("ragged", lambda d: d["nodes_x"][3].pop(), ["nodes_x", "ragged"]),
    ("NaN", _nan_at("nodes_x", 2, 3), ["nodes_x", "finite", "nan"]),
    ("NaN scalar", _set("duration", float("nan")), ["duration", "finite"]),
    ("non-increasing nodes_t", _nodes_t_repeat, ["nodes_t", "strictly increasing", "nodes_t[4]"]),
    ("nodes_t start", lambda d: d["nodes_t"].__setitem__(0, 1e-3), ["nodes_t", "start at 0"]),
    ("nodes_t end", _set("duration", 9.0), ["nodes_t", "end at duration"]),
    ("duration <= 0", _set("duration", -1.0), ["duration"]),
    ("theta equal", lambda d: d.__setitem__("theta_minus", d["theta_plus"]), ["theta_minus", "theta_plus"]),
    ("theta decreasing", lambda d: d.__setitem__("theta_minus", d["theta_plus"] - 0.5),
     ["theta_minus", "greater than theta_plus"]),
    ("speed inconsistent", _set("speed", 5.0), ["speed", "step_length / duration"]),
    ("x_plus off nodes_x[0]", lambda d: d["x_plus"].__setitem__(3, d["x_plus"][3] + 0.1),
     ["x_plus", "nodes_x[0]"]),
    ("bad schema_version", _set("schema_version", 2), ["schema_version", "2", "1"]),
    ("missing schema_version", _del("schema_version"), ["schema_version", "missing"]),
    ("wrong format", _set("format", "something-else"), ["format", "rabbit-hzd-gait", "something-else"]),
    ("unknown field", _set("bogus", 1), ["bogus", "unknown"]),
    ("wrong type str", _set("duration", "0.4"), ["duration", "real number", "str"]),
    ("wrong type bool", _set("cost", True), ["cost", "real number", "bool"]),
    ("wrong type name", _set("name", 3), ["name", "string", "int"]),
    ("array of strings", lambda d: d.__setitem__("x_plus", [str(v) for v in d["x_plus"]]), ["x_plus", "real numbers"]),
    ("array is number", _set("nodes_t", 3.0), ["nodes_t", "(N,)"]),
    ("params type", _set("params", [1, 2]), ["params", "dict"]),
    ("params bad value", lambda d: d["params"].__setitem__("m_torso", -1.0), ["params", "m_torso"]),
    ("params unknown key", lambda d: d["params"].__setitem__("m_foot", 1.0), ["params", "m_foot"]),
    ("solver missing key", lambda d: d["solver"].pop("iterations"), ["solver", "iterations"]),
    ("solver wrong type", lambda d: d["solver"].__setitem__("iterations", 1.5), ["solver.iterations", "integer"]),
    ("solver not dict", _set("solver", "ok"), ["solver", "dict"]),
    ("spec not dict", _set("spec", [1]), ["spec", "dict"]),
    ("spec NaN", lambda d: d["spec"].__setitem__("speed", float("nan")), ["spec.speed", "finite"]),
]


@pytest.mark.parametrize("label,mutate,needles", CASES, ids=[c[0] for c in CASES])
def test_malformed_file_rejected(tmp_path: Path, gait: Gait, label: str, mutate, needles: list[str]) -> None:
    path = tmp_path / "gait.json"
    path.write_text(json.dumps(_mutated(gait, mutate)))  # json writes NaN as NaN (parsed back by json)
    with pytest.raises(GaitFileError) as info:
        Gait.load(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    for needle in needles:
        assert needle in msg, f"{needle!r} not in {msg!r}"
    assert isinstance(info.value, ValueError)


def test_message_example(tmp_path: Path, gait: Gait) -> None:
    path = _write(tmp_path / "gait.json", _mutated(gait, _nodes_x_13))
    with pytest.raises(GaitFileError) as info:
        Gait.load(path)
    assert str(info.value) == (
        f"{path}: field 'nodes_x' must have shape (N, 14) with N = 21 (from nodes_t), got (21, 13)"
    )


@pytest.mark.parametrize("text", ["{not json", "", "[1, 2", '{"a": 1,}'])
def test_invalid_json(tmp_path: Path, text: str) -> None:
    path = tmp_path / "broken.json"
    path.write_text(text)
    with pytest.raises(GaitFileError, match="invalid JSON") as info:
        Gait.load(path)
    assert "broken.json" in str(info.value)


def test_not_an_object(tmp_path: Path) -> None:
    path = _write(tmp_path / "list.json", [1, 2, 3])
    with pytest.raises(GaitFileError, match="list.json"):
        Gait.load(path)


def test_optional_fields_may_be_absent(tmp_path: Path) -> None:
    g = make_gait(mid=False)
    d = g.to_dict()
    for key in ("mid_t", "mid_x", "mid_u"):
        del d[key]
    path = _write(tmp_path / "g.json", d)
    assert Gait.load(path) == g


def test_from_dict_without_source(gait: Gait) -> None:
    d = _mutated(gait, _del("cost"))
    with pytest.raises(GaitFileError, match="cost"):
        Gait.from_dict(d)


def test_no_pickle(tmp_path: Path, gait: Gait) -> None:
    text = gait.save(tmp_path / "g.json").read_text()
    json.loads(text)  # plain JSON
    assert "NaN" not in text and "Infinity" not in text


# ----------------------------------------------------------------------
# shipped gaits
# ----------------------------------------------------------------------
def test_available_gaits_sorted_list() -> None:
    names = available_gaits()
    assert isinstance(names, list)
    assert names == sorted(names)
    assert all(isinstance(n, str) and not n.endswith(".json") for n in names)


def test_load_gait_unknown_name_lists_available() -> None:
    with pytest.raises(ValueError) as info:
        load_gait("no-such-gait")
    msg = str(info.value)
    assert "no-such-gait" in msg
    assert "available" in msg
    for name in available_gaits():
        assert name in msg


def test_load_gait_path(tmp_path: Path, gait: Gait) -> None:
    path = gait.save(tmp_path / "mine.json")
    assert load_gait(path) == gait
    assert load_gait(str(path)) == gait
    other = gait.save(tmp_path / "no_suffix")
    assert load_gait(str(other)) == gait
    with pytest.raises(FileNotFoundError):
        load_gait(str(tmp_path / "missing.json"))


def test_shipped_gaits_load() -> None:
    from rabbit_hzd import RabbitModel

    for name in available_gaits():
        g = load_gait(name)
        assert g.name == name and g.n_nodes >= 2
        # a periodic orbit: the impact map takes the gait's x- to its x+
        np.testing.assert_allclose(RabbitModel(g.params).impact(g.x_minus), g.x_plus, atol=1e-8)


def test_lazy_package_attributes() -> None:
    import bezier_gaits

    assert bezier_gaits.Gait is Gait
    assert bezier_gaits.load_gait is load_gait
    assert bezier_gaits.available_gaits is available_gaits
