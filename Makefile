# Two commands on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
RUN_ARGS ?=

.PHONY: run test test-all lint bench test-ray clean constraints

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Re-install only when the project description changes; then compile the search core once
# (Numba caches it on disk), so the first mission starts at once.
$(STAMP): pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/python -m pip install --quiet -c constraints.txt -e .
	$(BIN)/python -m stmcts.planners.core
	touch $@

$(TEST_STAMP): pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	$(BIN)/python -m stmcts.planners.core
	touch $@ $(STAMP)

run: $(STAMP)
	$(BIN)/stmcts run $(RUN_ARGS)

# The tests in one process per core, a file to a process (pytest-xdist); `pytest tests/...` on its
# own runs in one process, as usual. `make test` is the everyday loop: the commands run inside
# the test process, and the tests marked slow (real processes: signals, the console script,
# launchers, the compiled cache; long missions and property searches) are left to `make test-all`,
# which runs every test and is what CI runs.
test: $(TEST_STAMP)
	$(BIN)/python -m pytest -n auto --dist loadfile -m "not slow"

test-all: $(TEST_STAMP)
	$(BIN)/python -m pytest -n auto --dist loadfile

lint: $(TEST_STAMP)
	$(BIN)/ruff check stmcts hydra_plugins tests scripts
	$(BIN)/lint-imports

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

# Re-pin the stack: the newest versions pyproject.toml allows, in a throw-away environment.
constraints:
	rm -rf .venv-pin
	$(PYTHON) -m venv .venv-pin
	.venv-pin/bin/python -m pip install --quiet --upgrade pip
	.venv-pin/bin/python -m pip install --quiet -e '.[test]'
	{ head -4 constraints.txt; .venv-pin/bin/pip freeze --exclude-editable; } > constraints.txt.new
	mv constraints.txt.new constraints.txt
	rm -rf .venv-pin

clean:
	rm -rf $(VENV) .venv-ray build *.egg-info
