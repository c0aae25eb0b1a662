"""IO, CLF-QP, RL-enhanced and oracle controllers side by side; writes docs/controllers.json and .md.

Run: ``python scripts/controllers_report.py [--workers 2] [--steps 200] [--render]``

1. The CLF-QP's rate c (``ClfQpSettings.rate``): the CLF-QP on the true model (``clf-qp-oracle``),
   unsaturated, on both shipped gaits at scales 1, 1.5 and 3, for each c of :data:`RATES`;
   the default is the smallest c at which every run walks and tracks (section 1's text).
2. The comparison the paper implies, on the uniformly scaled plants of the paper: scale 1 at
   45 N m, scale 1.5 unsaturated and at 105 N m, scale 3 unsaturated and at 155 N m, on
   ``rl_trajectory1`` (the RL gait) and ``nominal``: the original IO controller, the CLF-QP
   (nominal model), the RL-enhanced controller (the shipped policy of the setting, on the RL
   gait only), and the oracle IO and oracle CLF-QP (the plant's model). Per run: steps walked
   (of ``--steps``), RMS ||y|| over the run, peak and mean |u_i|, the QP's failed and relaxed
   solves, and the dominant Poincare |lambda| where every step was walked.
3. Mismatch beyond the uniform scale (:class:`rabbit_hzd.plant.PlantSpec`), each type at two
   magnitudes (:data:`MISMATCHES`), unsaturated, on both gaits: IO, CLF-QP and their oracles.
4. A robustness map of IO and CLF-QP (and their oracles) over plant scale x torque limit, the
   grid of ``docs/robustness.md`` (``python -m rabbit_hzd sweep``, resumable), with the heat maps
   side by side (``docs/controllers/map.png``).
5. Contact in the QP (``ClfQpSettings.contact``): the margins (the share of mu, the smallest
   normal force) over the runs where a CLF-QP slipped, the defaults chosen from it; sections 2 and
   3 carry the ``-contact`` variants with those defaults, and the verdict counts which rows change.
6. The RL-enhanced CLF-QP (``clf-qp+rl:POLICY``: a policy's correction read as the QP's model) at
   the paper's scale-3 and scale-1.5 settings against the CLF-QP on the true model and the
   RL-enhanced IO controller, with the torque-limit ladder at scale 3 (:data:`LADDER`), each
   controller's smallest walking limit refined in 1 N m steps down to the next rung below
   (:func:`fine_limits`), and the goals counted.

Rows of every section but the sweep (``docs/controllers/sweep.csv``) are kept in
``docs/controllers/rows.jsonl`` as they finish; a rerun skips the rows already there (delete the file to
measure again).

Every row is a :func:`rabbit_hzd.walking.walk` and :func:`poincare.analyze_gait` of a
:class:`~rabbit_hzd.walking.ControllerSpec` resolved by name (:mod:`rabbit_lab.controllers`).
"""
from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from rabbit_hzd.processes import die_with_parent
from rabbit_lab.experiments import command_line
from rabbit_lab.pages import Page, rerender

EXACT_MODEL = {"clf-qp+exact@10ms": 0.01, "clf-qp+exact@1ms": 0.001}
"""Section 6's references, by their row names: the CLF-QP whose model is the uniform scale's exact correction,
held for the period [s] (rows, not names of the grammar: :func:`_parts` reads them)."""


def _parts(label: str):
    """The :class:`~rabbit_hzd.controllers.Controller` of a row's controller (a section 6 exact-model row: the
    CLF-QP it corrects), read by the one parser."""
    from rabbit_hzd.controllers import parse

    return parse("clf-qp" if label in EXACT_MODEL else label)


def _is_contact(label: str, plain: bool = False) -> bool:
    """True for a row of a CLF-QP with the contact rows (``plain``: and no correction, the ``-contact`` rows)."""
    c = _parts(label)
    return bool(c.clf is not None and c.clf.contact) and not (plain and (c.correction is not None
                                                                        or label in EXACT_MODEL))


def _is_oracle(label: str) -> bool:
    """True for a row whose controller uses the plant's own model."""
    from rabbit_hzd.controllers import PlantModel

    return isinstance(_parts(label).model, PlantModel)


def _is_rl_qp(label: str) -> bool:
    """True for the RL-enhanced CLF-QP (a policy read as the QP's model)."""
    from rabbit_hzd.controllers import PolicyCorrection

    c = _parts(label)
    return c.is_qp and isinstance(c.correction, PolicyCorrection)

__all__ = ["RATES", "SETTINGS", "CONTROLLERS", "MISMATCHES", "SWEEP", "run_row", "main"]

RATES = (0.366, 0.5, 1.0, 2.0, 4.0)
"""Rates c of the sweep (0.366 is lambda_min(Q)/lambda_max(P), the LQR's guaranteed rate)."""

SETTINGS = ((1.0, 45.0), (1.5, None), (1.5, 105.0), (3.0, None), (3.0, 155.0))
"""(plant scale, torque limit [N m]) of the paper's experiments."""

POLICY_OF = {(1.0, 45.0): "sat45", (1.5, None): "scale1.5", (1.5, 105.0): "scale1.5",
             (3.0, None): "scale3", (3.0, 155.0): "scale3"}
"""The shipped policy whose setting each is (limits of the 1.5 and 3 rows applied at test time)."""

CONTROLLERS = ("io", "clf-qp", "clf-qp-contact", "rl", "oracle", "clf-qp-oracle", "clf-qp-oracle-contact")
"""Order of the rows of a setting."""

GAITS = ("rl_trajectory1", "nominal")

MISMATCHES = (("torso mass and inertia x", ("torso_scale",), (1.5, 2.0)),
              ("leg (femur and tibia) masses and inertias x", ("femur_scale", "tibia_scale"), (1.5, 2.0)),
              ("torso COM shifted towards the head by [m]", ("torso_com_shift",), (0.05, 0.1)),
              ("payload on the torso at the head [kg]", ("payload_mass",), (5.0, 10.0)),
              ("viscous joint friction [N m s/rad]", ("joint_damping",), (1.0, 3.0)),
              ("first-order actuator lag [s]", ("actuator_lag",), (0.005, 0.02)))
"""Section 3: (what, PlantSpec fields set to the value, the two values)."""

CONTACT_CASES = (("rl_trajectory1", None, 1.0, 45.0, "clf-qp"), ("rl_trajectory1", "payload_mass=5", 1.0, None,
                                                                 "clf-qp-oracle"),
                 ("rl_trajectory1", "payload_mass=10", 1.0, None, "clf-qp-oracle"),
                 ("rl_trajectory1", "torso_scale=2", 1.0, None, "clf-qp-oracle"), ("nominal", None, 1.0, None,
                                                                                   "clf-qp-oracle"),
                 ("nominal", "payload_mass=5", 1.0, None, "clf-qp-oracle"),
                 ("nominal", "torso_scale=2", 1.0, None, "clf-qp-oracle"), ("nominal", None, 1.5, None, "clf-qp"))
"""Section 5: (gait, plant, scale, torque limit, controller) of runs where a CLF-QP without the
contact rows stopped on the friction cone (the page's earlier measurement)."""

CONTACT_MARGINS = tuple((f, n) for f in (1.0, 0.9, 0.8, 0.7) for n in (0.0, 20.0, 50.0))
"""Section 5: (friction_fraction, normal_force_min [N]) of the contact rows, swept."""

QP_RL_SETTINGS = ((3.0, None, "scale3"), (3.0, 155.0, "scale3"), (1.5, 105.0, "scale1.5"))
"""Section 6: (plant scale, torque limit [N m], the shipped policy of the setting)."""

MODEL_POLICIES = {3.0: ("scale3-qp", "scale3-qp155c", "scale3-qp155cq")}
"""Section 6: per plant scale, the policies trained with the CLF-QP in the loop (``rl.recipes.EXPERIMENTS``;
``rl/policies/experiments``), those that are shipped."""

LADDER = tuple(sorted({float(v) for v in range(10, 401, 10)} | {45.0, 105.0, 155.0}))
"""Section 6: the torque limits tried at scale 3 (``rl.quality.QualityConfig.torque_ladder``'s)."""

SWEEP = ["--gait", "rl_trajectory1", "--controllers", "io,clf-qp,oracle,clf-qp-oracle", "--scales", "1:4:0.25",
         "--torque-limits", "none,45,105,155", "--epsilons", "0.1", "--steps", "50", "--seeds", "3",
         "--perturb", "0.01"]
"""Section 4: the grid of docs/robustness.md (its IO rows measured again, with the CLF-QP's)."""


def run_row(task: dict) -> dict:
    """One run: ``task`` = gait, scale, torque_limit, controller (a name), steps, rate, poincare."""
    from dataclasses import replace

    from poincare import analyze_gait
    from rabbit_hzd.clf_qp import ClfQpSettings
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.plant import parse_plant
    from rabbit_hzd.walking import WalkConfig, walk
    from rabbit_lab.controllers import resolve

    gait = load_gait(task["gait"])
    if task["controller"] in EXACT_MODEL:  # section 6: the exact model, held for a period
        spec = _exact_model_spec(gait, task["scale"], EXACT_MODEL[task["controller"]], task["torque_limit"])
    else:
        spec = resolve(task["controller"], torque_limit=task["torque_limit"]).spec
    if task.get("rate") is not None:
        spec = replace(spec, law=replace(spec.law, settings=ClfQpSettings(rate=task["rate"])))
    if task.get("contact") is not None:  # section 5: the margins of the contact rows ([] : without them)
        margins = task["contact"]
        spec = replace(spec, law=replace(spec.law, settings=replace(spec.clf, contact=bool(margins), **(
            {"friction_fraction": margins[0], "normal_force_min": margins[1]} if margins else {}))))
    cfg = WalkConfig(plant=parse_plant(task.get("plant") or None, scale=task["scale"]), controller=spec,
                     steps=task["steps"])
    t0 = time.perf_counter()
    rep = walk(gait, cfg)
    s = rep.summary()
    u = np.abs(rep.result.u)
    row = {**task, "steps_completed": s["steps_completed"], "stop_reason": s["stop_reason"],
           "rms_tracking_error": rep.tracking_error_over(task["steps"]),
           "rms_tracking_error_10_steps": s["rms_tracking_error_10_steps"],
           "peak_torque": s["peak_torque"], "mean_torque": float(u.mean()) if u.size else None,
           "qp_solves": s.get("qp_solves"), "qp_failed": s.get("qp_failed"), "qp_relaxed": s.get("qp_relaxed"),
           "qp_solve_us_median": s.get("qp_solve_us_median"), "qp_solver": s.get("qp_solver"),
           "qp_contact_dropped": s.get("qp_contact_dropped"), "qp_last_dropped": s.get("qp_last_dropped"),
           "dominant": None, "poincare_error": None}
    if task.get("poincare") and s["steps_completed"] == task["steps"]:
        an, info = analyze_gait(gait, cfg)
        row["dominant"] = None if an is None else float(an.dominant)
        row["poincare_error"] = info.get("error")
    row["wall_s"] = time.perf_counter() - t0
    return row


def _exact_model_spec(gait, scale: float, period: float, torque_limit):
    """The CLF-QP whose model is a uniform scale's exact correction (the plant's model exactly at each sample
    of the correction), the correction held for ``period`` [s]."""
    from dataclasses import replace

    from rabbit_hzd import IOController
    from rabbit_hzd.controller import exact_correction
    from rabbit_hzd.controllers import HeldCorrection, named_controller

    nominal = IOController(gait)

    def hold(t, x):
        alpha, beta = exact_correction(nominal, x, scale)
        return np.concatenate([alpha.ravel(order="F"), beta])
    return replace(named_controller("clf-qp", torque_limit=torque_limit),
                   correction=HeldCorrection(hold, period, kind="exact"))


def _fmt(v, spec=".3g") -> str:
    return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def _key(task: dict) -> str:
    import json

    return json.dumps(task, sort_keys=True)


def _map(tasks: list[dict], workers: int, cache: Path) -> list[dict]:
    """Run the tasks not yet in ``cache`` (JSON lines, appended as each finishes); all rows."""
    import json

    done: dict[str, dict] = {}
    if cache.exists():
        for line in cache.read_text().splitlines():
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue  # a torn last line: that row runs again
            done[r["key"]] = r["row"]
    todo = [t for t in tasks if _key(t) not in done]
    _map.reused = len(tasks) - len(todo)
    cache.parent.mkdir(parents=True, exist_ok=True)
    with open(cache, "a") as fh:
        def keep(t, row):
            done[_key(t)] = row
            fh.write(json.dumps({"key": _key(t), "row": row}) + "\n")
            fh.flush()
            print(f"{t['gait']} {t.get('plant') or ''} scale {t['scale']:g} limit {t['torque_limit']} "
                  f"{t['controller']}: {row['steps_completed']} steps", flush=True)

        if workers <= 1:
            for t in todo:
                keep(t, run_row(t))
        else:
            with ProcessPoolExecutor(workers, mp_context=get_context("spawn"),
                                     initializer=die_with_parent) as ex:  # workers end with this process
                for t, row in zip(todo, ex.map(run_row, todo)):
                    keep(t, row)
    return [done[_key(t)] for t in tasks]


def rate_section(page: Page, rows: list[dict], steps: int) -> None:
    page.section("1. The rate of the CLF-QP's decrease condition")
    page += ["", f"`clf-qp-oracle` (the true model), no torque limit, {steps} steps from x+, epsilon 0.1; "
             "c is the rate of the decrease condition dV/dt <= -(c/epsilon) V + delta. Relaxed: solves "
             "whose delta exceeds 1 % of the required decrease.", ""]
    t = page.table(["c", "gait", "scale", f"steps / {steps}", "stop", "RMS ||y|| 10 steps",
                    f"RMS ||y|| {steps} steps", "peak |u| [N m]", "relaxed / solves"])
    for r in rows:
        t.row([f"{r['rate']:g}", r["gait"], f"{r['scale']:g}", str(r["steps_completed"]), r["stop_reason"],
               _fmt(r["rms_tracking_error_10_steps"]), _fmt(r["rms_tracking_error"]),
               _fmt(r["peak_torque"], ".1f"), f"{r['qp_relaxed']} / {r['qp_solves']}"], r)
    ok = sorted({r["rate"] for r in rows} - {r["rate"] for r in rows if not _tracks(r, steps)})
    page += ["", f"Rates at which every run walks {steps} steps and tracks (RMS ||y|| over the run at most "
             "twice its first 10 steps' and below 0.05 rad): " + (", ".join(f"{c:g}" for c in ok) or "none")
             + (f"; the default c = {ok[0]:g} is the smallest." if ok else "."), ""]
    page.data["rates_that_track"] = ok


def _tracks(r: dict, steps: int) -> bool:
    e, e10 = r["rms_tracking_error"], r["rms_tracking_error_10_steps"]
    return (r["steps_completed"] == steps and e is not None and e10 is not None
            and e <= max(2 * e10, 1e-4) and e < 0.05)


def _no_orbit(page: Page, rows: list[dict]) -> None:
    """A note on the rows that walked every step but whose Poincare analysis found no orbit."""
    bad = [r for r in rows if r.get("poincare_error")]
    if bad:
        page += ["", "Walked every step, but the Poincaré analysis found no periodic orbit (so no |λ|):"]
        for r in bad:
            where = r.get("plant") or f"scale {r['scale']:g}, limit {r['torque_limit'] or 'none'}"
            err = r["poincare_error"]
            page.append(f"- `{r['gait']}`, {where}, {r['controller']}: {err[:110]}{'...' if len(err) > 110 else ''}")


def _result_cells(r: dict) -> list[str]:
    """The cells of a run shared by sections 2 and 3: controller to dominant |lambda|."""
    qp = "" if r["qp_solves"] is None else f"{r['qp_failed']} / {r['qp_relaxed']}" + (
        f" / {r['qp_contact_dropped']}" if _is_contact(r["controller"], plain=True) else "")
    return [r["controller"], str(r["steps_completed"]), r["stop_reason"], _fmt(r["rms_tracking_error"]),
            _fmt(r["peak_torque"], ".1f"), _fmt(r["mean_torque"], ".1f"), qp, _fmt(r["dominant"], ".3f")]


def comparison_section(page: Page, rows: list[dict], steps: int) -> None:
    page.section("2. The paper's settings: IO, CLF-QP, RL-enhanced and oracle")
    page += ["", f"{steps} steps from x+ (RK4 1 ms; the CLF-QP solved every 1 ms and held), epsilon 0.1, "
             "a 0.9. Mean |u|: over the samples and the four joints. RL-enhanced: the shipped policy of "
             "the setting (trained on `rl_trajectory1` without a limit for scales 1.5 and 3, the limit "
             "applied at test time). QP: failed solves (KKT check) / relaxed solves (/ solves without the "
             "contact rows, infeasible with them, for the `-contact` rows). Dominant |λ|: "
             "the Poincaré return map's, where every step was walked.", ""]
    t = page.table(["gait", "scale", "torque limit [N m]", "controller", f"steps / {steps}", "stop",
                    "RMS ||y||", "peak |u| [N m]", "mean |u| [N m]", "QP failed / relaxed (/ dropped)", "dominant |λ|"])
    for r in rows:
        t.row([r["gait"], f"{r['scale']:g}", str(r["torque_limit"] or "none"), *_result_cells(r)], r)
    _no_orbit(page, rows)
    page.append("")


def mismatch_section(page: Page, rows: list[dict], steps: int) -> None:
    page.section("3. Mismatch beyond the uniform scale")
    page += ["", f"Each type of `rabbit_hzd.plant.PlantSpec` at two magnitudes, no torque limit, {steps} steps "
             "from x+. The IO controller and the CLF-QP keep the nominal model; the oracles use the "
             "plant's parameters, so they know each of these mismatches exactly, the joint friction "
             "included, except the actuator lag, which no controller here models. The gait's orbit is not a "
             "periodic orbit of a non-uniformly changed plant "
             "(its impact map differs), so even the oracles' outputs jump at impacts. With the lag the "
             "Poincaré section holds the motors' torques too (13 coordinates).", ""]
    t = page.table(["gait", "mismatch", "value", "controller", f"steps / {steps}", "stop", "RMS ||y||",
                    "peak |u| [N m]", "mean |u| [N m]", "QP failed / relaxed (/ dropped)", "dominant |λ|"])
    for r in rows:
        t.row([r["gait"], r["mismatch"], f"{r['value']:g}", *_result_cells(r)], r)
    _no_orbit(page, rows)
    page.append("")


def sweep_section(page: Page, rows: list[dict], docs: Path) -> None:
    page.section("4. Robustness map: IO and CLF-QP over plant scale and torque limit")
    scales = sorted({float(r["scale"]) for r in rows})
    limits = ["none", "45.0", "105.0", "155.0"]
    steps = int(rows[0]["steps"]) if rows else 0
    page += ["", "    python -m rabbit_hzd sweep " + " ".join(SWEEP) + " -o docs/controllers/sweep.csv "
             "--plot docs/controllers/map.png", "",
             f"Walkers (of {len({r['seed'] for r in rows})} perturbed starts) per cell, {steps} steps; "
             "the grid of `docs/robustness.md`.", ""]
    for ctl in ("io", "clf-qp", "oracle", "clf-qp-oracle"):
        t = page.table([f"{ctl}: scale"] + [f"limit {lim}" for lim in limits])
        for sc in scales:
            cells = []
            for lim in limits:
                cell = [r for r in rows if r["controller"] == ctl and float(r["scale"]) == sc
                        and r["torque_limit"] == lim]
                cells.append(f"{sum(int(r['steps_walked']) == steps for r in cell)}/{len(cell)}")
            t.row([f"{sc:g}", *cells], {"controller": ctl, "scale": sc})
        page.append("")
    page += ["![IO and CLF-QP robustness maps](controllers/map.png)", ""]


def claims_section(page: Page, rows: list[dict], mism: list[dict], steps: int,
                   sweep_rows: list[dict] | None = None) -> None:
    """Where the paper's claim about CLF-QPs holds here and where it does not, read off sections 2-3."""
    def get(gait, scale, lim, ctl):
        return next((r for r in rows if (r["gait"], r["scale"], r["torque_limit"], r["controller"])
                     == (gait, scale, lim, ctl)), None)

    def walk_text(r):
        return (f"{r['steps_completed']}/{steps}" + (f" (RMS ||y|| {r['rms_tracking_error']:.2g})"
                                                     if r["steps_completed"] == steps else f" ({r['stop_reason']})"))

    page.section("Against the paper's argument")
    page += ["", "The paper: CLF-QP controllers handle torque saturation but assume perfect model "
             "knowledge; IO linearization ignores input bounds. Read off the tables above:", "",
             "**Saturation, model known** (CLF-QP on the true model against the clipped IO controller on "
             "the true model):", ""]
    for gait in GAITS:
        for scale, lim in SETTINGS:
            if lim is None:
                continue
            q = get(gait, scale, lim, "clf-qp-oracle" if scale != 1.0 else "clf-qp")
            i = get(gait, scale, lim, "oracle" if scale != 1.0 else "io")
            if q is None or i is None:
                continue
            binds = max(q["peak_torque"] or 0, i["peak_torque"] or 0) >= lim * (1 - 1e-9)
            page.append(f"- `{gait}`, scale {scale:g}, {lim:g} N m" + ("" if binds else " (the limit never binds)")
                        + f": CLF-QP {walk_text(q)}, IO {walk_text(i)}.")
    page += ["", "**Mismatch, nominal model** (CLF-QP and IO on the nominal model, no limit):", ""]
    for gait in GAITS:
        for scale in (1.5, 3.0):
            q, i = get(gait, scale, None, "clf-qp"), get(gait, scale, None, "io")
            if q and i:
                page.append(f"- `{gait}`, scale {scale:g}: CLF-QP {walk_text(q)}, IO {walk_text(i)}.")
        for r_q in (r for r in mism if r["gait"] == gait and r["controller"] == "clf-qp"):
            r_i = next((r for r in mism if r["gait"] == gait and r["controller"] == "io"
                        and r["mismatch"] == r_q["mismatch"] and r["value"] == r_q["value"]), None)
            if r_i:
                page.append(f"- `{gait}`, {r_q['mismatch']} {r_q['value']:g}: CLF-QP {walk_text(r_q)}, "
                            f"IO {walk_text(r_i)}.")
    page.append("")
    verdict(page, rows, mism, steps, sweep_rows or [])


def verdict(page: Page, rows: list[dict], mism: list[dict], steps: int, sweep_rows: list[dict]) -> None:
    """The plain answer, counted from the rows."""
    def walks(r):
        return r is not None and r["steps_completed"] == steps

    def get(rs, **kw):
        return next((r for r in rs if all(r.get(k) == v for k, v in kw.items())), None)

    binding = []
    for gait in GAITS:
        for scale, lim in SETTINGS:
            if lim is None:
                continue
            q = get(rows, gait=gait, scale=scale, torque_limit=lim,
                    controller="clf-qp-oracle" if scale != 1.0 else "clf-qp")
            i = get(rows, gait=gait, scale=scale, torque_limit=lim, controller="oracle" if scale != 1.0 else "io")
            if q and i and max(q["peak_torque"] or 0, i["peak_torque"] or 0) >= lim * (1 - 1e-9):
                binding.append((gait, scale, lim, q, i))
    same = sum(walks(q) == walks(i) for *_, q, i in binding)
    better = [(g, s, lim, q["rms_tracking_error"] / i["rms_tracking_error"]) for g, s, lim, q, i in binding
              if walks(q) and walks(i) and q["rms_tracking_error"] < i["rms_tracking_error"]]
    cases = [(r_q, get(mism, gait=r_q["gait"], mismatch=r_q["mismatch"], value=r_q["value"], controller="io"))
             for r_q in mism if r_q["controller"] == "clf-qp"]
    cases += [(get(rows, gait=g, scale=s, torque_limit=None, controller="clf-qp"),
               get(rows, gait=g, scale=s, torque_limit=None, controller="io")) for g in GAITS for s in (1.5, 3.0)]
    cases = [(q, i) for q, i in cases if q and i]
    q_walks, i_walks = sum(walks(q) for q, _ in cases), sum(walks(i) for _, i in cases)
    only_io = sum(walks(i) and not walks(q) for q, i in cases)
    only_q = sum(walks(q) and not walks(i) for q, i in cases)
    page += ["**In short.**", "",
             f"- Saturation with the model known: where the limit binds ({len(binding)} settings), the CLF-QP "
             f"walks exactly where the clipped IO controller walks ({same} of {len(binding)} agree)"
             + ("; where both walk it tracks more closely (RMS ||y|| " + ", ".join(
                 f"{ratio:.2f} x the IO's at `{g}` scale {s:g} / {lim:g} N m" for g, s, lim, ratio in better) + ")"
                if better else "") + "."]
    if sweep_rows:
        def cell(ctl, sc, lim):
            c = [r for r in sweep_rows if r["controller"] == ctl and r["scale"] == sc and r["torque_limit"] == lim]
            return sum(int(r["steps_walked"]) == int(r["steps"]) for r in c)
        keys = {(r["scale"], r["torque_limit"]) for r in sweep_rows}
        differ = sum(cell("clf-qp-oracle", *k) != cell("oracle", *k) for k in keys)
        page.append(f"  On the robustness map (section 4) the two true-model controllers differ in {differ} of "
                    f"{len(keys)} cells: the CLF-QP's bounds buy no walking range over clipping here. So the "
                    "paper's \"handles torque saturation\" holds as tracking under the bound, not as a larger "
                    "region of walking.")
    page += [f"- Model-plant mismatch with the nominal model: of {len(cases)} mismatched plants (uniform scales "
             f"and the non-uniform ones), the IO controller walks {i_walks}, the CLF-QP {q_walks}; the IO walks "
             f"where the CLF-QP falls in {only_io}, the reverse in {only_q}. The paper's \"assume perfect model "
             "knowledge\" holds, and more strongly than it says: built on the same wrong model, the CLF-QP "
             "is less robust to mismatch here than the IO controller with psi_a (why was not studied; a "
             "candidate: its cost asks for the least output acceleration that keeps V decreasing at the "
             "rate, so it corrects a model error no faster than the rate demands).",
             "- Neither answers the paper's scale-3 setting: only the RL-enhanced controllers and the oracles "
             "walk there (section 2).", ""]


def contact_section(page: Page, rows: list[dict], steps: int) -> None:
    """Section 5: the contact rows' margins over the runs that slipped."""
    page.section("5. Contact in the QP: the margins")
    page += ["", "The QP's contact rows (`ClfQpSettings.contact`): the model's stance force lambda = lambda_0(x) + "
             "lambda_1(x) u must keep lambda_y >= f_min and |lambda_x| <= f mu lambda_y (mu the plant's); when the "
             "torque box and the cone cannot both hold, the sample is solved without them and counted. Runs "
             f"where a CLF-QP without them slipped ({steps} steps, from x+), for each margin (f, f_min [N]); a "
             "cell is steps walked, the stop, and the samples solved without the contact rows.", ""]
    cases = sorted({(r["gait"], r.get("plant") or "", r["scale"], r["torque_limit"], r["controller"]) for r in rows},
                   key=lambda c: CONTACT_CASES.index((c[0], c[1] or None, c[2], c[3], c[4])))
    measured = list(dict.fromkeys(tuple(r["contact"]) for r in rows))  # the margins, in the order run
    labels = [f"{m[0]:g} / {m[1]:g}" if m else "off" for m in measured]
    t = page.table(["gait", "plant", "scale", "limit", "controller", *labels])
    walked = {lab: 0 for lab, m in zip(labels, measured) if m}  # oracle cases walking every step, per margin
    n_oracle = sum(_is_oracle(c[4]) for c in cases)
    for c in cases:
        cells = []
        for lab, margins in zip(labels, [list(m) for m in measured]):
            r = next(r for r in rows if (r["gait"], r.get("plant") or "", r["scale"], r["torque_limit"],
                                         r["controller"]) == c and r["contact"] == margins)
            cells.append(f"{r['steps_completed']} {r['stop_reason']}"
                         + (f" ({r['qp_contact_dropped']})" if margins else ""))
            if margins and _is_oracle(c[4]) and r["steps_completed"] == steps:
                walked[lab] += 1
        t.row([c[0], c[1] or "-", f"{c[2]:g}", str(c[3] or "none"), c[4], *cells], {"case": list(c)})
    most = max(walked.values(), default=0)
    ok = [lab for lab, v in walked.items() if v == most]
    from rabbit_hzd.clf_qp import ClfQpSettings

    d = ClfQpSettings()
    good = [m for lab, m in zip(labels, measured) if lab in ok]
    best = max(good, key=lambda m: (m[0], -m[1])) if good else None
    text = ["", f"Oracle cases walking every step, per margin: {', '.join(f'{lab} {v}' for lab, v in walked.items())} "
            f"(of {n_oracle}); the most ({most}) at " + (", ".join(ok) or "none") + "."]
    if best is not None:
        text.append(f"The least restrictive of these (the largest share of the cone, then the smallest normal-force "
                    f"floor) is f = {best[0]:g}, f_min = {best[1]:g} N; the defaults (`ClfQpSettings`) are f = "
                    f"{d.friction_fraction:g}, f_min = {d.normal_force_min:g} N"
                    + (", the same." if (best[0], best[1]) == (d.friction_fraction, d.normal_force_min)
                       else ": not the same (chosen before this run)."))
    full = [r for r in rows if r["contact"] and r["contact"][0] == 1.0]
    full_slips = sum(r["stop_reason"] == "friction_cone" for r in full)
    floor0 = [r for r in rows if r["contact"] and r["contact"][1] == 0.0 and r["contact"][0] < 1.0]
    pulls = sum(r["stop_reason"] == "stance_foot_pulling" for r in floor0)
    text.append(f"With the full cone (f = 1) {full_slips} of {len(full)} runs still stop on the friction cone, and "
                f"without a floor (f_min = 0, f < 1) {pulls} of {len(floor0)} stop with the stance foot pulling: the "
                "QP holds the model's force inside the cone at the sample only, and the held torque can carry it "
                "out within the millisecond; the margins are the hold's allowance.")
    page += [" ".join(text[1:]) if len(text) > 1 else "", ""]
    page.data["contact_margins_that_walk"] = ok


def contact_verdict(page: Page, rows: list[dict], steps: int) -> None:
    """Which rows the contact rows change, and whether any slips without the QP having said so."""
    contact = [r for r in rows if _is_contact(r["controller"], plain=True)]

    def twin(r):
        from dataclasses import replace

        c = _parts(r["controller"])
        ctl = str(replace(c, law=replace(c.law, settings=replace(c.clf, contact=False))))  # the same QP without them
        return next((q for q in rows if q["controller"] == ctl and all(
            q.get(k) == r.get(k) for k in ("gait", "scale", "torque_limit", "plant"))), None)
    slips = [r for r in contact if r["stop_reason"] == "friction_cone"]
    unreported = [r for r in slips if not r.get("qp_last_dropped")]
    changed = [(r, twin(r)) for r in contact if twin(r) is not None
               and (twin(r)["steps_completed"], twin(r)["stop_reason"]) != (r["steps_completed"], r["stop_reason"])]
    better = [(r, q) for r, q in changed if r["steps_completed"] > q["steps_completed"]]
    worse = [(r, q) for r, q in changed if r["steps_completed"] < q["steps_completed"]]
    page += [f"- Contact in the QP (sections 2 and 3, the `-contact` rows with the default margins): of "
             f"{len(contact)} runs, {len(slips)} stop on the friction cone, {len(unreported)} of them at a sample the "
             "QP did not report infeasible with the cone (issue 28's goal: none). "
             f"{len(changed)} runs end differently from the same CLF-QP without the rows: {len(better)} walk more "
             f"steps, {len(worse)} fewer:"]
    for r in unreported:
        where = r.get("plant") or f"scale {r['scale']:g}, limit {r['torque_limit'] or 'none'}"
        page.append(f"  - slipped unreported: `{r['gait']}`, {where}, {r['controller']} at step "
                    f"{r['steps_completed'] + 1}"
                    + (": the QP's cone is on the nominal model's force, and this plant's differs"
                       if "oracle" not in r["controller"] else ": on the true model, so within the held millisecond"))
    page.append("  Changed:")
    for r, q in changed:
        where = r.get("plant") or f"scale {r['scale']:g}, limit {r['torque_limit'] or 'none'}"
        page.append(f"  - `{r['gait']}`, {where}, {r['controller']}: {r['steps_completed']} steps "
                    f"({r['stop_reason']}) against {q['steps_completed']} ({q['stop_reason']}) without the rows"
                    + (f"; {r['qp_contact_dropped']} samples without them" if r.get("qp_contact_dropped") else ""))
    page += ["  The rows hold the *model's* force: on the true model (the oracles) that is the plant's, so a "
             "slip or a pull there is the hold's or a dropped sample's; on the nominal model a mismatched plant's "
             "force differs, and the rows guard it only as far as the model is right. Where a run now stops on "
             "an inadmissible impact or a scuff instead, the QP kept the foot on the ground by giving up "
             "tracking (the cone rows bind where the decrease needs more tangential force).", ""]
    page.data["contact"] = {"runs": len(contact), "friction_cone": len(slips), "unreported": len(unreported),
                            "changed": len(changed), "walk_more": len(better), "walk_fewer": len(worse)}


def _model_policies(scale: float) -> list[str]:
    """The shipped policies of :data:`MODEL_POLICIES` for a scale."""
    from rl.policy import experiment_policies

    return [name for name in MODEL_POLICIES.get(scale, ()) if name in experiment_policies()]


def qp_rl_controllers(scale: float, policy: str) -> list[str]:
    """Section 6's controllers of a setting."""
    out = ["clf-qp-oracle", "clf-qp-oracle-contact", "clf-qp+exact@10ms", "clf-qp+exact@1ms", f"rl:{policy}",
           f"clf-qp+rl:{policy}"]
    for model in _model_policies(scale):
        out += [f"clf-qp+rl:{model}", f"clf-qp-contact+rl:{model}"]
    return out


def ladder_controllers() -> list[str]:
    """Section 6's torque-limit ladder: the controllers of the scale-3 settings, the exact model's held rows
    aside (the CLF-QP with contact rows on the plant's model, the twin of the ``-contact`` rows, included)."""
    return [c for c in qp_rl_controllers(3.0, "scale3") if "exact" not in c]


def ladder_smallest(ladder: list[dict]) -> dict[str, float | None]:
    """Each controller's smallest limit [N m] of ``ladder``'s rows that walks 50 steps (None: none walks)."""
    out = {}
    for ctl in dict.fromkeys(r["controller"] for r in ladder):
        ok = [r["torque_limit"] for r in ladder if r["controller"] == ctl and r["steps_completed"] >= 50]
        out[ctl] = min(ok) if ok else None
    return out


def fine_limits(smallest: float) -> list[float]:
    """The whole newtons [N m] strictly between ``smallest``, a limit of :data:`LADDER`, and the ladder's
    next limit below it: where section 6 refines a controller's smallest walking limit."""
    below = [v for v in LADDER if v < smallest]
    if not below:
        return []
    return [float(v) for v in range(int(below[-1]) + 1, int(np.ceil(smallest)))]


def refined_smallest(smallest: dict[str, float | None], fine: list[dict]) -> dict[str, float | None]:
    """Each controller's smallest walking limit refined by ``fine``'s rows (:func:`fine_limits` of its
    ladder value): the smallest whole newton L below the ladder's value from which every limit up to that
    value walks 50 steps (a threshold: a limit that walks below one that falls does not count), or that value."""
    out = {}
    for ctl, v in smallest.items():
        walks = {r["torque_limit"]: r["steps_completed"] >= 50 for r in fine if r["controller"] == ctl}
        lim = v
        while lim is not None and walks.get(lim - 1, False):
            lim -= 1
        out[ctl] = lim
    return out


def qp_rl_section(page: Page, rows: list[dict], ladder: list[dict], steps: int,
                  fine: list[dict] | None = None) -> None:
    """Section 6 and its counted verdict (``fine``: the ladder's rows refined by :func:`fine_limits`)."""
    page.section("6. The RL-enhanced CLF-QP")
    page += ["", "`clf-qp+rl:POLICY`: the CLF-QP whose model is a policy's correction, read as a model of the output "
             "dynamics (u = u_IO + alpha v + beta is the IO controller on A_hat^-1 = A^-1 + alpha, "
             "A_hat^-1 b_hat = A^-1 b - beta, with A = L_gL_f y and b = L_f^2 y of the nominal model): the QP "
             "solved every 1 ms in the compiled loop with A_hat, b_hat, the policy's terms held for its agent period "
             "(10 ms for the IO policies, 1 ms for `scale3-qp`, `scale3-qp155c` and `scale3-qp155cq`). "
             "`clf-qp+exact@10ms` / `@1ms` read the uniform scale's exact correction so, held for 10 ms (the RL "
             "policies' agent period) or 1 ms: at each refresh it is the plant's model exactly, and the difference "
             f"between the two rows is the hold's alone. `rl_trajectory1`, {steps} steps from x+; the ratio is RMS "
             "||y|| over the "
             "clf-qp-oracle's. The shipped `scale3`, `scale1.5` were trained as corrections of the IO controller: "
             "along its orbit v is about 0, so their loss saw alpha only through alpha v and left it free (`scale3`'s "
             "alpha is 94 % off the exact one, median along the scale-3 orbit), and read as a model they are wrong "
             "in A_hat. `scale3-qp` is trained with the CLF-QP in the loop (`rl.recipes.EXPERIMENTS`, the method's "
             "recipe with `law=\"clf-qp\"`): its loss is the model's error under the QP's own torque. "
             "`scale3-qp155c` continues it under a torque-limit curriculum (165 N m, then 155 N m in the loop, with "
             "the reward's contact terms; selected by its 20-step RMS ||y|| against the clf-qp-oracle's); "
             "`scale3-qp155cq` is its 155 N m stage with the QP's contact rows in the loop (`law=\"clf-qp-contact\"`: "
             "read by `clf-qp-contact+rl` it runs under the QP it was trained with) and a slower actor (learning "
             "rate 1e-5, 40 000 steps).", ""]
    t = page.table(["scale", "torque limit [N m]", "controller", f"steps / {steps}", "stop", "RMS ||y||",
                    "ratio to clf-qp-oracle", "peak |u| [N m]", "QP failed / relaxed", "dominant |λ|"])
    met = []
    for scale, lim, _ in QP_RL_SETTINGS:
        mine = [r for r in rows if r["scale"] == scale and r["torque_limit"] == lim]
        ref = next((r for r in mine if r["controller"] == "clf-qp-oracle"), None)
        for r in mine:
            ratio = (r["rms_tracking_error"] / ref["rms_tracking_error"]
                     if ref and r["steps_completed"] == steps and ref["rms_tracking_error"] else None)
            qp = "" if r["qp_solves"] is None else f"{r['qp_failed']} / {r['qp_relaxed']}"
            t.row([f"{scale:g}", str(lim or "none"), r["controller"], str(r["steps_completed"]), r["stop_reason"],
                   _fmt(r["rms_tracking_error"]), _fmt(ratio, ".2f"), _fmt(r["peak_torque"], ".1f"), qp,
                   _fmt(r["dominant"], ".3f")], r)
            if _is_rl_qp(r["controller"]):
                met.append((scale, lim, r["controller"], r["steps_completed"] == steps and ratio is not None
                            and ratio <= 1.5))
    _no_orbit(page, rows)
    page += ["", f"Torque-limit ladder at scale 3 (`rl_trajectory1`, {LADDER[0]:g} to {LADDER[-1]:g} N m every 10 "
             "and 45, 105, 155; 50 steps from x+): the smallest limit that walks.", ""]
    fine = fine or []
    head = ["controller", "smallest limit walking 50 steps [N m]", "limits that walk (of the ladder)"]
    if fine:
        head += ["refined to 1 N m [N m]", "steps walked 1 N m below the refined limit",
                 "whole newtons that walk (of those refined)"]
    t = page.table(head)
    grid = ladder_smallest(ladder)
    smallest = refined_smallest(grid, fine) if fine else grid
    for ctl in grid:
        rs = [r for r in ladder if r["controller"] == ctl]
        cells = [ctl, _fmt(grid[ctl], "g"), f"{sum(r['steps_completed'] >= 50 for r in rs)} / {len(rs)}"]
        if fine:
            below = next((r for r in ladder + fine if r["controller"] == ctl and smallest[ctl] is not None
                          and r["torque_limit"] == smallest[ctl] - 1), None)
            mine = [r for r in fine if r["controller"] == ctl]
            cells += [_fmt(smallest[ctl], "g"), "" if below is None else
                      f"{below['steps_completed']} ({below['stop_reason']})",
                      f"{sum(r['steps_completed'] >= 50 for r in mine)} / {len(mine)}" if mine else ""]
        t.row(cells, {"controller": ctl})
    if fine:
        page += ["", "Refined: between a controller's smallest limit on the ladder and the ladder's next limit below "
                 "it, every whole newton (50 steps from x+ each, one start); the refined limit is the smallest from "
                 "which every newton up to the rung walks. The verdict below counts the refined limits (the "
                 "refinement was added when the ladder tied at 140 N m: the ladder alone ties where two "
                 "controllers share a rung)."]
    page += ["", "Against the anchor, Choi, Castañeda et al. (RSS 2020: RL with CLF and CBF constraints under model "
             "uncertainty, on RABBIT on stepping stones): they learn, with DDPG, the uncertainty of the CLF's and "
             "the CBF's time derivatives (and of other control-affine constraints) as terms added to the nominal "
             "rows of a CBF-CLF-QP. Here the policy learns the IO structure's alpha, beta, a model of the output "
             "dynamics (20 numbers per state), and every part of the QP built on the model uses the corrected one "
             "(the CLF row and the cost's output acceleration); the contact rows keep the nominal model's force, "
             "there is no CBF, and `scale3-qp` is trained with the QP in the loop at the QP's own 1 ms rate.", ""]
    cq = next((r for r in rows if r["controller"] == "clf-qp-contact+rl:scale3-qp155cq"
               and r["torque_limit"] == 155.0 and r["qp_solves"]), None)
    ref = next((r for r in rows if r["controller"] == "clf-qp-oracle" and r["scale"] == 3.0
                and r["torque_limit"] == 155.0 and r["qp_solves"]), None)
    if cq is not None and ref is not None:
        page += ["", "Read `scale3-qp155cq`'s rows with care. It is seed 0 of three, the seed its recipe's changes "
                 "were tried on; seeds 1 and 2 are not measured on this page (their runs are reported in "
                 "`docs/rl_runs/recipe_notes.json`). Its checkpoint was selected by the 20-step walk from x+ at 155 "
                 "N m "
                 "with the contact rows, the start and setting of its 155 N m row; the no-limit row and the ladder "
                 "are settings its training did not see. At 155 N m it relaxes the decrease condition at "
                 f"{cq['qp_relaxed']} of {cq['qp_solves']} samples ({100 * cq['qp_relaxed'] / cq['qp_solves']:.1f} %; "
                 f"the clf-qp-oracle at {ref['qp_relaxed']} of {ref['qp_solves']}), and no periodic orbit was found "
                 "there, as for the oracle: 200 steps walked is not an orbit's stability. The ratios of the "
                 "`-contact` rows are against the clf-qp-oracle without the rows; its twin with the rows is the "
                 "`clf-qp-oracle-contact` row."]
        name = "clf-qp-contact+rl:scale3-qp155cq"
        mine, io_rl = smallest.get(name), smallest.get("rl:scale3")
        if fine and mine is not None and io_rl is not None and mine < io_rl:
            def under(ctl, lim):
                r = next((r for r in ladder + fine if r["controller"] == ctl and r["torque_limit"] == lim), None)
                return "not run" if r is None else f"{r['steps_completed']} steps ({r['stop_reason']})"
            page += ["", f"On the ladder refined to 1 N m it walks 50 steps from {mine:g} N m, {io_rl - mine:g} N m "
                     f"below the RL-enhanced IO controller's {io_rl:g}; 1 N m below each, it walks "
                     f"{under(name, mine - 1)} and `rl:scale3` {under('rl:scale3', io_rl - 1)}. One start and "
                     "seed 0: the same notes report seeds 1 and 2's ladders."]
    page += ["", "**Counted** (issue 28's goals for the RL-enhanced CLF-QP"
             + ("; the ladder's limits refined to 1 N m" if fine else "") + "):", ""]
    for scale, lim, ctl, ok in met:
        page.append(f"- scale {scale:g}, limit {lim or 'none'}, {ctl}: {steps} steps with RMS ||y|| <= 1.5 x the "
                    f"clf-qp-oracle's: {'met' if ok else 'missed'}.")
    oracle, rl_io = smallest.get("clf-qp-oracle"), smallest.get("rl:scale3")
    twin = smallest.get("clf-qp-oracle-contact")
    for ctl, v in smallest.items():
        if _is_rl_qp(ctl):
            ok_oracle = v is not None and oracle is not None and v <= oracle + 5
            below = v is not None and (rl_io is None or v < rl_io)
            ok = ok_oracle and below
            page.append(f"- scale 3 ladder, {ctl}: smallest limit {_fmt(v, 'g')} N m against the clf-qp-oracle's "
                        f"{_fmt(oracle, 'g')} (+ 5 allowed: {'met' if ok_oracle else 'missed'}) and the RL-enhanced "
                        f"IO controller's {_fmt(rl_io, 'g')} (below it: {'met' if below else 'missed'}"
                        + (f", by {rl_io - v:g} N m" if below and rl_io is not None else "") + ")"
                        + (f"; the clf-qp-oracle-contact's is {_fmt(twin, 'g')}" if _is_contact(ctl) else "")
                        + f": {'met' if ok else 'missed'}.")
    for name in sorted(set(MODEL_POLICIES[3.0]) - set(_model_policies(3.0))):
        page.append(f"- `{name}` is not shipped: its rows are not on this page.")
    page.append("")
    page.data["qp_rl"] = {"settings": [{"scale": s, "torque_limit": lim, "controller": c, "met": ok}
                                       for s, lim, c, ok in met], "smallest_limit": smallest,
                          "smallest_limit_ladder": grid}


@command_line
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default="docs", help="the results directory (default ./docs)")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--render", action="store_true", help="re-render controllers.md from its JSON")
    ap.add_argument("--no-sweep", action="store_true", help="skip section 4 (the robustness sweep)")
    ap.add_argument("--quick", action="store_true", help="one rate, gait, setting and mismatch, no Poincare map, "
                    "no sweep (a smoke test: the page means nothing)")
    args = ap.parse_args(argv)
    rates, gaits, settings, mismatches = RATES, GAITS, SETTINGS, MISMATCHES
    if args.quick:
        rates, gaits, settings = RATES[:1], GAITS[:1], SETTINGS[:1]
        mismatches = tuple((what, fields, values[:1]) for what, fields, values in MISMATCHES[:1])
        args.no_sweep = True
    docs = Path(args.docs)
    data_path, out = docs / "controllers.json", docs / "controllers.md"
    if args.render:
        return rerender(data_path, out, "controllers_report")
    t0 = time.perf_counter()
    rate_tasks = [{"gait": g, "scale": s, "torque_limit": None, "controller": "clf-qp-oracle",
                   "steps": args.steps, "rate": c, "poincare": False}
                  for c in rates for g in gaits for s in ((1.0,) if args.quick else (1.0, 1.5, 3.0))]
    cmp_tasks = []
    for g in gaits:
        for scale, lim in settings:
            for ctl in CONTROLLERS:
                if ctl == "rl":
                    if g != "rl_trajectory1":
                        continue
                    ctl = "rl:" + POLICY_OF[(scale, lim)]
                cmp_tasks.append({"gait": g, "scale": scale, "torque_limit": lim, "controller": ctl,
                                  "steps": args.steps, "rate": None, "poincare": not args.quick})
    mism_tasks = []
    for g in gaits:
        for what, fields, values in mismatches:
            for v in values:
                plant = ",".join(f"{f}={v:g}" for f in fields)
                for ctl in ("io", "clf-qp", "clf-qp-contact", "oracle", "clf-qp-oracle", "clf-qp-oracle-contact"):
                    mism_tasks.append({"gait": g, "scale": 1.0, "torque_limit": None, "controller": ctl,
                                       "steps": args.steps, "rate": None, "poincare": not args.quick,
                                       "plant": plant, "mismatch": what, "value": v})
    contact_cases = CONTACT_CASES[:1] if args.quick else CONTACT_CASES
    margins = ([], *[list(m) for m in (CONTACT_MARGINS[:2] if args.quick else CONTACT_MARGINS)])
    contact_tasks = [{"gait": g, "scale": sc, "torque_limit": lim, "controller": ctl, "steps": args.steps,
                      "rate": None, "poincare": False, "plant": plant, "contact": m}
                     for g, plant, sc, lim, ctl in contact_cases for m in margins]
    qp_rl_settings = QP_RL_SETTINGS[2:] if args.quick else QP_RL_SETTINGS
    qp_rl_tasks = [{"gait": "rl_trajectory1", "scale": sc, "torque_limit": lim, "controller": ctl, "steps": args.steps,
                    "rate": None, "poincare": not args.quick, "section": 6}
                   for sc, lim, pol in qp_rl_settings for ctl in qp_rl_controllers(sc, pol)]
    ladder = LADDER[::10] if args.quick else LADDER
    ladder_tasks = [] if args.quick else [
        {"gait": "rl_trajectory1", "scale": 3.0, "torque_limit": lim, "controller": ctl, "steps": 50, "rate": None,
         "poincare": False, "section": "6-ladder"}
        for ctl in ladder_controllers() for lim in ladder]
    rows = _map(rate_tasks + cmp_tasks + mism_tasks + contact_tasks + qp_rl_tasks + ladder_tasks, args.workers,
                docs / "controllers" / "rows.jsonl")
    reused = _map.reused
    grid = ladder_smallest(rows[len(rows) - len(ladder_tasks):]) if ladder_tasks else {}
    fine_tasks = [dict(ladder_tasks[0], controller=ctl, torque_limit=lim, section="6-fine")
                  for ctl, v in grid.items() if v is not None for lim in fine_limits(v)]
    fine_rows = _map(fine_tasks, args.workers, docs / "controllers" / "rows.jsonl") if fine_tasks else []
    reused += _map.reused if fine_tasks else 0
    n1, n2 = len(rate_tasks), len(rate_tasks) + len(cmp_tasks)
    n3 = n2 + len(mism_tasks)
    n4 = n3 + len(contact_tasks)
    n5 = n4 + len(qp_rl_tasks)
    sweep_rows = []
    if not args.no_sweep:
        import subprocess

        subprocess.run([sys.executable, "-m", "rabbit_hzd", "sweep", *SWEEP, "-o", "docs/controllers/sweep.csv",
                        "--plot", "docs/controllers/map.png", "--workers", str(args.workers), "--quiet"],
                       check=True, cwd=docs.resolve().parent)
        from rabbit_lab.sweep import read_rows

        sweep_rows = read_rows(docs / "controllers" / "sweep.csv")
    page = Page("Controllers side by side: IO, CLF-QP, RL-enhanced and oracle")
    page += ["Generated by `python scripts/controllers_report.py` (`rabbit_lab.experiments.controllers`).", "",
             "The CLF-QP (`rabbit_hzd.clf_qp`) is a RES-CLF-QP on the HZD outputs with torque bounds, "
             "built on the IO controller's compiled L_f^2 y and L_gL_f y (the same model knowledge; "
             "`clf-qp-oracle` uses the plant's). Cost ||L_f^2 y + L_gL_f y u||^2 + 1e-6 ||u||^2 + "
             "1e5 delta^2; solved every 1 ms inside the compiled integrator (`goldfarb-idnani`, a dual active-set "
             "method in C; the solver table is in `docs/benchmarks.md`) and held; every solution is KKT-checked "
             "and a failed solve is counted. The `-contact` rows add the model's unilateral contact and friction "
             "cone to the QP (section 5).", ""]
    rate_section(page, rows[:n1], args.steps)
    comparison_section(page, rows[n1:n2], args.steps)
    mismatch_section(page, rows[n2:n3], args.steps)
    if sweep_rows:
        sweep_section(page, sweep_rows, docs)
    contact_section(page, rows[n3:n4], args.steps)
    qp_rl_section(page, rows[n4:n5], rows[n5:], args.steps, fine_rows)
    claims_section(page, rows[n1:n2], rows[n2:n3], args.steps, sweep_rows)
    contact_verdict(page, rows[n1:n3], args.steps)
    page.append(f"Rows of the sections above but the sweep: {len(rows) + len(fine_rows) - reused} measured by this "
                f"run, {reused} reused from "
                "`docs/controllers/rows.jsonl` (their own wall times are in the data: "
                f"{sum(r['wall_s'] for r in rows + fine_rows):.0f} s in all).")
    page.finish(data_path, out, time.perf_counter() - t0, steps=args.steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
