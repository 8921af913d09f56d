# Quick start: `make demo` and `make test` work on a fresh machine (python3 >= 3.10 on PATH).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# the package folders and every folder inside them: adding or removing a module changes its
# folder's time stamp, and the strict editable install (which links each file so editors and
# mypy see axbycz.factors etc.) must be redone to link it
PKG_DIRS := $(shell find axbycz factors kinematics sim -type d -not -name __pycache__)

.PHONY: install demo test quick typecheck bench docs clean browser

$(STAMP): pyproject.toml $(PKG_DIRS)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test,typecheck,all]" --config-settings editable_mode=strict
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/axbycz demo

# the suite in TEST_WORKERS processes (pytest-xdist), each with single-threaded BLAS: the tests'
# matrices are small, and two processes whose BLAS threads spin on the same two cores run
# slower than one (measured: 230 s this way, 441-454 s serially, on the 2-core machine)
TEST_WORKERS ?= 2
PARALLEL := OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(PY) -m pytest -q -n $(TEST_WORKERS)

# the HTML report's tests open pages in Debian's chromium: installed here where it is absent and
# apt-get may run (as root, or through sudo without a password); else the tests skip, saying why
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo -n)
APT  := $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends chromium
browser:
	@command -v chromium >/dev/null 2>&1 || { command -v apt-get >/dev/null 2>&1 && \
	  { $(APT) >/dev/null 2>&1 || { $(SUDO) apt-get update >/dev/null 2>&1 && $(APT) >/dev/null 2>&1; }; }; } || \
	  echo "chromium could not be installed: the HTML report's browser tests will skip"

test: $(STAMP) browser
	$(PARALLEL) -m "slow or not slow"

quick: $(STAMP)
	$(PARALLEL)

# mypy on the installed package, from outside the source tree (./axbycz would shadow it)
typecheck: $(STAMP)
	cd $(VENV) && $(abspath $(PY)) -m mypy -p axbycz --config-file $(CURDIR)/pyproject.toml

bench: $(STAMP)
	$(PY) benchmarks/bench_calibrate.py
	$(PY) benchmarks/bench_kinematics.py
	$(PY) benchmarks/bench_cli.py
	$(PY) benchmarks/bench_outliers.py
	$(PY) benchmarks/bench_default_vs_ref.py
	$(PY) benchmarks/bench_online.py
	$(PY) benchmarks/bench_streams.py
	$(PY) benchmarks/bench_plan.py
	$(PY) benchmarks/bench_refusals.py
	$(PY) benchmarks/bench_efficiency.py
	$(PY) benchmarks/bench_judgement.py
	$(PY) benchmarks/bench_images.py
	$(PY) benchmarks/bench_next_best.py
	$(PY) benchmarks/bench_plan_cells.py

# the API reference from the docstrings (tests/test_docs.py fails when it lags the code)
docs: $(STAMP)
	$(PY) docs/api_reference.py

clean:
	rm -rf $(VENV) build *.egg-info
