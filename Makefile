# Two entry points for a fresh machine: `make demo` and `make test` (see README).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
EXTRAS ?= dev,onnx,dask,synth,slam,video,gtsam,rerun
DEMO_OUT ?= runs/demo

.PHONY: install system-deps demo test lint typecheck unit bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e ".[$(EXTRAS)]"
	touch $@

system-deps:
	scripts/system-deps.sh

# link-ros.sh is idempotent and quick: run it every time, so ROS installed after the venv is picked up.
install: system-deps $(VENV)/.installed
	@scripts/link-ros.sh $(BIN)/python

demo: install
	$(BIN)/mucaslam demo --out $(DEMO_OUT)

lint: install
	$(BIN)/ruff check src tests experiments

typecheck: install
	$(BIN)/mypy src
	$(BIN)/mypy experiments

unit: install
	$(BIN)/python -m pytest -q

test: lint typecheck unit

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
