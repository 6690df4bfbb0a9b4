"""The persistent compilation cache of every command: XLA programs kept on disk, so the second
run of a command loads what the first compiled.

Where: ``$XUAV_JAX_CACHE_DIR`` (else JAX's own ``$JAX_COMPILATION_CACHE_DIR``) if set, else ``$XDG_CACHE_HOME/xuav_jax/jax`` (``~/.cache/xuav_jax/jax``
where ``XDG_CACHE_HOME`` is unset or not an absolute path), in a subfolder per CPU (its model
and instruction-set extensions: XLA:CPU compiles for the host, so a home folder shared by two
machines never hands one the other's code).  ``XUAV_JAX_NO_CACHE=1`` turns it off.  Every
program is kept, however short its compilation: building an env compiles dozens of programs of
under 0.2 s each, which JAX's default (programs of 1 s or more) would compile again every run.

Several processes at once: an entry is written to a temporary file in the folder and renamed
over its name (``os.replace``), so a reader finds a whole entry or none, and a writer killed at
any moment leaves no partial entry (a temp file at most, removed by a later start once it is an
hour old).  JAX's own file cache (``jax._src.lru_cache.LRUCache``, jax 0.10) writes an entry in
place and, without a size cap, unlocked: a reader racing the writer, or a killed writer, leaves a
torn entry that every later run warns about and compiles again.  Size: a start that finds more
than :data:`MAX_BYTES` removes the least recently used entries (a hit refreshes its time).

The cache holds code this user's processes run (JAX's warning: a folder others can write to is
code they can make you run); the folder is made mode 0700.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import platform
import tempfile
import time
from pathlib import Path

import jax
from jax._src import compilation_cache as _jax_cache
from jax._src.compilation_cache_interface import CacheInterface

from xuav_jax import machine

FOLDER_VARIABLE = "XUAV_JAX_CACHE_DIR"
"""environment variable: the cache folder (the per-CPU subfolder goes under it)"""
OFF_VARIABLE = "XUAV_JAX_NO_CACHE"
"""environment variable: any value but empty or ``0`` turns the cache off"""
MAX_BYTES = 4 * 2**30
"""the most a cache folder keeps; a start above it removes the least recently used entries"""
STALE_TEMP_S = 3600.0
"""a temporary file this old is a killed writer's (a live write takes well under a second)"""
_SUFFIX = "-cache"


def cpu_key() -> str:
    """A short name for this CPU (model and the instruction-set extensions XLA:CPU can use)."""
    model, flags = machine.cpuinfo()
    have = set(flags or ())
    text = f"{model}|{platform.machine()}|{','.join(f for f in machine.ISA_FLAGS if f in have)}"
    return "cpu-" + hashlib.sha256(text.encode()).hexdigest()[:12]


def folder(environ=None) -> Path | None:
    """The cache folder the environment ``environ`` (default ``os.environ``) names, or None when
    :data:`OFF_VARIABLE` turns the cache off."""
    env = os.environ if environ is None else environ
    if env.get(OFF_VARIABLE, "").strip() not in ("", "0"):
        return None
    if env.get(FOLDER_VARIABLE) or env.get("JAX_COMPILATION_CACHE_DIR"):
        base = Path(env.get(FOLDER_VARIABLE) or env["JAX_COMPILATION_CACHE_DIR"]).expanduser()
    else:
        xdg = env.get("XDG_CACHE_HOME", "")
        base = (Path(xdg) if os.path.isabs(xdg) else Path.home() / ".cache") / "xuav_jax" / "jax"
    return base / cpu_key()


class AtomicFileCache(CacheInterface):
    """JAX's cache interface over one folder: ``get`` reads ``<key>-cache``, ``put`` renames a
    whole temporary file over it."""

    def __init__(self, path: str | os.PathLike):
        self._path = Path(path)

    def get(self, key: str) -> bytes | None:
        entry = self._path / f"{key}{_SUFFIX}"
        try:
            data = entry.read_bytes()
        except OSError:  # absent, or removed by a pruning start since
            return None
        with contextlib.suppress(OSError):
            os.utime(entry)  # the last use, which pruning keeps
        return data

    def put(self, key: str, value: bytes) -> None:
        entry = self._path / f"{key}{_SUFFIX}"
        if entry.exists():
            return
        fd, tmp = tempfile.mkstemp(prefix=f".{key}.", suffix=".tmp", dir=self._path)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(value)
            os.replace(tmp, entry)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise

    def clear(self) -> None:
        for entry in self._path.glob(f"*{_SUFFIX}"):
            with contextlib.suppress(OSError):
                entry.unlink()


def prune(path: str | os.PathLike, max_bytes: int = MAX_BYTES) -> int:
    """Remove killed writers' temporary files and, above ``max_bytes``, the least recently used
    entries of the cache folder ``path`` until it holds at most 3/4 of ``max_bytes``; the bytes left."""
    entries, total, now = [], 0, time.time()
    with os.scandir(path) as it:
        for e in it:
            try:
                st = e.stat()
            except OSError:
                continue
            if e.name.endswith(_SUFFIX):
                entries.append((st.st_mtime, st.st_size, e.path))
                total += st.st_size
            elif e.name.endswith(".tmp") and now - st.st_mtime > STALE_TEMP_S:
                with contextlib.suppress(OSError):
                    os.unlink(e.path)
    if total > max_bytes:
        for _, size, p in sorted(entries):
            with contextlib.suppress(OSError):
                os.unlink(p)
                total -= size
            if total <= max_bytes * 3 // 4:
                break
    return total


def enable(path: str | os.PathLike | None = None) -> Path | None:
    """Use the cache in ``path`` (default :func:`folder`) for this process's compilations from
    now on; the folder used, or None when the cache is off or the folder cannot be made or
    written (the command then compiles as without a cache).  Every command calls it before its
    first computation (``xuav_jax/__init__.py``)."""
    try:
        path = folder() if path is None else Path(path)
    except RuntimeError:  # no home folder to put it in
        return None
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True, mode=0o700)
        if not os.access(path, os.W_OK | os.X_OK):
            return None
        prune(path)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    _jax_cache.reset_cache()  # also where a computation already ran: JAX checks the cache once
    with _jax_cache._cache_initialized_mutex:
        _jax_cache._cache = AtomicFileCache(path)
        _jax_cache._cache_initialized = True
    return path


def active() -> Path | None:
    """The folder this process's compilations are cached in, or None."""
    cache = _jax_cache._cache
    return cache._path if isinstance(cache, AtomicFileCache) else None
