"""The commands' persistent compilation cache (``xuav_jax.compile_cache``): where it lives, that an
entry is whole or absent, pruning, and two processes filling one folder at once."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from xuav_jax import compile_cache
from xuav_jax.compile_cache import AtomicFileCache, cpu_key, folder, prune

REPO = Path(__file__).resolve().parents[1]


def test_the_folder_follows_the_environment(tmp_path):
    home = Path.home()
    sub = f"{cpu_key()}-v{compile_cache.ENTRY_VERSION}"  # per CPU and entry format
    assert folder({}) == home / ".cache" / "xuav_jax" / "jax" / sub
    assert folder({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "xuav_jax" / "jax" / sub
    assert folder({"XDG_CACHE_HOME": "relative/dir"}) == home / ".cache" / "xuav_jax" / "jax" / sub  # XDG: absolute only
    assert folder({"JAX_COMPILATION_CACHE_DIR": str(tmp_path / "j")}) == tmp_path / "j" / sub
    assert folder({"XUAV_JAX_CACHE_DIR": str(tmp_path / "x"), "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "j"),
                   "XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "x" / sub
    for off in ("1", "yes", "true"):
        assert folder({"XUAV_JAX_NO_CACHE": off, "XUAV_JAX_CACHE_DIR": str(tmp_path)}) is None
    for on in ("", "0"):
        assert folder({"XUAV_JAX_NO_CACHE": on, "XUAV_JAX_CACHE_DIR": str(tmp_path)}) == tmp_path / sub
    assert cpu_key().startswith("cpu-") and len(cpu_key()) == 16


def test_an_entry_is_whole_or_absent(tmp_path, monkeypatch):
    cache = AtomicFileCache(tmp_path)
    assert cache.get("k") is None
    cache.put("k", b"first")
    assert cache.get("k") == b"first"
    cache.put("k", b"second")  # JAX puts what it compiled: a miss or an entry found damaged, replaced
    assert cache.get("k") == b"second"

    class Killed(BaseException):
        pass

    real_fdopen = os.fdopen

    def dying_fdopen(fd, mode="r", *a, **k):  # a writer stopped half-way through its write
        f = real_fdopen(fd, mode, *a, **k)
        real_write = f.write

        def write(data):
            real_write(data[: len(data) // 2])
            raise Killed

        f.write = write
        return f

    monkeypatch.setattr(os, "fdopen", dying_fdopen)
    with pytest.raises(Killed):
        cache.put("torn", b"x" * 1000)
    monkeypatch.undo()
    assert cache.get("torn") is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k-cache"], "no partial entry, no temporary file"


def test_prune_keeps_the_recently_used(tmp_path):
    cache = AtomicFileCache(tmp_path)
    now = time.time()
    size = len(compile_cache.entry_bytes(b"x" * 100))
    for i in range(6):
        cache.put(f"e{i}", b"x" * 100)
        os.utime(tmp_path / f"e{i}-cache", (now - 600 + i, now - 600 + i))  # e0 the oldest
    cache.get("e0")  # a hit: now the most recent
    stale, fresh = tmp_path / ".e9.abc.tmp", tmp_path / ".e8.abc.tmp"
    stale.write_bytes(b"x")
    fresh.write_bytes(b"x")
    os.utime(stale, (now - 2 * compile_cache.STALE_TEMP_S,) * 2)
    assert prune(tmp_path, max_bytes=10_000) == 6 * size  # under the cap: only the killed writer's temp goes
    assert not stale.exists() and fresh.exists()
    assert prune(tmp_path, max_bytes=4 * size) == 3 * size  # over it: down to 3/4 of the cap, oldest first
    assert sorted(p.name for p in tmp_path.glob("*-cache")) == ["e0-cache", "e4-cache", "e5-cache"]


_PROGRAMS = """
import sys
from xuav_jax import compile_cache
import jax, jax.numpy as jnp
hits = []
jax.monitoring.register_event_listener(lambda name, **kw: hits.append(1) if name == "/jax/compilation_cache/cache_hits" else None)
assert compile_cache.enable(sys.argv[1]) is not None
total = sum(float(jax.jit(lambda x, k=k: jnp.sin(x * k) + k)(jnp.arange(4.0)).sum()) for k in range(24))
print(f"{total:.6f} {len(hits)}")
"""


@pytest.mark.slow
def test_two_processes_fill_one_folder_and_a_third_compiles_nothing(tmp_path):
    """Two processes compile the same 24 programs into one empty folder at once: both finish with
    the same numbers and no cache warning; a third loads every program from the folder."""
    folder_ = tmp_path / "cache"
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONWARNINGS="default")
    argv = [sys.executable, "-c", _PROGRAMS, str(folder_)]
    procs = [subprocess.Popen(argv, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert "compilation cache" not in err, err
    entries = sorted(folder_.glob("*-cache"))
    assert len(entries) >= 24 and not list(folder_.glob("*.tmp"))
    third = subprocess.run(argv, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert third.returncode == 0, third.stderr
    totals = {o.split()[0] for o, _ in outs} | {third.stdout.split()[0]}
    assert len(totals) == 1, "the same numbers from compiled and loaded programs"
    assert int(third.stdout.split()[1]) >= 24, "every program loaded from the cache"
    assert sorted(folder_.glob("*-cache")) == entries, "nothing compiled again"


@pytest.mark.slow
def test_every_command_uses_it_and_the_variable_turns_it_off(tmp_path):
    """``python -m xuav_jax.<command>`` caches its programs under XUAV_JAX_CACHE_DIR (the env
    build of ``scenes --check`` compiles some); XUAV_JAX_NO_CACHE=1 leaves the folder untouched."""
    scene = REPO / "xuav_jax" / "assets" / "mjcf" / "suburban.xml"
    argv = [sys.executable, "-m", "xuav_jax.scenes", "--check", str(scene)]
    base = dict(os.environ, PYTHONPATH=str(REPO), XUAV_JAX_CACHE_DIR=str(tmp_path / "on"))
    ok = subprocess.run(argv, env=base, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert ok.returncode == 0, ok.stderr
    assert list(folder({"XUAV_JAX_CACHE_DIR": str(tmp_path / "on")}).glob("*-cache")), "the command's programs are in the folder"
    off = subprocess.run(argv, env=dict(base, XUAV_JAX_CACHE_DIR=str(tmp_path / "off"), XUAV_JAX_NO_CACHE="1"),
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert off.returncode == 0, off.stderr
    assert not (tmp_path / "off").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["on"], "nothing else in the working folder"
