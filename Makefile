# ScanBot: the two commands of the README.
#   make test   set up (idempotent), build, lint, run every test; non-zero exit on any failure
#   make scan   set up, build, run an autonomous scan of a small house as the real ROS graph
SHELL := /bin/bash
VENV ?= .venv
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)
COLCON_FLAGS ?= --symlink-install
PYTEST_ARGS ?=

SCAN_ARGS ?=
# the simulator's pace cap for make scan (the scan command's own default is 1.0, real time): in
# lockstep the graph runs as fast as perception allows, up to this (docs/benchmarks.md)
SCAN_RTF ?= 3

.PHONY: setup build lint test scan bench fuzz reliability degraded soak killtable clean

setup:
	@scripts/setup.sh

build: setup
	@mkdir -p log
	@scripts/colcon_build.sh $(COLCON_FLAGS) --event-handlers console_cohesion- summary- \
	  > log/colcon_build.txt 2>&1 || (cat log/colcon_build.txt; exit 1)
	@echo "build: ok ($$(ls -d src/*/ | wc -l) packages)"

lint: setup
	ruff check .
	ruff format --check .

test: build lint
	@scripts/run_tests.sh $(PYTEST_ARGS)

scan: build
	@source install/setup.bash && python -m scanbot_bringup.cli scan --real-time-factor $(SCAN_RTF) $(SCAN_ARGS)

# the node fuzzers at full strength (make test runs them with 40 examples per topic)
fuzz: build
	@source install/setup.bash && SCANBOT_FUZZ_EXAMPLES=1000 python -m pytest -q -s \
	  -p no:cacheprovider src/*/test/test_fuzz_*.py

# kill -9 of a node mid-scan and the scan still completing (a second full scan: not in make test)
reliability: build
	@source install/setup.bash && SCANBOT_RELIABILITY=1 python -m pytest -q -p no:cacheprovider \
	  test/test_system_graph.py -k "respawned or dead_node"

# the degraded-sensing table (frontier scans under dropout, 3x noise, wheel slip, camera
# freezes; GT and estimated poses): runs/degraded/table.md, resumable
degraded: build
	@source install/setup.bash && python -m scanbot_bringup.cli degraded --out runs/degraded

# the soak: a fresh scan, then 10 scans of 25 m in one running graph (reset between them);
# memory, threads and open files per node after each: runs/soak/soak.md
soak: build
	@source install/setup.bash && python -m scanbot_bringup.cli soak --scans 10 --fresh --out runs/soak

# kill -9 of each respawned node in turn at 15 m of a 60 m scan, against an undisturbed scan:
# runs/killtable/killtable.md (resumable: finished rows are kept)
killtable: build
	@source install/setup.bash && python -m scanbot_bringup.cli killtable --out runs/killtable

bench: build
	@source install/setup.bash && python bench/run_all.py

clean:
	rm -rf build install log
