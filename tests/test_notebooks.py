"""The notebooks execute top to bottom against the current library (outputs not written back).

They run with ``RABBIT_NOTEBOOK_QUICK=1``: short walks instead of the paper's 200 steps and no
comparison with ``docs/rl_results.md`` (the documented numbers are checked once, in
``tests/test_paper.py``). One notebook runs in a Jupyter kernel (the path a user takes); the
others run their code cells in order in this process, in one namespace, from the notebooks'
folder (the same code without a kernel start-up and its imports, a few seconds each).
"""
from pathlib import Path

import nbclient
import nbformat
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
IN_KERNEL = NOTEBOOKS[0]
"""The notebook executed by a Jupyter kernel (nbclient)."""


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 2


def run_notebook(path, monkeypatch) -> None:
    """Execute one notebook in quick mode: in a kernel for :data:`IN_KERNEL`, else its code cells
    in this process. No cell may raise."""
    monkeypatch.setenv("RABBIT_NOTEBOOK_QUICK", "1")  # the kernel inherits the environment
    nb = nbformat.read(path, as_version=4)
    if path == IN_KERNEL:
        client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                         resources={"metadata": {"path": str(path.parent)}})
        client.execute()
        errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
        assert not errors
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    monkeypatch.chdir(path.parent)
    namespace: dict = {"__name__": "__main__"}
    try:
        for i, cell in enumerate(c for c in nb.cells if c.cell_type == "code"):
            exec(compile(cell.source, f"{path.name}, code cell {i + 1}", "exec"), namespace)
    finally:
        plt.close("all")


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path, monkeypatch):
    run_notebook(path, monkeypatch)
