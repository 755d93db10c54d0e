# dem_jax: `make demo` (set up + main job), `make test` (set up + test suite).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test impact clean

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

clean:
	rm -rf out
