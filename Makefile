# The two commands a newcomer types: `make tour` and `make test`.
# Each creates .venv with Python 3.11 and installs the pinned dependencies (constraints.txt)
# itself: the tour needs only the run-time set, the tests add the development tools.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt
RUN    := $(VENV)/.installed-run
DEV    := $(VENV)/.installed-dev

.PHONY: tour test test-slow test-all lint bench clean

$(RUN): pyproject.toml constraints.txt
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found; install Python 3.11 or run 'make PYTHON=python3 ...'"; exit 1; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) -e ".[urdf]"
	@touch $(RUN)

$(DEV): $(RUN)
	$(PIP) -e ".[dev]"
	@touch $(DEV)

tour: $(RUN)
	$(BIN)/roboctrl tour --out report

test: $(DEV)
	$(BIN)/python -m pytest -m "not slow" src tests

test-slow: $(DEV)
	$(BIN)/python -m pytest -m slow src tests

test-all: $(DEV)
	$(BIN)/python -m pytest src tests

lint: $(DEV)
	$(BIN)/ruff check src tests benchmarks

bench: $(DEV)
	@for f in benchmarks/bench_*.py; do echo "== $$f"; $(BIN)/python $$f; done

clean:
	rm -rf $(VENV) report .pytest_cache
