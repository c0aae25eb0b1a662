"""``bezier-gaits`` / ``python -m bezier_gaits``: optimize, check and plot HZD gaits."""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

__all__ = ["main", "build_parser", "recorded_arguments"]

# CLI flag -> GaitSpec field (the dataclass is the single source of defaults)
_SPEC_FLAGS = {
    "speed": ("--speed", float, "average walking speed [m/s]"),
    "step_length": ("--step-length", float, "required step length [m] (default: free)"),
    "duration": ("--duration", float, "required step duration [s] (default: free)"),
    "max_hip_height": ("--max-hip-height", float, "upper bound on the hip height [m] (default: free)"),
    "torque_limit": ("--torque-limit", float, "bound on every joint torque [N m]"),
    "degree": ("--degree", int, "Bezier degree M"),
    "nodes": ("--nodes", int, "number of collocation nodes (intervals = nodes - 1)"),
    "clearance": ("--clearance", float, "minimum swing-foot height at mid-step [m]"),
    "mu": ("--mu", float, "design friction coefficient of the stance force (margin below the physical 0.6)"),
    "impulse_mu": ("--impulse-mu", float, "design friction coefficient of the impact impulse (default: --mu)"),
    "min_normal_force": ("--min-normal-force", float, "minimum stance normal force [N]"),
    "held_torque_mu": ("--held-torque-mu", float, "design friction coefficient of the stance force just after "
                       "the impact under the pre-impact torques held (a motor with a lag; default: not imposed)"),
    "max_iter": ("--max-iter", int, "IPOPT iteration limit"),
}


def _cmd_optimize(args: argparse.Namespace) -> int:
    from rabbit_hzd.cli import output_problem
    from rabbit_hzd.params import RabbitParams

    from .optimizer import GaitOptimizationError, GaitSpec, optimize_gait

    problem = output_problem("-o/--output", args.output, (".json",))
    if problem:  # before the solve, not after it
        print(f"error: {problem}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    kw = {f: getattr(args, f) for f in _SPEC_FLAGS if getattr(args, f) is not None}
    try:
        spec = GaitSpec(**kw)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        params = RabbitParams().scaled(args.scale) if args.scale != 1.0 else RabbitParams()
    except ValueError as exc:
        print(f"error: --scale: {exc}", file=sys.stderr)
        return 2
    try:
        params, family, design, notes = _design_models(args, params)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    command = "python -m bezier_gaits " + " ".join(shlex.quote(a) for a in args.argv)
    progress = None if args.quiet else (lambda line: print(line, flush=True))
    if not args.quiet:
        print(f"optimizing: {spec.nodes} nodes, Bezier degree {spec.degree}, speed {spec.speed} m/s"
              + (f", {design.plants} plants of the family besides the design model" if family else ""))
    name = args.name or Path(args.output).stem
    try:
        if family is None:
            gait = optimize_gait(spec, params=params, name=name, description=args.description or "",
                                 command=command, progress=progress)
        else:
            from .family import optimize_family_gait

            say = (lambda line: print(line, flush=True)) if not args.quiet else None
            gait = optimize_family_gait(spec, family, design, params=params, name=name,
                                        description=args.description or "", command=command, progress=say)
    except GaitOptimizationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    path = gait.save(args.output)
    wall = time.perf_counter() - t0
    s = gait.solver
    print(f"gait '{gait.name}' -> {path}")
    print(f"  speed {gait.speed:.4f} m/s   step length {gait.step_length:.4f} m   "
          f"duration {gait.duration:.4f} s   max hip height {gait.max_hip_height:.4f} m")
    print(f"  max torque {gait.peak_torque:.2f} N m   cost {gait.cost:.4f} N^2 m s   "
          f"IPOPT {s['status']} in {s['iterations']} iterations, "
          f"solve {s['solve_seconds']:.2f} s, total {wall:.2f} s")
    plants = gait.solver.get("plants", ())
    for k, f in enumerate(plants if not args.quiet else ()):
        print(f"  plant {k}: step {f['duration']:.4f} s   peak torque {f['peak_torque']:.1f} N m   "
              f"|lambda_t|/lambda_n {f['stance_friction_ratio']:.3f}   impulse {f['impulse_friction_ratio']:.3f}   "
              f"impact-invariance defect {f['impact_invariance_defect']:.3g}")
    if plants:
        worst = {key: max(f[key] for f in plants) for key in ("peak_torque", "stance_friction_ratio",
                                                               "impulse_friction_ratio", "impact_invariance_defect")}
        print(f"  {len(plants)} plants: peak torque up to {worst['peak_torque']:.1f} N m, |lambda_t|/lambda_n up to "
              f"{worst['stance_friction_ratio']:.3f}, impulse up to {worst['impulse_friction_ratio']:.3f}, "
              f"impact-invariance defect up to {worst['impact_invariance_defect']:.3g}")
    if args.check:
        from .check import check_gait
        c = check_gait(gait)
        print(c.report())
        return 0 if c.passed else 1
    return 0


def _design_models(args: argparse.Namespace, params):
    """(design model, the family or None, its :class:`~bezier_gaits.family.FamilyDesign`, notes) from
    ``--plant`` / ``--plant-family``: ``--plant`` optimizes for that plant's own model; ``--plant-family`` for the
    design model and the family's plants (``--family-*``).  Raises ``ValueError`` naming the flag."""
    from rabbit_hzd.plant import parse_plant, parse_plant_family

    from .family import FamilyDesign

    notes: list[str] = []
    given = {flag: getattr(args, dest) for flag, dest in _FAMILY_FLAGS.items() if getattr(args, dest) is not None}
    if args.plant is not None and args.plant_family is not None:
        raise ValueError("--plant and --plant-family: give one (a plant's own gait, or one gait for a family)")
    if args.plant_family is None and given:
        flag = next(iter(given))
        raise ValueError(f"{flag} chooses the plants of a --plant-family: give one, or drop {flag}")
    if args.plant is not None:
        try:
            spec = parse_plant(args.plant, scale=args.scale)
        except ValueError as exc:
            raise ValueError(f"--plant: {exc}") from None
        if spec.actuator_lag:
            notes.append(f"--plant: the actuator lag ({spec.actuator_lag:g} s) is a motor's dynamics, not the rigid "
                         "body's: the gait is optimized without it")
        from rabbit_hzd.params import RabbitParams

        try:
            return spec.apply(RabbitParams()), None, None, notes
        except ValueError as exc:
            raise ValueError(f"--plant: {exc}") from None
    if args.plant_family is None:
        return params, None, None, notes
    try:
        fam = parse_plant_family(args.plant_family)
    except ValueError as exc:
        raise ValueError(f"--plant-family: {exc}") from None
    kw = {dest: getattr(args, dest) for dest in _FAMILY_FLAGS.values() if getattr(args, dest) is not None}
    try:
        design = FamilyDesign(**{k.removeprefix("family_"): v for k, v in kw.items()})
    except ValueError as exc:
        field = str(exc).split()[0].removeprefix("FamilyDesign.")
        flag = next(f for f, d in _FAMILY_FLAGS.items() if d.removeprefix("family_") == field)
        raise ValueError(f"{flag}: {str(exc).split(' ', 1)[1]}") from None
    try:  # the first draw and the pool (walked after the first solve) are physical bodies, before any solve
        for s in fam.sample(design.plants, design.seed) + (fam.sample(design.pool, design.seed + 1)
                                                            if design.rounds else []):
            s.apply(params)
    except ValueError as exc:
        raise ValueError(f"--plant-family: {exc}") from None
    if "actuator_lag" in fam.varied:
        notes.append("--plant-family: the plants' actuator lags are a motor's dynamics, not the rigid body's: "
                     "the gait is optimized without them (the oracle's pool walks keep them)")
    return params, fam, design, notes


_FAMILY_FLAGS = {"--family-plants": "family_plants", "--family-seed": "family_seed",
                 "--family-rounds": "family_rounds", "--family-pool": "family_pool",
                 "--family-pool-steps": "family_pool_steps", "--family-per-round": "family_per_round"}
"""The flags of :class:`~bezier_gaits.family.FamilyDesign`'s fields (``family_`` + the field)."""


def recorded_arguments(command: str, drop: tuple[str, ...] = ()) -> list[str]:
    """The arguments after ``python -m bezier_gaits`` of a gait's recorded ``command`` (``Gait.command``), without
    ``-o``/``--output``, ``--name``, ``--description``, ``--quiet`` and the flags of ``drop`` (each with its
    value): what a re-run with other values of those flags starts from."""
    words = shlex.split(command)
    if words[:3] != ["python", "-m", "bezier_gaits"]:
        raise ValueError(f"not a bezier_gaits command: {command[:60]!r}")
    skip = {"-o", "--output", "--name", "--description", *drop}
    out, it = [], iter(words[3:])
    for w in it:
        if w in skip:
            next(it, None)
        elif w != "--quiet":
            out.append(w)
    return out


def _load(path: str):
    from rabbit_hzd.gait import GaitFileError, load_gait
    try:
        return load_gait(path)
    except (GaitFileError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None


def _cmd_check(args: argparse.Namespace) -> int:
    from .check import check_gait
    gait = _load(args.gait)
    if gait is None:
        return 2
    c = check_gait(gait)
    if args.json:
        print(json.dumps({"gait": gait.name, **c.to_dict()}))
    else:
        print(f"gait '{gait.name}': speed {gait.speed:.4f} m/s, step {gait.step_length:.4f} m, "
              f"duration {gait.duration:.4f} s, peak torque {gait.peak_torque:.2f} N m")
        print(c.report())
    return 0 if c.passed else 1


def _cmd_plot(args: argparse.Namespace) -> int:
    from rabbit_hzd.cli import output_problem, plot_suffixes

    problem = output_problem("-o/--output", args.output, plot_suffixes())
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    gait = _load(args.gait)
    if gait is None:
        return 2
    from rabbit_hzd.plotting import plot_gait

    plot_gait(gait, args.output)
    print(f"wrote {args.output}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of the ``bezier-gaits`` command."""
    from .optimizer import GaitSpec
    defaults = GaitSpec()
    ap = argparse.ArgumentParser(prog="bezier-gaits",
                                 description="Periodic HZD walking gaits for RABBIT.")
    sub = ap.add_subparsers(dest="command", required=True)
    o = sub.add_parser("optimize", help="optimize a gait by direct collocation")
    for field_name, (flag, typ, text) in _SPEC_FLAGS.items():
        default = getattr(defaults, field_name)
        o.add_argument(flag, dest=field_name, type=typ, default=None,
                       help=text if "(default" in text else f"{text} (default {default})")
    o.add_argument("--scale", type=float, default=1.0,
                   help="optimize for the plant with masses/inertias times this (default 1)")
    o.add_argument("--plant", default=None, metavar="SPEC",
                   help="optimize for this plant's own model: key=value,... or a JSON file, as simulate --plant "
                        "(with --scale); its actuator lag is left out")
    o.add_argument("--plant-family", default=None, metavar="FAMILY",
                   help="one gait for the design model and --family-plants plants of this family (FIELD=LOW:HIGH,"
                        "..., as sweep --plant-family): each plant its own orbit along the same virtual constraints, "
                        "every constraint held on every plant")
    from .family import FamilyDesign

    fd = FamilyDesign()
    for flag, dest, text in (
            ("--family-plants", "family_plants", f"plants drawn from --plant-family (default {fd.plants})"),
            ("--family-seed", "family_seed", f"seed of that draw; the pool's is the next (default {fd.seed})"),
            ("--family-rounds", "family_rounds", "rounds of adding the pool plants the oracle falls on and "
                                                 f"solving again (default {fd.rounds})"),
            ("--family-pool", "family_pool", f"plants of the pool the oracle walks (default {fd.pool})"),
            ("--family-pool-steps", "family_pool_steps", f"steps it must walk on each (default {fd.pool_steps})"),
            ("--family-per-round", "family_per_round", f"most pool plants added per round (default {fd.per_round})")):
        o.add_argument(flag, dest=dest, type=int, default=None, metavar="N", help=text)
    o.add_argument("--name", help="gait name (default: output file stem)")
    o.add_argument("--description", help="free-text description stored in the file")
    o.add_argument("--check", action="store_true", help="verify the gait after solving")
    o.add_argument("--quiet", action="store_true", help="no IPOPT progress lines")
    o.add_argument("-o", "--output", required=True, help="gait JSON file to write")
    o.set_defaults(func=_cmd_optimize)
    c = sub.add_parser("check", help="re-verify a gait file and print the residuals")
    c.add_argument("gait", help="gait file or shipped gait name")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(func=_cmd_check)
    p = sub.add_parser("plot", help="plot a gait")
    p.add_argument("gait", help="gait file or shipped gait name")
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.set_defaults(func=_cmd_plot)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    from rabbit_hzd.cli import cache_problem

    problem = cache_problem()
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        return args.func(args)
    except BrokenPipeError:  # e.g. `bezier_gaits check gait.json | head`: the reader left
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes stdout
        return 0
