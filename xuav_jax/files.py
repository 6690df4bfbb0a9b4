"""Whole-or-absent files: the one atomic writer every command uses.

``atomic_write_bytes`` writes to a temporary file in the target's folder (``.<name>.*.tmp``),
fsyncs it, gives it the usual mode (``0o666`` less the umask, 0644 by default) and
``os.replace``s it over the target, so a kill at any moment leaves the previous file or none.
A kill between the write and the replace leaves the temp file, which each command removes on
its next start.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` via a fsynced temp file (mode 0o666 & ~umask) and ``os.replace``."""
    path = Path(path)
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
