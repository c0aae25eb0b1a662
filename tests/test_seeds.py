"""Multi-seed training: one run directory per seed, a summary, the same results in one process, in a pool and on
Ray (the one test that starts Ray: the [cluster] extra, part of the dev install, tested for real)."""
import json
from pathlib import Path

import pytest

from rl.seeds import SUMMARY_NAME, parse_seeds

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
BASE = ["--env", "Pendulum-v1", "--steps", "120", "--learning-starts", "60", "--batch-size", "32",
        "--eval-every", "120", "--eval-episodes", "1", "--json"]


def _train(tmp, *extra):
    r = run_cli("rl", "train", *BASE, *extra, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_parse_seeds():
    assert parse_seeds("0-3") == [0, 1, 2, 3] and parse_seeds("0,3,7") == [0, 3, 7]
    for bad in ("3-1", "a", "", "1,1", "-2"):
        with pytest.raises(ValueError, match="--seeds"):
            parse_seeds(bad)


@pytest.fixture(scope="module")
def seeds_one(tmp_path_factory):
    """Seeds 0 and 1 trained in one process: the runs the pool and Ray must give (the run directory, the summary)."""
    out = tmp_path_factory.mktemp("seeds") / "one"
    return out, _train(out.parent, "--seeds", "0-1", "--out", str(out))


def test_seeds_in_one_process_and_in_a_pool_give_the_same_runs(tmp_path, seeds_one):
    one_dir, one = seeds_one
    pool = _train(tmp_path, "--seeds", "0-1", "--out", str(tmp_path / "pool"), "--workers", "2")
    for s in (one, pool):
        assert s["seeds"] == [0, 1] and s["steps"] == [120, 120] and s["walking_evaluation"] is False
    assert one["final_mean_return"] == pool["final_mean_return"]
    assert one["final_mean_return"][0] != one["final_mean_return"][1]  # the seeds differ
    for d in (one_dir, tmp_path / "pool"):
        assert (d / SUMMARY_NAME).exists()
        assert (d / "seed1" / "checkpoint.pt").exists()
    # a finished seed directory is not trained again
    again = _train(tmp_path, "--seeds", "0-1", "--out", str(one_dir))
    assert again["final_mean_return"] == one["final_mean_return"] and again["wall_s"] == one["wall_s"]


def test_seeds_flags_are_checked(tmp_path):
    def run(*a):
        return run_cli("rl", "train", *BASE, *a, cwd=ROOT)
    r = run("--workers", "2")
    assert r.returncode == 2 and "--seeds" in r.stderr
    r = run("--seeds", "2-1", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "--seeds" in r.stderr
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("x")
    r = run("--seeds", "0", "--out", str(tmp_path / "busy"))
    assert r.returncode == 2 and "other files" in r.stderr


def test_rabbit_seeds_record_the_walking_evaluation(tmp_path):
    r = run_cli("rl", "train", "--no-recipe", "--env", "RabbitIO-v0", "--env-kwargs",
                '{"scale": 1.5, "gait": "rl_trajectory1"}', "--steps", "200",
                "--learning-starts", "100", "--batch-size", "32", "--eval-every", "200",
                "--eval-episodes", "1", "--seeds", "3", "--out", str(tmp_path / "r"), "--json", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["walking_evaluation"] is True and s["success_count"] == 0  # 200 steps: no walker yet
    state = json.loads((tmp_path / "r" / "seed3" / "seed_state.json").read_text())
    ev = state["evaluations"]
    assert len(ev) == 1 and ev[0]["step"] == 200 and ev[0]["walked"][0] < 200
    assert ev[0]["reasons"][0] != "walking"


def _strip(rows):
    from rabbit_lab.sweep import _format, task_key
    return sorted(({k: v for k, v in _format(r).items() if k != "wall_seconds"} for r in rows), key=task_key)


@pytest.mark.slow
def test_sweep_and_seeds_on_ray_are_the_runs_of_one_process(tmp_path, seeds_one):
    """A robustness sweep and multi-seed training on a local Ray instance give exactly what they give in one process
    (tests/test_sweep.py compares one process with a pool for the sweep)."""
    import ray  # a dev dependency: never skipped

    from rabbit_lab.sweep import make_grid, run_sweep

    grid = make_grid("rl_trajectory1", ["io", "rl:scale3"], [1.0, 3.0], [None], [0.1], steps=3)
    one = run_sweep(grid, tmp_path / "one.csv", workers=1)
    _, seeds_one = seeds_one
    try:
        on_ray = run_sweep(grid, tmp_path / "ray.csv", workers=2, use_ray=True)
        seeds_ray = _train(tmp_path, "--seeds", "0-1", "--out", str(tmp_path / "seeds_ray"), "--ray")
    finally:
        ray.shutdown()
    assert _strip(one) == _strip(on_ray)
    walked = {(row["controller"], row["scale"]): row["steps_walked"] for row in one if row["torque_limit"] is None}
    assert walked[("io", 3.0)] == 0 and walked[("rl:scale3", 3.0)] == 3  # the policy's rows ran too
    assert seeds_ray["seeds"] == [0, 1] and seeds_ray["final_mean_return"] == seeds_one["final_mean_return"]
    assert (tmp_path / "seeds_ray" / "seed1" / "checkpoint.pt").exists()
