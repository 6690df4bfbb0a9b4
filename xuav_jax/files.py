"""Whole-or-absent files: the one atomic writer every command uses; the portable names results record.

``atomic_write_bytes`` writes to a temporary file in the target's folder (``.<name>.*.tmp``),
fsyncs it, gives it the usual mode (``0o666`` less the umask, 0644 by default) and
``os.replace``s it over the target, so a kill at any moment leaves the previous file or none.
A kill between the write and the replace leaves the temp file, which each command removes on
its next start (:func:`remove_stale_temps`).  :func:`writable_folder` checks, before the work,
that the results can be written where they go.
"""

from __future__ import annotations

import contextlib
import glob
import os
import tempfile
from pathlib import Path

from xuav_jax.errors import UsageError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` via a fsynced temp file (mode 0o666 & ~umask) and ``os.replace``;
    a SIGINT/SIGTERM during the write stops the command once it is done (:mod:`xuav_jax.signals`)."""
    from xuav_jax import signals

    stop = signals.active()
    with stop.lock if stop else contextlib.nullcontext():
        _write(Path(path), data)


def save_figure(fig, path: str | os.PathLike, **savefig_kwargs) -> None:
    """A matplotlib figure as a whole file or none: ``fig.savefig`` into memory (the format from
    ``path``'s suffix), then :func:`atomic_write_bytes`."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", **savefig_kwargs)
    atomic_write_bytes(path, buf.getvalue())


def save_image(image, path: str | os.PathLike) -> None:
    """A PIL image as a whole PNG (or the format of ``path``'s suffix) or none, as :func:`save_figure`."""
    import io

    buf = io.BytesIO()
    image.save(buf, format=(Path(path).suffix.lstrip(".") or "png").upper().replace("JPG", "JPEG"))
    atomic_write_bytes(path, buf.getvalue())


def _write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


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
    path such as ``/work/main/xuav_jax/assets/...``, or the pre-package ``assets/policies/...``)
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
    base = _nearest_existing(path)
    if not base.is_dir():
        raise UsageError(f"cannot write to {name}: {base} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".xuav-write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise UsageError(f"cannot write to {name}: {base} is not writable ({e.strerror or e})") from None
    return path


def remove_stale_temps(*outputs) -> None:
    """Remove the temporary files a killed atomic write of ``outputs`` left (``.<name>.*.tmp*``)."""
    for out in outputs:
        out = Path(out)
        if out.parent.is_dir():
            for stale in out.parent.glob(f".{glob.escape(out.name)}.*.tmp*"):
                try:
                    stale.unlink()
                except OSError:
                    pass
