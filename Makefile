# Two commands do all the set-up on a fresh clone:
#   make demo   - the main job (creates/reuses .venv by itself)
#   make test   - the whole suite: ruff check, ruff format --check, mypy, then pytest (creates/reuses .venv)
#   make unit   - the unit tests only (`pytest -m unit`: no process, no DDS; under 2 min)
#   make lint   - ruff check, ruff format --check and mypy on exo_sim and exo_tuner
#
# The venv is (re)installed when pyproject.toml, setup.py or one of the files installed as
# data (the `ros2 run` layout in ros/, exo_ros/config, exo_ros/launch) is newer than the stamp.
# Variables: PYTHON (interpreter that creates the venv), ARGS (extra pytest / exo-demo
# arguments), TEST_TIMEOUT (cap on the whole pytest run, default 80m; each test also has
# the pytest-timeout limit of pyproject.toml).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_TIMEOUT ?= 80m
INSTALL_DEPS := pyproject.toml setup.py ros/package.xml ros/resource/exo_ros \
	$(wildcard ros/lib/exo_ros/*) $(wildcard exo_ros/config/*.yaml) \
	$(wildcard exo_ros/launch/*.launch.py) $(wildcard exo_ros/urdf/*.urdf)

.PHONY: demo test unit stress lint bench clean venv

$(STAMP): $(INSTALL_DEPS)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	test -x $(VENV)/lib/exo_ros/plant_sim \
		|| { echo "ros2 run layout missing in $(VENV)/lib/exo_ros (data-files not installed)"; exit 1; }
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/exo-demo $(ARGS)

# ruff and mypy first (fast: mypy ~1 min cold, seconds with its cache), then every test; any
# failure, error or timeout fails the target. (`ruff format --check` joins once the whole of
# exo_sim is formatted; `make lint` runs it already.)
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check exo_sim exo_tuner
	$(BIN)/mypy exo_sim exo_tuner
	timeout --signal=INT --kill-after=60 $(TEST_TIMEOUT) \
		$(BIN)/python -m pytest -q --durations=15 $(ARGS)

# Markers: tests/conftest.py marks every test `unit` or `graph` (real processes / DDS) from
# what it uses; `make unit` runs the unit ones, `make test ARGS="-m graph"` the others.
unit: $(STAMP)
	$(BIN)/python -m pytest -q -m unit $(ARGS)

# the load-sensitive real-time whole-graph flood test (marker `stress`), not in `make test`
stress: $(STAMP)
	$(BIN)/python -m pytest -q -m stress $(ARGS)

# mypy: [tool.mypy] in pyproject.toml. `ruff format --check` covers the packages without ROS;
# the rest of the code is not formatted by ruff (yet).
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check exo_sim exo_tuner
	$(BIN)/mypy exo_sim exo_tuner

bench: $(STAMP)
	for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info
