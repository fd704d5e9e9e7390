# `make test` and `make demo` each build .venv from a fresh clone and run.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test demo lint typecheck unit clean

$(STAMP): pyproject.toml constraints.txt scripts/install-system-deps
	./scripts/install-system-deps
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[models,test]'
	touch $(STAMP)

test: $(STAMP) lint typecheck unit

demo: $(STAMP)
	$(BIN)/softprop-data demo -o demo/

lint: $(STAMP)
	$(BIN)/ruff check softprop_data tests benchmarks
	$(BIN)/ruff format --check softprop_data tests benchmarks

typecheck: $(STAMP)
	$(BIN)/mypy

unit: $(STAMP)
	$(BIN)/pytest -q -n $${PYTEST_WORKERS:-2} --dist loadfile

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
