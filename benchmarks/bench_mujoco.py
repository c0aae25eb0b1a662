"""Benchmark: a walk on the MuJoCo engine against the package's compiled rigid walk of the same gait.

Run:  python benchmarks/bench_mujoco.py [--steps 200] [--python-steps 20] [--repeat 3]

The IO controller (epsilon 0.1) walks ``rl_trajectory1`` on the nominal plant from x+:

- ``rigid``: the package's compiled hybrid loop (``WalkConfig()``);
- ``mujoco C``: MuJoCo with the default contact (``MujocoContact()``: 0.25 ms physics step), the law compiled
  into the C loop around ``mj_step`` (``csrc/mujoco_loop.c``);
- ``mujoco C, 0.5 ms``: the same with a 0.5 ms physics step and the 2 ms contact it needs (faster, further
  from the rigid walk: docs/mujoco_contact.md);
- ``mujoco Python``: the default contact with the loop in Python (the law by CasADi's SX virtual machine), on
  ``--python-steps`` steps (it is about fifty times slower), its ratio per simulated second;
- ``mj_step only``: MuJoCo's own physics steps for the same simulated time, no controller (the floor of any
  loop at that physics step).

Medians over ``--repeat`` runs, every run in this process. The ratios are each row's time per simulated
second over the rigid walk's. The last line is ``mujoco_ratio=<n> mujoco_python_ratio=<n> mj_step_ratio=<n>``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import machine_line, timed  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--python-steps", dest="python_steps", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    print(machine_line(), flush=True)
    import numpy as np

    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.mujoco_plant import MujocoContact, import_mujoco
    from rabbit_hzd.mujoco_sim import run_mujoco
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    mujoco = import_mujoco()
    g = load_gait("rl_trajectory1")
    rows = []

    def row(name, loop, steps, **kw):
        loop.run(steps=1)  # built, compiled and loaded before the clock
        if kw:
            law = loop._mujoco_law
            run = lambda: run_mujoco(loop.mujoco_plant, law.law, g.x_plus, max_steps=steps,  # noqa: E731
                                     record_every=10, loop=law, **kw)
        else:
            run = lambda: loop.run(steps=steps, record_every=10)  # noqa: E731
        sec, r = timed(run, args.repeat if steps == args.steps else 1)
        if r.steps_completed != steps:
            raise SystemExit(f"{name}: walked {r.steps_completed} of {steps} steps ({r.stop_reason})")
        rows.append((name, steps, float(r.t[-1]), sec))
        return r

    row("rigid", build_closed_loop(g, WalkConfig()), args.steps)
    soft = build_closed_loop(g, WalkConfig(engine="mujoco"))
    r = row("mujoco C", soft, args.steps)
    row("mujoco C, 0.5 ms", build_closed_loop(g, WalkConfig(engine="mujoco", contact=MujocoContact(
        timestep=5e-4, time_constant=2e-3))), args.steps)
    row("mujoco Python", soft, args.python_steps, driver="python")
    plant = soft.mujoco_plant
    n = r.stats["physics_steps"]

    def physics_only():
        d = plant.data()
        plant.set_state(d, g.x_plus, 0)
        mujoco.mj_step(plant.model, d, n)
    sec, _ = timed(physics_only, args.repeat)
    rows.append(("mj_step only", args.steps, float(r.t[-1]), sec))

    base = rows[0][3] / rows[0][2]
    print(f"{'run':<20} {'steps':>6} {'sim s':>8} {'wall s':>8} {'wall/sim s':>11} {'ratio':>7}")
    ratios = {}
    for name, steps, sim, sec in rows:
        ratio = (sec / sim) / base
        ratios[name] = ratio
        print(f"{name:<20} {steps:>6} {sim:>8.2f} {sec:>8.3f} {sec / sim:>11.4f} {ratio:>7.2f}")
    print(f"(medians of {args.repeat}; the Python loop once; MuJoCo {mujoco.__version__}; "
          f"{np.__name__} {np.__version__})")
    print(f"mujoco_ratio={ratios['mujoco C']:.2f} mujoco_python_ratio={ratios['mujoco Python']:.1f} "
          f"mj_step_ratio={ratios['mj_step only']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
