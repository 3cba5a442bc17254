# Two entry points: `make run` (the main job) and `make test` (lint, types,
# layering, tests: the CI command). Both create the virtual environment .venv
# on first use, with every extra and the dev tools (`.[all,dev]`).
# `make test-fast` runs the tests that are neither slow nor integration runs.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-fast bench docs fuzz clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all,dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/hybrid-deepc pogox compare --terrain mattress --out runs/latest

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m mypy hybrid_deepc problems solvers_bench
	$(BIN)/lint-imports
	$(BIN)/python -m pytest

test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow and not integration" --hypothesis-profile fast

bench: $(STAMP)
	$(BIN)/hybrid-deepc bench --out runs/bench

# The documentation, warnings as errors (needs the docs extra: Sphinx).
docs: $(STAMP)
	$(BIN)/python -c 'import sphinx' 2>/dev/null || $(BIN)/python -m pip install --quiet -e '.[docs]'
	$(BIN)/sphinx-build -W --keep-going -b html docs docs/_build/html

# Differential fuzzing of every backend and form against CVXPY (FUZZ_SECONDS long).
FUZZ_SECONDS ?= 600
fuzz: $(STAMP)
	$(BIN)/python -m tests.fuzz --seconds $(FUZZ_SECONDS)

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache .hypothesis .mypy_cache .import_linter_cache docs/_build docs/api/generated
