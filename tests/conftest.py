"""Shared fixtures: models are built once per test session (compiled libraries are cached on disk)."""
import numpy as np
import pytest

from rabbit_hzd import RabbitModel, RabbitParams


@pytest.fixture(scope="session")
def model() -> RabbitModel:
    return RabbitModel(RabbitParams())


@pytest.fixture(scope="session")
def heavy_model() -> RabbitModel:
    return RabbitModel(RabbitParams().scaled(1.5))


def random_state(rng: np.random.Generator, model: RabbitModel, speed: float = 1.0) -> np.ndarray:
    """A random walking-like state with the stance foot at the origin."""
    q = np.array([0.0, 0.0,
                  np.pi + rng.uniform(-0.5, 0.5), np.pi + rng.uniform(-0.5, 0.5),
                  rng.uniform(0.0, 0.8), rng.uniform(0.0, 0.8), rng.uniform(-0.3, 0.3)])
    stance, _ = model.foot_positions(q)
    q[0] -= stance[0]
    q[1] -= stance[1]
    dq = rng.normal(scale=speed, size=7)
    return np.concatenate([q, dq])


_CLI_MAINS = {
    "rabbit_hzd": ("rabbit_lab.cli", "main"),
    "rabbit_lab": ("rabbit_lab.cli", "main"),
    "poincare": ("rabbit_lab.cli", "poincare_main"),
    "bezier_gaits": ("bezier_gaits.cli", "main"),
    "rl": ("rl.__main__", "main"),
}


def run_cli(module: str, *argv: str, cwd=None):
    """``python -m MODULE ARGV`` in this process: a CompletedProcess with the exit code and the
    captured stdout / stderr (argparse's exits included).  In-process calls skip the interpreter
    start-up and the torch / CasADi imports of a subprocess; one subprocess test per console
    script (tests/test_cli.py) keeps the entry points honest."""
    import contextlib
    import importlib
    import io
    import os
    import subprocess

    mod, func = _CLI_MAINS[module]
    main = getattr(importlib.import_module(mod), func)
    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in argv])
            except SystemExit as exc:
                if isinstance(exc.code, int) or exc.code is None:
                    code = exc.code or 0
                else:  # SystemExit("error: ...") prints the message and exits 1
                    print(exc.code, file=err)
                    code = 1
    finally:
        os.chdir(old)
    return subprocess.CompletedProcess([module, *argv], code, out.getvalue(), err.getvalue())


@pytest.fixture
def cli():
    """:func:`run_cli` as a fixture."""
    return run_cli


# `make test` runs the files on two workers, a file per worker at a time (pytest-xdist --dist loadfile
# --no-loadscope-reorder), each worker taking the next file in collection order when it is free. xdist's
# default order (files by their number of tests) puts the two slowest files, the smoke runs of scripts/ and
# benchmarks/ (about 30 s and 20 s, a dozen tests each), in the middle and one worker idles at the end while
# the other finishes its last long file. The files below (each about 10 s or more on the CI machine,
# measured with --durations=0) go first, slowest first: the longest-first order of a two-machine schedule. A
# file not named keeps its place after them; the order within a file is unchanged.
SLOW_FILES_FIRST = ("test_smoke_scripts.py", "test_smoke_benchmarks.py", "test_paper.py", "test_experiment_policies.py",
                    "test_seeds.py", "test_recipes.py", "test_quality.py", "test_notebooks.py", "test_readme.py",
                    "test_cli.py", "test_family_quality.py", "test_ddpg.py", "test_plant.py", "test_poincare.py")
"""Measured 2026-12-25 (warm cache, --durations=0 summed per file): 21, 20, 20, 20, 17, 16, 16, 14, 14, 12, 11, 10,
7, 6 s."""


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(SLOW_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file's order kept
    # `make test` schedules by group (xdist --dist loadgroup): a file with a module- or session-scoped fixture
    # of its own is one group (its fixture built once, on one worker); every other test is its own unit, so
    # the short tests fill both workers to the end
    for item in items:
        if item.path.name in _SHARED_FIXTURE_FILES or item.path.name in SLOW_FILES_FIRST:
            item.add_marker(pytest.mark.xdist_group(item.path.name))


def _files_with_shared_fixtures() -> frozenset[str]:
    from pathlib import Path

    here = Path(__file__).parent
    return frozenset(p.name for p in here.glob("test_*.py")
                     if 'scope="module"' in p.read_text() or 'scope="session"' in p.read_text())


_SHARED_FIXTURE_FILES = _files_with_shared_fixtures()
