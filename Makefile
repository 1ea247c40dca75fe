# Two commands for a fresh clone: `make run` and `make test` (each builds .venv first).
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PACKAGES := mtt_msgs_py tracker_node base_station sim_world

# DDS discovery stays on this machine (multicast must not leave it).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: setup run test bench clean

setup: $(STAMP)

$(STAMP): requirements.txt constraints.txt $(foreach p,$(PACKAGES),ros_ws/src/$(p)/setup.py)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt -c constraints.txt
	$(PY) -m pip install --quiet --no-deps $(foreach p,$(PACKAGES),-e ros_ws/src/$(p))
	touch $(STAMP)

run: $(STAMP)
	$(PY) scripts/run_default.py

test: $(STAMP)
	$(PY) -m pytest

bench: $(STAMP)
	$(PY) -m pip install --quiet -r requirements-bench.txt -c constraints.txt
	$(PY) scripts/bench_filter.py --json out/bench_filter.json
	$(PY) scripts/bench_reconfig.py --json out/bench_reconfig.json
	$(PY) scripts/bench_team.py --json out/bench_team.json

clean:
	rm -rf $(VENV) out .pytest_cache
