# The two commands of the README: `make demo` (set up, run the paper's experiment)
# and `make test` (set up, lint, type-check, build the docs site, run the tests). `make robustness` runs the
# robustness studies, `make docs` the documentation site into site/, `make bench` the benchmarks (bench_ros needs the ros extra: `make test` has it),
# `make ros-interop` the controller against a robot on ROS 2 Jazzy's wheels,
# `make fuzz` the scenario, CLI and console-message fuzz tests with FUZZ_EXAMPLES examples (make test runs 300),
# `make soak` SOAK_TRIALS seeded fault-injection trials of 60 s, checked (make test runs 384),
# `make learn` the learned controller's training by CMA-ES (the shipped weights) into out/learned.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= out/paper
FUZZ_EXAMPLES ?= 100000
SOAK_TRIALS ?= 100000
# pytest's worker processes (pytest-xdist): one a core (auto), the tests held to pass with twice
# as many (two suites side by side); 0 runs them in one process.
TEST_WORKERS ?= auto

.PHONY: demo robustness test docs fuzz soak learn ros-soak bench bench-ros bench-console ros-interop clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed $(VENV)/.installed-chromium $(VENV)/.installed-egl
	$(BIN)/python -m pip install -e '.[test,vision,ros,studies,console,physics,docs,recording,gym]'
	touch $@

# The console's page is tested in Debian's chromium under its chromium-driver (Selenium is
# given the driver and downloads nothing): found on PATH, or installed with apt-get (as root,
# else with sudo). Elsewhere: set CHROMIUM and CHROMEDRIVER to their paths.
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
$(VENV)/.installed-chromium: $(BIN)/python
	@if [ -n "$$CHROMIUM" ] || { command -v chromium && command -v chromedriver; } >/dev/null; then :; \
	else $(SUDO) apt-get install -y -q chromium chromium-driver \
	  || { $(SUDO) apt-get update -q && $(SUDO) apt-get install -y -q chromium chromium-driver; }; fi
	touch $@

# MuJoCo renders offscreen through EGL on Mesa's software renderer (no GPU, no display):
# Debian's EGL and GL dispatch libraries and Mesa's drivers, installed as Chromium is when missing.
EGL_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libopengl0
$(VENV)/.installed-egl: $(BIN)/python
	@if dpkg -s $(EGL_PACKAGES) >/dev/null 2>&1; then :; \
	else $(SUDO) apt-get install -y -q $(EGL_PACKAGES) \
	  || { $(SUDO) apt-get update -q && $(SUDO) apt-get install -y -q $(EGL_PACKAGES); }; fi
	touch $@

demo: $(VENV)/.installed
	$(BIN)/tiltrack paper --out $(OUT)
	@echo "tiltrack is installed in $(VENV): run '. $(VENV)/bin/activate' to have the tiltrack command on PATH"

robustness: $(VENV)/.installed
	$(BIN)/tiltrack robustness --out out/robustness

test: $(VENV)/.installed-test
	$(BIN)/ruff check src tests benchmarks docs/hooks
	$(BIN)/mypy src/tiltrack docs/hooks
	$(MAKE) docs
	TILTRACK_REQUIRE_EXTRAS=1 $(BIN)/python -m pytest -n $(TEST_WORKERS) --dist worksteal \
		--durations=15

# The documentation site into site/, strict: a broken link or anchor, a page outside the nav or
# an API reference that does not resolve fails the build.
docs: $(VENV)/.installed-test
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet --site-dir site

fuzz: $(VENV)/.installed-test
	TILTRACK_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(BIN)/python -m pytest -q \
		tests/property/test_scenario_fuzz.py tests/property/test_cli_fuzz.py \
		tests/property/test_protocol_fuzz.py

soak: $(VENV)/.installed
	$(BIN)/python -m tiltrack.experiments.soak --trials $(SOAK_TRIALS)

learn: $(VENV)/.installed-test
	$(BIN)/python -m tiltrack.experiments.learning --out out/learned

bench: $(VENV)/.installed
	$(BIN)/python benchmarks/bench_closed_loop.py
	$(BIN)/python benchmarks/bench_one_loop.py

# The ros extra's wheels are Kilted's; ROS 2 Jazzy's are on PyPI too: a robot on them, in a venv
# of its own, against this controller over loopback DDS (downloads Jazzy's wheels once).
JAZZY_WHEELS := "ros-rclpy==7.1.6" "ros-rmw-fastrtps-cpp<9" "ros-geometry-msgs<5.4" \
	"ros-sensor-msgs<5.4" "ros-nav-msgs<5.4" "ros-std-msgs<5.4"
ros-interop: $(VENV)/.installed-test
	[ -x .venv-jazzy/bin/python ] || $(PYTHON) -m venv .venv-jazzy
	.venv-jazzy/bin/python -m pip install -q $(JAZZY_WHEELS)
	$(BIN)/python tests/ros/distro_interop.py .venv-jazzy/bin/python

# An hour of robot time: the controller and the simulator nodes in lock step (loopback DDS).
ros-soak: $(VENV)/.installed-test
	mkdir -p out
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(BIN)/tiltrack ros soak --duration 3600 \
		--out out/ros-soak

bench-ros: $(VENV)/.installed-test
	$(BIN)/python benchmarks/bench_ros.py

bench-console: $(VENV)/.installed-test
	$(BIN)/python benchmarks/bench_console.py

clean:
	rm -rf $(VENV) out build src/*.egg-info
