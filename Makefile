# Two entry points for a fresh machine (README): `make run` and `make test`.
# Both install what is missing first (system Vulkan/Mesa packages, the venv) via scripts/setup.sh.
VENV ?= .venv
PY := $(VENV)/bin/python
RUN ?= runs/demo

.PHONY: setup run test
setup:
	bash scripts/setup.sh

run: setup
	$(VENV)/bin/workbench scene --layout-seed 0 --out $(RUN)/scene.png

test: setup
	$(PY) -m pytest -q -x tests
