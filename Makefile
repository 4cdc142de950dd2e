# AVNav Lab. `make run` and `make test` install what they need on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test run lint format bench clean

setup: $(STAMP)

# torch first, from the CPU build on this machine's disk: asking pip for torch any other way
# pulls a multi-GB CUDA build. The project's range (torch<2.15) then accepts it as installed.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# PostgreSQL for the store tests comes from Debian (installed once if missing, as root).
test: setup
	scripts/ensure-test-services.sh
	$(BIN)/python -m pytest -q

# Until the dashboard lands: one episode each of a random and a shortest-path agent.
run: setup
	$(BIN)/avnav sim demo --dataset replica-like --out demo

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: setup
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: setup
	$(BIN)/python benchmarks/bench_sim.py

clean:
	rm -rf $(VENV) demo .pytest_cache .ruff_cache
