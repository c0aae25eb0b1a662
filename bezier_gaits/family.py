"""One gait for a family of plants, by constraint generation: sample, solve, walk a pool, add its falls.

:func:`optimize_gait` with ``plants`` holds every constraint on each given plant's own orbit; which plants to give
is this module's question.  A random sample of a many-dimensional box rarely reaches its corners (here: light
legs under a heavy payload), where the margins run out first.  :func:`optimize_family_gait` therefore

1. solves for the design model and ``plants`` plants drawn from the family with ``seed``;
2. walks the IO controller on each plant's exact model (the oracle, the family's own motor lag included) over a
   pool of ``pool`` plants drawn with ``seed + 1``, ``pool_steps`` steps from the gait's x+;
3. adds the pool plants it falls on (at most ``per_round``, the earliest falls first, their rigid bodies: a lag
   is a motor's dynamics) and solves again from the last gait, for at most ``rounds`` rounds, until the oracle
   walks the whole pool, or until it falls only on plants the NLP holds already (their lag, which the NLP leaves
   out, is what fells them: the round is recorded ``stalled``).

Every step is deterministic (the draws are seeded, the walks fixed-step), so the command that made a gait makes it
again.  The pool chooses the design; it is neither the validation nor the test plants of a measure.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

from rabbit_hzd.gait import Gait
from rabbit_hzd.params import RabbitParams
from rabbit_hzd.plant import PlantFamily, PlantSpec

from .optimizer import GaitSpec, optimize_gait

__all__ = ["FamilyDesign", "optimize_family_gait", "oracle_falls"]


@dataclass(frozen=True)
class FamilyDesign:
    """How a family gait's plants are chosen (the defaults: ``--plant-family``'s)."""

    plants: int = 12
    """Plants drawn from the family with ``seed`` for the first solve."""
    seed: int = 1
    """Seed of that draw; the pool is drawn with ``seed + 1``."""
    rounds: int = 0
    """Rounds of constraint generation after the first solve (0: the sample alone)."""
    pool: int = 100
    """Plants of the pool the oracle walks after each solve."""
    pool_steps: int = 100
    """Steps the oracle must walk on a pool plant (from the gait's x+)."""
    per_round: int = 8
    """Most pool plants added per round (the earliest falls first)."""

    def __post_init__(self) -> None:
        for name, low in (("plants", 1), ("seed", 0), ("rounds", 0), ("pool", 1), ("pool_steps", 1),
                          ("per_round", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"FamilyDesign.{name} must be an integer >= {low}, got {v!r}")
            high, why = DESIGN_BOUNDS.get(name, (None, ""))
            if high is not None and v > high:
                raise ValueError(f"FamilyDesign.{name} must be an integer <= {high}, got {v!r} ({why})")


DESIGN_BOUNDS = {
    "plants": (200, "each plant adds about 1 100 NLP variables; 48 plants took 2.4 GB while the NLP was built"),
    "per_round": (200, "the same NLP bound"),
    "rounds": (100, "each round is a solve of the growing NLP"),
    "pool": (10_000, "each pool plant is an oracle walk per round"),
    "pool_steps": (100_000, "about 14 hours of walking per pool plant"),
}
"""The largest value of each :class:`FamilyDesign` count (and why)."""


def oracle_falls(gait: Gait, specs: list[PlantSpec], steps: int) -> list[tuple[int, int, str]]:
    """(index, steps walked, stop reason) of each plant of ``specs`` on which the IO controller on the plant's
    exact rigid-body model (``oracle``) does not walk ``steps`` steps of ``gait`` from its x+ (RK4 at 1 ms, or
    at the plant's lag when shorter)."""
    from rabbit_hzd.controllers import named_controller
    from rabbit_hzd.walking import WalkConfig, walk

    oracle = named_controller("oracle")
    out = []
    for i, spec in enumerate(specs):
        r = walk(gait, WalkConfig(plant=spec, controller=oracle, steps=steps, dt=spec.rk4_step()), check=False)
        if r.result.steps_completed < steps:
            out.append((i, int(r.result.steps_completed), str(r.result.stop_reason)))
    return out


def optimize_family_gait(spec: GaitSpec, family: PlantFamily, design: FamilyDesign | None = None, *,
                         params: RabbitParams | None = None, name: str = "gait", description: str = "",
                         command: str | None = None, progress: Callable[[str], None] | None = None,
                         record: Mapping[str, Any] | None = None) -> Gait:
    """One gait for ``params`` (the design model, nominal RABBIT by default) and ``family``'s plants, chosen as
    the module docstring says.

    The gait's ``solver["family"]`` records the family, the design (:class:`FamilyDesign`), the plants given to
    the last solve and each round's falls and additions; ``record`` adds to it.  Raises
    :class:`~bezier_gaits.optimizer.GaitOptimizationError` when a solve fails, ``ValueError`` on a plant that is
    not a physical body.
    """
    design = design or FamilyDesign()
    params = params or RabbitParams()
    say = progress or (lambda line: None)
    chosen = family.sample(design.plants, design.seed)
    pool = family.sample(design.pool, design.seed + 1) if design.rounds else []
    history: list[dict[str, Any]] = []
    gait = None
    for rnd in range(design.rounds + 1):
        info = {**dict(record or {}), "family": family.text(), "design": asdict(design),
                "plants": len(chosen), "seed": design.seed, "plant_specs": [s.text() for s in chosen]}
        gait = optimize_gait(spec, params=params, name=name, description=description, command=command,
                             plants=[s.apply(params) for s in chosen], family=info, initial=gait)
        say(f"round {rnd}: {len(chosen)} plants, IPOPT {gait.solver['status']} in {gait.solver['iterations']} "
            f"iterations ({gait.solver['solve_seconds']:.0f} s)")
        if not pool:
            break
        falls = sorted(oracle_falls(gait, pool, design.pool_steps), key=lambda f: (f[1], f[0]))
        have = {s.text() for s in chosen}
        added = [pool[i] for i, _, _ in falls if pool[i].text() not in have][:design.per_round]
        if rnd == design.rounds:
            added = []
        stalled = bool(falls) and not added and rnd < design.rounds
        history.append({"round": rnd, "plants": len(chosen), "pool_falls": len(falls),
                        "falls": [{"plant": pool[i].text(), "steps": k, "stop_reason": why} for i, k, why in falls],
                        "added": [s.text() for s in added], "stalled": stalled})
        say(f"  the oracle falls on {len(falls)} of {len(pool)} pool plants; {len(added)} added"
            + (" (stalled: every fall is on a plant the NLP holds)" if stalled else ""))
        if not added:
            break
        chosen = chosen + added
    if gait is None:
        raise RuntimeError("no solve ran")  # unreachable: the loop runs at least once
    if history:  # each solve's pool walk, the last one's included
        d = gait.to_dict()
        d["solver"]["family"]["rounds"] = history
        gait = Gait.from_dict(d)
    return gait
