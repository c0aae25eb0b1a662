"""A plant's own gait: the base gait's request optimized on the plant's rigid-body model, cached on disk.

Beside the oracle on *one* gait (whose friction margin was chosen for another model), the oracle on the gait the
plant itself would be given: :func:`plant_gait` re-optimizes the
base gait's :class:`~bezier_gaits.optimizer.GaitSpec` (its speed, margins, bounds, transcription) for the plant's
masses, inertias and damping (``PlantSpec.apply``; a motor lag is a motor's dynamics and is left out), warm-started
from the base gait.  The torque bound grows with the plant's mass (a plant s times heavier needs s times the
torque).  The family measure's ``gait-oracle`` (``rl quality P --plants N --gait-oracle``) walks it with the IO
controller on the plant's exact model.

It is the plant's own optimum, not a ceiling: that optimum rides its own cones, and a perturbed start or a lag
can push it out.  Measured on 16 validation plants of issue 27's family (``family_trajectory1``'s request,
``docs/rl_runs/family/family-robust/seed0/validation16.json``): the gait-oracle walks 13, every fall a friction
fall from the first perturbed start after x+ was walked, where the oracle on the family gait walks all 16.

The gaits are cached as files keyed by the base gait's orbit and request and the plant's body, under
``$RABBIT_HZD_CACHE/plant_gaits`` (the compile cache's directory): a family measured again optimizes nothing.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from rabbit_hzd.gait import Gait, GaitFileError, load_gait
from rabbit_hzd.plant import PlantSpec

from .optimizer import GaitSpec, optimize_gait

__all__ = ["plant_gait", "plant_gait_spec", "plant_gait_key", "PLANT_GAIT_VERSION"]

PLANT_GAIT_VERSION = 1
"""Part of the cache key: raised when the way a plant's gait is made changes."""


def plant_gait_spec(base: Gait, plant: PlantSpec) -> GaitSpec:
    """The base gait's request for ``plant``: its :class:`GaitSpec` with the torque bound times the plant's mass
    ratio when the plant is heavier.  A base without a stored request (a gait from elsewhere) is refused."""
    if not base.spec:
        raise ValueError(f"gait {base.name!r} stores no optimizer request (spec): a plant's own gait re-optimizes it")
    known = {f for f in GaitSpec.__dataclass_fields__}
    kw: dict[str, Any] = {k: (tuple(v) if isinstance(v, (list, tuple)) else v) for k, v in dict(base.spec).items()
                          if k in known}
    spec = GaitSpec(**kw)
    ratio = plant.apply(base.params).total_mass / base.params.total_mass
    if ratio > 1.0:
        from dataclasses import replace

        spec = replace(spec, torque_limit=spec.torque_limit * ratio)
    return spec


def plant_gait_key(base: Gait, plant: PlantSpec) -> str:
    """The cache key: SHA-256 of the base gait's orbit (Bezier coefficients, theta range), request and model,
    the plant's body vector and :data:`PLANT_GAIT_VERSION` (first 24 hex digits)."""
    h = hashlib.sha256()
    h.update(f"v{PLANT_GAIT_VERSION}".encode())
    h.update(np.ascontiguousarray(base.alpha, dtype=float).tobytes())
    h.update(np.array([base.theta_plus, base.theta_minus], dtype=float).tobytes())
    h.update(json.dumps(dict(base.spec), sort_keys=True).encode())
    h.update(np.ascontiguousarray(base.params.body_vector(), dtype=float).tobytes())  # the mass ratio's base
    h.update(np.ascontiguousarray(plant.apply(base.params).body_vector(), dtype=float).tobytes())
    return h.hexdigest()[:24]


def plant_gait(base: Gait, plant: PlantSpec, cache: Path | str | None = None) -> Gait:
    """``base``'s request optimized for ``plant``'s own model (see the module docstring), from the cache when
    there.

    Raises :class:`~bezier_gaits.optimizer.GaitOptimizationError` when IPOPT finds no such gait (not cached: a
    later call tries again).
    """
    if cache is None:
        from rabbit_hzd.compiled import cache_dir

        cache = cache_dir() / "plant_gaits"
    folder = Path(cache)
    key = plant_gait_key(base, plant)
    path = folder / f"{base.name}_{key}.json"
    if path.exists():
        try:
            return load_gait(str(path))
        except (GaitFileError, ValueError, OSError):
            pass  # a damaged entry is made again
    spec = plant_gait_spec(base, plant)
    params = plant.apply(base.params)
    initial = base if base.n_nodes == spec.nodes and base.mid_x is not None and base.mid_u is not None else None
    gait = optimize_gait(spec, params=params, name=f"{base.name}@plant", initial=initial,
                         description=f"{base.name}'s request optimized for the plant {plant.text() or 'nominal'} "
                                     "(its lag left out)",
                         command=f"bezier_gaits.plant_gait.plant_gait({base.name!r}, {plant.text()!r})")
    folder.mkdir(parents=True, exist_ok=True)
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    os.close(fd)
    try:
        gait.save(tmp)
        os.replace(tmp, path)  # whole or not at all, with processes (or threads) racing for the same entry
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return gait
