# Two entry points: `make run` (the main job) and `make test` (lint + tests).
# Both create the virtual environment .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all,dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/hybrid-deepc pogox compare --terrain mattress --out runs/latest

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m mypy hybrid_deepc
	$(BIN)/lint-imports
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/hybrid-deepc bench --out runs/bench

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache .hypothesis .mypy_cache .import_linter_cache
