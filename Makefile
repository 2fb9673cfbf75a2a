# dualrate: `make demo` and `make test` set up .venv themselves.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-dev
STAMP_RUN := $(VENV)/.installed

.PHONY: demo test docs clear-notebooks bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP_RUN): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@ $(STAMP_RUN)

demo: $(STAMP_RUN)
	$(BIN)/dualrate reproduce

# The docs are built before pytest: tests/test_docs.py reads their inventory. --nbmake
# executes the example notebooks (examples/*.ipynb) as tests. pytest-xdist runs the tests on
# every core (-n auto; PYTEST_WORKERS=0: in one process): first all but the real-time ones,
# then those (real processes, sockets and signals on the wall clock) apart from the busy
# ones, a file to a worker (their module fixtures run once).
PYTEST_WORKERS ?= auto
test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/mypy
	$(MAKE) --no-print-directory docs
	$(BIN)/pytest -n $(PYTEST_WORKERS) --dist worksteal --nbmake -m "not realtime" src tests examples
	$(BIN)/pytest -n $(PYTEST_WORKERS) --dist loadfile -m realtime tests

# HTML from the docstrings and docs/*.md, warnings as errors, into build/docs.
docs: $(STAMP)
	$(BIN)/sphinx-build -b html -E -W --keep-going -q docs build/docs
	@echo "wrote build/docs/index.html"

# The example notebooks are committed without outputs (tests/test_notebooks.py checks it).
clear-notebooks: $(STAMP)
	$(BIN)/python tests/test_notebooks.py examples/*.ipynb

bench: $(STAMP)
	@for f in benchmarks/*.py; do echo "== $$f"; $(BIN)/python $$f; done

clean:
	rm -rf $(VENV) out build docs/api src/*.egg-info
