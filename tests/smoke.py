"""Every benchmark and script runs, at a tiny size (issue 29: a move that broke ``bench_sweep.py``
went unnoticed because nothing ran it).

The rows are run by ``test_smoke_benchmarks.py`` and ``test_smoke_scripts.py`` (two files, so that
the suite's two workers share them).  Each row runs one file of ``benchmarks/`` or ``scripts/`` as a user would
(``python FILE ARGS``: the
rows of a folder in one fresh interpreter, each by ``runpy`` with its own ``sys.argv`` and working
directory), with arguments that make it small, and checks its exit code and what it must print (a benchmark's last
line is relied on
outside the package).  Outputs go to a temporary directory; the repository's files are checked
unchanged.  ``import_graph.py`` and ``train_rabbit_policies.py`` run in ``test_structure`` and
``test_recipes``.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _rows(t: Path) -> list[tuple[str, list[str], str]]:
    """(file, arguments, what the output must contain) per script; ``t`` is the row's directory."""
    docs = t / "docs"
    return [
        ("benchmarks/bench_clf_qp.py", ["--repeat", "1", "--steps", "1", "--states", "4"], "ratio="),
        ("benchmarks/bench_ddpg.py", ["--threads", "1", "--repeats", "1", "--updates", "2", "--batches", "8",
                                      "--no-sb3"], "update_ms"),
        ("benchmarks/bench_family_measure.py", ["--plants", "1", "--workers", "1", "--repeat", "1", "--steps", "1",
                                                "--in-process"], "family_measure_s="),
        ("benchmarks/bench_gait_optimizer.py", ["--repeat", "1", "--processes", "1", "--nodes", "9",
                                                "--family-plants", "1", "--family-rounds", "0"], "solve_seconds="),
        ("benchmarks/bench_mujoco.py", ["--steps", "2", "--python-steps", "1", "--repeat", "1"], "mujoco_ratio="),
        ("benchmarks/bench_plants.py", ["--plants", "2", "--repeats", "1"], "new_plant_ms="),
        ("benchmarks/bench_rl_env.py", ["--repeats", "1", "--periods", "4", "--train-steps", "20",
                                        "--batch-size", "8", "--num-envs", "2"], "vector_step_us="),
        ("benchmarks/bench_rl_learners.py", ["--setting", "scale3", "--seeds", "0", "--steps", "20",
                                             "--eval-every", "20", "--algos", "DDPG", "--workers", "1",
                                             "--out", str(t / "learners")], "ours_steps_to_walker="),
        ("benchmarks/bench_sweep.py", ["--repeats", "1", "--no-ray", "--steps", "1"], "runs_per_s"),
        ("benchmarks/ddpg_returns.py", ["--task", "pendulum", "--seeds", "0", "--jobs", "1", "--steps", "200",
                                        "--no-doc", "--out", str(t / "returns")], "Pendulum-v1: 200 steps"),
        ("scripts/bad_inputs_table.py", ["--check"], "is current"),
        # bench_simulator.py and bench_walking.py run (--quick) inside this one: it prints their last lines
        ("scripts/benchmark_counts.py", ["--docs", str(docs), "--quick"], "wrote"),
        ("scripts/benchmark_counts.py", ["--docs", str(docs), "--render"], "wrote"),
        ("scripts/benchmark_counts.py", ["--docs", str(docs), "--entry", "mujoco", "--quick"], "mujoco_ratio="),
        ("scripts/baseline_experiments.py", ["--docs", str(t / "fresh"), "--steps", "1", "--quick"], "wrote"),
        ("scripts/behaviour_check.py", ["record", "--quick", "--out", str(t / "b.json")], "1 walks"),
        ("scripts/behaviour_check.py", ["compare", str(ROOT / "docs" / "behaviour" / "after_issue30.json"),
                                        str(ROOT / "docs" / "behaviour" / "after_issue30.json")], ""),
        ("scripts/controllers_report.py", ["--docs", str(t / "fresh"), "--steps", "1", "--workers", "1", "--quick"],
         "wrote"),
        # section 4 (the paper's settings) is smoke-run by the --seed-test row below
        ("scripts/family_quality_report.py", ["--docs", str(t / "fresh"), "--plants", "1", "--steps", "1",
                                              "--perturbed", "0", "--workers", "1", "--no-paper-tests"], "wrote"),
        ("scripts/family_quality_report.py", ["--docs", str(docs), "--seed-test", "scale1.5", str(t / "seed.json"),
                                              "--plants", "1", "--steps", "1", "--workers", "1"], "wrote"),
        ("scripts/family_quality_report.py", ["--docs", str(docs), "--lag-check", str(t / "lag.json"), "family",
                                              "--steps", "1"], "wrote"),
        # the page rebuilt from its own saved data, as the shipped one was (--from-page; nothing walked)
        ("scripts/family_quality_report.py", ["--docs", str(docs), "--from-page"], "wrote"),
        ("scripts/family_robust_report.py", ["--docs", str(docs)], "wrote"),
        ("scripts/family_robust_report.py", ["--docs", str(docs), "--render"], "wrote"),
        ("scripts/family_gait_report.py", ["--docs", str(t / "fresh"), "--plants", "1", "--steps", "1",
                                           "--workers", "1", "--candidates", "none"], "wrote"),
        ("scripts/make_figures.py", ["--only", "fig3", "--out", str(t / "figs")],
         "every number checked agrees with docs/rl_results.md"),
        ("scripts/make_gait_library.py", ["--only", "nominal", "--out", str(t / "gaits")], "gaits.md"),
        ("scripts/make_notebooks.py", ["--only", "01_gaits.ipynb", "--out", str(t / "nb")], "01_gaits.ipynb"),
        ("scripts/mujoco_contact_report.py", ["--docs", str(t / "fresh"), "--quick", "--steps", "2"], "wrote"),
        ("scripts/qp_range_report.py", ["--docs", str(t / "fresh"), "--steps", "1", "--workers", "1", "--scales",
                                        "3", "--limits", "155", "--family-plants", "1"], "wrote"),
        ("scripts/qp_range_report.py", ["--docs", str(docs), "--render"], "wrote"),
        ("scripts/sim_to_sim_report.py", ["--docs", str(t / "fresh"), "--plants", "1", "--steps", "1",
                                          "--single-steps", "1", "--workers", "1", "--controllers", "io,rl:scale3",
                                          "--drift-steps", "2"],
         "wrote"),
        ("scripts/plant_families_report.py", ["--docs", str(t / "fresh"), "--plants", "1", "--plants-per-type", "1",
                                              "--steps", "1", "--workers", "1"], "wrote"),
        ("scripts/rl_ablation.py", ["--out", str(t / "abl"), "--docs", str(docs), "--json", str(t / "abl.json"),
                                    "--seeds", "0", "--steps", "20", "--rows", "0", "--workers", "1"], ""),
        ("scripts/rl_env_sweep.py", ["--docs", str(docs), "--quick", "--write"], "wrote"),
        ("scripts/rl_experiments.py", ["--docs", str(docs), "--render"], "wrote"),
        ("scripts/robustness_report.py", ["--docs", str(t / "fresh"), "--quick", "--workers", "1"], "robustness.md"),
    ]


def _digest(paths: list[Path]) -> dict[str, str]:
    out = {}
    for base in paths:
        for p in sorted(base.rglob("*")) if base.is_dir() else [base]:
            if p.is_file() and "__pycache__" not in p.parts:
                out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _names(folder: str) -> list[tuple[int, str]]:
    return [(i, f"{Path(f).stem}-{i}") for i, (f, _, _) in enumerate(_rows(Path("/x"))) if f.startswith(folder)]


DRIVER = r"""
import contextlib, io, json, os, runpy, sys, time, traceback
rows = json.loads(sys.argv[1])
results = []
for script, args, cwd in rows:
    out, err = io.StringIO(), io.StringIO()
    old = (list(sys.argv), list(sys.path), os.getcwd(), dict(os.environ))
    code = 0
    t0 = time.perf_counter()
    sys.argv = [script, *args]
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                runpy.run_path(script, run_name="__main__")
            except SystemExit as exc:
                if isinstance(exc.code, str):
                    print(exc.code, file=sys.stderr)
                    code = 1
                else:
                    code = int(exc.code or 0)
    except BaseException:
        code = -1
        err.write(traceback.format_exc())
    finally:
        sys.argv, sys.path[:] = old[0], old[1]
        os.chdir(old[2])
        os.environ.clear()
        os.environ.update(old[3])
    results.append({"code": code, "out": out.getvalue(), "err": err.getvalue(),
                    "seconds": time.perf_counter() - t0})
print("SMOKE-RESULTS " + json.dumps(results))
"""


def run_rows(folder: str, base: Path) -> dict[int, tuple[dict, Path]]:
    """Every row of ``folder`` run in one fresh interpreter (``runpy``, as ``python FILE ARGS`` does,
    each in its own directory under ``base`` with its own ``sys.argv``): row index -> (result, dir).
    One interpreter for the rows spares each one the imports of numpy, CasADi and torch."""
    import json

    rows, dirs = [], {}
    for i, _ in _names(folder):
        d = base / f"row{i}"
        d.mkdir(parents=True)
        shutil.copytree(ROOT / "docs", d / "docs")  # the pages a --render or a report reads
        (d / "fresh").mkdir()  # an empty results directory: a report that measures starts from nothing
        script, args, _ = _rows(d)[i]
        rows.append((str(ROOT / script), args, str(d)))
        dirs[i] = d
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    p = subprocess.run([sys.executable, "-c", DRIVER, json.dumps(rows)], env=env, capture_output=True,
                       text=True, timeout=1200)
    line = next((x for x in p.stdout.splitlines() if x.startswith("SMOKE-RESULTS ")), None)
    assert line is not None, (p.stdout + p.stderr)[-3000:]
    results = json.loads(line.removeprefix("SMOKE-RESULTS "))
    return {i: (r, dirs[i]) for i, r in zip(dirs, results)}


def check_row(index: int, result: dict, row_dir: Path) -> None:
    """The row's exit code, its output, and no Traceback."""
    _, _, fragment = _rows(row_dir)[index]
    text = result["out"] + result["err"]
    assert result["code"] == 0, text[-3000:]
    assert "Traceback" not in text, text[-3000:]
    assert fragment in text, text[-3000:]


GUARDED = [ROOT / "docs", ROOT / "rabbit_hzd" / "data", ROOT / "notebooks", ROOT / "rl" / "policies"]
"""The repository's results, gaits, notebooks and policies: a trial run writes none of them."""
