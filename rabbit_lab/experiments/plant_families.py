"""Controllers over plant families: writes docs/plant_families.json and renders plant_families.md.

Run: ``python scripts/plant_families_report.py [--workers 2] [--plants 100] [--steps 50] [--render]``

A robot's parameters are known to within ranges, not exactly. Each family here
(:class:`rabbit_hzd.plant.PlantFamily`) is sampled with a fixed seed, and the original IO
controller, the CLF-QP (both on the nominal model) and their oracles (the plant's rigid-body
model) walk every plant from the gait's x+ on ``rl_trajectory1``, without a torque limit:

1. the family of issue 30: uniform scale 1-4 x femurs x0.6-1.4 x payload 0-5 kg x joint damping
   0-2 N m s/rad (``--plants`` plants, seed 0);
2. one family per mismatch type (:data:`TYPES`, ``--plants-per-type`` plants each, seed 1), each
   varying one :class:`~rabbit_hzd.plant.PlantSpec` field over a range.

A run walks when it completes ``--steps`` steps. Rates are given with their 95 % Wilson
intervals (:func:`rabbit_lab.sweep.wilson_interval`). The runs are sweeps
(:func:`rabbit_lab.sweep.run_sweep`), their rows in ``docs/plant_families/*.csv`` as they
complete; a rerun resumes them (delete a file to measure again).
"""
from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

from rabbit_lab.experiments import command_line
from rabbit_lab.pages import Page, rerender

__all__ = ["MAIN_FAMILY", "TYPES", "CONTROLLERS", "main"]

MAIN_FAMILY = "scale=1:4,femur_scale=0.6:1.4,payload_mass=0:5,joint_damping=0:2"
"""The family of issue 30's sweep."""

TYPES = (("the paper's uniform scale", "scale=1:4"),
         ("torso mass and inertia", "torso_scale=0.5:2"),
         ("femur masses and inertias", "femur_scale=0.5:2"),
         ("tibia masses and inertias", "tibia_scale=0.5:2"),
         ("torso COM shift [m]", "torso_com_shift=-0.1:0.1"),
         ("payload at the head [kg]", "payload_mass=0:10"),
         ("joint damping [N m s/rad]", "joint_damping=0:5"),
         ("actuator lag [s]", "actuator_lag=0.002:0.02"))
"""(what, family) of section 2: one PlantSpec field varied each."""

CONTROLLERS = ("io", "clf-qp", "oracle", "clf-qp-oracle")
"""The controllers of every family, in the order of the tables."""

GAIT = "rl_trajectory1"


def _sweep(family: str, n: int, seed: int, steps: int, workers: int, out: Path, append: bool = False) -> list[dict]:
    from rabbit_hzd.plant import parse_plant_family
    from rabbit_lab.sweep import make_grid, read_rows, run_sweep, task_key

    grid = make_grid(GAIT, list(CONTROLLERS), [], [None], [0.1], steps=steps,
                     family_plants=parse_plant_family(family).sample(n, seed))
    run_sweep(grid, out, workers=workers, append=append)
    keys = {t.key() for t in grid}
    return [r for r in read_rows(out) if task_key(r) in keys]


def _rate_cells(rows: list[dict], ctl: str) -> tuple[list[str], dict]:
    from rabbit_lab.sweep import walk_rates

    d = walk_rates([r for r in rows if r["controller"] == ctl]).get(ctl, {"runs": 0, "walked": 0, "rate": 0.0,
                                                                         "low": 0.0, "high": 1.0})
    return ([f"{d['walked']}/{d['runs']}", f"{100 * d['rate']:.0f} %", f"{100 * d['low']:.0f}-{100 * d['high']:.0f} %"],
            dict(d))


def _reasons(rows: list[dict], ctl: str) -> str:
    c = collections.Counter(r["stop_reason"] for r in rows if r["controller"] == ctl
                            and int(r["steps_walked"]) < int(r["steps"]))
    return ", ".join(f"{k} {v}" for k, v in c.most_common(3)) or "-"


@command_line
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default="docs", help="the results directory (default ./docs)")
    ap.add_argument("--plants", type=int, default=100, help="plants of the main family (default 100)")
    ap.add_argument("--plants-per-type", type=int, default=40, help="plants of each type's family (default 40)")
    ap.add_argument("--steps", type=int, default=50, help="steps a run must walk (default 50)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--render", action="store_true", help="re-render plant_families.md from its JSON")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    data_path, out = docs / "plant_families.json", docs / "plant_families.md"
    if args.render:
        return rerender(data_path, out, "plant_families_report")
    from rabbit_hzd.plant import parse_plant_family
    from rabbit_lab.plots import plot_family_sweep
    from rabbit_lab.sweep import disagreements

    t0 = time.perf_counter()
    folder = docs / "plant_families"
    folder.mkdir(parents=True, exist_ok=True)
    from rabbit_lab.sweep import SweepFileError

    try:
        main_rows = _sweep(MAIN_FAMILY, args.plants, 0, args.steps, args.workers, folder / "family.csv")
        type_rows = {what: _sweep(fam, args.plants_per_type, 1, args.steps, args.workers, folder / "types.csv",
                                  append=True)  # one file, the grids of every type
                     for what, fam in TYPES}
    except SweepFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    fam = parse_plant_family(MAIN_FAMILY)
    plot_family_sweep(main_rows, fam.varied, path=folder / "family.png",
                      title=f"walk rate over {args.plants} plants of {fam.describe()} ({GAIT}, no torque limit)")

    page = Page("Controllers over plant families")
    page += ["Generated by `python scripts/plant_families_report.py` (`rabbit_lab.experiments.plant_families`).", "",
             "A real robot's masses and inertias are known to tens of percent, its friction and motors less. "
             "Each family below is a `PlantFamily` (`rabbit_hzd.plant`) sampled with a fixed seed (the same "
             "plants on every machine); on each plant the original IO controller and the CLF-QP (both on the "
             "nominal model) and their oracles (the plant's rigid-body model, which knows every mismatch but "
             "the actuator lag) walk from the gait's x+ on `" + GAIT + f"`, without a torque limit. A run "
             f"*walks* when it completes {args.steps} steps; rates have their 95 % Wilson intervals. "
             "The rows are sweep files in `docs/plant_families/` (`python -m rabbit_hzd sweep --plant-family`).", ""]
    page.section(f"1. The family scale 1-4 x femurs 0.6-1.4 x payload 0-5 kg x damping 0-2 ({args.plants} plants)")
    t = page.table(["controller", "walked", "rate", "95 % interval", "most common falls"])
    rates = {}
    for ctl in CONTROLLERS:
        cells, d = _rate_cells(main_rows, ctl)
        rates[ctl] = d
        t.row([ctl, *cells, _reasons(main_rows, ctl)], {"controller": ctl, **d})
    dis = disagreements(main_rows)
    page += ["", "Where they differ (on the same plant, A walks every step and B does not):", ""]
    t = page.table(["A walks", "B falls", "plants"])
    for (a, b), only in sorted(dis.items()):
        if only:
            t.row([a, b, str(len(only))], {"a": a, "b": b, "plants": len(only)})
    page += ["", "![walk rate over the family](plant_families/family.png)", ""]
    page.section(f"2. One family per mismatch type ({args.plants_per_type} plants each)")
    t = page.table(["mismatch", "family", *[f"{c} walked" for c in CONTROLLERS]])
    per_type = {}
    for what, fam_text in TYPES:
        rows = type_rows[what]
        cells, data = [], {}
        for ctl in CONTROLLERS:
            c, d = _rate_cells(rows, ctl)
            cells.append(f"{c[1]} ({c[2]})")
            data[ctl] = d
        per_type[what] = data
        t.row([what, f"`{fam_text}`", *cells], {"mismatch": what, "family": fam_text, **data})
    page += ["", "Cells: the walk rate (its 95 % interval)."]
    page.section("What the families show")
    page += _verdict(rates, per_type, dis)
    page.finish(data_path, out, time.perf_counter() - t0, plants=args.plants,
                plants_per_type=args.plants_per_type, steps=args.steps, gait=GAIT)
    return 0


def _verdict(rates: dict, per_type: dict, dis: dict) -> list[str]:
    """Lines counted from the rows (nothing here is typed by hand)."""
    pct = lambda d: f"{100 * d['rate']:.0f} % ({100 * d['low']:.0f}-{100 * d['high']:.0f} %)"  # noqa: E731
    lines = [f"- On the main family the oracle IO controller walks {pct(rates['oracle'])}, the nominal one "
             f"{pct(rates['io'])}; the CLF-QP {pct(rates['clf-qp'])}, its oracle {pct(rates['clf-qp-oracle'])}."]
    beats = [what for what, d in per_type.items() if d["io"]["rate"] > d["oracle"]["rate"]]
    worst = min(per_type, key=lambda w: per_type[w]["oracle"]["rate"])
    lines.append(f"- Per mismatch type, the oracle walks at least as often as the nominal IO controller on "
                 f"{len(per_type) - len(beats)} of {len(per_type)} types"
                 + (f"; the nominal one more often on: {', '.join(beats)}" if beats else "") + ".")
    lines.append(f"- The type on which the oracle walks least: {worst} ({pct(per_type[worst]['oracle'])}).")
    clf_worse = [w for w, d in per_type.items() if d["clf-qp"]["rate"] < d["io"]["rate"]]
    lines.append(f"- The nominal CLF-QP walks less often than the nominal IO controller on {len(clf_worse)} of "
                 f"{len(per_type)} types" + (f" ({', '.join(clf_worse)})" if clf_worse else "") + ".")
    n_io_only = len(dis.get(("io", "oracle"), []))
    if n_io_only:
        lines.append(f"- On the main family the nominal IO controller walks {n_io_only} plant(s) on which the oracle "
                     "falls: exact linearization of the plant does not by itself keep the foot in the friction cone.")
    return lines


if __name__ == "__main__":
    sys.exit(main())
