# Every target does its own set-up: a fresh clone needs only Python >= 3.11, pip and make.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-all lint bench reproduce clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet "torch==2.13.0"
	$(PY) -m pip install --quiet -e ".[train,plot,dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/vibrobot demo --out out/demo

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q

test-all: $(STAMP)
	$(PY) -m pytest -q -m "slow or not slow"

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) scripts/bench_dynamics.py

reproduce: $(STAMP)
	$(VENV)/bin/vibrobot reproduce --out out/reproduce

clean:
	rm -rf $(VENV) out build *.egg-info
