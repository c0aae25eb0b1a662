# Quick start: `make demo` runs the main job, `make test` runs the test suite.
# Both create .venv on first use; torch is pinned to the CPU build on disk
# before the package so that the package's own range (torch>=2.2) pulls no CUDA build.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-quick lint bench clean docs

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m rabbit_hzd demo

# the tests run on two worker processes (pytest-xdist --dist loadgroup): the slow files and the files with
# shared fixtures one group each (a module's fixtures built once), the other tests one by one, in the order
# tests/conftest.py gives them (slowest first; xdist's own reordering off); plain `pytest` runs the same
# tests in one process
XDIST := -n 2 --dist loadgroup --no-loadscope-reorder

test: $(STAMP)
	$(PY) -m pytest -q $(XDIST)

test-quick: $(STAMP)
	$(PY) -m pytest -q $(XDIST) -m "not slow"

# ruff (pyflakes, pycodestyle, isort, bugbear, pyupgrade) on the tree; mypy on the four packages
# (their settings: pyproject.toml)
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(PY) benchmarks/bench_simulator.py

clean:
	rm -rf $(VENV) build *.egg-info

# the documentation site (mkdocs-material, mkdocstrings): README as the home page, docs/ pages, the API reference
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet
