"""The one test that starts Ray (the [cluster] extra, part of the dev install: tested for real).

A robustness sweep and multi-seed training on a local Ray instance give exactly what they give
in one process (tests/test_sweep.py and tests/test_seeds.py compare one process with a pool).
"""
import json
from pathlib import Path

import pytest

from rabbit_lab.sweep import make_grid, run_sweep, task_key

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


def _strip(rows):
    from rabbit_lab.sweep import _format
    return sorted(({k: v for k, v in _format(r).items() if k != "wall_seconds"} for r in rows), key=task_key)


@pytest.mark.slow
def test_sweep_and_seeds_on_ray_are_the_runs_of_one_process(tmp_path):
    import ray  # a dev dependency: never skipped
    grid = make_grid("rl_trajectory1", ["io", "rl:scale3"], [1.0, 3.0], [None], [0.1], steps=3)
    one = run_sweep(grid, tmp_path / "one.csv", workers=1)
    base = ["train", "--env", "Pendulum-v1", "--steps", "120", "--learning-starts", "60",
            "--batch-size", "32", "--eval-every", "120", "--eval-episodes", "1", "--json", "--seeds", "0-1"]
    r = run_cli("rl", *base, "--out", str(tmp_path / "seeds_one"), cwd=ROOT)
    assert r.returncode == 0, r.stderr
    seeds_one = json.loads(r.stdout.strip().splitlines()[-1])
    try:
        on_ray = run_sweep(grid, tmp_path / "ray.csv", workers=2, use_ray=True)
        r = run_cli("rl", *base, "--out", str(tmp_path / "seeds_ray"), "--ray", cwd=ROOT)
        assert r.returncode == 0, r.stderr
        seeds_ray = json.loads(r.stdout.strip().splitlines()[-1])
    finally:
        ray.shutdown()
    assert _strip(one) == _strip(on_ray)
    walked = {(row["controller"], row["scale"]): row["steps_walked"] for row in one if row["torque_limit"] is None}
    assert walked[("io", 3.0)] == 0 and walked[("rl:scale3", 3.0)] == 3  # the policy's rows ran too
    assert seeds_ray["seeds"] == [0, 1] and seeds_ray["final_mean_return"] == seeds_one["final_mean_return"]
    assert (tmp_path / "seeds_ray" / "seed1" / "checkpoint.pt").exists()
