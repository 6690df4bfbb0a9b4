"""The nearest obstacle surface to a point (the crash test and the d_obs of eq. (4)): signed
distances to the culled primitives."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from xuav_jax.sim.depth.geometry import BOX, CAPSULE, PRIMITIVE_TYPES
from xuav_jax.sim.depth.tables import SceneTables, cell_index


def _sdf(kind: str, local: jax.Array, size: jax.Array) -> jax.Array:
    if kind == BOX:
        q = jnp.abs(local) - size
        return jnp.linalg.norm(jnp.maximum(q, 0.0), axis=-1) + jnp.minimum(q.max(-1), 0.0)
    if kind == CAPSULE:
        z = jnp.clip(local[:, 2], -size[:, 1], size[:, 1])
        return jnp.linalg.norm(local - jnp.stack([0 * z, 0 * z, z], -1), axis=-1) - size[:, 0]
    return jnp.linalg.norm(local, axis=-1) - size[:, 0]


def _candidate_distances(tables: SceneTables, point: jax.Array):
    """Per primitive type: the surface distances (C,) of the point's grid-cell candidates (inf for
    padding) and their table rows (C,)."""
    cell = cell_index(tables, point[:2])
    out = []
    for kind in PRIMITIVE_TYPES:
        t = tables.table(kind)
        rows = t.cells[cell]
        local = jnp.einsum("kji,kj->ki", t.mat[rows], point - t.pos[rows])
        out.append((jnp.where(rows < t.pos.shape[0] - 1, _sdf(kind, local, t.size[rows]), jnp.inf), rows))
    return out


def nearest_obstacle(tables: SceneTables, point: jax.Array) -> jax.Array:
    """True distance d_obs (paper eq. 5) from ``point`` (3,) to the nearest obstacle surface.

    Exact over the point's grid-cell candidates, which hold every geom within the camera's
    reach (> 10 m), so any obstacle that matters to eq. (5) or to a crash is included.
    """
    best = jnp.asarray(jnp.inf, jnp.float32)
    for d, _ in _candidate_distances(tables, point):
        best = jnp.minimum(best, d.min())
    return best


def nearest_geom(tables: SceneTables, point: jax.Array):
    """``(distance, MuJoCo geom id)`` of the obstacle surface nearest ``point`` (3,), as :func:`nearest_obstacle`."""
    per_type = _candidate_distances(tables, point)
    dists = jnp.stack([d.min() for d, _ in per_type])
    ids = jnp.stack([tables.table(k).geom_id[rows[jnp.argmin(d)]] for k, (d, rows) in zip(PRIMITIVE_TYPES, per_type)])
    return dists.min(), ids[jnp.argmin(dists)]
