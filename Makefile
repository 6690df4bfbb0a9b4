# Each target creates .venv and installs the pinned package set on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test test-fast train bench scenes clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

# Two workers (the CI machine has 2 cores); a test file's tests share one worker and its fixtures.
test: $(STAMP)
	$(BIN)/python -m pytest tests -n 2 --dist loadfile --durations=25

test-fast: $(STAMP)
	$(BIN)/python -m pytest tests -m "not slow" -n 2 --dist loadfile

train: $(STAMP)
	$(BIN)/python -m xuav_jax.train $(ARGS)

# `make bench DEVICES=2`: split the envs over 2 devices; on a CPU, XLA makes that many host devices.
DEVICES ?=
bench: $(STAMP)
	$(if $(DEVICES),XLA_FLAGS="$$XLA_FLAGS --xla_force_host_platform_device_count=$(DEVICES)" )$(BIN)/python -m experiments.bench_env $(if $(DEVICES),--devices $(DEVICES) )$(ARGS)

scenes: $(STAMP)
	$(BIN)/python -m xuav_jax.scenes --kind suburban --seed 0 --out xuav_jax/assets/mjcf/suburban.xml
	$(BIN)/python -m xuav_jax.scenes --kind urban --seed 0 --out xuav_jax/assets/mjcf/urban.xml

clean:
	rm -rf $(VENV) runs
