"""Sim-to-sim: every controller in the package's rigid engine and in MuJoCo, on the same plants
(docs/sim_to_sim.md and docs/sim_to_sim.json; the JSON is relied on outside the package).

Run: ``python scripts/sim_to_sim_report.py [--plants 40] [--steps 20] [--single-steps 50] [--workers 2]``

Settings, all on ``rl_trajectory1`` from x+:

- ``nominal``: the nominal plant, no torque limit;
- ``scale1.5@105``, ``scale3@155``: the paper's uniform scales under their torque limits;
- ``family``: ``--plants`` plants of issue 27's family (``rl.family_quality.UNCERTAIN_ROBOT``, seed 2027).

Engines: ``rigid`` (the package's hybrid model), ``mujoco`` (:class:`rabbit_hzd.mujoco_plant.MujocoContact`'s
defaults, the controller sampled every 1 ms), and on the three single plants ``mujoco+delay`` (the torque
computed from a measurement one sample, 1 ms, old) and ``mujoco+noise`` (encoder noise of 1e-3 rad on q1..q4
and IMU noise of 1e-3 rad on q5, their rates' ten times that, seeded).

Controllers: every concrete registry name (the ``-obs`` bases are a policy's: as laws they are their plain
twins), ``rl:P`` of every shipped policy (``rl/policies`` and ``rl/policies/experiments``) corrected on the
IO law, and ``clf-qp+rl:P`` / ``clf-qp-contact+rl:P`` of the policies that are the CLF-QP's model (on the
single plants only, :func:`single_plant_only`).

Per (controller, setting, engine): the plants walked (``--steps`` on the family, ``--single-steps`` on the
single plants), the stop reasons of the others, and over the walking runs the median tracking RMS (||y||,
RMS in time) and the median peak |u|.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from rabbit_lab.experiments import command_line

__all__ = ["SETTINGS", "ENGINES", "controllers", "single_plant_only", "run_task", "build_page", "main", "NOISE",
           "DELAY", "estimator_drift", "summarize", "transfers", "DRIFT_CONTACTS"]

GAIT = "rl_trajectory1"
SETTINGS = {"nominal": (1.0, None), "scale1.5@105": (1.5, 105.0), "scale3@155": (3.0, 155.0), "family": None}
"""Setting -> (uniform scale, torque limit [N m]); the family's plants are sampled."""
ENGINES = ("rigid", "mujoco", "mujoco+delay", "mujoco+noise")
DELAY = 1
"""Samples of sensing delay of ``mujoco+delay`` (1 ms)."""
NOISE = 1e-3
"""Encoder and IMU noise of ``mujoco+noise`` [rad] (a 13-bit encoder's quantum is 7.7e-4 rad)."""
FAMILY_SEED = 2027


def controllers() -> list[str]:
    """The table's controllers: the registry's concrete names (not the ``-obs`` bases) and ``rl:P`` of the
    shipped policies that correct the IO law, those trained on the table's gait :data:`GAIT` (a policy of another
    gait, ``family-robust`` on ``family_trajectory1``, corrects another orbit: it is left out, not walked off it)."""
    from rabbit_hzd.controllers import NAMES
    from rl.policy import experiment_policies, read_card, shipped_policies

    names = [n for n in NAMES if not n.endswith("-obs")]
    qp = []
    for p in shipped_policies() + experiment_policies():
        kw = read_card(p).get("env_kwargs", {})
        if kw.get("gait", GAIT) != GAIT:
            continue
        law, base = kw.get("law", "io"), kw.get("base", "io")
        if base.startswith("adaptive-clf-qp"):  # inside the CLF-QP's estimated model
            qp.append(f"{base}{'-contact' if law.endswith('-contact') else ''}+rl:{p}")
            continue
        (names if law == "io" else qp).append(f"rl:{p}" if law == "io" else f"{law}+rl:{p}")
    return names + qp


def single_plant_only(name: str) -> bool:
    """The RL-enhanced CLF-QP (a policy as the QP's model: the paper's scale-3 specialists) walks the single
    plants only: on MuJoCo its QP is solved from Python every 1 ms (about 0.7 s per step); so does a policy inside the
    CLF-QP's estimated model (``adaptive-clf-qp...+rl:P``)."""
    return "+rl:" in name and (name.startswith("clf-qp") or name.startswith("adaptive-clf-qp"))


def _sensing(engine: str):
    from rabbit_hzd.mujoco_sim import MujocoSensing

    if engine == "mujoco+delay":
        return MujocoSensing(delay=DELAY)
    if engine == "mujoco+noise":
        return MujocoSensing(encoder_noise=NOISE, imu_noise=NOISE, seed=0)
    return None


def run_task(task: tuple) -> list[dict]:
    """One controller on a list of (setting, engine, plant index, PlantSpec or None, scale, limit, steps):
    a row per walk."""
    import warnings

    from rabbit_hzd.controllers import resolve
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.plant import PlantSpec
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    name, walks = task
    g = load_gait(GAIT)
    policies: dict = {}
    rows = []
    for setting, engine, index, plant, scale, limit, steps in walks:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a policy's 'trained elsewhere' notes
            c, _ = resolve(resolve_name(name, limit), policies=policies)
        spec = plant if plant is not None else PlantSpec(scale=scale)
        kw = {} if engine == "rigid" else {"engine": "mujoco", "sensing": _sensing(engine)}
        t0 = time.perf_counter()
        loop = build_closed_loop(g, WalkConfig(plant=spec, controller=c, steps=steps, dt=spec.rk4_step(), **kw))
        r = loop.run()
        rep = loop.report(r)
        y = rep.y_norm
        rows.append({"controller": name, "setting": setting, "engine": engine, "plant": index,
                     "steps": r.steps_completed, "walked": r.steps_completed >= steps, "stop_reason": r.stop_reason,
                     "rms": float(np.sqrt(np.mean(y ** 2))) if len(y) else None,
                     "peak_torque": rep.peak_torque, "seconds": time.perf_counter() - t0})
    return rows


def resolve_name(name: str, limit: float | None) -> str:
    """``name`` with the setting's torque limit (the registry's ``@limit=`` option)."""
    return name if limit is None else f"{name}@limit={limit:g}"


def tasks(names: list[str], plants: int, steps: int, single_steps: int) -> list[tuple]:
    """A task per controller: every (setting, engine, plant) walk of it."""
    from rabbit_hzd.plant import parse_plant_family
    from rl.family_quality import UNCERTAIN_ROBOT

    family = parse_plant_family(UNCERTAIN_ROBOT).sample(plants, FAMILY_SEED) if plants else []
    out = []
    for name in names:
        walks = []
        for setting, sl in SETTINGS.items():
            if setting == "family":
                if single_plant_only(name):
                    continue
                walks += [(setting, e, i, p, None, None, steps) for e in ENGINES[:2] for i, p in enumerate(family)]
            else:
                walks += [(setting, e, 0, None, sl[0], sl[1], single_steps) for e in ENGINES]
        out.append((name, walks))
    return out


def summarize(rows: list[dict]) -> dict:
    """(controller, setting, engine) -> walked, runs, stop reasons, median RMS and peak of the walking runs."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["controller"], r["setting"], r["engine"]), []).append(r)
    out = {}
    for key, rs in groups.items():
        ok = [r for r in rs if r["walked"]]
        out[key] = {"walked": len(ok), "runs": len(rs),
                    "stops": dict(Counter(r["stop_reason"] for r in rs if not r["walked"])),
                    "rms_median": float(np.median([r["rms"] for r in ok])) if ok else None,
                    "peak_median": float(np.median([r["peak_torque"] for r in ok])) if ok else None}
    return out


def _cell(s: dict | None) -> str:
    if s is None:
        return "—"
    if s["runs"] == 1:
        head = "walks" if s["walked"] else f"falls ({next(iter(s['stops']))})"
    else:
        head = f"{s['walked']}/{s['runs']}"
    if s["rms_median"] is None:
        return head
    return f"{head}, {s['rms_median']:.3f} rad, {s['peak_median']:.0f} N m"


def transfers(summary: dict, names: list[str]) -> dict[str, dict]:
    """Per controller: the settings it walks in the rigid engine and not in MuJoCo (default contact), and the
    other way round (the family: fewer plants walked in MuJoCo than in the rigid engine)."""
    out = {}
    for n in names:
        lost, gained = [], []
        for setting in SETTINGS:
            a, b = summary.get((n, setting, "rigid")), summary.get((n, setting, "mujoco"))
            if a is None or b is None:
                continue
            if b["walked"] < a["walked"]:
                lost.append(setting)
            elif b["walked"] > a["walked"]:
                gained.append(setting)
        out[n] = {"lost": lost, "gained": gained}
    return out


def build_page(rows: list[dict], names: list[str], plants: int, steps: int, single_steps: int,
               drift: dict | None = None):
    """The page (a :class:`rabbit_lab.pages.Page`): the table per setting, the transfers, the stop reasons, why,
    and the shipped policies' goal."""
    from rabbit_lab.pages import Page

    summary = summarize(rows)
    page = Page("Sim-to-sim: the rigid engine and MuJoCo")
    page += ["", f"Every controller on `{GAIT}` from x+, in the package's rigid engine and in MuJoCo "
             "(`rabbit_hzd.mujoco_sim`, the C loop; `MujocoContact()`'s defaults: a 1 ms, damping-ratio-5 contact, "
             "0.25 ms physics step, a 5 mm spherical foot, docs/mujoco_contact.md), the controller sampled every "
             f"1 ms and its torque held for 1 ms at touchdown. The single plants walk {single_steps} steps, the "
             f"family's {plants} plants (issue 27's, seed {FAMILY_SEED}) {steps}. `mujoco+delay`: the torque from "
             f"a measurement {DELAY} ms old; `mujoco+noise`: encoder and IMU noise of {NOISE:g} rad (rates 10 "
             "times that), seeded. A cell: walks / falls (the first stop) or plants walked, then over the walking "
             "runs the median tracking RMS of ||y|| and the median peak |u|.", ""]
    for setting in SETTINGS:
        page.section(f"{setting}")
        engines = ENGINES if setting != "family" else ENGINES[:2]
        t = page.table(["controller", *engines])
        for n in names:
            cells = [_cell(summary.get((n, setting, e))) for e in engines]
            t.row([n, *cells], {"controller": n, "setting": setting,
                                **{e: summary.get((n, setting, e)) for e in engines}})
        page.append("")
    tr = transfers(summary, names)
    page.section("What transfers")
    t = page.table(["controller", "walks in rigid, not in MuJoCo", "walks in MuJoCo, not in rigid"])
    for n in names:
        t.row([n, ", ".join(tr[n]["lost"]) or "—", ", ".join(tr[n]["gained"]) or "—"], {"controller": n, **tr[n]})
    page.append("")
    page.section("Why they fall")
    stops: dict[str, Counter] = {}
    for r in rows:
        if not r["walked"]:
            stops.setdefault(r["engine"], Counter())[r["stop_reason"]] += 1
    t = page.table(["engine", "stops (all controllers and plants)"])
    for e in ENGINES:
        c = stops.get(e, Counter())
        t.row([e, ", ".join(f"{k} {v}" for k, v in c.most_common()) or "—"], {"engine": e, "stops": dict(c)})
    page.append("")
    _why(page, summary, names, drift)
    page.section("The goal: every shipped policy that walks a setting in the rigid engine walks it in MuJoCo")
    missed = [(n, setting) for n in names if "rl:" in n for setting in tr[n]["lost"]]
    if missed:
        page += ["", "Not met: " + "; ".join(f"`{n}` on {setting}" for n, setting in missed) + ". Fine-tuning these "
                 "on the MuJoCo plant needs a MuJoCo environment for training, which the package does not have yet "
                 "(the environment steps the rigid engine).", ""]
    else:
        page += ["", "Met on every setting.", ""]
    results = [{"controller": k[0], "setting": k[1], "engine": k[2], **v} for k, v in summary.items()]
    return page, results, tr


DRIFT_CONTACTS = {"rigid": None, "mujoco": {}, "mujoco, 1 mm foot": {"foot_radius": 1e-3},
                  "mujoco, 1 mm foot, 0.5 ms contact": {"foot_radius": 1e-3, "time_constant": 5e-4,
                                                        "timestep": 1.25e-4}}
"""The engines of :func:`estimator_drift`: the rigid one, MuJoCo's defaults, and two MuJoCo feet closer to a pinned
point (smaller, then also stiffer)."""


def estimator_drift(steps: int = 20) -> dict:
    """The inertial estimator on the nominal plant (every ratio 1) in :data:`DRIFT_CONTACTS`' engines over
    ``steps`` steps: the steps walked, the largest deviation of its nine ratios from 1 over the walk (the
    transients after touchdowns included) and the median deviation over its last 50 samples."""
    import warnings

    from rabbit_hzd.controllers import resolve
    from rabbit_hzd.gait import load_gait
    from rabbit_hzd.mujoco_plant import MujocoContact
    from rabbit_hzd.walking import WalkConfig, build_closed_loop

    out = {}
    g = load_gait(GAIT)
    for label, contact in DRIFT_CONTACTS.items():
        kw = {} if contact is None else {"engine": "mujoco", "contact": MujocoContact(**contact)}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loop = build_closed_loop(g, WalkConfig(controller=resolve("adaptive-io-inertial")[0], steps=steps, **kw))
        hold = loop.run_kwargs()["hold"]
        r = loop.run(steps=steps, hold=hold)
        est = np.array(hold.history_body)[:, :9]
        out[label] = {"steps": r.steps_completed, "stop_reason": r.stop_reason,
                      "max_ratio_error": float(np.max(np.abs(est - 1.0))),
                      "final_ratio_error": float(np.median(np.abs(est[-50:] - 1.0)))}
    return out


def _base(name: str) -> str:
    """The estimator a controller runs on: its own name for a registry name, a policy's card's base."""
    if "+rl:" not in name and not name.startswith("rl:"):
        return name
    from rl.policy import read_card

    return str(read_card(name.split("rl:", 1)[1]).get("env_kwargs", {}).get("base", "io"))


def _rate(s: dict | None) -> str:
    return "—" if s is None else f"{s['walked']}/{s['runs']}"


def _why(page, summary: dict, names: list[str], drift: dict | None) -> None:
    """The reasons, each with the rows of the tables that show it."""
    fam = {n: (summary.get((n, "family", "rigid")), summary.get((n, "family", "mujoco"))) for n in names}
    friction = [n for n, (a, b) in fam.items() if a and b and b["walked"] > a["walked"]
                and sum(a["stops"].get(k, 0) for k in ("friction_cone", "inadmissible_impact")) > 0]
    inertial = [n for n in names if "inertial" in _base(n) and fam.get(n, (None, None))[0] and fam[n][1]]
    damping = [n for n in names if "damping" in _base(n) and fam.get(n, (None, None))[0] and fam[n][1]]
    tr = transfers(summary, names)
    delay_peaks = []
    for n in names:
        a, b = summary.get((n, "nominal", "mujoco")), summary.get((n, "nominal", "mujoco+delay"))
        if a and b and a["peak_median"] and b["peak_median"]:
            delay_peaks.append((b["peak_median"] / a["peak_median"], n, a["peak_median"], b["peak_median"]))
    delay_peaks.sort(reverse=True)
    page.section("Why")
    lines = ["", "**Friction is a stop in one engine and a slide in the other.** The rigid engine ends a run at the "
             "first stance force outside the friction cone (`friction_cone`) or impact impulse outside it "
             "(`inadmissible_impact`): a point foot on the cone's edge has nowhere to go. MuJoCo's foot slides, and "
             "the run ends only when it has slid 20 mm (`foot_slip`). Controllers whose rigid falls are friction "
             "stops walk more of the family in MuJoCo: " + ", ".join(
                 f"`{n}` {_rate(fam[n][0])} -> {_rate(fam[n][1])}" for n in friction) + ".", ""]
    if inertial:
        lines += ["**The inertial estimator does not transfer.** Its regression is the pinned stance dynamics of a "
                  "point foot with an instantaneous impact; MuJoCo's foot rolls and sinks, and its impact lasts "
                  "milliseconds, so the nine inertial ratios are fitted to a model the data do not follow. Family "
                  "walk rates: " + ", ".join(f"`{n}` {_rate(fam[n][0])} -> {_rate(fam[n][1])}" for n in inertial)
                  + "."]
        if drift and "mujoco, 1 mm foot" in drift:
            meds = [d["final_ratio_error"] for label, d in drift.items() if label != "rigid"]
            trend = ("the median error falls as MuJoCo's foot nears a pinned point, and the largest stays far above "
                     "the rigid engine's" if meds == sorted(meds, reverse=True) else "no trend with the foot")
            lines[-1] += (f" On the nominal plant (every ratio 1), over {drift['rigid']['steps']} steps, its ratios' "
                          "median error over the "
                          "last 50 samples (and the largest over the walk) is " + "; ".join(
                              f"{label} {d['final_ratio_error']:.3f} ({d['max_ratio_error']:.3f})"
                              for label, d in drift.items()) + f": {trend}.")
        kept = [n for n in damping if not tr[n]["lost"]]
        if kept:
            lines += ["The damping estimator (a mass scale and the joint damping, fitted from the output dynamics) "
                      "loses no setting: " + ", ".join(f"`{n}` {_rate(fam[n][0])} -> {_rate(fam[n][1])}"
                                                         for n in kept) + " on the family."]
        lines += [""]
    if delay_peaks:
        top = delay_peaks[:3]
        lines += ["**A 1 ms delay makes the impact's transient a torque spike.** The torque hold covers the "
                  "touchdown's first millisecond; with the delay, the first sample after it is the touchdown "
                  "sample itself, taken inside the contact's transient, and a controller without a torque limit "
                  "answers it: nominal plant, median peak |u| without and with the delay, " + ", ".join(
                      f"`{n}` {a:.0f} -> {b:.0f} N m" for _, n, a, b in top) + ". The torque-limited settings "
                  "(1.5 at 105, 3 at 155 N m) cap it.", ""]
    page += lines


@command_line
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default="docs", help="the results directory (default ./docs)")
    ap.add_argument("--plants", type=int, default=40, help="plants of the family (default 40)")
    ap.add_argument("--steps", type=int, default=20, help="steps a family plant must walk (default 20)")
    ap.add_argument("--single-steps", dest="single_steps", type=int, default=50,
                    help="steps on the single plants (default 50)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--controllers", default=None, help="comma-separated names (default: every one of the table)")
    ap.add_argument("--drift-steps", dest="drift_steps", type=int, default=20,
                    help="steps of the inertial estimator's drift walks (default 20)")
    ap.add_argument("--render", action="store_true",
                    help="rebuild the page from docs/sim_to_sim.json's runs (no walks; the estimator's drift is kept)")
    ap.add_argument("--add-controllers", dest="add_controllers", default=None, metavar="NAMES",
                    help="walk only these controllers (comma-separated) on the saved data's plants and settings and "
                         "add their runs to docs/sim_to_sim.json (the others' runs and the drift kept)")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    if args.add_controllers is not None and (args.render or args.controllers):
        ap.error("--add-controllers adds to the saved runs: give it without --render and --controllers")
    if args.add_controllers is not None:
        return _add_controllers(ap, docs, [n for n in args.add_controllers.split(",") if n], args.workers)
    if args.render:
        from rabbit_lab.pages import read_page

        src = docs / "sim_to_sim.json"
        try:
            data = read_page(src)["data"]
        except (OSError, ValueError) as exc:
            ap.error(f"--render: {exc}")
        drift = data.get("estimator_drift")
        if not drift or set(drift) != set(DRIFT_CONTACTS):  # measured afresh when its engines changed
            drift = estimator_drift()
        names = list(dict.fromkeys(r["controller"] for r in data["runs"]))
        page, results, tr = build_page(data["runs"], names, data["plants"], data["steps"], data["single_steps"],
                                       drift)
        keep = {k: v for k, v in data.items() if k not in ("results", "transfers", "estimator_drift", "wall_s")}
        page.finish(src, docs / "sim_to_sim.md", float(data.get("wall_s", 0.0)),
                    **{**keep, "results": results, "transfers": tr, "estimator_drift": drift})
        return 0
    for flag, v, lo in (("--plants", args.plants, 0), ("--steps", args.steps, 1),
                        ("--single-steps", args.single_steps, 1), ("--workers", args.workers, 1),
                        ("--drift-steps", args.drift_steps, 1)):
        if v < lo:
            ap.error(f"{flag} must be at least {lo}, got {v}")
    t0 = time.perf_counter()
    names = args.controllers.split(",") if args.controllers else controllers()
    rows = _walk_all(tasks(names, args.plants, args.steps, args.single_steps), args.workers)
    drift = estimator_drift(args.drift_steps)
    page, results, tr = build_page(rows, names, args.plants, args.steps, args.single_steps, drift)
    docs.mkdir(parents=True, exist_ok=True)
    page.finish(docs / "sim_to_sim.json", docs / "sim_to_sim.md", time.perf_counter() - t0, gait=GAIT,
                plants=args.plants, family_seed=FAMILY_SEED, steps=args.steps, single_steps=args.single_steps,
                engines=list(ENGINES), results=results, transfers=tr, runs=rows, cpus=os.cpu_count(),
                estimator_drift=drift)
    return 0


def _walk_all(todo: list, workers: int) -> list[dict]:
    rows: list[dict] = []
    if workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        from rabbit_hzd.processes import die_with_parent

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=die_with_parent) as ex:
            for i, out in enumerate(ex.map(run_task, todo)):
                rows += out
                print(f"{i + 1}/{len(todo)} {todo[i][0]}", file=sys.stderr, flush=True)
    else:
        for i, task in enumerate(todo):
            rows += run_task(task)
            print(f"{i + 1}/{len(todo)} {task[0]}", file=sys.stderr, flush=True)
    return rows


def _add_controllers(ap, docs: Path, new: list[str], workers: int) -> int:
    """``--add-controllers``: the new controllers' runs on the saved data's plants and settings, added to its runs."""
    from rabbit_lab.pages import read_page

    src = docs / "sim_to_sim.json"
    try:
        data = read_page(src)["data"]
    except (OSError, ValueError) as exc:
        ap.error(f"--add-controllers: {exc}")
    have = list(dict.fromkeys(r["controller"] for r in data["runs"]))
    again = [n for n in new if n in have]
    if not new or again:
        ap.error(f"--add-controllers: give names the saved runs do not hold (already there: {', '.join(again)})"
                 if again else "--add-controllers: give at least one name")
    if workers < 1:
        ap.error(f"--workers must be at least 1, got {workers}")
    t0 = time.perf_counter()
    rows = list(data["runs"]) + _walk_all(tasks(new, data["plants"], data["steps"], data["single_steps"]), workers)
    names = have + new
    page, results, tr = build_page(rows, names, data["plants"], data["steps"], data["single_steps"],
                                   data["estimator_drift"])
    keep = {k: v for k, v in data.items() if k not in ("results", "transfers", "runs", "wall_s")}
    page.finish(src, docs / "sim_to_sim.md", float(data.get("wall_s", 0.0)) + time.perf_counter() - t0,
                **{**keep, "results": results, "transfers": tr, "runs": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
