# uav-soil: `make fly` installs what flying needs and flies; `make test` adds everything the
# tests need (from a fresh clone), then runs them.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# RUN_STAMP: the package and its own dependencies (fly, demo, experiment, fidelity).
# STAMP: plus the test extra, Ray and MAVProxy (tests, linters, benchmarks).
RUN_STAMP := $(VENV)/.installed-run
STAMP := $(VENV)/.installed

.PHONY: test lint typecheck pytest fly demo experiment fidelity bench broker chromium warm clean sitl-test

$(RUN_STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -e .
	$(PY) -c "import cv2, pymavlink, gymnasium, aiomqtt, numba"
	touch $(RUN_STAMP)

$(STAMP): $(RUN_STAMP)
	$(PY) -m pip install -q -e '.[test,ray]'
	# MAVProxy's wheel pulls opencv-python (which breaks opencv-python-headless) and VTK:
	# install what its router needs, then MAVProxy itself without its GUI dependencies.
	$(PY) -m pip install -q pyserial pynmeagps defusedxml
	$(PY) -m pip install -q --no-deps 'mavproxy>=1.8.70'
	$(PY) -c "import cv2, mavsdk, pymavlink, gymnasium, aiomqtt"
	touch $(STAMP)

# mosquitto for the MQTT tests: installed where we are root; elsewhere (or if apt fails) the
# tests run against an in-process amqtt broker instead (a real broker: they do not skip), so a
# failure here is said, not fatal.
broker:
	@if ! command -v mosquitto >/dev/null && [ ! -x /usr/sbin/mosquitto ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mosquitto >/dev/null) \
	      || echo "mosquitto could not be installed: MQTT tests use the amqtt fallback"; \
	  else echo "not root: MQTT tests use the amqtt fallback broker"; fi; \
	fi

# Debian's chromium for the mission view's browser tests (Playwright drives /usr/bin/chromium;
# no browser download). Installed where we are root, and an install that fails fails here:
# the browser tests would skip, and under CI (tests/conftest.py) a skip fails the run anyway,
# only later and with less said. Not root and not CI: say that those tests will skip.
# (CHROMIUM_CMD and CHROMIUM_PATH: what counts as installed; tests/test_suite_rules.py points
# them at nothing to see the target fail)
CHROMIUM_CMD ?= chromium
CHROMIUM_PATH ?= /usr/bin/chromium
chromium:
	@if ! command -v $(CHROMIUM_CMD) >/dev/null && [ ! -x $(CHROMIUM_PATH) ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
	      || { echo "make chromium: apt-get could not install chromium: the browser tests cannot run" >&2; exit 1; }; \
	  elif [ -n "$$CI" ] && [ "$$CI" != false ] && [ "$$CI" != 0 ]; then \
	    echo "make chromium: CI without root and no chromium: the browser tests cannot run" >&2; exit 1; \
	  else echo "not root: no chromium, so the browser tests (tests/web/test_browser.py) will skip (as root, make chromium installs Debian's; or set UAV_SOIL_CHROMIUM)"; fi; \
	fi

lint: $(STAMP)
	$(VENV)/bin/ruff check .

typecheck: $(STAMP)
	$(VENV)/bin/mypy

pytest: $(STAMP) broker chromium
	$(VENV)/bin/pytest -q

test: lint typecheck pytest

fly: $(RUN_STAMP)
	$(VENV)/bin/uav-soil fly --sim

demo: $(RUN_STAMP)
	$(VENV)/bin/uav-soil demo --seed 1 --out runs/demo

# compile the campaign's episode loop into numba's cache now rather than in the first run
warm: $(RUN_STAMP)
	$(VENV)/bin/uav-soil experiment --warm

experiment: $(RUN_STAMP)
	$(VENV)/bin/uav-soil experiment --out runs/experiment

# The paper's campaign and the belief x truth grid in one run: its belief = truth episodes at
# theta 0.7 and 0.2 are bit for bit the default run's (every episode draws from its trial's
# streams afresh), so a separate default run would only repeat them.
fidelity: $(RUN_STAMP)
	$(VENV)/bin/uav-soil experiment --trials 5000 --thetas 0.7 0.45 0.2 \
	  --belief-thetas 0.7 0.45 0.2 --out runs/paper && \
	$(VENV)/bin/uav-soil fidelity runs/paper --out docs/paper-fidelity.md

bench: $(STAMP)
	$(PY) bench/run_all.py

# Real autopilots in the loop (not part of `test`): PX4_SIH_BUILD=/path/to/build/px4_sitl_default
# and/or ARDUCOPTER_SITL=/path/to/ardupilot/build/sitl/bin/arducopter (docs/flying.md, "Real
# PX4 SITL", "ArduPilot SITL"). Needs UDP 14540/14550 free; both run in real time.
sitl-test: $(STAMP)
	@test -n "$$PX4_SIH_BUILD" || echo "PX4_SIH_BUILD is not set: the PX4 SITL tests will be skipped"
	@test -n "$$ARDUCOPTER_SITL" || echo "ARDUCOPTER_SITL is not set: the ArduCopter SITL tests will be skipped"
	$(VENV)/bin/pytest -q -m sitl tests/sitl

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
