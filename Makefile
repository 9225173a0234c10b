# The two commands a newcomer types: `make tour` and `make test`.
# Each creates .venv with Python 3.11 and installs the pinned dependencies (constraints.txt)
# itself: the tour needs only the run-time set, the tests add the development tools.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
# The installer is uv (PyPI's `uv`, pinned in constraints.txt, put into the venv by its pip):
# it installs the same pinned set as pip in a third of the time (18 s against 60 s for the
# run-time set here). It byte-compiles what it installs: imports then take a third of the
# time, also where $$PYTHONDONTWRITEBYTECODE keeps Python from writing .pyc files itself.
# uv reads PyPI (and $$SSL_CERT_FILE), not pip's configuration: a machine whose packages come
# from a mirror set in pip.conf needs UV_INDEX_URL (or UV_DEFAULT_INDEX) set to it too.
UV     := $(BIN)/uv
PIP    := $(UV) pip install --quiet --python $(BIN)/python --compile-bytecode -c constraints.txt
RUN    := $(VENV)/.installed-run
DEV    := $(VENV)/.installed-dev

.PHONY: tour test test-slow test-all lint bench bench-peers bench-peers-python bench-cpp bench-ab clean

$(RUN): pyproject.toml constraints.txt
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found; install Python 3.11 or run 'make PYTHON=python3 ...'"; exit 1; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt uv
	$(PIP) -e ".[urdf,viz]"
	@touch $(RUN)

# the examples' closed loops compiled into the cache ahead of their first run (roboctrl
# compile; again after a change of the sources, loading what is cached), and roboctrl's own
# modules byte-compiled (uv compiles what it installs, not an editable source tree)
WARM   := $(VENV)/.compiled
SOURCES := $(shell find src/roboctrl -name '*.py' 2>/dev/null)
$(WARM): $(RUN) $(SOURCES)
	$(BIN)/python -m compileall -q -j 0 src/roboctrl >/dev/null
	$(BIN)/roboctrl compile --quiet
	@touch $(WARM)

# the development tools (pyproject's dev extra, without reinstalling roboctrl, which the
# compilation is importing), installed while the examples compile
DEV_REQS = $(shell $(PYTHON) -c "import shlex, tomllib; print(' '.join(shlex.quote(r) for r in \
	tomllib.load(open('pyproject.toml', 'rb'))['project']['optional-dependencies']['dev']))")
$(DEV): $(RUN)
	$(BIN)/python -m compileall -q -j 0 src/roboctrl >/dev/null
	$(BIN)/roboctrl compile --quiet & warm=$$!; $(PIP) $(DEV_REQS) && wait $$warm
	@touch $(WARM) $(DEV)

tour: $(RUN) $(WARM)
	$(BIN)/roboctrl tour --out report

# the suite on both cores (pytest-xdist), each file in one worker (its loops compile once)
test: $(DEV) $(WARM)
	$(BIN)/python -m pytest -m "not slow" -n auto --dist loadfile src tests

test-slow: $(DEV)
	$(BIN)/python -m pytest -m slow src tests

test-all: $(DEV)
	$(BIN)/python -m pytest src tests

lint: $(DEV)
	$(BIN)/ruff check src tests benchmarks

bench: $(DEV)
	@for f in benchmarks/bench_*.py; do [ $$f = benchmarks/bench_ab.py ] && continue; \
		echo "== $$f"; OMP_NUM_THREADS=1 $(BIN)/python $$f; done

# the same scripts in their own environment, with MuJoCo, Drake and Robotics Toolbox beside
# Pinocchio (benchmarks/requirements-peers.txt; not project dependencies)
BENCH := .venv-bench
$(BENCH)/.installed: pyproject.toml constraints.txt benchmarks/requirements-peers.txt
	test -x $(BENCH)/bin/python || $(PYTHON) -m venv $(BENCH)
	$(BENCH)/bin/python -m pip install --quiet --disable-pip-version-check -c constraints.txt uv
	$(BENCH)/bin/uv pip install --quiet --python $(BENCH)/bin/python --compile-bytecode -c constraints.txt \
		-e ".[urdf]" -r benchmarks/requirements-peers.txt
	@touch $@

# every peer at its best beside roboctrl, every ratio from one run, written to
# benchmarks/RESULTS.md (benchmarks/results.py; options through PEERS, e.g. PEERS=--quick)
bench-peers: $(BENCH)/.installed bench-cpp
	OMP_NUM_THREADS=1 $(BENCH)/bin/python benchmarks/results.py $(PEERS)

# the peers driven from Python RK4 loops and their own simulators with Python callbacks
bench-peers-python: $(BENCH)/.installed
	@for f in benchmarks/bench_closed_loop.py benchmarks/bench_ur5.py; do echo "== $$f"; \
		OMP_NUM_THREADS=1 $(BENCH)/bin/python $$f; done

# the compiled peers (benchmarks/cpp: Pinocchio with the pin wheel's headers, MuJoCo's C API
# with the mujoco wheel's; g++ -O3 -march=native), built once into
# build/bench-cpp/<program>-<hash of sources and compile lines>/ (a failed build: rows say so)
bench-cpp: $(BENCH)/.installed
	-$(BENCH)/bin/python benchmarks/_cpp.py

# the working tree against a base commit (default 1ca15e0), both sides in one run
# (benchmarks/README.md); options through AB, e.g. make bench-ab AB="--base HEAD --quick"
bench-ab: $(DEV)
	OMP_NUM_THREADS=1 $(BIN)/python benchmarks/bench_ab.py $(AB)

clean:
	rm -rf $(VENV) $(BENCH) report .pytest_cache

# the documentation site (Sphinx, docs/conf.py) into build/docs; a warning is an error.
# The formulary pages' plots are docs/figures/ (the tour's figures): make docs-figures.
.PHONY: docs docs-figures
docs: $(DEV)
	$(BIN)/python -m sphinx -W --keep-going -q -b html docs build/docs
	@echo "docs: build/docs/index.html"

docs-figures: $(DEV)
	$(BIN)/python docs/_ext/formulary_figures.py
