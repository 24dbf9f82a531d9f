# kneetune command runner. `make help` lists the targets; CI runs `make test`.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
HOST ?= 127.0.0.1
PORT ?= 8000
DOCKER_CHECK ?= 1
# Reachability labels of the 48 benchmark patients (python -m benchmarks.reach_labels): make
# bench reports reachable and unreachable patients apart; LABELS= runs without them.
LABELS ?= benchmarks/results/reach_labels_seed0.jsonl
# The OSL device agent: its own program and venv (opensourceleg pins numpy < 2), its own lock.
OSL_DIR := agents/osl
OSL_VENV := $(OSL_DIR)/.venv
OSL_PY := $(OSL_VENV)/bin/python
OSL_STAMP := $(OSL_VENV)/.installed
OSL_PORT ?= 8765
OSL_KEY ?= osl-offline-key
# The front end's static check: the TypeScript compiler pinned by .ci/js/package-lock.json,
# installed into .ci/js/node_modules (Debian's nodejs and npm when node is missing).
JS_DIR := .ci/js
JS_STAMP := $(JS_DIR)/node_modules/.installed

.DEFAULT_GOAL := help
.PHONY: help venv run demo test test-fast lint format typecheck jscheck bench chromium screenshots clean \
	device-emulator osl-venv osl-agent osl-test docker-check

help: ## list the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "}; {printf "  %-16s %s\n", $$1, $$2}'

$(STAMP): requirements.lock pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	@# the optional extra "ray" (python -m app cohort --ray ...): its test runs in CI, never skipped
	$(PY) -m pip install --quiet 'ray==2.60.0'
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

$(OSL_STAMP): $(OSL_DIR)/requirements.lock
	@test -x $(OSL_PY) || $(PYTHON) -m venv $(OSL_VENV)
	$(OSL_PY) -m pip install --quiet --upgrade pip
	$(OSL_PY) -m pip install --quiet -r $(OSL_DIR)/requirements.lock
	@touch $(OSL_STAMP)

osl-venv: $(OSL_STAMP) ## create agents/osl/.venv from agents/osl/requirements.lock when missing or stale

osl-agent: $(OSL_STAMP) ## start the OSL agent offline (replayed gait) on ws://127.0.0.1:8765, key osl-offline-key; audit log in agents/osl/var/log/audit.jsonl
	cd $(OSL_DIR) && .venv/bin/python -m osl_agent --offline --port $(OSL_PORT) --pairing-key $(OSL_KEY) --audit-log var/log/audit.jsonl

osl-test: $(OSL_STAMP) ## the OSL agent's own tests and type check, in its venv
	cd $(OSL_DIR) && .venv/bin/python -m pytest -q
	cd $(OSL_DIR) && .venv/bin/python -m mypy

lint: $(STAMP) jscheck ## ruff lint and format check, vulture (dead code), hadolint on the Dockerfile, jscheck
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m vulture
	$(VENV)/bin/hadolint Dockerfile

$(JS_STAMP): $(JS_DIR)/package.json $(JS_DIR)/package-lock.json
	@command -v node >/dev/null 2>&1 && command -v npm >/dev/null 2>&1 || { apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nodejs npm >/dev/null; }
	@node --version
	cd $(JS_DIR) && npm ci --no-audit --no-fund --ignore-scripts --loglevel=error
	@touch $(JS_STAMP)

jscheck: $(JS_STAMP) ## type-check static/js (JSDoc types, // @ts-check) with the pinned TypeScript compiler; emits nothing
	$(JS_DIR)/node_modules/.bin/tsc --project $(JS_DIR)/tsconfig.json

screenshots: $(STAMP) chromium ## regenerate the clinician's guide's screenshots (docs/user/img/*.png) from the real dashboard
	$(PY) docs/user/screenshots.py

format: $(STAMP) ## apply ruff formatting and autofixes
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

typecheck: $(STAMP) ## mypy on tuner, plant, sim, app, server, .ci and docs/user/screenshots.py
	$(PY) -m mypy

test: $(STAMP) chromium lint typecheck osl-test $(if $(filter 1,$(DOCKER_CHECK)),docker-check) ## lint, typecheck, the agent's tests, the image (DOCKER_CHECK=0 skips it), the whole suite
	$(PY) -m pytest -q

test-fast: $(STAMP) ## the suite without slow and browser tests
	$(PY) -m pytest -q -m "not slow and not browser"

docker-check: ## as root: build the Dockerfile on a local Debian base and run the image
	$(PYTHON) .ci/docker_check.py --json test-artifacts/docker-check.json

bench: $(STAMP) ## run benchmarks; figures go to benchmarks/results/latest.json and .md (reachable and unreachable apart by LABELS, default the seed-0 labels)
	$(PY) -m benchmarks $(if $(LABELS),--labels $(LABELS))

clean: ## remove the virtual environment and caches
	rm -rf $(VENV) $(OSL_VENV) $(JS_DIR)/node_modules .mypy_cache .ruff_cache .pytest_cache
