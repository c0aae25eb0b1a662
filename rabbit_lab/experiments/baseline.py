"""The paper's section 4.3 baseline experiments; writes docs/results.json and, from it, docs/results.md.

Run: ``python scripts/baseline_experiments.py [--steps 200] [--render]``

For the original IO controller (nominal model) and the oracle (plant's model),
on the nominal gait and on the demanding gait: plant scale 1, 1.5 and 3 without
saturation; scale 1.5 at 105 N m, scale 3 at 155 N m, scale 1 at 45 N m.  Each
row: steps walked, why it stopped, tracking-error norms over 10 and 200 steps
(RMS in time of ||y|| and max ||y||), peak torque, the torque limit as a fraction
of the gait's nominal peak torque, and the dominant Poincare eigenvalue where a
periodic orbit exists (the run completed every step).  Then a sweep over epsilon
for the original controller.  Nothing is tuned to match the paper: epsilon = 0.1,
a = 0.9 throughout the main tables.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

from rabbit_hzd.files import write_text
from rabbit_hzd.gait import load_gait
from rabbit_lab.experiments import command_line
from rabbit_lab.paper import Case, table_row

CASES = [(1.0, None), (1.5, None), (3.0, None), (1.5, 105.0), (3.0, 155.0), (1.0, 45.0)]
EPSILONS = (0.03, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3)


def run_case(gait, scale, limit, controller, steps, epsilon=0.1, poincare=True):
    """One table row (:func:`rabbit_lab.paper.table_row`; the history kept every 5th step)."""
    case = Case("", gait.name, scale, limit, controller, epsilon=epsilon)
    return table_row(case, steps, poincare=poincare, record_every=5)


def fmt_limit(limit, peak_torque):
    if limit is None:
        return "none"
    return f"{limit:g} ({limit / peak_torque:.2f}x)"


def table(gait: dict, steps: int) -> list[str]:
    """The Markdown table of one gait's rows (``gait`` as in :func:`measure`'s ``gaits``)."""
    out = [
        f"| controller | scale | torque limit [N m] (x gait peak) | steps / {steps} | stop reason "
        "| RMS \\|\\|y\\|\\| 10 steps | RMS \\|\\|y\\|\\| 200 steps | max \\|\\|y\\|\\| | peak \\|u\\| [N m] "
        "| dominant \\|λ\\| |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in gait["rows"]:
        lam = f"{r['dominant']:.3f}" if r["dominant"] is not None else "–"
        out.append(
            f"| {r['controller']} | {r['scale']:g} | {fmt_limit(r['torque_limit'], gait['peak_torque'])} | "
            f"{r['steps_completed']} | "
            f"{r['stop_reason']} | {r['rms_tracking_error_10_steps']:.2e} | "
            f"{r['rms_tracking_error_200_steps']:.2e} | {r['max_tracking_error']:.2e} | "
            f"{r['peak_torque']:.1f} | {lam} |")
    return out


def measure(steps: int = 200, quick: bool = False) -> dict:
    """Run every case: the data of the page (JSON-safe; :func:`render` writes the Markdown).

    ``gaits[name]``: the gait's speed, step length and peak torque, and one row per case
    (``WalkReport.summary()`` keys with ``dominant``); ``epsilon_sweep``: per gait and case,
    steps completed and stop reason at each epsilon of :data:`EPSILONS`.  ``quick``: the first case
    of the nominal gait, without the Poincare map (a smoke test).
    """
    t0 = time.perf_counter()
    data: dict = {"steps": steps, "python": platform.python_version(), "machine": platform.machine(),
                  "epsilons": list(EPSILONS), "gaits": {}, "epsilon_sweep": []}
    gaits, cases = (("nominal",), CASES[:1]) if quick else (("nominal", "demanding"), CASES)
    for gname in gaits:
        gait = load_gait(gname)
        rows = []
        for scale, limit in cases:
            for ctl in ("io", "oracle"):
                r = run_case(gait, scale, limit, ctl, steps, poincare=not quick)
                rows.append({"controller": ctl, **r, "scale": scale, "torque_limit": limit})
                print(f"{gname:9s} {ctl:6s} scale {scale:3g} limit {str(limit):5s}: "
                      f"{r['steps_completed']:3d} steps, {r['stop_reason']}", flush=True)
        data["gaits"][gname] = {"speed": gait.speed, "step_length": gait.step_length,
                                "peak_torque": gait.peak_torque, "rows": rows}
    for gname in gaits:
        gait = load_gait(gname)
        for scale, limit in cases:
            cells = []
            for eps in EPSILONS:
                r = run_case(gait, scale, limit, "io", steps, epsilon=eps, poincare=False)
                cells.append({"epsilon": eps, "steps_completed": r["steps_completed"],
                              "stop_reason": r["stop_reason"]})
            print(f"sweep {gname} scale {scale} limit {limit}: "
                  f"{[c['steps_completed'] for c in cells]}", flush=True)
            data["epsilon_sweep"].append({"gait": gname, "scale": scale, "torque_limit": limit,
                                          "peak_torque": gait.peak_torque, "runs": cells})
    data["wall_s"] = time.perf_counter() - t0
    return data


DATA_KEYS = ("steps", "python", "machine", "gaits", "epsilon_sweep", "epsilons", "wall_s")
"""The keys of :func:`measure`'s data that :func:`render` reads."""


def render(data: dict) -> str:
    """The Markdown page of :func:`measure`'s data."""
    steps = data["steps"]
    lines = [
        "# Baseline experiments (paper section 4.3): original IO controller and oracle",
        "",
        f"Generated by `python scripts/baseline_experiments.py --steps {steps}` "
        f"(Python {data['python']}, {data['machine']}).",
        "",
        "Setup: plant = RABBIT with every link mass and inertia times *scale*; the original IO",
        "controller keeps the nominal model, the oracle uses the plant's own parameters.",
        "psi_a with epsilon = 0.1 s and a = 0.9 (chosen for the nominal controller: bandwidth",
        "1/epsilon = 10 rad/s, a fifth of a step; the same pair Westervelt et al. use for RABBIT),",
        "RK4 at 1 ms with the guard located to 1e-12 s.  Each run starts at the gait's x+.",
        "A run stops at the first failure: `friction_cone` (stance force leaves |Fx| <= 0.6 Fy),",
        "`stance_foot_pulling`, `inadmissible_impact` (impulse outside the cone, or the trailing foot",
        "does not lift), `swing_foot_scuff` (swing foot reaches the ground behind the stance foot,",
        "counted as a fall), `hip_too_low`, `torso_limit`, `step_timeout`.",
        "RMS ||y|| is the root-mean-square in time of the tracking-error norm over the first 10",
        "(resp. 200) steps, or over the whole run if it fell earlier.  The dominant |λ| is the largest",
        "Poincaré eigenvalue magnitude (`python -m poincare`) where the run completed every step.",
        "",
    ]
    for gname, gait in data["gaits"].items():
        lines += [f"## Gait `{gname}`: {gait['speed']:.2f} m/s, step {gait['step_length']:.3f} m, "
                  f"nominal peak torque {gait['peak_torque']:.1f} N m", ""]
        lines += table(gait, steps)
        lines.append("")
    lines += ["## Sweep over epsilon: where the original IO controller stops walking", "",
              f"Steps completed out of {steps} (stop reason in brackets when it fell), "
              "original IO controller.", ""]
    last = None
    for row in data["epsilon_sweep"]:
        if row["gait"] != last:
            if last is not None:
                lines.append("")
            lines += ["| gait | scale | limit | " + " | ".join(f"ε={e:g}" for e in data["epsilons"]) + " |",
                      "|" + "---|" * (3 + len(data["epsilons"]))]
            last = row["gait"]
        cells = [str(c["steps_completed"]) + (f" ({c['stop_reason']})" if c["steps_completed"] < steps else "")
                 for c in row["runs"]]
        lines.append(f"| {row['gait']} | {row['scale']:g} | {fmt_limit(row['torque_limit'], row['peak_torque'])} | "
                     + " | ".join(cells) + " |")
    lines.append("")
    lines.append(f"Total wall time {data['wall_s']:.0f} s.")
    return "\n".join(lines) + "\n"


@command_line
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--docs", default="docs", help="the results directory (default: ./docs; the scripts/ wrapper "
                                                   "passes the repository's)")
    ap.add_argument("--out", default=None, help="the page (default DOCS/results.md)")
    ap.add_argument("--json", default=None, help="the data (default DOCS/results.json)")
    ap.add_argument("--render", action="store_true", help="write the page from the data, without running")
    ap.add_argument("--quick", action="store_true", help="one case, no Poincare map (a smoke test: the page "
                    "means nothing)")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    out = Path(args.out or docs / "results.md")
    data_path = Path(args.json or docs / "results.json")
    if args.render:
        if not data_path.is_file():
            print(f"error: --render needs the data {data_path} (run without --render to measure it, or "
                  "pass --json FILE)", file=sys.stderr)
            return 2
        try:
            data = json.loads(data_path.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            print(f"error: {data_path} is not the JSON this script writes ({exc}); run without --render",
                  file=sys.stderr)
            return 2
        missing = [k for k in DATA_KEYS if not isinstance(data, dict) or k not in data]
        if missing:
            print(f"error: {data_path} is not the JSON this script writes (no {', '.join(missing)}); run "
                  "without --render", file=sys.stderr)
            return 2
    else:
        data = measure(args.steps, quick=args.quick)
        data_path.parent.mkdir(parents=True, exist_ok=True)
        write_text(data_path, json.dumps(data, indent=1, allow_nan=False) + "\n")
        print(f"wrote {data_path}")
    try:
        text = render(data)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        print(f"error: {data_path} is not the JSON this script writes ({type(exc).__name__}: {exc}); run "
              "without --render", file=sys.stderr)
        return 2
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_text(out, text)
    except OSError as exc:
        print(f"error: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
