# dem_jax: `make demo` (set up + main job), `make test` (set up + test suite).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test impact bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $@

demo: $(VENV)/.installed
	$(BIN)/dem-jax deposit --n 3000 --out out/deposit

test: $(VENV)/.installed
	$(BIN)/python -m pytest -q

impact: $(VENV)/.installed
	$(BIN)/dem-jax impact out/impact

# benchmarks (never part of `make test`): `make bench BENCH_ARGS="--quick"` for a smoke run,
# `--peers` to run LAMMPS/YADE side by side, `--only NAME ...` for some sections
bench: $(VENV)/.installed
	$(BIN)/python benchmarks/run_all.py --out out/bench $(BENCH_ARGS)

clean:
	rm -rf out
