"""Command-line interface of :mod:`rabbit_hzd`."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from .feedback import JointPD
from .model import RabbitModel
from .params import RabbitParams
from .simulator import simulate

__all__ = ["main", "standing_state", "pd_fall_demo"]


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


def _cmd_demo(args: argparse.Namespace) -> int:
    print(pd_fall_demo(Path(args.out)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m rabbit_hzd`` argument parser."""
    ap = argparse.ArgumentParser(prog="python -m rabbit_hzd", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="run the main demonstration job")
    d.add_argument("--out", default="demo_output/demo.png", help="PNG to write")
    d.set_defaults(func=_cmd_demo)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    args = build_parser().parse_args(argv)
    return args.func(args)
