# flightstack: the two commands a new user runs first are `make run` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-long test-px4-sitl test-px4-dds bench lint build clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

# The C simulator kernel is compiled by the install; an edit to its source re-runs it (the stack
# refuses a stale build, see sim_backend/native.py).
$(STAMP): $(BIN)/python pyproject.toml setup.py sim_backend/_cplant.c
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

build: $(STAMP)

run: $(STAMP)
	$(BIN)/flightstack run missions/default.yaml --log runs/default.csv --report runs/default_report

# Two phases: the lockstep tests on every core (pytest-xdist), then the tests that pace themselves
# by the wall clock or start their own worker processes (marked `realtime` in tests/conftest.py) on
# two workers, file by file, never beside the CPU-bound lockstep flights. TEST_JOBS=0 runs phase
# one in-process; TEST_JOBS_REALTIME=0 runs phase two one test at a time.
TEST_JOBS ?= auto
TEST_JOBS_REALTIME ?= 2
test: $(STAMP)
	$(BIN)/python -m pytest -q -p no:cacheprovider -n $(TEST_JOBS) -m "not long and not realtime"
	$(BIN)/python -m pytest -q -p no:cacheprovider -n $(TEST_JOBS_REALTIME) --dist loadfile -m "realtime and not long"

test-long: $(STAMP)
	$(BIN)/python -m pytest -q -p no:cacheprovider -m "long or not long"

# Against a real PX4 v1.15 SITL: PX4_SITL_DIR=/path/to/PX4-Autopilot (docs/px4.md says how to build it)
test-px4-sitl: $(STAMP)
	@test -n "$(PX4_SITL_DIR)" || { echo "test-px4-sitl: set PX4_SITL_DIR to a PX4 v1.15 SITL build (docs/px4.md)"; exit 2; }
	PX4_SITL_DIR="$(PX4_SITL_DIR)" $(BIN)/python -m pytest -q -p no:cacheprovider -s -m px4_sitl tests/integration/px4/test_px4_sitl.py

# PX4 thrust-and-torque over uXRCE-DDS: PX4DDS_SITL_DIR=/path holding PX4-Autopilot (built with
# the DDS client) and Micro-XRCE-DDS-Agent/build (docs/px4-dds.md says how to build both)
test-px4-dds: $(STAMP)
	@test -n "$(PX4DDS_SITL_DIR)" || { echo "test-px4-dds: set PX4DDS_SITL_DIR to a PX4 DDS SITL build (docs/px4-dds.md)"; exit 2; }
	$(BIN)/python -m pip install -q -e ".[px4dds]"
	PX4DDS_SITL_DIR="$(PX4DDS_SITL_DIR)" $(BIN)/python -m pytest -q -p no:cacheprovider -s -m px4_dds tests/integration/px4dds

bench: $(STAMP)
	$(BIN)/flightstack bench --markdown docs/benchmarks.md

# The cross-plant table (flightstack/bench_peer.py): our cascade inside RotorPy beside RotorPy's
# SE3; needs the bench extra (RotorPy). About 35 flights of 60 s: tens of minutes on 2 cores.
bench-peer: $(STAMP)
	@$(BIN)/python -c "import rotorpy" 2>/dev/null || $(BIN)/python -m pip install -q -e ".[bench]"
	nice -n 10 $(BIN)/python -m flightstack.bench_peer --markdown docs/benchmarks.md

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy flightstack drivers sim_backend

clean:
	rm -rf $(VENV) runs build *.egg-info sim_backend/_cplant*.so
