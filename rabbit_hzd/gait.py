r"""The :class:`Gait` container for one periodic HZD walking gait of RABBIT, and its JSON files.

A gait is produced by the trajectory optimizer and consumed by the simulator,
the controller and the Poincare analysis.  Conventions follow
``shared/rabbit-model-card.md``: state :math:`x = [q, \dot q] \in \mathbb{R}^{14}`
with :math:`q = [x, y, q_1, q_2, q_3, q_4, q_5]`, torques
:math:`u = [u_1, u_2, u_3, u_4]`, phase variable
:math:`\theta = q_5 + q_1 + q_3/2` and normalized phase
:math:`s = (\theta - \theta^+)/(\theta^- - \theta^+) \in [0, 1]`.  The virtual
constraints are :math:`q_{1..4} = h_d(s) = \sum_k \alpha_{:,k} b_{k,M}(s)`
(see :mod:`rabbit_hzd.bezier`).

File format (JSON, no pickle): a single object with ``"format":
"rabbit-hzd-gait"``, ``"schema_version": 1`` and one key per :class:`Gait`
field; arrays are nested lists of numbers, ``params`` is
:meth:`rabbit_hzd.params.RabbitParams.to_dict`, optional fields may be
``null`` or absent.  Floats are written with ``repr`` precision, so a
save/load round trip is exact.
"""
from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Union

import numpy as np

from .kinematics import NU, NX
from .params import RabbitParams

__all__ = [
    "GAIT_FORMAT",
    "SCHEMA_VERSION",
    "Gait",
    "GaitFileError",
    "MAX_GAIT_BYTES",
    "available_gaits",
    "load_gait",
]

GAIT_FORMAT = "rabbit-hzd-gait"
"""Value of the ``"format"`` key of a gait file."""
SCHEMA_VERSION = 1
"""The (only) supported ``"schema_version"`` of gait files."""
MAX_GAIT_BYTES = 16 * 2**20
"""Largest gait file read [bytes] (the shipped ones are about 20 kB; a bigger file is not a gait)."""

_N_STATE = NX
_N_INPUT = NU
_N_OUTPUT = NU  # one virtual constraint per actuated joint
_N_LAMBDA = 2  # stance contact force (x, y)
_X_TOL = 1e-8
_T_TOL = 1e-9
_SOLVER_KEYS = {"status": "str", "iterations": "int", "solve_seconds": "float", "constraint_violation": "float"}
_OPTIONAL = ("mid_t", "mid_x", "mid_u")
_DATA_PACKAGE = "rabbit_hzd"
_DATA_DIR = "data"

PathLike = Union[str, "os.PathLike[str]"]


class GaitFileError(ValueError):
    """A gait (file or dict) is malformed; the message names the file, the field, the expectation and the finding."""


class _FieldError(Exception):
    """Internal: a validation failure without the source prefix."""


# ----------------------------------------------------------------------
# validation helpers (shared by the constructor and from_dict)
# ----------------------------------------------------------------------
def _describe(value: Any) -> str:
    """Short description of a wrong value for error messages."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(value).__name__} {text}"


def _real(name: str, value: Any) -> float:
    """A finite real number (not a bool) as a float."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise _FieldError(f"field {name!r} must be a real number, got {_describe(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise _FieldError(f"field {name!r} must be finite, got {v!r}")
    return v


def _string(name: str, value: Any) -> str:
    """A str."""
    if not isinstance(value, str):
        raise _FieldError(f"field {name!r} must be a string, got {_describe(value)}")
    return value


def _array(name: str, value: Any, shape: tuple[int | None, ...], shape_text: str) -> np.ndarray:
    """A finite real float64 array of the given shape (``None`` = any length), returned read-only."""
    if isinstance(value, (str, bytes, Mapping)) or value is None:
        raise _FieldError(f"field {name!r} must be an array of shape {shape_text}, got {_describe(value)}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raise _FieldError(
            f"field {name!r} must be a rectangular array of shape {shape_text}, got a ragged nested list"
        ) from None
    if raw.dtype == object:
        raise _FieldError(
            f"field {name!r} must be a rectangular array of real numbers of shape {shape_text}, "
            f"got a ragged or non-numeric value"
        )
    if raw.dtype.kind not in "iuf":
        example = f" (e.g. {raw.ravel()[0].item()!r})" if raw.size else ""
        raise _FieldError(
            f"field {name!r} must be an array of real numbers of shape {shape_text}, "
            f"got elements of type {raw.dtype}{example}"
        )
    if raw.ndim != len(shape) or any(want is not None and got != want for got, want in zip(raw.shape, shape)):
        raise _FieldError(f"field {name!r} must have shape {shape_text}, got {raw.shape}")
    arr = np.array(raw, dtype=np.float64, copy=True)
    if not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise _FieldError(
            f"field {name!r} must contain only finite values, got {float(arr[bad])!r} at index "
            f"{bad if len(bad) != 1 else bad[0]}"
        )
    arr.flags.writeable = False
    return arr


def _json_value(name: str, value: Any) -> Any:
    """Deep-copy a JSON-compatible value into an immutable form (dict -> mappingproxy, list -> tuple)."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, numbers.Integral) and not isinstance(value, np.bool_):
        return int(value)
    if isinstance(value, numbers.Real) and not isinstance(value, np.bool_):
        v = float(value)
        if not math.isfinite(v):
            raise _FieldError(f"field {name!r} must contain only finite numbers, got {v!r}")
        return v
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise _FieldError(f"field {name!r} must have string keys, got key {_describe(k)}")
            out[k] = _json_value(f"{name}.{k}", v)
        return MappingProxyType(out)
    if isinstance(value, (list, tuple)):
        return tuple(_json_value(f"{name}[{i}]", v) for i, v in enumerate(value))
    if isinstance(value, np.ndarray):
        return _json_value(name, value.tolist())
    raise _FieldError(f"field {name!r} must hold JSON-compatible values (numbers, strings, lists, dicts, null), "
                      f"got {_describe(value)}")


def _thaw(value: Any) -> Any:
    """Inverse of :func:`_json_value`: plain dicts and lists for JSON output."""
    if isinstance(value, Mapping):
        return {k: _thaw(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    return value


def _solver(value: Any) -> Mapping[str, Any]:
    """The solver report: a dict with at least status, iterations, solve_seconds, constraint_violation."""
    if not isinstance(value, Mapping):
        raise _FieldError(f"field 'solver' must be a dict with keys {sorted(_SOLVER_KEYS)}, got {_describe(value)}")
    missing = [k for k in _SOLVER_KEYS if k not in value]
    if missing:
        raise _FieldError(f"field 'solver' must contain the keys {list(_SOLVER_KEYS)}, missing {missing}")
    checked = dict(value)
    status = value["status"]
    if not isinstance(status, str):
        raise _FieldError(f"field 'solver.status' must be a string, got {_describe(status)}")
    it = value["iterations"]
    if isinstance(it, (bool, np.bool_)) or not isinstance(it, numbers.Integral) or it < 0:
        raise _FieldError(f"field 'solver.iterations' must be a non-negative integer, got {_describe(it)}")
    for key in ("solve_seconds", "constraint_violation"):
        v = _real(f"solver.{key}", value[key])
        if v < 0:
            raise _FieldError(f"field 'solver.{key}' must be >= 0, got {v!r}")
        checked[key] = v
    checked["iterations"] = int(it)
    return _json_value("solver", checked)


def _validate(values: Mapping[str, Any]) -> dict[str, Any]:
    """Check and normalize all :class:`Gait` field values; raise :class:`_FieldError` on the first problem."""
    out: dict[str, Any] = {}
    for key in ("name", "description", "command"):
        out[key] = _string(key, values[key])

    params = values["params"]
    if not isinstance(params, RabbitParams):
        raise _FieldError(f"field 'params' must be a RabbitParams, got {_describe(params)}")
    out["params"] = params

    alpha = _array("alpha", values["alpha"], (_N_OUTPUT, None), "(4, M+1)")
    if alpha.shape[1] < 2:
        raise _FieldError(f"field 'alpha' must have shape (4, M+1) with M+1 >= 2 columns, got {alpha.shape}")
    out["alpha"] = alpha

    for key in ("theta_plus", "theta_minus", "duration", "step_length", "speed", "cost"):
        out[key] = _real(key, values[key])
    if not out["theta_minus"] > out["theta_plus"]:
        raise _FieldError(
            f"field 'theta_minus' must be greater than theta_plus (theta = q5 + q1 + q3/2 increases "
            f"during a step, and s = (theta - theta_plus)/(theta_minus - theta_plus)), got "
            f"theta_minus = {out['theta_minus']!r} and theta_plus = {out['theta_plus']!r}"
        )
    if out["duration"] <= 0:
        raise _FieldError(f"field 'duration' must be > 0 s, got {out['duration']!r}")

    out["x_plus"] = _array("x_plus", values["x_plus"], (_N_STATE,), "(14,)")

    t = _array("nodes_t", values["nodes_t"], (None,), "(N,)")
    n = t.shape[0]
    if n < 2:
        raise _FieldError(f"field 'nodes_t' must have N >= 2 nodes, got shape {t.shape}")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        raise _FieldError(
            f"field 'nodes_t' must be strictly increasing, got nodes_t[{k}] = {float(t[k])!r} and "
            f"nodes_t[{k + 1}] = {float(t[k + 1])!r}"
        )
    if abs(t[0]) > _T_TOL:
        raise _FieldError(f"field 'nodes_t' must start at 0 (tolerance {_T_TOL:g}), got nodes_t[0] = {float(t[0])!r}")
    if abs(t[-1] - out["duration"]) > _T_TOL:
        raise _FieldError(
            f"field 'nodes_t' must end at duration = {out['duration']!r} (tolerance {_T_TOL:g}), "
            f"got nodes_t[-1] = {float(t[-1])!r}"
        )
    out["nodes_t"] = t
    for key, width in (("nodes_x", _N_STATE), ("nodes_u", _N_INPUT), ("nodes_lambda", _N_LAMBDA)):
        out[key] = _array(key, values[key], (n, width), f"(N, {width}) with N = {n} (from nodes_t)")

    present = [k for k in _OPTIONAL if values.get(k) is not None]
    if present and len(present) != len(_OPTIONAL):
        absent = [k for k in _OPTIONAL if k not in present]
        raise _FieldError(
            f"fields {list(_OPTIONAL)} (Hermite-Simpson midpoints) must be given together or all be null; "
            f"got {present} but not {absent}"
        )
    if present:
        mt = _array("mid_t", values["mid_t"], (n - 1,), f"(N-1,) with N = {n} (from nodes_t)")
        inside = (mt > t[:-1]) & (mt < t[1:])
        if not np.all(inside):
            k = int(np.argmin(inside))
            raise _FieldError(
                f"field 'mid_t' must lie strictly between consecutive nodes_t, got mid_t[{k}] = {float(mt[k])!r} "
                f"outside ({float(t[k])!r}, {float(t[k + 1])!r})"
            )
        out["mid_t"] = mt
        out["mid_x"] = _array("mid_x", values["mid_x"], (n - 1, _N_STATE), f"(N-1, 14) with N = {n} (from nodes_t)")
        out["mid_u"] = _array("mid_u", values["mid_u"], (n - 1, _N_INPUT), f"(N-1, 4) with N = {n} (from nodes_t)")
    else:
        out.update(mid_t=None, mid_x=None, mid_u=None)

    # consistency between fields
    if (out["duration"] > 0
            and abs(out["speed"] - out["step_length"] / out["duration"]) > 1e-9 * max(1.0, abs(out["speed"]))):
        raise _FieldError(
            f"field 'speed' must equal step_length / duration = {out['step_length'] / out['duration']!r}, "
            f"got {out['speed']!r}"
        )
    gap = float(np.abs(out["x_plus"] - out["nodes_x"][0]).max())
    if gap > _X_TOL:
        raise _FieldError(
            f"field 'x_plus' must equal nodes_x[0] (the step starts at the post-impact state; "
            f"tolerance {_X_TOL:g}), got a difference of {gap:.3g}"
        )

    out["solver"] = _solver(values["solver"])
    spec = values["spec"]
    if not isinstance(spec, Mapping):
        raise _FieldError(f"field 'spec' must be a dict (the optimizer request), got {_describe(spec)}")
    out["spec"] = _json_value("spec", spec)
    return out


# ----------------------------------------------------------------------
# the container
# ----------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, eq=False)
class Gait:
    r"""One periodic HZD walking gait of RABBIT (immutable).

    The step starts right after an impact at :math:`x^+` (``nodes_x[0]``) with
    :math:`\theta = \theta^+` and ends just before the next impact at
    :math:`x^-` (``nodes_x[-1]``) with :math:`\theta = \theta^-`.  The virtual
    constraints are :math:`q_{1..4} = h_d(s)`, the degree-:math:`M` Bezier
    polynomial with coefficients ``alpha`` in the phase
    :math:`s = (\theta - \theta^+)/(\theta^- - \theta^+)`.

    All arrays are read-only float64 copies; ``solver`` and ``spec`` are
    read-only mappings.  Construction validates everything and raises
    :class:`GaitFileError` on the first problem.  Equality compares all
    fields exactly (arrays with :func:`numpy.array_equal`).
    """

    name: str
    """Short identifier of the gait (the file stem for shipped gaits)."""
    description: str = ""
    """Free-text description of the gait."""
    params: RabbitParams
    """Model parameters the gait was optimized for."""
    alpha: np.ndarray
    """Bezier coefficients, shape (4, M+1) [rad]; rows are the outputs q1..q4, columns the coefficients."""
    theta_plus: float
    """Phase variable theta = q5 + q1 + q3/2 at the start of the step [rad]."""
    theta_minus: float
    """Phase variable theta at the end of the step, just before impact [rad]."""
    x_plus: np.ndarray
    """Post-impact state of the periodic orbit, shape (14,) [m, rad, m/s, rad/s]."""
    duration: float
    """Step duration [s]."""
    step_length: float
    """Step length: horizontal distance between the feet at impact [m]."""
    speed: float
    """Average forward walking speed, step_length / duration [m/s]."""
    nodes_t: np.ndarray
    """Collocation node times, shape (N,) [s]; strictly increasing from 0 to ``duration``."""
    nodes_x: np.ndarray
    """States at the nodes, shape (N, 14); first row is x_plus, last row the pre-impact state."""
    nodes_u: np.ndarray
    """Joint torques at the nodes, shape (N, 4) [N m]."""
    nodes_lambda: np.ndarray
    """Stance-foot contact forces [F_x, F_y] at the nodes, shape (N, 2) [N]."""
    mid_t: np.ndarray | None = None
    """Hermite-Simpson midpoint times, shape (N-1,) [s], or None."""
    mid_x: np.ndarray | None = None
    """States at the Hermite-Simpson midpoints, shape (N-1, 14), or None."""
    mid_u: np.ndarray | None = None
    """Torques at the Hermite-Simpson midpoints, shape (N-1, 4) [N m], or None."""
    cost: float
    """Optimal value of the optimizer's cost function."""
    solver: Mapping[str, Any]
    """Solver report: at least status (str), iterations (int), solve_seconds (float), constraint_violation (float)."""
    command: str = ""
    """Command line that produced the gait."""
    spec: Mapping[str, Any] = field(default_factory=dict)
    """The optimization request (speed, step_length, max_hip_height, torque_limit, degree, nodes, ...; values may
    be None)."""

    def __post_init__(self) -> None:
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        try:
            checked = _validate(values)
        except _FieldError as exc:
            raise GaitFileError(f"Gait: {exc}") from None
        for key, value in checked.items():
            object.__setattr__(self, key, value)

    # ------------------------------------------------------------------
    # derived quantities
    # ------------------------------------------------------------------
    @property
    def degree(self) -> int:
        """Degree M of the Bezier virtual constraints (``alpha.shape[1] - 1``)."""
        return int(self.alpha.shape[1] - 1)

    @property
    def n_nodes(self) -> int:
        """Number N of collocation nodes."""
        return int(self.nodes_t.shape[0])

    @property
    def x_minus(self) -> np.ndarray:
        """Pre-impact state at the end of the step, ``nodes_x[-1]``, shape (14,) (read-only)."""
        return self.nodes_x[-1]

    @property
    def peak_torque(self) -> float:
        """Largest absolute joint torque over the nodes and midpoints, max |u_i| [N m]."""
        peak = float(np.max(np.abs(self.nodes_u)))
        if self.mid_u is not None:
            peak = max(peak, float(np.max(np.abs(self.mid_u))))
        return peak

    @property
    def torque_cost(self) -> float:
        r"""The gait's own integrated squared torque per step length, :math:`\frac1L\int_0^T |u|^2 dt`
        [N^2 m s] (Simpson over nodes and midpoints, else trapezoids): the optimizer's objective for one model;
        a family gait's ``cost`` is the mean over its plants instead."""
        sq = np.sum(self.nodes_u ** 2, axis=1)
        if self.mid_u is not None:
            h = np.diff(self.nodes_t)
            total = float(np.sum(h / 6 * (sq[:-1] + 4 * np.sum(self.mid_u ** 2, axis=1) + sq[1:])))
        else:
            total = float(np.trapezoid(sq, self.nodes_t))
        return total / self.step_length

    @property
    def cost_of_transport(self) -> float:
        r"""Mechanical cost of transport of one step, :math:`\frac{1}{m g L}\int_0^T \sum_i |u_i \dot q_{a,i}|\,dt`
        (dimensionless; m the model's total mass, L the step length): Simpson's rule over nodes and midpoints,
        the trapezoidal rule over the nodes when the file has no midpoints."""
        from .kinematics import IQ1, NQ, NU

        def power(x, u):
            return np.sum(np.abs(u * x[:, NQ + IQ1:NQ + IQ1 + NU]), axis=1)

        p_nodes = power(self.nodes_x, self.nodes_u)
        if self.mid_x is not None and self.mid_u is not None:
            h = np.diff(self.nodes_t)
            work = float(np.sum(h / 6 * (p_nodes[:-1] + 4 * power(self.mid_x, self.mid_u) + p_nodes[1:])))
        else:
            work = float(np.trapezoid(p_nodes, self.nodes_t))
        return work / (self.params.total_mass * self.params.g * self.step_length)

    @property
    def max_hip_height(self) -> float:
        """Largest hip height y (state index 1) over the nodes and midpoints [m]."""
        top = float(np.max(self.nodes_x[:, 1]))
        if self.mid_x is not None:
            top = max(top, float(np.max(self.mid_x[:, 1])))
        return top

    def phase(self, theta: Any) -> Any:
        r"""Normalized phase :math:`s = (\theta - \theta^+)/(\theta^- - \theta^+)`.

        Parameters
        ----------
        theta : float, numpy.ndarray or casadi expression
            Phase variable :math:`\theta = q_5 + q_1 + q_3/2` [rad].

        Returns
        -------
        same kind as ``theta``
            Dimensionless phase (0 at the start, 1 at the end of the step).
        """
        return (theta - self.theta_plus) / (self.theta_minus - self.theta_plus)

    # ------------------------------------------------------------------
    # equality
    # ------------------------------------------------------------------
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Gait):
            return NotImplemented
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if a is None or b is None or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # copy/deepcopy (and in-process transport) go through the validated dict form,
        # because the read-only mappings of ``solver`` and ``spec`` cannot be copied directly.
        return (_gait_from_dict, (self.to_dict(),))

    # ------------------------------------------------------------------
    # serialization
    # ------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible dict (the file format), the inverse of :meth:`from_dict`.

        Returns
        -------
        dict
            ``{"format": "rabbit-hzd-gait", "schema_version": 1, <field>: <value>, ...}``
            with arrays as nested lists of floats, ``params`` as
            :meth:`RabbitParams.to_dict`, and ``None`` for absent midpoints.
        """
        d: dict[str, Any] = {"format": GAIT_FORMAT, "schema_version": SCHEMA_VERSION}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, RabbitParams):
                v = v.to_dict()
            else:
                v = _thaw(v)
            d[f.name] = v
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str | None = None) -> Gait:
        """Build and validate a gait from its dict form (e.g. parsed JSON).

        Parameters
        ----------
        data : Mapping
            The dict written by :meth:`to_dict`.
        source : str, optional
            Name of the file the dict came from, used as the prefix of error messages.

        Returns
        -------
        Gait

        Raises
        ------
        GaitFileError
            Wrong format or schema version, a missing/unknown field, or a field
            with the wrong type, shape or value.  The message names ``source``,
            the field, what was expected and what was found.
        """
        prefix = f"{source}: " if source else "gait dict: "
        if not isinstance(data, Mapping):
            raise GaitFileError(f"{prefix}expected a JSON object (dict) describing a gait, got {_describe(data)}")
        fmt = data.get("format", None)
        if "format" not in data:
            raise GaitFileError(f"{prefix}field 'format' is missing (expected {GAIT_FORMAT!r})")
        if fmt != GAIT_FORMAT:
            raise GaitFileError(f"{prefix}field 'format' must be {GAIT_FORMAT!r}, got {fmt!r}")
        if "schema_version" not in data:
            raise GaitFileError(f"{prefix}field 'schema_version' is missing (supported version: {SCHEMA_VERSION})")
        ver = data["schema_version"]
        if isinstance(ver, bool) or ver != SCHEMA_VERSION:
            raise GaitFileError(
                f"{prefix}field 'schema_version' is {ver!r}, but only schema_version {SCHEMA_VERSION} is supported"
            )
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(names) - {"format", "schema_version"})
        if unknown:
            raise GaitFileError(f"{prefix}unknown field(s) {unknown}; valid fields: {names}")
        missing = [n for n in names if n not in data and n not in _OPTIONAL]
        if missing:
            raise GaitFileError(f"{prefix}field {missing[0]!r} is missing" +
                                (f" (also missing: {missing[1:]})" if len(missing) > 1 else ""))
        kwargs = {n: data.get(n) for n in names}
        p = kwargs["params"]
        if not isinstance(p, Mapping):
            raise GaitFileError(f"{prefix}field 'params' must be a dict of RabbitParams values, got {_describe(p)}")
        try:
            kwargs["params"] = RabbitParams.from_dict(p)
        except (TypeError, ValueError) as exc:
            raise GaitFileError(f"{prefix}field 'params' is not a valid RabbitParams: {exc}") from None
        try:
            checked = _validate(kwargs)
        except _FieldError as exc:
            raise GaitFileError(f"{prefix}{exc}") from None
        return cls(**checked)

    def save(self, path: PathLike) -> Path:
        """Write the gait as a JSON file (exact round trip with :meth:`load`).

        Parameters
        ----------
        path : str or os.PathLike
            Destination file (conventionally ``*.json``); overwritten if it exists.

        Returns
        -------
        pathlib.Path
            The path written.
        """
        p = Path(path)
        text = json.dumps(self.to_dict(), indent=1, allow_nan=False)
        from .files import write_text

        write_text(p, text + "\n")
        return p

    @classmethod
    def load(cls, path: PathLike) -> Gait:
        """Read and validate a gait JSON file written by :meth:`save`.

        Parameters
        ----------
        path : str or os.PathLike
            The JSON gait file.

        Returns
        -------
        Gait

        Raises
        ------
        GaitFileError
            Invalid JSON or an invalid gait; the message names the file.
        OSError
            The file cannot be read (e.g. :class:`FileNotFoundError`).
        """
        p = Path(path)
        if p.exists() and not p.is_file():
            raise GaitFileError(f"{p}: not a regular file (a gait is a JSON file)")
        if p.exists() and p.stat().st_size > MAX_GAIT_BYTES:
            raise GaitFileError(f"{p}: {p.stat().st_size} bytes, more than a gait file's {MAX_GAIT_BYTES} "
                                "(a gait is a few kB of JSON)")
        return cls._from_text(p.read_bytes(), str(p))

    @classmethod
    def _from_text(cls, raw: bytes, source: str) -> Gait:
        """Parse JSON bytes from ``source`` into a validated gait."""
        try:
            data = json.loads(raw.decode("utf-8"))
        except UnicodeDecodeError as exc:
            raise GaitFileError(f"{source}: not a UTF-8 text file ({exc})") from None
        except json.JSONDecodeError as exc:
            raise GaitFileError(f"{source}: invalid JSON: {exc}") from None
        return cls.from_dict(data, source=source)


def _gait_from_dict(data: Mapping[str, Any]) -> Gait:
    """Module-level reconstructor used by :meth:`Gait.__reduce__`."""
    return Gait.from_dict(data)


# ----------------------------------------------------------------------
# shipped gaits
# ----------------------------------------------------------------------
def _data_dir() -> Any:
    """The package data folder ``rabbit_hzd/data`` as an importlib.resources Traversable."""
    return resources.files(_DATA_PACKAGE).joinpath(_DATA_DIR)


def available_gaits() -> list[str]:
    """Names of the gaits shipped in ``rabbit_hzd/data/<name>.json``, sorted.

    Returns
    -------
    list of str
        Possibly empty.
    """
    folder = _data_dir()
    if not folder.is_dir():
        return []
    return sorted(
        entry.name[: -len(".json")]
        for entry in folder.iterdir()
        if entry.name.endswith(".json") and entry.is_file()
    )


def load_gait(name: PathLike) -> Gait:
    """Load a shipped gait by name, or a gait file by path (CLIs accept ``NAME|FILE``).

    Parameters
    ----------
    name : str or os.PathLike
        A name from :func:`available_gaits`, or a path to a JSON gait file
        (anything that is a path object, ends in ``.json`` or is an existing file).

    Returns
    -------
    Gait

    Raises
    ------
    ValueError
        Unknown gait name; the message lists :func:`available_gaits`.
    GaitFileError
        The file is not a valid gait.
    FileNotFoundError
        A ``.json`` path that does not exist.
    """
    if isinstance(name, os.PathLike):
        return Gait.load(name)
    if not isinstance(name, str):
        raise ValueError(f"gait must be a name from available_gaits() or a path to a .json file, got {_describe(name)}")
    if name.endswith(".json") or Path(name).is_file():
        return Gait.load(name)
    if os.path.exists(name):  # a device, a directory, a FIFO: not a gait file, nor a name
        raise GaitFileError(f"{name}: not a regular file (a gait is a JSON file, or a shipped name)")
    names = available_gaits()
    if name not in names:
        listing = ", ".join(names) if names else "none are shipped yet"
        raise ValueError(
            f"unknown gait {name!r}; available gaits: {listing} (or pass the path of a .json gait file)"
        )
    entry = _data_dir().joinpath(f"{name}.json")
    return Gait._from_text(entry.read_bytes(), f"{_DATA_PACKAGE}/{_DATA_DIR}/{name}.json")
