"""The README's and the site's guides' code runs (issue 45): every fenced ``python`` block, as written, in order,
in one namespace per page, from a scratch directory. A block preceded by ``<!-- not run: REASON -->`` is left
out, with its reason (a block that trains for hours, say); the indented command lines are the CLIs', whose
flags the CLI tests hold."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"(?:<!-- not run: (?P<reason>[^>]+?) -->\s*\n)?```python\n(?P<code>.*?)```", re.S)


def readme_blocks(text: str) -> list[tuple[int, str, str | None]]:
    """(line, code, reason not run or None) of every fenced python block."""
    return [(text[:m.start("code")].count("\n") + 1, m.group("code"), m.group("reason"))
            for m in FENCE.finditer(text)]


def test_the_collector_sees_every_python_block_and_its_marker():
    blocks = readme_blocks("a\n```python\nx = 1\n```\n<!-- not run: trains for hours -->\n```python\ny\n```\n")
    assert [(b[1], b[2]) for b in blocks] == [("x = 1\n", None), ("y\n", "trains for hours")]
    text = (ROOT / "README.md").read_text()
    assert len(readme_blocks(text)) == text.count("```python") >= 3


PAGES = ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs" / "guide").glob("*.md"))]


@pytest.mark.parametrize("page", PAGES)
def test_the_pages_python_blocks_run_as_written(page, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("sys.path", list(__import__("sys").path))  # a block may add to it
    namespace: dict = {"__name__": "__main__"}
    ran = 0
    for line, code, reason in readme_blocks((ROOT / page).read_text()):
        if reason is not None:
            assert reason.strip(), f"{page}:{line}: a block not run needs its reason"
            continue
        try:
            exec(compile(code, f"{page}:{line}", "exec"), namespace)
        except Exception as exc:  # the block's own line in the message
            pytest.fail(f"{page} line {line}: {type(exc).__name__}: {exc}")
        ran += 1
    assert ran >= (3 if page == "README.md" else 1)


def test_the_api_reference_has_a_section_for_every_public_module():
    """docs/api/PACKAGE.md (the site's reference, rendered by mkdocstrings) lists every module of its package."""
    import importlib
    import pkgutil

    for name in ("rabbit_hzd", "bezier_gaits", "poincare", "rl", "rabbit_lab"):
        page = (ROOT / "docs" / "api" / f"{name}.md").read_text()
        pkg = importlib.import_module(name)
        for m in pkgutil.iter_modules(pkg.__path__):
            if not m.name.startswith("_"):
                assert f"::: {name}.{m.name}\n" in page, f"docs/api/{name}.md misses {name}.{m.name}"
