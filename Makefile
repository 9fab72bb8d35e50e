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
             -not -path '*/node_modules/*' -not -name '*.pyc' 2>/dev/null)
# The browser view (haptic_frontend/web): npm packages pinned by package-lock.json, bundled
# with esbuild into web/dist, which the colcon build installs.
WEB := ros_ws/src/haptic_frontend/web
WEB_DEPS := $(WEB)/node_modules/.installed
WEB_STAMP := $(WEB)/dist/.built
# Environment of every run: the venv first, the workspace overlay on top, ament look-ups in
# both (the ros-jazzy wheels keep their ament index inside the venv).
RUN := source $(VENV)/bin/activate && source ros_ws/install/setup.bash && \
       export AMENT_PREFIX_PATH=$$AMENT_PREFIX_PATH:$(CURDIR)/$(VENV) &&

.PHONY: demo test lint bench bench-graph soak analysis identify robustness clean setup sim browser

setup: $(BUILD_STAMP)

$(VENV_STAMP): requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade 'pip>=23'
	$(VENV)/bin/pip install --quiet -r requirements.txt
	touch $@

$(WEB_DEPS): $(WEB)/package.json $(WEB)/package-lock.json
	cd $(WEB) && npm ci --no-audit --no-fund --loglevel=error
	touch $@

$(WEB_STAMP): $(WEB_DEPS) $(wildcard $(WEB)/src/*)
	cd $(WEB) && npm run --silent build
	touch $@

$(BUILD_STAMP): $(VENV_STAMP) $(WEB_STAMP) $(SOURCES)
	source $(VENV)/bin/activate && cd ros_ws && \
	  colcon --log-base log build --build-base build --install-base install \
	    --event-handlers console_direct-
	# byte-code of the installed modules (setuptools writes none when PYTHONDONTWRITEBYTECODE
	# is set, and every node start then compiles its ~50 modules again: ~0.1-0.2 s of CPU)
	$(PY) -m compileall -q ros_ws/install
	$(RUN) python -m haptic_bringup.warmup
	touch $@

demo: $(BUILD_STAMP)
	$(RUN) python -m haptic_model.analysis --out results/analysis
	$(RUN) python -m haptic_bringup.session --out results
	$(RUN) python -m virtual_env.drill_session --out results/drilling

analysis: $(BUILD_STAMP)
	$(RUN) python -m haptic_model.analysis --out results/analysis
	$(RUN) python -m haptic_model.stability --out results/analysis

# N >= 20 random plants through the four strategies (in-process, 2 workers): results/robustness*
robustness: $(BUILD_STAMP)
	$(RUN) python -m haptic_bringup.robustness --out results

identify: $(BUILD_STAMP)
	$(RUN) python -m haptic_driver.identification --out results/identification

test: lint browser $(BUILD_STAMP)
	$(RUN) python -m pytest

# Debian's chromium for the browser test (apt-get as root; the test skips without it)
browser:
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] && \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	  --no-install-recommends chromium >/dev/null; } || \
	  echo 'chromium not installed (not root or no apt): the browser test is skipped'

# The whole graph in real time on the simulated device plus the bridge; Ctrl-C stops it.
sim: $(BUILD_STAMP)
	$(RUN) python -m haptic_bringup.sim

lint: $(VENV_STAMP)
	$(VENV)/bin/ruff check .

bench: $(BUILD_STAMP)
	$(RUN) python -m pytest benchmarks -o python_files='bench_*.py' --benchmark-enable -q

# The whole graph in real time against issue 17's acceptance (benchmarks/bench_graph.py):
# 60 s without, then 20 s with a normally scheduled observer; JSON in results/bench_graph/.
# Extra arguments: make bench-graph BENCH_GRAPH_ARGS='--rate 2000 --layout unpinned'
BENCH_GRAPH_SECONDS ?= 60
BENCH_GRAPH_ARGS ?=
bench-graph: $(BUILD_STAMP)
	$(RUN) python benchmarks/bench_graph.py --seconds $(BENCH_GRAPH_SECONDS) --tag graph \
	  $(BENCH_GRAPH_ARGS); \
	$(RUN) python benchmarks/bench_graph.py --seconds 20 --observer --tag observer \
	  $(BENCH_GRAPH_ARGS)

# exec -> first output of each (re)started node with the real-time graph running (issue 13):
# median and max of BENCH_STARTS starts each; JSON in results/bench_startup.json
BENCH_STARTS ?= 5
.PHONY: bench-startup
bench-startup: $(BUILD_STAMP)
	$(RUN) python benchmarks/bench_startup.py --starts $(BENCH_STARTS)

# 10 min of the full real-time graph: RSS growth, watchdog trips, late answers, rejections
soak: $(BUILD_STAMP)
	$(RUN) python benchmarks/soak.py --seconds $(or $(SOAK_SECONDS),600)

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log $(WEB)/node_modules $(WEB)/dist
