# `make run`: a whole simulated mission on the embedded defaults.  `make test`: everything CI runs.
# Both bootstrap .venv (created, or refreshed when pyproject.toml, setup.py or a C extension changes).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-faults test-trials venv apt firmware lint bench clean

$(STAMP): pyproject.toml setup.py services/robot_agent/planning/_astar.c services/sim/_drive.c shared/_cells.c \
		services/robot_agent/control/_track.c shared/cbuf.h
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	@touch $@

venv: $(STAMP)

run: $(STAMP)
	$(BIN)/swarm up

apt:
	bash scripts/ensure-apt.sh

firmware: apt
	$(MAKE) -C firmware all

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP) apt firmware
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

test-faults: $(STAMP) apt firmware
	$(BIN)/python -m pytest -m "faults or not faults" tests/system

test-trials: $(STAMP)
	$(BIN)/python -m pytest -s -m trials tests/integration/test_sweep_quality.py

bench: $(STAMP)
	$(BIN)/swarm bench

clean:
	rm -rf $(VENV) firmware/build .pytest_cache
