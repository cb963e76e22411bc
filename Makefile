# ScanBot: the two commands of the README.
#   make test   set up (idempotent), build, lint, run every test; non-zero exit on any failure
#   (the main job, an autonomous scan in simulation, arrives with the ROS-graph issue)
SHELL := /bin/bash
VENV ?= .venv
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)
COLCON_FLAGS ?= --symlink-install
PYTEST_ARGS ?=

.PHONY: setup build lint test test-packages test-system bench clean

setup:
	@scripts/setup.sh

build: setup
	@colcon --log-base log build $(COLCON_FLAGS) --event-handlers console_cohesion- summary- \
	  > log/colcon_build.txt 2>&1 || (cat log/colcon_build.txt; exit 1)
	@echo "build: ok ($$(ls -d src/*/ | wc -l) packages)"

lint: setup
	ruff check .
	ruff format --check .

test: build lint
	@scripts/run_tests.sh $(PYTEST_ARGS)

bench: build
	@source install/setup.bash && python bench/run_all.py

clean:
	rm -rf build install log
