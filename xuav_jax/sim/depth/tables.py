"""What a pose may see: the scene's obstacle primitives as arrays (:class:`SceneTables`, built
once per scene on the host) and the culling that picks, per image strip, the ``K`` geoms of each
type a pose's camera can see (a static 2D grid, then a view-volume test)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from xuav_jax._quiet import mujoco
from xuav_jax.sim.depth.geometry import (
    _MJ_TYPE,
    BOX,
    CAPSULE,
    PRIMITIVE_TYPES,
    CameraConfig,
    _shared_planes,
    camera_pose,
    ray_directions,
)


@struct.dataclass
class PrimitiveTable:
    """Static geoms of one primitive type; row ``n`` (the last) is an inert dummy for padding."""

    pos: jax.Array  # (n + 1, 3) centre
    mat: jax.Array  # (n + 1, 3, 3) rotation, columns = local axes in world
    size: jax.Array  # (n + 1, 3) MJCF size
    radius: jax.Array  # (n + 1,) bounding-sphere radius
    extent: jax.Array  # (n + 1, 3) half-extents of the world axis-aligned bounding box
    geom_id: jax.Array  # (n + 1,) MuJoCo geom id (-1 for the dummy)
    cells: jax.Array  # (num_cells, C) candidate rows per grid cell (n = none)


@struct.dataclass
class SceneTables:
    """Everything the culled caster needs about a scene's static obstacles."""

    box: PrimitiveTable
    capsule: PrimitiveTable
    sphere: PrimitiveTable
    dirs: jax.Array  # (R, 3) body-frame unit ray directions
    grid_origin: jax.Array  # (2,) world xy of the grid's lower-left corner
    grid_cell: float = struct.field(pytree_node=False)
    grid_n: int = struct.field(pytree_node=False)
    k: tuple[int, int, int] = struct.field(pytree_node=False)  # rays cast against this many per type

    def table(self, kind: str) -> PrimitiveTable:
        return getattr(self, kind)


def _bounding_radius(kind: str, size: np.ndarray) -> float:
    if kind == BOX:
        return float(np.linalg.norm(size[:3]))
    if kind == CAPSULE:
        return float(size[0] + size[1])
    return float(size[0])


def _aabb_extent(kind: str, mat: np.ndarray, size: np.ndarray) -> np.ndarray:
    """World axis-aligned half-extents (n, 3) of rotated primitives."""
    if kind == BOX:
        return np.einsum("nij,nj->ni", np.abs(mat), size)
    if kind == CAPSULE:
        return np.abs(mat[:, :, 2]) * size[:, 1:2] + size[:, 0:1]
    return np.repeat(size[:, 0:1], 3, axis=1)


def obstacle_arrays(model) -> dict[str, dict[str, np.ndarray]]:
    """Static obstacle geoms of a MuJoCo scene model, by primitive type (host side).

    Obstacles are the world body's box, capsule and sphere geoms (the ground plane and the
    UAV's own geoms are excluded).
    """
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    out = {}
    for kind, t in _MJ_TYPE.items():
        ids = np.nonzero((model.geom_type == t) & (model.geom_bodyid == 0))[0]
        out[kind] = {
            "pos": data.geom_xpos[ids].copy(),
            "mat": data.geom_xmat[ids].reshape(-1, 3, 3).copy(),
            "size": model.geom_size[ids].copy(),
            "radius": np.array([_bounding_radius(kind, s) for s in model.geom_size[ids]]),
            "extent": _aabb_extent(kind, data.geom_xmat[ids].reshape(-1, 3, 3), model.geom_size[ids]),
            "geom_id": ids.astype(np.int32),
        }
    return out


def build_tables(model, cfg: CameraConfig = CameraConfig(), workspace_half: float = 150.0,
                 sample_poses: int = 20000, seed: int = 0, centres=None) -> SceneTables:
    """Culling grid and primitive tables for a MuJoCo scene model (host side, once).

    ``centres`` (T, 2): the workspace centres of a tiled scene (default: one at the origin);
    the square grid covers every workspace, and K is sized from poses sampled in all of them.
    """
    arrays = obstacle_arrays(model)
    centres = np.zeros((1, 2)) if centres is None else np.asarray(centres, np.float64).reshape(-1, 2)
    margin = 2.0 * cfg.grid_cell  # the grid extends past the workspace for out-of-bounds poses
    lo_xy = centres.min(axis=0) - workspace_half - margin
    span = float((centres.max(axis=0) - centres.min(axis=0)).max()) + 2 * (workspace_half + margin)
    n = int(math.ceil(span / cfg.grid_cell))
    reach = max(cfg.horizontal_reach, 10.0) + cfg.forward_offset + 1.0
    cx0 = lo_xy[0] + np.arange(n) * cfg.grid_cell
    cy0 = lo_xy[1] + np.arange(n) * cfg.grid_cell
    tables = {}
    for kind, a in arrays.items():
        lists = []
        px, py, limit = a["pos"][:, 0], a["pos"][:, 1], reach + a["radius"]
        dy_all = np.maximum(np.maximum(cy0[:, None] - py, py - (cy0[:, None] + cfg.grid_cell)), 0)  # (n, G)
        for i in range(n):  # row by row: only the geoms within reach of the row's x range, every column at once
            dx = np.maximum(np.maximum(cx0[i] - px, px - (cx0[i] + cfg.grid_cell)), 0)
            rows = np.nonzero(dx <= limit)[0]
            near = np.hypot(dx[rows], dy_all[:, rows]) <= limit[rows]  # (n, R), the per-cell test of every geom
            lists.extend(rows[np.nonzero(near[j])[0]] for j in range(n))
        count = len(a["pos"])
        width = max(1, max(len(x) for x in lists))
        cells = np.full((n * n, width), count, np.int32)
        for c, lst in enumerate(lists):
            cells[c, : len(lst)] = lst
        tables[kind] = PrimitiveTable(
            pos=jnp.asarray(np.concatenate([a["pos"], [[0.0, 0.0, -1e4]]]), jnp.float32),
            mat=jnp.asarray(np.concatenate([a["mat"], np.eye(3)[None]]), jnp.float32),
            size=jnp.asarray(np.concatenate([a["size"], [[0.0, 0.0, 0.0]]]), jnp.float32),
            radius=jnp.asarray(np.concatenate([a["radius"], [0.0]]), jnp.float32),
            extent=jnp.asarray(np.concatenate([a["extent"], [[0.0, 0.0, 0.0]]]), jnp.float32),
            geom_id=jnp.asarray(np.concatenate([a["geom_id"], [-1]]), jnp.int32),
            cells=jnp.asarray(cells),
        )
    draft = SceneTables(
        **tables,
        dirs=jnp.asarray(ray_directions(cfg), jnp.float32),
        grid_origin=jnp.asarray(lo_xy, jnp.float32),
        grid_cell=float(cfg.grid_cell),
        grid_n=n,
        k=tuple(int(tables[t].cells.shape[1]) for t in PRIMITIVE_TYPES),
    )
    # Size K from the most geoms that ever pass the view test over sampled poses.
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-workspace_half, workspace_half, (sample_poses, 2))
    xy += centres[rng.integers(0, len(centres), sample_poses)] if len(centres) > 1 else 0.0
    yaw = rng.uniform(-np.pi, np.pi, sample_poses)
    counts = jax.jit(jax.vmap(lambda p, y: visible_counts(draft, p, y, cfg)))(
        jnp.asarray(xy, jnp.float32), jnp.asarray(yaw, jnp.float32))
    counts = np.asarray(counts).max(axis=0)
    k = tuple(int(min(draft.table(t).cells.shape[1], max(1, c + cfg.k_margin)))
              for t, c in zip(PRIMITIVE_TYPES, counts))
    return draft.replace(k=k)


def cell_index(tables: SceneTables, xy: jax.Array) -> jax.Array:
    ij = jnp.floor((xy - tables.grid_origin) / tables.grid_cell).astype(jnp.int32)
    ij = jnp.clip(ij, 0, tables.grid_n - 1)
    return ij[0] * tables.grid_n + ij[1]


def _in_view(t: PrimitiveTable, rows: jax.Array, cam: jax.Array, rot: jax.Array, cfg: CameraConfig):
    """Which candidates' bounding boxes touch each strip's view volume (G, C), and their distance (C,).

    A box is outside a plane when its lowest value of ``n . x`` over its corners exceeds the
    plane's offset; the shared planes are tested once per candidate and each of the ``G + 1``
    azimuth edges once, not six planes per strip.
    """
    common, edges = _shared_planes(cfg)
    common_w = jnp.asarray(common[:, :3], jnp.float32) @ rot.T  # (4, 3) world-frame normals
    edges_w = jnp.asarray(edges, jnp.float32) @ rot.T  # (G + 1, 3)
    centre = t.pos[rows] - cam  # (C, 3)
    ext = t.extent[rows]
    dot = lambda n, x: n[:, 0:1] * x[None, :, 0] + n[:, 1:2] * x[None, :, 1] + n[:, 2:3] * x[None, :, 2]  # noqa: E731
    inside = jnp.all(dot(common_w, centre) - dot(jnp.abs(common_w), ext) <= jnp.asarray(common[:, 3:4], jnp.float32), axis=0)
    inside &= rows < t.pos.shape[0] - 1  # padding
    side = dot(edges_w, centre)  # (G + 1, C)
    spread = dot(jnp.abs(edges_w), ext)
    ok = (side[:-1] - spread[:-1] <= 0.0) & (-side[1:] - spread[1:] <= 0.0) & inside[None, :]  # (G, C)
    dist = jnp.linalg.norm(jnp.maximum(jnp.abs(centre) - ext, 0.0), axis=-1)
    return ok, dist


def visible_counts(tables: SceneTables, xy, yaw, cfg: CameraConfig) -> jax.Array:
    """Most geoms per type that pass any one strip's view test (3,)."""
    cam, rot = camera_pose(xy, yaw, cfg)
    cell = cell_index(tables, xy)
    out = []
    for kind in PRIMITIVE_TYPES:
        t = tables.table(kind)
        ok, _ = _in_view(t, t.cells[cell], cam, rot, cfg)
        out.append(ok.sum(axis=1).max())
    return jnp.stack(out)


def _first_k(ok: jax.Array, rows: jax.Array, k: int, dummy: int) -> jax.Array:
    """Per strip, the first ``k`` candidate rows that pass (G, k), padded with ``dummy``.

    A prefix sum numbers the passing candidates; slot ``j`` takes the one numbered ``j``
    (a one-hot reduction, no sort and no scatter).
    """
    slot = jnp.cumsum(ok, axis=1) - 1  # (G, C) index among the passing ones
    hit = ok[:, None, :] & (slot[:, None, :] == jnp.arange(k)[None, :, None])  # (G, k, C)
    return jnp.where(hit.any(-1), (hit * rows[None, None, :]).sum(-1), dummy).astype(jnp.int32)


def cull(tables: SceneTables, xy, yaw, cfg: CameraConfig):
    """Rows to ray cast per type, each (G, K_type), and whether any strip overflowed K."""
    cam, rot = camera_pose(xy, yaw, cfg)
    cell = cell_index(tables, xy)
    selected, overflow = [], jnp.zeros((), jnp.bool_)
    for kind, k in zip(PRIMITIVE_TYPES, tables.k):
        t = tables.table(kind)
        rows = t.cells[cell]
        dummy = t.pos.shape[0] - 1
        ok, dist = _in_view(t, rows, cam, rot, cfg)
        if k >= rows.shape[0]:
            chosen = jnp.where(ok, rows[None, :], dummy)
        elif cfg.selection == "first":
            chosen = _first_k(ok, rows, k, dummy)
        elif cfg.selection == "nearest":
            score = jnp.where(ok, dist[None, :], jnp.inf)  # (G, C)
            _, idx = jax.lax.top_k(-score, k)  # (G, K)
            chosen = jnp.where(jnp.isfinite(jnp.take_along_axis(score, idx, 1)), rows[idx], dummy)
        else:
            raise ValueError(f"selection must be 'first' or 'nearest', got {cfg.selection!r}")
        selected.append(chosen)
        overflow |= jnp.any(ok.sum(axis=1) > k)
    return tuple(selected), overflow
