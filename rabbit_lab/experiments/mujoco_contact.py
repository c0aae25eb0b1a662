"""The MuJoCo engine's contact settings, swept: docs/mujoco_contact.md (and .json).

Run: ``python scripts/mujoco_contact_report.py [--steps 20] [--gait rl_trajectory1]``

The IO controller walks the gait on the nominal plant in MuJoCo under each setting, against the same walk in
the package's rigid engine. Three sweeps, each around the defaults of
:class:`rabbit_hzd.mujoco_plant.MujocoContact`:

1. the contact's time constant (1, 2, 4 ms) by its damping ratio (1, 3, 5, 10);
2. the physics step (0.125, 0.25, 0.5 ms; 0.5 ms with the 1 ms contact is MuJoCo's limit of two steps per time
   constant) and the integrator;
3. the spherical foot's radius (1, 5, 10, 20 mm; the rigid model's foot is a point).

What the sweep chose (``MujocoContact``'s defaults, their docstrings quote the rows): a 1 ms time constant
(2 and 4 ms sink 1.5 and 2.8 mm and peak at 1.7 and 2.9 times the rigid walk's torque), damping ratio 5
(ratio 1 lets the foot travel 9 mm a step), a 0.25 ms physics step (0.5 ms with the 1 ms contact lifts the
foot after 16 steps; 0.125 ms changes the walk by 0.3 % at twice the cost) and a 5 mm foot (a small rounded
foot: 1 mm is 0.1 % closer to the rigid step, 20 mm rolls 13 mm a step).

Per setting: the steps walked, the mean step time and the peak |u| against the rigid walk's, the stance
foot's largest slip and sinking, and the wall time per simulated second (the C loop). The chosen defaults are
the row that reproduces the rigid walk closest (step time and peak torque) at the largest physics step that
does.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from rabbit_lab.experiments import command_line

__all__ = ["measure", "rigid_walk", "settings", "build_page", "main", "TIME_CONSTANTS", "RATIOS", "TIMESTEPS",
           "INTEGRATORS", "RADII"]

TIME_CONSTANTS = (1e-3, 2e-3, 4e-3)
RATIOS = (1.0, 3.0, 5.0, 10.0)
TIMESTEPS = (1.25e-4, 2.5e-4, 5e-4)
INTEGRATORS = ("implicitfast", "Euler")
RADII = (0.001, 0.005, 0.01, 0.02)


def measure(gait, contact, steps: int, rigid: dict) -> dict:
    """One MuJoCo walk of the IO controller under ``contact`` on the nominal plant, against the rigid walk
    ``rigid`` (:func:`rigid_walk`)."""
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    loop = build_closed_loop(gait, WalkConfig(steps=steps, engine="mujoco", contact=contact))
    loop.run(steps=0)  # the C loop built and loaded before the clock starts
    walls = []
    for _ in range(3):  # the wall time's median of three runs (the runs are the same)
        t0 = time.perf_counter()
        r = loop.run(steps=steps)
        walls.append(time.perf_counter() - t0)
    wall = float(np.median(walls))
    d = np.diff(np.r_[0.0, r.impact_times])
    mean_step = float(np.mean(d[1:])) if len(d) > 1 else None
    peak = float(np.abs(r.u).max())
    return {"steps": r.steps_completed, "stop_reason": r.stop_reason, "mean_step_s": mean_step,
            "first_step_s": float(d[0]) if len(d) else None, "peak_torque": peak,
            "step_ratio": None if mean_step is None else mean_step / rigid["mean_step_s"],
            "peak_ratio": peak / rigid["peak_torque"], "travel_m": _travel(r),
            "sink_m": max(0.0, -float(r.stats["stance_foot_min_z"])),
            "wall_per_sim_s": wall / max(float(r.t[-1]), 1e-9), "driver": r.stats["driver"]}


def _travel(r) -> float:
    """Largest travel of the stance foot's point within a step [m] (the record's stance-foot x): the sphere's
    rolling and its slip."""
    worst = 0.0
    for k in np.unique(r.phase):
        xs = r.stance_foot_x[r.phase == k]
        worst = max(worst, float(xs.max() - xs.min()))
    return worst


def rigid_walk(gait, steps: int) -> dict:
    """The rigid engine's walk of the same controller: mean step time (after the first) and peak |u|."""
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    r = build_closed_loop(gait, WalkConfig(steps=steps)).run(steps=steps)
    d = np.diff(np.r_[0.0, r.impact_times])
    return {"steps": r.steps_completed, "mean_step_s": float(np.mean(d[1:])) if len(d) > 1 else float(d[0]),
            "first_step_s": float(d[0]), "peak_torque": float(np.abs(r.u).max())}


def settings(quick: bool = False) -> list[tuple[str, dict]]:
    """(sweep, MujocoContact fields) of every row: the three sweeps of the module docstring."""
    rows: list[tuple[str, dict]] = []
    tcs, ratios = (TIME_CONSTANTS[:1], RATIOS[2:3]) if quick else (TIME_CONSTANTS, RATIOS)
    for tc in tcs:
        for z in ratios:
            rows.append(("stiffness", {"time_constant": tc, "damping_ratio": z}))
    for integ in INTEGRATORS[:1] if quick else INTEGRATORS:
        for dt in TIMESTEPS[1:2] if quick else TIMESTEPS:
            rows.append(("physics step", {"timestep": dt, "integrator": integ}))
        if not quick:  # the 0.5 ms step with a contact slow enough for it (four steps per time constant)
            rows.append(("physics step", {"timestep": 5e-4, "integrator": integ, "time_constant": 2e-3}))
    for r in RADII[1:2] if quick else RADII:
        rows.append(("foot", {"foot_radius": r}))
    return rows


def build_page(gait_name: str, steps: int, rigid: dict, rows: list[dict]):
    """The page of the sweep (a :class:`rabbit_lab.pages.Page`)."""
    from rabbit_hzd.mujoco_plant import MujocoContact
    from rabbit_lab.pages import Page

    d = MujocoContact()
    page = Page("MuJoCo's contact, swept")
    page += ["", f"The IO controller (ε = 0.1) walks `{gait_name}` on the nominal plant for {steps} steps in MuJoCo "
             "(`rabbit_hzd.mujoco_sim`, the C loop: the controller sampled every 1 ms, the touchdown hold 1 ms) "
             "under each contact setting, against the same walk in the rigid engine: mean step "
             f"{rigid['mean_step_s']:.4f} s (after the first, {rigid['first_step_s']:.4f} s), peak |u| "
             f"{rigid['peak_torque']:.1f} N m. Each sweep changes the named fields of the defaults "
             f"(`MujocoContact()`: time constant {d.time_constant * 1e3:g} ms, damping ratio {d.damping_ratio:g}, "
             f"physics step {d.timestep * 1e3:g} ms, {d.integrator}, foot radius {d.foot_radius * 1e3:g} mm).",
             "", "Foot travel: the stance foot point's largest travel within a step (the sphere rolls, and slips). "
             "Sink: how far the foot's sphere went into the floor. Wall: seconds of computing per simulated second on "
             "this machine (the median of three runs).", ""]
    for sweep in ("stiffness", "physics step", "foot"):
        page.section({"stiffness": "1. Stiffness and damping", "physics step": "2. The physics step",
                      "foot": "3. The foot"}[sweep])
        t = page.table(["setting", "steps", "mean step [s]", "step / rigid", "peak |u| [N m]", "peak / rigid",
                        "foot travel [mm]", "sink [mm]", "wall / sim s"])
        for row in rows:
            if row["sweep"] != sweep:
                continue
            m = row["measured"]
            label = ", ".join(f"{k} {_fmt(k, v)}" for k, v in row["fields"].items())
            t.row([label, f"{m['steps']}" + ("" if m["steps"] >= steps else f" ({m['stop_reason']})"),
                   _num(m["mean_step_s"], ".4f"), _num(m["step_ratio"], ".4f"), _num(m["peak_torque"], ".1f"),
                   _num(m["peak_ratio"], ".2f"), f"{1e3 * m['travel_m']:.2f}", f"{1e3 * m['sink_m']:.2f}",
                   f"{m['wall_per_sim_s']:.3f}"], {"fields": row["fields"], **m})
        page.append("")
    return page


def _fmt(k: str, v) -> str:
    if k in ("time_constant", "timestep"):
        return f"{v * 1e3:g} ms"
    if k == "foot_radius":
        return f"{v * 1e3:g} mm"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _num(v, spec: str) -> str:
    return "—" if v is None else format(v, spec)


@command_line
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default="docs", help="the results directory (default ./docs)")
    ap.add_argument("--gait", default="rl_trajectory1")
    ap.add_argument("--steps", type=int, default=20, help="steps of each walk (default 20)")
    ap.add_argument("--quick", action="store_true", help="one row per sweep (a smoke run: the page means nothing)")
    args = ap.parse_args(argv)
    if args.steps < 2:
        ap.error("--steps must be at least 2 (the mean step time is over the steps after the first)")
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.mujoco_plant import MujocoContact

    t0 = time.perf_counter()
    gait = load_gait(args.gait)
    rigid = rigid_walk(gait, args.steps)
    rows = []
    for sweep, fields in settings(args.quick):
        contact = replace(MujocoContact(), **fields)
        m = measure(gait, contact, args.steps, rigid)
        rows.append({"sweep": sweep, "fields": fields, "measured": m})
        print(sweep, fields, {k: m[k] for k in ("steps", "mean_step_s", "peak_torque", "sink_m", "wall_per_sim_s")},
              flush=True)
    page = build_page(args.gait, args.steps, rigid, rows)
    docs = Path(args.docs)
    docs.mkdir(parents=True, exist_ok=True)
    page.finish(docs / "mujoco_contact.json", docs / "mujoco_contact.md", time.perf_counter() - t0,
                gait=args.gait, steps=args.steps, rigid=rigid, rows=rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
