"""Import MuJoCo MJX without its "Failed to import warp" prints reaching users, and without
``MUJOCO_LOG.TXT`` in the working folder.

MuJoCo appends every warning and error to ``MUJOCO_LOG.TXT`` in the current folder (its log
config's ``logto_file``, on by default) besides printing it; a command must not leave files
where it was started, so the file log is turned off here, the one place the package imports
MuJoCo.  The console copy stays: a warning (e.g. "Nan, Inf or huge value in QACC") is still
printed, and MuJoCo's errors still reach Python as exceptions.
"""

from __future__ import annotations

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    import mujoco  # noqa: F401
    from mujoco import mjx  # noqa: F401
    from mujoco.mjx._src.ray import ray_geom  # noqa: F401  (MJX's ray primitives)

if hasattr(mujoco, "MjLogConfig"):  # the log's destinations, one config per process (MuJoCo 4.0 has it)
    _log = mujoco.MjLogConfig.get()
    _log.logto_file = False
    _log.set()

__all__ = ["mujoco", "mjx", "ray_geom"]
