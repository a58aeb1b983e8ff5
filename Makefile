# Two commands from a bare machine with Python 3.11 and pip:
#   make run    the main job on the built-in scenario
#   make test   the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test test-fast lint bench figures clean

$(STAMP): pyproject.toml scripts/install_peers.sh
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test,pylon]"
	bash scripts/install_peers.sh $(BIN)
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/irtrack-run

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/pytest -q

test-fast: $(STAMP)
	$(BIN)/pytest -q -m "not slow"

figures: $(STAMP)
	$(BIN)/python scripts/figures.py

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV)
