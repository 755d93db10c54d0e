# dem_jax: `make demo` (set up + main job), `make test` (set up + full test suite, what CI
# runs), `make test-fast` (the suite without the tests marked `slow`).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# the suite runs in one process per core (pytest-xdist), a test file per process (its
# module fixtures compile once); `make test PYTEST_PAR=` runs it in one process
PYTEST_PAR ?= -n auto --dist loadfile

.PHONY: demo test test-fast impact bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $@

demo: $(VENV)/.installed
	$(BIN)/dem-jax deposit --n 3000 --out out/deposit

test: $(VENV)/.installed
	$(BIN)/python -m pytest -q $(PYTEST_PAR)

test-fast: $(VENV)/.installed
	$(BIN)/python -m pytest -q -m "not slow" $(PYTEST_PAR)

impact: $(VENV)/.installed
	$(BIN)/dem-jax impact out/impact

# benchmarks (never part of `make test`): `make bench BENCH_ARGS="--quick"` for a smoke run,
# `--peers` to run LAMMPS/YADE side by side, `--only NAME ...` for some sections
bench: $(VENV)/.installed
	$(BIN)/python benchmarks/run_all.py --out out/bench $(BENCH_ARGS)

clean:
	rm -rf out
