"""Import MuJoCo MJX without its "Failed to import warp" prints reaching users."""

from __future__ import annotations

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    import mujoco  # noqa: F401
    from mujoco import mjx  # noqa: F401
    from mujoco.mjx._src.ray import ray_geom  # noqa: F401  (MJX's ray primitives)

__all__ = ["mujoco", "mjx", "ray_geom"]
