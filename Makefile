# Each target creates .venv and installs the pinned package set on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test train bench scenes clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest tests

train: $(STAMP)
	$(BIN)/python -m xuav_jax.train $(ARGS)

bench: $(STAMP)
	$(BIN)/python -m experiments.bench_env $(ARGS)

scenes: $(STAMP)
	$(BIN)/python -m xuav_jax.scenes --kind suburban --seed 0 --out assets/mjcf/suburban.xml
	$(BIN)/python -m xuav_jax.scenes --kind urban --seed 0 --out assets/mjcf/urban.xml

clean:
	rm -rf $(VENV) runs
