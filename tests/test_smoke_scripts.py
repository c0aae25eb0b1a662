"""Every file of ``scripts/`` runs at a tiny size (the rows are in :mod:`tests.smoke`)."""
import pytest

from .smoke import GUARDED, _digest, _names, check_row, run_rows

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
