"""The depth camera's independent reference: the closest planar depth per grid cell from
``mujoco.mj_multiRay`` (float64) over a dense ray image, and a witness ray cast where the exact
camera reads nearer than the reference (it must find the obstacle there).

The exact camera (:func:`xuav_jax.sim.depth.grid_features`, ``method='exact'``) is a minimum over
every point of a cell, so it is never deeper than any reference ray; the tests check the default
observation and every grid against this reference (``tests/test_depth_exact.py``,
``tests/test_grid.py``) and ``python -m experiments.depth_fidelity`` measures it on poses from
flight (``from tests.depth_reference import ...``).  It lives with the tests, as
``tests/reference.py`` does: the package ships no code that only checks the package.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


def camera_world(xy, yaw, cfg):
    """Camera position (3,) and body rotation (3, 3), float64 (as ``depth.camera_pose``)."""
    from xuav_jax.scenes.layout import FLIGHT_ALTITUDE

    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.array([xy[0] + cfg.forward_offset * c, xy[1] + cfg.forward_offset * s, FLIGHT_ALTITUDE]), rot


class DenseReference:
    """Closest planar depth per grid cell from ``mj_multiRay`` over a dense ray image (float64):
    ``rows x cols`` rays, by default the fewest at least 180 x 720 that the camera's grid divides
    (180 x 720 for 5 x 5 and 3 x 3, 182 x 721 for 7 x 7): the same angular density for every grid."""

    def __init__(self, model, cfg, rows: int | None = None, cols: int | None = None):
        from xuav_jax._quiet import mujoco
        from xuav_jax.sim import depth

        gr, gc = cfg.grid_rows, cfg.grid_cols
        rows = gr * math.ceil(180 / gr) if rows is None else rows
        cols = gc * math.ceil(720 / gc) if cols is None else cols
        if rows % gr or cols % gc:
            raise ValueError(f"the reference image {cols} x {rows} must split into the {gr} x {gc} grid")
        self.mujoco, self.model, self.cfg = mujoco, model, cfg
        self.data = mujoco.MjData(model)
        mujoco.mj_forward(model, self.data)
        ref = dataclasses.replace(cfg, method="rays", cols_per_cell=cols // gc, rows_per_cell=rows // gr, col_groups=1)
        self.rows, self.cols = rows, cols
        self.dirs = depth.ray_directions(ref).astype(np.float64)  # (rows * cols, 3), row-major
        self.uav = int(model.body("uav").id)
        self.cutoff = cfg.depth_range / float(self.dirs[:, 0].min()) + 1.0
        self._dist = np.zeros(len(self.dirs))
        self._geom = np.zeros(len(self.dirs), np.int32)

    def distances(self, cam, world_dirs) -> np.ndarray:
        """Ray distances (n,) along unit ``world_dirs`` (n, 3) from ``cam``, inf where nothing is
        hit within the cutoff (a planar depth is the distance times the body-frame forward component)."""
        n = len(world_dirs)
        dist, geom = np.zeros(n), np.zeros(n, np.int32)
        self.mujoco.mj_multiRay(self.model, self.data, np.asarray(cam, np.float64), world_dirs.reshape(-1).copy(),
                                None, 1, self.uav, geom, dist, None, n, self.cutoff)
        return np.where(dist >= 0, dist, np.inf)

    def image(self, xy, yaw) -> np.ndarray:
        """Planar depth image (rows, cols), inf where nothing is within range."""
        cam, rot = camera_world(xy, yaw, self.cfg)
        d = self.distances(cam, self.dirs @ rot.T) * self.dirs[:, 0]
        d[d > self.cfg.depth_range] = np.inf
        return d.reshape(self.rows, self.cols)

    def cell_at(self, xy, yaw, cell: int, factor: int) -> float:
        """Closest planar depth in one cell (0 .. grid_rows * grid_cols - 1, row-major) from a
        ``factor`` times finer ray image there."""
        ha, tv = math.radians(self.cfg.fov_h_deg), math.tan(math.radians(self.cfg.fov_v_deg / 2))
        gr, gc = self.cfg.grid_rows, self.cfg.grid_cols
        i, j = divmod(cell, gc)
        nc, nr = factor * self.cols // gc, factor * self.rows // gr
        az = ha / 2 - j * ha / gc - (np.arange(nc) + 0.5) * ha / gc / nc
        k = tv - i * 2 * tv / gr - (np.arange(nr) + 0.5) * 2 * tv / gr / nr
        kk, aa = np.meshgrid(k, az, indexing="ij")
        body = np.stack([np.cos(aa), np.sin(aa), kk * np.cos(aa)], -1).reshape(-1, 3)
        body /= np.linalg.norm(body, axis=1, keepdims=True)
        cam, rot = camera_world(xy, yaw, self.cfg)
        d = self.distances(cam, body @ rot.T) * body[:, 0]
        d = d.min()
        return float(d) if d <= self.cfg.depth_range else np.inf

    def cells(self, xy, yaw) -> np.ndarray:
        """Closest planar depth per cell (grid_rows * grid_cols,), row-major, inf = vacant."""
        img = self.image(xy, yaw)
        gr, gc = self.cfg.grid_rows, self.cfg.grid_cols
        return img.reshape(gr, self.rows // gr, gc, self.cols // gc).min(axis=(1, 3)).reshape(-1)


def feature_depths(values: np.ndarray, depth_range: float) -> np.ndarray:
    """Depth features -> planar depth in metres (inf = vacant), float64."""
    v = np.asarray(values, np.float64)
    return np.where(v > 0, depth_range * (1.0 - v), np.inf)


def compare(cam: np.ndarray, ref: np.ndarray, tol: float = 0.1, depth_range: float = 20.0) -> dict:
    """Figures of one camera's cell depths (N, cells) against the reference's (inf = vacant).

    ``within_0.1m_of_reference``: both vacant, or both occupied within ``tol``;
    ``within_0.1m_as_features``: the same on the features' scale, where vacant reads as the
    range (a cell at 19.95 m and a vacant one differ by 0.05 m there)."""
    occ_ref, occ_cam = np.isfinite(ref), np.isfinite(cam)
    both = occ_ref & occ_cam
    diff = np.subtract(cam, ref, out=np.zeros_like(cam), where=both)
    agree = (~occ_ref & ~occ_cam) | (both & (np.abs(diff) <= tol))
    either = occ_ref | occ_cam
    deeper = occ_ref & (~occ_cam | (diff > 1e-3))
    n_occ = max(int(occ_ref.sum()), 1)
    as_features = np.abs(np.minimum(cam, depth_range) - np.minimum(ref, depth_range)) <= tol
    out = {
        "cells": int(cam.size),
        "reference_occupied_cells": int(occ_ref.sum()),
        "within_0.1m_of_reference": float(agree.mean()),
        "within_0.1m_as_features": float(as_features.mean()),
        "within_0.1m_of_reference_occupied_cells": float(agree[either].mean()) if either.any() else 1.0,
        "missed_within_10m": int((occ_ref & (ref <= 10.0) & ~occ_cam).sum()),
        "deeper_by_0.5m_within_10m": int((occ_ref & (ref <= 10.0) & (~occ_cam | (diff >= 0.5))).sum()),
        "reference_closer_by_0.5m_share_of_occupied": float((occ_ref & (~occ_cam | (diff >= 0.5))).sum() / n_occ),
        "vacant_share_of_occupied": float((occ_ref & ~occ_cam).sum() / n_occ),
        "deeper_than_reference_cells": int(deeper.sum()),
        "nearer_than_reference_by_0.1m_cells": int((occ_cam & (~occ_ref | (-diff > tol))).sum()),
        "occupied_where_reference_vacant": int((occ_cam & ~occ_ref).sum()),
    }
    if both.any():
        err = np.abs(diff[both])
        out["abs_error_m_both_occupied"] = {"median": float(np.median(err)), "p99": float(np.quantile(err, 0.99)),
                                           "max": float(err.max())}
        out["signed_error_m_both_occupied"] = {"min": float(diff[both].min()), "max": float(diff[both].max())}
    return out


def witness(ref: DenseReference, window, cfg, xy, yaw, cell: int, levels: int = 4, split: int = 8,
            rays: int = 45) -> tuple[float, float]:
    """Zoom into ``cell`` with the exact function (``levels`` x ``split`` x ``split``), then cast
    ``rays`` x ``rays`` reference rays over the last sub-cell and its 8 neighbours, edges
    included, within the cell (widened by the exact camera's slope tolerance).  The neighbours
    matter where the minimum is the tip of a sliver on a sub-cell's edge.  Returns (exact
    minimum of the last sub-cell, closest reference planar depth over those rays)."""
    import jax.numpy as jnp

    from xuav_jax.sim import depth
    from xuav_jax.sim.depth import exact

    u_all, w_all = depth.image_edges(cfg, cfg.grid_rows, cfg.grid_cols)
    i, j = divmod(cell, cfg.grid_cols)
    u_hi, u_lo, w_hi, w_lo = u_all[j] + exact._TOL, u_all[j + 1] - exact._TOL, w_all[i] + exact._TOL, w_all[i + 1] - exact._TOL
    u0, u1, w0, w1 = u_all[j], u_all[j + 1], w_all[i], w_all[i + 1]
    xy32, yaw32 = jnp.asarray(xy, jnp.float32), jnp.float32(yaw)
    sub = np.inf
    for _ in range(levels):
        ue, we = np.linspace(u0, u1, split + 1), np.linspace(w0, w1, split + 1)
        d = np.asarray(window(xy32, yaw32, jnp.asarray(ue, jnp.float32), jnp.asarray(we, jnp.float32)))
        p, q = np.unravel_index(np.argmin(d), d.shape)
        sub = float(d[p, q])
        u0, u1, w0, w1 = ue[q], ue[q + 1], we[p], we[p + 1]
    du, dw = u0 - u1, w0 - w1
    f = np.linspace(-1.0, 2.0, rays)
    uu, ww = np.meshgrid(np.clip(u1 + f * du, u_lo, u_hi), np.clip(w1 + f * dw, w_lo, w_hi))
    body = np.stack([np.ones(uu.size), uu.ravel(), ww.ravel()], 1)
    body /= np.linalg.norm(body, axis=1, keepdims=True)
    cam, rot = camera_world(xy, yaw, cfg)
    planar = ref.distances(cam, body @ rot.T) * body[:, 0]
    return sub, float(planar.min())
