# Every target does its own set-up: a fresh clone needs only Python >= 3.11, pip and make.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# RLlib pins gymnasium==1.2.2, so it gets its own environment (scripts/rllib_ppo.py, tests/rllib).
RLLIB_VENV  := .venv-rllib
RLLIB_PY    := $(RLLIB_VENV)/bin/python
RLLIB_STAMP := $(RLLIB_VENV)/.installed

.PHONY: demo test test-all test-rllib rllib-venv lint format bench reproduce clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet "torch==2.13.0"
	$(PY) -m pip install --quiet -e ".[train,plot,dev,ray,human,stats]"
	touch $(STAMP)

# torch first, from the local CPU wheel (else pip pulls a CUDA build); the package itself keeps
# RLlib's gymnasium 1.2.2 (it needs gymnasium >= 1.1, for gymnasium.vector.AutoresetMode).
$(RLLIB_STAMP): pyproject.toml
	$(PYTHON) -m venv $(RLLIB_VENV)
	$(RLLIB_PY) -m pip install --quiet "torch==2.13.0"
	$(RLLIB_PY) -m pip install --quiet "ray[rllib]>=2.40" "gymnasium==1.2.2" "pytest>=8" -e .
	touch $(RLLIB_STAMP)

rllib-venv: $(RLLIB_STAMP)

# The main job: the paper reproduced, the exact ODE demo, and every controller (incl. the
# pretrained PPO policy) benchmarked on the exact plant.  Writes out/.
demo: $(STAMP)
	$(VENV)/bin/vibrobot reproduce --out out/reproduce
	$(VENV)/bin/vibrobot demo --out out/demo
	$(VENV)/bin/vibrobot benchmark --out out/benchmark

# The suite runs on every usable CPU (pytest-xdist), then the tests that start a local Ray
# instance on their own, one after the other (a loaded machine can time Ray's start-up out).
test: $(STAMP) $(RLLIB_STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m pytest -q -n auto --dist loadgroup -m "not slow and not ray"
	$(PY) -m pytest -q -m "ray and not slow"
	$(RLLIB_PY) -m pytest -q tests/rllib

test-rllib: $(RLLIB_STAMP)
	$(RLLIB_PY) -m pytest -q tests/rllib

test-all: $(STAMP)
	$(PY) -m pytest -q -n auto --dist loadgroup -m "slow or not slow"

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff format .

bench: $(STAMP)
	$(PY) scripts/bench_dynamics.py

reproduce: $(STAMP)
	$(VENV)/bin/vibrobot reproduce --out out/reproduce

clean:
	rm -rf $(VENV) $(RLLIB_VENV) out build *.egg-info
