"""The exact camera: per cell, the closest planar depth of any obstacle point in the cell's view
volume, from a few candidate points per primitive (see :mod:`xuav_jax.sim.depth`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from xuav_jax.sim.depth.geometry import (
    BOX,
    CAPSULE,
    PRIMITIVE_TYPES,
    SPHERE,
    CameraConfig,
    camera_pose,
    check_strips,
    image_edges,
)
from xuav_jax.sim.depth.rays import _MINVAL
from xuav_jax.sim.depth.tables import PrimitiveTable, SceneTables, cell_index, cull

_TOL = 1e-5  # slope tolerance of the in-cell tests (u = y / x, w = z / x): 0.0006 deg
_TINY = 1e-12
EXACT_CONSTANTS = {"slope_tol": _TOL, "tiny": _TINY, "minval": _MINVAL}
"""the exact method's numerical constants, for its ports (the flight report's JavaScript, via the page's manifest)"""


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
                      rows: int | None = None, cols: int | None = None):
    """Exact closest planar depth per cell of a ``rows x cols`` image (rows, cols), and overflow
    (by default the camera's depth grid, ``cfg.grid_rows x cfg.grid_cols``).

    Each cell's value is the minimum planar depth ``x`` over every obstacle point in the
    cell's view volume (:func:`image_edges`): the infimum of what a depth camera of any
    resolution reports in that cell (the minimiser is visible, as every point between it and
    the camera is nearer and in the same cone).  ``inf`` where nothing lies within
    ``depth_range``, 0 when the camera is inside an obstacle.  Per strip (``cfg.col_groups``
    of them, which must divide ``cols``) over the geoms that :func:`cull` keeps; for each geom
    the minimum over (primitive ∩ cell) is found among the candidate points of its type
    (:func:`_box_candidates`, :func:`_capsule_candidates`, :func:`_sphere_candidates`), all of
    them feasible points, one of them the minimiser.  The same function serves the depth grid
    and the explanation's finer image (every pixel a small cell), so a cell's minimum over
    its pixels is its feature.
    """
    rows, cols = cfg.grid_rows if rows is None else rows, cfg.grid_cols if cols is None else cols
    u_edges, w_edges = image_edges(cfg, rows, cols)
    check_strips(cfg, cols)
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
