"""Every file of ``benchmarks/`` runs at a tiny size (the rows are in :mod:`tests.smoke`)."""
import pytest

from .smoke import GUARDED, _digest, _names, check_row, run_rows

ROWS = _names("benchmarks/")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    before = _digest(GUARDED)
    out = run_rows("benchmarks/", tmp_path_factory.mktemp("smoke"))
    assert _digest(GUARDED) == before  # trial runs write to their own directories only
    return out


@pytest.mark.parametrize("index", [i for i, _ in ROWS], ids=[n for _, n in ROWS])
def test_runs_at_a_tiny_size(index, results):
    check_row(index, *results[index])


def test_every_benchmark_names_its_machine_and_day_first(results):
    """Issue 45: a pasted table names the CPU it ran on and its date: each benchmark's first line is
    ``machine: CPU, N CPUs; YYYY-MM-DD HH:MM UTC; Python ..., numpy ...`` (benchmarks/_timing.py's machine_line)."""
    import re

    for index, name in ROWS:
        first = results[index][0]["out"].splitlines()[0]
        assert re.fullmatch(r"machine: .+, \d+ CPUs; \d{4}-\d\d-\d\d \d\d:\d\d UTC; Python \S+, numpy \S+", first), \
            (name, first)

