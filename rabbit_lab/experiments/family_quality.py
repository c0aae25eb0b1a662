"""The shipped policies and the references on plants of the uncertain robot's family: docs/family_quality.md.

Run:  python scripts/family_quality_report.py [--workers 2] [--plants 100] [--plant-seed 2027] [--render]

Two measurements of :func:`rl.family_quality.family_quality` (the ``rl quality POLICY --plants N``
command), the shipped ``scale3`` policy with ``scale1.5`` and ``sat45`` against it, on the same
plants: the family of issue 27 (:data:`rl.family_quality.UNCERTAIN_ROBOT`, every plant with a motor
lag, so no exact correction exists), and the same family without the lag (the loss against each
plant's held exact correction is then defined). ``--from-json LAG.json RIGID.json`` builds the page
from the ``--json`` output of two earlier ``rl quality`` runs instead of measuring.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from rabbit_lab.pages import Page, rerender

POLICY = "scale3"
AGAINST = ("scale1.5", "sat45")
SEED = 2027
"""The plant seed of the page (no recipe trains or selects on it)."""


def rigid(family: str) -> str:
    """The family without its actuator-lag field."""
    return ",".join(p for p in family.split(",") if not p.startswith("actuator_lag="))


def _f(v, spec=".2f") -> str:
    return "n/a" if v is None else format(v, spec)


def _pct(v) -> str:
    return "n/a" if v is None else f"{100 * v:.0f} %"


def table(page: Page, q: dict[str, Any]) -> None:
    """One row per controller: walk rates and the 20-step measures."""
    t = page.table(["controller", "walk rate", "where the oracle walks", "loss / exact (median, p90)",
                    "peak / oracle (median, p90)", "saturated"])
    named = [(q["policy"], q)] + list(q["against"].items())
    if "adaptive_io" in q:
        named.append(("adaptive IO (no learning)", q["adaptive_io"]))
    for name, s in named:
        loss = (f"{_f(s.get('loss_ratio_exact_median'))}, {_f(s.get('loss_ratio_exact_p90'))}"
                if s.get("loss_ratio_exact_median") is not None else "n/a (a lag: no exact correction)")
        t.row([name, _pct(s["walk_rate"]), _pct(s["walk_rate_where_oracle_walks"]), loss,
               f"{_f(s.get('peak_torque_ratio_oracle_median'))}, {_f(s.get('peak_torque_ratio_oracle_p90'))}",
               _f(s.get("saturated_fraction"), ".3f")],
              {"name": name, **{k: v for k, v in s.items() if k not in ("rows", "against", "adaptive_io", "config",
                                                                        "setting")}})
    for ref in ("oracle", "io", "clf_qp"):
        t.row([ref.replace("_", "-") + (" (the plant's rigid-body model)" if ref == "oracle" else " (nominal model)"),
               _pct(q.get(f"{ref}_walk_rate"))], {"name": ref, "walk_rate": q.get(f"{ref}_walk_rate")})


def counted(q: dict[str, Any]) -> dict[str, int]:
    """The verdict's counts from the rows: plants where the oracle walks and each controller's share."""
    rows = q["rows"]
    oracle = [r for r in rows if r["controllers"]["oracle"]["walks"]]
    out = {"plants": len(rows), "oracle_walks": len(oracle)}
    for name in [q["policy"], *q["against"], "adaptive-io", "io", "clf-qp"]:
        out[name] = sum(r["controllers"][name]["walks"] for r in rows)
        out[name + " where the oracle walks"] = sum(r["controllers"][name]["walks"] for r in oracle)
    out["adaptive-io walks, oracle falls"] = sum(r["controllers"]["adaptive-io"]["walks"]
                                                 and not r["controllers"]["oracle"]["walks"] for r in rows)
    return out


def sweep_rows(q: dict[str, Any]) -> list[dict[str, Any]]:
    """The plant rows as sweep rows (one per plant and controller: its fields, steps walked of ``steps``),
    for :func:`rabbit_lab.plots.plot_family_sweep`."""
    from rabbit_hzd.plant import parse_plant

    steps = q["config"]["steps"]
    out = []
    for r in q["rows"]:
        fields = parse_plant(r["plant"]).to_dict()
        for name, c in r["controllers"].items():
            out.append({**{k: str(v) for k, v in fields.items()}, "controller": name, "plant": r["plant"],
                        "steps": str(steps), "steps_walked": str(steps if c["walks"] else 0)})
    return out


def figure(q: dict[str, Any], path: Path) -> None:
    """Walk rate against each varied field, a line per controller (``plot_family_sweep``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rabbit_hzd.plant import parse_plant_family
    from rabbit_lab.plots import plot_family_sweep

    keep = {q["policy"], *q["against"], "adaptive-io", "oracle", "io"}
    rows = [r for r in sweep_rows(q) if r["controller"] in keep]
    fig = plot_family_sweep(rows, parse_plant_family(q["family"]).varied, path=path, bins=4,
                            title=f"walk rate of {q['plants']} plants ({q['config']['steps']} steps from x+ and "
                                  f"{q['config']['perturbed']} perturbed starts); bands: 95 % intervals")
    plt.close(fig)


def section(page: Page, title: str, q: dict[str, Any], image: str | None = None) -> dict[str, int]:
    page.section(title)
    c = q["config"]
    page += [f"`{q['family']}`, {q['plants']} plants drawn with seed {q['plant_seed']}; a controller walks a "
             f"plant when it walks {c['steps']} steps from the gait's x+ and from {c['perturbed']} perturbed starts "
             f"(a fall from x+ skips the others). The 20-step measures from x+: loss in the paper's output "
             f"metric against the plant's held exact correction, peak |u| against the oracle's.", ""]
    table(page, q)
    n = counted(q)
    pol = q["policy"]
    page += ["", f"Counted from the rows: the oracle walks {n['oracle_walks']} of {n['plants']} plants; where it walks, "
             f"the adaptive IO controller walks {n['adaptive-io where the oracle walks']}, `{pol}` "
             f"{n[pol + ' where the oracle walks']}, " + ", ".join(
                 f"`{a}` {n[a + ' where the oracle walks']}" for a in q["against"]) +
             f", the original IO controller {n['io where the oracle walks']} and the CLF-QP "
             f"{n['clf-qp where the oracle walks']}. The adaptive controller also walks "
             f"{n['adaptive-io walks, oracle falls']} plants on which the oracle falls.", ""]
    if image:
        page += [f"![walk rate against each plant field]({image})", ""]
    return n


def build(lag: dict[str, Any], rig: dict[str, Any], images: tuple[str | None, str | None] = (None, None),
          family_policy: dict[str, Any] | None = None) -> Page:
    page = Page("The uncertain robot: shipped policies and references on plant families")
    page += ["Generated by `python scripts/family_quality_report.py` (`rabbit_lab.experiments.family_quality`); "
             "each section is one `python -m rl quality " + POLICY + " --plants N --plant-seed S --against "
             + ",".join(AGAINST) + " --plant-family F` (`rl.family_quality`).", "",
             "The shipped policies are specialists: each learned the exact correction of one plant. A real "
             "robot's masses are known to tens of percent, its friction and motors less. The references: the "
             "oracle (the IO controller on the plant's rigid-body parameters: it knows every mismatch but the "
             "motor lag), the paper's original IO controller and the CLF-QP (both on the nominal model), and an "
             "adaptive IO controller (`rabbit_hzd.adaptive`): u = s_hat u_IO, with 1/s_hat estimated every "
             "10 ms by recursive least squares (forgetting 0.95) from the period's own output accelerations "
             "(exact from the end-state rates) and the nominal model's terms (trapezoids), the plant's mass "
             "scale if the plant were a uniformly scaled model. No learning, no plant knowledge.", ""]
    n_lag = section(page, "1. The family of issue 27 (a motor lag on every plant)", lag, images[0])
    n_rig = section(page, "2. The same family without the lag (its own plants: the seed draws one number per "
                          "varied field)", rig, images[1])
    n_fp = None
    if family_policy is not None:
        n_fp = section(page, f"3. A first policy for the family: `{family_policy['policy']}` (domain randomization)",
                       family_policy)
        page += [f"`{family_policy['policy']}` is recipe `family-dr` (`rl.recipes.EXPERIMENTS`): the shipped method "
                 "trained on a plant of the family per episode with the 14 states alone (no plant information), "
                 "selected on the first 4 plants of seed 10 000 (`rl.recipes.VALIDATION_SEED`); measured here on the "
                 "plants of section 1, with `" + pol_of(family_policy) + "` against it. Made by `python -m rl train "
                 "--recipe family-dr --seeds 0-1 --workers 2 --out runs/family-dr` (about 4 min per seed on 2 cores; "
                 "seed 0's selected step " + str(family_policy.get("card_steps", "?")) + "; its `best.pt` and `best.json` "
                 "copied as `family-dr-s0.pt` / `.json`) and `python -m rl quality family-dr-s0.pt --plants 100 "
                 "--plant-seed 2027 --against scale3 --workers 2 --json`.", ""]
    page.section("Verdict")
    pol = lag["policy"]
    ad = [n["adaptive-io where the oracle walks"] for n in (n_lag, n_rig)]
    sp = [n[pol + " where the oracle walks"] for n in (n_lag, n_rig)]
    who = ("The adaptive IO controller wins" if all(a > b for a, b in zip(ad, sp)) else
           f"The `{pol}` specialist wins" if all(a < b for a, b in zip(ad, sp)) else "Neither wins on both families")
    overall = [(q["adaptive_io"]["walk_rate"], q["walk_rate"]) for q in (lag, rig)]
    page += [f"- {who} on the plants the oracle walks (the goal's measure): with the lag the adaptive controller "
             f"walks {ad[0]} of the {n_lag['oracle_walks']} plants the oracle walks (`{pol}`: {sp[0]}), without it "
             f"{ad[1]} of {n_rig['oracle_walks']} (`{pol}`: {sp[1]}). Over all plants: {_pct(overall[0][0])} against "
             f"{_pct(overall[0][1])} with the lag, {_pct(overall[1][0])} against {_pct(overall[1][1])} without. The "
             "adaptive controller estimates one number, the mass scale; the specialist adds its own plant's "
             "correction wherever it is.",
             f"- Neither is an exact correction: without the lag the loss against each plant's held exact correction "
             f"is {_f(rig['adaptive_io'].get('loss_ratio_exact_median'))}x (median; p90 "
             f"{_f(rig['adaptive_io'].get('loss_ratio_exact_p90'))}x) for the adaptive controller and "
             f"{_f(rig.get('loss_ratio_exact_median'))}x ({_f(rig.get('loss_ratio_exact_p90'))}x) for `{pol}` (issue 27's "
             "goal for a family policy: a median of at most 2x). A mass scale cannot hold per-link, payload and "
             "friction mismatch, and the estimate starts from the model's at each walk.",
             "- The paper's original IO controller and the CLF-QP on the nominal model walk almost none of these "
             "plants: the uncertainty issue 27 asks a controller to hold.",
             ]
    if n_fp is not None:
        fp = family_policy["policy"]
        met = n_fp[fp + " where the oracle walks"] >= math.ceil(0.95 * n_fp["oracle_walks"])
        page += [f"- The domain-randomized policy `{fp}` walks {n_fp[fp + ' where the oracle walks']} of the "
                 f"{n_fp['oracle_walks']} plants the oracle walks (the goal: 95 %, i.e. "
                 f"{math.ceil(0.95 * n_fp['oracle_walks'])}: {'met' if met else 'missed'}); the adaptive IO controller "
                 f"{n_fp['adaptive-io where the oracle walks']}. Without plant information in its observation a "
                 "policy can learn one correction for the whole family, not each plant's.",
                 "- The next family policy has to know its plant: the adaptive controller's estimate (or the loop's "
                 "recent accelerations) in its observation, a residual on top of the adaptive controller.", ""]
    else:
        page += ["- No learned controller for the family exists yet: this page is the bar a family policy has to "
                 "clear (the goals of issue 27: 95 % of the plants the oracle walks, peak torque p90 <= 1.2x the "
                 "oracle's).", ""]
    page.data.update(lag=lag, rigid=rig, counts={"lag": n_lag, "rigid": n_rig},
                     **({"family_policy": family_policy, "counts_family_policy": n_fp} if n_fp else {}))
    return page


def pol_of(q: dict[str, Any]) -> str:
    return ", ".join(q["against"]) or "none"


def main(argv=None) -> int:
    from rl.family_quality import UNCERTAIN_ROBOT, FamilyQualityConfig, family_quality

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default="docs", help="the results directory (default ./docs)")
    ap.add_argument("--plants", type=int, default=100)
    ap.add_argument("--plant-seed", dest="plant_seed", type=int, default=SEED)
    ap.add_argument("--steps", type=int, default=200, help="steps a controller must walk from each start")
    ap.add_argument("--perturbed", type=int, default=2, help="perturbed starts besides x+")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--from-json", dest="from_json", nargs="+", metavar="JSON", default=None,
                    help="build the page from saved `rl quality --plants ... --json` outputs: the family with the lag, "
                    "without it, and optionally a family policy's on the first's plants")
    ap.add_argument("--render", action="store_true", help="re-render family_quality.md from its JSON")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    data_path, out = docs / "family_quality.json", docs / "family_quality.md"
    if args.render:
        return rerender(data_path, out, "family_quality_report")
    t0 = time.perf_counter()
    if args.from_json:
        if len(args.from_json) not in (2, 3):
            print("error: --from-json takes 2 or 3 files (with the lag, without it, a family policy's)", file=sys.stderr)
            return 2
        try:
            saved = [json.loads(Path(p).read_text()) for p in args.from_json]
        except (OSError, ValueError) as exc:
            print(f"error: --from-json: {exc}", file=sys.stderr)
            return 2
        lag, rig = saved[0], saved[1]
        family_policy = saved[2] if len(saved) == 3 else None
        for name, q in zip(args.from_json, saved):
            if not isinstance(q, dict) or not {"rows", "against", "family", "config"} <= set(q):
                print(f"error: --from-json {name}: not the output of `rl quality POLICY --plants N --json`",
                      file=sys.stderr)
                return 2
    else:
        cfg = FamilyQualityConfig(steps=args.steps, perturbed=args.perturbed)
        try:
            lag, rig = (family_quality(POLICY, plants=args.plants, plant_seed=args.plant_seed, family=fam,
                                       against=AGAINST, config=cfg, workers=args.workers,
                                       progress=lambda m: print(m, file=sys.stderr))
                        for fam in (UNCERTAIN_ROBOT, rigid(UNCERTAIN_ROBOT)))
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    folder = docs / "family_quality"
    folder.mkdir(parents=True, exist_ok=True)
    figure(lag, folder / "lag.png")
    figure(rig, folder / "rigid.png")
    page = build(lag, rig, ("family_quality/lag.png", "family_quality/rigid.png"),
                 family_policy=family_policy if args.from_json else None)
    if args.from_json:
        page.append("The sections' data are the `--json` outputs of the `rl quality ... --plants 100` commands (about "
                    "14 min each on 2 workers), assembled with `--from-json`.")
    page.finish(data_path, out, time.perf_counter() - t0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
