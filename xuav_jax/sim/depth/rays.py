"""The ray camera: culled ray casting against box, capsule and sphere primitives (MJX's
quadratics restated per component), planar depth from ray distances, and the brute-force
``mjx.ray`` baseline over every geom."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from xuav_jax._quiet import mujoco
from xuav_jax.sim.depth.geometry import BOX, CAPSULE, PRIMITIVE_TYPES, SPHERE, CameraConfig, camera_pose
from xuav_jax.sim.depth.tables import PrimitiveTable, SceneTables, cull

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
