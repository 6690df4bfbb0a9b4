"""Where episodes start and end: the goal, start-heading and start-pose tables of a scene.

Resets are table look-ups, so every table holds the depth grid of its poses, computed once
with the env's own camera (:class:`xuav_jax.sim.depth.Camera`, whichever its method), so an
episode's first observation comes from the camera of its steps.  For each workspace centre (one,
or one per tiled layout):

* goal bearings: the bearings whose goal point, ``goal_distance`` from the centre at flight
  altitude, clears every obstacle surface by ``GOAL_CLEARANCE`` (paper V-A: a random goal
  120 m away);
* centre starts: the depth grid at the centre for ``heading_table`` headings (the paper's start);
* random starts (``random_start_prob > 0``): clear spots of the workspace at rest;
* near-goal starts (``near_goal_start_prob > 0``): clear spots a few metres from a table goal.

:func:`build_start_tables` returns them as one :class:`StartTables` (a ``flax.struct``).  The host
side is numpy; the device work is a few compiled programs: the clearance of a batch of points
(one per batch shape) and the depth grids of a batch of poses (one per table length).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from xuav_jax.scenes.layout import FLIGHT_ALTITUDE, GOAL_CLEARANCE, WORKSPACE_HALF
from xuav_jax.scenes.loading import SceneError
from xuav_jax.sim import depth


@dataclasses.dataclass(frozen=True)
class StartConfig:
    """Start poses of training episodes; evaluations always use the paper's centre start."""

    random_start_prob: float = 0.0
    """probability that an episode starts at rest at a random clear spot of its workspace, within goal_distance of its goal, instead of at the centre (0 = the paper's start)"""
    start_table: int = 2048
    """random and near-goal start poses tabulated per workspace (with their depth grids)"""
    start_clearance: float = 3.0
    """metres: a random or near-goal start is at least this far from every obstacle surface"""
    start_clearance_max: float = math.inf
    """metres: and a random start at most this far from the nearest one (inf: anywhere; a few metres: beside an obstacle)"""
    start_facing_obstacle: bool = False
    """random starts face their nearest obstacle (within +-45 deg) instead of a random way"""
    start_border: float = 20.0
    """metres: random starts lie this far inside the workspace edge"""
    random_start_goal_gap: float = 10.0
    """metres: a random start lies at least goal_radius plus this far from its goal"""
    random_start_seed: int = 12345
    """seed of the random-start table"""
    near_goal_start_prob: float = 0.0
    """probability that an episode starts at rest, facing a random way, at a clear spot 1 to 1 + near_goal_reach metres beyond goal_radius from a table goal: the last metres of a flight, which the centre start only reaches at speed"""
    near_goal_reach: float = 12.0
    """metres: how far beyond goal_radius + 1 a near-goal start may lie"""
    near_goal_border: float = 5.0
    """metres: near-goal starts lie this far inside the workspace edge"""
    near_goal_seed: int = 54321
    """seed of the near-goal start table"""

    def check(self):
        return [
            (0.0 <= self.random_start_prob <= 1.0, "random_start_prob must be in [0, 1]"),
            (0.0 <= self.near_goal_start_prob <= 1.0, "near_goal_start_prob must be in [0, 1]"),
            (self.start_table >= 1, "start_table must be >= 1"),
            (self.start_clearance > 0.0, "start_clearance must be > 0"),
            (self.start_clearance_max > self.start_clearance, "start_clearance_max must be > start_clearance"),
            (0.0 <= self.start_border < WORKSPACE_HALF, f"start_border must be in [0, {WORKSPACE_HALF})"),
            (0.0 <= self.near_goal_border < WORKSPACE_HALF, f"near_goal_border must be in [0, {WORKSPACE_HALF})"),
            (self.random_start_goal_gap >= 0.0, "random_start_goal_gap must be >= 0"),
            (self.near_goal_reach > 0.0, "near_goal_reach must be > 0"),
            (self.random_start_seed >= 0 and self.near_goal_seed >= 0, "table seeds must be >= 0"),
        ]


@struct.dataclass
class StartTables:
    """Every table a reset reads; T workspaces, H headings, G goal bearings, N start poses."""

    centres: jax.Array  # (T, 2) workspace centres
    goal_bearings: jax.Array  # (T, G) radians, padded with each row's last real entry
    goal_counts: jax.Array  # (T,) real entries per row
    headings: jax.Array  # (H,) centre-start headings, radians
    centre_depth: jax.Array  # (T, H, cells) depth features at the centre for each heading
    random_xy: jax.Array  # (T, N, 2) random starts (N = 0 when unused)
    random_yaw: jax.Array  # (T, N)
    random_depth: jax.Array  # (T, N, cells)
    near_xy: jax.Array  # (T, N, 2) near-goal starts (N = 0 when unused)
    near_goal: jax.Array  # (T, N, 2) their goals
    near_yaw: jax.Array  # (T, N)
    near_depth: jax.Array  # (T, N, cells)


def clearance_fn(tables: depth.SceneTables):
    """Distance (M,) from planar positions (M, 2) at flight altitude to the nearest obstacle surface,
    and its gradient (M, 2): jitted, numpy float32 in and out."""
    def one(q):
        return depth.nearest_obstacle(tables, jnp.concatenate([q, jnp.full((1,), FLIGHT_ALTITUDE, jnp.float32)]))

    dist, grad = jax.jit(jax.vmap(one)), jax.jit(jax.vmap(jax.grad(one)))
    return (lambda p: np.asarray(dist(np.asarray(p, np.float32))),
            lambda p: np.asarray(grad(np.asarray(p, np.float32))))


def goal_bearings(tables: depth.SceneTables, centres: np.ndarray, goal_distance: float, count: int,
                  clearance=None) -> list[np.ndarray]:
    """Per centre, the bearings (of ``count`` evenly spaced) whose goal clears the obstacles by ``GOAL_CLEARANCE``
    (``clearance``: :func:`clearance_fn`'s first, made here if not given)."""
    bearings = np.arange(count) * 2 * np.pi / count
    clearance = clearance or clearance_fn(tables)[0]
    out = []
    for cx, cy in centres:
        points = np.stack([cx + goal_distance * np.cos(bearings), cy + goal_distance * np.sin(bearings)], -1)
        ok = clearance(points) >= GOAL_CLEARANCE
        if not ok.any():
            raise SceneError("no goal bearing clears the obstacles; the scene is unusable")
        out.append(bearings[ok])
    return out


@functools.partial(jax.jit, static_argnames="cfg")
def _table_grids(tables: depth.SceneTables, xy: jax.Array, yaw: jax.Array, cfg) -> jax.Array:
    """Noiseless depth features (M, cells) of the camera ``cfg`` over ``tables`` at poses (M, 2), (M,), in
    chunks of 64.  The scene is an argument, not a constant: every scene whose tables have the same
    shapes shares the traced and compiled program (within a process, and on disk through the cache)."""
    return jax.lax.map(lambda a: depth.grid_features(tables, a[0], a[1], cfg)[0], (xy, yaw), batch_size=64)


def pose_grids(camera: depth.Camera):
    """Depth features (M, cells) at poses xy (M, 2), yaw (M,) from ``camera`` (noiseless), in chunks
    of 64: numpy float32 in and out; one program per table length (``rays_bruteforce``: per camera)."""
    cells = camera.cfg.layout.num_depth
    if camera.cfg.method == "rays_bruteforce":  # needs the scene's MuJoCo model: the camera's own program
        at = jax.jit(lambda p, y: jax.lax.map(lambda a: camera.features(a[0], a[1])[0], (p, y), batch_size=64))
    else:
        at = functools.partial(_table_grids, camera.tables, cfg=camera.cfg)

    def grids(xy, yaw):
        if len(xy) == 0:
            return np.zeros((0, cells), np.float32)
        return np.asarray(at(np.asarray(xy, np.float32), np.asarray(yaw, np.float32)))

    return grids


def _random_starts(cfg: StartConfig, centres, clearance, away) -> tuple[np.ndarray, np.ndarray]:
    """``start_table`` positions per workspace, uniform over it less ``start_border``, between
    ``start_clearance`` and ``start_clearance_max`` from the nearest surface; their headings."""
    rng = np.random.default_rng(cfg.random_start_seed)
    half = WORKSPACE_HALF - cfg.start_border
    xys, yaws = [], []
    for cx, cy in centres:
        found = np.zeros((0, 2))
        for _ in range(200):
            if len(found) >= cfg.start_table:
                break
            p = rng.uniform(-half, half, size=(2 * cfg.start_table, 2)) + (cx, cy)
            d = clearance(p)
            found = np.concatenate([found, p[(d >= cfg.start_clearance) & (d <= cfg.start_clearance_max)]])[: cfg.start_table]
        if len(found) < cfg.start_table:
            raise SceneError("too few clear random start positions; the scene is unusable")
        yaw = rng.uniform(-np.pi, np.pi, size=cfg.start_table)
        if cfg.start_facing_obstacle:  # -grad d points at the nearest surface
            g = away(found)
            yaw = np.arctan2(-g[:, 1], -g[:, 0]) + rng.uniform(-np.pi / 4, np.pi / 4, size=cfg.start_table)
        xys.append(found)
        yaws.append(np.arctan2(np.sin(yaw), np.cos(yaw)))
    return np.stack(xys), np.stack(yaws)


def _near_goal_starts(cfg: StartConfig, centres, bearings, goal_distance: float, goal_radius: float, clearance):
    """``start_table`` near-goal starts per workspace: a table goal, a position 1 to
    ``1 + near_goal_reach`` m beyond ``goal_radius`` from it, at least ``start_clearance`` from
    every obstacle and ``near_goal_border`` inside the workspace; a random heading."""
    rng = np.random.default_rng(cfg.near_goal_seed)
    out = {"xy": [], "goal": [], "yaw": []}
    for (cx, cy), table in zip(centres, bearings):
        xy, goal = np.zeros((0, 2)), np.zeros((0, 2))
        for _ in range(200):
            if len(xy) >= cfg.start_table:
                break
            b = table[rng.integers(0, len(table), 2 * cfg.start_table)]
            g = np.stack([cx + goal_distance * np.cos(b), cy + goal_distance * np.sin(b)], 1)
            r = goal_radius + 1.0 + cfg.near_goal_reach * rng.uniform(size=len(b))
            phi = rng.uniform(-np.pi, np.pi, len(b))
            p = g + r[:, None] * np.stack([np.cos(phi), np.sin(phi)], 1)
            d = clearance(p)
            ok = (d >= cfg.start_clearance) & np.all(np.abs(p - (cx, cy)) <= WORKSPACE_HALF - cfg.near_goal_border, axis=1)
            xy, goal = np.concatenate([xy, p[ok]])[: cfg.start_table], np.concatenate([goal, g[ok]])[: cfg.start_table]
        if len(xy) < cfg.start_table:
            raise SceneError("too few clear near-goal start positions; the scene is unusable")
        out["xy"].append(xy)
        out["goal"].append(goal)
        out["yaw"].append(rng.uniform(-np.pi, np.pi, cfg.start_table))
    return (np.stack(out[k]) for k in ("xy", "goal", "yaw"))


def build_start_tables(camera: depth.Camera, centres: np.ndarray, cfg: StartConfig, *, goal_distance: float,
                       goal_radius: float, goal_table: int, heading_table: int) -> StartTables:
    """Every start and goal table of a scene (host side, once), the depth grids by ``camera``."""
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    clearance, away = clearance_fn(camera.tables)
    per_tile = goal_bearings(camera.tables, centres, goal_distance, goal_table, clearance)
    width = max(len(b) for b in per_tile)
    headings = f32(np.arange(heading_table) * 2 * np.pi / heading_table - np.pi)
    t = len(centres)
    empty = (np.zeros((t, 0, 2)), np.zeros((t, 0)))
    random_xy, random_yaw = _random_starts(cfg, centres, clearance, away) if cfg.random_start_prob > 0 else empty
    stored = [np.asarray(f32(b), np.float64) for b in per_tile]  # the bearings as the goal table holds them
    near_xy, near_goal, near_yaw = (_near_goal_starts(cfg, centres, stored, goal_distance, goal_radius, clearance)
                                    if cfg.near_goal_start_prob > 0 else (*empty[:1], *empty))
    # per workspace and table: one jitted program per table length (H headings, N start poses)
    grids = pose_grids(camera)
    cells = camera.cfg.layout.num_depth
    centre = np.stack([grids(np.broadcast_to(c, (heading_table, 2)), headings) for c in f32(centres)])
    random_depth, near_depth = (np.stack([grids(p, y) for p, y in zip(f32(xy), f32(yaw))]).reshape(yaw.shape + (cells,))
                                for xy, yaw in ((random_xy, random_yaw), (near_xy, near_yaw)))
    put = jax.device_put  # numpy -> device without a compiled program (jnp.asarray compiles one per shape)
    return StartTables(
        centres=put(f32(centres)),
        goal_bearings=put(f32([np.pad(b, (0, width - len(b)), mode="edge") for b in per_tile])),
        goal_counts=put(np.asarray([len(b) for b in per_tile], np.int32)),
        headings=put(headings),
        centre_depth=put(centre),
        random_xy=put(f32(random_xy)), random_yaw=put(f32(random_yaw)), random_depth=put(random_depth),
        near_xy=put(f32(near_xy)), near_goal=put(f32(near_goal)), near_yaw=put(f32(near_yaw)), near_depth=put(near_depth),
    )
