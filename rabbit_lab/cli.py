"""The applications' command line: ``python -m rabbit_hzd {demo,simulate,animate,sweep,cache}``.

``python -m rabbit_hzd`` (and the ``rabbit-hzd`` script) run :func:`main`; ``python -m poincare``
(and ``rabbit-poincare``) run :func:`poincare_main`.  They extend the core's commands
(:mod:`rabbit_hzd.cli`, :mod:`poincare.cli`) with the RL-enhanced controller
(``--controller rl --policy NAME``, resolved by :mod:`rabbit_lab.controllers`) and add the demo,
robustness sweeps and animations.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from rabbit_hzd.cli import (
    CONTROLLER_HELP,
    HEADLINE_STEPS_SHOWN,
    add_cache_arguments,
    add_simulate_arguments,
    cache_problem,
    check_simulate_args,
    cli_names,
    cmd_cache,
    cmd_simulate,
    output_problem,
    plot_suffixes,
    positive_int,
    quiet_pipe,
)
from rabbit_hzd.cli import load_gait_or_exit as _load_gait
from rabbit_hzd.controllers import NAMES as CONTROLLER_NAMES
from rabbit_hzd.model import RabbitModel
from rabbit_hzd.params import RabbitParams

from .controllers import RL_KIND, resolve

__all__ = ["main", "build_parser", "poincare_main", "build_poincare_parser", "policy_spec"]


MAX_FAMILY_PLANTS = 10_000
"""Most plants of ``sweep --plants`` (a run per plant and controller)."""


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


POLICY_CONTROLLERS = (RL_KIND, "clf-qp+" + RL_KIND, "clf-qp-contact+" + RL_KIND)
"""``--controller`` values that take ``--policy``: the RL-enhanced IO controller and the RL-enhanced CLF-QP
(the policy's correction as the QP's model, without and with the contact rows)."""


def policy_spec(args: argparse.Namespace):
    """The controller of ``--controller`` (any name of ``python -m rabbit_hzd controllers``, ``rl:POLICY``,
    a user's ``module:attribute``; or ``rl`` / ``clf-qp+rl`` / ``clf-qp-contact+rl`` with ``--policy``),
    plus ``--epsilon``, ``--a``, ``--torque-limit``.

    Returns ``(controller or None, default gait, error message or None)``: the concrete controller and,
    for a policy's, its training gait.
    """
    name = args.controller
    if name in POLICY_CONTROLLERS:
        if args.policy is None:
            return None, "nominal", (f"--controller {name} needs --policy NAME (a shipped policy or a .pt "
                                     "file), or write --controller {name}:NAME")
        name = f"{name}:{args.policy}"
    elif args.policy is not None:
        return None, "nominal", f"--policy is only used with --controller {' / '.join(POLICY_CONTROLLERS)}"
    from rabbit_hzd.cli import controller_message
    from rabbit_hzd.controllers import ControllerDefinitionError

    try:
        resolved = resolve(name, epsilon=args.epsilon, a=args.a, torque_limit=args.torque_limit)
    except ControllerDefinitionError as exc:
        if args.policy is not None and "policy" in str(exc):
            return None, "nominal", f"--policy: {cli_names(str(exc))}"
        return None, "nominal", controller_message(args.controller, str(exc))
    except ValueError as exc:  # a policy that does not load (its file's errors)
        message = cli_names(str(exc))
        if message.startswith("--"):
            return None, "nominal", message
        return None, "nominal", (f"--policy: {message}" if args.policy is not None
                                 else f"--controller {args.controller}: {message}")
    return resolved.spec, resolved.gait or "nominal", None


def _with_controller(args: argparse.Namespace, check, command) -> int:
    """Check the flags (``check(args)``: an error or None), resolve ``--controller``/``--policy``,
    then run ``command(args, spec=, default_gait=)`` of the core."""
    problem = check(args)
    if problem:
        return _fail(problem)
    spec, gait, problem = policy_spec(args)
    if problem:
        return _fail(problem)
    return command(args, spec=spec, default_gait=gait)


def _cmd_simulate(args: argparse.Namespace) -> int:
    return _with_controller(args, check_simulate_args, cmd_simulate)


def _cmd_demo(args: argparse.Namespace) -> int:
    from rabbit_hzd.walking import MAX_WALK_STEPS

    if not 1 <= args.steps <= MAX_WALK_STEPS:
        return _fail(f"--steps {args.steps}: give 1 to {MAX_WALK_STEPS} steps per run")
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        return _fail(f"--out {args.out}: use a .png file name (the demo's figures and summary go beside it)")
    try:  # the demo makes its folder; checked before the walks, not after them
        out.resolve().parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _fail(f"--out {args.out}: cannot make the folder {out.resolve().parent} ({exc.strerror or exc}): "
                     "give another path")
    problem = output_problem("--out", out, (".png",))
    if problem:
        return _fail(problem)
    from .demo import pd_fall_demo, walking_demo

    if args.pd:
        print(pd_fall_demo(Path(args.out)))
    else:
        print(walking_demo(Path(args.out), steps=args.steps, animation=not args.no_animation,
                           steps_shown=args.steps_shown))
    return 0


MAX_DPI = 600
"""Highest ``animate --dpi``."""


def _cmd_animate(args: argparse.Namespace) -> int:
    from .plots import animate

    out = Path(args.output)
    if args.mp4 and out.suffix.lower() != ".mp4":
        out = out.with_suffix(".mp4")
    problem = output_problem("-o/--output", out, (".gif", ".mp4"))
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if args.dpi > MAX_DPI:
        print(f"error: --dpi {args.dpi} is more than {MAX_DPI} (frames of that resolution do not fit in memory): "
              f"give {MAX_DPI} or less", file=sys.stderr)
        return 2
    if out.suffix.lower() == ".mp4":
        import shutil
        if shutil.which("ffmpeg") is None:
            print("error: --mp4 needs ffmpeg on the PATH (e.g. `apt install ffmpeg`); write a .gif "
                  "instead", file=sys.stderr)
            return 2
    if not (np.isfinite(args.speed) and args.speed > 0):
        print(f"error: --speed must be positive, got {args.speed:g}", file=sys.stderr)
        return 2
    if args.t_max is not None and not (np.isfinite(args.t_max) and args.t_max > 0):
        print(f"error: --t-max must be a positive time [s], got {args.t_max:g}", file=sys.stderr)
        return 2
    labels = args.labels.split(",") if args.labels else None
    if labels is not None and len(labels) != len(args.runs):
        print(f"error: --labels gives {len(labels)} labels for {len(args.runs)} runs", file=sys.stderr)
        return 2
    runs, model = {}, None
    for k, path in enumerate(args.runs):
        try:  # from memory: a damaged file leaves no open handle behind (np.load of a path can)
            import io

            data = np.load(io.BytesIO(Path(path).read_bytes()), allow_pickle=False)
        except Exception as exc:  # OSError, ValueError, zipfile.BadZipFile, EOFError ...
            print(f"error: {path}: not a run file written by `simulate -o` ({type(exc).__name__}: "
                  f"{str(exc).splitlines()[0][:100] if str(exc) else ''})", file=sys.stderr)
            return 2
        if not hasattr(data, "files"):
            print(f"error: {path}: a single array, not a run file (.npz) written by `simulate -o`",
                  file=sys.stderr)
            return 2
        try:
            with data:
                run = {key: data[key] for key in data.files}
        except Exception as exc:  # a truncated member, or an object array (never unpickled)
            print(f"error: {path}: a damaged run file ({type(exc).__name__}: "
                  f"{str(exc).splitlines()[0][:100] if str(exc) else ''}); write it again with "
                  "`simulate -o`", file=sys.stderr)
            return 2
        missing = [key for key in ("t", "x", "phase") if key not in run]
        if missing:
            print(f"error: {path}: no {', '.join(missing)} (write runs with `python -m rabbit_hzd "
                  "simulate -o RUN.npz`)", file=sys.stderr)
            return 2
        n = len(run["t"])
        if run["x"].shape != (n, 14) or run["phase"].shape != (n,) or n < 1:
            print(f"error: {path}: t ({n}), x {run['x'].shape} and phase {run['phase'].shape} do not "
                  "agree (x must be N x 14, phase N)", file=sys.stderr)
            return 2
        if model is None and "params" in run:
            try:
                model = RabbitModel(RabbitParams.from_dict(json.loads(str(run["params"]))))
            except (ValueError, TypeError, KeyError, AttributeError) as exc:
                print(f"error: {path}: its params are not the JSON of RabbitParams ({type(exc).__name__}: "
                      f"{str(exc).splitlines()[0][:100] if str(exc) else ''})", file=sys.stderr)
                return 2
        label = labels[k] if labels else str(run.get("label", Path(path).stem))
        runs[f"{label}" if label not in runs else f"{label} ({k + 1})"] = run
    try:
        anim = animate(runs, model, speed=args.speed, fps=args.fps, t_max=args.t_max,
                       dpi=args.dpi, path=out)
    except (ValueError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}: {anim.n_frames} frames at {args.fps} fps, speed {args.speed:g}x real time")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .plots import plot_family_sweep, plot_sweep
    from .sweep import (
        SweepFileError,
        check_grid_file,
        disagreements,
        make_grid,
        parse_limits,
        parse_range,
        plant_axis,
        read_rows,
        run_sweep,
        task_key,
        walk_rates,
    )

    def fail(msg: str) -> int:
        print(f"error: {msg}", file=sys.stderr)
        return 2

    family = None
    if len(args.plant_axis or []) > 1:
        return fail(f"--plant-axis is given {len(args.plant_axis)} times: one sweep axis per sweep (use "
                    "--plant-family for several fields at once)")
    args.plant_axis = args.plant_axis[0] if args.plant_axis else None
    try:
        if args.plant_family is not None:
            from rabbit_hzd.plant import parse_plant_family

            given = [flag for flag, v in (("--scales", args.scales), ("--plant", args.plant),
                                          ("--plant-axis", args.plant_axis)) if v is not None]  # '' too
            if given:
                raise ValueError(f"--plant-family draws every plant (its scale too): drop {', '.join(given)}")
            try:
                family = parse_plant_family(args.plant_family)
            except ValueError as exc:
                raise ValueError(f"--plant-family: {exc}") from None
            if args.plants > MAX_FAMILY_PLANTS:  # before drawing them
                raise ValueError(f"--plants {args.plants} is more than {MAX_FAMILY_PLANTS} (each plant is a run per "
                                 "controller): draw fewer, or split the family into sweeps")
            grid = make_grid(args.gait, [c.strip() for c in args.controllers.split(",") if c.strip()],
                             [], parse_limits(args.torque_limits), parse_range(args.epsilons, "--epsilons"),
                             seeds=args.seeds, steps=args.steps, perturb=args.perturb, a=args.a,
                             family_plants=family.sample(args.plants, args.plant_seed), engine=args.engine)
        else:
            for flag, v in (("--plants", args.plants != 100), ("--plant-seed", args.plant_seed != 0)):
                if v:
                    raise ValueError(f"{flag} draws plants of a --plant-family: give one")
            grid = make_grid(args.gait, [c.strip() for c in args.controllers.split(",") if c.strip()],
                             parse_range("1,1.5,3" if args.scales is None else args.scales,
                                         "--scales"), parse_limits(args.torque_limits),
                             parse_range(args.epsilons, "--epsilons"), seeds=args.seeds,
                             steps=args.steps, perturb=args.perturb, a=args.a,
                             plants=plant_axis(args.plant, args.plant_axis), engine=args.engine)
    except ValueError as exc:
        return fail(cli_names(str(exc)))
    try:
        gait = _load_gait(args.gait)  # names the problem on stderr
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    from rabbit_hzd.walking import gait_consistency

    failed = gait_consistency(gait)
    if failed:  # before any row is written (a worker would fail on every run)
        return fail(f"--gait {args.gait}: the gait fails its consistency checks: {'; '.join(failed)}")
    out = Path(args.output)
    parquet = out.suffix.lower() == ".parquet"
    problem = output_problem("-o/--output", out, (".csv", ".parquet"))
    if problem is None and args.plot:
        problem = output_problem("--plot", args.plot, plot_suffixes())
    if problem:
        return fail(problem)
    if parquet:
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            return fail("Parquet output needs pyarrow (pip install pyarrow, or the [cluster] "
                        "extra); or write a .csv")
    rows_csv = out.with_name(out.name + ".csv") if parquet else out  # the rows, as they complete
    if parquet and out.exists() and not rows_csv.exists():
        return fail(f"-o/--output {out} exists, but not its rows file {rows_csv.name}: the sweep would replace "
                    "its rows; move it away, or write to another -o")
    if args.ray is not None:
        try:
            import ray  # noqa: F401
        except ImportError:
            return fail("--ray needs Ray: pip install '.[cluster]' (or pip install ray)")
        from rabbit_hzd.processes import address_problem

        problem = address_problem(args.ray)
        if problem:
            return fail(f"--ray {args.ray}: {problem}: start the head there (ray start --head), or give --ray "
                        "without an address for a local Ray")
    for c in sorted({c.strip() for c in args.controllers.split(",") if c.strip()}):
        try:
            resolve(c)  # fail here (a policy that does not load, a law that does not import), not in every worker
        except ValueError as exc:
            return fail(f"--controllers {c}: {exc}")
    keys = {t.key() for t in grid}
    try:
        check_grid_file(rows_csv, grid, append=args.append)  # before anything is written
        before = sum(task_key(r) in keys for r in read_rows(rows_csv))
    except SweepFileError as exc:
        return fail(str(exc))
    workers = args.workers or os.cpu_count() or 1
    engine = (f"Ray ({args.ray or 'local'})" if args.ray is not None else
              f"{workers} worker process{'es' if workers > 1 else ''}")
    print(f"sweep: {len(grid)} runs ({before} already in {rows_csv}), on {engine}", file=sys.stderr)
    t0 = time.perf_counter()
    try:
        new = run_sweep(grid, rows_csv, workers=workers, use_ray=args.ray is not None,
                        ray_address=args.ray or None, progress=not args.quiet, append=args.append)
    except SweepFileError as exc:
        return fail(str(exc))
    wall = time.perf_counter() - t0
    rows = [r for r in read_rows(rows_csv) if task_key(r) in keys]
    if parquet:  # this grid's rows only
        import io

        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq

        from .sweep import ROW_FIELDS
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=ROW_FIELDS)
        w.writeheader()
        w.writerows(rows)
        table = pacsv.read_csv(io.BytesIO(buf.getvalue().encode()),
                               convert_options=pacsv.ConvertOptions(null_values=["none"]))
        from rabbit_hzd.files import atomic_path

        with atomic_path(out) as staged:  # a kill leaves the old file or the new one
            pq.write_table(table, staged)
    print(f"{len(new)} runs in {wall:.1f} s ({len(new) / wall if wall > 0 else 0:.2f} runs/s); "
          f"{len(rows)} rows in {out}")
    rates = walk_rates(rows)
    for ctl, d in rates.items():
        print(f"  {ctl:<16} walked every step in {d['walked']} of {d['runs']} runs "
              f"({100 * d['rate']:.0f} %, 95 % interval {100 * d['low']:.0f}-{100 * d['high']:.0f} %)")
    if family is not None:
        print(f"plants: {args.plants} drawn from {family.describe()} (seed {args.plant_seed}); where the "
              "controllers differ (A walks, B falls):")
        for (a, b), only in disagreements(rows).items():
            if only:
                eg = ", ".join(f"scale {float(r['scale']):.3g}" + (f" {r['plant']}" if r["plant"] else "")
                               for r in only[:2])
                print(f"  {a} walks, {b} falls: {len(only)} (e.g. {eg})")
    if args.plot:
        if family is not None:
            plot_family_sweep(rows, family.varied, path=args.plot)
        else:
            plot_sweep(rows, path=args.plot)
        print(f"plot {args.plot}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m rabbit_hzd`` argument parser."""
    ap = argparse.ArgumentParser(prog="python -m rabbit_hzd", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="run the main demonstration job")
    d.add_argument("--out", default="demo_output/walking.png", help="PNG to write")
    d.add_argument("--steps", type=int, default=20, help="steps per run (default 20)")
    d.add_argument("--steps-shown", type=positive_int, default=HEADLINE_STEPS_SHOWN,
                   help="steps shown in the torque panels (default 10, the paper's)")
    d.add_argument("--no-animation", action="store_true", help="skip the GIF (a few seconds)")
    d.add_argument("--pd", action="store_true",
                   help="instead: joint PD from standing until the swing foot strikes")
    d.set_defaults(func=_cmd_demo)
    s = sub.add_parser("simulate", help="walk a gait under the IO controller")
    add_simulate_arguments(
        s, controllers=CONTROLLER_NAMES + POLICY_CONTROLLERS,
        controller_help=CONTROLLER_HELP + "; rl: the RL-enhanced controller of --policy; clf-qp+rl, "
        "clf-qp-contact+rl: the CLF-QP whose model is --policy's correction",
        gait_help="shipped gait name or gait JSON file (default: nominal, or the policy's)",
        epsilon_help="psi_a epsilon [s] (default 0.1, or the policy's)")
    s.add_argument("--policy", default=None,
                   help="trained policy for --controller rl, clf-qp+rl or clf-qp-contact+rl: a shipped name or a "
                        ".pt file")
    s.set_defaults(func=_cmd_simulate)
    an = sub.add_parser("animate", help="stick-figure animation (GIF/MP4) of runs saved by simulate -o")
    an.add_argument("runs", nargs="+", help="run files (.npz) written by `simulate -o`; one panel each")
    an.add_argument("-o", "--output", default="walk.gif", help="output .gif (or .mp4) (default walk.gif)")
    an.add_argument("--mp4", action="store_true", help="write MP4 with ffmpeg instead of a GIF")
    an.add_argument("--speed", type=float, default=1.0,
                    help="playback speed relative to real time (default 1)")
    an.add_argument("--fps", type=positive_int, default=25, help="frames per second (default 25)")
    an.add_argument("--t-max", type=float, default=None, help="stop at this simulated time [s]")
    an.add_argument("--dpi", type=positive_int, default=80, help="resolution (default 80, at most 600)")
    an.add_argument("--labels", default=None, help="comma-separated panel titles")
    an.set_defaults(func=_cmd_animate)
    sw = sub.add_parser("sweep", help="robustness map: walk a grid of scale x torque limit x epsilon")
    sw.add_argument("--gait", default="nominal", help="shipped gait name or gait file (default nominal)")
    sw.add_argument("--controllers", default="io,oracle",
                    help="comma-separated names of `python -m rabbit_hzd controllers` (io, oracle, clf-qp, "
                    "adaptive-io, rl:POLICY, clf-qp+rl:POLICY, ...) or a user's law module:attribute "
                    "(default io,oracle)")
    sw.add_argument("--scales", default=None, help="start:stop:step or a list (default 1,1.5,3)")
    sw.add_argument("--torque-limits", default="none", help="e.g. none,45,105,155 (default none)")
    sw.add_argument("--epsilons", default="0.1", help="psi_a epsilons [s] (default 0.1)")
    sw.add_argument("--plant", default=None, metavar="SPEC",
                    help="plant changes besides the scale for every run: key=value,... or a JSON file "
                    "(rabbit_hzd.plant: torso_scale, femur_scale, tibia_scale, torso_com_shift, payload_mass, "
                    "payload_position, joint_damping, actuator_lag)")
    sw.add_argument("--plant-axis", default=None, action="append", metavar="FIELD=RANGE",
                    help="sweep one plant field too, e.g. torso_scale=1:2:0.25 or joint_damping=0,1,2")
    sw.add_argument("--plant-family", default=None, metavar="FAMILY",
                    help="instead of --scales / --plant / --plant-axis: --plants plants drawn from a family, "
                    "FIELD=LOW:HIGH (uniform), FIELD=A|B (a set) or FIELD=VALUE per field, or a JSON file, "
                    "e.g. scale=1:4,femur_scale=0.6:1.4,payload_mass=0:5")
    sw.add_argument("--plants", type=positive_int, default=100,
                    help="plants drawn from --plant-family (default 100)")
    sw.add_argument("--plant-seed", type=int, default=0,
                    help="seed of the draw from --plant-family (default 0; the same plants on every machine)")
    sw.add_argument("--engine", default="rigid",
                    help="rigid (the package's hybrid model, default) or mujoco (MuJoCo's compliant contact with "
                    "its default contact and sensing, the mujoco extra); the rows carry it")
    sw.add_argument("--a", type=float, default=0.9, help="psi_a exponent (default 0.9)")
    sw.add_argument("--steps", type=positive_int, default=50, help="steps per run (default 50)")
    sw.add_argument("--seeds", type=positive_int, default=1,
                    help="perturbed starts per grid point (needs --perturb; default 1)")
    sw.add_argument("--perturb", type=float, default=None, metavar="SIGMA",
                    help="start from x+ perturbed by SIGMA [rad, rad/s] (default: from x+)")
    sw.add_argument("-o", "--output", default="sweep.csv",
                    help="rows, written as they complete (.csv; .parquet needs pyarrow); an "
                    "existing file is resumed (default sweep.csv)")
    sw.add_argument("--plot", default=None, help="PNG of the heat maps")
    sw.add_argument("--workers", type=positive_int, default=None,
                    help="local worker processes (default: the machine's cores)")
    sw.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                    help="run on Ray (ray.init(address=ADDRESS); local Ray without an address)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.add_argument("--append", action="store_true",
                    help="add this grid's rows to an output that holds another grid's (refused without)")
    sw.set_defaults(func=_cmd_sweep)
    c = sub.add_parser("cache", help="show (or clear) the compiled-function cache")
    add_cache_arguments(c)
    c.set_defaults(func=cmd_cache)
    ls = sub.add_parser("controllers", help="list the controllers by name (the registry), their patterns and the "
                        "shipped policies")
    ls.add_argument("--json", action="store_true",
                    help="print one JSON list of objects with the keys name, description, kind")
    ls.set_defaults(func=_cmd_controllers)
    return ap


def controller_rows() -> list[dict]:
    """The rows of ``controllers``: every registered name, the name patterns, and ``rl:POLICY`` of each
    shipped policy (``name``, ``description``, ``kind``: 'registered', 'pattern' or 'policy')."""
    from rabbit_hzd.controllers import REGISTRY, TEMPLATES

    rows = [{"name": n, "description": d, "kind": "registered"} for n, d in REGISTRY.items()]
    rows += [{"name": n, "description": d, "kind": "pattern"} for n, d in TEMPLATES.items()]
    from rl.policy import experiment_policies, read_card, shipped_policies

    for p in shipped_policies() + [q for q in experiment_policies() if q not in shipped_policies()]:
        try:
            kw = read_card(p)["env_kwargs"]  # the card only: listing does not load weights (or torch)
        except ValueError:
            continue
        plant = kw.get("plant_family") or kw.get("plant") or f"scale {kw.get('scale', 1)}"
        rows.append({"name": f"rl:{p}", "kind": "policy",
                     "description": f"{'the shipped' if p in shipped_policies() else 'an experiment'} policy {p}: "
                                    f"trained on gait {kw.get('gait', 'nominal')}, base {kw.get('base', 'io')}, "
                                    f"law {kw.get('law', 'io')}, plant {plant}"})
    return rows


def _cmd_controllers(args: argparse.Namespace) -> int:
    rows = controller_rows()
    if args.json:
        print(json.dumps(rows))
        return 0
    width = max(len(r["name"]) for r in rows)
    for kind, title in (("registered", "controllers"), ("pattern", "patterns"), ("policy", "shipped policies")):
        print(f"{title}:")
        for r in rows:
            if r["kind"] == kind:
                print(f"  {r['name']:<{width}}  {r['description']}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m rabbit_hzd``; returns the process exit code."""
    args = build_parser().parse_args(argv)
    problem = None if args.func in (cmd_cache, _cmd_controllers) else cache_problem()  # `cache` shows any directory
    if problem:
        return _fail(problem)
    return quiet_pipe(lambda: args.func(args))


def build_poincare_parser() -> argparse.ArgumentParser:
    """The ``python -m poincare`` argument parser (io, oracle and rl)."""
    from poincare.cli import add_arguments

    ap = argparse.ArgumentParser(prog="python -m poincare",
                                 description="Poincare-map stability of RABBIT's periodic gait.")
    add_arguments(ap, controllers=CONTROLLER_NAMES + POLICY_CONTROLLERS,
                  gait_help="shipped gait name or gait JSON file (default: nominal, or the policy's)",
                  epsilon_help="psi_a epsilon [s] (default 0.1, or the policy's)")
    ap.add_argument("--policy", default=None,
                    help="trained policy for --controller rl, clf-qp+rl or clf-qp-contact+rl: a shipped name or a "
                         ".pt file")
    return ap


def poincare_main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m poincare``: exit 0 with an analysis (stable or not), 1 when no
    periodic orbit was found, 2 on bad arguments."""
    from poincare.cli import check_args, cmd_analyze

    args = build_poincare_parser().parse_args(argv)
    problem = cache_problem()
    if problem:
        return _fail(problem)
    return quiet_pipe(lambda: _with_controller(args, check_args, cmd_analyze))
