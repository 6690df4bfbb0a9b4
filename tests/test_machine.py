"""xuav_jax.machine: the fingerprint's keys and pin_cpu_numerics' edits of XLA_FLAGS (no training)."""

from __future__ import annotations

import json

from xuav_jax import machine

KEYS = {"cpu_model", "cpu_id", "machine", "isa", "cpu_count", "usable_cpus", "jax", "jaxlib", "backend", "xla_flags", "packages"}


def test_fingerprint_keys_and_json():
    fp = machine.fingerprint()
    assert set(fp) == KEYS
    assert fp["usable_cpus"] >= 1 and fp["cpu_count"] >= fp["usable_cpus"]
    assert fp["backend"] in ("cpu", "gpu", "tpu", "cuda", "rocm")
    assert fp["isa"] is None or set(fp["isa"]) <= set(machine.ISA_FLAGS)
    assert fp["cpu_id"] is None or " family " in fp["cpu_id"] and " model " in fp["cpu_id"]
    json.dumps(fp)


def test_fingerprint_without_backend():
    assert machine.fingerprint(backend=False)["backend"] is None


def test_pin_adds_flags_once_and_keeps_others():
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    first = machine.pin_cpu_numerics(env)
    assert first.split()[0] == "--xla_force_host_platform_device_count=2"
    assert all(f in first.split() for f in machine.PIN_FLAGS)
    assert machine.pin_cpu_numerics(env) == first == env["XLA_FLAGS"]


def test_pin_on_empty_env_and_caller_choice_kept():
    env = {}
    assert machine.pin_cpu_numerics(env).split() == list(machine.PIN_FLAGS)
    env = {"XLA_FLAGS": "--xla_cpu_max_isa=SSE4_2"}
    assert machine.pin_cpu_numerics(env).split().count("--xla_cpu_max_isa=SSE4_2") == 1
    assert not any(f.startswith("--xla_cpu_max_isa=") and f != "--xla_cpu_max_isa=SSE4_2" for f in env["XLA_FLAGS"].split())
