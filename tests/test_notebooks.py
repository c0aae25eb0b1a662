"""The notebooks execute top to bottom against the current library (outputs not written back).

They run with ``RABBIT_NOTEBOOK_QUICK=1``: 20-step walks instead of the paper's 200 and no
comparison with ``docs/rl_results.md`` (the documented numbers are checked once, in
``tests/test_paper.py``)."""
from pathlib import Path

import nbclient
import nbformat
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
FIRST = NOTEBOOKS[:len(NOTEBOOKS) // 2]
"""Run here; the others in ``test_notebooks_more.py`` (two files: ``make test`` hands out whole
files to its two workers, and one file of every notebook would be the last to finish)."""


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 2


def run_notebook(path, monkeypatch) -> None:
    """Execute one notebook in quick mode; no cell may raise."""
    monkeypatch.setenv("RABBIT_NOTEBOOK_QUICK", "1")  # the kernel inherits the environment
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(path.parent)}})
    client.execute()
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors


@pytest.mark.slow
@pytest.mark.parametrize("path", FIRST, ids=lambda p: p.name)
def test_notebook_runs(path, monkeypatch):
    run_notebook(path, monkeypatch)
