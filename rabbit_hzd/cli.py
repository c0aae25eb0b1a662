"""Command-line interface of :mod:`rabbit_hzd`: ``demo`` and ``simulate``.

Gait files are read with :func:`rabbit_hzd.gait.load_gait` (names of shipped gaits
or paths of gait files).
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

from .feedback import JointPD
from .model import RabbitModel
from .params import RabbitParams
from .closed_loop import METHODS
from .simulator import simulate
from .states import standing_state

__all__ = ["main", "standing_state", "pd_fall_demo", "walking_demo"]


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
    from .gait import GaitFileError, load_gait
    try:
        return load_gait(name_or_path)
    except (GaitFileError, FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: {exc}") from None


HEADLINE_STEPS_SHOWN = 10
"""Steps shown in the demo's torque panels (the paper's figures show 10)."""


def _demo_row(label: str, ctl: str, rep, wall: float) -> str:
    r = rep.result
    return (f"{label:<26} {ctl:<12} {r.steps_completed:>5} {r.stop_reason:<22} "
            f"{rep.max_tracking_error:>10.2e} {rep.peak_torque:>9.1f} {wall:>7.2f}")


_DEMO_HEADER = (f"{'plant':<26} {'controller':<12} {'steps':>5} {'stop reason':<22} "
                f"{'max ||y||':>10} {'peak |u|':>9} {'wall s':>7}")


def walking_demo(out: Path, steps: int = 20, animation: bool = True,
                 steps_shown: int = HEADLINE_STEPS_SHOWN) -> str:
    """The main job: the paper's headline with the shipped policies, then the nominal gait.

    1. Gait ``rl_trajectory1`` on the plant with masses and inertias x 3: the original IO
       controller (nominal model) falls, the RL-enhanced controller (shipped policy
       ``scale3``) walks, the oracle (the plant's own model) beside them. Written to
       ``out`` (figure), ``<stem>_scale3.gif`` (animation) and ``<stem>_summary.md`` (table).
    2. The other shipped policies (scale 1.5, 45 N m) against the original: ``<stem>_rl.png``.
    3. The 0.75 m/s ``nominal`` gait on the nominal and the x1.5 plant: ``<stem>_nominal.png``,
       ``<stem>_stick.png``.
    """
    from .plotting import Trace, plot_stick_strip, plot_tracking
    from .walking import WalkConfig, walk

    out.parent.mkdir(parents=True, exist_ok=True)
    shown = max(1, min(steps_shown, steps))
    lines, md = _rl_demo(steps, out, shown, animation)

    gait = _load_gait("nominal")
    lines += ["", f"gait 'nominal': {gait.speed:.3f} m/s, step {gait.step_length:.3f} m, "
              f"{gait.duration:.3f} s, peak torque {gait.peak_torque:.1f} N m", _DEMO_HEADER]
    traces = []
    reports = []
    for scale, controller in ((1.0, "io"), (1.5, "io"), (1.5, "oracle")):
        t0 = time.perf_counter()
        rep = walk(gait, WalkConfig(scale=scale, steps=steps, controller=controller))
        wall = time.perf_counter() - t0
        reports.append(rep)
        label = "nominal model" if scale == 1.0 else f"mass/inertia x {scale}"
        lines.append(_demo_row(label, controller, rep, wall))
        traces.append(Trace.from_report(rep, f"{label}, {controller}",
                                        **({"ls": "--"} if controller == "oracle" else {})))
    nominal_png = out.with_name(out.stem + "_nominal.png")
    plot_tracking(traces, steps_shown=shown, path=nominal_png,
                  title="nominal gait (0.75 m/s): original IO and oracle")
    strip = out.with_name(out.stem + "_stick.png")
    r0 = reports[0].result
    idx = np.linspace(0, np.searchsorted(r0.t, min(r0.t[-1], 3 * gait.duration)) - 1, 12).astype(int)
    plot_stick_strip(reports[0].extra["plant"], [r0.x[i] for i in idx], path=strip,
                     title="nominal gait, first three steps")
    written = [out, out.with_name(out.stem + "_rl.png"), nominal_png, strip]
    if animation:
        written.insert(1, out.with_name(out.stem + "_scale3.gif"))
    summary = out.with_name(out.stem + "_summary.md")
    summary.write_text("\n".join(md + ["", "```", *lines, "```", ""]))
    written.append(summary)
    lines.append("wrote " + ", ".join(str(p) for p in written if p.exists()))
    return "\n".join(lines)


def _rl_demo(steps: int, out: Path, shown: int, animation: bool) -> tuple[list[str], list[str]]:
    """The paper's result with the shipped policies: where the original falls, RL-enhanced walks."""
    from .plotting import Trace, animate, plot_tracking
    from .walking import WalkConfig, walk

    from .policies import PolicySourceError, policy_source

    try:
        source = policy_source()
    except PolicySourceError as exc:
        raise SystemExit(f"error: the demo needs the shipped RL policies: {exc}") from None
    load_policy, shipped_policies = source.load, source.available

    gait = _load_gait("rl_trajectory1")
    lines = [f"gait 'rl_trajectory1': {gait.speed:.3f} m/s, peak torque {gait.peak_torque:.1f} N m "
             "(the RL experiments' trajectory 1; docs/rl_results.md)", _DEMO_HEADER]
    md = ["# `make demo`: the RL-enhanced IO controller on RABBIT", "",
          f"Gait `rl_trajectory1` ({gait.speed:.2f} m/s), {steps} steps from x+, epsilon 0.1.", "",
          "| plant | controller | steps | stop reason | max \\|\\|y\\|\\| [rad] | peak \\|u\\| [N m] |",
          "|---|---|---|---|---|---|"]
    available = shipped_policies()
    cases = [(3.0, None, "scale3", ("io", "rl", "oracle")), (1.5, None, "scale1.5", ("io", "rl")),
             (1.0, 45.0, "sat45", ("io", "rl"))]
    headline, others, reports3 = [], [], {}
    for scale, limit, name, controllers in cases:
        if name not in available:
            lines.append(f"(shipped policy {name!r} missing: its rows are skipped)")
            continue
        pol = load_policy(name)
        for controller in controllers:
            cfg = WalkConfig(scale=scale, torque_limit=limit, steps=steps, controller=controller,
                             epsilon=pol.epsilon, control_period=pol.agent_period)
            t0 = time.perf_counter()
            rep = walk(gait, cfg, hold=pol.hold if controller == "rl" else None)
            wall = time.perf_counter() - t0
            r = rep.result
            label = f"mass/inertia x {scale}" + (f", {limit:g} N m" if limit else "")
            ctl = {"rl": "rl:" + name, "io": "io", "oracle": "oracle"}[controller]
            lines.append(_demo_row(label, ctl, rep, wall))
            md.append(f"| {label} | {ctl} | {r.steps_completed} | {r.stop_reason} | "
                      f"{rep.max_tracking_error:.3g} | {rep.peak_torque:.1f} |")
            nice = {"io": "original IO", "rl": f"RL-enhanced ({name})", "oracle": "oracle"}[controller]
            style = {"ls": "--", "color": "0.35"} if controller == "oracle" else {}
            tr = Trace.from_report(rep, nice if scale == 3.0 else f"{label}: {nice}", **style)
            (headline if scale == 3.0 else others).append(tr)
            if scale == 3.0:
                reports3[controller] = rep
    if headline:
        plot_tracking(headline, steps_shown=shown, path=out,
                      title="masses and inertias x 3 (paper Fig. 2, right): original IO falls, "
                      "RL-enhanced walks")
        md += ["", f"![tracking error and torques]({out.name})"]
    if others:
        plot_tracking(others, steps_shown=shown, path=out.with_name(out.stem + "_rl.png"),
                      title="scale 1.5 and 45 N m (paper Figs. 2 left, 3): original IO and RL-enhanced")
    if animation and "rl" in reports3:
        gif = out.with_name(out.stem + "_scale3.gif")
        t_max = min(3.0, float(reports3["rl"].result.t[-1]))
        animate({"RL-enhanced (scale3 policy)": reports3["rl"],
                 "original IO controller": reports3["io"]}, t_max=t_max, fps=20, dpi=60, path=gif,
                title="masses and inertias x 3")
        md += ["", f"![animation]({gif.name})"]
    return lines, md


def _cmd_demo(args: argparse.Namespace) -> int:
    if args.pd:
        print(pd_fall_demo(Path(args.out)))
    else:
        print(walking_demo(Path(args.out), steps=args.steps, animation=not args.no_animation,
                           steps_shown=args.steps_shown))
    return 0


def load_rl_policy(name: str | None, controller: str):
    """The policy of ``--policy`` for ``--controller rl``, or None.

    Policies are looked up through the policy source ``rl`` (:mod:`rabbit_hzd.policies`, an
    entry point registered by the :mod:`rl` package): :mod:`rabbit_hzd` never imports
    :mod:`rl`, and the library modules take the learned terms as a plain ``hold`` callable.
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
    from .policies import PolicySourceError, policy_source
    try:
        source = policy_source()
    except PolicySourceError as exc:
        fail(f"--policy: {exc}")
    try:
        return source.load(name)
    except source.errors as exc:
        fail(f"--policy: {exc}")


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .walking import WalkConfig, walk

    if args.seed < 0:
        print(f"error: --seed must be a non-negative integer, got {args.seed}", file=sys.stderr)
        return 2
    if args.rtol is not None and args.method not in ("dopri5", "dop853"):
        print(f"error: --rtol is the tolerance of the adaptive methods (--method dopri5 or dop853); "
              f"{args.method} steps with --dt", file=sys.stderr)
        return 2
    args.rtol = 1e-8 if args.rtol is None else args.rtol
    policy = load_rl_policy(args.policy, args.controller)
    gait = _load_gait(args.gait or (policy.gait if policy else "nominal"))
    epsilon = args.epsilon if args.epsilon is not None else (policy.epsilon if policy else 0.1)
    try:
        cfg = WalkConfig(scale=args.scale, torque_limit=args.torque_limit, steps=args.steps,
                         epsilon=epsilon, a=args.a, controller=args.controller, dt=args.dt,
                         method=args.method, rtol=args.rtol, atol=args.rtol * 1e-2,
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
                            pre_impact_states=r.pre_impact_states,
                            stance_foot_x=r.stance_foot_x, stop_reason=np.str_(r.stop_reason),
                            fell=np.bool_(r.fell),
                            label=np.str_(f"{gait.name}, scale {cfg.scale:g}, {cfg.controller}"
                                          + (f" ({policy.name})" if policy else "")),
                            params=np.str_(json.dumps(gait.params.to_dict())))
    if args.plot:
        from .plotting import Trace, plot_tracking
        plot_tracking([Trace.from_report(rep, f"{args.controller}, scale {args.scale:g}")],
                      steps_shown=args.steps_shown, path=args.plot,
                      title=f"gait '{gait.name}'")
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


def _cmd_animate(args: argparse.Namespace) -> int:
    from .plotting import animate

    out = Path(args.output)
    if args.mp4 and out.suffix.lower() != ".mp4":
        out = out.with_suffix(".mp4")
    if out.suffix.lower() not in (".gif", ".mp4"):
        print(f"error: -o/--output {out}: use a .gif or .mp4 file name", file=sys.stderr)
        return 2
    if not out.resolve().parent.is_dir():
        print(f"error: -o/--output {out}: directory {out.resolve().parent} does not exist",
              file=sys.stderr)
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
        try:
            data = np.load(path, allow_pickle=False)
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
    from .sweep import (SweepFileError, check_grid_file, make_grid, parse_limits, parse_range, plot_sweep,
                        read_rows, run_sweep, task_key)

    def fail(msg: str) -> int:
        print(f"error: {msg}", file=sys.stderr)
        return 2

    try:
        grid = make_grid(args.gait, [c.strip() for c in args.controllers.split(",") if c.strip()],
                         parse_range(args.scales, "--scales"), parse_limits(args.torque_limits),
                         parse_range(args.epsilons, "--epsilons"), seeds=args.seeds,
                         steps=args.steps, perturb=args.perturb, a=args.a)
    except ValueError as exc:
        return fail(str(exc))
    try:
        _load_gait(args.gait)
    except SystemExit as exc:
        return fail(f"--gait: {str(exc.code).removeprefix('error: ')}")
    out = Path(args.output)
    parquet = out.suffix.lower() == ".parquet"
    if out.suffix.lower() not in (".csv", ".parquet"):
        return fail(f"-o/--output {out}: use a .csv or .parquet file name")
    if not out.resolve().parent.is_dir():
        return fail(f"-o/--output {out}: directory {out.resolve().parent} does not exist")
    if args.plot and not Path(args.plot).resolve().parent.is_dir():
        return fail(f"--plot {args.plot}: directory {Path(args.plot).resolve().parent} does not exist")
    if parquet:
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            return fail("Parquet output needs pyarrow (pip install pyarrow, or the [cluster] "
                        "extra); or write a .csv")
    rows_csv = out.with_name(out.name + ".csv") if parquet else out  # the rows, as they complete
    if args.ray is not None:
        try:
            import ray  # noqa: F401
        except ImportError:
            return fail("--ray needs Ray: pip install '.[cluster]' (or pip install ray)")
    for c in {c for c in args.controllers.split(",") if c.startswith("rl:")}:
        try:
            load_rl_policy(c[3:], "rl")  # fail here, not in every worker
        except SystemExit:
            return 2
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
        pq.write_table(table, out)
    by_ctl: dict[str, list[int]] = {}
    for r in rows:
        by_ctl.setdefault(r["controller"], []).append(int(r["steps_walked"]) == int(r["steps"]))
    print(f"{len(new)} runs in {wall:.1f} s ({len(new) / wall if wall > 0 else 0:.2f} runs/s); "
          f"{len(rows)} rows in {out}")
    for ctl, ok in by_ctl.items():
        print(f"  {ctl:<16} walked every step in {sum(ok)} of {len(ok)} runs")
    if args.plot:
        plot_sweep(rows, path=args.plot)
        print(f"plot {args.plot}")
    return 0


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


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m rabbit_hzd`` argument parser."""
    ap = argparse.ArgumentParser(prog="python -m rabbit_hzd", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="run the main demonstration job")
    d.add_argument("--out", default="demo_output/walking.png", help="PNG to write")
    d.add_argument("--steps", type=int, default=20, help="steps per run (default 20)")
    d.add_argument("--steps-shown", type=_positive_int, default=HEADLINE_STEPS_SHOWN,
                   help="steps shown in the torque panels (default 10, the paper's)")
    d.add_argument("--no-animation", action="store_true", help="skip the GIF (a few seconds)")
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
    s.add_argument("--method", choices=list(METHODS), default="rk4",
                   help="integrator: fixed-step RK4 (default), adaptive Dormand-Prince 5(4) or "
                   "8(5,3) (high accuracy; with --rtol)")
    s.add_argument("--rtol", type=float, default=None,
                   help="relative tolerance of the adaptive methods (atol = rtol/100; default 1e-8)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("-o", "--output", help="save t, x, u, impact_times, ... as .npz")
    s.add_argument("--plot", help="PNG of ||y|| and the torques")
    s.add_argument("--steps-shown", type=_positive_int, default=HEADLINE_STEPS_SHOWN,
                   help="steps shown in --plot's torque panels (default 10, the paper's)")
    s.set_defaults(func=_cmd_simulate)
    an = sub.add_parser("animate", help="stick-figure animation (GIF/MP4) of runs saved by simulate -o")
    an.add_argument("runs", nargs="+", help="run files (.npz) written by `simulate -o`; one panel each")
    an.add_argument("-o", "--output", default="walk.gif", help="output .gif (or .mp4) (default walk.gif)")
    an.add_argument("--mp4", action="store_true", help="write MP4 with ffmpeg instead of a GIF")
    an.add_argument("--speed", type=float, default=1.0,
                    help="playback speed relative to real time (default 1)")
    an.add_argument("--fps", type=_positive_int, default=25, help="frames per second (default 25)")
    an.add_argument("--t-max", type=float, default=None, help="stop at this simulated time [s]")
    an.add_argument("--dpi", type=_positive_int, default=80, help="resolution (default 80)")
    an.add_argument("--labels", default=None, help="comma-separated panel titles")
    an.set_defaults(func=_cmd_animate)
    sw = sub.add_parser("sweep", help="robustness map: walk a grid of scale x torque limit x epsilon")
    sw.add_argument("--gait", default="nominal", help="shipped gait name or gait file (default nominal)")
    sw.add_argument("--controllers", default="io,oracle",
                    help="comma-separated: io, oracle, rl:POLICY (default io,oracle)")
    sw.add_argument("--scales", default="1,1.5,3", help="start:stop:step or a list (default 1,1.5,3)")
    sw.add_argument("--torque-limits", default="none", help="e.g. none,45,105,155 (default none)")
    sw.add_argument("--epsilons", default="0.1", help="psi_a epsilons [s] (default 0.1)")
    sw.add_argument("--a", type=float, default=0.9, help="psi_a exponent (default 0.9)")
    sw.add_argument("--steps", type=_positive_int, default=50, help="steps per run (default 50)")
    sw.add_argument("--seeds", type=_positive_int, default=1,
                    help="perturbed starts per grid point (needs --perturb; default 1)")
    sw.add_argument("--perturb", type=float, default=None, metavar="SIGMA",
                    help="start from x+ perturbed by SIGMA [rad, rad/s] (default: from x+)")
    sw.add_argument("-o", "--output", default="sweep.csv",
                    help="rows, written as they complete (.csv; .parquet needs pyarrow); an "
                    "existing file is resumed (default sweep.csv)")
    sw.add_argument("--plot", default=None, help="PNG of the heat maps")
    sw.add_argument("--workers", type=_positive_int, default=None,
                    help="local worker processes (default: the machine's cores)")
    sw.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                    help="run on Ray (ray.init(address=ADDRESS); local Ray without an address)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.add_argument("--append", action="store_true",
                    help="add this grid's rows to an output that holds another grid's (refused without)")
    sw.set_defaults(func=_cmd_sweep)
    c = sub.add_parser("cache", help="show (or clear) the compiled-function cache")
    c.add_argument("--clear", action="store_true", help="delete every cached library")
    c.set_defaults(func=_cmd_cache)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    args = build_parser().parse_args(argv)
    return args.func(args)
