# Quick start: `make demo` and `make test` work on a fresh machine (python3 >= 3.10 on PATH).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install demo test quick bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test,all]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/axbycz demo

test: $(STAMP)
	$(PY) -m pytest -q -m "slow or not slow"

quick: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/bench_calibrate.py
	$(PY) benchmarks/bench_kinematics.py
	$(PY) benchmarks/bench_cli.py
	$(PY) benchmarks/bench_outliers.py
	$(PY) benchmarks/bench_default_vs_ref.py

clean:
	rm -rf $(VENV) build *.egg-info
