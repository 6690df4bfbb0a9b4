"""Whole-or-absent files: the one atomic writer every command uses; the portable names results record.

``atomic_write_bytes`` writes to a temporary file in the target's folder (``.<name>.*.tmp``),
fsyncs it, gives it the usual mode (``0o666`` less the umask, 0644 by default) and
``os.replace``s it over the target, so a kill at any moment leaves the previous file or none.
:func:`writable_folder` checks, before the work, that the results can be written where they
go; :func:`remove_stale_temps` clears what a killed write left.
A signal (:mod:`xuav_jax.signals`) waits for the write in progress, so no temp file is left;
a SIGKILL between the write and the replace leaves one, which each command removes on its
next start.  The writer makes the target's missing folders (and removes them again if the
write fails), refuses to replace anything but a regular file (a device node, a folder, a
symbolic link), and turns what the file system refuses (a full disk, a name longer than it
allows, a read-only folder) into an :class:`OutputError`: one line.

No writer writes through a symbolic link.  The atomic writer works in its folder through a
file descriptor (every name below ``within``, the folder a caller confines it to, opened with
``O_NOFOLLOW``), creates its temp file with ``O_EXCL | O_NOFOLLOW`` and renames it over the
target, which replaces a name and never writes a file elsewhere; :func:`open_regular` opens a
file a writer appends to (a log, a lock) with ``O_NOFOLLOW`` and checks that what it opened is
a regular file.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import os
import secrets
import shutil
import stat
import tempfile
from pathlib import Path

from xuav_jax.errors import UsageError, UserError

NAME_MAX = 255
"""the longest file name (bytes) the writers accept: ext4's, XFS's, btrfs's and APFS's limit"""
TEMP_NAME_CHARS = 200
"""how much of a target's name its temp file's name keeps, so ``.<name>.XXXXXXXX.tmp`` fits NAME_MAX"""
MIN_FREE_BYTES = 1 << 20
"""the free space below which a folder counts as full before anything is written (1 MiB)"""


class OutputError(UserError):
    """An output the file system refuses or that must not be replaced (one line naming it)."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temp_prefix(name: str) -> str:
    """The start of the temp file names of a write of ``name``: ``.<name>.`` (the name cut to
    :data:`TEMP_NAME_CHARS` characters, so the temp name stays within :data:`NAME_MAX`)."""
    return f".{name[:TEMP_NAME_CHARS]}."


def check_name(path: str | os.PathLike, what: str | None = None) -> Path:
    """``path`` unless one of its names is longer than :data:`NAME_MAX` bytes (``OutputError``)."""
    path = Path(path)
    for part in path.parts:
        if len(os.fsencode(part)) > NAME_MAX:
            raise OutputError(f"cannot write {what or path}: the name {part[:24]}... is {len(os.fsencode(part))} bytes, "
                              f"longer than the {NAME_MAX} a file system allows")
    return path


def _kind(mode: int) -> str | None:
    """What a file of ``mode`` is, in words, where a writer must not replace it (None: a regular file)."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISLNK(mode):
        return "a symbolic link; nothing is written or read through one (remove it, or name the file it points to)"
    if stat.S_ISDIR(mode):
        return "a folder; a writer replaces only regular files"
    return "not a regular file (a device, pipe or socket); a writer replaces only regular files"


def check_replaceable(path: str | os.PathLike, what: str | None = None) -> Path:
    """``path`` if it is new or a regular file; else ``OutputError``: a writer never replaces a
    device node, a folder, a socket or a symbolic link (whatever it points to)."""
    path = Path(path)
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return path
    except OSError as e:
        raise refusal(e, path, what) from None
    kind = _kind(mode)
    if kind is not None:
        raise OutputError(f"cannot write {what or path}: it is {kind}")
    return path


def open_regular(path: str | os.PathLike, flags: int, mode: int = 0o666, what: str | None = None) -> int:
    """A file descriptor of ``path`` opened with ``flags | O_NOFOLLOW | O_CLOEXEC | O_NONBLOCK``
    (``O_NONBLOCK``: a pipe planted there cannot block the open); ``OutputError`` in one line when
    ``path`` is a symbolic link, or what was opened is not a regular file, or the file system refuses."""
    path = Path(path)
    verb = "read" if flags & os.O_ACCMODE == os.O_RDONLY else "write"
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK, mode)
    except OSError as e:
        with contextlib.suppress(OSError):
            kind = _kind(os.lstat(path).st_mode)
            if kind is not None:
                raise OutputError(f"cannot {verb} {what or path}: it is {kind}") from None
        raise refusal(e, path, what, verb) from None
    kind = _kind(os.fstat(fd).st_mode)
    if kind is not None:
        os.close(fd)
        raise OutputError(f"cannot {verb} {what or path}: it is {kind}")
    os.set_blocking(fd, True)
    return fd


def read_regular(path: str | os.PathLike, what: str | None = None) -> bytes:
    """The bytes of the regular file ``path``, read without following a link (:func:`open_regular`)."""
    fd = open_regular(path, os.O_RDONLY, what=what)
    with os.fdopen(fd, "rb") as f:
        return f.read()


def check_free_space(folder: str | os.PathLike, need: int = MIN_FREE_BYTES, what: str | None = None) -> None:
    """``OutputError`` unless the file system holding ``folder`` (or its nearest existing parent)
    has ``need`` bytes free."""
    base = Path(os.path.abspath(folder))
    while not base.exists() and base != base.parent:
        base = base.parent
    try:
        free = shutil.disk_usage(base).free
    except OSError:
        return  # no answer (an odd file system): the write itself will say
    if free < need:
        raise OutputError(f"cannot write {what or folder}: the disk holding {base} has {_size(free)} free, "
                          f"{_size(need)} needed; free some space")


def _size(n: int) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n:,} bytes"


def refusal(e: OSError, path, what: str | None = None, verb: str = "write") -> OutputError:
    """The one line of an ``OSError`` writing (``verb``) ``path``."""
    name = what or str(path)
    why = {errno.ENOSPC: "the disk is full", errno.EDQUOT: "the disk quota is used up",
           errno.ENAMETOOLONG: "a name is longer than the file system allows", errno.EROFS: "the file system is read-only",
           errno.EACCES: "permission denied", errno.EPERM: "permission denied"}.get(e.errno, e.strerror or str(e))
    if e.errno == errno.ENOTDIR:  # name the part of the path that is a file, not a folder
        blocker = next((p for p in Path(path).parents if os.path.lexists(p) and not os.path.isdir(p)), None)
        why = f"{blocker} is not a folder" if blocker is not None else why
    return OutputError(f"cannot {verb} {name}: {why}")


def atomic_write_bytes(path: str | os.PathLike, data: bytes, keep_previous: str | os.PathLike | None = None,
                       within: str | os.PathLike | None = None) -> None:
    """Write ``data`` to ``path`` via a fsynced temp file (mode 0o666 & ~umask) and ``os.replace``;
    a SIGINT/SIGTERM/SIGHUP/SIGQUIT during the write stops the command once it is done
    (:mod:`xuav_jax.signals`).  ``keep_previous``: the file of ``path``'s folder that ``path``'s
    current content becomes (a hard link, made once the new bytes are on disk; the one before it
    goes before the write, so the disk holds at most the current file and the new one).
    ``within``: a folder holding ``path`` (a run folder) below which no name may be a symbolic
    link (default: the nearest existing folder of ``path``; the target itself is never one)."""
    from xuav_jax import signals

    stop = signals.active()
    with stop.lock if stop else contextlib.nullcontext():
        _write(Path(path), data, None if keep_previous is None else Path(keep_previous), within)


def save_figure(fig, path: str | os.PathLike, *, within: str | os.PathLike | None = None, **savefig_kwargs) -> None:
    """A matplotlib figure as a whole file or none: ``fig.savefig`` into memory (the format from
    ``path``'s suffix), then :func:`atomic_write_bytes` (``within`` as there)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", **savefig_kwargs)
    atomic_write_bytes(path, buf.getvalue(), within=within)


def save_image(image, path: str | os.PathLike) -> None:
    """A PIL image as a whole PNG (or the format of ``path``'s suffix) or none, as :func:`save_figure`."""
    import io

    buf = io.BytesIO()
    image.save(buf, format=(Path(path).suffix.lstrip(".") or "png").upper().replace("JPG", "JPEG"))
    atomic_write_bytes(path, buf.getvalue())


_FOLDER_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC


def _open_folder(folder: Path, within: Path | None, target: Path) -> tuple[list[int], list[str], int]:
    """``(fds, names, made)``: file descriptors of the nearest existing folder of ``within``
    (default: of ``folder``), reached as named, and of each folder below it down to ``folder``,
    ``names[i]`` the name of ``fds[i + 1]`` in ``fds[i]``; each opened with ``O_NOFOLLOW`` and
    made where missing, ``made`` of them (the last ones).  ``OutputError`` for a link or a file
    on the way."""
    folder = Path(os.path.abspath(folder))
    base = _nearest_existing(folder if within is None else Path(within))
    names = list(folder.relative_to(base).parts)
    try:
        fds = [os.open(base, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)]
    except OSError as e:
        raise (OutputError(f"cannot write {target}: {base} is not a folder") if e.errno == errno.ENOTDIR
               else refusal(e, target)) from None
    made = 0
    try:
        for i, name in enumerate(names):
            try:
                fds.append(os.open(name, _FOLDER_FLAGS, dir_fd=fds[-1]))
                continue
            except FileNotFoundError:
                pass
            except OSError as e:
                where = base.joinpath(*names[:i + 1])
                with contextlib.suppress(OSError):
                    if stat.S_ISLNK(os.lstat(name, dir_fd=fds[-1]).st_mode):
                        raise OutputError(f"cannot write {target}: {where} is a symbolic link; a writer follows none "
                                          f"inside {base} (remove it)") from None
                if e.errno == errno.ENOTDIR:
                    raise OutputError(f"cannot write {target}: {where} is not a folder") from None
                raise
            try:
                os.mkdir(name, dir_fd=fds[-1])
            except FileExistsError:  # made by another process meanwhile
                fds.append(os.open(name, _FOLDER_FLAGS, dir_fd=fds[-1]))
                continue
            made += 1
            try:
                fds.append(os.open(name, _FOLDER_FLAGS, dir_fd=fds[-1]))
            except BaseException:
                made -= 1
                with contextlib.suppress(OSError):
                    os.rmdir(name, dir_fd=fds[-1])
                raise
    except OSError as e:
        _clean(fds, names, made, None)
        raise refusal(e, target) from None
    except BaseException:
        _clean(fds, names, made, None)
        raise
    return fds, names, made


def _write(path: Path, data: bytes, previous: Path | None = None, within: str | os.PathLike | None = None) -> None:
    check_name(path)
    if previous is not None and os.path.abspath(previous.parent) != os.path.abspath(path.parent):
        raise ValueError(f"keep_previous {previous} is not in {path}'s folder")
    fds, names, made = _open_folder(path.parent, None if within is None else Path(within), path)
    tmp = None
    try:
        for name in (path.name, previous and previous.name):
            if name:
                with contextlib.suppress(FileNotFoundError):
                    kind = _kind(os.stat(name, dir_fd=fds[-1], follow_symlinks=False).st_mode)
                    if kind is not None:
                        raise OutputError(f"cannot write {path.parent / name}: it is {kind}")
        exists = _is_file(path.name, fds[-1])
        if previous is not None and exists:
            with contextlib.suppress(FileNotFoundError):  # first: a disk holds at most the last file and the new one
                os.unlink(previous.name, dir_fd=fds[-1])
        fd, tmp = _temp_file(path.name, fds[-1])
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
            os.fchmod(f.fileno(), 0o666 & ~_umask())
        if previous is not None and exists:
            try:
                os.link(path.name, previous.name, src_dir_fd=fds[-1], dst_dir_fd=fds[-1], follow_symlinks=False)
            except OSError:  # no hard links here: the previous file is moved aside instead
                os.replace(path.name, previous.name, src_dir_fd=fds[-1], dst_dir_fd=fds[-1])
        os.replace(tmp, path.name, src_dir_fd=fds[-1], dst_dir_fd=fds[-1])
        tmp = None
    except OSError as e:
        _clean(fds, names, made, tmp)
        raise refusal(e, path) from None
    except BaseException:
        _clean(fds, names, made, tmp)
        raise
    _clean(fds, names, 0, None)


def _is_file(name: str, dir_fd: int) -> bool:
    try:
        return stat.S_ISREG(os.stat(name, dir_fd=dir_fd, follow_symlinks=False).st_mode)
    except FileNotFoundError:
        return False


def _temp_file(name: str, dir_fd: int) -> tuple[int, str]:
    """A new temp file ``.<name>.XXXXXXXX.tmp`` in the folder ``dir_fd`` (mode 0600, never through a link)."""
    for _ in range(100):
        tmp = f"{temp_prefix(name)}{secrets.token_hex(4)}.tmp"
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600,
                           dir_fd=dir_fd), tmp
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temp file name")


def _clean(fds: list[int], names: list[str], made: int, tmp: str | None) -> None:
    """Remove a failed write's temp file and the ``made`` folders it made (innermost first); close ``fds``."""
    with contextlib.suppress(OSError):
        if tmp is not None:
            os.unlink(tmp, dir_fd=fds[-1])
    for i in range(len(fds) - 1, 0, -1):
        os.close(fds[i])
        if len(fds) - i <= made:
            with contextlib.suppress(OSError):
                os.rmdir(names[i - 1], dir_fd=fds[i - 1])
    os.close(fds[0])


# ----------------------------------------------------------------------------- names a result records

PACKAGE = Path(__file__).resolve().parent
"""this installation's package folder (``.../xuav_jax``), wherever it is installed"""


def _inside(path: Path, folder: Path) -> Path | None:
    try:
        return path.relative_to(folder)
    except ValueError:
        return None


def portable(path: str | os.PathLike) -> str:
    """The name of ``path`` a result records, one another machine can use (``/`` separators).

    A file of the package is named from the package, ``xuav_jax/assets/policies/suburban_sac.msgpack``,
    wherever the package is installed (a checkout or ``site-packages``); a file under the
    working folder (the project the commands run in) relative to it, ``runs/eval/urban/episodes.npz``;
    a relative path outside it stays as given (``../other/runs/x``).  Only an absolute path
    outside both keeps its machine's name: there is no portable one (a policy is also named by
    its SHA-256).  :func:`locate` turns a recorded name back into a file."""
    given = Path(path)
    absolute = Path(os.path.abspath(given))
    for candidate in (absolute, absolute.resolve()):
        rel = _inside(candidate, PACKAGE)
        if rel is not None:
            return (Path(PACKAGE.name) / rel).as_posix()
    for cwd in (Path.cwd(), Path.cwd().resolve()):
        rel = _inside(absolute, cwd)
        if rel is not None:
            return rel.as_posix() or "."
    return Path(os.path.normpath(given)).as_posix()


def locate(name: str | os.PathLike) -> Path:
    """The file a recorded name means here: the name itself where it exists (absolute, or relative
    to the working folder); else a package name (``xuav_jax/...``, also inside an old absolute
    path into another checkout's ``.../xuav_jax/assets/...``, or the pre-package ``assets/policies/...``)
    in this installation's package; else the name unchanged (which does not exist)."""
    path = Path(name)
    if path.exists():
        return path
    parts = path.parts
    tail = None
    if PACKAGE.name in parts:
        tail = parts[len(parts) - 1 - parts[::-1].index(PACKAGE.name) + 1:]
    elif "assets" in parts:  # records written before the assets moved into the package
        tail = parts[parts.index("assets"):]
    if tail:
        candidate = PACKAGE.joinpath(*tail)
        if candidate.exists():
            return candidate
    return path


def portable_command(module: str, argv) -> str:
    """``python -m <module> <argv>`` as another machine can run it: shell-quoted, every absolute
    path argument (``/x/y``, ``--out=/x/y``) in its :func:`portable` form."""
    import shlex

    def arg(text: str) -> str:
        key, eq, value = text.partition("=")
        if text.startswith("-") and eq and os.path.isabs(value):
            return f"{key}={portable(value)}"
        return portable(text) if os.path.isabs(text) else text

    return shlex.join(["python", "-m", module, *(arg(str(a)) for a in argv)])


def _nearest_existing(path: Path) -> Path:
    p = Path(os.path.abspath(path))
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def writable_folder(path, what: str | None = None) -> Path:
    """``path`` if it is, or can be made, a folder this process can write files in; else a
    ``UsageError`` naming it.  Creates nothing (a probe file in the nearest existing folder is
    removed at once): call it before the work, make the folder when the first file is written."""
    path = Path(path)
    name = what or str(path)
    check_name(path, name)
    base = _nearest_existing(path)
    if not base.is_dir():
        raise UsageError(f"cannot write to {name}: {base} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".xuav-write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise UsageError(f"cannot write to {name}: {base} is not writable ({e.strerror or e})") from None
    check_free_space(base, what=name)
    return path


def writable_file(path, what: str | None = None) -> Path:
    """``path`` if a file can be written there (its folder by :func:`writable_folder`); creates nothing."""
    path = Path(path)
    name = what or str(path)
    check_name(path, name)  # first: stat of an over-long name raises
    if path.is_dir():
        raise UsageError(f"cannot write {name}: it is a folder")
    check_replaceable(path, name)
    try:
        writable_folder(path.parent, name)
    except UsageError as e:
        raise UsageError(str(e).replace("cannot write to ", "cannot write ", 1)) from None
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"cannot write {name}: it is read-only")
    return path


def remove_stale_temps(*outputs) -> None:
    """Remove the temporary files a killed atomic write of ``outputs`` left (``.<name>.*.tmp*``)."""
    for out in outputs:
        out = Path(out)
        if out.parent.is_dir():
            for stale in out.parent.glob(f"{glob.escape(temp_prefix(out.name))}*.tmp*"):
                try:
                    stale.unlink()
                except OSError:
                    pass
