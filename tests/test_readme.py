"""The README's and the site's guides' code runs (issue 45): every fenced ``python`` block, as written, in order,
in one namespace per page, from a scratch directory. A block preceded by ``<!-- not run: REASON -->`` is left
out, with its reason (a block that trains for hours, say); the indented command lines are the CLIs', whose
flags the CLI tests hold."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"(?:<!-- not run: (?P<reason>[^>]+?) -->\s*\n)?```python\n(?P<code>.*?)```", re.S)
SHELL = re.compile(r"(?:<!-- not run: (?P<reason>[^>]+?) -->\s*\n)?```sh\n(?P<code>.*?)```", re.S)

SMALL = {"--plants": "1", "--seeds": "1", "--workers": "1", "--episodes": "1"}
"""The documented substitution of a shell block's commands: each of these flags' values becomes the small one;
``--steps N`` becomes ``max(1, N // 10000)`` (a walk of 1 step, a training of 2 where the page trains 20 000 and
resumes to 4 where it resumes to 40 000);
``--scales`` and ``--torque-limits`` keep their first value; ``rabbit_hzd simulate`` without ``--steps`` walks 1
step, and a ``sweep`` without ``--workers`` runs in this process. Files a command writes go to a scratch directory
(the block's commands run there in order)."""


def readme_blocks(text: str) -> list[tuple[int, str, str | None]]:
    """(line, code, reason not run or None) of every fenced python block."""
    return [(text[:m.start("code")].count("\n") + 1, m.group("code"), m.group("reason"))
            for m in FENCE.finditer(text)]


def shell_blocks(text: str) -> list[tuple[int, list[str], str | None]]:
    """(line, commands, reason not run or None) of every fenced sh block: a command per line, continued lines
    joined, comments dropped."""
    out = []
    for m in SHELL.finditer(text):
        joined = m.group("code").replace("\\\n", " ")
        cmds = [c for c in (line.split(" #")[0].strip() for line in joined.splitlines()) if c and not c.startswith("#")]
        out.append((text[:m.start("code")].count("\n") + 1, cmds, m.group("reason")))
    return out


def small(argv: list[str]) -> list[str]:
    """:data:`SMALL`'s substitution of one command's arguments (after ``python -m MODULE``)."""
    out = list(argv)
    for i, a in enumerate(out[:-1]):
        if a in SMALL:
            out[i + 1] = SMALL[a]
        elif a == "--steps" and out[i + 1].isdigit():
            out[i + 1] = str(max(1, int(out[i + 1]) // 10000))
        elif a in ("--scales", "--torque-limits"):
            v = out[i + 1]
            out[i + 1] = v.split(":")[0] if ":" in v else v.split(",")[0]
    if out[:1] == ["simulate"] and "--steps" not in out:
        out += ["--steps", "1"]
    if out[:1] == ["sweep"] and "--workers" not in out:
        out += ["--workers", "1"]
    if out[:1] == ["sweep"] and "--steps" not in out:  # the sweep's default is 50 steps a run
        out += ["--steps", "1"]
    return out


def test_the_collector_sees_every_python_block_and_its_marker():
    blocks = readme_blocks("a\n```python\nx = 1\n```\n<!-- not run: trains for hours -->\n```python\ny\n```\n")
    assert [(b[1], b[2]) for b in blocks] == [("x = 1\n", None), ("y\n", "trains for hours")]
    text = (ROOT / "README.md").read_text()
    assert len(readme_blocks(text)) == text.count("```python") >= 3


PAGES = ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs" / "guide").glob("*.md"))]
SHELL_PAGES = [*PAGES, "docs/ddpg.md"]
"""The pages whose command blocks run (the results pages' blocks are their generators' outputs)."""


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


@pytest.mark.parametrize("page", SHELL_PAGES)
def test_the_pages_commands_run_at_a_small_size(page, tmp_path):
    """Every fenced sh block of the README and the guides runs (its ``python -m`` lines, in order, in one scratch
    directory, in this process through the CLIs' own ``main``, :func:`small`'s substitution applied), or is marked not
    run with its reason; a ``make`` or ``python scripts/...`` line needs the marker (make is the suite itself, the
    scripts run in tests/test_smoke_scripts.py)."""
    import shlex

    import matplotlib

    from .conftest import run_cli

    matplotlib.use("Agg")
    text = (ROOT / page).read_text()
    blocks = shell_blocks(text)
    # no command block left unfenced: an indented block of commands is neither run nor marked
    assert not re.search(r"\n\n    python -m ", text), f"{page}: an indented command block (fence it as ```sh)"
    ran = 0
    for line, cmds, reason in blocks:
        if reason is not None:
            assert reason.strip(), f"{page}:{line}: a block not run needs its reason"
            continue
        for cmd in cmds:
            words = shlex.split(cmd)
            assert words[:2] == ["python", "-m"], f"{page}:{line}: {cmd!r} needs a not-run marker"
            module, argv = words[2], small(words[3:])
            r = run_cli(module, *argv, cwd=tmp_path)
            assert r.returncode == 0, f"{page}:{line}: {module} {' '.join(argv)}: {r.stderr[-800:]}"
            assert "Traceback" not in r.stderr, r.stderr[-800:]
            ran += 1
    assert ran >= (15 if page == "README.md" else 0)
