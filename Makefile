# Two commands on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
RUN_ARGS ?=

.PHONY: run test bench test-ray clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Re-install only when the project description changes; then compile the search core once
# (Numba caches it on disk), so the first mission starts at once.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	$(BIN)/python -m stmcts.planners.core
	touch $@

$(TEST_STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(BIN)/python -m stmcts.planners.core
	touch $@ $(STAMP)

run: $(STAMP)
	$(BIN)/stmcts run $(RUN_ARGS)

test: $(TEST_STAMP)
	$(BIN)/python -m pytest

bench: $(TEST_STAMP)
	$(BIN)/python scripts/bench.py $(BENCH_ARGS)

# Ray is heavy (~400 MB) and pins old cloudpickle/joblib: its own environment, not in `make test`.
.venv-ray/.installed: pyproject.toml
	$(PYTHON) -m venv .venv-ray
	.venv-ray/bin/python -m pip install --quiet --upgrade pip
	.venv-ray/bin/python -m pip install --quiet -e '.[ray]'
	touch $@

test-ray: .venv-ray/.installed
	scripts/test_ray.sh

clean:
	rm -rf $(VENV) .venv-ray build *.egg-info
