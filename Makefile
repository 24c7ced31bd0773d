# The two set-up commands of README.md. Each builds its virtual environment from nothing.
#   make run   - set up and run the simulated robot (`robotd sim`, the embedded default)
#   make test  - set up (Debian packages too, where we may) and pass the whole test suite
# .ci/run calls `make test`.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
ARGS   ?=

.PHONY: run test lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Stamps record which extras are installed, redone when pyproject.toml changes.
$(VENV)/.stamp-run: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(VENV)/.stamp-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev,train]'
	touch $@ $(VENV)/.stamp-run

run: $(VENV)/.stamp-run
	$(BIN)/robotd sim $(ARGS)

test: $(VENV)/.stamp-test
	scripts/install-system-deps.sh
	$(BIN)/ruff check .
	$(BIN)/mypy
	scripts/run-tests.sh $(BIN)/python $(ARGS)

bench: $(VENV)/.stamp-test
	$(BIN)/robotd bench $(ARGS)

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
