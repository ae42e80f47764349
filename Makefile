# Quick start: `make demo` and `make test` on a fresh machine (Python 3.10+ with venv).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= out
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: venv demo test test-fast synth paper sweep bench load mutate docs clean colcon

venv: $(STAMP)

# the dask extra too, so that the tests of `sweep --engine dask` run (users need no extra)
$(STAMP): setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e '.[test,ros,dask]'
	touch $(STAMP)

# fails with the run's exit code: 3 = finished but did not converge (see $(OUT)/demo.json),
# 130 = stopped with Ctrl-C (the run so far is in the summary, end_reason interrupted)
demo: $(STAMP)
	mkdir -p $(OUT)
	$(VENV)/bin/twoview-servo sim --json $(OUT)/demo.json --plot $(OUT)/demo.png; \
	rc=$$?; if [ $$rc -eq 3 ]; then echo "demo: not converged, see $(OUT)/demo.json" >&2; \
	elif [ $$rc -eq 130 ]; then echo "demo: interrupted, the run so far is in $(OUT)/demo.json" >&2; fi; \
	exit $$rc

synth: $(STAMP)
	mkdir -p $(OUT)
	$(VENV)/bin/twoview-servo synth --start -2 -10 -20 --json $(OUT)/synth.json --plot $(OUT)/synth.png

paper: $(STAMP)
	$(VENV)/bin/twoview-servo paper --out $(OUT)/paper

sweep: $(STAMP)
	$(VENV)/bin/twoview-servo sweep --n 200 --json $(OUT)/sweep.json

bench: $(STAMP)
	$(VENV)/bin/twoview-servo bench --json $(OUT)/bench.json

# 1920x1080 frames at 60 Hz for 60 s into the node processes: memory growth, latency, survival
# (exit code 3 = a target missed, the table says which)
load: $(STAMP)
	mkdir -p $(OUT)
	$(VENV)/bin/twoview-servo bench --load --json $(OUT)/load.json

# seeded bugs in the core, one at a time: each must fail the fast core tests (a table of the
# mutants and the test that caught each; exit code 3 when one survived)
mutate: $(STAMP)
	mkdir -p $(OUT)
	$(PY) -m twoview_servo_ros.devtools.mutate --json $(OUT)/mutate.json

# docs/parameters.md (the parameter table) and config/twoview_servo.yaml, from core/schema.py
docs: $(STAMP)
	$(PY) -m twoview_servo_ros.devtools.docs
	$(PY) -m twoview_servo_ros.devtools.results

test: $(STAMP)
	$(PY) -m pytest -q test

# the core and unit tests only: those marked none of ros, sim, slow (the markers are on the
# tests; test/conftest.py gives the others `fast`)
test-fast: $(STAMP)
	$(PY) -m pytest -q -m fast test

clean:
	rm -rf $(VENV) build install log $(OUT) *.egg-info
