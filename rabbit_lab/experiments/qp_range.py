"""The CLF-QP across a range of plants and torque limits (issue 42, item 6): docs/qp_range.md and docs/qp_range.json.

Run:  python scripts/qp_range_report.py [--docs DIR] [--steps N] [--workers N] [--scales S,...] [--limits L,...]
                                         [--family-plants N] [--family-seed S]
      python scripts/qp_range_report.py --render        (the page from the JSON's rows, nothing walked)

Every controller walks 20 steps from x+ of ``rl_trajectory1`` on plants whose masses and inertias are s times the
model's (s of ``--scales``, default 2, 2.5, 3, 3.5) at the torque limits of ``--limits`` (default 140, 155, 170 N m).
The reference is the CLF-QP with the stance-force rows on the plant's own model (``clf-qp-oracle-contact``); the
goal of issue 42 item 6 is an RMS ||y|| (in time, over the walk) within 1.5 times the reference's wherever the
reference walks. The rows: the CLF-QP on the nominal model, issue 28's RL-enhanced CLF-QP (a correction read as the
QP's model, trained at 3 / 155 N m), and the CLF-QP on the model of the online-estimated mass scale
(``adaptive-clf-qp-contact``, :mod:`rabbit_hzd.adaptive_qp`), with and without the joint damping in its estimate.

A second section walks the same controllers, without a torque limit, on ``--family-plants`` plants (default 12,
0 for none) of issue 27's family (:data:`rl.family_quality.UNCERTAIN_ROBOT`: per-link scales, a torso COM shift, a
payload, joint damping and a motor lag) drawn with ``--family-seed`` (default 2027): where the estimated uniform
scale is not the plant, the ratio shows what the estimate misses.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

__all__ = ["CONTROLLERS", "REFERENCE", "GOAL", "measure", "measure_family", "build_page", "main"]

GAIT = "rl_trajectory1"
REFERENCE = "clf-qp-oracle-contact"
"""The reference: the CLF-QP with the stance-force rows on each plant's own model."""
CONTROLLERS = (REFERENCE, "clf-qp-contact", "clf-qp-contact+rl:scale3-qp155cq", "adaptive-clf-qp-contact",
               "adaptive-clf-qp-damping-contact")
"""The page's controllers, the reference first."""
GOAL = 1.5
"""Issue 42 item 6: RMS ||y|| at most this times the reference's where the reference walks."""
SCALES = (2.0, 2.5, 3.0, 3.5)
LIMITS = (140.0, 155.0, 170.0)
FAMILY_PLANTS = 12
FAMILY_SEED = 2027


def measure(controllers, scales, limits, steps: int, workers: int) -> list[dict]:
    """The sweep rows (:func:`rabbit_lab.sweep.run_sweep`): each controller from x+ on each (scale, limit)."""
    from rabbit_lab.sweep import make_grid, run_sweep

    grid = make_grid(GAIT, list(controllers), list(scales), list(limits), [0.1], steps=steps)
    rows = run_sweep(grid, None, workers=workers)
    keep = ("controller", "scale", "torque_limit", "steps_walked", "stop_reason", "rms_tracking_error")
    return [{k: r[k] for k in keep} for r in rows]


def measure_family(controllers, plants: int, seed: int, steps: int, workers: int) -> list[dict]:
    """The sweep rows of each controller from x+ on ``plants`` plants of issue 27's family (no torque limit)."""
    from rabbit_hzd.plant import parse_plant_family
    from rabbit_lab.sweep import make_grid, run_sweep
    from rl.family_quality import UNCERTAIN_ROBOT

    family = parse_plant_family(UNCERTAIN_ROBOT).sample(plants, seed)
    grid = make_grid(GAIT, list(controllers), [1.0], [None], [0.1], steps=steps, family_plants=family)
    rows = run_sweep(grid, None, workers=workers)
    text = {(p.scale, p.text(scale=False)): i for i, p in enumerate(family)}
    keep = ("controller", "steps_walked", "stop_reason", "rms_tracking_error")
    return [dict({k: r[k] for k in keep}, plant=text[(float(r["scale"]), r["plant"])]) for r in rows]


def _family_section(page, rows: list[dict], steps: int, plants: int, seed: int) -> dict:
    ref = {r["plant"]: r for r in rows if r["controller"] == REFERENCE}
    walked = sorted(i for i, r in ref.items() if int(r["steps_walked"]) >= steps)
    page.section(f"On {plants} plants of issue 27's family (seed {seed}), no torque limit")
    page += [f"The plants are `rl.family_quality.UNCERTAIN_ROBOT`'s (per-link scales, a torso COM shift, a payload, "
             f"joint damping, a motor lag). The reference walks {len(walked)} of them {steps} steps; the columns are "
             "over those: the plants a controller walks too, and the median and largest of its RMS ratios there."]
    t = page.table(["controller", "walks (of the reference's)", "median ratio", "largest ratio", "plants within 1.5"])
    out = {}
    for name in dict.fromkeys(r["controller"] for r in rows):
        if name == REFERENCE:
            continue
        mine = {r["plant"]: r for r in rows if r["controller"] == name}
        ratios = [float(mine[i]["rms_tracking_error"]) / float(ref[i]["rms_tracking_error"]) for i in walked
                  if int(mine[i]["steps_walked"]) >= steps]
        within = sum(v <= GOAL for v in ratios)
        med = f"{statistics.median(ratios):.2f}" if ratios else "—"
        t.row([f"`{name}`", f"{len(ratios)}/{len(walked)}", med, f"{max(ratios):.2f}" if ratios else "—",
               f"{within}/{len(walked)}"],
              {"controller": name, "walks": len(ratios), "ratios": ratios, "within": within})
        out[name] = {"walks": len(ratios), "of": len(walked), "within_goal": within,
                     "largest_ratio": max(ratios) if ratios else None}
    return out


def _key(r: dict) -> tuple:
    return (float(r["scale"]), float(r["torque_limit"]))


def build_page(rows: list[dict], steps: int, family_rows: list[dict] | None = None, family_plants: int = 0,
               family_seed: int = FAMILY_SEED):
    """The page of the rows: per controller and setting the steps walked and the RMS ratio to the reference."""
    from rabbit_lab.pages import Page

    ref = {_key(r): r for r in rows if r["controller"] == REFERENCE}
    names = list(dict.fromkeys(r["controller"] for r in rows))
    settings = sorted(ref)
    page = Page("The CLF-QP across plants and torque limits (issue 42, item 6)")
    page += [f"Each controller walks {steps} steps from x+ of `{GAIT}` on plants whose masses and inertias are s times "
             "the model's, at a torque limit of 140-170 N m. The reference is the CLF-QP with the stance-force rows on "
             f"each plant's own model (`{REFERENCE}`); a cell is the RMS ||y|| over the walk divided by the "
             "reference's, with the steps walked where the walk falls (and its stop). The goal (issue 42 item 6): "
             f"within {GOAL:g} times the reference wherever it walks {steps} steps. Made by "
             "`python scripts/qp_range_report.py`."]
    page.section("Tracking against the CLF-QP on the plant's model")
    t = page.table(["controller"] + [f"s = {s:g}, {lim:g} N m" for s, lim in settings] + ["goal met"])
    summary = {}
    for name in names:
        mine = {_key(r): r for r in rows if r["controller"] == name}
        cells, ratios, ok = [], {}, True
        for k in settings:
            r, o = mine.get(k), ref[k]
            walks = r is not None and int(r["steps_walked"]) >= steps
            ref_walks = int(o["steps_walked"]) >= steps
            ratio = (float(r["rms_tracking_error"]) / float(o["rms_tracking_error"])
                     if walks and ref_walks else None)
            ratios[f"{k[0]:g}@{k[1]:g}"] = ratio
            if ref_walks:
                ok = ok and ratio is not None and ratio <= GOAL
            if r is None:
                cells.append("—")
            elif not walks:
                cells.append(f"falls at {r['steps_walked']} ({r['stop_reason']})")
            elif ratio is None:
                cells.append("walks (reference falls)")
            else:
                cells.append(f"{ratio:.2f}")
        if name == REFERENCE:
            cells = [f"{float(ref[k]['rms_tracking_error']):.2e} rad" if int(ref[k]["steps_walked"]) >= steps
                     else f"falls at {ref[k]['steps_walked']} ({ref[k]['stop_reason']})" for k in settings]
            t.row([f"`{name}` (RMS)"] + cells + ["—"], {"controller": name})
            continue
        summary[name] = {"ratios": ratios, "goal_met": ok}
        t.row([f"`{name}`"] + cells + ["yes" if ok else "no"], {"controller": name, "ratios": ratios, "goal_met": ok})
    met = [n for n, v in summary.items() if v["goal_met"]]
    walked = [k for k in settings if int(ref[k]["steps_walked"]) >= steps]
    page += ["", f"The reference walks {len(walked)} of the {len(settings)} settings. Meeting the goal on all of them: "
             + (", ".join(f"`{n}`" for n in met) if met else "none") + "."]
    page.data.update(summary=summary)
    if family_rows:
        page.data.update(family_summary=_family_section(page, family_rows, steps, family_plants, family_seed))
    return page


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default="docs", help="the results directory (default ./docs)")
    ap.add_argument("--steps", type=int, default=20, help="steps of each walk (default 20)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scales", default=",".join(f"{s:g}" for s in SCALES), help="mass scales, comma-separated")
    ap.add_argument("--limits", default=",".join(f"{v:g}" for v in LIMITS), help="torque limits [N m], comma-separated")
    ap.add_argument("--family-plants", dest="family_plants", type=int, default=FAMILY_PLANTS,
                    help=f"plants of issue 27's family (default {FAMILY_PLANTS}; 0: none)")
    ap.add_argument("--family-seed", dest="family_seed", type=int, default=FAMILY_SEED)
    ap.add_argument("--render", action="store_true", help="rebuild the page from docs/qp_range.json (nothing walked)")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    if args.render:
        from rabbit_lab.pages import read_page

        try:
            data = read_page(docs / "qp_range.json")["data"]
        except (OSError, ValueError) as exc:
            ap.error(f"--render: {exc}")
        page = build_page(data["rows"], data["steps"], data.get("family_rows"), data.get("family_plants", 0),
                          data.get("family_seed", FAMILY_SEED))
        keep = {k: v for k, v in data.items() if k not in ("summary", "family_summary", "wall_s")}
        page.finish(docs / "qp_range.json", docs / "qp_range.md", float(data.get("wall_s", 0.0)), **keep)
        return 0
    try:
        scales = [float(v) for v in args.scales.split(",")]
        limits = [float(v) for v in args.limits.split(",")]
    except ValueError:
        ap.error("--scales and --limits take comma-separated numbers (e.g. --scales 2,3 --limits 155)")
    if args.steps < 1 or args.workers < 1 or args.family_plants < 0 or not all(v > 0 for v in scales + limits):
        ap.error("--steps and --workers must be at least 1, --family-plants at least 0, the scales and limits "
                 "positive")
    t0 = time.perf_counter()
    rows = measure(CONTROLLERS, scales, limits, args.steps, args.workers)
    family_rows = (measure_family(CONTROLLERS, args.family_plants, args.family_seed, args.steps, args.workers)
                   if args.family_plants else [])
    page = build_page(rows, args.steps, family_rows, args.family_plants, args.family_seed)
    docs.mkdir(parents=True, exist_ok=True)
    page.finish(docs / "qp_range.json", docs / "qp_range.md", time.perf_counter() - t0, gait=GAIT, steps=args.steps,
                scales=scales, limits=limits, rows=rows, family_rows=family_rows, family_plants=args.family_plants,
                family_seed=args.family_seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
