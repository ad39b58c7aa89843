# The two set-up commands of the README: `make test` and `make demo`.
SHELL := /bin/bash
PYTHON ?= python3.12
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MENAGERIE_ROOT ?= $(abspath ../shared/menagerie)
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: venv test lint typecheck pytest demo app benchmarks clean

venv: $(STAMP)

# cv2: mediapipe pulls opencv-contrib-python next to our opencv-python-headless and
# both own the cv2/ folder; we reinstall the headless wheel last so its cv2 wins
# (no Qt/GUI libraries, which a server has no use for). See README.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q -U pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	$(BIN)/python -m pip install -q --force-reinstall --no-deps \
		"opencv-python-headless==$$($(BIN)/python -m pip show opencv-python-headless | sed -n 's/^Version: //p')"
	touch $@

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/pyright

pytest: $(STAMP)
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

test: lint typecheck pytest

demo: $(STAMP)
	$(BIN)/r2r2r demo

app: $(STAMP)
	$(BIN)/r2r2r app

benchmarks: $(STAMP)
	for b in benchmarks/*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
