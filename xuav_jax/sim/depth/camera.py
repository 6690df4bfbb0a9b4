"""The one camera object: the depth features (one per grid cell) of a pose by the configured method (``exact``,
``rays`` or ``rays_bruteforce``), with or without depth noise, and the grid encoding every method
shares."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from xuav_jax.sim.depth.exact import exact_depth_image
from xuav_jax.sim.depth.geometry import CameraConfig
from xuav_jax.sim.depth.rays import BruteForce, cast, planar_depth
from xuav_jax.sim.depth.tables import SceneTables


def depth_grid(depth_image: jax.Array, cfg: CameraConfig) -> jax.Array:
    """The ``grid_rows * grid_cols`` depth features (paper III-A: 25) from a planar depth image (rows, cols).

    Closest depth per cell of the camera's grid, encoded as ``(range - depth) / range`` (0 =
    vacant), row-major with row 1 at the top; see :mod:`xuav_jax.sim.features`.  Any image whose
    shape the grid divides works (rays, or the exact camera's pixels).
    """
    rows, cols = depth_image.shape
    gr, gc = cfg.grid_rows, cfg.grid_cols
    cells = depth_image.reshape(gr, rows // gr, gc, cols // gc)
    return encode_depth(cells.min(axis=(1, 3)).reshape(-1), cfg)


def encode_depth(closest: jax.Array, cfg: CameraConfig) -> jax.Array:
    """Depth features from closest planar depths (metres, inf = vacant): ``(range - depth) / range``."""
    return jnp.where(closest <= cfg.depth_range, (cfg.depth_range - closest) / cfg.depth_range, 0.0).astype(jnp.float32)


def grid_features(tables: SceneTables, xy: jax.Array, yaw: jax.Array, cfg: CameraConfig):
    """The depth features at a pose (grid_rows * grid_cols,) and the culling overflow flag: the env's one call.

    ``cfg.method`` 'exact': :func:`exact_depth_image` on the grid (split into
    ``lcm(grid_cols, col_groups)`` columns when the strips are finer than the grid); 'rays': the
    minimum over the ray camera's rays in each cell (:func:`cast`, :func:`depth_grid`).
    """
    if cfg.method == "rays":
        dist, overflow = cast(tables, xy, yaw, cfg)
        return depth_grid(planar_depth(tables, dist, cfg), cfg), overflow
    cols = math.lcm(cfg.grid_cols, cfg.col_groups)
    image, overflow = exact_depth_image(tables, xy, yaw, cfg, cfg.grid_rows, cols)
    return depth_grid(image, cfg), overflow


class Camera:
    """The depth camera of one scene: ``cfg.method`` picks how a cell gets its depth, and depth
    noise (:class:`xuav_jax.sim.disturbances.DepthNoiseConfig`) perturbs the camera's own image
    of ``cfg.rows x cfg.cols`` pixels whichever method made it.

    * ``exact``: the closest obstacle point of each cell (:func:`exact_depth_image`); without
      noise the grid directly, with noise the exact depth of each pixel;
    * ``rays``: culled ray casting of the ``rows x cols`` rays (:func:`cast`);
    * ``rays_bruteforce``: ``mjx.ray`` along the same rays against every geom (the benchmark
      baseline, :class:`BruteForce`; its overflow flag is always False).
    """

    def __init__(self, cfg: CameraConfig, tables: SceneTables, model=None):
        self.cfg, self.tables = cfg, tables
        self._bruteforce = None
        if cfg.method == "rays_bruteforce":
            if model is None:
                raise ValueError("the rays_bruteforce camera needs the scene's MuJoCo model")
            self._bruteforce = BruteForce(model)

    def image(self, xy: jax.Array, yaw: jax.Array):
        """Planar depth image (rows, cols) in metres, inf where nothing is within range, and the
        culling overflow flag."""
        cfg = self.cfg
        if cfg.method == "exact":
            return exact_depth_image(self.tables, xy, yaw, cfg, cfg.rows, cfg.cols)
        if cfg.method == "rays":
            dist, overflow = cast(self.tables, xy, yaw, cfg)
        else:
            dist, overflow = self._bruteforce.distances(self.tables.dirs, xy, yaw, cfg), jnp.zeros((), jnp.bool_)
        return planar_depth(self.tables, dist, cfg), overflow

    def features(self, xy: jax.Array, yaw: jax.Array, noise=None, key: jax.Array | None = None,
                 strength: jax.Array | None = None):
        """The depth features at a pose (grid_rows * grid_cols,) and the culling overflow flag; with ``noise``
        enabled and a ``key`` to draw it, the grid of the noisy image (``strength`` scales the
        noise: :func:`xuav_jax.sim.disturbances.noisy_image`)."""
        if noise is not None and noise.enabled and key is not None:
            from xuav_jax.sim.disturbances import noisy_image

            image, overflow = self.image(xy, yaw)
            return depth_grid(noisy_image(key, image, noise, self.cfg.depth_range, strength), self.cfg), overflow
        if self.cfg.method == "exact":
            return grid_features(self.tables, xy, yaw, self.cfg)
        image, overflow = self.image(xy, yaw)
        return depth_grid(image, self.cfg), overflow
