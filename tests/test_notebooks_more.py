"""The second half of the notebooks (see ``test_notebooks.py``)."""
import pytest

from .test_notebooks import FIRST, NOTEBOOKS, run_notebook

SECOND = NOTEBOOKS[len(FIRST):]


def test_the_two_halves_cover_every_notebook():
    assert sorted(FIRST + SECOND) == NOTEBOOKS and not set(FIRST) & set(SECOND)


@pytest.mark.slow
@pytest.mark.parametrize("path", SECOND, ids=lambda p: p.name)
def test_notebook_runs(path, monkeypatch):
    run_notebook(path, monkeypatch)
