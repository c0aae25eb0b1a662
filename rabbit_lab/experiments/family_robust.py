"""The family policy on the robust gait against the best law that does not learn: docs/family_robust.md.

Run: ``python scripts/family_robust_report.py [--render]``

Renders issue 42's goals (item 4) for the three seeds of recipe ``family-robust`` (the correction inside
``adaptive-io-inertial-s2`` on ``family_trajectory1``) from saved ``rl quality --json`` results in
``docs/rl_runs/family/family-robust/`` (their commands are in :data:`COMMANDS`; the page measures nothing):

* ``test100.json``: the 100 test plants of issue 27's family (seed 2027, every plant with a motor lag), every
  controller from x+ and two perturbed starts for 200 steps (seed 0, and any seed added to it as an ``--against``
  policy by :func:`rl.family_quality.add_against`);
* ``rigid100.json``: the same plants without the lag (the family with its lag field at ``0.0:0.0`` draws the same
  plants, the lag 0; without the field the draws shift), where each plant's held exact correction defines the loss:
  the 20-step measures from x+;
* ``seedS/validation16.json``: each seed on 16 validation plants (seed 10000) with the lag.

The goals, per seed: it walks at least 99 % of the test plants (with the lag); against the best controller that does
not learn on the same gait and plants (the highest walk rate with the lag, ties to the lower median loss without
it; the oracle, which is given each plant's model, is not a candidate), a walk rate at least as high, a median loss
at most 0.8x that controller's and a peak-torque p90 no higher (the peak with the lag).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from rabbit_lab.experiments import command_line
from rabbit_lab.pages import Page, rerender

__all__ = ["COMMANDS", "NON_LEARNING", "controller_rows", "best_non_learning", "goals", "build_page", "main"]

RUNS = Path("rl_runs") / "family" / "family-robust"
"""Where the saved results live, under the docs directory."""

COMMANDS = {
    "test100.json": "python -m rl quality runs/robust/test100/family-robust-s0.pt --plants 100 --plant-seed 2027 "
                    "--workers 2 --json, then python scripts/family_robust_report.py --add-against "
                    "runs/robust/test100/family-robust-sS.pt --workers 2 for S = 1, 2, and "
                    "python scripts/family_robust_report.py --add-reference gait-oracle --workers 2",
    "rigid100.json": "python -m rl quality runs/robust/test100/family-robust-s0.pt --plants 100 --plant-seed 2027 "
                     "--plant-family FAMILY_LAG_0 --workers 2 --steps 20 --perturbed-starts 0 --against "
                     "runs/robust/test100/family-robust-s1.pt,runs/robust/test100/family-robust-s2.pt --json",
}
"""The commands behind the saved results (``runs/robust/test100/family-robust-sS.pt``: seed S's ``best.pt`` of
``python scripts/train_rabbit_policies.py run family-robust --seed S --out runs/robust``, with its card, renamed so
that the three have their own names; FAMILY_LAG_0: the card's family with ``actuator_lag=0.0:0.0``)."""

ADAPTIVE = {"adaptive-io": "adaptive_io", "adaptive-io-damping": "adaptive_io_damping",
            "adaptive-io-inertial": "adaptive_io_inertial", "adaptive-io-inertial-s2": "adaptive_io_inertial_s2"}
"""The adaptive references' names and their keys in ``rl quality --plants`` output."""

NON_LEARNING = ("io", "clf-qp", *ADAPTIVE)
"""The controllers that do not learn and do not know each plant's model: the candidates of the goals' rival."""

WALK_GOAL, LOSS_FACTOR = 0.99, 0.8
"""Issue 42's walk rate over all plants, and the factor on the rival's median loss."""


def _summary(q: dict[str, Any], name: str) -> dict[str, Any]:
    """The measures of controller ``name`` in a result (a policy's or an adaptive reference's keys; the other
    references have walk rates only)."""
    if name == q["policy"]:
        s = q
    elif name in q.get("against", {}):
        s = q["against"][name]
    elif name in ADAPTIVE and ADAPTIVE[name] in q:
        s = q[ADAPTIVE[name]]
    else:
        key = {"oracle": "oracle_walk_rate", "io": "io_walk_rate", "clf-qp": "clf_qp_walk_rate",
               "gait-oracle": "gait_oracle_walk_rate"}[name]
        return {"walk_rate": q[key]}
    return {k: s.get(k) for k in ("walk_rate", "loss_ratio_exact_median", "loss_ratio_exact_p90",
                                  "peak_torque_ratio_oracle_median", "peak_torque_ratio_oracle_p90")}


def learned(q: dict[str, Any]) -> list[str]:
    """The policies of a result: its own, then its ``--against`` ones."""
    return [q["policy"], *q.get("against", {})]


def controller_rows(q: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per controller of a result: its name, whether it learns, its measures and its fall causes."""
    names = learned(q) + ["oracle"] + (["gait-oracle"] if "gait_oracle_walk_rate" in q else []) + list(NON_LEARNING)
    rows = []
    for n in names:
        rows.append({"name": n, "learns": n in learned(q), **_summary(q, n),
                     "fall_causes": dict(q["fall_causes"].get(n, {}))})
    return rows


def best_non_learning(lag: dict[str, Any], rigid: dict[str, Any]) -> str:
    """The rival: the highest walk rate with the lag, ties to the lower median loss without it (None last)."""
    def key(n: str):
        loss = _summary(rigid, n).get("loss_ratio_exact_median")
        return (-_summary(lag, n)["walk_rate"], loss is None, loss if loss is not None else 0.0)
    return min(NON_LEARNING, key=key)


def goals(lag: dict[str, Any], rigid: dict[str, Any], policy: str) -> dict[str, Any]:
    """Issue 42's four goals for ``policy`` on the plants of ``lag`` (walks, peak) and ``rigid`` (loss)."""
    rival = best_non_learning(lag, rigid)
    p, r = _summary(lag, policy), _summary(lag, rival)
    pl, rl = _summary(rigid, policy)["loss_ratio_exact_median"], _summary(rigid, rival).get("loss_ratio_exact_median")
    checks = {
        "walks_99": p["walk_rate"] >= WALK_GOAL,
        "walks_as_rival": p["walk_rate"] >= r["walk_rate"],
        "loss_0.8_rival": pl is not None and rl is not None and pl <= LOSS_FACTOR * rl,
        "peak_p90_rival": (p["peak_torque_ratio_oracle_p90"] is not None and r.get("peak_torque_ratio_oracle_p90")
                           is not None and p["peak_torque_ratio_oracle_p90"] <= r["peak_torque_ratio_oracle_p90"]),
    }
    return {"policy": policy, "rival": rival, "walk_rate": p["walk_rate"], "rival_walk_rate": r["walk_rate"],
            "loss": pl, "rival_loss": rl, "peak_p90": p["peak_torque_ratio_oracle_p90"],
            "rival_peak_p90": r.get("peak_torque_ratio_oracle_p90"), "checks": checks, "met": all(checks.values())}


def _f(v, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


def _causes(c: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(c.items(), key=lambda kv: (-kv[1], kv[0]))) or "-"


def build_page(docs: Path) -> Page:
    """The page from the saved results under ``docs`` (:data:`RUNS`)."""
    folder = docs / RUNS
    lag = json.loads((folder / "test100.json").read_text())
    rigid = json.loads((folder / "rigid100.json").read_text())
    for q, what in ((lag, "test100.json"), (rigid, "rigid100.json")):
        if q["setting"]["gait"] != "family_trajectory1" or q["plant_seed"] != 2027:
            raise ValueError(f"{folder / what}: not the test plants (seed 2027) on family_trajectory1")
    missing = [n for n in learned(lag) if n not in learned(rigid)]
    if missing:
        raise ValueError(f"rigid100.json does not measure {', '.join(missing)} (test100.json does)")
    page = Page("The family policy on the robust gait")
    page += ["Generated by `python scripts/family_robust_report.py` (`rabbit_lab.experiments.family_robust`) from "
             f"saved results in `docs/{RUNS.as_posix()}/`; the page measures nothing. The policies are the three seeds "
             "of recipe `family-robust`: a correction inside `adaptive-io-inertial-s2` on `family_trajectory1` "
             "(docs/family_gait.md); seed 0 (`family-robust-s0`) is shipped as the experiment policy `family-robust` "
             "(`rl/policies/experiments`, its card naming the gait), so that `python -m rl quality family-robust "
             "--plants 100 --plant-seed 2027` measures it from a clone. Their commands:", ""]
    for f, cmd in COMMANDS.items():
        page += [f"- `{f}`: `{cmd}`"]
    page += ["", f"FAMILY_LAG_0 is `{rigid['family']}`: the same plants (the same draws) with no motor lag.", ""]

    page.section("1. The test plants with the lag")
    page += [""]
    page += [f"{lag['plants']} plants of seed {lag['plant_seed']}, family `{lag['family']}`. A controller walks a "
             f"plant when it walks {lag['config']['steps']} steps from x+ and from each of "
             f"{lag['config']['perturbed']} perturbed starts. Peak: the largest |u_i| of a 20-step walk from x+ "
             "over the oracle's, on the plants where both walk them. The fall causes count each plant not walked "
             "by the stop reason of its first fall.", ""]
    t = page.table(["controller", "learns", "walks", "peak / oracle median", "peak p90", "falls by cause"])
    for row in controller_rows(lag):
        t.row([row["name"], "yes" if row["learns"] else "no", f"{row['walk_rate'] * lag['plants']:.0f}/{lag['plants']}",
               _f(row.get("peak_torque_ratio_oracle_median")), _f(row.get("peak_torque_ratio_oracle_p90")),
               _causes(row["fall_causes"])], row)

    page += [""]
    page.section("2. The same plants without the lag")
    page += [""]
    page += [f"Each plant's held exact correction defines the loss there: per plant, the mean per-period loss of a "
             f"{rigid['config']['measure_steps']}-step walk from x+ over the exact correction's (the loss in torque "
             f"units of the policies' training). Walks: {rigid['config']['steps']} steps from x+ only.", ""]
    t = page.table(["controller", "learns", "walks (20 steps)", "loss / exact median", "loss p90", "peak p90"])
    for row in controller_rows(rigid):
        t.row([row["name"], "yes" if row["learns"] else "no",
               f"{row['walk_rate'] * rigid['plants']:.0f}/{rigid['plants']}", _f(row.get("loss_ratio_exact_median")),
               _f(row.get("loss_ratio_exact_p90")), _f(row.get("peak_torque_ratio_oracle_p90"))], row)

    page += [""]
    page.section("3. Issue 42's goals, per seed")
    page += [""]
    rival = best_non_learning(lag, rigid)
    page += [f"The rival (the best controller that does not learn, on the same gait and plants): `{rival}`. A goal "
             "is met (yes) or not (no).", ""]
    t = page.table(["seed", "walks >= 99 %", "walks >= rival's", "median loss <= 0.8 x rival's",
                    "peak p90 <= rival's", "all"])
    results = [goals(lag, rigid, n) for n in learned(lag)]
    for g in results:
        c = g["checks"]
        t.row([g["policy"], f"{'yes' if c['walks_99'] else 'no'} ({g['walk_rate']:.2f})",
               f"{'yes' if c['walks_as_rival'] else 'no'} ({g['walk_rate']:.2f} vs {g['rival_walk_rate']:.2f})",
               f"{'yes' if c['loss_0.8_rival'] else 'no'} ({_f(g['loss'])} vs {_f(g['rival_loss'])})",
               f"{'yes' if c['peak_p90_rival'] else 'no'} ({_f(g['peak_p90'])} vs {_f(g['rival_peak_p90'])})",
               "yes" if g["met"] else "no"], g)
    met = sum(g["met"] for g in results)
    failing = sorted({k for g in results for k, v in g["checks"].items() if not v})
    page += ["", "; ".join(f"{g['policy']}: median loss {g['loss'] / g['rival_loss']:.2f} x the rival's, peak p90 "
                           f"{g['peak_p90'] - g['rival_peak_p90']:+.3f} from it" for g in results
                           if g["loss"] is not None and g["rival_loss"] and g["peak_p90"] is not None
                           and g["rival_peak_p90"] is not None) + "."]
    page += ["", f"{met} of {len(results)} seeds meet every goal on the test plants."
             + (f" Goals missed by some seed: {', '.join(failing)}." if failing else "")]

    page += [""]
    vals = sorted(folder.glob("seed*/validation16.json"))
    if vals:
        page.section("4. The validation plants")
        page += ["", "Each seed on 16 validation plants (seed 10000, with the lag; `rl quality "
                 "runs/robust/family-robust/seedS/best.pt --plants 16 --plant-seed 10000 --gait-oracle --json`): "
                 "no loss (every plant has a lag). The rival is the best of the same candidates on these plants by "
                 "walk rate.", ""]
        t = page.table(["seed", "walks", "peak p90", "rival", "rival walks", "rival peak p90", "oracle walks",
                        "gait-oracle walks"])
        for path in vals:
            q = json.loads(path.read_text())
            rv = min(NON_LEARNING, key=lambda n, q=q: -_summary(q, n)["walk_rate"])
            p, r = _summary(q, q["policy"]), _summary(q, rv)
            t.row([path.parent.name, f"{p['walk_rate'] * q['plants']:.0f}/{q['plants']}",
                   _f(p["peak_torque_ratio_oracle_p90"]), rv, f"{r['walk_rate'] * q['plants']:.0f}/{q['plants']}",
                   _f(r.get("peak_torque_ratio_oracle_p90")), f"{q['oracle_walk_rate'] * q['plants']:.0f}",
                   _f(q.get("gait_oracle_walk_rate", None) and q["gait_oracle_walk_rate"] * q["plants"], ".0f")],
                  {"seed": path.parent.name, "walk_rate": p["walk_rate"], "rival": rv})
        page += [""]
    page.data["goals"] = results
    return page


@command_line
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default="docs", help="the results directory (default ./docs)")
    ap.add_argument("--render", action="store_true", help="re-render family_robust.md from its JSON")
    ap.add_argument("--add-against", dest="add_against", default=None, metavar="POLICY",
                    help="walk one more policy (a .pt with its card) on test100.json's plants and starts and add it "
                         "there (rl.family_quality.add_against), then write the page")
    ap.add_argument("--add-reference", dest="add_reference", default=None, metavar="NAME",
                    help="walk one more reference (e.g. gait-oracle) on test100.json's plants and starts and add it "
                         "there (rl.family_quality.add_reference), then write the page")
    ap.add_argument("--workers", type=int, default=1, help="worker processes of --add-against / --add-reference "
                                                             "(default 1)")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    data_path, out = docs / "family_robust.json", docs / "family_robust.md"
    if args.render:
        return rerender(data_path, out, "family_robust_report")
    if args.add_against is not None or args.add_reference is not None:
        from rabbit_hzd.files import write_text
        from rl.family_quality import add_against, add_reference

        path = docs / RUNS / "test100.json"
        q = json.loads(path.read_text())
        if args.add_against is not None:
            q = add_against(q, args.add_against, workers=args.workers)
            print(f"added {q['added_against'][-1]} to {path}")
        if args.add_reference is not None:
            q = add_reference(q, args.add_reference, workers=args.workers)
            print(f"added {q['added_references'][-1]} to {path}")
        write_text(path, json.dumps(q) + "\n")
    t0 = time.perf_counter()
    page = build_page(docs)
    page.finish(data_path, out, time.perf_counter() - t0)
    return 0
