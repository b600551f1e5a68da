# Entry points for a fresh machine: `make demo` (the product), `make paper` (the paper's CNN) and `make test`.
# They install from requirements/lock.txt (every package of every extra pinned with hashes); `make lock` refreshes it.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
DEMO_OUT ?= runs/demo
PAPER_OUT ?= runs/paper
# the tools that write and install the lock are pinned too, so a new machine resolves nothing on its own
PIP_VERSION       := 25.3
PIP_TOOLS_VERSION := 7.5.2
LOCK_VENV         ?= .venv-lock
# the folder that holds the locked wheels PyPI does not serve (torch's CPU build, from download.pytorch.org/whl/cpu);
# the default is where the project's build machines keep it
LOCAL_WHEELS ?= /opt/wheels

.PHONY: install system-deps demo paper test lint typecheck unit lock clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q pip==$(PIP_VERSION)

# --no-deps + --require-hashes: exactly the locked files, nothing resolved on the day; the project itself last.
# --no-cache-dir: a cached copy of every wheel would double the disk the install needs (CI ran out once).
$(VENV)/.installed: requirements/lock.txt pyproject.toml | $(BIN)/python
	$(PYTHON) scripts/lockfile.py wheels $(LOCAL_WHEELS)
	$(BIN)/pip install -q --no-cache-dir --require-hashes --no-deps --find-links $(LOCAL_WHEELS) -r requirements/lock.txt
	$(BIN)/pip install -q --no-deps --no-build-isolation -e .
	$(BIN)/pip check
	$(PYTHON) scripts/lockfile.py check $(BIN)/python
	touch $@

system-deps:
	scripts/system-deps.sh

# link-ros.sh is idempotent and quick: run it every time, so ROS installed after the venv is picked up.
install: system-deps $(VENV)/.installed
	@scripts/link-ros.sh $(BIN)/python

lock:
	$(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/pip install -q pip==$(PIP_VERSION) pip-tools==$(PIP_TOOLS_VERSION)
	$(PYTHON) scripts/lockfile.py wheels $(LOCAL_WHEELS)  # without the CPU wheel pip-compile would pick the CUDA build
	PIP_FIND_LINKS=$(LOCAL_WHEELS) $(PYTHON) scripts/lockfile.py refresh $(LOCK_VENV)/bin/pip-compile $(PACKAGES)

# the product: render a short drive, select with the shipped default, SLAM + odometry fusion, report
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
	$(BIN)/ruff check src tests experiments scripts

typecheck: install
	$(BIN)/mypy src
	$(BIN)/mypy experiments

unit: install
	$(BIN)/python -m pytest -q

test: lint typecheck unit

clean:
	rm -rf $(VENV) $(LOCK_VENV) .pytest_cache .mypy_cache .ruff_cache
