# Entry points for a fresh machine: `make demo` (the product), `make paper` (the paper's CNN) and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
EXTRAS ?= dev,onnx,dask,synth,slam,video,gtsam,rerun
DEMO_OUT ?= runs/demo
PAPER_OUT ?= runs/paper

# the product: render a short drive, select with the shipped default, SLAM + odometry fusion, report
.PHONY: install system-deps demo paper test lint typecheck unit bench clean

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

# the paper's pipeline on synthetic data: render, label, train the light CNN, evaluate it against the cheap scores
# (docs/training.md: on these data it does NOT beat a FAST count; the shipped selector is features-mlp)
paper: install
	$(BIN)/mucaslam synth $(PAPER_OUT)/data --preset demo
	$(BIN)/mucaslam label $(PAPER_OUT)/data
	$(BIN)/mucaslam train $(PAPER_OUT)/data --preset tiny-cnn --out $(PAPER_OUT)/train --epochs 4 --frame-stride 2 \
		--suggest-threshold
	$(BIN)/mucaslam evaluate $(PAPER_OUT)/train --out $(PAPER_OUT)/eval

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
