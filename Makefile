# AVNav Lab. `make run` and `make test` install what they need on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup frontend types test run lint format bench clean
FRONT_STAMP := frontend/node_modules/.installed
FRONT_SOURCES := $(shell find frontend/src -type f) frontend/index.html frontend/vite.config.ts frontend/tsconfig.json

setup: $(STAMP)

# torch first, from the CPU build on this machine's disk: asking pip for torch any other way
# pulls a multi-GB CUDA build. The project's range (torch<2.15) then accepts it as installed.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The dashboard (Vite + TypeScript) is rebuilt only when its sources change.
$(FRONT_STAMP): frontend/package.json frontend/package-lock.json
	cd frontend && npm ci --no-audit --no-fund
	touch $(FRONT_STAMP)

frontend/dist/index.html: $(FRONT_STAMP) $(FRONT_SOURCES)
	cd frontend && npm run build

frontend: frontend/dist/index.html

# The dashboard's API types, generated from the API's OpenAPI document (committed; a test
# fails when they are stale): run after changing a response model in backend/api/schemas.py.
types: setup $(FRONT_STAMP)
	$(BIN)/python scripts/openapi.py > frontend/openapi.json
	cd frontend && npm run types && rm openapi.json

# PostgreSQL and Chromium for the tests come from Debian (installed once if missing, as root).
# pytest in TEST_WORKERS processes (pytest-xdist), each taking whole test files so a file's
# module fixtures (one trained run shared by its tests) are built once. Most tests wait on
# subprocesses, servers and browsers, so 2 workers help even on 2 cores (23.6 -> 13.7 min,
# docs/BENCHMARKS.md "The test suite"); TEST_WORKERS=0 runs them in this process.
TEST_WORKERS ?= 2

test: setup frontend
	scripts/ensure-test-services.sh
	cd frontend && npm test
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# The dashboard, API, 3D viewer and one worker on http://127.0.0.1:8000 (Ctrl-C stops).
run: setup frontend
	$(BIN)/avnav up

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: setup
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: setup
	$(BIN)/python benchmarks/bench_sim.py

clean:
	rm -rf $(VENV) demo .pytest_cache .ruff_cache frontend/node_modules frontend/dist test-artifacts
