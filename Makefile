# Two commands, each sets itself up from nothing:
#   make demo   run the thesis square wave on the twin; log, summary and plots under runs/
#   make test   run the test suite in two phases: every test but the realtime ones on two pytest-xdist
#               workers (a whole file to a worker, so a module's fixture is built once), then the realtime
#               ones alone, one at a time; it fails if either phase fails
#   make test-fast   the suite without the tests marked slow or realtime, on two workers (goal: under 3 minutes)
#   make test-realtime   only the realtime ones (the emulator and clocks in wall time), serially
#   (each lists its 15 slowest tests: where the time goes, run after run; WORKERS=N sets the workers, 0 runs in one process)
# Measured from a fresh clone on a quiet 2-core machine (README "Tests"): make test 4:30-4:47 of tests
# (3:30-3:43 on two workers, then 1:02-1:05 realtime; 5:28-5:43 with the set-up), make test-fast 1:24.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
WORKERS ?= 2
XDIST  := -n $(WORKERS) --dist loadfile

.PHONY: demo test test-fast test-realtime bench clean

# numba's cache (__pycache__/*.nbi, *.nbc) keys a compiled function on its own file only, so a kernel
# edited in another file (chain.py's, inlined into fused.py's chunk) would leave stale machine code:
# any change to a file with compiled kernels drops the whole cache before the next run.
KERNELS := $(wildcard controllers/*.py hardware/safety.py srarm_twin/plant/*.py)
NUMBA_STAMP := $(VENV)/.kernels

$(NUMBA_STAMP): $(KERNELS) | $(STAMP)
	find controllers hardware srarm_twin -name '*.nb[ic]' -delete
	touch $@

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP) $(NUMBA_STAMP)
	$(PY) -m srarm_twin demo --out runs/demo --force

test: $(STAMP) $(NUMBA_STAMP)
	status=0; $(PY) -m pytest -q --durations=15 $(XDIST) -m "not realtime" || status=1; \
	$(PY) -m pytest -q --durations=15 -m realtime || status=1; exit $$status

test-fast: $(STAMP) $(NUMBA_STAMP)
	$(PY) -m pytest -q --durations=15 $(XDIST) -m "not slow and not realtime"

test-realtime: $(STAMP) $(NUMBA_STAMP)
	$(PY) -m pytest -q --durations=15 -m realtime

bench: $(STAMP) $(NUMBA_STAMP)
	$(PY) -m srarm_twin bench

clean:
	rm -rf $(VENV) runs build *.egg-info .pytest_cache
