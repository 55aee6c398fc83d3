# One entry per thing a person does.  Every target creates/uses .venv idempotently.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-soak bench bench-realtime lint clean calibration mutation

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

## setup: the virtualenv, the package, and the mypyc builds of the hot-path modules (tools/build_native.py);
## the build is checked against the sources every time, redone when one changed, and the bench runs
## in pure Python when it cannot be built
setup: $(STAMP)
	$(PY) tools/build_native.py

## demo: the paper's fig. 14/15 steps on the simulated-time bench (metrics, logs and plots in out/)
demo: setup
	$(VENV)/bin/wgbench demo --out out

## test: the test suite on every core (pytest-xdist; the tests on udp_multicast buses on one worker), all but
## the long simulated soaks (marker soak: make test-soak; CI runs both)
## (one pytest worker more than cores: the bus tests' worker mostly waits, its nodes ticking in real time, so
## with one per core a core idles; on 2 cores 107 s against 123 s.  PYTHONDONTWRITEBYTECODE emptied: the suite
## starts many Python processes (nodes, CLIs, workers), each would compile the bench's sources, and pytest
## rewrite its test modules, again; 8-10 s of the run here)
TEST_WORKERS ?= $(shell n=$$(nproc 2>/dev/null) && echo $$((n + 1)) || echo auto)
test: setup
	PYTHONDONTWRITEBYTECODE= $(PY) -m pytest -n $(TEST_WORKERS) --dist loadgroup -m "not soak"

## test-soak: the long runs: the simulated soaks (15 minutes of nominal running at four operating points: no false DTC), the plant learning across processes
test-soak: setup
	PYTHONDONTWRITEBYTECODE= $(PY) -m pytest -n auto -m soak

## bench: benchmarks that print figures
bench: setup
	$(VENV)/bin/wgbench perf --seconds 10 --repeat 3

## bench-realtime: emulator and ECU as processes on udp_multicast in a loopback-only namespace (root)
bench-realtime: $(STAMP)
	unshare -n sh -c 'ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && \
		$(VENV)/bin/wgbench perf --realtime --seconds 60 --rt-priority 10'

## lint: ruff and mypy
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

## mutation: mutmut over dbc/, ecu/, emulator/ and harness/analysis/metrics.py, one module at a time
## against the tests that concern it (tools/mutation.py); MODULES="dbc/e2e.py ..." for some of them;
## prints each module's score and surviving mutants, then the total
mutation: $(STAMP)
	$(PY) -m pip install --quiet 'mutmut>=3.8,<4'
	$(PY) tools/mutation.py $(MODULES)

clean:
	rm -rf $(VENV) build out .pytest_cache .mypy_cache .ruff_cache .hypothesis

## calibration: the ECU's shipped calibrations, identified on the nominal units and designed from them
calibration: $(STAMP)
	$(VENV)/bin/wgbench identify --unit params/electric-nominal.toml -o params/reference-model.toml
	$(VENV)/bin/wgbench design params/reference-model.toml -o params/ecu-electric.toml
	$(VENV)/bin/wgbench identify --unit params/vacuum-nominal.toml -o params/vacuum-reference-model.toml
	$(VENV)/bin/wgbench design params/vacuum-reference-model.toml -o params/ecu-vacuum.toml
