"""The persistent compilation cache of every command: XLA programs kept on disk, so the second
run of a command loads what the first compiled.

Where: ``$XUAV_JAX_CACHE_DIR`` (else JAX's own ``$JAX_COMPILATION_CACHE_DIR``) if set, else ``$XDG_CACHE_HOME/xuav_jax/jax`` (``~/.cache/xuav_jax/jax``
where ``XDG_CACHE_HOME`` is unset or not an absolute path), in a subfolder per CPU (its model
and instruction-set extensions: XLA:CPU compiles for the host, so a home folder shared by two
machines never hands one the other's code) and entry format (``cpu-<hash>-v2``: code that
writes another format never reads these entries, nor these code its entries).
``XUAV_JAX_NO_CACHE=1`` turns it off.  Every
program is kept, however short its compilation: building an env compiles dozens of programs of
under 0.2 s each, which JAX's default (programs of 1 s or more) would compile again every run.

Several processes at once: an entry is written to a temporary file in the folder and renamed
over its name (``os.replace``), so a reader finds a whole entry or none, and a writer killed at
any moment leaves no partial entry (a temp file at most, removed by a later start once it is an
hour old).  JAX's own file cache (``jax._src.lru_cache.LRUCache``, jax 0.10) writes an entry in
place and, without a size cap, unlocked: a reader racing the writer, or a killed writer, leaves a
torn entry that every later run warns about and compiles again.  Size: a start that finds more
than :data:`MAX_BYTES` removes the least recently used entries (a hit refreshes its time).

An entry carries the SHA-256 of its program: one that does not match (a cut file, a flipped
byte, a foreign file) is a miss, compiled again and replaced, and one line at most tells of it
per process; a disk that refuses an entry (full, read-only) costs one line too, and the process
stores no further entries.  The lines go to ``notify`` (:func:`enable`'s; every command's says
``warning: ...`` on stderr).

The cache holds code this user's processes run (JAX's warning: a folder others can write to is
code they can make you run): the folder is made mode 0700, and one that is not this user's with
no permission for anyone else (an existing folder of any owner or mode: its name is
predictable) is refused in one line and the process compiles without a cache.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import platform
import stat
import tempfile
import time
import warnings
from pathlib import Path
from typing import Callable

import jax
from jax._src import compilation_cache as _jax_cache
from jax._src.compilation_cache_interface import CacheInterface

from xuav_jax import machine
from xuav_jax.files import refusal

FOLDER_VARIABLE = "XUAV_JAX_CACHE_DIR"
"""environment variable: the cache folder (the per-CPU subfolder goes under it)"""
OFF_VARIABLE = "XUAV_JAX_NO_CACHE"
"""environment variable: any value but empty or ``0`` turns the cache off"""
MAX_BYTES = 4 * 2**30
"""the most a cache folder keeps; a start above it removes the least recently used entries"""
STALE_TEMP_S = 3600.0
"""a temporary file this old is a killed writer's (a live write takes well under a second)"""
ENTRY_VERSION = 2
"""the entry format (:data:`_MAGIC`, a SHA-256, the program), part of the folder's name"""
_SUFFIX = "-cache"
_MAGIC = b"xuav_jax.compile_cache/2\n"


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
    return base / f"{cpu_key()}-v{ENTRY_VERSION}"


def entry_bytes(value: bytes) -> bytes:
    """What an entry's file holds for the program ``value``: :data:`_MAGIC`, its SHA-256, ``value``."""
    return _MAGIC + hashlib.sha256(value).digest() + value


def entry_value(data: bytes) -> bytes | None:
    """The program an entry's file ``data`` holds, or None when it is not a whole entry (cut,
    altered, or not one at all)."""
    start = len(_MAGIC) + 32
    if len(data) < start or not data.startswith(_MAGIC):
        return None
    value = data[start:]
    return value if hashlib.sha256(value).digest() == data[len(_MAGIC):start] else None


def _warn(line: str) -> None:
    warnings.warn(line, stacklevel=3)


class AtomicFileCache(CacheInterface):
    """JAX's cache interface over one folder: ``get`` reads ``<key>-cache`` (a damaged entry is a
    miss), ``put`` renames a whole temporary file over it (a damaged entry healed).  ``notify``
    hears one line the first time an entry is damaged and the first time one cannot be stored
    (after which none is: a full disk costs one line, not one per program)."""

    def __init__(self, path: str | os.PathLike, notify: Callable[[str], None] | None = None):
        self._path = Path(path)
        self._notify = notify or _warn
        self._told: set[str] = set()
        self._storing = True

    def _tell(self, kind: str, line: str) -> None:
        if kind not in self._told:
            self._told.add(kind)
            self._notify(line)

    def get(self, key: str) -> bytes | None:
        entry = self._path / f"{key}{_SUFFIX}"
        try:
            data = entry.read_bytes()
        except OSError:  # absent, or removed by a pruning start since
            return None
        value = entry_value(data)
        if value is None:
            self._tell("damaged", f"compilation cache {self._path}: an entry was damaged (cut or altered); its program "
                                  "is compiled again and the entry replaced")
            return None
        with contextlib.suppress(OSError):
            os.utime(entry)  # the last use, which pruning keeps
        return value

    def put(self, key: str, value: bytes) -> None:
        """Store ``value`` as ``key``'s entry, replacing any (JAX puts only what it compiled: a
        miss, or an entry :meth:`get` found damaged)."""
        if not self._storing:
            return
        entry, tmp = self._path / f"{key}{_SUFFIX}", None
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{key}.", suffix=".tmp", dir=self._path)
            with os.fdopen(fd, "wb") as f:
                f.write(entry_bytes(value))
            os.replace(tmp, entry)
        except OSError as e:
            with contextlib.suppress(OSError, TypeError):
                os.unlink(tmp)
            self._storing = False
            self._tell("store", f"{refusal(e, self._path, f'to the compilation cache {self._path}')}; this process goes on "
                                "compiling without storing its programs")
        except BaseException:
            with contextlib.suppress(OSError, TypeError):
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


def check_private(path: str | os.PathLike) -> str | None:
    """Why the folder ``path`` (links followed) must not hold this user's compiled code, in one
    line: it is not this user's, or others may enter or write it (mode not 0700); None if it may."""
    st = os.stat(path)
    mode = stat.S_IMODE(st.st_mode)
    if st.st_uid == os.getuid() and not mode & 0o077:
        return None
    owner = "this user's" if st.st_uid == os.getuid() else f"user {st.st_uid}'s, not this user's ({os.getuid()})"
    return (f"compilation cache folder {path} is {owner}, mode {mode:04o}: not used, since code others can write there "
            f"would run as this user; make it yours with mode 0700 (chmod 700 {path}), or set {FOLDER_VARIABLE} "
            f"elsewhere ({OFF_VARIABLE}=1: no cache)")


def enable(path: str | os.PathLike | None = None, notify: Callable[[str], None] | None = None) -> Path | None:
    """Use the cache in ``path`` (default :func:`folder`) for this process's compilations from
    now on; the folder used, or None when the cache is off, the folder cannot be made or written,
    or it is refused (:func:`check_private`, said to ``notify`` in one line): the command then
    compiles as without a cache.  ``notify`` (default ``warnings.warn``) also hears the cache's
    lines while the process runs (:class:`AtomicFileCache`).  Every command calls it before its
    first computation (``xuav_jax/__init__.py``)."""
    notify = notify or _warn
    try:
        path = folder() if path is None else Path(path)
    except RuntimeError:  # no home folder to put it in
        return None
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True, mode=0o700)
        path = Path(os.path.realpath(path))  # what was checked is what is used, whatever a link does later
        why = check_private(path)
        if why is not None:
            notify(why)
            return None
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
        _jax_cache._cache = AtomicFileCache(path, notify)
        _jax_cache._cache_initialized = True
    return path


def active() -> Path | None:
    """The folder this process's compilations are cached in, or None."""
    cache = _jax_cache._cache
    return cache._path if isinstance(cache, AtomicFileCache) else None
