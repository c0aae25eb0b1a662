"""One controller for the uncertain robot's family: the family policy, the specialists and the references on
plants of the family, against issue 27's goals: docs/family_quality.md.

Run: ``python scripts/family_quality_report.py [--workers 2] [--plants 100] [--plant-seed 2027] [--render]``

Two measurements of :func:`rl.family_quality.family_quality` (the ``rl quality POLICY --plants N``
command), the family policy ``family-adaptive-damping`` with ``scale3`` and ``family-dr`` against it,
on the same plants: the family of issue 27 (:data:`rl.family_quality.UNCERTAIN_ROBOT`, every plant with
a motor lag, so no exact correction exists), and the same family without the lag (the loss against each
plant's held exact correction is then defined); then each controller against the family goals, and on
the paper's settings (:func:`paper_tests`). ``--from-json LAG.json RIGID.json`` builds sections 1-3 from
the ``--json`` output of two earlier ``rl quality`` runs instead of measuring them (section 4 is measured
unless ``--no-paper-tests``); ``--add-reference NAME`` then walks one more reference on their plants and starts
(:func:`rl.family_quality.add_reference`: the page of this repository gained ``adaptive-io-inertial`` so,
``--from-json LAG.json RIGID.json --add-reference adaptive-io-inertial --workers 2``, 25 min);
``--add-against POLICY`` walks one more policy there as an ``--against`` one
(:func:`rl.family_quality.add_against`). ``--from-page`` starts from the page's own saved data instead (sections 1-4,
nothing walked again), and ``--add-stops`` gives rows saved before they carried stop reasons their stops
(:func:`rl.family_quality.add_stops`), so that the tables count every controller's falls by cause: the shipped page
so, ``--from-page --add-stops --workers 2``, 28 s.

Two modes measure a policy without writing the page (:func:`seed_test`, :func:`lag_check`):
``--seed-test POLICY OUT.json`` walks one seed of a recipe (a ``.pt`` of its run, e.g.
``runs/family/family/seed1/best.pt``) as an ``--against`` policy on the page's own plants and starts (the two
saved results in ``family_quality.json``; ``--plants N`` the first N of them) and on the paper's settings, and
writes its summaries (``docs/rl_runs/family/family/seedS/test.json``, read by ``docs/rl_results.md`` §11);
``--lag-check OUT.json POLICY [POLICY ...]`` walks 20 steps from x+ on the validation stream's plants of a lag
over 6.5 ms past the selection's four (no test plant), where recipe ``family-box100``'s peak goal is missed.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from rabbit_hzd.files import write_text
from rabbit_lab.experiments import command_line
from rabbit_lab.pages import Page, rerender

POLICY = "family-adaptive-damping"
"""The family policy of the page (an experiment policy, ``rl/policies/experiments``)."""
AGAINST = ("scale3", "family-dr", "family-adaptive-inertial-s2-obs", "family-box100", "family")
"""Measured on the same plants: the specialist of the paper's largest mismatch, the domain-randomized baseline, and
three residuals inside ``adaptive-io-inertial-s2`` (``family-box100``: with the penalty on beta; recipe ``family``:
the same in a quarter of its action box)."""
SEED = 2027
"""The plant seed of the page (no recipe trains or selects on it)."""


def rigid(family: str) -> str:
    """The family without its actuator-lag field."""
    return ",".join(p for p in family.split(",") if not p.startswith("actuator_lag="))


ADAPTIVE_LABELS = (("adaptive_io", "adaptive IO (no learning)"),
                   ("adaptive_io_damping", "adaptive IO with the damping (no learning)"),
                   ("adaptive_io_inertial", "adaptive IO with the inertial parameters (no learning)"),
                   ("adaptive_io_inertial_s2", "adaptive IO with the inertial parameters, from scale 2 (no learning)"))
"""The adaptive references' keys in ``rl quality --plants`` output and their rows' names."""


def adaptive_names(q: dict[str, Any]) -> list[str]:
    """The adaptive references measured in ``q`` (controller names of its rows)."""
    return [key.replace("_", "-") for key, _ in ADAPTIVE_LABELS if key in q]


def _f(v, spec=".2f") -> str:
    return "n/a" if v is None else format(v, spec)


def _pct(v) -> str:
    return "n/a" if v is None else f"{100 * v:.0f} %"


def table(page: Page, q: dict[str, Any]) -> None:
    """One row per controller: walk rates and the 20-step measures."""
    from rl.family_quality import summarize

    causes = q.get("fall_causes") if all("stops" in c for r in q["rows"] for c in r["controllers"].values()) else None
    cols = ["controller", "walk rate", "where the oracle walks", "loss / exact (median, p90)",
            "peak / oracle (median, p90)", "saturated"] + (["falls by their first stop reason"] if causes else [])

    def falls(name: str) -> list[str]:
        return [] if causes is None else [", ".join(f"{k} {v}" for k, v in causes.get(name, {}).items()) or "-"]

    t = page.table(cols)
    named = [(q["policy"], q["policy"], q)] + [(n, n, s) for n, s in q["against"].items()]
    for key, label in ADAPTIVE_LABELS:
        if key in q:
            named.append((label, key.replace("_", "-"), q[key]))
    for label, name, s in named:
        loss = (f"{_f(s.get('loss_ratio_exact_median'))}, {_f(s.get('loss_ratio_exact_p90'))}"
                if s.get("loss_ratio_exact_median") is not None else "n/a (a lag: no exact correction)")
        t.row([label, _pct(s["walk_rate"]), _pct(s["walk_rate_where_oracle_walks"]), loss,
               f"{_f(s.get('peak_torque_ratio_oracle_median'))}, {_f(s.get('peak_torque_ratio_oracle_p90'))}",
               _f(s.get("saturated_fraction"), ".3f")] + falls(name),
              {"name": label, **{k: v for k, v in s.items() if k not in ("rows", "against", "config", "setting",
                                                                         "fall_causes",
                                                                         *(key for key, _ in ADAPTIVE_LABELS))},
               **({"fall_causes": causes.get(name, {})} if causes else {})})
    refs = ("oracle", "gait_oracle", "io", "clf_qp") if "gait_oracle_walk_rate" in q else ("oracle", "io", "clf_qp")
    what = {"oracle": " (the plant's rigid-body model)",
            "gait_oracle": " (the oracle on a gait optimized for each plant's own model: that plant's optimum)"}
    for ref in refs:
        name = ref.replace("_", "-")
        t.row([name + what.get(ref, " (nominal model)"),
               _pct(q.get(f"{ref}_walk_rate")),
               _pct(summarize(q["rows"], name)["walk_rate_where_oracle_walks"]) if ref == "gait_oracle" else ""]
              + (["", "", ""] + falls(name) if causes else []),
              {"name": ref, "walk_rate": q.get(f"{ref}_walk_rate"),
               **({"fall_causes": causes.get(name, {})} if causes else {})})
    if "gait_oracle_walk_rate" in q:
        from rabbit_hzd.plant import parse_plant

        walks = [(r["controllers"]["oracle"]["walks"], r["controllers"]["gait-oracle"]["walks"]) for r in q["rows"]]
        entries = [r["controllers"]["gait-oracle"] for r in q["rows"] if not r["controllers"]["gait-oracle"]["walks"]]
        no_gait = sum(c.get("stops") == ["gait_optimization_failed"] for c in entries)
        fell = [c["walked"] for c in entries if c.get("stops") != ["gait_optimization_failed"]]
        from_x_plus = sum(w[0] < q["config"]["steps"] for w in fell)
        lagging = any(parse_plant(r["plant"]).actuator_lag > 0 for r in q["rows"])
        page.append(f"The gait-oracle walks {sum(g for _, g in walks)} of the {len(walks)} plants: "
                    f"{sum(g and not o for o, g in walks)} that the oracle falls on, and it falls on "
                    f"{sum(o and not g for o, g in walks)} that the oracle walks. Of its {len(fell)} falls "
                    f"{from_x_plus} are from x+ and {len(fell) - from_x_plus} from a perturbed start after walking "
                    f"x+" + (f" (on {no_gait} plants IPOPT found no gait)" if no_gait else "")
                    + f": each plant's own gait is the base gait's request (`{q['setting']['gait']}`'s friction "
                    "coefficient among it) optimized on the plant's rigid model"
                    + (", its lag left out" if lagging else "") + ", so it is that plant's optimum on the orbit, "
                    "not a ceiling on what a controller can walk from other starts.")



def counted(q: dict[str, Any]) -> dict[str, int]:
    """The verdict's counts from the rows: plants where the oracle walks and each controller's share."""
    rows = q["rows"]
    oracle = [r for r in rows if r["controllers"]["oracle"]["walks"]]
    out = {"plants": len(rows), "oracle_walks": len(oracle)}
    measured = set(rows[0]["controllers"]) if rows else set()
    for name in [q["policy"], *q["against"], *adaptive_names(q), "io", "clf-qp"]:
        if name not in measured:  # a reference left out of --references
            continue
        out[name] = sum(r["controllers"][name]["walks"] for r in rows)
        out[name + " where the oracle walks"] = sum(r["controllers"][name]["walks"] for r in oracle)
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

    keep = {q["policy"], *q["against"], *adaptive_names(q), "oracle", "io"}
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
    where = [f"`{name}` {n[name + ' where the oracle walks']}" for name in [q["policy"], *q["against"]]]
    where += [f"{label} {n[key.replace('_', '-') + ' where the oracle walks']}" for key, label in ADAPTIVE_LABELS
              if key in q]
    page += ["", f"Counted from the rows: the oracle walks {n['oracle_walks']} of {n['plants']} plants; where it "
                 "walks, "
             + ", ".join(where) + f", the original IO controller {n.get('io where the oracle walks', 'n/a')} and "
             f"the CLF-QP {n.get('clf-qp where the oracle walks', 'n/a')}.", ""]
    if image:
        page += [f"![walk rate against each plant field]({image})", ""]
    return n


GOAL_ROWS = (("walk_rate_where_oracle_walks", ">= 95 % of the plants the oracle walks (with the lag)", "lag", 0.95, 1),
             ("loss_ratio_exact_median", "loss / exact, median <= 2 (without the lag)", "rigid", 2.0, -1),
             ("peak_torque_ratio_oracle_p90", "peak / oracle, p90 <= 1.2 (with the lag)", "lag", 1.2, -1),
             ("saturated_fraction", "saturated <= 0.1 (with the lag)", "lag", 0.1, -1))
"""Issue 27's goals of a family controller: (key, text, family, bound, +1 for at least / -1 for at most)."""


def goals(page: Page, lag: dict[str, Any], rig: dict[str, Any]) -> dict[str, dict]:
    """Section 3: each controller against issue 27's family goals (walk rate and peak torque on the family with
    the lag, the loss on the family without it, where the held exact correction is defined)."""
    page.section("3. The family goals, controller by controller")
    page += ["", f"Issue 27's goals for one controller of the family, on the {lag['plants']} plants of seed "
             f"{lag['plant_seed']} (no training used them). Walk rate, peak torque and saturation on the family with "
             "the lag (section 1), the loss on the same family without it (section 2: with a motor lag no exact "
             "correction exists). `n/a`: not defined for that controller (the adaptive controllers have no "
             "action to saturate).", ""]
    names = [(lag["policy"], lag, rig, False)] + [(n, lag["against"][n], rig["against"].get(n, {}), False)
                                                  for n in lag["against"]]
    odd = [key for key, _ in ADAPTIVE_LABELS if (key in lag) != (key in rig)]
    if odd:
        raise ValueError(f"the two measurements do not hold the same references: {odd} in one only")
    names += [(label, lag[key], rig[key], True) for key, label in ADAPTIVE_LABELS if key in lag]
    t = page.table(["controller", *[text for _, text, _, _, _ in GOAL_ROWS], "goals met"])
    out = {}
    for name, ql, qr, no_action in names:
        cells, met, verdict = [], 0, {}
        for key, _, fam, bound, sign in GOAL_ROWS:
            v = (ql if fam == "lag" else qr).get(key)
            ok = v is not None and (v >= bound if sign > 0 else v <= bound)
            if key == "saturated_fraction" and v is None and no_action:
                ok = True  # an adaptive reference has no action to saturate
            met += ok
            verdict[key] = {"value": v, "met": ok}
            cells.append(("n/a" if v is None else (_pct(v) if key.startswith("walk") else _f(v, ".3g" if key.startswith(
                "sat") else ".2f"))) + (" (met)" if ok and v is not None else "" if v is None else " (missed)"))
        t.row([name, *cells, f"{met} of {len(GOAL_ROWS)}"], {"name": name, "goals": verdict, "met": met})
        out[name] = {"goals": verdict, "met": met}
    page.append("")
    return out


PAPER_TESTS = (("uniform scales 1-4, 50 steps", None), ("scale 1.5 at 105 N m, 200 steps", (1.5, 105.0)),
               ("scale 3 at 155 N m, 200 steps", (3.0, 155.0)), ("rl_trajectory2 at scale 3, 200 steps", "traj2"))
"""Issue 27's tests of a family policy on the paper's settings."""


def _paper_head(page: Page, steps: int):
    """Section 4's title, text and table: (steps of the scale walks, of the others, the table)."""
    page.section("4. The paper's settings")
    n50, n200 = min(50, steps), min(200, steps)
    page += ["", f"From x+ on the paper's plants: uniform scales 1, 1.5, 2, ..., 4 ({n50} steps each), scale 1.5 "
             f"under 105 N m and scale 3 under 155 N m ({n200} steps), the untrained `rl_trajectory2` at scale 3 "
             f"({n200} steps, peak |u| against the oracle's on the same walk; goal 1.2). Steps walked.", ""]
    return n50, n200, page.table(["controller", *[title for title, _ in PAPER_TESTS], "all met"])


def paper_tests(page: Page, names: list[str], steps: int = 200) -> dict[str, dict]:
    """Section 4: the paper's settings (uniform scales 1 to 4 for 50 steps, 105 N m at 1.5 and 155 N m at 3 for
    200, the untrained rl_trajectory2 at scale 3 for 200 with peak |u| <= 1.2 x the oracle's), each controller
    from x+ (``steps`` < 200 shortens every walk, for a smoke run)."""
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.walking import WalkConfig, walk
    from rabbit_lab.controllers import resolve

    n50, n200, t = _paper_head(page, steps)
    g1, g2 = load_gait("rl_trajectory1"), load_gait("rl_trajectory2")
    oracle2 = walk(g2, WalkConfig(scale=3.0, controller=resolve("oracle").spec, steps=n200))
    out = {}
    loaded: dict = {}  # each policy loaded once
    for name in names:
        cells, ok_all, rec = [], True, {}
        try:
            spec = resolve(name, policies=loaded).spec
        except ValueError as exc:  # e.g. a policy of a saved JSON that is not shipped
            t.row([name, *["not loadable"] * len(PAPER_TESTS), "—"], {"name": name, "error": str(exc)})
            continue
        scales = [1.0 + 0.5 * k for k in range(7)]
        walked = [walk(g1, WalkConfig(scale=sc, controller=spec, steps=n50)).steps_completed for sc in scales]
        ok = min(walked) >= n50
        cells.append(f"{min(walked)} of {n50} (fewest)" + ("" if ok else ", falls at "
                                                                         f"{scales[walked.index(min(walked))]:g}"))
        rec["scales"] = dict(zip([str(sc) for sc in scales], walked))
        ok_all &= ok
        for title, setting in PAPER_TESTS[1:3]:
            sc, lim = setting
            n = walk(g1, WalkConfig(scale=sc, controller=resolve(name, torque_limit=lim, policies=loaded).spec,
                                    steps=n200)).steps_completed
            cells.append(f"{n}")
            rec[title] = n
            ok_all &= n >= n200
        r2 = walk(g2, WalkConfig(scale=3.0, controller=spec, steps=n200))
        ratio = r2.peak_torque / oracle2.peak_torque if r2.steps_completed >= n200 else None
        cells.append(f"{r2.steps_completed}, peak {_f(ratio)} x")
        rec["trajectory2"] = {"steps": r2.steps_completed, "peak_ratio_oracle": ratio}
        ok_all &= ratio is not None and ratio <= 1.2
        t.row([name, *cells, "yes" if ok_all else "no"], {"name": name, **rec, "all_met": ok_all})
        out[name] = dict(rec, all_met=ok_all)
        print(t.rows[-1]["cells"], file=sys.stderr, flush=True)
    page.append("")
    return out


def paper_section(page: Page, paper: dict[str, dict], steps: int = 200) -> None:
    """Section 4 rendered from the stored results of :func:`paper_tests` (a rebuilt page, nothing walked)."""
    n50, n200, t = _paper_head(page, steps)
    for name, rec in paper.items():
        walked = list(rec["scales"].values())
        fewest = min(walked)
        cells = [f"{fewest} of {n50} (fewest)" + ("" if fewest >= n50 else
                                                   f", falls at {float(list(rec['scales'])[walked.index(fewest)]):g}")]
        cells += [f"{rec[title]}" for title, _ in PAPER_TESTS[1:3]]
        r2 = rec["trajectory2"]
        cells.append(f"{r2['steps']}, peak {_f(r2['peak_ratio_oracle'])} x")
        t.row([name, *cells, "yes" if rec["all_met"] else "no"], {"name": name, **rec})
    page.append("")


INTRO = ("The shipped policies are specialists: each learned the exact correction of one plant. A real robot's masses "
         "are known to tens of percent, its friction and motors less. Here, on the same plants: a policy for the "
         "whole family, the specialist `scale3`, the domain-randomized baseline `family-dr`, and the references: the "
         "oracle (the IO controller on the plant's rigid-body parameters: it knows every mismatch but the motor "
         "lag), the paper's original IO controller and the CLF-QP (both on the nominal model), and four adaptive IO "
         "controllers (`rabbit_hzd.adaptive`, no learning, no plant knowledge): `adaptive-io`, u = s_hat u_IO with "
         "1/s_hat estimated every 10 ms by recursive least squares (forgetting 0.95) from the period's own output "
         "accelerations (exact from the end-state rates) and the nominal model's terms (trapezoids); "
         "`adaptive-io-damping`, the same regression with the joint damping as a second parameter (ydd = L_f^2 y + "
         "(1/s) L_gL_f y (u - b dq_a) is linear in 1/s and b/s), compensated, u = s_hat u_IO + b_hat dq_a; "
         "`adaptive-io-inertial`, the nine inertial parameters (m, m c, J of torso, femur and tibia), the damping and "
         "the motor lag estimated every 10 ms by least squares (forgetting 0.95, a ridge of 1e-3 pulling the links' "
         "deviations from a uniform scale, the damping and the lag to 0) from the pinned stance dynamics, which are "
         "linear in them (momentum change over the period exact, the rest trapezoids), and the IO controller of the "
         "estimated model (`rabbit_hzd.adaptive.AdaptiveInertial`); `adaptive-io-inertial-s2`, the same started "
         "from a uniform scale of 2 instead of the model (the geometric middle of the family's scales 1 to 4, so "
         "that the first 10 ms, run before any data, are off by at most a factor of 2; chosen among 1, 1.5 and 2 on "
         "24 plants of the validation seed 10 000: peak p90 1.25, 1.18, 1.16, loss median 1.45, 1.18, 1.07).")


def build(lag: dict[str, Any], rig: dict[str, Any], images: tuple[str | None, str | None] = (None, None),
          paper: dict[str, dict] | None = None, paper_steps: int = 200, paper_tests_run: bool = True) -> Page:
    page = Page("The uncertain robot: one controller for a family of plants")
    page += ["Generated by `python scripts/family_quality_report.py` (`rabbit_lab.experiments.family_quality`); "
             f"sections 1 and 2 are each one `python -m rl quality {lag['policy']} --plants N --plant-seed S --against "
             + ",".join(a for a in lag["against"] if a not in lag.get("added_against", ()))
             + " --plant-family F` (`rl.family_quality`)"
             + (", with " + ", ".join(f"`{a}`" for a in lag["added_against"]) + " added on their plants and starts "
                "(`--add-against`)" if lag.get("added_against") else "") + ".", "", INTRO, "",
             f"`{lag['policy']}` is recipe `{lag['policy']}` (`rl.recipes.EXPERIMENTS`, shipped in "
             "`rl/policies/experiments`): the method trained on a plant of the family per episode, its correction "
             "inside `adaptive-io-damping` (u = s_hat (u_IO + alpha v + beta) + b_hat dq_a; a plant whose masses are s "
             "times another's moves under u as the other under u / s, so the policy learns the residual of the plant "
             "divided by its mass scale), the 14 states alone in its observation, selected on the first 4 plants of "
             "seed 10 000 (`rl.recipes.VALIDATION_SEED`) in the goals' measures. `family-dr` is the same method with "
             "no base and no plant information (domain randomization)."
             + (" `family-adaptive-inertial-s2-obs` (recipe of the same name, seed 0) is a residual inside "
                "`adaptive-io-inertial-s2` with the base's estimate (log s_hat, the damping, the lag, the estimate's "
                "age) in its observation, trained at fine-tuning rates for 20 000 steps and selected on the same "
                "validation plants (its checkpoint at 15 000 steps, the one that walks all 5 validation starts)."
                if "family-adaptive-inertial-s2-obs" in lag["against"] else "")
             + (" `family-box100` (recipe of the same name, seed 0) is the same residual with a penalty on beta (10 "
                "on the normalized ||a_beta||^2: beta is the torque a correction adds along the orbit), a prior toward "
                "its base, selected on the validation plants where the oracle walks (the goals' own plants: the second "
                "validation plant is one the oracle falls on)."
                if "family-box100" in lag["against"] else "")
             + (" `family` (recipe `family`, issue 27's, seed 0) is `family-box100` in a quarter of its action box "
                "(`box_fraction` 0.25), chosen on the validation stream's lagging plants, where it adds less to its "
                "base's peak torque."
                if "family" in lag["against"] else ""), ""]
    n_lag = section(page, "1. The family of issue 27 (a motor lag on every plant)", lag, images[0])
    n_rig = section(page, "2. The same family without the lag (its own plants: the seed draws one number per "
                          "varied field)", rig, images[1])
    verdicts = goals(page, lag, rig)
    if paper is None and paper_tests_run:
        names = [f"rl:{lag['policy']}", *[f"rl:{a}" for a in lag["against"]], *adaptive_names(lag)]
        paper = paper_tests(page, names, paper_steps)
    elif paper is None:
        paper = {}
        page.section("4. The paper's settings")
        page += ["", "(not measured: `--no-paper-tests`.)", ""]
    else:
        paper_section(page, paper, paper_steps)
    page.section("Verdict")
    best = max(verdicts.items(), key=lambda kv: kv[1]["met"])
    winners = [n for n, v in verdicts.items() if v["met"] == best[1]["met"]]
    pol = lag["policy"]

    def closest(key):
        vals = [(v["goals"][key]["value"], n) for n, v in verdicts.items() if v["goals"][key]["value"] is not None]
        return f"{min(vals)[1]} ({min(vals)[0]:.2f})" if vals else "n/a"

    def side(name):  # a winner's goal figures, and its walk rate without the lag (not a goal)
        g = verdicts[name]["goals"]
        key = next((k for k, label in ADAPTIVE_LABELS if label == name), None)
        r = rig if name == rig["policy"] else rig.get(key) if key else rig["against"].get(name)
        w = (r or {}).get("walk_rate_where_oracle_walks")

        def val(k, f):
            return "n/a" if g[k]["value"] is None else format(g[k]["value"], f)

        def pct(v):
            return "n/a" if v is None else f"{100 * v:.0f} %"

        return (f"{name} walks {pct(g['walk_rate_where_oracle_walks']['value'])} of the oracle's plants "
                f"(without the lag {pct(w)}), loss median "
                f"{val('loss_ratio_exact_median', '.2f')}, peak p90 {val('peak_torque_ratio_oracle_p90', '.2f')}, "
                f"saturated {val('saturated_fraction', '.2g')}")

    def on(key, what):
        met = [f"{n} ({v['goals'][key]['value']:.2f})" for n, v in verdicts.items() if v["goals"][key]["met"]
               and v["goals"][key]["value"] is not None]
        return f"{what} met by " + ", ".join(met) if met else f"{what} missed by all, closest {closest(key)}"

    def everywhere(name):
        key = next((k for k, label in ADAPTIVE_LABELS if label == name), None)
        qs = [(q if name == q["policy"] else q.get(key) if key else q["against"].get(name)) for q in (lag, rig)]
        return all(s is not None and s.get("walk_rate_where_oracle_walks") == 1.0 for s in qs)

    page += [f"- Most family goals met: {', '.join(winners)} ({best[1]['met']} of {len(GOAL_ROWS)}). "
             f"The learned family policy `{pol}` meets {verdicts[pol]['met']}; the specialist `scale3` "
             f"{verdicts.get('scale3', {}).get('met', 'n/a')}; the domain-randomized `family-dr` "
             f"{verdicts.get('family-dr', {}).get('met', 'n/a')}"
             + (f"; the recipe `family`, issue 27's, {verdicts['family']['met']}" if "family" in verdicts else "")
             + "." + ("" if len(winners) < 2 else " Side by side: " + "; ".join(side(n) for n in winners) + "."),
             f"- {on('loss_ratio_exact_median', 'The loss median (<= 2)')}; "
             f"{on('peak_torque_ratio_oracle_p90', 'the peak p90 (<= 1.2)')}. Walking every plant the oracle walks, "
             "with and without the lag: " + (", ".join(n for n in verdicts if everywhere(n)) or "none") + ".",
             "- The paper's settings met in full by: "
             + (", ".join(n for n, v in paper.items() if v["all_met"]) or "none") + ".",
             "- What each result is: the adaptive controllers estimate the plant online from the loop's own signals "
             "(one, two or eleven numbers); the learned controllers add a correction of the states alone (or, "
             "`family-adaptive-inertial-s2-obs`, `family-box100` and `family`, of the states and the base's "
             "estimate), which cannot tell the plants of the family apart beyond what the base estimates. Learned "
             "residuals inside the estimator of the inertial parameters, started from the model and from scale 2, "
             "each with and without its estimate in the observation, are in `rl/experiments.json`; on the "
             "validation plants none beat its zero correction's loss but `family-box100` (and its variants "
             "`family-bp30`, `-bp100`, `-sqrt`, `-clip`, `-box50`, and `family`), a residual with a prior toward its "
             "base, selected where the oracle walks; on the lagging plants it compensates the lag and pays in peak "
             "torque, the less the smaller its action box (`docs/rl_runs/recipe_notes.json`).", ""]
    page.data.update(lag=lag, rigid=rig, counts={"lag": n_lag, "rigid": n_rig}, goals=verdicts, paper_tests=paper)
    return page


def seed_test(policy: str, data: dict[str, Any], workers: int = 1, plants: int | None = None,
              steps: int = 200, progress=None) -> dict[str, Any]:
    """One policy (a shipped name or a ``.pt``) on the page's saved plants and starts (``data``, the page's
    ``data``: ``lag`` and ``rigid``, the first ``plants`` of each if given) as an ``--against`` policy
    (:func:`rl.family_quality.add_against`), and on the paper's settings (:func:`paper_tests`, ``steps`` as
    there): ``{"policy", "plants", "plant_seed", "lag", "rigid", "paper"}`` with the two families' summaries
    (:func:`rl.family_quality.summarize`'s keys) and the paper's record (``all_met``). A policy the page
    measured already (its name among the ``--against`` ones) takes the page's own rows (``from_page``)."""
    from rl.family_quality import add_against
    from rl.policy import load_policy

    out: dict[str, Any] = {"policy": str(policy)}
    name = load_policy(policy).name
    if name in data["lag"]["against"] and f"rl:{name}" in (data.get("paper_tests") or {}):  # on the page already
        out.update({key: data[key]["against"][name] for key in ("lag", "rigid")}, plants=data["lag"]["plants"],
                   plant_seed=data["lag"]["plant_seed"], paper=data["paper_tests"][f"rl:{name}"], from_page=name)
        return out
    for key in ("lag", "rigid"):
        q = data[key]
        if plants is not None:
            q = dict(q, plants=int(plants), rows=q["rows"][:int(plants)])
        got = add_against(q, str(policy), workers=workers, progress=progress)
        out[key] = got["against"][got["added_against"][-1]]
        out["plants"], out["plant_seed"] = got["plants"], got["plant_seed"]
    name = f"rl:{policy}"
    out["paper"] = paper_tests(Page("seed test"), [name], steps).get(name)
    return out


LAG_CHECK = {"plants": 10, "min_lag": 0.0065, "skip": 4, "draw": 60}
""":func:`lag_check`'s plants: the first ``plants`` of a lag over ``min_lag`` [s] among ``draw`` plants of the
validation stream (:data:`rl.recipes.VALIDATION_SEED`) past its first ``skip`` (the selection's)."""


def lag_check(policies: list[str], family: str | None = None, steps: int = 20) -> dict[str, Any]:
    """Each policy and its zero correction (``"zero"``, on the first policy's card: its base alone) on the
    validation stream's lagging plants (:data:`LAG_CHECK`), ``steps`` steps from x+
    (:func:`rl.quality.core_measures`): per policy the plants the oracle walks, those it walks, and the median
    and largest peak torque against the oracle's over the plants it walks. ``family`` defaults to the first
    policy's card's."""
    import numpy as np

    from rabbit_hzd.plant import parse_plant_family
    from rl.policy import load_policy
    from rl.quality import QualityConfig, core_measures
    from rl.selection import VALIDATION_SEED, _hold_of

    c = LAG_CHECK
    cards = {name: load_policy(name) for name in policies}
    first = cards[policies[0]].env_kwargs
    family = family or first["plant_family"]
    specs = [sp for sp in parse_plant_family(family).sample(c["draw"], VALIDATION_SEED)[c["skip"]:]
             if sp.actuator_lag > c["min_lag"]][:c["plants"]]
    setting = {k: v for k, v in first.items() if k not in ("plant_family", "plant_seed")}
    refs: dict = {}
    out: dict[str, Any] = {"plants": [sp.text() for sp in specs], "steps": steps, "config": dict(c), "policies": {}}
    cfg = QualityConfig(walk_steps=steps)
    for name in [*policies, "zero"]:
        rows = []
        for sp in specs:
            if name == "zero":
                def act(x):
                    return np.zeros(20)
                kw = dict(setting, scale=sp.scale, plant=sp.text(scale=False) or None)
            else:
                act = cards[name].act
                kw = dict({k: v for k, v in cards[name].env_kwargs.items() if k not in ("plant_family", "plant_seed")},
                          scale=sp.scale, plant=sp.text(scale=False) or None)
            m = core_measures(_hold_of(act, kw), act, kw, config=cfg, references=refs)
            if m["oracle_walk_steps"] >= steps:
                rows.append((m["walk"]["steps"] >= steps, m["peak_torque_ratio_oracle"]))
        peaks = [pk for ok, pk in rows if ok and pk is not None]
        card = {} if name == "zero" else cards[name].card
        label = name if name == "zero" else str(card.get("name") or (card.get("recipe") or {}).get("name") or name)
        out["policies"][label] = {"oracle_walks": len(rows), "walks": sum(ok for ok, _ in rows),
                                 "peak_median": float(np.median(peaks)) if peaks else None,
                                 "peak_max": float(max(peaks)) if peaks else None}
    return out


@command_line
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
                    help="build sections 1-3 from saved `rl quality --plants ... --json` outputs: the family with the "
                    "lag, then without it (section 4, the paper's settings, is still measured)")
    ap.add_argument("--add-reference", dest="add_reference", action="append", default=[], metavar="NAME",
                    help="with --from-json: measure this reference (rl.family_quality.REFERENCES) on the saved "
                    "results' plants and starts and add its rows (rl.family_quality.add_reference); repeatable")
    ap.add_argument("--add-against", dest="add_against", action="append", default=[], metavar="POLICY",
                    help="with --from-json: measure this policy (a shipped name or a .pt path) on the saved results' "
                    "plants and starts as an --against policy (rl.family_quality.add_against); repeatable")
    ap.add_argument("--from-page", dest="from_page", action="store_true",
                    help="build from this page's own saved data (family_quality.json: sections 1-4, nothing walked "
                    "again) instead of --from-json, then apply --add-reference / --add-against / --add-stops")
    ap.add_argument("--add-stops", dest="add_stops", action="store_true",
                    help="with --from-json or --from-page: walk each controller again from the starts it fell from "
                    "on saved rows without stop reasons, checked to fall where saved (rl.family_quality.add_stops), "
                    "and count every controller's falls by cause")
    ap.add_argument("--no-paper-tests", dest="paper_tests", action="store_false",
                    help="leave out section 4 (the paper's settings, about a minute per controller)")
    ap.add_argument("--render", action="store_true", help="re-render family_quality.md from its JSON")
    ap.add_argument("--seed-test", dest="seed_test", nargs=2, metavar=("POLICY", "OUT"), default=None,
                    help="measure POLICY (a .pt of a run) on the page's saved plants (the first --plants if fewer) "
                         "and the paper's settings, write OUT (JSON); the page is not written")
    ap.add_argument("--lag-check", dest="lag_check", nargs="+", metavar="OUT_OR_POLICY", default=None,
                    help="OUT.json POLICY [POLICY ...]: each policy on the validation stream's lagging plants, "
                         "--steps steps from x+ (at most 20); the page is not written")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    data_path, out = docs / "family_quality.json", docs / "family_quality.md"
    if args.render:
        return rerender(data_path, out, "family_quality_report")
    if args.seed_test or args.lag_check:
        from rl.policy import PolicyError

        try:
            if args.seed_test:
                pol, dest = args.seed_test
                data = json.loads(data_path.read_text())["data"]
                res = seed_test(pol, data, workers=args.workers, plants=min(args.plants, data["lag"]["plants"]),
                                steps=args.steps, progress=lambda m: print(m, file=sys.stderr))
            else:
                if len(args.lag_check) < 2:
                    print("error: --lag-check takes OUT.json and at least one POLICY", file=sys.stderr)
                    return 2
                dest, pols = args.lag_check[0], args.lag_check[1:]
                res = lag_check(pols, steps=min(args.steps, 20))
        except (OSError, ValueError, KeyError, PolicyError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        Path(dest).parent.mkdir(parents=True, exist_ok=True)
        write_text(dest, json.dumps(res, indent=1) + "\n")
        print(f"wrote {dest}")
        return 0
    t0 = time.perf_counter()
    saved_paper, saved_wall = None, 0.0
    if args.from_page and args.from_json:
        print("error: --from-page and --from-json each give the saved results: give one", file=sys.stderr)
        return 2
    if args.from_page or args.from_json:
        if args.from_page:
            try:
                page_data = json.loads(data_path.read_text())["data"]
                saved, sources = [page_data["lag"], page_data["rigid"]], [f"{data_path} (lag)",
                                                                          f"{data_path} (rigid)"]
            except (OSError, ValueError, KeyError, TypeError) as exc:
                print(f"error: --from-page: {data_path} holds no saved page data ({exc!r}): run the report without "
                      "--from-page first", file=sys.stderr)
                return 2
            saved_paper = page_data.get("paper_tests")
            wall = page_data.get("wall_s") or 0.0
            if isinstance(wall, bool) or not isinstance(wall, (int, float)):
                print(f"error: --from-page: {data_path}: wall_s must be a number of seconds, got {wall!r}",
                      file=sys.stderr)
                return 2
            saved_wall = float(wall)
        else:
            if len(args.from_json) != 2:
                print("error: --from-json takes 2 files (the family with the lag, without it)", file=sys.stderr)
                return 2
            try:
                saved = [json.loads(Path(p).read_text()) for p in args.from_json]
            except (OSError, ValueError) as exc:
                print(f"error: --from-json: {exc}", file=sys.stderr)
                return 2
            sources = list(args.from_json)
        lag, rig = saved
        for name, q in zip(sources, saved):
            if not isinstance(q, dict) or not {"rows", "against", "family", "config", "plants", "plant_seed",
                                               "setting"} <= set(q):
                print(f"error: {name}: not the output of `rl quality POLICY --plants N --json`",
                      file=sys.stderr)
                return 2
        from rl.family_quality import add_against, add_reference

        for flag, names, add in (("--add-reference", args.add_reference, add_reference),
                                 ("--add-against", args.add_against, add_against)):
            try:
                for name in names:
                    lag, rig = (add(q, name, workers=args.workers, progress=lambda m: print(m, file=sys.stderr))
                                for q in (lag, rig))
            except (ValueError, KeyError, TypeError) as exc:
                print(f"error: {flag}: {exc!r}" if not isinstance(exc, ValueError) else f"error: {flag}: {exc}",
                      file=sys.stderr)
                return 2
        if args.add_stops:
            from rl.family_quality import add_stops

            try:
                lag, rig = (add_stops(q, workers=args.workers, progress=lambda m: print(m, file=sys.stderr))
                            for q in (lag, rig))
            except (ValueError, KeyError, TypeError) as exc:
                print(f"error: --add-stops: {exc}" if isinstance(exc, ValueError) else f"error: --add-stops: {exc!r}",
                      file=sys.stderr)
                return 2
    elif args.add_reference or args.add_against or args.add_stops:
        print("error: --add-reference, --add-against and --add-stops need --from-json or --from-page (a fresh "
              "measurement walks every controller, with its stops)", file=sys.stderr)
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
    page = build(lag, rig, ("family_quality/lag.png", "family_quality/rigid.png"), paper=saved_paper,
                 paper_steps=int(lag["config"]["steps"]) if args.from_page else args.steps,
                 paper_tests_run=args.paper_tests)
    if args.from_page or args.from_json:
        n_first = (len(lag["rows"][0]["controllers"]) - len(lag.get("added_references", []))
                   - len(lag.get("added_against", [])))  # walked by the rl quality command itself
        page.append("Sections 1 and 2 are the `--json` outputs of the `rl quality ... --plants 100` commands, "
                    "assembled "
                    f"with `--from-json` ({n_first} controllers a plant, the two side by side on the 2 cores)"
                    + "".join(f", with {', '.join(f'`{n}`' for n in names)} {how} on the same plants and starts by "
                              f"`{flag}` (the oracle walked again, and checked to walk as saved)"
                              for names, how, flag in ((lag.get("added_references", []), "measured", "--add-reference"),
                                                       (lag.get("added_against", []), "added as `--against` "
                                                        "policies", "--add-against")) if names) + ".")
        added = [q["stops_added"] for q in (lag, rig) if "stops_added" in q]
        if added:
            differ = sum(len(a["differ"]) for a in added)
            again = sorted({n for a in added for n in a["controllers"]})
            page.append("The falls by cause come from `--add-stops` (`rl.family_quality.add_stops`): these rows were "
                        "saved before a row carried its stop reasons, so "
                        + ", ".join(f"`{n}`" for n in again) + " were walked again on each plant from the starts "
                        "they fell from, and the first stop reason of each fall counted (a controller added later "
                        "carries its own); "
                        + ("every walk again ended on the step the saved one did."
                           if differ == 0 else f"{differ} walks again ended on another step than the saved ones "
                           "(each marked `stops_differ` in the rows, with the steps now, and not counted)."))
    if args.from_page:  # the page's own measurement took its time; this run only adds to it
        added_now = bool(args.add_reference or args.add_against or args.add_stops)
        page.append("This page was rebuilt from its own saved data (`--from-page`"
                    + (", with this run's additions" if added_now else "")
                    + f") in {time.perf_counter() - t0:.0f} s; the time below adds that to the {saved_wall:.0f} s "
                    "the saved data record (`wall_s`: the "
                    "run that assembled them and each run that rebuilt or added to them since, not the `rl quality` "
                    "measurements behind sections 1 and 2).")
    page.finish(data_path, out, saved_wall + time.perf_counter() - t0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
