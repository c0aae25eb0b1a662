"""Robustness sweeps: many independent walking runs over a grid, on a process pool or on Ray.

A sweep is a list of :class:`SweepTask` (a grid point and a seed); :func:`run_task` walks one
and returns its row (:data:`ROW_FIELDS`); :func:`run_sweep` runs them on one process, a local
process pool or Ray, appends each row to a CSV file as it completes and, when that file
already holds some of the rows, skips them (an interrupted sweep resumes where it stopped).

Rows are deterministic functions of their task: the same grid gives the same rows on one
worker, on N workers and on Ray (only ``wall_seconds`` and the order of completion differ).
Each worker process builds the plant, the controller and the compiled closed loop once per
(gait, controller, scale, epsilon, a) and reuses them for every torque limit and seed
(:func:`_context`, a per-process cache).

A task's controller is a name (:mod:`rabbit_lab.controllers`: ``io``, ``oracle``, ``clf-qp``,
``clf-qp-oracle``, ``rl:NAME``);
each worker resolves it once into a :class:`~rabbit_hzd.controllers.Controller` (the policy
NAME is loaded in the worker, :func:`rl.policy.load_policy`).
"""
from __future__ import annotations

import csv
import itertools
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from rabbit_hzd.controller import check_psi_parameters

from .controllers import check_controller_name

__all__ = ["SweepTask", "ROW_FIELDS", "KEY_FIELDS", "LEGACY_ROW_FIELDS", "PLANT_ROW_FIELDS", "PLANT_COLUMNS",
           "plant_axis", "make_grid", "controller_name", "run_task", "run_sweep",
           "read_rows", "task_key", "chunks", "run_chunk", "parse_range", "parse_limits", "SweepFileError",
           "MAX_RUNS", "MAX_VALUES", "FIELD_ROW_FIELDS", "check_grid_file", "output_lock", "upgrade_legacy_file",
           "wilson_interval", "walk_rates", "disagreements"]

MAX_VALUES = 10_000
"""Most values one range (``start:stop:step``) may expand to."""

MAX_RUNS = 1_000_000
"""Most runs one sweep may hold (the count is in the refusal)."""

KEY_FIELDS = ("gait", "controller", "scale", "torque_limit", "epsilon", "a", "steps", "perturb",
              "seed", "plant")
"""The fields that identify a run (a grid point and a seed)."""

PLANT_COLUMNS = ("torso_scale", "femur_scale", "tibia_scale", "torso_com_shift", "payload_mass",
                 "payload_position", "joint_damping", "actuator_lag")
"""The plant's fields besides the scale (:class:`rabbit_hzd.plant.PlantSpec`), one column each."""

PLANT_ROW_FIELDS = KEY_FIELDS[:-1] + ("steps_walked", "stop_reason", "fell", "rms_tracking_error",
                                      "max_tracking_error", "peak_torque", "wall_seconds", "plant")
"""The columns of a sweep file written before the plant's field columns."""

FIELD_ROW_FIELDS = PLANT_ROW_FIELDS + PLANT_COLUMNS
"""The columns of a sweep file written before the ``engine`` column."""

ROW_FIELDS = FIELD_ROW_FIELDS + ("engine",)
"""Columns of a sweep file, in order (relied on outside the package; ``plant`` is the plant's
changes besides the scale, :meth:`rabbit_hzd.plant.PlantSpec.text`, empty for none; then the value
of each of its fields, :data:`PLANT_COLUMNS`; then the ``engine``, 'rigid' or 'mujoco', added last)."""

LEGACY_ROW_FIELDS = PLANT_ROW_FIELDS[:-1]
"""The columns of a sweep file written before the ``plant`` column."""

_HEADERS = (ROW_FIELDS, FIELD_ROW_FIELDS, PLANT_ROW_FIELDS, LEGACY_ROW_FIELDS)


class SweepFileError(ValueError):
    """A sweep file that cannot be resumed (other columns, other grid, unreadable)."""


@dataclass(frozen=True)
class SweepTask:
    """One run of a sweep: a grid point and a seed."""

    gait: str
    """Shipped gait name or gait file."""
    controller: str
    """'io' (original), 'oracle', or 'rl:NAME' (RL-enhanced with the policy NAME)."""
    scale: float
    """Plant mass/inertia scale."""
    torque_limit: float | None
    """Torque saturation [N m] (None: none)."""
    epsilon: float
    """psi_a epsilon [s]."""
    a: float = 0.9
    """psi_a exponent."""
    steps: int = 50
    """Steps to walk at most."""
    perturb: float | None = None
    """Std of the start perturbation on the joint angles [rad] and rates [rad/s] (None: from x+)."""
    seed: int = 0
    """Seed of the perturbation."""
    plant: str = ""
    """The plant's changes besides the scale (``key=value,...``, :mod:`rabbit_hzd.plant`; '' none)."""
    engine: str = "rigid"
    """The engine: 'rigid' (the package's hybrid model) or 'mujoco' (MuJoCo's defaults, rabbit_hzd.mujoco_sim)."""

    def key(self) -> str:
        """Canonical identity of the run (the same in memory and read back from a file)."""
        return task_key(asdict(self))


def _num(v: Any) -> str:
    if v is None or (isinstance(v, str) and v.strip().lower() in ("", "none")):
        return "none"
    return repr(float(v))


def task_key(fields: dict) -> str:
    """The key of a task or of a row (values as written in a file or as Python values)."""
    return "|".join([str(fields["gait"]), str(fields["controller"]), _num(fields["scale"]),
                     _num(fields["torque_limit"]), _num(fields["epsilon"]), _num(fields["a"]),
                     str(int(fields["steps"])), _num(fields["perturb"]), str(int(fields["seed"]))]
                    + ([str(fields["plant"])] if fields.get("plant") else [])
                    + ([f"engine={fields['engine']}"] if fields.get("engine", "rigid") != "rigid" else []))


def parse_range(text: str, name: str = "--scales") -> list[float]:
    """``'1:4:0.25'`` (start:stop:step, stop included) or ``'1,1.5,3'`` -> values.

    Refuses an empty list, non-finite values, duplicates and a range of more than
    :data:`MAX_VALUES` values, naming the flag.
    """
    usage = "use start:stop:step (step > 0, stop >= start) or a comma-separated list, e.g. 1:4:0.25 or 1,1.5,3"
    try:
        if ":" in text:
            start, stop, step = (float(v) for v in text.split(":"))
            if not all(math.isfinite(v) for v in (start, stop, step)) or not step > 0 or stop < start:
                raise ValueError
            n = int(math.floor((stop - start) / step + 1e-9)) + 1
            if n > MAX_VALUES:
                raise OverflowError(n)
            values = [round(start + k * step, 12) for k in range(n)]
        else:
            values = [float(v) for v in text.split(",") if v.strip()]
    except OverflowError as exc:
        raise ValueError(f"{name} {text!r} expands to {exc.args[0]} values, more than {MAX_VALUES}: "
                         "use a larger step") from None
    except ValueError:
        raise ValueError(f"{name} {text!r}: {usage}") from None
    if not values:
        raise ValueError(f"{name} {text!r} gives no values: {usage}")
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{name} {text!r}: values must be finite numbers")
    dup = sorted({v for v in values if values.count(v) > 1})
    if dup:
        raise ValueError(f"{name} {text!r} repeats {', '.join(f'{v:g}' for v in dup)}: give each value once")
    return values


def plant_axis(base: str | None, axis: str | None) -> list[str]:
    """The plants of a sweep: ``base`` (``--plant``, :func:`rabbit_hzd.plant.parse_plant` text or
    None) alone, or with one field swept, ``axis`` = ``FIELD=RANGE`` (``--plant-axis``, e.g.
    ``torso_scale=1:2:0.25`` or ``joint_damping=0,1,2``). Returns canonical plant texts."""
    import dataclasses

    from rabbit_hzd.plant import PlantSpec, parse_plant

    spec = parse_plant(base)
    if spec.scale != 1.0:
        raise ValueError("--plant: give the scale with --scales, not in the plant")
    if not axis:
        return [spec.text()]
    field_name, sep, values = axis.partition("=")
    field_name = field_name.strip()
    names = [f.name for f in dataclasses.fields(PlantSpec) if f.name != "scale"]
    if not sep or field_name not in names:
        raise ValueError(f"--plant-axis {axis!r}: write FIELD=RANGE with FIELD one of {', '.join(names)} "
                         "(the scale has --scales)")
    if field_name in spec.changes():
        raise ValueError(f"--plant-axis {field_name} and --plant {field_name}={getattr(spec, field_name):g}: "
                         "give the field once (the axis sweeps it)")
    out = []
    for v in parse_range(values, f"--plant-axis {field_name}"):
        try:
            out.append(dataclasses.replace(spec, **{field_name: v}).text())
        except ValueError as exc:
            raise ValueError(f"--plant-axis {field_name}={v:g}: {exc}") from None
    return out


def parse_limits(text: str) -> list[float | None]:
    """``'none,45,105'`` -> [None, 45.0, 105.0]."""
    out: list[float | None] = []
    for v in text.split(","):
        v = v.strip()
        if v.lower() == "none":
            out.append(None)
            continue
        try:
            f = float(v)
        except ValueError:
            raise ValueError(f"--torque-limits {text!r}: {v!r} is neither 'none' nor a number") from None
        if not (math.isfinite(f) and f > 0):
            raise ValueError(f"--torque-limits: {f:g} must be a positive finite number (or 'none')")
        out.append(f)
    if len(set(out)) != len(out):
        raise ValueError(f"--torque-limits {text!r} repeats a value: give each limit once")
    return out


def controller_name(controller) -> str:
    """The name a sweep's rows and worker processes use for a controller: a name (checked by the grammar),
    a :class:`~rabbit_hzd.controllers.Controller` or a user's factory (which must be importable,
    ``module:attribute``, so that a worker process can import it)."""
    from rabbit_hzd.controllers import as_controller

    c = as_controller(controller)
    if not c.nameable:
        raise ValueError(f"controller {c.name!r} has no name a worker process can read: define the factory at "
                         "the top level of an importable module (module:attribute), and hold corrections by policy")
    check_controller_name(str(c))
    return controller if isinstance(controller, str) else str(c)


def make_grid(gait: str, controllers: Sequence, scales: Sequence[float],
              torque_limits: Sequence[float | None], epsilons: Sequence[float], seeds: int = 1,
              steps: int = 50, perturb: float | None = None, a: float = 0.9,
              plants: Sequence[str] = ("",), family_plants: Sequence | None = None,
              engine: str = "rigid") -> list[SweepTask]:
    """Every combination, ordered so that consecutive tasks share a compiled closed loop.

    ``plants``: the plant changes besides the scale (:func:`rabbit_hzd.plant.parse_plant` text,
    a sweep axis; '' the model's plant). ``family_plants``: instead of ``scales`` x ``plants``,
    these plants (:class:`~rabbit_hzd.plant.PlantSpec`, e.g. ``PlantFamily.sample(n, seed)``),
    each with its own scale. Without ``perturb`` every seed would repeat the same run: ``seeds``
    must then be 1. ``engine``: one of :data:`rabbit_hzd.walking.ENGINES`.
    """
    from rabbit_hzd.walking import ENGINES

    if engine not in ENGINES:
        raise ValueError(f"--engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    from rabbit_hzd.plant import PlantSpec, parse_plant

    if family_plants is not None:
        if not family_plants:
            raise ValueError("the plant family gives no plant (--plants must be >= 1)")
        if not all(isinstance(p, PlantSpec) for p in family_plants):
            raise ValueError("family_plants must be PlantSpec values (PlantFamily.sample)")
        points = [(p.scale, p.text(scale=False)) for p in family_plants]
        if len(set(points)) != len(points):
            from rabbit_hzd.plant import MIN_LAG

            seen: dict = {}
            for i, pt in enumerate(points):
                if pt in seen:
                    break
                seen[pt] = i
            j, spec = seen[pt], family_plants[i]
            if spec.actuator_lag == 0.0:
                raise ValueError(f"the plant family draws plants {j} and {i} the same: a drawn actuator_lag below "
                                 f"{MIN_LAG:g} s is 0 (no lag), and the family varies nothing else; start the lag's "
                                 f"range at {MIN_LAG:g} (e.g. actuator_lag={MIN_LAG:g}:0.002), or sweep it with "
                                 "--plant-axis")
            raise ValueError(f"the plant family repeats a plant (plants {j} and {i}): give each once (a range, not a "
                             "set)")
        scales = sorted({s for s, _ in points})
    else:
        if not plants:
            raise ValueError("the plant axis gives no plant")
        canon = []
        for text in plants:
            spec = parse_plant(text)
            if spec.scale != 1.0:
                raise ValueError(f"plant {text!r}: give the scale with --scales, not in the plant")
            canon.append(spec.text())
        if len(set(canon)) != len(canon):
            raise ValueError("the plant axis repeats a plant: give each once")
        points = [(float(s), pl) for pl in canon for s in scales]  # (for the count)
    if not controllers:
        raise ValueError("--controllers gives no controller: use names of `python -m rabbit_hzd controllers`, "
                         "rl:POLICY or a user's law module:attribute, e.g. io,oracle")
    if len(set(controllers)) != len(controllers):
        raise ValueError(f"--controllers {','.join(controllers)} repeats a controller: give each once")
    for name, values in (("--scales", scales), ("--torque-limits", torque_limits), ("--epsilons", epsilons)):
        if not values:
            raise ValueError(f"{name} gives no values")
    if perturb is not None and not (math.isfinite(perturb) and perturb >= 0):
        raise ValueError(f"--perturb must be a non-negative finite number [rad, rad/s], got {perturb!r}")
    n = len(controllers) * len(points) * len(torque_limits) * len(epsilons) * seeds
    if n > MAX_RUNS:
        raise ValueError(f"the grid has {n} runs, more than {MAX_RUNS}: use coarser ranges or fewer seeds")
    controllers = [controller_name(c) for c in controllers]
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    if perturb is None and seeds != 1:
        raise ValueError("seeds > 1 needs a perturbation (--perturb SIGMA): from x+ every seed "
                         "repeats the same run")
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    from rabbit_hzd.walking import MAX_WALK_STEPS

    if steps > MAX_WALK_STEPS:
        raise ValueError(f"--steps {steps} is more than {MAX_WALK_STEPS} (about 14 hours of walking per run)")
    for s in scales:
        if not s > 0:
            raise ValueError(f"scale {s:g} must be positive")
    for e in epsilons:
        check_psi_parameters(e, a)
    if family_plants is None:  # plant, controller, scale, ...: consecutive tasks share a closed loop
        combos = ((pl, c, s, e, lim, seed) for pl, c, s, e, lim, seed in itertools.product(
            canon, controllers, scales, epsilons, torque_limits, range(seeds)))
    else:
        combos = ((pl, c, s, e, lim, seed) for (s, pl), c, e, lim, seed in itertools.product(
            points, controllers, epsilons, torque_limits, range(seeds)))
    return [SweepTask(gait, c, float(s), None if lim is None else float(lim), float(e), a, steps,
                      perturb, seed, pl, engine) for pl, c, s, e, lim, seed in combos]


@lru_cache(maxsize=64)
def _context(gait_name: str, controller: str, scale: float, epsilon: float, a: float, plant: str = "",
             engine: str = "rigid"):
    """Per-process cache: the :class:`~rabbit_hzd.walking.ClosedLoop` of a grid point."""
    from rabbit_hzd.plant import parse_plant
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    from .controllers import resolve

    gait = _checked_gait(gait_name)
    spec = resolve(controller, epsilon=epsilon, a=a).spec
    pl = parse_plant(plant, scale=scale)  # a lag shorter than the 1 ms step is stepped at the lag
    return build_closed_loop(gait, WalkConfig(controller=spec, plant=pl, dt=pl.rk4_step(), engine=engine))


@lru_cache(maxsize=16)
def _checked_gait(name: str):
    """Per-process cache: the gait, loaded and checked once (:func:`walking.gait_consistency`)."""
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.walking import gait_consistency

    gait = load_gait(name)
    failed = gait_consistency(gait)
    if failed:
        raise ValueError(f"gait {name!r} fails its consistency checks: {'; '.join(failed)}")
    return gait


def run_task(task: SweepTask) -> dict:
    """Walk one task and return its row (:data:`ROW_FIELDS`).

    The metrics are those of :func:`rabbit_hzd.walking.walk`: steps completed, stop reason,
    RMS in time and max of ||y|| over the run [rad], peak |u| that reached the plant [N m].
    """
    from dataclasses import replace

    t0 = time.perf_counter()
    loop = _context(task.gait, task.controller, float(task.scale), float(task.epsilon), float(task.a),
                    task.plant, task.engine)
    x0 = loop.gait.x_plus
    if task.perturb is not None:
        from rabbit_hzd.states import perturb_post_impact
        x0 = perturb_post_impact(loop.plant, loop.gait.x_plus, task.perturb,
                                 np.random.default_rng(task.seed))
    from rabbit_hzd.controllers import TorqueLimit

    spec = replace(loop.config.controller, limit=TorqueLimit(task.torque_limit))
    res = loop.run(x0, steps=task.steps, **loop.run_kwargs(spec))
    rep = loop.report(res, steps=task.steps, controller=spec)
    row = asdict(task)
    row.update({k: getattr(loop.config.plant, k) for k in PLANT_COLUMNS})
    row.update(steps_walked=int(res.steps_completed), stop_reason=res.stop_reason,
               fell=bool(res.fell), rms_tracking_error=rep.tracking_error_over(task.steps),
               max_tracking_error=rep.max_tracking_error, peak_torque=rep.peak_torque,
               wall_seconds=time.perf_counter() - t0)
    return row


def _format(row: dict) -> dict:
    out = {}
    for k in ROW_FIELDS:
        v = row[k]
        if v is None:
            out[k] = "none"
        elif isinstance(v, float):
            out[k] = repr(v)
        else:
            out[k] = str(v)
    return out


def read_rows(path: str | Path, repair: bool = True) -> list[dict]:
    """The rows of a sweep CSV file (strings), checked.

    A file of :data:`LEGACY_ROW_FIELDS` (before the ``plant`` column) is read with ``plant`` empty,
    one of :data:`PLANT_ROW_FIELDS` (before the field columns) with the fields of its ``plant``.
    A file whose header is none of these, that is not text, or with a damaged row
    (wrong number of fields, a non-numeric number) is refused with :class:`SweepFileError`
    *before* anything is changed; only then, with ``repair``, is a partly written last line (an
    interrupted write) dropped from the file.
    """
    path = Path(path)
    if not path.exists() or path.stat().st_size == 0:
        return []
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SweepFileError(f"{path} is not a text file (a sweep's CSV): write to another -o") from None
    header = text.split("\n", 1)[0].rstrip("\r")
    columns = tuple(header.split(","))
    if columns not in _HEADERS:
        raise SweepFileError(f"{path}: its first line {header[:120]!r} is not a sweep file's header "
                             f"{','.join(ROW_FIELDS)}; write to another -o")
    complete = text if text.endswith("\n") else text[:text.rfind("\n") + 1]
    rows = list(csv.DictReader(complete.splitlines()))
    if columns != ROW_FIELDS:  # an older file: the missing columns from what it holds
        from rabbit_hzd.plant import parse_plant

        for r in rows:
            if None in r or any(v is None for v in r.values()):
                continue  # damaged: refused below
            r["engine"] = "rigid"  # (every run before the engine column was)
            if columns == FIELD_ROW_FIELDS:
                continue
            if columns == LEGACY_ROW_FIELDS:  # every run of such a file was on the model's plant
                r["plant"] = ""
            try:
                spec = parse_plant(r["plant"])
            except ValueError:
                continue  # the key check refuses it as another grid's
            r.update({k: repr(getattr(spec, k)) for k in PLANT_COLUMNS})
    numeric = ("scale", "epsilon", "a", "steps", "seed", "steps_walked", "wall_seconds")
    for i, r in enumerate(rows, start=2):
        if None in r or any(v is None for v in r.values()):
            raise SweepFileError(f"{path}: line {i} has {len([v for v in r.values() if v is not None])} "
                                 f"fields, not {len(columns)}: the file is damaged; "
                                 "repair or delete that line")
        for k in numeric:
            try:
                float(r[k])
            except ValueError:
                raise SweepFileError(f"{path}: line {i}: {k} {r[k]!r} is not a number: the file is damaged; "
                                     "repair or delete that line") from None
    if repair and complete != text:  # interrupted while writing a row: that row is not kept
        path.write_text(complete)
    return rows


def upgrade_legacy_file(path: str | Path) -> bool:
    """Rewrite a sweep file of an older header (:data:`LEGACY_ROW_FIELDS`, :data:`PLANT_ROW_FIELDS`)
    with every column of :data:`ROW_FIELDS` (the plant and its fields from what the row holds),
    atomically, so that a sweep can append to it; True if it did. Every row is kept (a torn last
    line is dropped, as :func:`read_rows` does)."""
    import os

    path = Path(path)
    if not path.exists() or path.stat().st_size == 0:
        return False
    header = path.read_text(errors="replace").split("\n", 1)[0].rstrip("\r")
    if tuple(header.split(",")) not in _HEADERS[1:]:
        return False
    rows = read_rows(path, repair=False)
    tmp = path.with_name(path.name + ".upgrade")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=ROW_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow(r)
    os.replace(tmp, path)
    return True


def check_grid_file(path: str | Path, tasks: Sequence[SweepTask], append: bool = False) -> None:
    """Refuse to resume ``path`` with a grid its rows do not belong to (:class:`SweepFileError`).

    Every row of a sweep file identifies its run (:data:`KEY_FIELDS`), so the rows are their
    grid's identity: a file is resumed (or extended by a larger grid) when each of its rows is a
    run of ``tasks``, and refused otherwise unless ``append`` (rows of several grids in one file,
    on purpose).  Nothing is written here.
    """
    rows = read_rows(path, repair=False)
    keys = {t.key() for t in tasks}
    seen: set = set()
    for r in rows:
        k = task_key(r)
        if k in seen:
            raise SweepFileError(f"{path} holds the run {k} twice (edited by hand, or two files joined): "
                                 "remove one of the two rows, or write to another -o")
        seen.add(k)
    foreign = [r for r in rows if task_key(r) not in keys]
    if foreign and not append:
        raise SweepFileError(f"{path} holds {len(foreign)} rows of another grid (e.g. "
                             f"{task_key(foreign[0])}): write to another -o, or pass --append to add "
                             "this grid's rows to it")


class output_lock:
    """An exclusive lock on a sweep's output (``PATH.lock``, ``fcntl.flock``): a second sweep on
    the same file is refused with :class:`SweepFileError` instead of writing every row twice."""

    def __init__(self, path: str | Path):
        self.path = Path(path).with_name(Path(path).name + ".lock")
        self.fh = None

    def __enter__(self) -> output_lock:
        import fcntl

        self.fh = open(self.path, "a")
        try:
            fcntl.flock(self.fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.close()
            self.fh = None
            raise SweepFileError(f"another sweep is writing {self.path.with_suffix('')} (it holds "
                                 f"{self.path}): wait for it, or write to another -o") from None
        return self

    def __exit__(self, *exc) -> None:
        if self.fh is not None:
            import fcntl

            try:
                self.path.unlink()  # while still held: no lock file is left behind
            except OSError:
                pass
            fcntl.flock(self.fh.fileno(), fcntl.LOCK_UN)
            self.fh.close()


class _Writer:
    """Appends rows to a CSV file (header once), flushed per row."""

    def __init__(self, path: Path | None):
        self.path = path
        self.fh = None
        if path is not None:
            new = not path.exists() or path.stat().st_size == 0
            self.fh = open(path, "a", newline="")
            self.w = csv.DictWriter(self.fh, fieldnames=ROW_FIELDS)
            if new:
                self.w.writeheader()
                self.fh.flush()

    def write(self, row: dict) -> None:
        if self.fh is not None:
            self.w.writerow(_format(row))
            self.fh.flush()
            os.fsync(self.fh.fileno())

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()


def _context_key(t: SweepTask) -> tuple:
    return (t.gait, t.controller, float(t.scale), float(t.epsilon), float(t.a), t.plant)


def chunks(tasks: Sequence[SweepTask], workers: int) -> list[list[SweepTask]]:
    """Tasks grouped by the closed loop they share, so that a worker builds few contexts.

    Groups are split until there are at least ``2 * workers`` chunks (or one task each),
    which keeps the workers balanced when some runs fall early and others walk.
    """
    groups: dict[tuple, list[SweepTask]] = {}
    for t in tasks:
        groups.setdefault(_context_key(t), []).append(t)
    out = list(groups.values())
    while len(out) < 2 * workers and any(len(c) > 1 for c in out):
        out.sort(key=len, reverse=True)
        big = out.pop(0)
        half = (len(big) + 1) // 2
        out += [big[:half], big[half:]]
    return out


def run_chunk(tasks: Sequence[SweepTask]) -> list[dict]:
    """:func:`run_task` for each task of a chunk (one job of a pool or a Ray task)."""
    return [run_task(t) for t in tasks]


def _ray_results(tasks, address, workers):
    import ray

    if not ray.is_initialized():
        kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                              "configure_logging": False}
        if address:
            ray.init(address=address, **kw)
        else:
            ray.init(num_cpus=workers, **kw)
    remote = ray.remote(run_chunk)
    pending = [remote.remote(c) for c in chunks(tasks, workers)]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            yield from ray.get(ref)


def _pool_results(tasks, workers):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from rabbit_hzd.processes import die_with_parent

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                             initializer=die_with_parent) as pool:  # workers end with this process
        futures = [pool.submit(run_chunk, c) for c in chunks(tasks, workers)]
        try:
            for f in as_completed(futures):
                yield from f.result()
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def run_sweep(tasks: Iterable[SweepTask], out: str | Path | None = None, *, workers: int = 1,
              ray_address: str | None = None, use_ray: bool = False, progress: bool = False,
              on_row: Callable[[dict], Any] | None = None, append: bool = False) -> list[dict]:
    """Run the tasks (skipping those already in ``out``) and return the new rows.

    Parameters
    ----------
    tasks : iterable of SweepTask
        The runs.
    out : path-like, optional
        CSV file the rows are appended to as they complete (created with a header); rows
        already present are not run again.
    workers : int
        1: in this process; N > 1: a local pool of N spawned processes; with Ray, the
        number of CPUs of a local Ray instance.
    use_ray, ray_address : bool, str
        Run on Ray (``ray.init(address=ray_address)``; a local instance when None).
    progress : bool
        A progress bar (finished, remaining, estimated time) on stderr.
    on_row : callable, optional
        Called with every new row.
    append : bool
        Add this grid's rows to a file that holds another grid's (:func:`check_grid_file`).

    Notes
    -----
    The output is locked for the whole sweep (:class:`output_lock`).
    """
    tasks = list(tasks)
    keys = [t.key() for t in tasks]
    if len(set(keys)) != len(keys):
        raise ValueError("the sweep has duplicate tasks")
    path = None if out is None else Path(out)
    if path is not None and path.suffix.lower() != ".csv":
        raise ValueError(f"sweep file {str(path)!r}: rows are written to a .csv file")
    if path is None:
        return _run_sweep(tasks, None, workers, ray_address, use_ray, progress, on_row, set())
    with output_lock(path):
        check_grid_file(path, tasks, append)
        upgrade_legacy_file(path)
        done = {task_key(r) for r in read_rows(path)}
        return _run_sweep(tasks, path, workers, ray_address, use_ray, progress, on_row, done)


def _run_sweep(tasks, path, workers, ray_address, use_ray, progress, on_row, done):
    todo = [t for t in tasks if t.key() not in done]
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit="run", dynamic_ncols=True,
                   bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} done{postfix} "
                   "[{elapsed}<{remaining}]")
        bar.set_postfix_str(f"{len(todo)} left")
    if use_ray:
        results = _ray_results(todo, ray_address, workers)
    elif workers > 1 and len(todo) > 1:
        results = _pool_results(todo, workers)
    else:
        results = (run_task(t) for t in todo)
    writer = _Writer(path)
    rows = []
    try:
        for row in results:
            writer.write(row)
            rows.append(row)
            if on_row is not None:
                on_row(row)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{len(todo) - len(rows)} left")
    finally:
        writer.close()
        if bar is not None:
            bar.close()
    return rows


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of a rate k / n (95 % by default): (low, high); (0, 1) for n = 0.

    Unlike the normal approximation it stays inside [0, 1] and is not empty at k = 0 or k = n.
    """
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def _plant_id(r: dict) -> tuple:
    return (r["gait"], r["scale"], r["plant"], r["torque_limit"], r["epsilon"], r["a"], r["steps"],
            r["perturb"], r["seed"])


def walk_rates(rows: Sequence[dict]) -> dict[str, dict]:
    """Per controller: runs, how many walked every requested step, the rate and its 95 % Wilson
    interval (rows as read from a sweep file or returned by :func:`run_task`)."""
    out: dict[str, dict] = {}
    for r in rows:
        d = out.setdefault(r["controller"], {"runs": 0, "walked": 0})
        d["runs"] += 1
        d["walked"] += int(int(r["steps_walked"]) == int(r["steps"]))
    for d in out.values():
        d["rate"] = d["walked"] / d["runs"]
        d["low"], d["high"] = wilson_interval(d["walked"], d["runs"])
    return out


def disagreements(rows: Sequence[dict]) -> dict[tuple[str, str], list[dict]]:
    """For each ordered pair of controllers (A, B): the runs of A that walked every step where B,
    on the same plant and setting, did not (the rows of A)."""
    by: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        by.setdefault(_plant_id(r), {})[r["controller"]] = r
    names = sorted({r["controller"] for r in rows})
    walked = lambda r: int(r["steps_walked"]) == int(r["steps"])  # noqa: E731
    out = {}
    for a in names:
        for b in names:
            if a != b:
                out[(a, b)] = [g[a] for g in by.values() if a in g and b in g and walked(g[a]) and not walked(g[b])]
    return out
