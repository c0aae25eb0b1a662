"""Command-line interface of :mod:`rabbit_hzd`: ``demo`` and ``simulate``.

Gait files are read with :func:`bezier_gaits.load_gait` (imported lazily: the
gait file format is data the application layer reads; the library modules of
:mod:`rabbit_hzd` never import :mod:`bezier_gaits` beyond its Bezier math).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .feedback import JointPD
from .model import RabbitModel
from .params import RabbitParams
from .simulator import simulate

__all__ = ["main", "standing_state", "pd_fall_demo", "walking_demo"]


def standing_state(model: RabbitModel) -> np.ndarray:
    """Standing on the stance leg, swing leg lifted forward, torso leaning slightly forward."""
    q = np.array([0.0, 0.0, np.pi - 0.1, np.pi - 0.45, 0.05, 0.5, 0.1])
    stance, _ = model.foot_positions(q)
    q[:2] -= stance
    return np.r_[q, np.zeros(7)]


def pd_fall_demo(out: Path) -> str:
    """Hold the standing posture with joint PD until the swing foot strikes or RABBIT falls."""
    model = RabbitModel(RabbitParams())
    x0 = standing_state(model)
    t0 = time.perf_counter()
    res = simulate(model, JointPD(x0[2:6], kp=300.0, kd=30.0), x0, max_steps=1)
    wall = time.perf_counter() - t0
    from .plotting import plot_stick_strip

    idx = np.linspace(0, len(res.t) - 1, 8).astype(int)
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_stick_strip(model, [res.x[i] for i in idx], path=out,
                     title=f"joint PD from standing: {res.stop_reason}")
    what = (f"swing foot struck at t = {res.impact_times[0]:.4f} s" if res.steps_completed
            else f"stopped: {res.stop_reason} ({res.stop_detail})")
    return (f"PD demo: {what}; peak torque {np.abs(res.u).max():.1f} N m; "
            f"{res.stats['rk4_steps']} RK4 steps in {wall * 1e3:.1f} ms; plot {out}")


def _load_gait(name_or_path: str):
    from bezier_gaits.gait import GaitFileError, load_gait
    try:
        return load_gait(name_or_path)
    except (GaitFileError, FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: {exc}") from None


def walking_demo(out: Path, steps: int = 20) -> str:
    """The main job: walk the nominal gait on the nominal model and on the scale-1.5 plant.

    The original IO controller (nominal model) runs on both plants; the oracle
    (the plant's own model) on the heavier plant shows what a perfect model buys.
    """
    from .plotting import plot_stick_strip, plot_tracking_and_torques
    from .walking import WalkConfig, walk

    gait = _load_gait("nominal")
    lines = [f"gait 'nominal': {gait.speed:.3f} m/s, step {gait.step_length:.3f} m, "
             f"{gait.duration:.3f} s, peak torque {gait.peak_torque:.1f} N m",
             f"{'plant':<26} {'controller':<10} {'steps':>5} {'stop reason':<22} "
             f"{'max ||y||':>10} {'peak |u|':>9} {'wall s':>7}"]
    runs = {}
    reports = []
    for scale, controller in ((1.0, "io"), (1.5, "io"), (1.5, "oracle")):
        t0 = time.perf_counter()
        rep = walk(gait, WalkConfig(scale=scale, steps=steps, controller=controller))
        wall = time.perf_counter() - t0
        reports.append(rep)
        r = rep.result
        label = "nominal model" if scale == 1.0 else f"mass/inertia x {scale}"
        lines.append(f"{label:<26} {controller:<10} {r.steps_completed:>5} {r.stop_reason:<22} "
                     f"{rep.max_tracking_error:>10.2e} {rep.peak_torque:>9.1f} {wall:>7.2f}")
        runs[f"{label}, {controller}: {r.steps_completed} steps, {r.stop_reason}"] = (
            r.t, rep.y_norm, r.u, r.impact_times)
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_tracking_and_torques(runs, path=out)
    strip = out.with_name(out.stem + "_stick.png")
    r0 = reports[0].result
    idx = np.linspace(0, np.searchsorted(r0.t, min(r0.t[-1], 3 * gait.duration)) - 1, 12).astype(int)
    plot_stick_strip(reports[0].extra["plant"], [r0.x[i] for i in idx], path=strip,
                     title="nominal gait, first three steps")
    lines += _rl_demo(steps, out)
    lines.append(f"plots: {out}, {strip}, {out.with_name(out.stem + '_rl.png')}")
    return "\n".join(lines)


def _rl_demo(steps: int, out: Path) -> list[str]:
    """The paper's result with the shipped policies: where the original falls, RL-enhanced walks."""
    from .plotting import plot_tracking_and_torques
    from .walking import WalkConfig, walk

    from rl.policy import load_policy, shipped_policies  # the application layer (lazy)

    gait = _load_gait("rl_trajectory1")
    lines = ["", f"gait 'rl_trajectory1': {gait.speed:.3f} m/s, peak torque {gait.peak_torque:.1f} N m "
             "(the RL experiments' trajectory 1; docs/rl_results.md)",
             f"{'plant':<26} {'controller':<10} {'steps':>5} {'stop reason':<22} "
             f"{'max ||y||':>10} {'peak |u|':>9} {'wall s':>7}"]
    runs = {}
    cases = [(1.5, None, "scale1.5"), (3.0, None, "scale3"), (1.0, 45.0, "sat45")]
    for scale, limit, name in cases:
        if name not in shipped_policies():
            continue
        pol = load_policy(name)
        for controller in ("io", "rl"):
            cfg = WalkConfig(scale=scale, torque_limit=limit, steps=steps, controller=controller,
                             control_period=pol.agent_period)
            t0 = time.perf_counter()
            rep = walk(gait, cfg, hold=pol.hold if controller == "rl" else None)
            wall = time.perf_counter() - t0
            r = rep.result
            label = f"mass/inertia x {scale}" + (f", {limit:g} N m" if limit else "")
            ctl = "rl:" + name if controller == "rl" else "io"
            lines.append(f"{label:<26} {ctl:<10} {r.steps_completed:>5} {r.stop_reason:<22} "
                         f"{rep.max_tracking_error:>10.2e} {rep.peak_torque:>9.1f} {wall:>7.2f}")
            if scale == 3.0:
                runs[f"scale 3, {ctl}: {r.steps_completed} steps, {r.stop_reason}"] = (
                    r.t, rep.y_norm, r.u, r.impact_times)
    if runs:
        plot_tracking_and_torques(runs, path=out.with_name(out.stem + "_rl.png"))
    return lines


def _cmd_demo(args: argparse.Namespace) -> int:
    if args.pd:
        print(pd_fall_demo(Path(args.out)))
    else:
        print(walking_demo(Path(args.out), steps=args.steps))
    return 0


def load_rl_policy(name: str | None, controller: str):
    """The policy of ``--policy`` for ``--controller rl`` (imports :mod:`rl` lazily), or None.

    The RL-enhanced controller's learned terms live in the application package
    :mod:`rl`; the library modules of :mod:`rabbit_hzd` take them as a plain
    ``hold`` callable.
    """
    def fail(message: str):
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)  # bad arguments

    if controller != "rl":
        if name is not None:
            fail("--policy is only used with --controller rl")
        return None
    if name is None:
        fail("--controller rl needs --policy NAME (a shipped policy or a .pt file)")
    from rl.policy import PolicyError, load_policy
    try:
        return load_policy(name)
    except PolicyError as exc:
        fail(f"--policy: {exc}")


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .walking import WalkConfig, walk

    policy = load_rl_policy(args.policy, args.controller)
    gait = _load_gait(args.gait or (policy.gait if policy else "nominal"))
    epsilon = args.epsilon if args.epsilon is not None else (policy.epsilon if policy else 0.1)
    try:
        cfg = WalkConfig(scale=args.scale, torque_limit=args.torque_limit, steps=args.steps,
                         epsilon=epsilon, a=args.a, controller=args.controller, dt=args.dt,
                         method=args.method,
                         control_period=policy.agent_period if policy else 0.01)
    except ValueError as exc:
        print(f"error: {_cli_names(str(exc))}", file=sys.stderr)
        return 2
    for flag, path in (("-o/--output", args.output), ("--plot", args.plot)):
        if path:
            parent = Path(path).resolve().parent
            if not parent.is_dir():
                print(f"error: {flag} {path}: directory {parent} does not exist", file=sys.stderr)
                return 2
    x0 = None
    if args.perturb is not None:
        from .states import StateProjectionError, perturb_post_impact
        try:
            x0 = perturb_post_impact(RabbitModel(gait.params), gait.x_plus, args.perturb,
                                     np.random.default_rng(args.seed))
        except (StateProjectionError, ValueError) as exc:
            print(f"error: --perturb: {exc}", file=sys.stderr)
            return 2
    t0 = time.perf_counter()
    from .walking import GaitInconsistentError
    try:
        rep = walk(gait, cfg, x0=x0, hold=policy.hold if policy else None, check=not args.no_check)
    except GaitInconsistentError as exc:
        print(f"error: {str(exc).replace('check=False / --no-check', '--no-check')}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    r = rep.result
    summary = {"gait": gait.name, **rep.summary(), "wall_seconds": wall,
               "policy": policy.name if policy else None, "perturb": args.perturb,
               "seed": args.seed if args.perturb is not None else None}
    if args.output:
        if not str(args.output).endswith(".npz"):
            args.output = f"{args.output}.npz"  # the path numpy writes
        np.savez_compressed(args.output, t=r.t, x=r.x, u=r.u, lam=r.lam, phase=r.phase,
                            y_norm=rep.y_norm, impact_times=r.impact_times,
                            post_impact_states=r.post_impact_states,
                            pre_impact_states=r.pre_impact_states)
    if args.plot:
        from .plotting import plot_tracking_and_torques
        plot_tracking_and_torques({f"{args.controller}, scale {args.scale}": (
            r.t, rep.y_norm, r.u, r.impact_times)}, path=args.plot)
    if args.json:
        print(json.dumps(summary, allow_nan=False))
        return _numerical_exit(r)
    lim = "none" if cfg.torque_limit is None else f"{cfg.torque_limit:g} N m"
    print(f"gait '{gait.name}', plant scale {cfg.scale:g}, torque limit {lim}, controller "
          f"{cfg.controller}" + (f" (policy {policy.name})" if policy else "")
          + f", epsilon {cfg.epsilon:g}, a {cfg.a:g}"
          + (f", start perturbed by {args.perturb:g} (seed {args.seed})" if args.perturb is not None
             else ""))
    print(f"steps walked: {r.steps_completed} of {cfg.steps}; stopped: {r.stop_reason}"
          + (f" ({r.stop_detail})" if r.stop_detail else ""))
    per = rep.per_step_max_error
    if len(per):
        shown = ", ".join(f"{v:.2e}" for v in per[:10]) + (" ..." if len(per) > 10 else "")
        print(f"max ||y|| per step [rad]: {shown}")
    print(f"L_gL_f y along the gait nodes: condition number <= "
          f"{summary['max_decoupling_condition']:.1f}")
    print(f"max tracking error ||y||: {rep.max_tracking_error:.3e} rad; peak torque "
          f"{rep.peak_torque:.2f} N m; simulated {summary['simulated_time']:.2f} s in {wall:.2f} s")
    if args.output:
        print(f"saved {args.output}")
    if args.plot:
        print(f"plot {args.plot}")
    return _numerical_exit(r)


def _numerical_exit(result) -> int:
    """Exit code 3 with a warning when the integration (not the robot) failed, else 0."""
    if result.numerical_failure:
        print(f"warning: the simulation stopped on a numerical failure ({result.stop_reason}: "
              f"{result.stop_detail}), not a fall: use a smaller --dt or a larger --epsilon",
              file=sys.stderr)
        return 3
    return 0


def _cli_names(message: str) -> str:
    """Name the command-line flags instead of the WalkConfig fields in a validation message."""
    import re

    return re.sub(r"WalkConfig\.(\w+)", lambda m: "--" + m.group(1).replace("_", "-"), message)


def _cmd_cache(args: argparse.Namespace) -> int:
    from .compiled import cache_dir
    d = cache_dir()
    libs = sorted(d.glob("*.so")) if d.exists() else []
    size = sum(p.stat().st_size for p in libs)
    print(f"compiled-function cache {d}: {len(libs)} libraries, {size / 1e6:.1f} MB")
    if args.clear:
        for p in libs:
            p.unlink()
        print(f"removed {len(libs)} libraries (they are rebuilt on first use)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m rabbit_hzd`` argument parser."""
    ap = argparse.ArgumentParser(prog="python -m rabbit_hzd", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="run the main demonstration job")
    d.add_argument("--out", default="demo_output/walking.png", help="PNG to write")
    d.add_argument("--steps", type=int, default=20, help="steps per run (default 20)")
    d.add_argument("--pd", action="store_true",
                   help="instead: joint PD from standing until the swing foot strikes")
    d.set_defaults(func=_cmd_demo)
    s = sub.add_parser("simulate", help="walk a gait under the IO controller")
    s.add_argument("--gait", default=None,
                   help="shipped gait name or gait JSON file (default: nominal, or the policy's)")
    s.add_argument("--scale", type=float, default=1.0, help="plant mass/inertia scale (default 1)")
    s.add_argument("--torque-limit", type=float, default=None, help="torque saturation [N m]")
    s.add_argument("--steps", type=int, default=20, help="steps to walk (default 20)")
    s.add_argument("--epsilon", type=float, default=None,
                   help="psi_a epsilon [s] (default 0.1, or the policy's)")
    s.add_argument("--a", type=float, default=0.9, help="psi_a exponent (default 0.9)")
    s.add_argument("--controller", choices=["io", "oracle", "rl"], default="io",
                   help="io: nominal model; oracle: the plant's true model; rl: the RL-enhanced "
                   "controller of --policy")
    s.add_argument("--policy", default=None,
                   help="trained policy for --controller rl: a shipped name or a .pt file")
    s.add_argument("--perturb", type=float, default=None, metavar="SIGMA",
                   help="start from x+ with Gaussian noise of SIGMA on the joint angles [rad] and "
                   "rates [rad/s], projected onto the post-impact surface")
    s.add_argument("--seed", type=int, default=0, help="seed of --perturb (default 0)")
    s.add_argument("--no-check", action="store_true",
                   help="simulate a gait that fails its consistency checks (periodicity, virtual "
                   "constraints at the ends)")
    s.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s] (default 1e-3)")
    s.add_argument("--method", choices=["rk4", "dopri5"], default="rk4",
                   help="integrator: fixed-step RK4 (default) or adaptive Dormand-Prince 5(4)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("-o", "--output", help="save t, x, u, impact_times, ... as .npz")
    s.add_argument("--plot", help="PNG of ||y|| and the torques")
    s.set_defaults(func=_cmd_simulate)
    c = sub.add_parser("cache", help="show (or clear) the compiled-function cache")
    c.add_argument("--clear", action="store_true", help="delete every cached library")
    c.set_defaults(func=_cmd_cache)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    args = build_parser().parse_args(argv)
    return args.func(args)
