"""Every file of ``scripts/`` runs at a tiny size (the rows are in :mod:`tests.smoke`)."""
import pytest

from .smoke import GUARDED, ROOT, _digest, _names, check_row, run_rows

ROWS = _names("scripts/")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    before = _digest(GUARDED)
    out = run_rows("scripts/", tmp_path_factory.mktemp("smoke"))
    assert _digest(GUARDED) == before  # trial runs write to their own directories only
    return out


@pytest.mark.parametrize("index", [i for i, _ in ROWS], ids=[n for _, n in ROWS])
def test_runs_at_a_tiny_size(index, results):
    check_row(index, *results[index])


def test_make_figures_writes_the_figure_it_checked(results):
    """make_figures.py --only fig3 checks its numbers against docs/rl_results.md (its row's line) and writes the
    figure."""
    index = next(i for i, n in ROWS if n.startswith("make_figures-"))
    _, row_dir = results[index]
    assert (row_dir / "figs" / "fig3_saturation.png").stat().st_size > 10_000


def test_the_benchmark_counts_script_ran_both_benchmarks_and_printed_their_last_lines(results):
    """benchmark_counts.py --quick runs bench_simulator.py and bench_walking.py (their smoke rows): both last lines
    (relied on outside the package), and a JSON with both entries."""
    import json

    index = next(i for i, n in ROWS if n.startswith("benchmark_counts-"))
    result, row_dir = results[index]
    assert "speedup_vs_solve_ivp=" in result["out"] and "walk200_seconds=" in result["out"]
    stored = json.loads((row_dir / "docs" / "benchmark_counts.json").read_text())
    assert stored["walking"]["counts"]["poincare_evaluations"] > 0 and stored["simulator"]["counts"]["stance_f_evals"]
    for entry in ("simulator", "walking"):  # issue 45: the stored outputs name their machine and day first
        first = stored[entry]["output"].splitlines()[0]
        assert first.startswith("machine: ") and "UTC; Python" in first, first


def test_the_benchmark_counts_entry_row_stored_a_new_run_and_showed_it(results):
    """benchmark_counts.py --entry mujoco --quick (its row) runs bench_mujoco.py at its smoke size and adds the run to
    the section's stored runs and to the page, before the section's summary, which counts it."""
    import json

    index = next(i for i, n in ROWS if n.startswith("benchmark_counts-") and "mujoco_ratio=" in results[i][0]["out"])
    _, row_dir = results[index]
    shipped = json.loads((ROOT / "docs" / "benchmark_counts.json").read_text())["sections"]["mujoco"]
    before = shipped["runs"]
    runs = json.loads((row_dir / "docs" / "benchmark_counts.json").read_text())["sections"]["mujoco"]["runs"]
    assert runs[:-1] == before and runs[-1]["source"].endswith("--entry mujoco --quick")
    page = (row_dir / "docs" / "benchmarks.md").read_text()
    assert "```\n" + runs[-1]["output"] + "```" in page
    n = len(runs) + sum(1 for q in shipped["quoted"] if "command" not in q and "of_run" not in q)
    assert f"sections.mujoco`; `python scripts/benchmark_counts.py --entry mujoco` adds one): {n}," in page


RUN_ELSEWHERE = {
    "benchmarks/_timing.py": "a helper the benchmarks import",
    "benchmarks/bench_simulator.py": "run by scripts/benchmark_counts.py's row (--quick), its last line checked",
    "benchmarks/bench_walking.py": "run by scripts/benchmark_counts.py's row (--quick), its last line checked",
    "scripts/import_graph.py": "tests/test_structure.py",
    "scripts/mkdocs_hooks.py": "make docs (mkdocs.yml's hook), in .ci/run",
    "scripts/train_rabbit_policies.py": "tests/test_recipes.py",
}


def test_every_benchmark_and_script_runs_somewhere():
    """Each file of benchmarks/ and scripts/ has a smoke row or is named here with where it runs."""
    from pathlib import Path

    from .smoke import _rows

    ran = {f for f, _, _ in _rows(Path("/x"))}
    files = {str(p.relative_to(ROOT)) for folder in ("benchmarks", "scripts") for p in (ROOT / folder).glob("*.py")}
    assert files - ran == set(RUN_ELSEWHERE), files - ran


def test_the_family_page_rebuilt_from_its_page_data_is_the_shipped_one(results):
    """family_quality_report.py --from-page (its row) rebuilds docs/family_quality.md from the page's own saved data,
    as the shipped page was made: every line is the shipped page's but the two that give this run's time."""
    from .smoke import _rows

    index = next(i for i, n in ROWS if n.startswith("family_quality_report-") and "--from-page" in _rows(ROOT)[i][1])
    _, row_dir = results[index]
    timed = ("This page was rebuilt from its own saved data", "Generated in ")
    rebuilt, shipped = ([ln for ln in (d / "docs" / "family_quality.md").read_text().splitlines()
                         if not ln.startswith(timed)] for d in (row_dir, ROOT))
    assert rebuilt == shipped
