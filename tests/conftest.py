"""Shared fixtures: one env per scene for the whole session (construction and compilation are the slow part)."""

import inspect
import os
import subprocess
import sys

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")

from xuav_jax import compile_cache  # noqa: E402

# The commands' compilation cache (xuav_jax.compile_cache: ~/.cache/xuav_jax/jax, XUAV_JAX_CACHE_DIR,
# XUAV_JAX_NO_CACHE=1), for this process and every command a test starts: a program compiles once
# per machine, not once per test run, worker or subprocess.
CACHE = compile_cache.enable()
if CACHE is not None:
    os.environ[compile_cache.FOLDER_VARIABLE] = str(CACHE.parent)  # the subprocesses' folder() is CACHE

import jax  # noqa: E402
import pytest  # noqa: E402

from xuav_jax.flight.table import evaluate  # noqa: E402
from xuav_jax.sim.env import make_env  # noqa: E402
from xuav_jax.sim.wrappers import AutoReset  # noqa: E402


@pytest.fixture(scope="session")
def suburban_env():
    return make_env("suburban")


@pytest.fixture(scope="session")
def urban_env():
    return make_env("urban")


@pytest.fixture(scope="session")
def vmapped(suburban_env):
    """jit(vmap(reset)), jit(vmap(step)) of the suburban env with training's auto-reset, shared so they compile once."""
    env = AutoReset(suburban_env)
    return jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


@pytest.fixture(scope="session")
def small_recording(tmp_path_factory, suburban_env):
    """A 4-episode suburban recording of the shipped policy (what explain, the trust suite and the report read),
    flown on the session's suburban env (no second build of it)."""
    out = tmp_path_factory.mktemp("rec")
    evaluate(suburban_env.config, 4, 0, "sac", None, out, quiet=True, plot=False, env=suburban_env)
    return out / "episodes.npz"


@pytest.fixture(autouse=True)
def _commands_in_subprocesses_are_slow(request, monkeypatch):
    """A test that starts this Python on a command (``python -m ...``, a script) must be marked
    ``slow``, and a ``slow`` test must start one or be marked ``end_to_end`` (``slow`` is exactly the
    subprocess, multi-device and end-to-end set that ``make test-fast`` skips)."""
    started = []
    real_init = subprocess.Popen.__init__

    def init(self, args, *a, **k):
        argv = [str(x) for x in args] if isinstance(args, (list, tuple)) else str(args).split()
        caller = next((f.filename for f in inspect.stack()[1:] if "subprocess" not in f.filename), "")
        by_package = f"{os.sep}xuav_jax{os.sep}" in caller  # e.g. the video backend's probe: not the test's command
        if argv and not by_package and (argv[0] == sys.executable or argv[0].endswith(("python", "python3"))):
            started.append(" ".join(argv[:4]))
        real_init(self, args, *a, **k)

    monkeypatch.setattr(subprocess.Popen, "__init__", init)
    yield
    slow = request.node.get_closest_marker("slow") is not None
    if started and not slow:
        pytest.fail(f"starts {started[0]!r} in a subprocess but is not marked slow", pytrace=False)
    if slow and not started and request.node.get_closest_marker("end_to_end") is None:
        pytest.fail("is marked slow but starts no subprocess: mark it end_to_end too, or drop slow", pytrace=False)
