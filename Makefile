# ropose: `make repro` runs the pipeline (default profile), `make test` runs the tests.
# Both create the project virtualenv (.venv) and install what they need first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
export PATH := $(abspath $(VENV))/bin:$(PATH)
export MLFLOW_DISABLE_TELEMETRY := true

.PHONY: help install repro test test-fast lint bench ui params clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-10s %s\n", $$1, $$2}'

install: $(VENV)/.installed  ## create .venv and install ropose with its pinned tools

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	# ByteTrack (supervision) and HOTA (trackeval), the tracking benchmark's references: both ask for the GUI
	# opencv-python, unpinned, which would overwrite the headless OpenCV above (the same cv2 module) with the
	# newest release; their other needs are in pyproject.toml or come with it (tabulate, pillow)
	$(PY) -m pip install -q --no-deps supervision==0.26.1 trackeval==1.3.0
	touch $@

repro: install  ## run the whole DVC pipeline on params.yaml (the default profile)
	dvc repro

test: install  ## the whole test suite, as CI runs it (includes dvc repro of the DAG on the ci profile)
	$(PY) -m pytest -q

test-fast: install  ## the suite without the tests marked slow, for development
	$(PY) -m pytest -q -m "not slow"

lint: install  ## ruff
	$(VENV)/bin/ruff check .

bench: install  ## benchmarks (print measured ratios)
	$(PY) -m benchmarks.bench_sim --out reports/bench/sim.md

params: install  ## recompose params.yaml from params/ (PROFILE=default|ci|full)
	ropose compose --profile $(or $(PROFILE),default)

# Runs store artifact paths relative to the repo root (pipeline/tracking.py), so the UI must run here;
# experiments created in the UI get mlflow-artifacts:/ URIs, served from mlartifacts/ as well.
ui: install  ## the MLflow UI on http://127.0.0.1:5000 (prints the link to the experiment's runs)
	@$(PY) -c "from pathlib import Path; from pipeline.tracking import ui_url; print('MLflow UI:', ui_url(Path.cwd()))"
	mlflow ui --backend-store-uri sqlite:///$(abspath mlflow.db) --artifacts-destination $(abspath mlartifacts) \
		--host 127.0.0.1 --port 5000

clean:  ## remove caches (not data, models or the MLflow store)
	rm -rf .pytest_cache .ruff_cache
