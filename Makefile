# Two commands do all set-up on a fresh Linux machine with Python 3.11:
#   make demo   - create the venv, install, and run the main job on the built-in virtual site
#   make test   - create the venv, install, lint, type-check and run the tests
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
STATE ?= $(CURDIR)/state
export THERMOPILOT_STATE := $(STATE)
export DAGSTER_HOME := $(STATE)/dagster_home

.PHONY: lock lock-check docs demo test lint typecheck pytest ui validate bench clean-state fleet-demo fleet-ui mutation drift-demo bacnet-demo

# Every package comes from requirements.lock (exact versions and sha256 hashes, dev tools and
# pip itself included), written from pyproject.toml by `make lock`. The check runs first, with
# the interpreter that makes the venv: a pin edited without `make lock` is one line, not an
# install of yesterday's set. --no-deps: the lock is the whole set; pip check proves it.
LOCK := requirements.lock
LOCK_TOOLS := pip==26.0.1 pip-tools==7.5.3
LOCK_VENV := .venv-lock

lock-check:
	@command -v $(PYTHON) >/dev/null || { echo "need $(PYTHON) on PATH"; exit 1; }
	@$(PYTHON) tools/check_lock.py

$(STAMP): pyproject.toml $(LOCK) | lock-check
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python -m pip check
	touch $(STAMP)

# Re-resolve the lock from pyproject.toml. Versions already in the lock are kept where they
# still fit (pip-compile's rule), so a second run changes nothing; `make lock UPGRADE=1` takes
# the newest of everything. pip-tools runs in its own small venv, pinned here.
lock:
	test -x $(LOCK_VENV)/bin/pip-compile || { $(PYTHON) -m venv $(LOCK_VENV) && \
		$(LOCK_VENV)/bin/python -m pip install --quiet $(LOCK_TOOLS); }
	$(LOCK_VENV)/bin/pip-compile --quiet --extra dev --generate-hashes --allow-unsafe \
		--strip-extras --no-emit-index-url --no-emit-find-links $(if $(UPGRADE),--upgrade) \
		-o $(LOCK) pyproject.toml

$(DAGSTER_HOME)/dagster.yaml: config/dagster.yaml
	mkdir -p $(DAGSTER_HOME)
	cp config/dagster.yaml $@

demo: $(STAMP) $(DAGSTER_HOME)/dagster.yaml
	$(BIN)/thermopilot demo --json $(STATE)/demo_summary.json

# the paper's drift story on its own Dagster instance with the daemon (state/story/drift): an
# undeclared change of gains, found from the residuals, retrained by the sensor; the daemon is
# stopped and started again after the fifth daily batch
drift-demo: $(STAMP)
	$(BIN)/thermopilot story drift --restart-after 5 --json $(STATE)/story/drift.json --page $(STATE)/story/drift-story.md

# the demo's bundle (run `make demo` first) over BACnet/IP on loopback against the virtual BMS,
# two simulated days at two steps a second, and the same days in process: latency and KPI gap
bacnet-demo: $(STAMP)
	$(BIN)/python benchmarks/bench_serve.py --json $(STATE)/bench_serve.json

# three virtual buildings in different climates, each a partition, on a PostgreSQL cluster
# (state/postgres, kept) behind Dagster and `mlflow server`; the daemon runs two sites at a time
fleet-demo: $(STAMP)
	$(BIN)/thermopilot fleet demo --backend postgres --sites 3 --json $(STATE)/fleet_demo.json

# the Dagster UI (with its daemon) and MLflow on the fleet demo's Postgres state
fleet-ui: $(STAMP)
	$(BIN)/thermopilot fleet ui --backend postgres

lint: $(STAMP)
	$(BIN)/ruff check pipeline tests benchmarks tools docs/hooks
	$(BIN)/ruff format --check pipeline tests benchmarks tools docs/hooks

# the documentation site; --strict: a broken link, a missing page or a bad reference fails
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

typecheck: $(STAMP)
	$(BIN)/mypy pipeline

pytest: $(STAMP) $(DAGSTER_HOME)/dagster.yaml
	$(BIN)/python -m pytest -q --durations=25

test: lock-check lint typecheck docs pytest

validate: $(STAMP) $(DAGSTER_HOME)/dagster.yaml
	$(BIN)/dagster definitions validate -w workspace.yaml

# the Dagster UI with its daemon (sensors, schedules) and the MLflow UI, both on localhost
ui: $(STAMP) $(DAGSTER_HOME)/dagster.yaml
	@$(BIN)/python -m pipeline.services.ports 5000:"MLflow UI" 3000:"Dagster UI"
	mkdir -p $(STATE)/mlflow/artifacts
	$(BIN)/mlflow ui --host 127.0.0.1 --port 5000 --backend-store-uri sqlite:///$(STATE)/mlflow/mlflow.db --default-artifact-root $(STATE)/mlflow/artifacts & \
	trap "kill $$!" EXIT; $(BIN)/dagster dev -h 127.0.0.1 -p 3000 -w workspace.yaml

mlflow-ui: $(STAMP)
	@$(BIN)/python -m pipeline.services.ports 5000:"MLflow UI"
	$(BIN)/mlflow ui --host 127.0.0.1 --port 5000 --backend-store-uri sqlite:///$(STATE)/mlflow/mlflow.db --default-artifact-root $(STATE)/mlflow/artifacts

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# Mutation testing of the modules that decide what ships or what is counted (pyproject's
# [tool.mutmut]); not part of `make test`. The shield's test bundle is made once per run.
# One OpenMP thread: mutmut forks each mutant's test run from a process whose torch already
# started its thread pool, and a forked child then waits for those threads forever (measured:
# the shield's equivalent mutants "timed out" at 0 s of CPU; with one thread they survive).
mutation: $(STAMP)
	rm -rf mutants $(STATE)/mutation-cache && mkdir -p $(STATE)/mutation-cache
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 THERMOPILOT_TEST_CACHE=$(STATE)/mutation-cache $(BIN)/mutmut run
	$(BIN)/python tools/mutation_report.py --json $(STATE)/mutation.json

clean-state:
	rm -rf $(STATE)
