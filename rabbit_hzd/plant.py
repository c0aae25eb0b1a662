"""The simulated robot as a specification: how the plant differs from the controller's model.

The paper's only mismatch is one uniform scale of every link mass and inertia, for which the
exact correction is simply ``(s - 1) u_IO``. Real robots differ link by link. A
:class:`PlantSpec` is written once and accepted by every front end (``WalkConfig(plant=...)``,
``--plant`` on the command lines, sweeps, ``RabbitIO-v0(plant=...)``, policy cards):

=====================  ==============================================================  ========
field                  what it changes in :class:`~rabbit_hzd.params.RabbitParams`     default
=====================  ==============================================================  ========
``scale``              every link mass and inertia x s (the paper's mismatch)          1
``torso_scale``        the torso's mass and inertia x s (on top of ``scale``)          1
``femur_scale``        both femurs' masses and inertias x s                            1
``tibia_scale``        both tibias' masses and inertias x s                            1
``torso_com_shift``    torso COM moved along the torso by d [m] (+: towards the head)  0
``payload_mass``       a point mass m [kg] rigidly on the torso                        0
``payload_position``   its distance from the hip along the torso [m]                   0.625
``joint_damping``      unmodelled viscous friction -b dq_i at q1..q4 [N m s/rad]       0
``actuator_lag``       unmodelled first-order motor lag, time constant T [s]            0
=====================  ==============================================================  ========

Each is a change of the rigid-body parameters (the payload by the parallel-axis theorem: the
torso's mass m_t + m, COM (m_t c + m d) / (m_t + m), inertia I_t + m_t (c - c')^2 +
m (d - c')^2) or of the joint forces (the damping), so the *oracle* controller, built on the
plant's parameters, knows each exactly, and the exact correction of a learned controller
(u_IO on the plant's model minus u_IO on the nominal one) is defined for all of them.

The actuator lag is not a body parameter: the motors apply tau with dtau/dt = (clip(u) - tau)/T
(:class:`~rabbit_hzd.stance_field.StanceField`), four more states of the plant. No controller
here models it (the oracle knows the bodies, not the motors), and a correction alpha(x) v +
beta(x) cannot undo it (it would need the motor torques), so it has no exact correction; the
Poincaré section then holds the motors' torques too (:class:`poincare.PostImpactSection`).

Applied in the order of the table: the scales, then the COM shift, then the payload. The text
form (``--plant``) is ``key=value`` pairs separated by commas (or semicolons), e.g.
``torso_scale=1.5,joint_damping=2``, or the path of a JSON file holding one object.

A :class:`PlantFamily` is a set of plants, the robot one has when its parameters are known to
within ranges: per field a range ``low:high`` (uniform), a set ``a|b|c`` (each equally likely)
or a value, e.g. ``scale=1:4,femur_scale=0.6:1.4,actuator_lag=0|0.005`` (``--plant-family``);
:meth:`PlantFamily.sample` draws plants from it, reproducibly on every machine.  Plants are
data: the compiled libraries take the plant's parameters as run-time inputs, so a family of a
thousand plants compiles nothing after the first build of each structure (with and without a
lag).
"""
from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .params import RabbitParams

__all__ = ["PlantSpec", "parse_plant", "PlantFamily", "parse_plant_family", "PLANT_BOUNDS", "MIN_LAG"]


MIN_LAG = 1e-4
"""Shortest actuator lag of a plant [s] (0.1 ms; a family's lag drawn below it is 0, no lag)."""

PLANT_BOUNDS = {
    **{name: (1000.0, "a robot a thousand times heavier or lighter than its model is not a model-plant "
               "mismatch, and the dynamics' floating-point terms lose their digits beyond it")
       for name in ("scale", "torso_scale", "femur_scale", "tibia_scale")},
    "torso_com_shift": (10.0, "metres; the torso is 0.625 m long"),
    "payload_mass": (1e4, "kg; RABBIT weighs 32 kg"),
    "payload_position": (10.0, "metres from the hip; the torso is 0.625 m long"),
    "joint_damping": (1e4, "N m s/rad; a joint this stiff does not move"),
    "actuator_lag": (10.0, "seconds; a step lasts about 0.5 s"),
}
"""The largest magnitude of each :class:`PlantSpec` field (and why); scales are also bounded below
by their reciprocal's check, 1/1000."""


@dataclass(frozen=True)
class PlantSpec:
    """How the simulated robot differs from the gait's (the controller's) model."""

    scale: float = 1.0
    """Uniform scale of every link mass and inertia (the paper's mismatch)."""
    torso_scale: float = 1.0
    """Further scale of the torso's mass and inertia."""
    femur_scale: float = 1.0
    """Further scale of both femurs' masses and inertias."""
    tibia_scale: float = 1.0
    """Further scale of both tibias' masses and inertias."""
    torso_com_shift: float = 0.0
    """Shift of the torso's centre of mass along the torso [m] (+: towards the head)."""
    payload_mass: float = 0.0
    """A point mass carried rigidly on the torso [kg]."""
    payload_position: float = 0.625
    """The payload's distance from the hip along the torso [m] (default: at the head)."""
    joint_damping: float = 0.0
    """Unmodelled viscous friction at the four actuated joints [N m s/rad]."""
    actuator_lag: float = 0.0
    """Time constant of an unmodelled first-order lag of the motors' torques [s] (0: none)."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"PlantSpec.{f.name} must be a finite number, got {v!r}")
            if f.name.endswith("scale") and v <= 0:
                raise ValueError(f"PlantSpec.{f.name} must be positive (a factor, 1 = the model's), got {v!r}")
            if f.name.endswith("scale") and v < 1e-3:
                raise ValueError(f"PlantSpec.{f.name} = {v:g} is below 1/1000 (a robot a thousand times lighter "
                                 "than its model is not a model-plant mismatch)")
            if f.name in ("payload_mass", "joint_damping", "actuator_lag") and v < 0:
                raise ValueError(f"PlantSpec.{f.name} must be >= 0, got {v!r}")
            if f.name == "actuator_lag" and 0 < v < MIN_LAG:
                raise ValueError(f"PlantSpec.actuator_lag = {v:g} s is below {MIN_LAG:g} s, which a 1 kHz loop "
                                 "cannot tell from none (and RK4 would need steps shorter than it): give 0 for no lag")
            bound, why = PLANT_BOUNDS.get(f.name, (None, ""))
            if bound is not None and abs(v) > bound:
                raise ValueError(f"PlantSpec.{f.name} = {v:g} is beyond {bound:g} ({why})")
            object.__setattr__(self, f.name, float(v))

    @property
    def is_nominal(self) -> bool:
        """True when the plant is the model itself."""
        return self == PlantSpec()

    @property
    def has_exact_correction(self) -> bool:
        """True when u_IO on the plant's parameters is an exact correction (no actuator lag)."""
        return self.actuator_lag == 0.0

    def rk4_step(self, dt: float = 1e-3) -> float:
        """The RK4 step of this plant's walks [s]: ``dt``, or the actuator lag where that is shorter
        (RK4 needs a step no longer than the lag's time constant)."""
        lag = self.actuator_lag
        return float(lag) if 0 < lag < dt else float(dt)

    @property
    def is_uniform(self) -> bool:
        """True when the only change is the paper's uniform ``scale``."""
        return dataclasses.replace(self, scale=1.0).is_nominal

    def apply(self, base: RabbitParams) -> RabbitParams:
        """The plant's parameters: ``base`` (the gait's model) changed as this spec says.

        Raises ``ValueError`` naming the field when the result is not a physical body (e.g. a
        COM shift that moves the torso's COM behind the hip).
        """
        if self.is_nominal:
            return base
        if self.is_uniform:
            return base.scaled(self.scale)
        p = base.scaled(self.scale) if self.scale != 1.0 else base
        mt, It = p.m_torso * self.torso_scale, p.I_torso * self.torso_scale
        c = p.c_torso + self.torso_com_shift
        if c < 0:
            raise ValueError(f"PlantSpec.torso_com_shift = {self.torso_com_shift:g} m puts the torso's COM "
                             f"{-c:g} m behind the hip (the model's COM is {p.c_torso:g} m from it)")
        if self.payload_mass > 0:
            m, d = self.payload_mass, self.payload_position
            if d < 0:
                raise ValueError(f"PlantSpec.payload_position must be >= 0 (from the hip along the torso), "
                                 f"got {d!r}")
            c_new = (mt * c + m * d) / (mt + m)
            It = It + mt * (c - c_new) ** 2 + m * (d - c_new) ** 2
            mt, c = mt + m, c_new
        return dataclasses.replace(
            p, m_torso=mt, I_torso=It, c_torso=c,
            m_femur=p.m_femur * self.femur_scale, I_femur=p.I_femur * self.femur_scale,
            m_tibia=p.m_tibia * self.tibia_scale, I_tibia=p.I_tibia * self.tibia_scale,
            joint_damping=p.joint_damping + self.joint_damping)

    def changes(self) -> dict[str, float]:
        """The fields that differ from the nominal plant."""
        nominal = PlantSpec()
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) != getattr(nominal, f.name)}

    def describe(self) -> str:
        """Short text, e.g. ``'scale 3'`` or ``'torso_scale 1.5, joint_damping 2'`` (``'nominal'``)."""
        ch = self.changes()
        return ", ".join(f"{k} {v:g}" for k, v in ch.items()) if ch else "nominal"

    def text(self, scale: bool = True) -> str:
        """The canonical ``key=value,...`` form of the changes (``''`` for the nominal plant);
        :func:`parse_plant` reads it back. ``scale=False`` leaves the uniform scale out."""
        return ",".join(f"{k}={format(v, '.12g')}" for k, v in self.changes().items()
                        if scale or k != "scale")

    def to_dict(self) -> dict[str, float]:
        """Every field (JSON-safe), the inverse of :meth:`from_dict`."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PlantSpec:
        """Build from a mapping, naming unknown keys and the valid ones."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a plant specification must be an object of fields, got {type(data).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ValueError(f"unknown PlantSpec field(s) {unknown}; valid fields: {', '.join(names)}")
        return cls(**dict(data))


def parse_plant(text: str | Path | Mapping | PlantSpec | None, scale: float | None = None) -> PlantSpec:
    """A :class:`PlantSpec` from what a user writes: ``key=value,...``, a JSON file path, a
    mapping, a spec or None (nominal); ``scale`` (``--scale``) sets the uniform scale unless
    the spec gives one too (then it must agree).

    Raises ``ValueError`` naming the pair, the field or the file.
    """
    if text is None or isinstance(text, PlantSpec):
        spec = text or PlantSpec()
    elif isinstance(text, Mapping):
        spec = PlantSpec.from_dict(text)
    else:
        s = str(text).strip()
        if s.endswith(".json") or Path(s).is_file():
            spec = _from_json_file(Path(s), "plant file", PlantSpec.from_dict)
        else:
            fields: dict[str, float] = {}
            for pair in (p.strip() for p in s.replace(";", ",").split(",") if p.strip()):
                key, sep, value = pair.partition("=")
                if not sep:
                    raise ValueError(f"plant {pair!r}: write key=value (e.g. torso_scale=1.5)")
                if key.strip() in fields:
                    raise ValueError(f"plant {s!r} gives {key.strip()} twice: give each field once")
                try:
                    fields[key.strip()] = _plain_float(value)
                except ValueError:
                    raise ValueError(f"plant {pair!r}: {value.strip()!r} is not a number") from None
            spec = PlantSpec.from_dict(fields)
    if scale is not None and scale != 1.0:
        if spec.scale not in (1.0, float(scale)):
            raise ValueError(f"the plant's scale is given twice ({spec.scale:g} and --scale {scale:g}): give it once")
        spec = dataclasses.replace(spec, scale=float(scale))
    return spec


def _uniforms(seed: int):
    """Uniform doubles in [0, 1) from the raw 64-bit stream of PCG64(seed): the top 53 bits of each
    word.  The bit generator's stream is fixed by NumPy's stability policy (the transformations of
    ``Generator`` methods are not), so the draws are the same on every machine and version."""
    import numpy as np

    bits = np.random.PCG64(seed)
    while True:
        yield (int(bits.random_raw()) >> 11) * 2.0 ** -53


@dataclass(frozen=True)
class PlantFamily:
    """A family of plants: per :class:`PlantSpec` field a range, a set of values, or a value."""

    ranges: tuple[tuple[str, float, float], ...] = ()
    """``(field, low, high)``: the field drawn uniformly from [low, high]."""
    sets: tuple[tuple[str, tuple[float, ...]], ...] = ()
    """``(field, values)``: the field one of the values, each equally likely."""
    base: PlantSpec = PlantSpec()
    """The fields the family does not vary (the nominal plant's by default)."""

    def __post_init__(self) -> None:
        names = [f.name for f in dataclasses.fields(PlantSpec)]
        if not isinstance(self.base, PlantSpec):
            raise ValueError(f"PlantFamily.base must be a PlantSpec, got {type(self.base).__name__}")
        ranges: list[tuple[str, float, float]] = []
        sets: list[tuple[str, tuple[float, ...]]] = []
        seen: set[str] = set()
        for entry in self.ranges:
            try:
                name, low, high = entry
            except (TypeError, ValueError):
                raise ValueError(f"PlantFamily.ranges entries are (field, low, high), got {entry!r}") from None
            ranges.append((self._field(name, names, seen), *self._bounds(name, low, high)))
        for pair in self.sets:
            try:
                name, values = pair
                values = tuple(values)
            except (TypeError, ValueError):
                raise ValueError(f"PlantFamily.sets entries are (field, values), got {pair!r}") from None
            name = self._field(name, names, seen)
            if not values:
                raise ValueError(f"plant family field {name}: give at least one value")
            sets.append((name, tuple(self._value(name, v) for v in values)))
        fixed = set(self.base.changes()) & seen
        if fixed:
            raise ValueError(f"plant family: {', '.join(sorted(fixed))} is both varied and fixed (in base): give it "
                             "once")
        order = {n: i for i, n in enumerate(names)}
        object.__setattr__(self, "ranges", tuple(sorted(ranges, key=lambda r: order[r[0]])))
        object.__setattr__(self, "sets", tuple(sorted(sets, key=lambda r: order[r[0]])))

    @staticmethod
    def _field(name, names, seen) -> str:
        if name not in names:
            raise ValueError(f"unknown plant family field {name!r}; valid fields: {', '.join(names)}")
        if name in seen:
            raise ValueError(f"plant family gives {name} twice: give each field once")
        seen.add(name)
        return name

    def _value(self, name: str, v) -> float:
        """v as a valid value of the field (PlantSpec's own check names the field)."""
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"plant family field {name}: {v!r} is not a number")
        try:
            dataclasses.replace(self.base, **{name: float(v)})
        except ValueError as e:
            raise ValueError(f"plant family field {name} = {v!r}: {e}") from None
        return float(v)

    def _bounds(self, name: str, low, high) -> tuple[float, float]:
        lo, hi = self._value(name, low), self._value(name, high)
        if not lo <= hi:
            raise ValueError(f"plant family field {name}: the range {lo:g}:{hi:g} is empty (write low:high)")
        return lo, hi

    @property
    def varied(self) -> tuple[str, ...]:
        """The fields the family varies, in :class:`PlantSpec` order."""
        names = {r[0] for r in self.ranges} | {s[0] for s in self.sets}
        return tuple(f.name for f in dataclasses.fields(PlantSpec) if f.name in names)

    def sample(self, n: int, seed: int) -> list[PlantSpec]:
        """``n`` plants drawn with ``seed`` (a non-negative integer), the same on every machine.

        One uniform draw per varied field and plant, in :class:`PlantSpec` field order, from the
        raw PCG64 stream (:func:`_uniforms`): a range maps it to ``low + u (high - low)`` (an
        actuator lag below :data:`MIN_LAG` to 0), a set
        to its ``floor(u k)``-th value.
        """
        import numpy as np

        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"the number of plants must be a non-negative integer, got {n!r}")
        stream = self.stream(seed)
        return [next(stream) for _ in range(n)]

    def stream(self, seed: int):
        """The plants of :meth:`sample` one at a time, without end (``sample(n, seed)`` is its first
        n): e.g. one plant per episode of an environment."""
        import numpy as np

        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"the plant seed must be a non-negative integer, got {seed!r}")
        return self._stream(int(seed))

    def _stream(self, seed: int):
        law: dict[str, tuple[Any, ...]] = {name: ("range", lo, hi) for name, lo, hi in self.ranges}
        law.update({name: ("set", values) for name, values in self.sets})
        draws = _uniforms(seed)
        while True:
            fields: dict[str, Any] = {}
            for name in self.varied:
                u = next(draws)
                kind, *args = law[name]
                if kind == "range":
                    lo, hi = args
                    fields[name] = lo + u * (hi - lo)
                    if name == "actuator_lag" and fields[name] < MIN_LAG:
                        fields[name] = 0.0  # below what a 1 kHz loop can tell from none (PlantSpec refuses it)
                else:
                    (values,) = args
                    fields[name] = values[min(int(u * len(values)), len(values) - 1)]
            yield dataclasses.replace(self.base, **fields)

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``{field: value | [low, high] | {"set": [values]}}`` (fixed fields that differ
        from the nominal plant, then the varied ones); the inverse of :meth:`from_dict`."""
        out: dict[str, Any] = dict(self.base.changes())
        for name, lo, hi in self.ranges:
            out[name] = [lo, hi]
        for name, values in self.sets:
            out[name] = {"set": list(values)}
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PlantFamily:
        """Build from the JSON form, naming a bad field and what to write instead."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a plant family must be an object of fields, got {type(data).__name__}")
        fixed, ranges, sets = {}, [], []
        for name, v in data.items():
            if isinstance(v, Mapping):
                if set(v) != {"set"} or not isinstance(v["set"], (list, tuple)):
                    raise ValueError(f"plant family field {name}: write {{\"set\": [values]}}, got {v!r}")
                sets.append((name, tuple(v["set"])))
            elif isinstance(v, (list, tuple)):
                if len(v) != 2:
                    raise ValueError(f"plant family field {name}: a range is [low, high], got {v!r}")
                ranges.append((name, v[0], v[1]))
            else:
                fixed[name] = v
        varied = {r[0] for r in ranges} | {s[0] for s in sets}
        base = PlantSpec.from_dict({k: v for k, v in fixed.items() if k not in varied})
        return cls(ranges=tuple(ranges), sets=tuple(sets), base=base)

    def text(self) -> str:
        """The canonical text form (``field=low:high``, ``field=a|b``, ``field=value``), read back by
        :func:`parse_plant_family`."""
        g = repr  # exact: the text rebuilds the same family
        parts = [f"{k}={g(v)}" for k, v in self.base.changes().items()]
        parts += [f"{n}={g(lo)}:{g(hi)}" for n, lo, hi in self.ranges]
        parts += [f"{n}=" + "|".join(g(v) for v in values) for n, values in self.sets]
        return ",".join(parts)

    def describe(self) -> str:
        """Short text of the family, e.g. ``'scale 1-4, femur_scale 0.6-1.4'``."""
        parts = [f"{n} {lo:g}-{hi:g}" for n, lo, hi in self.ranges]
        parts += [f"{n} in {{{', '.join(format(v, 'g') for v in values)}}}" for n, values in self.sets]
        parts += [f"{k} {v:g}" for k, v in self.base.changes().items()]
        return ", ".join(parts) if parts else "the nominal plant"


def parse_plant_family(text: str | Path | Mapping | PlantFamily) -> PlantFamily:
    """A :class:`PlantFamily` from ``field=low:high|a|b|value,...``, a JSON file, a mapping or a family.

    Raises ``ValueError`` naming the pair, the field or the file.
    """
    if isinstance(text, PlantFamily):
        return text
    if isinstance(text, Mapping):
        return PlantFamily.from_dict(text)
    s = str(text).strip()
    if s.endswith(".json") or Path(s).is_file():
        return _from_json_file(Path(s), "plant family file", PlantFamily.from_dict)
    if not s:
        raise ValueError("the plant family is empty: write field=low:high,... (e.g. scale=1:4)")
    data: dict[str, Any] = {}

    def number(pair, v):
        try:
            return _plain_float(v)
        except ValueError:
            raise ValueError(f"plant family {pair!r}: {v.strip()!r} is not a number") from None

    for pair in (p.strip() for p in s.replace(";", ",").split(",") if p.strip()):
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep:
            raise ValueError(f"plant family {pair!r}: write field=low:high, field=a|b or field=value")
        if key in data:
            raise ValueError(f"plant family {s!r} gives {key} twice: give each field once")
        if ":" in value:
            lo, _, hi = value.partition(":")
            data[key] = [number(pair, lo), number(pair, hi)]
        elif "|" in value:
            data[key] = {"set": [number(pair, v) for v in value.split("|")]}
        else:
            data[key] = number(pair, value)
    return PlantFamily.from_dict(data)


def _from_json_file(path: Path, what: str, build):
    """``build(object)`` of a JSON file, every failure a ValueError naming ``what`` and the path."""
    def pairs(items):  # a key given twice is refused, as in the text form (json keeps the last)
        seen = {}
        for k, v in items:
            if k in seen:
                raise ValueError(f"{what} {path} gives {k} twice: give each field once")
            seen[k] = v
        return seen

    try:
        data = json.loads(path.read_text(), object_pairs_hook=pairs)
    except OSError as e:
        raise ValueError(f"{what} {path}: {e.strerror or e}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{what} {path} is not JSON ({e})") from None
    try:
        return build(data)
    except ValueError as e:
        raise ValueError(f"{what} {path}: {e}") from None


def _plain_float(text: str) -> float:
    """float() of a plain decimal number (no digit separators '_', no 'inf'/'nan')."""
    t = text.strip()
    if "_" in t or not t:
        raise ValueError(t)
    v = float(t)
    if not math.isfinite(v):
        raise ValueError(t)
    return v
