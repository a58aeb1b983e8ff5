# Two commands from a bare machine with Python 3.11 and pip:
#   make run    the main job on the built-in scenario
#   make test   the test suite
# Both install the versions in constraints.txt (known to pass); `make test-latest` runs the
# suite on the newest versions the registry has, and `make lock` then pins those.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
LATEST := .venv-latest
EXTRAS := test,campaigns,pylon

.PHONY: run test test-fast test-not-slow test-latest lock lint bench figures clean

$(STAMP): pyproject.toml constraints.txt scripts/install_peers.sh
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt -e ".[$(EXTRAS)]"
	bash scripts/install_peers.sh $(BIN) constraints.txt
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/irtrack-run

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/pytest -q

# The edit-test loop: a smoke of every package, the tests marked neither slow nor medium.
test-fast: $(STAMP)
	$(BIN)/pytest -q -m "not slow and not medium"

# Everything but the long end-to-end runs (what each engineer runs before landing).
test-not-slow: $(STAMP)
	$(BIN)/pytest -q -m "not slow"

# The suite on the newest releases (no constraints), in its own environment: an upgrade that
# breaks something is seen here, on purpose. Then `make lock` pins what passed.
test-latest:
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/pip install -q --upgrade pip
	$(LATEST)/bin/pip install -q --upgrade -e ".[$(EXTRAS)]"
	bash scripts/install_peers.sh $(LATEST)/bin
	$(LATEST)/bin/ruff check .
	$(LATEST)/bin/pytest -q

lock:
	@test -x $(LATEST)/bin/pip || { echo "no $(LATEST): run make test-latest first"; exit 2; }
	{ sed -n '1,3p' constraints.txt; $(LATEST)/bin/pip freeze --exclude-editable \
	  | grep -v '^-e' | sort -f; } > constraints.txt.new && mv constraints.txt.new constraints.txt

figures: $(STAMP)
	$(BIN)/python scripts/figures.py

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) $(LATEST)
