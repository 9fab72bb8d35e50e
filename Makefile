# The two commands of the README: `make demo` (main job on the simulated device) and
# `make test` (lint + all tests). Both do the whole set-up: .venv/ from requirements.txt,
# then a colcon build of ros_ws/ into ros_ws/install/. Both steps are skipped when up to date.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
VENV_STAMP := $(VENV)/.installed
BUILD_STAMP := ros_ws/install/.built
SOURCES := $(shell find ros_ws/src -type f -not -path '*/__pycache__/*' \
             -not -name '*.pyc' 2>/dev/null)
# Environment of every run: the venv first, the workspace overlay on top, ament look-ups in
# both (the ros-jazzy wheels keep their ament index inside the venv).
RUN := source $(VENV)/bin/activate && source ros_ws/install/setup.bash && \
       export AMENT_PREFIX_PATH=$$AMENT_PREFIX_PATH:$(CURDIR)/$(VENV) &&

.PHONY: demo test lint bench soak analysis identify robustness clean setup

setup: $(BUILD_STAMP)

$(VENV_STAMP): requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade 'pip>=23'
	$(VENV)/bin/pip install --quiet -r requirements.txt
	touch $@

$(BUILD_STAMP): $(VENV_STAMP) $(SOURCES)
	source $(VENV)/bin/activate && cd ros_ws && \
	  colcon --log-base log build --build-base build --install-base install \
	    --event-handlers console_direct-
	$(RUN) python -m haptic_bringup.warmup
	touch $@

demo: $(BUILD_STAMP)
	$(RUN) python -m haptic_model.analysis --out results/analysis
	$(RUN) python -m haptic_bringup.session --out results

analysis: $(BUILD_STAMP)
	$(RUN) python -m haptic_model.analysis --out results/analysis

# N >= 20 random plants through the four strategies (in-process, 2 workers): results/robustness*
robustness: $(BUILD_STAMP)
	$(RUN) python -m haptic_bringup.robustness --out results

identify: $(BUILD_STAMP)
	$(RUN) python -m haptic_driver.identification --out results/identification

test: lint $(BUILD_STAMP)
	$(RUN) python -m pytest

lint: $(VENV_STAMP)
	$(VENV)/bin/ruff check .

bench: $(BUILD_STAMP)
	$(RUN) python -m pytest benchmarks -o python_files='bench_*.py' --benchmark-enable -q

# 10 min of the full real-time graph: RSS growth, watchdog trips, late answers, rejections
soak: $(BUILD_STAMP)
	$(RUN) python benchmarks/soak.py --seconds $(or $(SOAK_SECONDS),600)

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log
