# flightstack: the two commands a new user runs first are `make run` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-long bench lint clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/flightstack run missions/default.yaml --log runs/default.csv --report runs/default_report

test: $(STAMP)
	$(BIN)/python -m pytest -q -p no:cacheprovider

test-long: $(STAMP)
	$(BIN)/python -m pytest -q -p no:cacheprovider -m "long or not long"

bench: $(STAMP)
	$(BIN)/flightstack bench --markdown docs/benchmarks.md

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy flightstack drivers sim_backend

clean:
	rm -rf $(VENV) runs build *.egg-info
