"""The depth camera: the 5x5 closest-depth grid, exact per cell or from culled MJX ray casting.

Camera (paper III-A, ZED 2): field of view 110 deg (horizontal) x 70 deg (vertical), range
20 m, looking along the UAV's heading, level (the UAV flies at constant altitude with no
pitch or roll).  Rays are cylindrical: ``cols`` azimuths uniformly over the 110 deg
(equiangular), and in each column ``rows`` pinhole rows uniformly in ``z / x`` over
+-tan(35 deg), at pixel centres, row 0 at the top and column 0 at the left.  Equal azimuth
steps keep the narrowest detectable vertical obstacle the same everywhere in the image:
with the default 60 columns (1.83 deg apart) a 0.2 m-radius utility pole (0.4 m wide)
subtends 2.29 deg at 10 m, so some column always hits it.  Pinhole rows keep the view
volume bounded by four planes, as a real depth camera's.

Depth is *planar* (distance along the optical axis, as a depth camera reports it):
``depth = t * d_forward`` for ray parameter ``t`` along the unit direction ``d``.

Two methods give a cell its depth (``CameraConfig.method``):

* ``exact`` (the default): the closest planar depth of any obstacle point in the
  cell's view volume, what a depth camera of any resolution reports there at best.  A cell is
  the cone ``x > 0, u[j+1] <= y/x <= u[j], w[i+1] <= z/x <= w[i]`` (camera frame: x forward,
  y left, z up), bounded by four planes through the camera (:func:`image_edges`); the
  minimiser of ``x`` over (obstacle ∩ cone) is visible, as every point between it and the
  camera is nearer and in the cone.  For a convex primitive and a linear objective the
  minimiser is found among a few candidate points, by the active set at the optimum: none of
  the cone's planes (the primitive's front point; a box's corners), one plane (the front
  point of the primitive's cut by it: a circle's, a capsule's by a closed-form stationary
  point, a box edge's crossing), or two (an edge ray's entry into the primitive)
  (:func:`_sphere_candidates`, :func:`_capsule_candidates`, :func:`_box_candidates`).  Every
  candidate is a feasible point, so the minimum over them is exact.  The function takes any
  cell edges: the 5x5 grid, and the explanation's finer image (each pixel a cell), whose
  cell minimum is then the feature.  A thin cross-arm or pole between two rays is seen.
* ``rays``: the minimum over each cell's ``rows_per_cell x
  cols_per_cell`` rays, cast as below.

How close each comes to a dense camera, and what each costs: ``docs/results.md``.

Both methods cull geoms the same way (below) and share its overflow flag.

Ray casting uses MJX's ray primitives for box, capsule and sphere
(``mujoco/mjx/_src/ray.py``: the same quadratics, cap tests and face test), restated per
component over (geoms x rays) planes in :func:`ray_box`, :func:`ray_capsule` and
:func:`ray_sphere`: XLA:CPU runs MJX's per-ray size-3 dot products as batched matrix
products, about 8x slower.  Tests check them against ``mjx``'s ``ray_geom`` and against
``mujoco.mj_ray``.  They run over a *culled* set of geoms, so that the cost does not grow
with the scene:

1. A static 2D grid (``grid_cell`` metres) lists, per cell and primitive type, every geom
   whose bounding sphere comes within the camera's horizontal reach (20 m planar depth at
   55 deg azimuth is 34.9 m) of any point of the cell, plus a margin.  Looking up the
   UAV's cell gives a fixed-size candidate list (``C`` per type).
2. The image is split into ``col_groups`` vertical strips.  Each strip's view volume is
   bounded by six planes (near, far at 20 m planar depth, its two azimuth edges, top and
   bottom); each candidate's axis-aligned bounding box is tested against them (exact for
   a convex volume: a box that fails a plane lies wholly outside).  Of those that pass, ``K``
   per type (the first in list order, or the nearest: ``CameraConfig.selection``) are ray
   cast for that strip's rays only.  ``K`` is chosen per
   scene from the maximum number that pass over many sampled poses, plus a margin, and
   every step reports ``overflow`` (more passed than ``K`` somewhere): it is 0 in every
   measured run; a non-zero value would mean a possibly missed obstacle.

The ground plane is never within range: at 20 m altitude every ray has ``z / x >= -tan(35
deg)``, so it meets the ground at a planar depth of at least 20 / tan(35 deg) = 28.6 m > 20 m;
it is not cast.

Precision: in float32 a quadratic ray-sphere (or capsule) solve loses accuracy for geoms far
along the ray (``b^2 - ac`` cancels).  Each ray is first advanced to just before the geom's
bounding sphere (``shift``), MJX's primitive is solved from there and the shift added back,
which keeps the error within 1e-3 m of ``mujoco.mj_ray``'s float64 result.  The exact cells
avoid that cancellation by forming each closest approach as a vector (``c - t d``); a point
on a cell's edge plane is given to the cells on both sides by the plane's index, and tested in
the other direction with a slope tolerance of 1e-5 (0.0006 deg), so a cell may also count an
obstacle touching it from outside within that angle.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from xuav_jax._quiet import mujoco
from xuav_jax.scenes.layout import FLIGHT_ALTITUDE
from xuav_jax.sim import features

BOX, CAPSULE, SPHERE = "box", "capsule", "sphere"
METHODS = ("exact", "rays")
PRIMITIVE_TYPES = (BOX, CAPSULE, SPHERE)
_MJ_TYPE = {
    BOX: int(mujoco.mjtGeom.mjGEOM_BOX),
    CAPSULE: int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    SPHERE: int(mujoco.mjtGeom.mjGEOM_SPHERE),
}


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """Depth camera settings."""

    fov_h_deg: float = 110.0
    """horizontal field of view (ZED 2), degrees"""
    fov_v_deg: float = 70.0
    """vertical field of view (ZED 2), degrees"""
    depth_range: float = features.DEPTH_RANGE
    """maximum planar depth in metres; beyond it a cell is vacant (feature 0)"""
    cols_per_cell: int = 12
    """ray columns per grid column (5 grid columns; the 'rays' method, and the explanation's image)"""
    rows_per_cell: int = 3
    """ray rows per grid row (5 grid rows; the 'rays' method, and the explanation's image)"""
    forward_offset: float = 0.2
    """camera position ahead of the UAV's centre along its heading, metres"""
    grid_cell: float = 10.0
    """cell size of the static culling grid, metres"""
    col_groups: int = 5
    """vertical image strips culled separately (for the 'rays' method it must divide the ray columns)"""
    k_margin: int = 2
    """extra geoms per type cast beyond the sampled maximum that pass the view test"""
    selection: str = "first"
    """which K of a strip's passing candidates are cast: 'first' (in candidate-list order, by a
    prefix-sum compaction) or 'nearest' (``lax.top_k`` on the distance); the same set unless a
    strip overflows K, and then 'nearest' keeps the closest"""
    method: str = "exact"
    """how a cell's depth is found: 'exact' (the closest planar depth of any obstacle point in the
    cell's view volume, found analytically: what an infinitely fine depth camera reports,
    :func:`exact_depth_image`) or 'rays' (the minimum over ``rows_per_cell x cols_per_cell`` rays
    per cell, :func:`cast`)"""

    @property
    def cols(self) -> int:
        return features.GRID_COLS * self.cols_per_cell

    @property
    def rows(self) -> int:
        return features.GRID_ROWS * self.rows_per_cell

    @property
    def num_rays(self) -> int:
        return self.rows * self.cols

    @property
    def horizontal_reach(self) -> float:
        """Largest horizontal distance at which something can be within range, metres."""
        return self.depth_range / math.cos(math.radians(self.fov_h_deg / 2))

    def check(self):
        """The settings the camera can honour (run by :func:`xuav_jax.tree.validate`)."""
        ints = all(int(getattr(self, n)) == getattr(self, n) for n in ("cols_per_cell", "rows_per_cell", "col_groups"))
        return [
            (0.0 < self.fov_h_deg < 180.0, "fov_h_deg must be in (0, 180) degrees (the cells are cones in front of the camera)"),
            (0.0 < self.fov_v_deg < 180.0, "fov_v_deg must be in (0, 180) degrees (the cells are cones in front of the camera)"),
            (self.depth_range > 0.0, "depth_range must be a positive number of metres"),
            (ints and min(self.cols_per_cell, self.rows_per_cell, self.col_groups) >= 1,
             "cols_per_cell, rows_per_cell and col_groups must be >= 1"),
            (self.grid_cell > 0.0, "grid_cell must be > 0"),
            (self.k_margin >= 0, "k_margin must be >= 0"),
            (self.method in METHODS, f"method must be one of: {', '.join(METHODS)}"),
            (self.selection in ("first", "nearest"), "selection must be 'first' or 'nearest'"),
            (self.method != "rays" or self.cols % max(self.col_groups, 1) == 0,
             f"col_groups must divide the ray columns ({self.cols}) of the 'rays' camera"),
        ]


def ray_angles(cfg: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Azimuths (cols,) left to right, radians, and row slopes ``z / x`` (rows,) top to bottom.

    Azimuth is positive to the left (MuJoCo's counter-clockwise yaw), so column 0 is at
    +fov_h/2.
    """
    ha, tv = math.radians(cfg.fov_h_deg), math.tan(math.radians(cfg.fov_v_deg / 2))
    az = ha / 2 - (np.arange(cfg.cols) + 0.5) * ha / cfg.cols
    slope = tv - (np.arange(cfg.rows) + 0.5) * 2 * tv / cfg.rows
    return az, slope


def ray_directions(cfg: CameraConfig) -> np.ndarray:
    """Unit ray directions (rows * cols, 3) in the body frame (x forward, y left, z up), row-major."""
    az, slope = ray_angles(cfg)
    k, a = np.meshgrid(slope, az, indexing="ij")
    d = np.stack([np.cos(a), np.sin(a), k * np.cos(a)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d.reshape(-1, 3)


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
        for i in range(n):
            for j in range(n):
                x0, y0 = cx0[i], cy0[j]
                dx = np.maximum(np.maximum(x0 - a["pos"][:, 0], a["pos"][:, 0] - (x0 + cfg.grid_cell)), 0)
                dy = np.maximum(np.maximum(y0 - a["pos"][:, 1], a["pos"][:, 1] - (y0 + cfg.grid_cell)), 0)
                near = np.hypot(dx, dy) <= reach + a["radius"]
                lists.append(np.nonzero(near)[0])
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


# ----------------------------------------------------------------------------- culling


def camera_pose(xy: jax.Array, yaw: jax.Array, cfg: CameraConfig):
    """World position (3,) of the camera and the body rotation (3, 3) for heading ``yaw``."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    rot = jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=jnp.float32)
    cam = jnp.stack([xy[0] + cfg.forward_offset * c, xy[1] + cfg.forward_offset * s,
                     jnp.asarray(FLIGHT_ALTITUDE, jnp.float32)])
    return cam, rot


def cell_index(tables: SceneTables, xy: jax.Array) -> jax.Array:
    ij = jnp.floor((xy - tables.grid_origin) / tables.grid_cell).astype(jnp.int32)
    ij = jnp.clip(ij, 0, tables.grid_n - 1)
    return ij[0] * tables.grid_n + ij[1]


def strip_planes(cfg: CameraConfig) -> np.ndarray:
    """Outward plane normals and offsets of each strip's view volume, camera frame.

    Returns (col_groups, 6, 4): rows ``(nx, ny, nz, offset)``; a point ``p`` is outside a
    plane when ``n . p > offset``.  (The reference form of the view test; :func:`_in_view`
    evaluates the same planes sharing the strips' common edges.)
    """
    ha, va = math.radians(cfg.fov_h_deg) , math.radians(cfg.fov_v_deg / 2)
    edges = ha / 2 - np.arange(cfg.col_groups + 1) * ha / cfg.col_groups  # left to right
    out = []
    for g in range(cfg.col_groups):
        a, b = edges[g], edges[g + 1]  # left and right azimuth edges
        out.append([
            [-1.0, 0.0, 0.0, 0.0],  # near: behind the camera
            [1.0, 0.0, 0.0, cfg.depth_range],  # far: planar depth beyond range
            [-math.sin(a), math.cos(a), 0.0, 0.0],  # left of the strip
            [math.sin(b), -math.cos(b), 0.0, 0.0],  # right of the strip
            [-math.sin(va), 0.0, math.cos(va), 0.0],  # above
            [-math.sin(va), 0.0, -math.cos(va), 0.0],  # below
        ])
    return np.asarray(out)


def _shared_planes(cfg: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """The planes of :func:`strip_planes` without repeats: the four every strip shares
    (near, far, above, below; (4, 4) rows ``(nx, ny, nz, offset)``) and the ``G + 1`` azimuth
    edges' normals (G + 1, 3), left to right.  Strip ``g`` is bounded by edge ``g``'s normal
    (its left plane) and the negated normal of edge ``g + 1`` (its right plane)."""
    planes = strip_planes(cfg)
    common = planes[0, [0, 1, 4, 5]]
    edges = np.concatenate([planes[:, 2, :3], -planes[-1:, 3, :3]])
    return common, edges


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


# ----------------------------------------------------------------------------- casting


_MINVAL = 1e-15  # mujoco.mjMINVAL


def _quad(b, c, a=None):
    """Both roots of ``a x^2 + 2 b x + c = 0`` as MJX's ``_ray_quad``: inf when absent or < 0."""
    det = b * b - (c if a is None else a * c)
    root = jnp.sqrt(jnp.maximum(det, 0.0))
    inv_a = 1.0 if a is None else 1.0 / jnp.where(jnp.abs(a) < _MINVAL, _MINVAL, a)
    x0, x1 = (-b - root) * inv_a, (-b + root) * inv_a
    bad = det < _MINVAL
    return jnp.where(bad | (x0 < 0), jnp.inf, x0), jnp.where(bad | (x1 < 0), jnp.inf, x1)


def ray_sphere(size, p, v):
    """MJX ``_ray_sphere`` written per component (unit ``v``, so ``a = 1``)."""
    x0, x1 = _quad(v[0] * p[0] + v[1] * p[1] + v[2] * p[2],
                   p[0] * p[0] + p[1] * p[1] + p[2] * p[2] - size[0] * size[0])
    return jnp.where(jnp.isinf(x0), x1, x0)


def ray_capsule(size, p, v):
    """MJX ``_ray_capsule`` written per component: the round side, then both caps."""
    r, h = size[0], size[1]
    x0, x1 = _quad(v[0] * p[0] + v[1] * p[1], p[0] * p[0] + p[1] * p[1] - r * r, v[0] * v[0] + v[1] * v[1])
    x = jnp.where(jnp.isinf(x0), x1, x0)
    x = jnp.where(jnp.abs(p[2] + x * v[2]) <= h, x, jnp.inf)
    for side in (1.0, -1.0):  # top cap, bottom cap: accept only their outer half
        dz = p[2] - side * h
        c0, c1 = _quad(v[0] * p[0] + v[1] * p[1] + v[2] * dz, p[0] * p[0] + p[1] * p[1] + dz * dz - r * r)
        for c in (c0, c1):
            outer = side * (p[2] + c * v[2]) >= h
            x = jnp.where(outer & (c < x), c, x)
    return x


def ray_box(size, p, v):
    """MJX ``_ray_box`` (nearest face hit with ``x >= 0``) as the equivalent slab test."""
    t_near, t_far = -jnp.inf, jnp.inf
    for i in range(3):
        inv = 1.0 / jnp.where(jnp.abs(v[i]) < _MINVAL, _MINVAL, v[i])
        a, b = (-size[i] - p[i]) * inv, (size[i] - p[i]) * inv
        t_near = jnp.maximum(t_near, jnp.minimum(a, b))
        t_far = jnp.minimum(t_far, jnp.maximum(a, b))
    hit = (t_far >= t_near) & (t_far >= 0)
    return jnp.where(hit, jnp.where(t_near >= 0, t_near, t_far), jnp.inf)


RAY_FUNCS = {BOX: ray_box, CAPSULE: ray_capsule, SPHERE: ray_sphere}


def _cast_type(t: PrimitiveTable, rows: jax.Array, kind: str, cam, world_dirs):
    """Ray distances (R,) to the nearest of ``rows`` geoms of one type (inf for a miss).

    Works on (K, R) component planes: XLA:CPU runs MJX's per-ray size-3 dot products as
    batched matrix products, many times slower than these fused element-wise ones.
    """
    pos, mat, size = t.pos[rows], t.mat[rows], t.size[rows]  # (K, 3), (K, 3, 3), (K, 3)
    rel = cam - pos
    # Camera in each local frame (K,) and ray directions in each local frame (K, R).
    p = [(rel * mat[:, :, i]).sum(-1) for i in range(3)]
    d = [world_dirs[:, j][None, :] for j in range(3)]
    v = [mat[:, 0, i][:, None] * d[0] + mat[:, 1, i][:, None] * d[1] + mat[:, 2, i][:, None] * d[2]
         for i in range(3)]
    # Advance each ray to just before the bounding sphere (see the module docstring).
    closest = -(v[0] * p[0][:, None] + v[1] * p[1][:, None] + v[2] * p[2][:, None])
    shift = jnp.maximum(closest - t.radius[rows][:, None] - 1.0, 0.0)  # (K, R)
    start = [p[i][:, None] + shift * v[i] for i in range(3)]
    sz = [size[:, i][:, None] for i in range(3)]
    dist = RAY_FUNCS[kind](sz, start, v) + shift
    dist = jnp.where(rows[:, None] < t.pos.shape[0] - 1, dist, jnp.inf)
    return dist.min(axis=0)


def cast(tables: SceneTables, xy, yaw, cfg: CameraConfig):
    """Culled ray cast: distances along each unit ray (R,), inf for no hit; and overflow."""
    cam, rot = camera_pose(xy, yaw, cfg)
    g = cfg.col_groups
    # (rows, cols, 3) -> (G, rows * cols / G, 3): the rays of each strip.
    dirs = (tables.dirs @ rot.T).reshape(cfg.rows, g, cfg.cols // g, 3)
    dirs = dirs.transpose(1, 0, 2, 3).reshape(g, -1, 3)
    selected, overflow = cull(tables, xy, yaw, cfg)
    dist = jnp.full(dirs.shape[:2], jnp.inf, jnp.float32)
    for kind, rows in zip(PRIMITIVE_TYPES, selected):
        per_strip = jax.vmap(lambda r, d: _cast_type(tables.table(kind), r, kind, cam, d))
        dist = jnp.minimum(dist, per_strip(rows, dirs))
    dist = dist.reshape(g, cfg.rows, cfg.cols // g).transpose(1, 0, 2).reshape(-1)
    return dist, overflow


def planar_depth(tables: SceneTables, dist: jax.Array, cfg: CameraConfig) -> jax.Array:
    """Planar depth image (rows, cols) in metres from ray distances; inf where nothing within range."""
    depth = dist * tables.dirs[:, 0]
    depth = jnp.where(depth <= cfg.depth_range, depth, jnp.inf)
    return depth.reshape(cfg.rows, cfg.cols)


def depth_grid(depth_image: jax.Array, cfg: CameraConfig) -> jax.Array:
    """The 25 depth features (paper III-A) from a planar depth image (rows, cols).

    Closest depth per cell of the 5x5 grid, encoded as ``(range - depth) / range`` (0 =
    vacant), row-major with row 1 at the top; see :mod:`xuav_jax.sim.features`.  Any image whose
    shape the grid divides works (rays, or the exact camera's pixels).
    """
    rows, cols = depth_image.shape
    cells = depth_image.reshape(features.GRID_ROWS, rows // features.GRID_ROWS, features.GRID_COLS, cols // features.GRID_COLS)
    return encode_depth(cells.min(axis=(1, 3)).reshape(-1), cfg)


def encode_depth(closest: jax.Array, cfg: CameraConfig) -> jax.Array:
    """Depth features from closest planar depths (metres, inf = vacant): ``(range - depth) / range``."""
    return jnp.where(closest <= cfg.depth_range, (cfg.depth_range - closest) / cfg.depth_range, 0.0).astype(jnp.float32)


# ----------------------------------------------------------------------------- exact cells

_TOL = 1e-5  # slope tolerance of the in-cell tests (u = y / x, w = z / x): 0.0006 deg
_TINY = 1e-12
EXACT_CONSTANTS = {"slope_tol": _TOL, "tiny": _TINY, "minval": _MINVAL}
"""the exact method's numerical constants, for its ports (the flight report's JavaScript, via the page's manifest)"""


def _check_image(cfg: CameraConfig, rows: int, cols: int) -> None:
    if int(rows) != rows or int(cols) != cols or rows < 1 or cols < 1:
        raise ValueError(f"an image needs at least one row and one column of cells, got {rows} x {cols}")
    if cols % cfg.col_groups:
        raise ValueError(f"col_groups ({cfg.col_groups}) must divide the image columns ({cols})")


def image_edges(cfg: CameraConfig, rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell edges of a ``rows x cols`` image in projective image coordinates (float64).

    Returns ``u`` (cols + 1,): ``y / x = tan(azimuth)`` at the column edges, left to right
    (decreasing; the columns are equiangular in azimuth, as the rays), and ``w`` (rows + 1,):
    ``z / x`` at the row edges, top to bottom (pinhole rows, uniform in ``w``).  Cell ``(i, j)``
    is the view volume ``x > 0, u[j + 1] <= y / x <= u[j], w[i + 1] <= z / x <= w[i]``: a convex
    cone bounded by four planes through the camera.
    """
    _check_image(cfg, rows, cols)
    ha, tv = math.radians(cfg.fov_h_deg), math.tan(math.radians(cfg.fov_v_deg / 2))
    az = ha / 2 - np.arange(cols + 1) * ha / cols
    return np.tan(az), tv - np.arange(rows + 1) * 2 * tv / rows


def _to_camera(t: PrimitiveTable, rows: jax.Array, cam: jax.Array, rot: jax.Array):
    """Geoms ``rows`` (K,) in the camera frame: centres and local axes as component lists
    (``centre[i]``, ``axes[k][i]``, each (K,)), MJCF sizes (K, 3) and which rows are real."""
    c, s = rot[0, 0], rot[1, 0]

    def frame(v):  # world -> camera (x forward, y left, z up) for a yaw-only rotation
        return [v[..., 0] * c + v[..., 1] * s, v[..., 1] * c - v[..., 0] * s, v[..., 2]]

    mat = t.mat[rows]
    return frame(t.pos[rows] - cam), [frame(mat[:, :, k]) for k in range(3)], t.size[rows], rows < t.pos.shape[0] - 1


def _cell_min(u: jax.Array, w: jax.Array, free, on_rows, on_cols, corners) -> jax.Array:
    """Per-cell minimum (n, m) of candidate planar depths ``x`` (inf = none) of a strip of cells.

    ``u`` (m + 1,) and ``w`` (n + 1,) are the cell edges (:func:`image_edges`).  Candidates,
    each a list of groups whose arrays share a shape (any trailing shape ``S``):

    * ``free``: (x, y, z, ok), each ``S``: points anywhere; each cell takes those inside it;
    * ``on_rows``: (x, y, ok), each (n + 1, *S): points on row edge plane ``i`` (``z = w[i] x``),
      taken by rows ``i - 1`` and ``i`` in the columns that hold them;
    * ``on_cols``: (x, z, ok), each (m + 1, *S): points on column edge plane ``j``, taken by
      columns ``j - 1`` and ``j`` in the rows that hold them;
    * ``corners``: x (n + 1, m + 1, *S): points on the edge ray ``(1, u[j], w[i])``, taken by the
      four cells that meet there.

    A point on an edge plane is assigned by the plane's index, not by a test, so it counts on
    both sides; the other coordinate is tested with a tolerance of ``_TOL`` in slope.
    """
    n, m = w.shape[0] - 1, u.shape[0] - 1

    def within(edges, coord, x):  # (len(edges) - 1, *x.shape): which bands hold coord / x
        hi = (edges[:-1] + _TOL).reshape((-1,) + (1,) * x.ndim)
        lo = (edges[1:] - _TOL).reshape((-1,) + (1,) * x.ndim)
        return (coord[None] <= hi * x[None]) & (coord[None] >= lo * x[None])

    def least(v, lead):  # min over every axis after the first ``lead``
        return v.min(axis=tuple(range(lead, v.ndim)))

    best = jnp.full((n, m), jnp.inf, jnp.float32)
    for x, y, z, ok in free:
        hit = ok[None, None] & within(u, y, x)[None] & within(w, z, x)[:, None]  # (n, m, *S)
        best = jnp.minimum(best, least(jnp.where(hit, x[None, None], jnp.inf), 2))
    for x, y, ok in on_rows:
        per_plane = least(jnp.where(ok[None] & within(u, y, x), x[None], jnp.inf), 2).T  # (n + 1, m)
        best = jnp.minimum(best, jnp.minimum(per_plane[:-1], per_plane[1:]))
    for x, z, ok in on_cols:
        per_plane = least(jnp.where(ok[None] & within(w, z, x), x[None], jnp.inf), 2)  # (n, m + 1)
        best = jnp.minimum(best, jnp.minimum(per_plane[:, :-1], per_plane[:, 1:]))
    for x in corners:
        c = least(x, 2)  # (n + 1, m + 1)
        best = jnp.minimum(best, jnp.minimum(jnp.minimum(c[:-1, :-1], c[1:, :-1]), jnp.minimum(c[:-1, 1:], c[1:, 1:])))
    return best


def _edge_rays(u: jax.Array, w: jax.Array):
    """Unit directions (3 x (n + 1, m + 1, 1)) of the cell edge rays ``(1, u[j], w[i])``; the
    first component is also the planar depth per unit ray length."""
    uu, ww = u[None, :, None], w[:, None, None]
    inv = jax.lax.rsqrt(1.0 + uu * uu + ww * ww)
    return [inv, uu * inv, ww * inv]


def _ball_entry(centre, r, dirs) -> jax.Array:
    """Planar depth (n + 1, m + 1, K) where each edge ray enters each ball (0 from inside, inf: misses).

    The closest approach is formed as a vector (``centre - t_c d``), not as ``|c|^2 - t_c^2``,
    which cancels in float32 for far balls."""
    tc = dirs[0] * centre[0] + dirs[1] * centre[1] + dirs[2] * centre[2]
    q2 = sum((centre[i] - tc * dirs[i]) ** 2 for i in range(3))
    half = jnp.sqrt(jnp.maximum(r * r - q2, 0.0))
    hit = (q2 <= r * r) & (tc + half >= 0.0)
    return jnp.where(hit, jnp.maximum(tc - half, 0.0) * dirs[0], jnp.inf)


def _plane_frames(u: jax.Array, w: jax.Array):
    """The edge planes of a strip: row planes ``z = w x`` and column planes ``y = u x``, each as
    (coefficient (L, 1), 1 / sqrt(1 + coefficient^2) (L, 1), the component it bounds)."""
    return ((w[:, None], jax.lax.rsqrt(1.0 + w[:, None] ** 2), 2), (u[:, None], jax.lax.rsqrt(1.0 + u[:, None] ** 2), 1))


def _sphere_candidates(centre, axes, size, ok, u, w):
    """Candidates (see :func:`_cell_min`) for the minimum of x over ball ∩ cell.

    A convex set and a linear objective: the minimiser has 0, 1 or 2 of the cell's planes active:
    the ball's front point ``c - r e_x``; on a plane, the front point of the circle cut by it (its
    centre projected onto the plane, minus its radius along the plane's forward direction); or
    the entry of an edge ray.
    """
    r = size[:, 0]
    free = (centre[0] - r, centre[1], centre[2], ok & (centre[0] - r > 0.0))
    planar = []
    for coef, inv_len, comp in _plane_frames(u, w):
        d = (centre[comp] - coef * centre[0]) * inv_len  # signed distance to the plane (L, K)
        rho2 = r * r - d * d
        x = centre[0] + d * coef * inv_len - jnp.sqrt(jnp.maximum(rho2, 0.0)) * inv_len
        other = jnp.broadcast_to(centre[3 - comp], x.shape)  # y on a row plane, z on a column plane
        planar.append((x, other, ok & (rho2 >= 0.0) & (x > 0.0)))
    corners = jnp.where(ok, _ball_entry(centre, r, _edge_rays(u, w)), jnp.inf)
    return [free], [planar[0]], [planar[1]], [corners]


def _capsule_candidates(centre, axes, size, ok, u, w):
    """Candidates for the minimum of x over capsule ∩ cell (segment A-B, radius r).

    No plane active: the end balls' front points.  One plane: the disk cut from ball(c(s), r)
    has its lowest x at ``f(s) = alpha + beta s - gamma sqrt(r^2 - t(s)^2)``, ``t(s) = delta +
    eps s`` the centre's distance to the plane, convex in s; its stationary point is
    ``t* = -r beta sign(eps) / sqrt(beta^2 + gamma^2 eps^2)``, clamped to the segment (a clamped
    point is an end ball's circle; with ``eps = 0`` f is linear and an end is a minimiser).  Two
    planes: the entry of an edge ray (the round side within the segment, or either end ball).
    """
    r, h = size[:, 0], size[:, 1]
    a = axes[2]
    ends = [[centre[i] - h * a[i] for i in range(3)], [centre[i] + h * a[i] for i in range(3)]]
    free = [(e[0] - r, e[1], e[2], ok & (e[0] - r > 0.0)) for e in ends]
    A = ends[0]
    planar = []
    for coef, inv_len, comp in _plane_frames(u, w):
        # unit normal (-coef e_x + e_comp) * inv_len; forward in-plane direction (e_x + coef e_comp) * inv_len
        delta = (A[comp] - coef * A[0]) * inv_len
        eps = 2.0 * h * (a[comp] - coef * a[0]) * inv_len
        beta = 2.0 * h * a[0] + eps * coef * inv_len  # d/ds of the projected centre's x
        gamma = inv_len
        t_star = -r * beta * jnp.sign(eps) * jax.lax.rsqrt(jnp.maximum(beta * beta + gamma * gamma * eps * eps, _TINY))
        steep = jnp.abs(eps) > _TINY
        s_star = jnp.where(steep, jnp.clip((t_star - delta) / jnp.where(steep, eps, 1.0), 0.0, 1.0),
                           jnp.where(beta > 0.0, 0.0, 1.0))
        t = delta + eps * s_star
        rho2 = r * r - t * t
        cs = [A[i] + s_star * 2.0 * h * a[i] for i in range(3)]
        x = cs[0] + t * coef * inv_len - jnp.sqrt(jnp.maximum(rho2, 0.0)) * inv_len
        planar.append((x, cs[3 - comp], ok & (rho2 >= 0.0) & (x > 0.0)))
    dirs = _edge_rays(u, w)
    best = jnp.minimum(_ball_entry(ends[0], r, dirs), _ball_entry(ends[1], r, dirs))
    # Round side: the infinite cylinder about A-B, accepted where the entry lies along the segment.
    o = [-A[i] for i in range(3)]  # camera relative to A
    oa = o[0] * a[0] + o[1] * a[1] + o[2] * a[2]
    da = dirs[0] * a[0] + dirs[1] * a[1] + dirs[2] * a[2]
    o_perp = [o[i] - oa * a[i] for i in range(3)]
    d_perp = [dirs[i] - da * a[i] for i in range(3)]
    dd = sum(d_perp[i] ** 2 for i in range(3))
    safe = jnp.maximum(dd, _TINY)
    tc = -(o_perp[0] * d_perp[0] + o_perp[1] * d_perp[1] + o_perp[2] * d_perp[2]) / safe
    q2 = sum((o_perp[i] + tc * d_perp[i]) ** 2 for i in range(3))
    half = jnp.sqrt(jnp.maximum(r * r - q2, 0.0) / safe)
    entry = jnp.maximum(tc - half, 0.0)
    along = oa + entry * da
    side = (dd > _TINY) & (q2 <= r * r) & (tc + half >= 0.0) & (along >= 0.0) & (along <= 2.0 * h)
    best = jnp.minimum(best, jnp.where(side, entry * dirs[0], jnp.inf))
    return free, [planar[0]], [planar[1]], [jnp.where(ok, best, jnp.inf)]


_SIGNS = (np.array([-1.0, -1.0, 1.0, 1.0], np.float32), np.array([-1.0, 1.0, -1.0, 1.0], np.float32))


def _box_candidates(centre, axes, size, ok, u, w):
    """Candidates for the minimum of x over box ∩ cell: the vertices of that convex polytope.

    They are the box corners, the crossings of the 12 box edges with the cell edge planes, and
    the entries of the edge rays into the box (where an edge ray leaves it is deeper).
    """
    half = [[size[:, k] * axes[k][i] for i in range(3)] for k in range(3)]  # half[k][i]: (K,)
    signs = np.array(np.meshgrid([-1.0, 1.0], [-1.0, 1.0], [-1.0, 1.0], indexing="ij"), np.float32).reshape(3, 8)
    corner = [centre[i][:, None] + sum(signs[k] * half[k][i][:, None] for k in range(3)) for i in range(3)]  # (K, 8)
    free = [(corner[0], corner[1], corner[2], ok[:, None] & (corner[0] > 0.0))]
    planar = []
    for coef, _, comp in _plane_frames(u, w):
        f = lambda v: v[comp] - coef * v[0]  # noqa: E731  (plane value, zero on the plane, (L, K))
        fc, fh = f(centre), [f(half[k]) for k in range(3)]
        groups = []
        for k in range(3):  # the 4 edges along local axis k: corner = c + s1 h_a + s2 h_b + mu h_k
            a_, b_ = [j for j in range(3) if j != k]
            s1, s2 = _SIGNS
            mid = fc[..., None] + s1 * fh[a_][..., None] + s2 * fh[b_][..., None]  # (L, K, 4)
            steep = jnp.abs(fh[k]) > _TINY  # (L, K); else the 4 edges along k lie parallel to the plane
            mu = -mid * (1.0 / jnp.where(steep, fh[k], 1.0))[..., None]
            point = [centre[i][:, None] + s1 * half[a_][i][:, None] + s2 * half[b_][i][:, None]
                     + mu * half[k][i][:, None] for i in (0, 3 - comp)]
            groups.append((point[0], point[1], ok[:, None] & steep[..., None] & (jnp.abs(mu) <= 1.0) & (point[0] > 0.0)))
        planar.append(groups)  # 3 groups of (L, K, 4)
    # Edge rays (1, u, w): slab test in each box frame, the ray parameter is x itself.
    uu, ww = u[None, :, None], w[:, None, None]
    t_near, t_far = -jnp.inf, jnp.inf
    for k in range(3):
        v = axes[k][0] + uu * axes[k][1] + ww * axes[k][2]  # (n + 1, m + 1, K)
        inv = 1.0 / jnp.where(jnp.abs(v) < _MINVAL, _MINVAL, v)
        o = -(axes[k][0] * centre[0] + axes[k][1] * centre[1] + axes[k][2] * centre[2])  # camera, box frame
        t1, t2 = (-size[:, k] - o) * inv, (size[:, k] - o) * inv
        t_near, t_far = jnp.maximum(t_near, jnp.minimum(t1, t2)), jnp.minimum(t_far, jnp.maximum(t1, t2))
    entry = jnp.maximum(t_near, 0.0)
    corners = jnp.where(ok & (t_far >= entry), entry, jnp.inf)
    return free, planar[0], planar[1], [corners]


_CANDIDATES = {BOX: _box_candidates, CAPSULE: _capsule_candidates, SPHERE: _sphere_candidates}


def _strip_depth(tables: SceneTables, selected, cam, rot, u: jax.Array, w: jax.Array) -> jax.Array:
    """Exact closest planar depth (n, m) in each cell of a strip, over the geoms ``selected``
    (one (K,) row array per type; inf where none, not range-limited)."""
    best = jnp.full((w.shape[0] - 1, u.shape[0] - 1), jnp.inf, jnp.float32)
    for kind, rows in zip(PRIMITIVE_TYPES, selected):
        centre, axes, size, ok = _to_camera(tables.table(kind), rows, cam, rot)
        best = jnp.minimum(best, _cell_min(u, w, *_CANDIDATES[kind](centre, axes, size, ok, u, w)))
    return best


def _in_range(d: jax.Array, cfg: CameraConfig) -> jax.Array:
    return jnp.where(d <= cfg.depth_range, jnp.maximum(d, 0.0), jnp.inf)


def exact_depth_image(tables: SceneTables, xy: jax.Array, yaw: jax.Array, cfg: CameraConfig,
                      rows: int = features.GRID_ROWS, cols: int = features.GRID_COLS):
    """Exact closest planar depth per cell of a ``rows x cols`` image (rows, cols), and overflow.

    Each cell's value is the minimum planar depth ``x`` over every obstacle point in the
    cell's view volume (:func:`image_edges`): the infimum of what a depth camera of any
    resolution reports in that cell (the minimiser is visible, as every point between it and
    the camera is nearer and in the same cone).  ``inf`` where nothing lies within
    ``depth_range``, 0 when the camera is inside an obstacle.  Per strip (``cfg.col_groups``
    of them, which must divide ``cols``) over the geoms that :func:`cull` keeps; for each geom
    the minimum over (primitive ∩ cell) is found among the candidate points of its type
    (:func:`_box_candidates`, :func:`_capsule_candidates`, :func:`_sphere_candidates`), all of
    them feasible points, one of them the minimiser.  The same function serves the 5x5 grid
    and the explanation's finer image (every pixel a small cell), so a cell's minimum over
    its pixels is its feature.
    """
    u_edges, w_edges = image_edges(cfg, rows, cols)
    g = cfg.col_groups
    per = cols // g
    u_strips = jnp.asarray(np.stack([u_edges[i * per:(i + 1) * per + 1] for i in range(g)]), jnp.float32)
    w = jnp.asarray(w_edges, jnp.float32)
    cam, rot = camera_pose(xy, yaw, cfg)
    selected, overflow = cull(tables, xy, yaw, cfg)
    strips = jax.vmap(lambda b, c, s, u: _strip_depth(tables, (b, c, s), cam, rot, u, w))(*selected, u_strips)
    return _in_range(strips.transpose(1, 0, 2).reshape(rows, cols), cfg), overflow


def exact_depth_window(tables: SceneTables, xy: jax.Array, yaw: jax.Array, cfg: CameraConfig,
                       u_edges: jax.Array, w_edges: jax.Array) -> jax.Array:
    """Exact closest planar depth (n, m) in the cells of arbitrary edges (a diagnostic).

    ``u_edges`` (m + 1,) decreasing ``y / x`` and ``w_edges`` (n + 1,) decreasing ``z / x``,
    within the field of view; unculled: every candidate of the pose's culling-grid cell.
    """
    cam, rot = camera_pose(xy, yaw, cfg)
    cell = cell_index(tables, xy)
    selected = tuple(tables.table(k).cells[cell] for k in PRIMITIVE_TYPES)
    return _in_range(_strip_depth(tables, selected, cam, rot, u_edges, w_edges), cfg)


def grid_features(tables: SceneTables, xy: jax.Array, yaw: jax.Array, cfg: CameraConfig):
    """The 25 depth features at a pose (25,) and the culling overflow flag: the env's one call.

    ``cfg.method`` 'exact': :func:`exact_depth_image` on the 5x5 grid (split into
    ``lcm(5, col_groups)`` columns when the strips are finer than the grid); 'rays': the
    minimum over the ray camera's rays in each cell (:func:`cast`, :func:`depth_grid`).
    """
    if cfg.method == "rays":
        dist, overflow = cast(tables, xy, yaw, cfg)
        return depth_grid(planar_depth(tables, dist, cfg), cfg), overflow
    cols = math.lcm(features.GRID_COLS, cfg.col_groups)
    image, overflow = exact_depth_image(tables, xy, yaw, cfg, features.GRID_ROWS, cols)
    return depth_grid(image, cfg), overflow


# ----------------------------------------------------------------------------- distance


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


# ----------------------------------------------------------------------------- features


class BruteForce:
    """The benchmark baseline: ``mjx.ray`` from the camera along every ray against every geom
    of the scene (the UAV's own body excluded)."""

    def __init__(self, model):
        from xuav_jax._quiet import mjx

        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        self._mjx = mjx
        self.model = mjx.put_model(model)
        self.data = mjx.put_data(model, data)
        self.uav_body = int(model.body("uav").id)

    def distances(self, body_dirs: jax.Array, xy: jax.Array, yaw: jax.Array, cfg: CameraConfig) -> jax.Array:
        """Ray distances (R,) along the body-frame unit ``body_dirs`` (R, 3), inf for a miss."""
        cam, rot = camera_pose(xy, yaw, cfg)
        ray = lambda v: self._mjx.ray(self.model, self.data, cam, v, bodyexclude=self.uav_body)  # noqa: E731
        hit, _ = jax.vmap(ray)(body_dirs @ rot.T)
        return jnp.where(hit < 0, jnp.inf, hit)
