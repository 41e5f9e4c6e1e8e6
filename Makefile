# make demo: set up .venv, then run the main job on the bundled fixtures.
# make test: set up .venv, then run the test suite but the long sweeps (marked slow).
# make test-all: the whole suite, long sweeps included.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO := demo-out

.PHONY: demo test test-all bench setup clean

$(STAMP): pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,bench]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	@bash bench/demo.sh $(BIN) $(DEMO)

# One worker per core (pytest-xdist), a test file per worker at a time so that its
# module fixtures are built once; PYTEST_WORKERS=0 runs in one process.
PYTEST_WORKERS ?= auto
XDIST := -n $(PYTEST_WORKERS) --dist loadfile

test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow" $(XDIST) $(PYTEST_ARGS)

test-all: $(STAMP)
	$(BIN)/python -m pytest -q $(XDIST) $(PYTEST_ARGS)

# Every benchmark, one after another (the phrase-query one builds a 1M-frame archive).
bench: $(STAMP)
	$(BIN)/python bench/bench_read.py
	$(BIN)/python bench/bench_spectra.py
	$(BIN)/python bench/bench_ingest.py
	$(BIN)/python bench/motif_eval.py
	$(BIN)/python bench/bench_query.py
	$(BIN)/python bench/bench_splice.py
	$(BIN)/python bench/bench_web.py
	$(BIN)/python bench/reliability.py

clean:
	rm -rf $(VENV) $(DEMO) build *.egg-info
