"""A gait for the uncertain robot: writes docs/family_gait.json and renders family_gait.md.

Run: ``python scripts/family_gait_report.py [--workers 2] [--plants 100] [--steps 200] [--render]``

On ``rl_trajectory1`` the oracle (the IO controller on each plant's exact rigid-body model) falls on about a
quarter of issue 27's family, every fall a friction fall: the gait was designed with one model's friction
margin.  ``family_trajectory1`` is one gait optimized for the design model and a sample of the family's plants
(``python -m bezier_gaits optimize --plant-family``): every plant has its own collocated orbit along the same
virtual constraints, and the torque bound, the friction cones of the stance force and of the impulse, the
minimum normal force, clearance and liftoff hold on each.  This page gives

1. what the margins cost on the design model: speed, peak torque, torque cost and cost of transport beside
   ``rl_trajectory1``'s;
2. the oracle on each gait over the family's validation plants (seed 10 000, which chose the settings, section
   3) and its test plants (seed 2027, the family pages' plants), with the motor lag and without it, from the
   gait's x+, with the causes of the falls;
3. the choice: the number of plants and the held-torque margin of each candidate (optimized here with the
   shipped command's other flags) against the oracle's walks on the validation plants.

The walks are sweeps (:func:`rabbit_lab.sweep.run_sweep`), their rows in ``docs/family_gait/*.csv`` as they
complete, the candidates' gaits in ``docs/family_gait/candidates/``; a rerun resumes them (delete a file to
measure again).
"""
from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path
from typing import Any

from rabbit_lab.experiments import command_line
from rabbit_lab.pages import Page, rerender

__all__ = ["GAIT", "BASELINE", "CANDIDATES", "TEST_SEED", "main", "gait_figures", "candidate_command",
           "candidate_name", "choose"]

GAIT = "family_trajectory1"
"""The shipped family gait (``scripts/make_gait_library.py`` records its command)."""
BASELINE = "rl_trajectory1"
"""The gait every family page measured on so far (one model's friction margin)."""
TEST_SEED = 2027
"""The family pages' plants (``docs/family_quality.md``)."""
CANDIDATES = ((12, 4, None), (36, 0, 0.5), (36, 0, 0.35), (12, 4, 0.5), (12, 4, 0.35))
"""(plants first drawn, rounds of constraint generation, held-torque design friction coefficient or None for no
held-torque constraint) of section 3."""


def candidate_command(plants: int, rounds: int, held_mu: float | None) -> list[str]:
    """The shipped gait's recorded ``optimize`` arguments with ``--family-plants``, ``--family-rounds`` and
    ``--held-torque-mu`` replaced (no ``-o``, ``--name``, ``--description``, ``--quiet``)."""
    from bezier_gaits.cli import recorded_arguments
    from rabbit_hzd.gait import load_gait

    out = recorded_arguments(load_gait(GAIT).command, ("--family-plants", "--family-rounds", "--held-torque-mu"))
    held = [] if held_mu is None else ["--held-torque-mu", format(held_mu, "g")]
    return [*out, "--family-plants", str(plants), "--family-rounds", str(rounds), *held]


def candidate_name(plants: int, rounds: int, held_mu: float | None, nodes: int | None = None) -> str:
    """The file stem of a candidate's gait in ``docs/family_gait/candidates`` (``nodes``: a transcription other
    than the shipped command's, in the name so that it is never taken for the shipped one's)."""
    return f"plants{plants}_rounds{rounds}_held{_mu_text(held_mu)}" + ("" if nodes is None else f"_nodes{nodes}")


def _drop_rows(path: Path, gait: str) -> None:
    """Remove ``gait``'s rows from the sweep file ``path`` (a candidate optimized again: its old walks are another
    gait's)."""
    import csv

    if not path.exists():
        return
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return
    col = rows[0].index("gait")
    keep = [rows[0]] + [r for r in rows[1:] if r[col] != gait]
    if len(keep) != len(rows):
        with open(path, "w", newline="") as fh:
            csv.writer(fh).writerows(keep)


def _mu_text(mu: float | None) -> str:
    return "none" if mu is None else format(mu, "g")


def choose(choice: list[dict[str, Any]]) -> dict[str, Any]:
    """Section 3's rule: the candidate that walks the most validation plants with the lag, then without it, then
    the one of the fewest plants at the end."""
    return max(choice, key=lambda c: (c["lag"]["walked"], c["rigid"]["walked"], -c["final_plants"]))


def _held_start_force(gait) -> tuple[float, float]:
    """|lambda_t| / lambda_n and lambda_n [N] at x+ under the step's last torques held through the leg swap."""
    from bezier_gaits.optimizer import TORQUE_RELABEL
    from rabbit_hzd import RabbitModel

    _, lam = RabbitModel(gait.params).forward_dynamics(gait.x_plus, gait.nodes_u[-1][TORQUE_RELABEL])
    return float(abs(lam[0]) / lam[1]), float(lam[1])


def gait_figures(gait) -> dict[str, Any]:
    """A gait on its design model: speed [m/s], step length [m], step time [s], max hip height [m], peak torque
    [N m], torque cost (1/L) int |u|^2 dt [N^2 m s], mechanical cost of transport, the largest stance and impulse
    friction ratios, the held-torque start's ratio and normal force [N]."""
    from bezier_gaits.check import check_gait

    c = check_gait(gait)
    held_ratio, held_normal = _held_start_force(gait)
    from rabbit_hzd import RabbitModel

    F = RabbitModel(gait.params).impact_details(gait.nodes_x[-1]).impulse
    impulse = float(abs(F[0]) / F[1])
    return {"speed": gait.speed, "step_length": gait.step_length, "duration": gait.duration,
            "max_hip_height": gait.max_hip_height, "peak_torque": gait.peak_torque, "torque_cost": gait.torque_cost,
            "cost_of_transport": gait.cost_of_transport, "stance_friction_ratio": c.max_friction_ratio,
            "impulse_friction_ratio": impulse, "held_friction_ratio": held_ratio, "held_normal_force": held_normal,
            "check_passed": c.passed}


def _family(lag: bool) -> str:
    from rl.family_quality import UNCERTAIN_ROBOT

    return UNCERTAIN_ROBOT if lag else ",".join(p for p in UNCERTAIN_ROBOT.split(",")
                                                  if not p.startswith("actuator_lag"))


def _oracle_rows(gait: str, lag: bool, seed: int, n: int, steps: int, workers: int, out: Path) -> list[dict]:
    from rabbit_hzd.plant import parse_plant_family
    from rabbit_lab.sweep import make_grid, read_rows, run_sweep, task_key

    grid = make_grid(gait, ["oracle"], [], [None], [0.1], steps=steps,
                     family_plants=parse_plant_family(_family(lag)).sample(n, seed))
    run_sweep(grid, out, workers=workers, append=True)
    keys = {t.key() for t in grid}
    return [r for r in read_rows(out) if task_key(r) in keys]


def _count(rows: list[dict]) -> dict[str, Any]:
    walked = sum(int(r["steps_walked"]) >= int(r["steps"]) for r in rows)
    falls = collections.Counter(r["stop_reason"] for r in rows if int(r["steps_walked"]) < int(r["steps"]))
    return {"plants": len(rows), "walked": walked, "falls": dict(falls.most_common())}


def _falls_text(c: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in c["falls"].items()) or "-"


def _parse_candidates(text: str) -> tuple[tuple[int, int, float | None], ...]:
    if text.strip() == "none":
        return ()
    out = []
    for item in text.split(","):
        parts = item.split(":")
        cand: tuple[int, int, float | None] | None
        try:
            cand = ((int(parts[0]), int(parts[1]), None if parts[2] == "none" else float(parts[2]))
                    if len(parts) == 3 else None)
        except ValueError:
            cand = None
        if cand is None or cand[0] < 1 or cand[1] < 0 or (cand[2] is not None and not 0 < cand[2] < 10):
            raise ValueError(f"--candidates: {item!r} is not plants:rounds:held-torque-mu (e.g. 12:4:0.35; mu 'none' "
                             "for no held-torque cone), or 'none'")
        out.append(cand)
    return tuple(out)


@command_line
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default="docs", help="the results directory (default ./docs)")
    ap.add_argument("--plants", type=int, default=100, help="validation and test plants each (default 100)")
    ap.add_argument("--steps", type=int, default=200, help="steps an oracle walk must complete (default 200)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--candidates", default=None, metavar="N:R:MU,...",
                    help="the candidates of section 3 as plants:rounds:held-torque-mu (default "
                         + ",".join(f"{n}:{r}:{_mu_text(m)}" for n, r, m in CANDIDATES) + "; none skips it)")
    ap.add_argument("--candidate-nodes", type=int, default=None,
                    help="collocation nodes of the candidates (default the shipped command's; a smoke run's)")
    ap.add_argument("--render", action="store_true", help="re-render family_gait.md from its JSON")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    data_path, out = docs / "family_gait.json", docs / "family_gait.md"
    if args.render:
        return rerender(data_path, out, "family_gait_report")
    if args.plants < 1 or args.steps < 1 or args.workers < 1:
        raise ValueError("--plants, --steps and --workers must be at least 1")
    candidates = CANDIDATES if args.candidates is None else _parse_candidates(args.candidates)
    from rabbit_hzd.gait import load_gait
    from rl.selection import VALIDATION_SEED

    t0 = time.perf_counter()
    folder = docs / "family_gait"
    (folder / "candidates").mkdir(parents=True, exist_ok=True)
    shipped, base = load_gait(GAIT), load_gait(BASELINE)
    figures = {BASELINE: gait_figures(base), GAIT: gait_figures(shipped)}
    plants = shipped.solver["plants"]
    from bezier_gaits.optimizer import GaitSpec
    from rabbit_hzd.params import RabbitParams

    spec = GaitSpec(**{k: (tuple(v) if isinstance(v, (list, tuple)) else v) for k, v in dict(shipped.spec).items()})
    mu = shipped.params.mu

    page = Page("A gait for the uncertain robot")
    design = shipped.solver["family"]["design"]
    rounds = shipped.solver["family"].get("rounds", [])
    page += ["Generated by `python scripts/family_gait_report.py` (`rabbit_lab.experiments.family_gait`).", "",
             f"`{GAIT}` is one gait for the design model ("
             + ("nominal RABBIT" if shipped.params == RabbitParams() else "not nominal RABBIT")
             + f") and {len(plants)} plants of issue 27's "
             "family, made by the command recorded in it:", "",
             f"    {shipped.command}", "",
             f"Its plants: {design['plants']} drawn with seed {design['seed']}, then "
             + (f"{len(rounds) - 1} round(s) of constraint generation (`bezier_gaits.family`): after each solve the "
                f"oracle walked {design['pool']} pool plants drawn with seed {design['seed'] + 1} (the family's lag "
                f"included) for {design['pool_steps']} steps, and up to {design['per_round']} of those it fell on "
                "were added. Its falls on the pool after each solve: "
                + ", ".join(str(r["pool_falls"]) for r in rounds) + "." if rounds else "no constraint generation.")
             + (f" Neither seed is the validation seed {VALIDATION_SEED} nor the test seed {TEST_SEED}."
                if not {design["seed"], design["seed"] + 1} & {VALIDATION_SEED, TEST_SEED}
                else " A seed of its plants is the validation or the test seed: the measures below are not held out."),
             "",
             "Every plant has its own collocated orbit along the shared Bezier virtual constraints, under its own "
             "masses, inertias and joint damping (the motor lag is not a rigid-body property and is left out), with "
             "every constraint of the design model: torques within the bound, the stance force inside the cone "
             f"mu = {shipped.spec['mu']:g} and above {shipped.spec['min_normal_force']:g} N, the impact impulse "
             f"inside mu = {spec.impulse_cone:g}, clearance and liftoff. A plant "
             "whose mass distribution differs from the model's leaves the constraint surface at each impact (the "
             "impulse's direction depends on it): its orbit starts from the projection of its post-impact state "
             "that keeps the angular momentum about the stance foot, which the IO controller's fast output "
             "transient leaves nearly unchanged. The stance force just after the impact under the pre-impact "
             "torques held through the leg swap (a motor with a lag cannot change its torque at the impact) is "
             + (f"kept inside mu = {spec.held_torque_mu:g} on every plant at its own post-impact state. "
                if spec.held_torque_mu is not None else "not constrained. ")
             + "The cost is the mean over the model and the plants of the integrated squared torque per step length, "
             f"each plant's divided by the square of its mass ratio. The physical friction coefficient is {mu:g}.",
             "", f"IPOPT (the last solve): {shipped.solver['status']} in {shipped.solver['iterations']} iterations, "
             f"NLP construction {shipped.solver['build_seconds']:.0f} s, solve "
             f"{shipped.solver['solve_seconds']:.0f} s (`benchmarks/bench_gait_optimizer.py` times the command).", ""]
    t = page.table(["on its plants", "smallest", "largest"])
    for key, what in (("duration", "step time [s]"), ("peak_torque", "peak torque [N m]"),
                      ("stance_friction_ratio", "stance force |lambda_t| / lambda_n"),
                      ("impulse_friction_ratio", "impulse |F_t| / F_n"),
                      ("held_friction_ratio", "held-torque start |lambda_t| / lambda_n"),
                      ("impact_invariance_defect", "impact-invariance defect [rad/s or m/s]")):
        vals = [p[key] for p in plants]
        t.row([what, f"{min(vals):.3g}", f"{max(vals):.3g}"], {"figure": key, "min": min(vals), "max": max(vals)})
    page += [""]

    page.section("1. What the margins cost (on the design model)")
    t = page.table(["gait", "speed [m/s]", "step [m]", "step time [s]", "max hip [m]", "peak torque [N m]",
                    "torque cost [N^2 m s]", "cost of transport", "stance |Ft|/Fn", "impulse |Ft|/Fn",
                    "held-torque start |Ft|/Fn"])
    for name, f in figures.items():
        t.row([name, f"{f['speed']:.3f}", f"{f['step_length']:.3f}", f"{f['duration']:.3f}",
               f"{f['max_hip_height']:.3f}", f"{f['peak_torque']:.1f}", f"{f['torque_cost']:.0f}",
               f"{f['cost_of_transport']:.3f}", f"{f['stance_friction_ratio']:.3f}",
               f"{f['impulse_friction_ratio']:.3f}", f"{f['held_friction_ratio']:.3f}"], {"gait": name, **f})
    a, b = figures[BASELINE], figures[GAIT]

    def change(key: str) -> str:
        v = round(100 * (b[key] / a[key] - 1), 1)
        return f"{v + 0.0:+.1f} %"  # + 0.0: no "-0.0"

    page += ["", f"The margins cost {change('peak_torque')} peak torque, {change('torque_cost')} torque cost and "
             f"{change('cost_of_transport')} cost of transport at "
             + ("the same speed" if abs(b["speed"] - a["speed"]) < 1e-9 else f"{b['speed'] - a['speed']:+.3f} m/s")
             + f" ({b['speed']:.2f} m/s; the step is {b['step_length'] - a['step_length']:+.3f} m). "
             f"`{BASELINE}`'s held-torque start is {a['held_friction_ratio']:.2f}: "
             + ("inside the physical cone on the model, but not by design." if a['held_friction_ratio'] < mu
                else "outside the physical cone."), ""]

    page.section("2. The oracle on the family's plants")
    page += [f"The IO controller on each plant's exact rigid-body model, from the gait's x+, {args.steps} steps, "
             "no torque limit; a plant is walked when every step is. With the lag: issue 27's family "
             "(`rl.family_quality.UNCERTAIN_ROBOT`); without: the same ranges but the lag (its own plants: the "
             "seed draws one number per varied field).", ""]
    t = page.table(["gait", "plants", "with the lag: walked", "falls", "without the lag: walked", "falls"])
    walks: dict[str, Any] = {}
    for seed, label in ((VALIDATION_SEED, "validation"), (TEST_SEED, "test")):
        for name in (BASELINE, GAIT):
            cells, data = [name, f"{label} (seed {seed})"], {}
            for lag in (True, False):
                rows = _oracle_rows(name, lag, seed, args.plants, args.steps, args.workers,
                                    folder / f"oracle_{'lag' if lag else 'rigid'}.csv")
                c = _count(rows)
                data["lag" if lag else "rigid"] = c
                cells += [f"{c['walked']}/{c['plants']}", _falls_text(c)]
            walks[f"{name}@{label}"] = data
            t.row(cells, {"gait": name, "plants": label, "seed": seed, **data})
    page += [""]

    page.section("3. The choice: the plants and the held-torque margin")
    page += ["Each candidate is the shipped command with its number of first-drawn plants, its rounds of "
             "constraint generation (`bezier_gaits.family`: after each solve the oracle walks a pool of "
             "plants drawn with the next seed, and the pool plants it falls on are added) and its held-torque "
             "friction coefficient replaced ('none': no held-torque constraint; the other margins are the shipped "
             f"command's: mu = {spec.mu:g} for the stance force and {spec.impulse_cone:g} for the impulse, under the "
             f"physical {mu:g}); the oracle then walks it on the validation plants. The "
             "shipped gait is the candidate that walks the most validation plants with the lag, then without it, "
             "then the one of the fewest plants. The test plants (section 2) chose nothing.", ""]
    t = page.table(["first plants", "rounds", "held-torque mu", "plants at the end", "pool falls by round",
                    "last solve [s]", "with the lag: walked", "falls", "without: walked"])
    choice = []
    for n, rounds, held in candidates:
        path = folder / "candidates" / f"{candidate_name(n, rounds, held, args.candidate_nodes)}.json"
        if not path.exists():
            for kind in ("lag", "rigid"):  # walks of an earlier gait of this name are not this one's
                _drop_rows(folder / f"candidates_{kind}.csv", str(path))
            from bezier_gaits.cli import main as optimize_main

            words = candidate_command(n, rounds, held)
            if args.candidate_nodes is not None:
                words = [*words, "--nodes", str(args.candidate_nodes)]
            code = optimize_main([*words, "--name", path.stem, "--quiet", "-o", str(path)])
            if code != 0:
                raise ValueError(f"candidate {path.stem}: the optimizer exited {code}")
        g = load_gait(str(path))
        counts = {}
        for lag in (True, False):
            rows = _oracle_rows(str(path), lag, VALIDATION_SEED, args.plants, args.steps, args.workers,
                                folder / f"candidates_{'lag' if lag else 'rigid'}.csv")
            counts["lag" if lag else "rigid"] = _count(rows)
        fam = g.solver["family"]
        pool = [r["pool_falls"] for r in fam.get("rounds", [])]
        choice.append({"plants": n, "rounds": rounds, "held_torque_mu": held, "final_plants": fam["plants"],
                       "pool_falls": pool, "solve_seconds": g.solver["solve_seconds"], **counts})
        t.row([str(n), str(rounds), _mu_text(held), str(fam["plants"]), " ".join(map(str, pool)) or "-",
               f"{g.solver['solve_seconds']:.0f}", f"{counts['lag']['walked']}/{counts['lag']['plants']}",
               _falls_text(counts["lag"]), f"{counts['rigid']['walked']}/{counts['rigid']['plants']}"], choice[-1])
    if choice:
        pick = choose(choice)
        design = shipped.solver["family"]["design"]
        ships = (design["plants"], design["rounds"], shipped.spec["held_torque_mu"])
        page += ["", f"The rule picks {pick['plants']} first plants, {pick['rounds']} rounds, held-torque mu "
                 f"{_mu_text(pick['held_torque_mu'])}; `{GAIT}` is made with {ships[0]}, {ships[1]} and "
                 f"{_mu_text(ships[2])}"
                 + (" (the same)." if ships == (pick["plants"], pick["rounds"], pick["held_torque_mu"]) else
                    ": NOT the rule's pick.")]
    page.finish(data_path, out, time.perf_counter() - t0, plants=args.plants, steps=args.steps, gait=GAIT,
                baseline=BASELINE, figures=figures, walks=walks, choice=choice)
    return 0


if __name__ == "__main__":
    sys.exit(main())
