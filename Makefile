# RhoMorph fleet stack: `make demo` and `make test` do all the set-up themselves.
SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV_STAMP := .venv/.rhomorph-setup
BUILD_STAMP := install/.rhomorph-build
SOURCES := $(shell find src -type f -not -path '*/__pycache__/*' -not -name '*.pyc' 2>/dev/null) colcon.meta

.PHONY: help setup tools build test test-loaded demo clean distclean lock bench

help:
	@echo "make demo   - set up, build and run the main job (a reconfiguration on fake hardware)"
	@echo "make test   - set up, build and run every test"
	@echo "make test-loaded - the same tests beside a CPU hog on every core (robustness to load)"
	@echo "make setup  - create .venv with the pinned dependencies"
	@echo "make tools  - build the upstream ros2 CLI/launch from ../shared/ros2-tools (once, into .venv)"
	@echo "make build  - colcon build into build/ and install/ (after make setup and make tools)"
	@echo "make bench  - run the benchmarks in bench/"
	@echo "make clean  - remove build/, install/, log/ (distclean also removes .venv)"

setup: $(VENV_STAMP)

$(VENV_STAMP): requirements/*.txt scripts/setup_venv.sh scripts/fix_wheel_cmake_paths.py
	scripts/setup_venv.sh

# Keyed on the archives' content by the script itself: a no-op when nothing changed.
tools: $(VENV_STAMP)
	scripts/ros2_tools.sh

build: $(BUILD_STAMP)

$(BUILD_STAMP): $(VENV_STAMP) $(SOURCES) | tools
	scripts/build.sh
	@touch $@

test: build
	scripts/run_tests.sh

test-loaded: build
	scripts/run_tests_loaded.sh

demo: build
	scripts/demo.sh

bench: build
	scripts/run_bench.sh

lock: setup
	scripts/lock.sh

clean:
	rm -rf build install log

distclean: clean
	rm -rf .venv

# firmware/ (issue 16): the AVR toolchain, then both AVR builds (size-checked) and the host builds
test: firmware
.PHONY: firmware
firmware:
	scripts/setup_firmware.sh && $(MAKE) -s -C firmware all
