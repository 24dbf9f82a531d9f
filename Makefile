# kneetune command runner. `make help` lists the targets; CI runs `make test`.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
HOST ?= 127.0.0.1
PORT ?= 8000

.DEFAULT_GOAL := help
.PHONY: help venv run demo test test-fast lint format typecheck bench chromium clean device-emulator \
	docker-check

help: ## list the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "}; {printf "  %-16s %s\n", $$1, $$2}'

$(STAMP): requirements.lock pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	@# the project itself is put on sys.path by a .pth file (no build step, no wheel needed)
	$(PY) -c "import os, sysconfig; open(os.path.join(sysconfig.get_paths()['purelib'], 'kneetune.pth'), 'w').write(os.getcwd() + '\\n')"
	@touch $(STAMP)

venv: $(STAMP) ## create .venv from requirements.lock when missing or stale

chromium: ## install Debian's chromium for the browser tests when missing
	@command -v chromium >/dev/null 2>&1 || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }
	@chromium --version

run: $(STAMP) ## start the dashboard with the simulated patient on http://127.0.0.1:8000
	$(PY) -m server serve --host $(HOST) --port $(PORT)

demo: $(STAMP) ## headless demo: a full tuning session against the sim
	$(PY) -m app demo

device-emulator: $(STAMP) ## run the MuJoCo walker behind the device protocol
	$(PY) -m app device-emulator

lint: $(STAMP) ## ruff lint and format check, hadolint on the Dockerfile
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(VENV)/bin/hadolint Dockerfile

format: $(STAMP) ## apply ruff formatting and autofixes
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

typecheck: $(STAMP) ## mypy on tuner, plant, sim, app, server and .ci
	$(PY) -m mypy

test: $(STAMP) chromium lint typecheck docker-check ## lint, typecheck, the image and the whole suite
	$(PY) -m pytest -q

test-fast: $(STAMP) ## the suite without slow and browser tests
	$(PY) -m pytest -q -m "not slow and not browser"

docker-check: ## as root: build the Dockerfile on a local Debian base and run the image
	$(PYTHON) .ci/docker_check.py --json test-artifacts/docker-check.json

bench: $(STAMP) ## run benchmarks; figures go to benchmarks/results/latest.json and .md
	$(PY) -m benchmarks

clean: ## remove the virtual environment and caches
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache
