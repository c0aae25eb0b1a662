"""Benchmark: a closed loop for a new plant, against the first build of its structure.

Run:  python benchmarks/bench_plants.py [--plants 50] [--repeats 3]

A plant is data: every compiled function takes the plant's body vector (and the controller
model's) as a run-time input, so ``build_closed_loop`` for a plant never seen before only packs
vectors and binds buffers.  Timed in one process:

* ``first build``: the first ``build_closed_loop`` of each structure in a fresh interpreter
  (``io`` and ``oracle``, with and without an actuator lag), the disk cache of compiled
  libraries warm: the symbolic derivation and code generation that key the cache, the loading;
  with an empty cache (``--cold``) the C compilation too;
* ``new plant``: ``build_closed_loop`` for each of ``--plants`` plants drawn from the family of
  issue 30 (uniform scale 1-4, each link x 0.7-1.3, torso COM +-5 cm, payload 0-5 kg, damping
  0-2 N m s/rad, lag 0 or 5 ms), io and oracle, after the first builds; the compile cache's
  library count before and after.

With ``--baseline-tree DIR`` (a checkout of an older commit, e.g. ``git worktree add /tmp/old
7a8c0fa``, the last commit where a plant was a compile-time constant), the same child runs on
that tree with ``--baseline-plants`` new plants, in the same run: there each new plant
generates and compiles its own libraries.

Medians.  The last line is ``new_plant_ms=<median> first_build_s=<median> ratio=<first/new>
libraries_added=<n>``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine_line  # noqa: E402  (benchmarks/ is not a package)

ROOT = Path(__file__).resolve().parents[1]
FAMILY = ("scale=1:4,torso_scale=0.7:1.3,femur_scale=0.7:1.3,tibia_scale=0.7:1.3,torso_com_shift=-0.05:0.05,"
          "payload_mass=0:5,joint_damping=0:2,actuator_lag=0|0.005")

_CHILD = r"""
import json, sys, time
from rabbit_hzd.compiled import cache_dir
from rabbit_hzd.gait import load_gait
from rabbit_hzd.plant import PlantSpec
from rabbit_hzd.controllers import named_controller
from rabbit_hzd.walking import WalkConfig, build_closed_loop
plants = [PlantSpec(**d) for d in json.loads(sys.stdin.read())]
gait = load_gait("rl_trajectory1")
first = {}
for lag in (0.0, 0.005):
    for name in ("io", "oracle"):
        t0 = time.perf_counter()
        build_closed_loop(gait, WalkConfig(plant=PlantSpec(scale=2.0, actuator_lag=lag),
                                           controller=named_controller(name)))
        first[f"{name} lag {lag:g}"] = time.perf_counter() - t0
count = lambda: len(list(cache_dir().glob("*.so")))
before = count()
times = []
for spec in plants:
    for name in ("io", "oracle"):
        t0 = time.perf_counter()
        build_closed_loop(gait, WalkConfig(plant=spec, controller=named_controller(name)))
        times.append(time.perf_counter() - t0)
print(json.dumps({"first": first, "new": times, "added": count() - before}))
"""


def run_child(plants, env: dict, tree: Path = ROOT) -> dict:
    env = dict(env, PYTHONPATH=str(tree))
    p = subprocess.run([sys.executable, "-c", _CHILD], cwd=tree, env=env, capture_output=True, text=True,
                       input=json.dumps([s.to_dict() for s in plants]), timeout=3600)
    if p.returncode:
        raise SystemExit(f"child failed:\n{p.stderr}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plants", type=int, default=50, help="new plants per repeat (each with io and oracle)")
    ap.add_argument("--repeats", type=int, default=3, help="fresh interpreters")
    ap.add_argument("--cold", action="store_true", help="an empty compile cache (the first build compiles C)")
    ap.add_argument("--baseline-tree", type=Path, help="an older checkout to time on the same plants")
    ap.add_argument("--baseline-plants", type=int, default=3, help="new plants on the baseline tree")
    args = ap.parse_args(argv)
    print(machine_line(), flush=True)
    sys.path.insert(0, str(ROOT))
    from rabbit_hzd.plant import parse_plant_family

    plants = parse_plant_family(FAMILY).sample(args.plants, 12345)
    env = dict(os.environ)
    runs = []
    base = None
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            if args.cold:
                env["RABBIT_HZD_CACHE"] = str(Path(tmp) / f"cache{k}")
            t0 = time.perf_counter()
            runs.append(run_child(plants, env))
            print(f"  repeat {k + 1}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        if args.baseline_tree is not None:
            benv = dict(os.environ, RABBIT_HZD_CACHE=str(Path(tmp) / "baseline"))
            base = run_child(plants[:args.baseline_plants], benv, args.baseline_tree.resolve())
    first = {key: statistics.median(r["first"][key] for r in runs) for key in runs[0]["first"]}
    new = [t for r in runs for t in r["new"]]
    new_ms = statistics.median(new) * 1e3
    first_s = statistics.median(first.values())
    added = max(r["added"] for r in runs)
    print(f"A closed loop for a new plant (build_closed_loop, rl_trajectory1; {'empty' if args.cold else 'warm'} "
          f"disk cache; medians of {args.repeats} fresh interpreters)")
    print(f"  {'what':<44} {'median':>10}")
    for key, v in first.items():
        print(f"  {'first build, ' + key:<44} {v:>9.3f}s")
    print(f"  {f'new plant ({len(new)} loops: io and oracle)':<44} {new_ms:>8.2f}ms")
    print(f"  {'new plant, 90th percentile':<44} {statistics.quantiles(new, n=10)[-1] * 1e3:>8.2f}ms")
    print(f"  libraries added to the compile cache by the new plants: {added}")
    if base is not None:
        b_ms = statistics.median(base["new"]) * 1e3
        print(f"  baseline {args.baseline_tree}: new plant {b_ms:.0f} ms (median of {len(base['new'])} loops), "
              f"{base['added']} libraries added; ratio to this tree {b_ms / new_ms:.0f}")
    print(f"new_plant_ms={new_ms:.2f} first_build_s={first_s:.3f} ratio={first_s * 1e3 / new_ms:.0f} "
          f"libraries_added={added}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
