"""``python -m poincare``: Poincare analysis of RABBIT walking a gait under the IO controller."""
from __future__ import annotations

import argparse
import json
import sys
import time


from .rabbit import analyze_gait  # noqa: F401  (moved to the library; kept importable from here)

__all__ = ["main", "build_parser", "analyze_gait"]


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of ``python -m poincare``."""
    ap = argparse.ArgumentParser(prog="python -m poincare",
                                 description="Poincare-map stability of RABBIT's periodic gait.")
    ap.add_argument("--gait", default=None,
                    help="shipped gait name or gait JSON file (default: nominal, or the policy's)")
    ap.add_argument("--scale", type=float, default=1.0, help="plant mass/inertia scale")
    ap.add_argument("--torque-limit", type=float, default=None, help="torque saturation [N m]")
    ap.add_argument("--controller", choices=["io", "oracle", "rl"], default="io")
    ap.add_argument("--policy", default=None,
                    help="trained policy for --controller rl: a shipped name or a .pt file")
    ap.add_argument("--epsilon", type=float, default=None,
                    help="psi_a epsilon [s] (default 0.1, or the policy's)")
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
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code: 0 with an analysis (stable or not: the verdict is the
    output), 1 when no periodic orbit was found, 2 on bad arguments."""
    args = build_parser().parse_args(argv)
    if args.rtol is not None and args.accuracy != "high":
        print("error: --rtol is the tolerance of --accuracy high (the default RK4 uses --dt)",
              file=sys.stderr)
        return 2
    if args.rtol is not None and not (1e-14 <= args.rtol <= 1e-3):
        print(f"error: --rtol must lie in [1e-14, 1e-3] (a relative tolerance of DOP853), got {args.rtol:g}",
              file=sys.stderr)
        return 2
    from rabbit_hzd.gait import GaitFileError, load_gait
    from rabbit_hzd.cli import load_rl_policy
    from rabbit_hzd.walking import WalkConfig

    from .rabbit import COORDINATES
    policy = load_rl_policy(args.policy, args.controller)
    args.epsilon = args.epsilon if args.epsilon is not None else (policy.epsilon if policy else 0.1)
    period = policy.agent_period if policy else 0.01
    try:
        gait = load_gait(args.gait or (policy.gait if policy else "nominal"))
        WalkConfig(scale=args.scale, torque_limit=args.torque_limit, controller=args.controller,
                   epsilon=args.epsilon, a=args.a, dt=args.dt, control_period=period)
    except (GaitFileError, FileNotFoundError, ValueError) as exc:
        from rabbit_hzd.cli import _cli_names

        print(f"error: {_cli_names(str(exc))}", file=sys.stderr)
        return 2
    if not args.no_check:
        from rabbit_hzd.walking import gait_consistency

        failed = gait_consistency(gait)
        if failed:
            print(f"error: gait {gait.name!r} fails its consistency checks: {'; '.join(failed)} "
                  "(--no-check to analyze it anyway)", file=sys.stderr)
            return 2
    t0 = time.perf_counter()
    analysis, info = analyze_gait(gait, scale=args.scale, torque_limit=args.torque_limit,
                                  controller=args.controller, epsilon=args.epsilon, a=args.a,
                                  dt=args.dt, hold=policy.hold if policy else None,
                                  control_period=period, accuracy=args.accuracy,
                                  rtol=args.rtol, atol=None if args.rtol is None else args.rtol * 1e-2)
    wall = time.perf_counter() - t0
    head = {"gait": gait.name, "scale": args.scale, "torque_limit": args.torque_limit,
            "controller": args.controller, "epsilon": args.epsilon, "a": args.a,
            "policy": policy.name if policy else None,
            "coordinates": list(COORDINATES), "wall_seconds": wall, **info}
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
    print(f"gait '{gait.name}', plant scale {args.scale:g}, torque limit {args.torque_limit}, "
          f"controller {args.controller}, epsilon {args.epsilon:g}")
    print(f"section: post-impact surface, coordinates {', '.join(COORDINATES)}")
    print(f"fixed point residual ||P(z*) - z*||: {analysis.fixed_point_residual:.2e} "
          f"({analysis.newton_iterations} Newton iterations)")
    print(f"finite-difference step {analysis.step:g} (step-size study: "
          + ", ".join(f"{h:g}: {d:.1e}" for h, d, _ in analysis.study) + ")")
    print("eigenvalue magnitudes: " + " ".join(f"{v:.4f}" for v in analysis.eigenvalue_magnitudes))
    verdict = "locally exponentially stable" if analysis.stable else "NOT stable"
    print(f"dominant |lambda| = {analysis.dominant:.4f}: {verdict} ({wall:.2f} s)")
    return 0
