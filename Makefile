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

test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow" $(PYTEST_ARGS)

test-all: $(STAMP)
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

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
