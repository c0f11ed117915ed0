# Two entry points for a fresh machine with Python 3.11 and pip:
#   make demo   -> sets up .venv and writes the paper's Figure 3 into figures/
#   make test   -> sets up .venv and runs the test suite
# and one for CI and reviewers:
#   make lint   -> ruff (lint and format), mypy on src/, and the import layers (lint-imports)
#   make docs   -> the documentation site into site/ (mkdocs build --strict: broken links fail)
#   make mutants        -> every mutant of the control and simulation core (hours on 2 cores)
#   make mutants-sample -> a seeded random sample of them (N=200 SEED=20140901), score and interval
#   make mutants-coverage -> the lines and branches of those modules that their fast tests never run
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
DOCS_STAMP := $(VENV)/.docs-stamp
MUTATION_STAMP := $(VENV)/.mutation-stamp
N    ?= 200
SEED ?= 20140901

.PHONY: demo test test-all lint docs bench clean mutants mutants-sample mutants-report mutants-coverage

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[test,lint]"
	$(BIN)/python -m compileall -q src  # bytecode for the editable install, also where PYTHONDONTWRITEBYTECODE is set
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/vtolpc figure3 --out-dir figures

# The suite CI runs: every test but those marked slow, one test file per worker at a time (a
# file's compiled simulators are then built once). test-all adds the slow ones.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist loadfile -m "not slow"

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist loadfile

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

$(MUTATION_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[test,mutation]"
	touch $(MUTATION_STAMP)

# Mutation testing (docs/testing.md): one fresh interpreter per mutant, on a scratch copy in .mutants/.
# A later run resumes the session; pass ARGS=--fresh to start over.
mutants: $(MUTATION_STAMP)
	nice -n 10 $(BIN)/python tools/mutants.py run $(ARGS)
	$(BIN)/python tools/mutants.py report

mutants-sample: $(MUTATION_STAMP)
	nice -n 10 $(BIN)/python tools/mutants.py run --sample $(N) --seed $(SEED) $(ARGS)
	$(BIN)/python tools/mutants.py report

mutants-report: $(MUTATION_STAMP)
	$(BIN)/python tools/mutants.py report --survivors

mutants-coverage: $(MUTATION_STAMP)
	$(BIN)/python tools/mutants.py coverage

bench: $(STAMP)
	$(BIN)/vtolpc bench

clean:
	rm -rf $(VENV) .mutants site figures laws compare verify .pytest_cache .hypothesis .mypy_cache .ruff_cache .import_linter_cache
