# pneu_teleop: `make demo` runs the main job, `make test` the whole test suite.
# Both create .venv/ on first use (`make venv` does only that).

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PIP_VERSION := 26.3
DEMO_OUT ?= demo_results

# Isolate DDS: a run never talks to other graphs on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_PYTHON_CHECK_FIELDS ?= 1

.PHONY: venv demo test lint bench bench-graph bench-record reliability clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip==$(PIP_VERSION)
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps -e .
	touch $(STAMP)

# The demo's bag is its own output: a new demo replaces it (the recorder never overwrites).
# Every node runs under SCHED_FIFO, as a deployment should (ignored, with a warning, where
# that is not permitted).
demo: venv
	mkdir -p $(DEMO_OUT)
	rm -rf $(DEMO_OUT)/graph_run_bag
	$(VENV)/bin/pneu-teleop run config/paper/adaptive_predictive_ramp.yaml --record $(DEMO_OUT)/graph_run_bag --logs $(DEMO_OUT)/logs --set '/**.realtime_priority=50'
	$(VENV)/bin/pneu-teleop analyze $(DEMO_OUT)/graph_run_bag --plot $(DEMO_OUT)/graph_run.png --csv $(DEMO_OUT)/graph_run.csv
	$(VENV)/bin/pneu-teleop paper --out $(DEMO_OUT)

test: venv
	$(PY) -m pytest

lint: venv
	$(PY) -m pytest -m linter

bench: venv
	$(PY) benchmark/bench_batch.py

bench-graph: venv
	$(PY) benchmark/bench_graph.py

bench-record: venv
	$(PY) benchmark/bench_record.py

# The fault campaign (README, "Fault campaign"): every case on the real-time graph, then the
# table. Needs root (the recorder's full and read-only disks are tmpfs mounts). A shorter run:
# make reliability RELIABILITY_ARGS='--soak 60 --fuzz 10'
RELIABILITY_ARGS ?=
reliability: venv
	$(PY) -m pneu_teleop.faults.campaign $(RELIABILITY_ARGS)

clean:
	rm -rf $(VENV) $(DEMO_OUT) build install log .pytest_cache
