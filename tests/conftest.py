"""Shared fixtures: one env per scene for the whole session (construction and compilation are the slow part)."""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")
if "XUAV_TEST_NO_CACHE" not in os.environ and "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    # One compilation cache for the run, shared by both workers and every CLI the tests start:
    # the same programs (the env step, the eval rollout, the trainer) compile once.
    import tempfile

    os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE = tempfile.mkdtemp(prefix="xuav-jax-test-cache-")
    # Every program, not only those that take 1 s or more to compile (JAX's default): building an
    # env compiles about 40 small ones (under 0.2 s each), which a warm cache serves; measured
    # 2026-12-18 on this CPU: make_env('suburban') 3.7 s -> 2.6 s, a warm `python -m xuav_jax.eval` 16 s -> 14 s;
    # no change within the noise for files run alone (test_sac, test_explain, test_env + test_eval + test_scenes).
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

import jax  # noqa: E402
import pytest  # noqa: E402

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
    from xuav_jax.flight.table import evaluate

    out = tmp_path_factory.mktemp("rec")
    evaluate(suburban_env.config, 4, 0, "sac", None, out, quiet=True, plot=False, env=suburban_env)
    return out / "episodes.npz"


@pytest.fixture(autouse=True)
def _commands_in_subprocesses_are_slow(request, monkeypatch):
    """A test that starts this Python on a command (``python -m ...``, a script) must be marked
    ``slow``, and a ``slow`` test must start one or be marked ``end_to_end`` (``slow`` is exactly the
    subprocess, multi-device and end-to-end set that ``make test-fast`` skips)."""
    import inspect
    import subprocess
    import sys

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


def pytest_unconfigure(config):
    """The run's compilation cache goes when the run ends (in the process that made it)."""
    import shutil

    if "_CACHE" in globals() and not hasattr(config, "workerinput"):
        shutil.rmtree(_CACHE, ignore_errors=True)
