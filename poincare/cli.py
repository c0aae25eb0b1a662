"""Poincare analysis of RABBIT walking a gait under the IO controller, from the command line.

``python -m poincare`` runs it through the applications' command line
(:func:`rabbit_lab.cli.poincare_main`), which adds the RL-enhanced controller (``--controller rl
--policy NAME``); this module holds the arguments and the analysis for a resolved controller.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from rabbit_hzd.cli import PLANT_HELP

__all__ = ["main", "build_parser", "add_arguments", "cmd_analyze", "check_args"]


def add_arguments(ap: argparse.ArgumentParser, controllers=("io", "oracle", "clf-qp", "clf-qp-oracle"),
                  gait_help: str = "shipped gait name or gait JSON file (default: nominal)",
                  epsilon_help: str = "psi_a epsilon [s] (default 0.1)") -> None:
    """The arguments of the analysis (the applications add ``--policy`` and ``rl``)."""
    ap.add_argument("--gait", default=None, help=gait_help)
    ap.add_argument("--scale", type=float, default=1.0, help="plant mass/inertia scale")
    ap.add_argument("--plant", default=None, metavar="SPEC", help=PLANT_HELP)
    ap.add_argument("--torque-limit", type=float, default=None, help="torque saturation [N m]")
    ap.add_argument("--controller", default="io", metavar="NAME",
                    help="io / oracle: the IO controller on the nominal / the plant's model; clf-qp / "
                    "clf-qp-oracle: the torque-bounded CLF-QP on the same; any name of `python -m rabbit_hzd "
                    "controllers` without an online estimate; or a user's law module:attribute")
    ap.add_argument("--epsilon", type=float, default=None, help=epsilon_help)
    ap.add_argument("--a", type=float, default=0.9, help="psi_a exponent")
    ap.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s]")
    ap.add_argument("--accuracy", choices=["default", "high"], default="default",
                    help="integrator: default = RK4 at --dt; high = adaptive Dormand-Prince 8(5,3) at "
                    "rtol 1e-11 (see docs/benchmarks.md)")
    ap.add_argument("--rtol", type=float, default=None,
                    help="relative tolerance with --accuracy high (default 1e-11)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--no-check", action="store_true",
                    help="analyze a gait that fails its consistency checks")


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of ``python -m poincare.cli`` (controllers io and oracle)."""
    ap = argparse.ArgumentParser(prog="python -m poincare.cli",
                                 description="Poincare-map stability of RABBIT's periodic gait.")
    add_arguments(ap)
    return ap


def check_args(args: argparse.Namespace) -> str | None:
    """The first error of the controller and integrator flags (``--rtol``), or None."""
    if args.gait is not None and not str(args.gait).strip():
        return "--gait '': give a shipped gait name or a gait file, or drop --gait"
    if getattr(args, "controller", None) == "adaptive-io":
        return ("--controller adaptive-io carries its mass-scale estimate from step to step: its return map is not "
                "a function of the robot's state alone; analyze io, oracle, clf-qp, clf-qp-oracle or rl")
    if args.rtol is not None and args.accuracy != "high":
        return "--rtol is the tolerance of --accuracy high (the default RK4 uses --dt)"
    if args.rtol is not None and not (1e-14 <= args.rtol <= 1e-3):
        return f"--rtol must lie in [1e-14, 1e-3] (a relative tolerance of DOP853), got {args.rtol:g}"
    return None


def main(argv: list[str] | None = None) -> int:
    """Entry point of the analysis with the io and oracle controllers (``python -m poincare`` adds
    the RL-enhanced one through the applications' command line)."""
    return cmd_analyze(build_parser().parse_args(argv))


def cmd_analyze(args: argparse.Namespace, spec=None, default_gait: str = "nominal") -> int:
    """Run the analysis of ``args`` under ``spec`` (default: ``--controller``, ``--epsilon``,
    ``--a``, ``--torque-limit``); returns the exit code: 0 with an analysis (stable or not: the
    verdict is the output), 1 when no periodic orbit was found, 2 on bad arguments."""
    problem = check_args(args)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    from rabbit_hzd.cli import cli_names, controller_of_args
    from rabbit_hzd.gait import GaitFileError, load_gait
    from rabbit_hzd.plant import parse_plant
    from rabbit_hzd.walking import WalkConfig

    from .rabbit import COORDINATES, MOTOR_COORDINATES, analyze_gait, integrator_settings
    try:
        gait = load_gait(args.gait or default_gait)
        if spec is None:
            spec = controller_of_args(args)
        integ = integrator_settings(args.accuracy, rtol=args.rtol,
                                    atol=None if args.rtol is None else args.rtol * 1e-2)
        cfg = WalkConfig(plant=parse_plant(args.plant, scale=args.scale), controller=spec, dt=args.dt, **integ)
    except (GaitFileError, FileNotFoundError, ValueError) as exc:
        print(f"error: {cli_names(str(exc))}", file=sys.stderr)
        return 2
    if not args.no_check:
        from rabbit_hzd.walking import gait_consistency

        failed = gait_consistency(gait)
        if failed:
            print(f"error: gait {gait.name!r} fails its consistency checks: {'; '.join(failed)} "
                  "(--no-check to analyze it anyway)", file=sys.stderr)
            return 2
    t0 = time.perf_counter()
    analysis, info = analyze_gait(gait, cfg)
    wall = time.perf_counter() - t0
    coords = COORDINATES + (MOTOR_COORDINATES if cfg.plant.actuator_lag > 0 else ())
    head = {"gait": gait.name, "scale": args.scale, "plant": cfg.plant.changes(), "torque_limit": spec.torque_limit,
            "controller": spec.name, "epsilon": spec.epsilon, "a": spec.a,
            "policy": spec.held_correction.source or None if spec.held_correction is not None else None,
            "coordinates": list(coords), "wall_seconds": wall, **info}
    if analysis is None:
        out = {**head, "fixed_point_residual": None, "eigenvalue_magnitudes": [], "stable": False,
               "reason": info["error"]}
        if args.json:
            print(json.dumps(out))
        else:
            print(f"no periodic orbit: {info['error']}")
        return 1
    out = {**head, **analysis.to_dict()}
    if args.json:
        print(json.dumps(out))
        return 0
    plant = f"plant scale {cfg.scale:g}" if cfg.plant.is_uniform else f"plant {cfg.plant.describe()}"
    print(f"gait '{gait.name}', {plant}, torque limit {spec.torque_limit}, "
          f"controller {spec.name}, epsilon {spec.epsilon:g}")
    print(f"section: post-impact surface, coordinates {', '.join(coords)}")
    print(f"fixed point residual ||P(z*) - z*||: {analysis.fixed_point_residual:.2e} "
          f"({analysis.newton_iterations} Newton iterations)")
    print(f"finite-difference step {analysis.step:g} (step-size study: "
          + ", ".join(f"{h:g}: {d:.1e}" for h, d, _ in analysis.study) + ")")
    print("eigenvalue magnitudes: " + " ".join(f"{v:.4f}" for v in analysis.eigenvalue_magnitudes))
    verdict = "locally exponentially stable" if analysis.stable else "NOT stable"
    print(f"dominant |lambda| = {analysis.dominant:.4f}: {verdict} ({wall:.2f} s)")
    return 0
