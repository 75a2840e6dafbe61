# The README's commands. Everything runs from the pinned virtual environment in .venv, which is
# (re)installed only when requirements*.txt, setup.py or setup.cfg change.

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := test

VENV        := .venv
VENV_BIN    := $(VENV)/bin
VENV_PY     := $(VENV_BIN)/python
STAMP       := $(VENV)/.stamp
# px4_msgs (interfaces/px4_msgs) built into the venv: interfaces/build_px4_msgs.sh
PX4_STAMP   := $(VENV)/.px4_msgs_stamp
PX4_SOURCES := $(wildcard interfaces/px4_msgs/msg/*.msg) interfaces/px4_msgs/CMakeLists.txt \
               interfaces/px4_msgs/package.xml interfaces/build_px4_msgs.sh
PIP_VERSION := 26.3
# Interpreter used to create the venv; it must be CPython 3.11.
PYTHON      ?= $(shell command -v python3.11 2>/dev/null || command -v python3 2>/dev/null)

OUT         ?= out/run
# make run VEHICLES=2: one sim flies uav1, uav2, each with its controller and recorder
VEHICLES    ?= 1
PYTEST_ARGS ?=
# pytest workers (pytest-xdist): one more than cores, since a worker whose test waits on its
# ROS subprocesses (discovery, lockstep hand-offs) leaves its core idle; with one per core the
# suite kept 1.5 of 2 cores busy. PYTEST_JOBS=0 runs the suite in this process.
# --no-loadscope-reorder: the files go out in test/conftest.py's order (the longest first);
# xdist's default sends the files with the most tests first, which left the two-test mission
# file (70 s of flights) alone on one worker at the end.
PYTEST_JOBS ?= $(shell echo $$(( $$(getconf _NPROCESSORS_ONLN 2>/dev/null || echo 1) + 1 )))

.PHONY: venv test lint typecheck pytest run bench golden clean distclean

venv: $(STAMP) $(PX4_STAMP)
.venv: $(STAMP)

$(VENV_PY):
	@test -n "$(PYTHON)" || { echo "error: neither python3.11 nor python3 is on PATH" >&2; exit 1; }
	@"$(PYTHON)" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
	  || { echo "error: $(PYTHON) is $$("$(PYTHON)" --version 2>&1); Python 3.11 is required" >&2; exit 1; }
	"$(PYTHON)" -m venv $(VENV)

$(STAMP): requirements.txt requirements-dev.txt requirements-ros.txt requirements-build.txt \
          setup.py setup.cfg | $(VENV_PY)
	$(VENV_PY) -m pip install --quiet --disable-pip-version-check "pip==$(PIP_VERSION)"
	$(VENV_PY) -m pip install --quiet -r requirements-dev.txt
	$(VENV_PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@test -x $(VENV_BIN)/quadnn || { echo "error: $(VENV_BIN)/quadnn was not installed" >&2; exit 1; }
	touch $@

$(PX4_STAMP): $(STAMP) $(PX4_SOURCES)
	interfaces/build_px4_msgs.sh $(VENV)
	touch $@

test: lint typecheck pytest

lint: $(STAMP) $(PX4_STAMP)
	$(VENV_BIN)/ruff check .

typecheck: $(STAMP) $(PX4_STAMP)
	$(VENV_BIN)/mypy quadnn_core msg_bridge

pytest: $(STAMP) $(PX4_STAMP)
	$(VENV_BIN)/pytest -n $(PYTEST_JOBS) --dist loadfile --no-loadscope-reorder $(PYTEST_ARGS)

run: $(STAMP) $(PX4_STAMP)
	$(VENV_PY) -m quadnn_ros.closed_loop --scenario clelia_mass \
	  --mission params/missions/clelia.yaml --overlay params/profiles/kalman.yaml --duration 70 \
	  --out "$(OUT)" --vehicles $(VEHICLES)

# Re-record the golden bags of test/data (when a controller's behaviour changes on purpose).
golden: $(STAMP) $(PX4_STAMP)
	$(VENV_PY) -m quadnn_ros.golden --out test/data

bench: $(STAMP) $(PX4_STAMP)
	$(VENV_PY) bench/run_all.py

clean:
	rm -rf out build install log dist .mypy_cache .ruff_cache .pytest_cache .hypothesis *.egg-info
	find . -path ./$(VENV) -prune -o -type d -name __pycache__ -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
