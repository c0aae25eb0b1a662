"""Robustness sweeps: rows are the same on one worker, a process pool and Ray; resumes lose nothing."""
import csv
from pathlib import Path

import numpy as np
import pytest

from rabbit_hzd.controllers import Controller, HeldCorrection, IOLaw, TorqueLimit
from rabbit_hzd.gait import load_gait
from rabbit_hzd.walking import WalkConfig, walk
from rabbit_lab.sweep import (
    ROW_FIELDS,
    SweepFileError,
    SweepTask,
    make_grid,
    parse_limits,
    parse_range,
    read_rows,
    run_sweep,
    run_task,
    task_key,
)

from .conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


def _grid():
    # original IO walks at scale 1 and falls at 3 on this gait; 45 N m binds
    return make_grid("rl_trajectory1", ["io", "oracle"], [1.0, 3.0], [None, 45.0], [0.1], steps=3)


def _strip(rows):
    """Rows as written to a file, without the wall time, in key order."""
    from rabbit_lab.sweep import _format
    out = [_format(r) if not all(isinstance(v, str) for v in r.values()) else dict(r) for r in rows]
    return sorted(({k: v for k, v in r.items() if k != "wall_seconds"} for r in out), key=task_key)


def test_grid_and_parsers():
    assert parse_range("1:2:0.25") == [1.0, 1.25, 1.5, 1.75, 2.0]
    assert parse_range("1,1.5,3") == [1.0, 1.5, 3.0]
    assert parse_limits("none,45,105") == [None, 45.0, 105.0]
    for bad, call in (("1:0:0.5", parse_range), ("1:2:0", parse_range), ("x", parse_range),
                      ("none,-1", parse_limits), ("none,abc", parse_limits)):
        with pytest.raises(ValueError):
            call(bad)
    g = _grid()
    assert len(g) == 8 and len({t.key() for t in g}) == 8
    with pytest.raises(ValueError, match="--perturb"):
        make_grid("nominal", ["io"], [1.0], [None], [0.1], seeds=3)
    with pytest.raises(ValueError, match="rl:POLICY"):
        make_grid("nominal", ["rl"], [1.0], [None], [0.1])
    t = SweepTask("nominal", "io", 1.5, None, 0.1)
    assert task_key({k: str(v) if v is not None else "none" for k, v in t.__dict__.items()}) == t.key()


def test_a_row_has_the_metrics_of_walk():
    task = SweepTask("rl_trajectory1", "rl:scale1.5", 1.5, 105.0, 0.1, steps=4, perturb=0.01, seed=2)
    row = run_task(task)
    from rabbit_hzd import RabbitModel
    from rabbit_hzd.states import perturb_post_impact
    from rl.policy import load_policy
    g = load_gait("rl_trajectory1")
    pol = load_policy("scale1.5")
    x0 = perturb_post_impact(RabbitModel(g.params.scaled(1.5)), g.x_plus, 0.01,
                             np.random.default_rng(2))
    spec = Controller(law=IOLaw(epsilon=pol.epsilon), limit=TorqueLimit(105.0),
                      correction=HeldCorrection(pol.hold, pol.agent_period, kind="rl"))
    rep = walk(g, WalkConfig(scale=1.5, steps=4, controller=spec), x0=x0)
    assert row["steps_walked"] == rep.steps_completed == 4
    assert row["stop_reason"] == rep.result.stop_reason and row["fell"] is False
    assert row["peak_torque"] == pytest.approx(rep.peak_torque, rel=1e-12)
    assert row["max_tracking_error"] == pytest.approx(rep.max_tracking_error, rel=1e-12)
    assert row["rms_tracking_error"] == pytest.approx(rep.tracking_error_over(4), rel=1e-12)


def test_same_rows_on_one_worker_and_a_pool(tmp_path):
    """(On Ray too: tests/test_seeds.py, the one test that starts Ray.)"""
    grid = _grid()
    one = run_sweep(grid, tmp_path / "one.csv", workers=1)
    pool = run_sweep(grid, tmp_path / "pool.csv", workers=2)
    assert _strip(one) == _strip(pool)
    walked = {(r["controller"], r["scale"], r["torque_limit"]): r["steps_walked"] for r in one}
    assert walked[("io", 1.0, None)] == 3 and walked[("io", 3.0, None)] == 0
    assert walked[("oracle", 3.0, None)] == 3
    # the files hold the same rows as the returned ones
    for name in ("one", "pool"):
        assert _strip(read_rows(tmp_path / f"{name}.csv")) == _strip(one)


def test_resume_skips_written_rows_and_drops_a_torn_line(tmp_path):
    grid = _grid()
    out = tmp_path / "s.csv"
    first = run_sweep(grid[:3], out)
    assert len(first) == 3
    with open(out, "a") as fh:
        fh.write("rl_trajectory1,io,3.0,none,0.1")  # a row torn by an interruption
    seen = []
    rest = run_sweep(grid, out, on_row=seen.append)
    assert len(rest) == len(grid) - 3 == len(seen)
    rows = read_rows(out)
    assert len(rows) == len(grid) and len({task_key(r) for r in rows}) == len(grid)
    assert run_sweep(grid, out) == []  # complete: nothing runs again
    with open(out) as fh:
        assert next(csv.reader(fh)) == list(ROW_FIELDS)
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    with pytest.raises(SweepFileError, match="not a sweep file.s header"):
        run_sweep(grid, other)


def test_sweep_cli_writes_rows_plot_and_parquet(tmp_path):
    base = ["rabbit_hzd", "sweep", "--gait", "rl_trajectory1",
            "--controllers", "io,rl:sat45,clf-qp", "--scales", "1", "--torque-limits", "none,45",
            "--steps", "3", "--workers", "1", "--quiet"]
    r = run_cli(*base, "-o", str(tmp_path / "s.csv"), "--plot", str(tmp_path / "m.png"), cwd=ROOT)
    assert r.returncode == 0, r.stderr
    rows = read_rows(tmp_path / "s.csv")
    assert len(rows) == 6 and (tmp_path / "m.png").exists()
    got = {(x["controller"], x["torque_limit"]): int(x["steps_walked"]) for x in rows}
    assert got[("rl:sat45", "45.0")] == 3 and got[("io", "45.0")] < 3  # the paper's Fig. 3 claim
    # the CLF-QP's own bounds per limit (whether it then falls within 3 steps at 45 N m is chaotic: any two exact
    # QP solvers part there within 0.1 s, docs/benchmarks.md)
    peak = {(x["controller"], x["torque_limit"]): float(x["peak_torque"]) for x in rows}
    assert got[("clf-qp", "none")] == 3 and peak[("clf-qp", "none")] > 45.0 >= peak[("clf-qp", "45.0")] - 1e-9
    import pyarrow.parquet as pq  # the [cluster] extra, part of the dev install
    r = run_cli(*base, "-o", str(tmp_path / "s.parquet"), cwd=ROOT)
    assert r.returncode == 0, r.stderr
    table = pq.read_table(tmp_path / "s.parquet")
    assert table.num_rows == 6 and table.column_names == list(ROW_FIELDS)
    for args, msg in ((["--scales", "2:1:1"], "--scales"), (["--controllers", "pid"], "rl:POLICY"),
                      (["--controllers", "rl:nosuch"], "nosuch"), (["-o", "x.txt"], ".csv or .parquet"),
                      (["--seeds", "2"], "--perturb")):
        r = run_cli(*base, *args, cwd=tmp_path)
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)


def test_a_sweep_file_from_before_the_plant_column_is_read_and_upgraded_without_loss(tmp_path):
    from rabbit_lab.sweep import LEGACY_ROW_FIELDS, upgrade_legacy_file

    lines = (ROOT / "docs" / "robustness" / "sweep.csv").read_text().splitlines(keepends=True)
    assert tuple(lines[0].strip().split(",")) == LEGACY_ROW_FIELDS
    old = tmp_path / "old.csv"
    old.write_text("".join(lines[:4]))
    rows = read_rows(old)
    assert len(rows) == 3 and all(r["plant"] == "" for r in rows)
    assert upgrade_legacy_file(old) and not upgrade_legacy_file(old)
    assert old.read_text().splitlines()[0].split(",") == list(ROW_FIELDS)
    assert read_rows(old) == rows


def test_plant_family_sweep_columns_resume_summary_and_plot(tmp_path):
    from rabbit_hzd.plant import parse_plant_family
    from rabbit_lab.sweep import PLANT_COLUMNS, disagreements, walk_rates, wilson_interval

    fam = "scale=1:3.5,femur_scale=0.7:1.3,payload_mass=0:4"
    out, png = tmp_path / "fam.csv", tmp_path / "fam.png"
    args = ("sweep", "--gait", "rl_trajectory1", "--plant-family", fam, "--plants", "6", "--plant-seed", "4",
            "--controllers", "io,oracle", "--steps", "3", "--workers", "1", "--quiet", "-o", out, "--plot", png)
    r = run_cli("rabbit_hzd", *args)
    assert r.returncode == 0, r.stderr
    rows = read_rows(out)
    assert len(rows) == 12 and png.stat().st_size > 0
    plants = parse_plant_family(fam).sample(6, 4)
    for spec in plants:  # each drawn plant is walked by both controllers, its fields in their columns
        mine = [row for row in rows if float(row["scale"]) == spec.scale]
        assert sorted(row["controller"] for row in mine) == ["io", "oracle"]
        for row in mine:
            assert row["plant"] == spec.text(scale=False)  # the run's identity: 12 significant digits
            assert all(float(row[k]) == pytest.approx(getattr(spec, k), rel=1e-11) for k in PLANT_COLUMNS)
    rates = walk_rates(rows)
    for ctl, d in rates.items():
        assert f"{ctl:<16} walked every step in {d['walked']} of 6 runs" in r.stdout
        assert d["low"] <= d["rate"] <= d["high"]
    assert rates["oracle"]["walked"] > rates["io"]["walked"]  # IO falls on the heavy plants
    only = disagreements(rows)[("oracle", "io")]
    assert len(only) >= rates["oracle"]["walked"] - rates["io"]["walked"]
    assert f"oracle walks, io falls: {len(only)}" in r.stdout
    again = run_cli("rabbit_hzd", *args)  # resumed: nothing runs twice
    assert again.returncode == 0 and "0 runs in" in again.stdout and len(read_rows(out)) == 12
    # another seed draws other plants: refused on the same file (another grid), fine with --append
    other = run_cli("rabbit_hzd", *[a if a != "4" else "5" for a in args])
    assert other.returncode == 2 and "another grid" in other.stderr
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    assert wilson_interval(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)  # not empty at k = 0
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    for extra, fragment in ((("--scales", "1,2"), "drop --scales"), (("--plant", "torso_scale=2"), "drop --plant")):
        bad = run_cli("rabbit_hzd", "sweep", "--plant-family", fam, *extra, "-o", tmp_path / "x.csv", "--quiet")
        assert bad.returncode == 2 and fragment in bad.stderr
    bad = run_cli("rabbit_hzd", "sweep", "--plants", "5", "-o", tmp_path / "x.csv", "--quiet")
    assert bad.returncode == 2 and "--plant-family" in bad.stderr
    bad = run_cli("rabbit_hzd", "sweep", "--plant-family", "scale=3:1", "-o", tmp_path / "x.csv", "--quiet")
    assert bad.returncode == 2 and "--plant-family" in bad.stderr and "empty" in bad.stderr


def test_a_file_of_the_previous_header_is_read_and_upgraded_with_the_plant_columns(tmp_path):
    from rabbit_lab.sweep import PLANT_COLUMNS, PLANT_ROW_FIELDS, upgrade_legacy_file

    rows = run_sweep(make_grid("rl_trajectory1", ["io"], [1.0], [None], [0.1], steps=1,
                               plants=["torso_scale=1.2"]))
    old = tmp_path / "old.csv"
    with open(old, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=PLANT_ROW_FIELDS, extrasaction="ignore")
        w.writeheader()
        from rabbit_lab.sweep import _format
        w.writerow({k: v for k, v in _format(rows[0]).items() if k in PLANT_ROW_FIELDS})
    back = read_rows(old)
    assert back[0]["torso_scale"] == "1.2" and back[0]["payload_mass"] == "0.0"
    assert upgrade_legacy_file(old) and old.read_text().splitlines()[0].split(",") == list(ROW_FIELDS)
    assert {k: read_rows(old)[0][k] for k in PLANT_COLUMNS} == {k: back[0][k] for k in PLANT_COLUMNS}
