# Two commands for a fresh clone: `make run` and `make test` (each builds .venv first).
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PACKAGES := mtt_msgs_py mtt_runtime tracker_node base_station sim_world mtt_recorder mtt_bringup

# DDS discovery stays on this machine (multicast must not leave it).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
# One BLAS thread per process: a team is many processes on 2 cores, and the cores' small
# matrices gain nothing from threads (measured: formation tests 35 s -> 21 s under load).
export OPENBLAS_NUM_THREADS := 1
export OMP_NUM_THREADS := 1

.PHONY: setup run test bench clean

setup: $(STAMP)

# The last step compiles the numba kernels of the tracker and of the formation's annealing into
# their on-disk cache (next to tracker_node/kernels.py and base_station/formation_kernels.py, in
# __pycache__), so no run or test pays the compilation; a later change of either file recompiles
# it once, on its first import.
$(STAMP): requirements.txt constraints.txt $(foreach p,$(PACKAGES),ros_ws/src/$(p)/setup.py ros_ws/src/$(p)/pyproject.toml)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt -c constraints.txt
	$(PY) -m pip install --quiet --no-deps $(foreach p,$(PACKAGES),-e ros_ws/src/$(p))
	$(PY) -c 'import tracker_node.kernels, base_station.formation_kernels'
	touch $(STAMP)

# The default team: 5 robots, a sensor degradation every 20 steps, team-centric GMF
# reconfiguration, recorded to out/run.mcap (inspect it with scripts/inspect_bag.py).
run: $(STAMP)
	$(PY) scripts/start_team.py --robots 5 --steps 60 --fault-every 20 --strategy tc --fusion gmf \
		--record out/run.mcap --summary out/summary.json --out out/team

# The suite runs on TEST_WORKERS pytest-xdist workers; the tests that start DDS participants
# form one group that runs on one worker, one test at a time (conftest.py). TEST_WORKERS=0: one process.
TEST_WORKERS ?= 2

test: $(STAMP)
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadgroup

bench: $(STAMP)
	$(PY) -m pip install --quiet -r requirements-bench.txt -c constraints.txt
	$(PY) scripts/bench_filter.py --json out/bench_filter.json
	$(PY) scripts/bench_reconfig.py --json out/bench_reconfig.json
	$(PY) scripts/bench_formation.py --json out/bench_formation.json
	$(PY) scripts/bench_team.py --json out/bench_team.json
	$(PY) scripts/bench_quality.py --json out/bench_quality.json

clean:
	rm -rf $(VENV) out .pytest_cache
