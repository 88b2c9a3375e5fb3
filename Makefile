# The two commands are `make demo` and `make test`; both set the tree up first when needed.
# `make setup` alone is idempotent and takes about a second on a set-up tree.
SHELL := /bin/bash
.DEFAULT_GOAL := help

# Per-test timeout in seconds (pytest-timeout); a test may ask for more with
# @pytest.mark.timeout(N). PYTEST_ARGS passes anything else, e.g. PYTEST_ARGS='-k msgs -x';
# naming test files there (PYTEST_ARGS='tests/test_x.py -x') runs only those.
# PYTEST_WORKERS: pytest-xdist processes, 2 for the whole suite (one per core of the machine
# the suite is sized for; most tests wait on real-time runs, so two overlap well), 0 (in this
# process, as before) when files are named; --dist loadfile keeps each file on one worker, so
# a module's fixture (one demo for several tests, one lab package installed into the venv)
# runs once and never beside a copy of itself.
PYTEST_TIMEOUT ?= 300
PYTEST_ARGS ?=
PYTEST_WORKERS ?= $(if $(filter tests/%,$(PYTEST_ARGS)),0,2)

.PHONY: help setup test demo clean distclean

help:
	@echo "make demo       set up if needed, then a full run: ./capsule demo"
	@echo "make test       set up if needed, then the test suite (pytest tests/)"
	@echo "make setup      venv + pinned packages + colcon build of ros2_ws (idempotent)"
	@echo "make clean      remove ros2_ws/build, install, log (next setup rebuilds)"
	@echo "make distclean  clean, and remove the venv and caches"

setup:
	@tools/setup.sh

# the upstream ros2cli/launch for tests/test_ros2cli.py, installed once before the suite starts
# (as the venv is), not inside a test's time; exit 3: their sources are not here (those tests skip)
test: setup
	@tools_rc=0; tests/ros2_tools/install.sh >/dev/null || tools_rc=$$?; \
	  [ $$tools_rc = 0 ] || [ $$tools_rc = 3 ] || { echo "make test: tests/ros2_tools/install.sh failed (exit $$tools_rc)" >&2; exit 1; }
	@source tools/env.sh && cd "$$CAPSULE_ROOT" && \
	  python -m pytest $(if $(filter tests/%,$(PYTEST_ARGS)),,tests) -o timeout=$(PYTEST_TIMEOUT) \
	    $(if $(filter-out 0,$(PYTEST_WORKERS)),-n $(PYTEST_WORKERS) --dist loadfile) $(PYTEST_ARGS)

demo: setup
	@./capsule demo

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log

distclean: clean
	rm -rf .venv .cache .pytest_cache
