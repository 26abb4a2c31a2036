# Every target is a one-line call into Python; without make, run the same commands
# (after `python3 -m venv .venv && .venv/bin/pip install -e '.[test]'`).
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
PYTHON := $(BIN)/python

.PHONY: install install-test reproduce test test-fast derive check-generated check bench c-loop clean

$(PYTHON):
	$(PY) -m venv $(VENV)

$(VENV)/.installed-run: pyproject.toml | $(PYTHON)
	$(PYTHON) -m pip install -q -e . && touch $@

$(VENV)/.installed-test: pyproject.toml | $(PYTHON)
	$(PYTHON) -m pip install -q -e '.[test]' && touch $@ $(VENV)/.installed-run

install: $(VENV)/.installed-run

install-test: $(VENV)/.installed-test

reproduce: $(VENV)/.installed-run
	$(BIN)/slipwmr reproduce --out results/reproduce

test: $(VENV)/.installed-test
	$(PYTHON) -m pytest

test-fast: $(VENV)/.installed-test
	$(PYTHON) -m pytest -m "not slow"

derive: $(VENV)/.installed-test
	$(PYTHON) -m derive

check-generated: $(VENV)/.installed-test
	$(PYTHON) -m derive --check

check: $(VENV)/.installed-test
	$(PYTHON) -m derive check

bench: $(VENV)/.installed-test
	$(PYTHON) -m benchmarks.bench --json results/bench.json
	$(PYTHON) -m benchmarks.nmpc --json results/bench_nmpc.json

# the Sec. 4.2 turning loop in C on the generated step API (no Python): examples/c
c-loop:
	$(MAKE) -C examples/c run

clean:
	rm -rf $(VENV) results .pytest_cache
	$(MAKE) -C examples/c clean
