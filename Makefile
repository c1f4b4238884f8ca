# ropose: `make repro` runs the pipeline (default profile), `make test` runs the tests.
# Both create the project virtualenv (.venv) and install what they need first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
export PATH := $(abspath $(VENV))/bin:$(PATH)
export MLFLOW_DISABLE_TELEMETRY := true

.PHONY: help install repro test test-all lint bench ui params clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-10s %s\n", $$1, $$2}'

install: $(VENV)/.installed  ## create .venv and install ropose with its pinned tools

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	touch $@

repro: install  ## run the whole DVC pipeline on params.yaml (the default profile)
	dvc repro

test: install  ## the test suite (quick; includes dvc repro of the DAG on the ci profile)
	$(PY) -m pytest -q

test-all: install  ## every test, slow ones included
	$(PY) -m pytest -q -m ""

lint: install  ## ruff
	$(VENV)/bin/ruff check .

bench: install  ## benchmarks (print measured ratios)
	$(PY) -m benchmarks.bench_sim --out reports/bench/sim.md

params: install  ## recompose params.yaml from params/ (PROFILE=default|ci|full)
	ropose compose --profile $(or $(PROFILE),default)

ui: install  ## the MLflow UI on http://127.0.0.1:5000
	mlflow ui --backend-store-uri sqlite:///$(abspath mlflow.db) --host 127.0.0.1 --port 5000

clean:  ## remove caches (not data, models or the MLflow store)
	rm -rf .pytest_cache .ruff_cache
