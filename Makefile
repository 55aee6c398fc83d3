# One entry per thing a person does.  Every target creates/uses .venv idempotently.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test bench lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

## demo: the paper's fig. 14/15 steps on the simulated-time bench (metrics, logs and plots in out/)
demo: $(STAMP)
	$(VENV)/bin/wgbench demo --out out

## test: the whole test suite
test: $(STAMP)
	$(PY) -m pytest

## bench: benchmarks that print figures
bench: $(STAMP)
	$(VENV)/bin/wgbench perf --seconds 10 --repeat 3

## lint: ruff and mypy
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache .hypothesis
