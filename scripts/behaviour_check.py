"""Behaviour fingerprint of a source tree: walks, an env rollout, a sweep, Poincare eigenvalues, the demo table.

Run on two trees (e.g. before and after a restructuring) and compare::

    python scripts/behaviour_check.py record --tree /path/to/old --out old.json
    python scripts/behaviour_check.py record --tree . --out new.json
    python scripts/behaviour_check.py compare old.json new.json

A change that reorders floating-point operations (e.g. parameters that were folded into the
compiled code as constants becoming run-time inputs) changes the last bits: record with
``--arrays FILE.npz`` (the walks' arrays themselves) and compare with ``--rtol 1e-9`` (``--atol`` for numbers at
round-off level); numbers
then agree to that relative tolerance (integers and strings exactly, and the steps, stop reasons
and Poincare eigenvalues as printed), and differing array digests are compared as arrays.

Everything goes through the documented command lines and the environment's public
constructor (the contracts that outlive a restructuring), in fresh interpreters with
``PYTHONPATH=TREE``, so one script fingerprints both trees.  Arrays are compared as SHA-256
digests of their bytes (bit-identical or not); wall times are dropped.
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

WALKS = [  # (label, simulate arguments)
    ("io scale3", ["--gait", "rl_trajectory1", "--scale", "3", "--controller", "io"]),
    ("oracle scale3", ["--gait", "rl_trajectory1", "--scale", "3", "--controller", "oracle"]),
    ("rl scale3", ["--scale", "3", "--controller", "rl", "--policy", "scale3"]),
    ("rl sat45", ["--torque-limit", "45", "--controller", "rl", "--policy", "sat45"]),
    ("io nominal perturbed dopri5", ["--gait", "nominal", "--scale", "1.5", "--perturb", "0.02",
                                     "--seed", "3", "--method", "dopri5", "--rtol", "1e-7"]),
]

POINCARE = [
    ("io nominal", ["--gait", "nominal"]),
    ("rl scale3", ["--controller", "rl", "--policy", "scale3", "--scale", "3"]),
]

ENV_ROLLOUT = r"""
import hashlib, json, sys
import numpy as np
from rl.policy import load_policy
pol = load_policy("scale3")
env = pol.make_env()
obs, info = env.reset(seed=7)
h = hashlib.sha256()
h.update(np.asarray(obs, np.float64).tobytes())
rewards = []
observations = [np.asarray(obs, np.float64).tolist()]
for k in range(30):
    a = pol.act(obs)
    obs, r, term, trunc, info = env.step(a)
    h.update(np.asarray(obs, np.float64).tobytes())
    h.update(np.float64(r).tobytes())
    rewards.append(float(r))
    observations.append(np.asarray(obs, np.float64).tolist())
    if term or trunc:
        obs, info = env.reset(seed=100 + k)
print(json.dumps({"digest": h.hexdigest(), "reward_sum": sum(rewards), "rewards": rewards,
                  "observations": observations}))
"""


def _run(tree: Path, args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONHASHSEED="0")
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=1800)


ARRAY_KEYS = ("t", "x", "u", "lam", "phase", "y_norm", "impact_times")


def _digest(path: Path, keys=ARRAY_KEYS) -> dict:
    import numpy as np

    out = {}
    with np.load(path, allow_pickle=False) as data:
        for k in keys:
            out[k] = hashlib.sha256(np.ascontiguousarray(data[k]).tobytes()).hexdigest()[:16]
    return out


def record(tree: Path, arrays: Path | None = None, quick: bool = False) -> dict:
    """The fingerprint of a tree (``quick``: its first walk only, a smoke test of this script)."""
    tree = tree.resolve()
    result: dict = {"tree": str(tree)}
    kept: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        walks = {}
        for k, (label, argv) in enumerate(WALKS[:1] if quick else WALKS):
            npz = tmp / f"walk{k}.npz"
            p = _run(tree, ["-m", "rabbit_hzd", "simulate", "--steps", "10", "--json", "-o", str(npz),
                            *argv], tmp)
            if p.returncode not in (0, 1):
                raise SystemExit(f"simulate {label}: exit {p.returncode}\n{p.stderr}")
            summary = json.loads(p.stdout)
            summary.pop("wall_seconds", None)
            walks[label] = {"summary": summary, "arrays": _digest(npz)}
            if arrays is not None:
                import numpy as np

                with np.load(npz, allow_pickle=False) as data:
                    kept.update({f"{label}/{k}": data[k] for k in ARRAY_KEYS})
        result["walks"] = walks
        if arrays is not None:
            import numpy as np

            np.savez_compressed(arrays, **kept)
        if quick:
            result.update(env_rollout={}, sweep=[], poincare={}, demo_table=[])
            return result
        p = _run(tree, ["-c", ENV_ROLLOUT], tmp)
        if p.returncode:
            raise SystemExit(f"env rollout: exit {p.returncode}\n{p.stderr}")
        result["env_rollout"] = json.loads(p.stdout.strip().splitlines()[-1])
        sweep_csv = tmp / "sweep.csv"
        p = _run(tree, ["-m", "rabbit_hzd", "sweep", "--gait", "rl_trajectory1", "--controllers",
                        "io,oracle,rl:scale3", "--scales", "1.5,3", "--torque-limits", "none,155",
                        "--steps", "8", "--workers", "2", "--quiet", "-o", str(sweep_csv)], tmp)
        if p.returncode:
            raise SystemExit(f"sweep: exit {p.returncode}\n{p.stderr}")
        with open(sweep_csv) as fh:
            rows = sorted((dict(r) for r in csv.DictReader(fh)),
                          key=lambda r: (r["controller"], r["scale"], r["torque_limit"]))
        for r in rows:
            r.pop("wall_seconds")
        result["sweep"] = rows
        poinc = {}
        for label, argv in POINCARE:
            p = _run(tree, ["-m", "poincare", "--json", *argv], tmp)
            if p.returncode not in (0, 1):
                raise SystemExit(f"poincare {label}: exit {p.returncode}\n{p.stderr}")
            d = json.loads(p.stdout)
            poinc[label] = {"eigenvalue_magnitudes": d.get("eigenvalue_magnitudes"),
                            "fixed_point": d.get("fixed_point"), "dominant": d.get("dominant")}
        result["poincare"] = poinc
        p = _run(tree, ["-m", "rabbit_hzd", "demo", "--no-animation", "--steps", "10", "--out",
                        str(tmp / "demo" / "walking.png")], tmp)
        if p.returncode:
            raise SystemExit(f"demo: exit {p.returncode}\n{p.stderr}")
        table = []
        for line in p.stdout.splitlines():
            if line.startswith("wrote "):
                continue
            parts = line.rsplit(None, 1)  # the last column of a row is its wall time
            is_row = len(parts) == 2 and parts[1].replace(".", "", 1).isdigit() and (
                " io " in line or " rl:" in line or " oracle " in line or " clf-qp" in line)
            table.append(parts[0] if is_row else line)
        result["demo_table"] = table
    return result


def _number(v):
    """A float of a JSON value or a CSV cell holding a non-integer number, else None."""
    if isinstance(v, bool) or isinstance(v, int):
        return None
    if isinstance(v, float):
        return v
    if isinstance(v, str):
        try:
            int(v)
            return None
        except ValueError:
            pass
        try:
            return float(v)
        except ValueError:
            return None
    return None


def _diff(a, b, path="", rtol=0.0, atol=0.0) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k == "tree":
                continue
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'new' if k in b else 'old'}")
            else:
                out += _diff(a[k], b[k], f"{path}/{k}", rtol, atol)
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _diff(x, y, f"{path}[{i}]", rtol, atol)]
    if (rtol > 0 or atol > 0) and a != b:
        fa, fb = _number(a), _number(b)
        if fa is not None and fb is not None and abs(fa - fb) <= atol + rtol * max(abs(fa), abs(fb)):
            return []
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def _array_diffs(old: Path, new: Path, digest_diffs: list[str], rtol: float) -> tuple[list[str], list[str]]:
    """Compare the kept arrays behind differing digests: (failures, agreements)."""
    import numpy as np

    bad, good = [], []
    with np.load(old) as A, np.load(new) as B:
        for d in digest_diffs:
            label, key = d.split("/")[2], d.split("/")[4].split(":")[0]
            name = f"{label}/{key}"
            a, b = A[name], B[name]
            if a.shape != b.shape:
                bad.append(f"{name}: shapes {a.shape} != {b.shape}")
                continue
            scale = np.maximum(np.abs(a), np.abs(b))
            rel = float(np.max(np.abs(a - b) / np.where(scale > 0, scale, 1.0))) if a.size else 0.0
            absd = float(np.max(np.abs(a - b))) if a.size else 0.0
            # relative to the entry, or to the array's largest entry for entries near zero
            ok = bool(np.all(np.abs(a - b) <= rtol * np.maximum(scale, np.max(scale, initial=0.0))))
            (good if ok else bad).append(f"{name}: max |diff| {absd:.3g}, max relative {rel:.3g}")
    return bad, good


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="fingerprint a tree")
    r.add_argument("--tree", default=".", help="source tree (its packages go first on PYTHONPATH)")
    r.add_argument("--out", required=True, help="JSON to write")
    c = sub.add_parser("compare", help="compare two fingerprints; exit 1 if they differ")
    c.add_argument("old")
    c.add_argument("new")
    c.add_argument("--rtol", type=float, default=0.0,
                   help="relative tolerance of numbers (default 0: bit for bit)")
    c.add_argument("--atol", type=float, default=0.0,
                   help="absolute tolerance of numbers (for values at round-off level, e.g. a 6e-8 tracking error)")
    c.add_argument("--arrays", nargs=2, metavar=("OLD.npz", "NEW.npz"),
                   help="the two records' kept arrays: differing digests are compared as arrays (with --rtol)")
    r.add_argument("--arrays", help="also keep the walks' arrays in this .npz (for compare --arrays)")
    r.add_argument("--quick", action="store_true", help="the first walk only (a smoke test of this script)")
    args = ap.parse_args(argv)
    if args.cmd == "record":
        res = record(Path(args.tree), Path(args.arrays) if args.arrays else None, quick=args.quick)
        Path(args.out).write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
        print(f"wrote {args.out}: {len(res['walks'])} walks, env rollout, {len(res['sweep'])} sweep rows, "
              f"{len(res['poincare'])} Poincare analyses, demo table of {len(res['demo_table'])} lines")
        return 0
    old, new = (json.loads(Path(p).read_text()) for p in (args.old, args.new))
    diffs = _diff(old, new, rtol=args.rtol, atol=args.atol)
    if (args.rtol > 0 or args.atol > 0) and all("observations" in r["env_rollout"] for r in (old, new)):
        # the rollout's observations and rewards were compared with the tolerance: its bit digest is moot
        diffs = [d for d in diffs if not d.startswith("/env_rollout/digest")]
    if args.arrays:
        digests = [d for d in diffs if d.startswith("/walks/") and "/arrays/" in d]
        bad, good = _array_diffs(Path(args.arrays[0]), Path(args.arrays[1]), digests, args.rtol)
        for g in good:
            print(f"within rtol {args.rtol:g}: {g}")
        diffs = [d for d in diffs if d not in digests] + bad
    for d in diffs:
        print(d)
    print(f"{'IDENTICAL' if not diffs else 'DIFFERENT'}: {len(diffs)} differences "
          f"({args.old} vs {args.new})")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
