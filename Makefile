# Two commands do all the set-up on a fresh machine:
#   make demo   - the main job (a simulated surveillance loop)
#   make test   - the whole test suite
# Both bootstrap .venv from nothing and are quick no-ops when it is up to date.

VENV    ?= .venv
PYTHON  ?= python3
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.activeclass-installed
DEPS    := requirements.txt setup.py setup.cfg package.xml scripts/bootstrap.sh

.PHONY: setup demo test test-fast bench clean

setup: $(STAMP)

$(STAMP): $(DEPS) $(wildcard requirements-ros.txt scripts/build_msgs.sh) $(shell find msg_defs -type f 2>/dev/null)
	PYTHON=$(PYTHON) bash scripts/bootstrap.sh $(VENV)
	@touch $@

demo: setup
	$(VENV)/bin/activeclass demo --scenario intruder

test: setup
	$(PY) -m pytest

test-fast: setup
	$(PY) -m pytest -m "not slow"

bench: setup
	$(PY) benchmarks/bench_exact.py

clean:
	rm -rf build install log .pytest_cache
