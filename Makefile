# Two entry points for a fresh machine with Python 3.11 and pip:
#   make demo   -> sets up .venv and writes the paper's Figure 3 into figures/
#   make test   -> sets up .venv and runs the test suite
# and one for CI and reviewers:
#   make lint   -> ruff (lint and format), mypy on src/, and the import layers (lint-imports)
#   make docs   -> the documentation site into site/ (mkdocs build --strict: broken links fail)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
DOCS_STAMP := $(VENV)/.docs-stamp

.PHONY: demo test test-fast lint docs bench clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[test,lint]"
	$(BIN)/python -m compileall -q src  # bytecode for the editable install, also where PYTHONDONTWRITEBYTECODE is set
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/vtolpc figure3 --out-dir figures

test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n auto -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check src tests
	$(BIN)/ruff format --check src tests
	$(BIN)/mypy src
	PYTHONPATH=src $(BIN)/lint-imports  # this checkout's src, whatever the venv's editable install points at

$(DOCS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[docs]"
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	$(BIN)/mkdocs build --strict

bench: $(STAMP)
	$(BIN)/vtolpc bench

clean:
	rm -rf $(VENV) site figures laws compare verify .pytest_cache .hypothesis .mypy_cache .ruff_cache .import_linter_cache
