# Two entry points for a fresh machine (README): `make run` and `make test`.
# Both install what is missing first (system Vulkan/Mesa packages, the venv) via scripts/setup.sh.
VENV ?= .venv
PY := $(VENV)/bin/python
RUN ?= runs/demo

.PHONY: setup run test
setup:
	bash scripts/setup.sh

# The main job: the smoke pipeline (collect -> train-policy -> train-critic -> rollouts -> refit-critic;
# finished stages are skipped on a rerun), then the viser page on 127.0.0.1:$(PORT) (ssh -L $(PORT):localhost:$(PORT)).
PORT ?= 8080
run: setup
	$(VENV)/bin/workbench pipeline --run-dir $(RUN) --scale smoke
	$(VENV)/bin/workbench serve --run-dir $(RUN) --port $(PORT)

test: setup
	$(PY) -m pytest -q -x tests
