"""Independent references the tests check the package against (host side, float64, every geom)."""

import numpy as np


def _sdf(kind, local, size):
    if kind == "box":
        q = np.abs(local) - size
        return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
    if kind == "capsule":
        z = np.clip(local[:, 2], -size[:, 1], size[:, 1])
        return np.linalg.norm(local - np.stack([0 * z, 0 * z, z], -1), axis=-1) - size[:, 0]
    return np.linalg.norm(local, axis=-1) - size[:, 0]


def surface_distance(obstacles: dict, points) -> np.ndarray:
    """Exact distance (M,) (or a float for one point) from points (M, 3) to the nearest surface of
    ``obstacles`` (:func:`xuav_jax.sim.depth.obstacle_arrays`), evaluating every geom."""
    p = np.atleast_2d(np.asarray(points, np.float64))
    best = np.full(len(p), np.inf)
    for kind, a in obstacles.items():
        for pos, mat, size in zip(a["pos"], a["mat"], a["size"]):
            local = (p - pos) @ mat
            best = np.minimum(best, _sdf(kind, local, np.tile(size, (len(p), 1))))
    return float(best[0]) if np.ndim(points) == 1 else best
