# The two commands: `make run` (the main job on the default test sequence) and `make test`.
# Both bootstrap .venv from the pinned requirements and build ros2_ws when needed.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PACKAGES := multicam_common multicam_sim multicam_policy multicam_metrics multicam_bringup
VENV_STAMP := $(VENV)/.multicam-installed
RAY_STAMP := $(VENV)/.multicam-ray-installed
WS_STAMP := ros2_ws/install/.multicam-built
PACKAGE_FILES := $(foreach p,$(PACKAGES),src/$(p)/setup.py src/$(p)/setup.cfg src/$(p)/package.xml)

# DDS stays on this host, on a domain of its own.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_DOMAIN_ID ?= 42
export PYTHONUNBUFFERED := 1

.PHONY: run test setup ray build lint bench clean
# `multicam run` uses ROS_DOMAIN_ID when it is set (a user's actuation stack is there);
# the default 42 above is this file's, not the user's, so `make run` drops it and the run
# leases a domain no other run holds (two `make run`s at once never share one).
run: build
	$(if $(filter file,$(origin ROS_DOMAIN_ID)),env -u ROS_DOMAIN_ID) \
		$(BIN)/multicam run --algorithm jerk --seed 1000 --frames 1000 --overwrite --out runs/default \
		--beside static planner

# Two workers (pytest-xdist), grouped and locked so that a realtime test has no graph beside
# it (test/helpers/workers.py); TEST_WORKERS=0 runs the suite in this one process.
TEST_WORKERS ?= 2
test: build $(RAY_STAMP)
	$(BIN)/python -m pytest test $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadgroup)

setup: $(VENV_STAMP)
ray: $(RAY_STAMP)
build: $(WS_STAMP)

# pip installs without byte-compiling, then compileall does it on every core (74.7 s -> 55.1 s
# for a fresh .venv on the 2-core VM, docs/performance.md); like pip, it leaves the few
# files that do not compile on this Python (torch ships one for 3.12) to be skipped.
$(VENV_STAMP): requirements.txt requirements-core.txt requirements-ros.txt $(PACKAGE_FILES)
	@start=$$(date +%s); \
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV); \
	$(BIN)/python -m pip install --quiet --upgrade pip 'setuptools<80' wheel && \
	$(BIN)/python -m pip install --quiet --no-compile -r requirements.txt && \
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation $(foreach p,$(PACKAGES),-e src/$(p)) && \
	{ $(BIN)/python -m compileall -q -j 0 $(VENV)/lib > /dev/null || true; } && \
	touch $@ && echo "set-up of $(VENV) took $$(( $$(date +%s) - start )) s"

# The optional Ray extra (--ray; docs/scaling.md): the tests need it, `make run` does not.
$(RAY_STAMP): requirements-ray.txt $(VENV_STAMP)
	$(BIN)/python -m pip install --quiet -r requirements-ray.txt && touch $@

# colcon builds every package into ros2_ws/install/<pkg> so that `ros2 run` finds
# install/<pkg>/lib/<pkg>/<executable>; --symlink-install keeps the sources live.
$(WS_STAMP): $(VENV_STAMP) $(PACKAGE_FILES) $(wildcard src/multicam_bringup/launch/*.py src/multicam_bringup/config/*.yaml)
	cd ros2_ws && ../$(BIN)/colcon --log-level error build --base-paths ../src --symlink-install \
		--event-handlers console_direct- > /dev/null
	touch $@

lint:
	$(BIN)/ruff check src test benchmarks
	$(BIN)/ruff format --check src test benchmarks

# Every benchmark, then the current table at the top of docs/performance.md from what they
# measured (benchmarks/current.py); the graph's runs both as processes and composed.
bench: build
	@figures=$$(mktemp); \
	for bench in benchmarks/bench_*.py; do \
		args=; if [ $$bench = benchmarks/bench_graph.py ]; then args="--compose both"; fi; \
		echo "== $$bench $$args"; \
		MULTICAM_BENCH_FIGURES=$$figures $(BIN)/python $$bench $$args || exit 1; \
	done; \
	$(BIN)/python benchmarks/current.py $$figures docs/performance.md; rm -f $$figures

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log
