"""The compilation cache when things go wrong: a damaged or cut entry heals with one line at
most, a cache folder others could write is refused in one line, a full cache disk costs one line."""

import errno
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from xuav_jax import compile_cache
from xuav_jax.compile_cache import AtomicFileCache, entry_value

REPO = Path(__file__).resolve().parents[1]


def test_a_damaged_or_cut_entry_is_a_miss_told_once_then_replaced(tmp_path):
    lines = []
    cache = AtomicFileCache(tmp_path, notify=lines.append)
    for key in "abc":
        cache.put(key, key.encode() * 1000)
    data = bytearray((tmp_path / "a-cache").read_bytes())
    data[len(data) // 2] ^= 0x04
    (tmp_path / "a-cache").write_bytes(bytes(data))  # a flipped byte
    (tmp_path / "b-cache").write_bytes((tmp_path / "b-cache").read_bytes()[:500])  # a cut copy
    (tmp_path / "c-cache").write_bytes(b"c" * 1000)  # no entry at all (another tool's file)
    assert [cache.get(key) for key in "abc"] == [None, None, None]
    assert len(lines) == 1 and "damaged" in lines[0] and str(tmp_path) in lines[0], lines
    for key in "abc":  # what JAX does on a miss: compile, then put
        cache.put(key, key.encode() * 1000)
    assert [cache.get(key) for key in "abc"] == [k.encode() * 1000 for k in "abc"]
    assert len(lines) == 1 and not list(tmp_path.glob("*.tmp"))


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MiB tmpfs (None where this process may not mount one)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if shutil.which("mount") is None or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m,mode=0700", "tmpfs", str(disk)],
                                                        capture_output=True).returncode != 0:
        yield None
        return
    try:
        yield disk
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_a_full_cache_disk_costs_one_line_and_leaves_whole_entries(small_disk, tmp_path, monkeypatch):
    folder = small_disk if small_disk is not None else tmp_path / "cache"
    folder.mkdir(exist_ok=True)
    if small_disk is None:  # no tmpfs here: the disk fills after 3 entries
        real, writes = os.fdopen, []

        def filling(fd, mode="r", *a, **k):
            f = real(fd, mode, *a, **k)
            if "w" in mode:
                writes.append(1)
                if len(writes) > 3:
                    f.write = lambda data: (_ for _ in ()).throw(OSError(errno.ENOSPC, "No space left on device"))
            return f

        monkeypatch.setattr(os, "fdopen", filling)
    lines = []
    cache = AtomicFileCache(folder, notify=lines.append)
    for i in range(10):
        cache.put(f"k{i}", bytes([i]) * (600 << 10))
    assert len(lines) == 1 and "the disk is full" in lines[0] and "without storing" in lines[0], lines
    stored = sorted(p.name for p in folder.glob("*-cache"))
    assert 1 <= len(stored) <= 3 and not list(folder.glob(".*.tmp")), sorted(os.listdir(folder))
    assert all(entry_value((folder / name).read_bytes()) is not None for name in stored)


@pytest.mark.parametrize("mode, owner, why", [(0o755, None, "mode 0755"), (0o770, None, "mode 0770"),
                                              (0o700, 12345, "user 12345's, not this user's")])
def test_a_cache_folder_others_could_write_is_refused_in_one_line(tmp_path, mode, owner, why):
    path = tmp_path / "cache" / "cpu-0123456789ab-v2"
    path.mkdir(parents=True)
    os.chmod(path, mode)
    if owner is not None:
        if os.getuid() != 0:
            pytest.skip("only root gives a folder to another user")
        os.chown(path, owner, -1)
    before, lines = compile_cache.active(), []
    assert compile_cache.enable(path, notify=lines.append) is None
    assert len(lines) == 1 and why in lines[0] and "not used" in lines[0] and "chmod 700" in lines[0], lines
    assert compile_cache.active() == before, "the process keeps the cache it had"
    assert stat.S_IMODE(path.stat().st_mode) == mode and not list(path.iterdir())


def test_a_private_folder_passes_and_one_its_group_may_enter_does_not(tmp_path):
    path = tmp_path / "new" / "cpu-0123456789ab-v2"
    path.mkdir(parents=True, mode=0o700)
    assert compile_cache.check_private(path) is None
    os.chmod(path, 0o750)
    assert "mode 0750" in compile_cache.check_private(path)


_PROGRAMS = """
import sys
from xuav_jax import compile_cache
import jax, jax.numpy as jnp
hits = []
jax.monitoring.register_event_listener(lambda name, **kw: hits.append(1) if name == "/jax/compilation_cache/cache_hits" else None)
assert compile_cache.enable(sys.argv[1], notify=lambda line: print("warning:", line, file=sys.stderr)) is not None
total = sum(float(jax.jit(lambda x, k=k: jnp.sin(x * k) + k)(jnp.arange(4.0)).sum()) for k in range(6))
print(f"{total:.6f} {len(hits)}")
"""


def _programs(folder: Path, tmp_path: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONWARNINGS="default")
    return subprocess.run([sys.executable, "-c", _PROGRAMS, str(folder)], env=env, cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
def test_jax_programs_heal_a_damaged_cache_in_one_line(tmp_path):
    """Every entry cut or flipped: the next process compiles them again with one line (JAX warns of
    nothing), and the one after loads every program."""
    folder = tmp_path / "cache"
    first = _programs(folder, tmp_path)
    assert first.returncode == 0 and not first.stderr.strip(), first.stderr
    entries = sorted(folder.glob("*-cache"))
    assert len(entries) >= 6
    for i, entry in enumerate(entries):
        data = bytearray(entry.read_bytes())
        if i % 2:
            data[len(data) // 2] ^= 0x01
        entry.write_bytes(bytes(data if i % 2 else data[: len(data) // 2]))
    second = _programs(folder, tmp_path)
    assert second.returncode == 0, second.stderr
    err = second.stderr.strip().splitlines()
    assert len(err) == 1 and "damaged" in err[0], err
    assert all(entry_value(e.read_bytes()) is not None for e in entries), "every damaged entry replaced"
    third = _programs(folder, tmp_path)
    assert third.returncode == 0 and not third.stderr.strip(), third.stderr
    assert int(third.stdout.split()[1]) >= 6 and third.stdout.split()[0] == first.stdout.split()[0]


@pytest.mark.slow
def test_jax_programs_on_a_full_cache_disk_cost_one_line(small_disk, tmp_path):
    if small_disk is None:
        pytest.skip("no tmpfs can be mounted here (the library test above simulates the full disk)")
    (small_disk / "cache").mkdir(mode=0o700)
    fd = os.open(small_disk / "filler", os.O_WRONLY | os.O_CREAT)
    try:  # fill the disk to its last block
        while os.write(fd, b"x" * 4096):
            pass
    except OSError as e:
        assert e.errno == errno.ENOSPC
    finally:
        os.close(fd)
    run = _programs(small_disk / "cache", tmp_path)
    assert run.returncode == 0, run.stderr
    err = run.stderr.strip().splitlines()
    assert len(err) == 1 and "the disk is full" in err[0] and "without storing" in err[0], err  # not one per program
