# Two commands, each sets itself up from nothing:
#   make demo   run the thesis square wave on the twin; log, summary and plots under runs/
#   make test   run the test suite (fast tests and slow ones: about 14 minutes of tests on a 2-core machine, 15 with setup)
#   make test-fast   the suite without the tests marked slow or realtime (goal: under 3 minutes)
#   make test-realtime   only the realtime ones (the emulator and clocks in wall time)
#   (test and test-fast list their 15 slowest tests: where the time goes, run after run)
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-fast test-realtime bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m srarm_twin demo --out runs/demo --force

test: $(STAMP)
	$(PY) -m pytest -q --durations=15

test-fast: $(STAMP)
	$(PY) -m pytest -q --durations=15 -m "not slow and not realtime"

test-realtime: $(STAMP)
	$(PY) -m pytest -q -m realtime

bench: $(STAMP)
	$(PY) -m srarm_twin bench

clean:
	rm -rf $(VENV) runs build *.egg-info .pytest_cache
