# Two entry points for a fresh machine (README): `make run` and `make test`.
# Both install what is missing first (system Vulkan/Mesa packages, the venv) via scripts/setup.sh.
VENV ?= .venv
PY := $(VENV)/bin/python
RUN ?= runs/demo

.PHONY: setup run test lint
setup:
	bash scripts/setup.sh

# The main job: the smoke pipeline (collect -> train-policy -> train-critic -> rollouts -> refit-critic;
# finished stages are skipped on a rerun), then the viser page on 127.0.0.1:$(PORT) (ssh -L $(PORT):localhost:$(PORT)).
PORT ?= 8080
run: setup
	$(VENV)/bin/workbench pipeline --run-dir $(RUN) --scale smoke
	$(VENV)/bin/workbench serve --run-dir $(RUN) --port $(PORT)

# The suite in one process per core (pytest-xdist; a test file stays on one worker, so its
# module fixtures are built once), the slowest modules first (tests/conftest.py's order; xdist would
# otherwise order them by their number of tests and start the longest last), the 15 slowest tests
# listed at the end.
test: setup
	$(PY) -m pytest -q -x -n auto --dist loadfile --no-loadscope-reorder --durations=15 tests

# Style: ruff's lint and its format check (configured in pyproject.toml); .ci/run runs it first.
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
