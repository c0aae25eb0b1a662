"""The core's command line: ``python -m rabbit_hzd.cli {simulate,cache}``.

``simulate`` walks a gait under the IO controller on the nominal model (``io``) or the plant's
(``oracle``) on a scaled, saturated plant and reports the tracking error and the torques.  The
applications' command line (:mod:`rabbit_lab.cli`, what ``python -m rabbit_hzd`` runs) builds on
these functions and adds the RL-enhanced controller, the demo, sweeps and animations.

Gait files are read with :func:`rabbit_hzd.gait.load_gait` (names of shipped gaits or paths of
gait files).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .controllers import NAMES, Controller, named_controller
from .model import RabbitModel
from .plant import parse_plant
from .stance_field import METHODS

__all__ = ["main", "build_parser", "add_simulate_arguments", "cmd_simulate", "check_simulate_args",
           "cmd_cache", "cli_names", "PLANT_HELP", "load_gait_or_exit", "positive_int", "numerical_exit",
           "HEADLINE_STEPS_SHOWN", "output_problem", "plot_suffixes", "cache_problem"]

HEADLINE_STEPS_SHOWN = 10
"""Steps shown in the torque panels of the tracking plots (the paper's figures show 10)."""


def output_problem(flag: str, path, suffixes: tuple[str, ...] | None = None) -> str | None:
    """What stops ``path`` (the value of ``flag``) from being written, or None.

    A name without one of ``suffixes`` (lower case, with the dot), a directory, a missing parent
    directory, or one in which no file can be made (tried: read-only places and ``/proc``) -- checked
    before any work, so a long run does not end in a traceback.
    """
    import os
    import tempfile

    p = Path(path)
    if suffixes and p.suffix.lower() not in suffixes:
        names = (" or ".join(suffixes) if len(suffixes) <= 3 else
                 ", ".join(x for x in (".png", ".pdf", ".svg") if x in suffixes) + " (or another of "
                 + " ".join(suffixes) + ")")
        return f"{flag} {path}: use a {names} file name"
    if p.is_dir():
        return f"{flag} {path} is a directory: give a file name in it"
    parent = p.resolve().parent
    if not parent.is_dir():
        return f"{flag} {path}: directory {parent} does not exist"
    try:
        fd, probe = tempfile.mkstemp(dir=parent, prefix=".rabbit-hzd-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return f"{flag} {path}: cannot write in {parent} ({exc.strerror or exc}): give another path"
    if p.exists() and not os.access(p, os.W_OK):
        return f"{flag} {path}: the file is not writable"
    return None


def plot_suffixes() -> tuple[str, ...]:
    """The file suffixes matplotlib can write (``--plot``)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return tuple(sorted("." + k for k in FigureCanvasBase.get_supported_filetypes()))


def quiet_pipe(run: Callable[[], int]) -> int:
    """``run()``, with a closed pipe on stdout (``... --json | head``) ending the command quietly: exit 0, no
    BrokenPipeError (stdout is pointed at /dev/null so that Python's last flush does not fail either)."""
    import os

    try:
        return run()
    except BrokenPipeError:
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 0


def cache_problem() -> str | None:
    """The compile cache's problem (an unusable ``$RABBIT_HZD_CACHE``, a bad ``$RABBIT_HZD_CACHE_MAX``), checked
    before any work, or None."""
    from .compiled import CacheDirError, cache_limit, check_cache_dir, compilation_enabled, compiler_problem

    try:
        cache_limit()
    except ValueError as exc:
        return str(exc)
    if compiler_problem():
        return compiler_problem()
    if not compilation_enabled():
        return None
    try:
        check_cache_dir(writable=False)  # a read-only cache of built libraries is fine
    except CacheDirError as exc:
        return str(exc)
    return None


def load_gait_or_exit(name_or_path: str):
    """The gait ``name_or_path``, or ``error: ...`` naming what is wrong with it on stderr and
    ``SystemExit(2)`` (a bad argument)."""
    from .gait import GaitFileError, load_gait
    try:
        return load_gait(name_or_path)
    except (GaitFileError, OSError, ValueError) as exc:
        print(f"error: --gait: {exc}", file=sys.stderr)
        raise SystemExit(2) from None



def check_simulate_args(args: argparse.Namespace) -> str | None:
    """The first error of ``simulate``'s integration flags (``--seed``, ``--rtol``), or None."""
    if args.gait is not None and not str(args.gait).strip():
        return "--gait '': give a shipped gait name (rabbit_hzd.gait.available_gaits()) or a gait file, or drop --gait"
    if args.seed < 0:
        return f"--seed must be a non-negative integer, got {args.seed}"
    if args.rtol is not None and args.method not in ("dopri5", "dop853"):
        return (f"--rtol is the tolerance of the adaptive methods (--method dopri5 or dop853); "
                f"{args.method} steps with --dt")
    return None


def controller_of_args(args: argparse.Namespace) -> Controller:
    """The controller of ``--controller`` (a name of :data:`~rabbit_hzd.controllers.REGISTRY`, a composed
    name, or a user's ``module:attribute``, imported here) with ``--epsilon``, ``--a`` and
    ``--torque-limit``; a policy's name is made concrete (:func:`rabbit_hzd.controllers.resolve`).

    Raises ``ValueError`` with one line naming the flag and the fix."""
    from .controllers import ControllerDefinitionError, resolve

    try:
        c = named_controller(args.controller, epsilon=args.epsilon, a=args.a, torque_limit=args.torque_limit)
        if c.is_user:
            c.law.load()  # type: ignore[union-attr]
        return resolve(c)[0]
    except ControllerDefinitionError as exc:
        raise ValueError(controller_message(args.controller, str(exc))) from None


def controller_message(name: str, text: str) -> str:
    """A controller's error as the command lines give it: ``--controller NAME: what is wrong``."""
    import re

    text = re.sub(r"^controller (?:'[^']*'|\S+): ", "", text)
    text = cli_names(text)
    return text if text.startswith("--") else f"--controller {name}: {text}"


def cmd_simulate(args: argparse.Namespace, spec: Controller | None = None,
                 default_gait: str = "nominal") -> int:
    """``simulate``: walk a gait under ``spec`` (default: ``--controller``, ``--epsilon``, ``--a``,
    ``--torque-limit``) and report; the applications pass the concrete controller of a policy."""
    from .walking import GaitInconsistentError, WalkConfig, walk

    problem = check_simulate_args(args)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    rtol = 1e-8 if args.rtol is None else args.rtol
    gait = load_gait_or_exit(args.gait or default_gait)
    try:
        if spec is None:
            spec = controller_of_args(args)
        engine = getattr(args, "engine", "rigid")
        cfg = WalkConfig(plant=parse_plant(args.plant, scale=args.scale), controller=spec, steps=args.steps,
                         dt=args.dt, method=args.method, rtol=rtol, atol=rtol * 1e-2, engine=engine,
                         **engine_settings(getattr(args, "contact", None), getattr(args, "sensing", None), engine))
    except ValueError as exc:
        print(f"error: {cli_names(str(exc))}", file=sys.stderr)
        return 2
    source = spec.held_correction.source if spec.held_correction is not None else None
    if args.output and not Path(args.output).suffix and not Path(args.output).is_dir():
        args.output = f"{args.output}.npz"  # numpy's convention, said in the "saved" line
    if args.output and Path(args.output).suffix.lower() == ".npz" and not str(args.output).endswith(".npz"):
        print(f"error: -o/--output {args.output}: write the suffix as .npz (numpy adds .npz to any other)",
              file=sys.stderr)
        return 2
    for flag, path, suffixes in (("-o/--output", args.output, (".npz",)), ("--plot", args.plot, None)):
        if path:
            problem = output_problem(flag, path, suffixes or plot_suffixes())
            if problem:
                print(f"error: {problem}", file=sys.stderr)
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
    try:
        rep = walk(gait, cfg, x0=x0, check=not args.no_check)
    except GaitInconsistentError as exc:
        print(f"error: {str(exc).replace('check=False / --no-check', '--no-check')}", file=sys.stderr)
        return 2
    except ImportError as exc:  # the MuJoCo engine without its extra
        print(f"error: --engine {cfg.engine}: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    r = rep.result
    summary = {"gait": gait.name, **rep.summary(), "engine": cfg.engine, "wall_seconds": wall,
               "policy": source or None, "perturb": args.perturb,
               "seed": args.seed if args.perturb is not None else None}
    if args.output:  # a .npz name (checked above), written atomically (two runs on one file: one whole file)
        from .files import atomic_path

        with atomic_path(args.output) as staged, open(staged, "wb") as fh:
            np.savez_compressed(fh, t=r.t, x=r.x, u=r.u, lam=r.lam, phase=r.phase,
                                y_norm=rep.y_norm, impact_times=r.impact_times,
                                post_impact_states=r.post_impact_states,
                                pre_impact_states=r.pre_impact_states,
                                stance_foot_x=r.stance_foot_x, stop_reason=np.str_(r.stop_reason),
                                fell=np.bool_(r.fell),
                                label=np.str_(f"{gait.name}, {cfg.plant.describe()}, {spec.name}"
                                              + (f" ({source})" if source else "")),
                                params=np.str_(json.dumps(gait.params.to_dict())))
    if args.plot:
        from .plotting import Trace, plot_tracking
        plot_tracking([Trace.from_report(rep, f"{spec.name}, scale {args.scale:g}")],
                      steps_shown=args.steps_shown, path=args.plot,
                      title=f"gait '{gait.name}'")
    if args.json:
        print(json.dumps(summary, allow_nan=False))
        return numerical_exit(r, cfg)
    lim = "none" if spec.torque_limit is None else f"{spec.torque_limit:g} N m"
    plant = f"plant scale {cfg.scale:g}" if cfg.plant.is_uniform else f"plant {cfg.plant.describe()}"
    print(f"gait '{gait.name}', {plant}, torque limit {lim}, controller "
          f"{spec.name}" + (f" ({source})" if source else "")
          + f", epsilon {spec.epsilon:g}, a {spec.a:g}"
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
    qp = r.stats.get("qp")
    if qp is not None and spec.clf is not None:
        print(f"CLF-QP ({qp['solver']}, every {spec.clf.period * 1e3:g} ms): {qp['solves']} solves, "
              f"{qp['failed']} failed (KKT check; the saturated u_IO applied), {qp['relaxed']} relaxed, "
              f"{qp['bounded']} at the torque bound"
              + (f", {qp['contact_dropped']} without the contact rows (infeasible with them)"
                 if spec.clf.contact else "")
              + f"; solve median {qp['solve_us_median']:.2f} us")
    if args.output:
        print(f"saved {args.output}")
    if args.plot:
        print(f"plot {args.plot}")
    return numerical_exit(r, cfg)


def numerical_exit(result, config=None) -> int:
    """Exit code 3 with a warning when the integration (not the robot) failed, else 0. The hint names only the
    changes that can help at ``config`` (a :class:`~rabbit_hzd.walking.WalkConfig`): a smaller ``--dt`` above
    the shortest step, a larger ``--epsilon`` below 1 s (psi_a's gains are 1/epsilon^2), the adaptive method."""
    if not result.numerical_failure:
        return 0
    hints = []
    if config is None:
        hints = ["a smaller --dt", "a larger --epsilon"]
    else:
        from .walking import MIN_DT

        eps = config.controller.epsilon
        if config.method == "rk4" and config.dt > 2 * MIN_DT:
            hints.append(f"a smaller --dt (now {config.dt:g} s)")
        if eps is not None and eps < 1.0:
            hints.append(f"a larger --epsilon (now {eps:g} s)")
        if config.method == "rk4":
            hints.append("--method dop853")
    hint = (": use " + " or ".join(hints)) if hints else (": the settings leave nothing to change for the "
                                                          "integrator; check the controller and the plant")
    print(f"warning: the simulation stopped on a numerical failure ({result.stop_reason}: "
          f"{result.stop_detail}), not a fall{hint}", file=sys.stderr)
    return 3


def cli_names(message: str) -> str:
    """Name the command-line flags instead of the WalkConfig / ControllerSpec fields in a message."""
    import re

    message = re.sub(r"PlantSpec\.(\w+)", lambda m: f"--plant {m.group(1)}", message)
    message = message.replace("the controller's epsilon", "--epsilon")
    message = re.sub(r"(?:IOLaw|QpLaw)\.(epsilon|a)\b", lambda m: "--" + m.group(1), message)
    message = message.replace("TorqueLimit.value", "--torque-limit")
    return re.sub(r"(?:WalkConfig|ControllerSpec)\.(\w+)", lambda m: "--" + m.group(1).replace("_", "-"),
                  message)


def cmd_cache(args: argparse.Namespace) -> int:
    """``cache``: show (or with ``--clear`` delete) the compiled-function cache."""
    from .compiled import cache_dir, package_libraries
    d = cache_dir()
    libs = package_libraries(d) if d.is_dir() else []
    size = sum(p.stat().st_size for p in libs)
    print(f"compiled-function cache {d}: {len(libs)} libraries, {size / 1e6:.1f} MB")
    if args.clear:
        removed = 0
        for p in libs:  # the package's own libraries only: a user's files in the folder are left alone
            try:
                p.unlink()
                p.with_name(p.name + ".sha256").unlink(missing_ok=True)
                removed += 1
            except OSError as exc:
                print(f"error: cannot remove {p.name} from the cache {d}: {exc.strerror or exc}; make the folder "
                      "writable or set RABBIT_HZD_CACHE to another one", file=sys.stderr)
                return 2
        print(f"removed {removed} libraries (they are rebuilt on first use)")
    return 0


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


PLANT_HELP = ("how the plant differs from the model besides --scale: key=value,... or a JSON file, keys "
              "torso_scale, femur_scale, tibia_scale, torso_com_shift [m], payload_mass [kg], "
              "payload_position [m], joint_damping [N m s/rad], actuator_lag [s] (rabbit_hzd.plant)")
"""Help of ``--plant``."""

CONTROLLER_HELP = ("io: the IO controller on the nominal model; oracle: on the plant's true model; "
                   "clf-qp / clf-qp-oracle: the torque-bounded CLF-QP on the same (solved in the compiled "
                   "loop every 1 ms); clf-qp-contact / clf-qp-oracle-contact: with the model's unilateral "
                   "contact and friction cone (0.9 mu, normal force >= 20 N) in the QP; adaptive-io: the IO "
                   "controller with the mass scale estimated online; adaptive-io-damping: the joint damping "
                   "estimated and compensated too; adaptive-io-inertial: the IO controller of the model whose "
                   "inertial parameters, damping and motor lag are estimated online; adaptive-io-inertial-s2: the same "
                   "started from a uniform scale of 2; adaptive-clf-qp[-damping][-contact]: the CLF-QP on the mass "
                   "scale (and damping) estimated every 1 ms from the torques it applied")
"""Help of ``--controller`` for the core's controllers."""


def add_simulate_arguments(s: argparse.ArgumentParser, controllers=NAMES,
                           controller_help: str = CONTROLLER_HELP,
                           gait_help: str = "shipped gait name or gait JSON file (default: nominal)",
                           epsilon_help: str = "psi_a epsilon [s] (default 0.1)") -> None:
    """The arguments of ``simulate`` (the applications add ``--policy``)."""
    s.add_argument("--gait", default=None, help=gait_help)
    s.add_argument("--scale", type=float, default=1.0, help="plant mass/inertia scale (default 1)")
    s.add_argument("--plant", default=None, metavar="SPEC", help=PLANT_HELP)
    s.add_argument("--torque-limit", type=float, default=None, help="torque saturation [N m]")
    s.add_argument("--steps", type=int, default=20, help="steps to walk (default 20)")
    s.add_argument("--epsilon", type=float, default=None, help=epsilon_help)
    s.add_argument("--a", type=float, default=0.9, help="psi_a exponent (default 0.9)")
    s.add_argument("--controller", default="io", metavar="NAME",
                   help=controller_help + "; or any name of `python -m rabbit_hzd controllers` (e.g. io@limit=45), "
                   "or a user's law module:attribute (a factory(gait, params))")
    s.add_argument("--perturb", type=float, default=None, metavar="SIGMA",
                   help="start from x+ with Gaussian noise of SIGMA on the joint angles [rad] and "
                   "rates [rad/s], projected onto the post-impact surface")
    s.add_argument("--seed", type=int, default=0, help="seed of --perturb (default 0)")
    s.add_argument("--no-check", action="store_true",
                   help="simulate a gait that fails its consistency checks (periodicity, virtual "
                   "constraints at the ends)")
    s.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s] (default 1e-3)")
    s.add_argument("--method", choices=list(METHODS), default="rk4",
                   help="integrator: fixed-step RK4 (default), adaptive Dormand-Prince 5(4) or "
                   "8(5,3) (high accuracy; with --rtol)")
    s.add_argument("--rtol", type=float, default=None,
                   help="relative tolerance of the adaptive methods (atol = rtol/100; default 1e-8)")
    s.add_argument("--engine", choices=["rigid", "mujoco"], default="rigid",
                   help="the plant's engine: the package's rigid hybrid model (default) or MuJoCo's compliant "
                   "contact (the mujoco extra)")
    s.add_argument("--contact", metavar="KEY=VALUE,...",
                   help="with --engine mujoco: MujocoContact fields (time_constant, damping_ratio, mu, foot_radius, "
                   "timestep, integrator)")
    s.add_argument("--sensing", metavar="KEY=VALUE,...",
                   help="with --engine mujoco: MujocoSensing fields (control_period, delay, encoder_noise, "
                   "imu_noise, seed, touchdown_hold, ...)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("-o", "--output", help="save t, x, u, impact_times, ... as a .npz file (a name without a "
                   "suffix gets .npz)")
    s.add_argument("--plot", help="PNG of ||y|| and the torques")
    s.add_argument("--steps-shown", type=positive_int, default=HEADLINE_STEPS_SHOWN,
                   help="steps shown in --plot's torque panels (default 10, the paper's)")


def _key_values(flag: str, text: str, cls) -> Any:
    """``KEY=VALUE,...`` into ``cls`` (numbers where they parse, else text), naming a bad field."""
    import dataclasses

    fields = {f.name for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for part in (p.strip() for p in text.split(",") if p.strip()):
        key, eq, value = part.partition("=")
        key = key.strip()
        if not eq or key not in fields:
            raise ValueError(f"{flag} {part!r}: give KEY=VALUE with KEY one of {', '.join(sorted(fields))}")
        v: Any = value.strip()
        try:
            v = int(v) if key in ("delay", "seed") else float(v)
        except ValueError:
            if key != "integrator":
                raise ValueError(f"{flag} {key}={value}: give a number") from None
        values[key] = v
    return cls(**values)


def engine_settings(contact: str | None, sensing: str | None, engine: str) -> dict:
    """``WalkConfig``'s ``contact`` and ``sensing`` from ``--contact`` and ``--sensing``."""
    from .mujoco_plant import MujocoContact
    from .mujoco_sim import MujocoSensing

    if engine != "mujoco" and (contact or sensing):
        raise ValueError("--contact and --sensing are the MuJoCo engine's: add --engine mujoco")
    out = {}
    if contact:
        out["contact"] = _key_values("--contact", contact, MujocoContact)
    if sensing:
        out["sensing"] = _key_values("--sensing", sensing, MujocoSensing)
    return out


def add_cache_arguments(c: argparse.ArgumentParser) -> None:
    """The arguments of ``cache``."""
    c.add_argument("--clear", action="store_true", help="delete every cached library")


def build_parser() -> argparse.ArgumentParser:
    """The core's argument parser (``simulate`` with io / oracle, ``cache``)."""
    ap = argparse.ArgumentParser(prog="python -m rabbit_hzd.cli", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="walk a gait under the IO controller")
    add_simulate_arguments(s)
    s.set_defaults(func=cmd_simulate)
    c = sub.add_parser("cache", help="show (or clear) the compiled-function cache")
    add_cache_arguments(c)
    c.set_defaults(func=cmd_cache)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point of the core's command line; returns the process exit code."""
    args = build_parser().parse_args(argv)
    problem = None if args.func is cmd_cache else cache_problem()  # `cache` shows any directory
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
