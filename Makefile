# Quick start: `make demo` and `make test` on a fresh machine (Python 3.10+ with venv).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= out
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: venv demo test test-fast synth paper sweep bench load clean colcon

venv: $(STAMP)

$(STAMP): setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e '.[test,ros]'
	touch $(STAMP)

# exit code 3 = the run finished but did not converge (the summary says how far it ended)
demo: $(STAMP)
	mkdir -p $(OUT)
	$(VENV)/bin/twoview-servo sim --params config/sim_demo.yaml --json $(OUT)/demo.json \
	    --plot $(OUT)/demo.png; \
	rc=$$?; if [ $$rc -eq 3 ]; then echo "demo: not converged, see $(OUT)/demo.json"; \
	elif [ $$rc -ne 0 ]; then exit $$rc; fi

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

test: $(STAMP)
	$(PY) -m pytest -q test

# the core and unit tests only (no DDS, no simulator, no closed loops; markers in
# test/conftest.py)
test-fast: $(STAMP)
	$(PY) -m pytest -q -m fast test

clean:
	rm -rf $(VENV) build install log $(OUT) *.egg-info
