"""Suburban scene (the paper's training scene, V-A): houses, trees and utility poles.

Streets run along x and y every ``STREET_PITCH`` metres (one through the origin each way, so
the start is an intersection).  Between them, blocks split into lots hold a house (walls
and a gabled roof of two tilted slabs) and garden trees; utility poles with cross-arms
stand along the street edges.  Houses stay below the 20 m flight level, but are seen by
the downward part of the camera; trees (12-30 m) and poles (15-25 m) are what the UAV must
avoid at altitude.
"""

from __future__ import annotations

import math

import numpy as np

from xuav_jax.scenes.layout import (
    START_CLEAR_RADIUS,
    WORKSPACE_HALF,
    Layout,
    Primitive,
    quat_mul,
    quat_yaw,
)

STREET_PITCH = 60.0  # m between street centre lines
STREET_HALF_WIDTH = 6.0  # m, carriageway half width (kept free of trees and houses)
POLE_SPACING = 36.0  # m between utility poles along a street
POLE_OFFSET = 7.5  # m from the street centre line (the kerb)
HOUSE_PROB = 0.75  # probability that a lot has a house
TREES_PER_LOT = (0, 4)  # inclusive range of garden trees per lot
TREE_HEIGHT = (12.0, 30.0)  # m, total tree height
CANOPY_RADIUS = (2.5, 5.0)  # m
POLE_HEIGHT = (15.0, 25.0)  # m
POLE_RADIUS = (0.2, 0.3)  # m


def _street_lines() -> np.ndarray:
    n = int(WORKSPACE_HALF // STREET_PITCH)
    return np.arange(-n, n + 1) * STREET_PITCH


def _block_spans() -> list[tuple[float, float]]:
    """Intervals between streets (clipped to the workspace) along one axis."""
    lines = _street_lines()
    edges = [-WORKSPACE_HALF - STREET_HALF_WIDTH] + list(lines) + [WORKSPACE_HALF + STREET_HALF_WIDTH]
    spans = []
    for a, b in zip(edges[:-1], edges[1:]):
        lo, hi = a + STREET_HALF_WIDTH + 1.0, b - STREET_HALF_WIDTH - 1.0
        lo, hi = max(lo, -WORKSPACE_HALF), min(hi, WORKSPACE_HALF)
        if hi - lo > 8.0:
            spans.append((lo, hi))
    return spans


def _house(rng: np.random.Generator, cx: float, cy: float, lot: float) -> list[Primitive]:
    """Walls (one box) plus a gabled roof made of two tilted slabs."""
    hx = rng.uniform(3.5, min(6.5, lot / 2 - 2.0))
    hy = rng.uniform(3.5, min(5.5, lot / 2 - 2.0))
    wall_h = rng.uniform(3.0, 7.0)  # m: one or two storeys
    yaw = rng.choice([0.0, math.pi / 2]) + rng.uniform(-0.08, 0.08)
    pitch = math.radians(rng.uniform(25.0, 40.0))
    q = quat_yaw(yaw)
    prims = [
        Primitive("box", (cx, cy, wall_h / 2), (hx, hy, wall_h / 2), q, "house", "brick")
    ]
    # Ridge along the local x axis; each slab spans half the local y width, tilted about x.
    thick = 0.15
    half_run = hy + 0.4  # eaves overhang
    slab_half_len = half_run / 2 / math.cos(pitch)
    rise = half_run * math.tan(pitch)
    c, s = math.cos(yaw), math.sin(yaw)
    for side in (-1.0, 1.0):
        ly = side * half_run / 2
        lz = wall_h + rise / 2
        tilt = (math.cos(side * pitch / 2), math.sin(side * pitch / 2), 0.0, 0.0)
        prims.append(
            Primitive(
                "box",
                (cx - s * ly, cy + c * ly, lz),
                (hx + 0.4, slab_half_len, thick),
                quat_mul(q, tilt),
                "roof",
                "roof",
            )
        )
    return prims


def _tree(rng: np.random.Generator, x: float, y: float) -> list[Primitive]:
    height = rng.uniform(*TREE_HEIGHT)
    r = min(rng.uniform(*CANOPY_RADIUS), height / 3)
    trunk_r = rng.uniform(0.25, 0.45)
    top_of_trunk = height - r  # trunk reaches the canopy centre
    return [
        Primitive("capsule", (x, y, top_of_trunk / 2), (trunk_r, top_of_trunk / 2 - trunk_r), label="trunk", material="bark"),
        Primitive("sphere", (x, y, height - r), (r,), label="canopy", material="leaves"),
    ]


def _pole(rng: np.random.Generator, x: float, y: float, along_x: bool) -> list[Primitive]:
    h = rng.uniform(*POLE_HEIGHT)
    r = rng.uniform(*POLE_RADIUS)
    arm_yaw = math.pi / 2 if along_x else 0.0  # cross-arm perpendicular to the street
    return [
        Primitive("capsule", (x, y, h / 2), (r, h / 2 - r), label="pole", material="wood"),
        Primitive("box", (x, y, h - 0.8), (1.3, 0.08, 0.08), quat_yaw(arm_yaw), "crossarm", "wood"),
    ]


def _clear_of_start(x: float, y: float, radius: float) -> bool:
    return math.hypot(x, y) > START_CLEAR_RADIUS + radius


def generate(seed: int) -> Layout:
    """Suburban layout for ``seed`` (deterministic)."""
    rng = np.random.default_rng(np.random.PCG64(seed))
    prims: list[Primitive] = []
    spans = _block_spans()
    for x0, x1 in spans:
        for y0, y1 in spans:
            nx = max(1, int(round((x1 - x0) / 22.0)))
            ny = max(1, int(round((y1 - y0) / 22.0)))
            lx, ly = (x1 - x0) / nx, (y1 - y0) / ny
            for i in range(nx):
                for j in range(ny):
                    cx, cy = x0 + (i + 0.5) * lx, y0 + (j + 0.5) * ly
                    lot = min(lx, ly)
                    occupied: list[tuple[float, float, float]] = []
                    if rng.random() < HOUSE_PROB and _clear_of_start(cx, cy, lot / 2):
                        house = _house(rng, cx, cy, lot)
                        prims += house
                        occupied.append((cx, cy, max(house[0].size[:2]) + 1.0))
                    for _ in range(rng.integers(TREES_PER_LOT[0], TREES_PER_LOT[1] + 1)):
                        for _try in range(10):
                            tx = rng.uniform(cx - lx / 2 + 1.5, cx + lx / 2 - 1.5)
                            ty = rng.uniform(cy - ly / 2 + 1.5, cy + ly / 2 - 1.5)
                            if all(math.hypot(tx - ox, ty - oy) > orad + 3.0 for ox, oy, orad in occupied) and _clear_of_start(tx, ty, 5.0):
                                prims += _tree(rng, tx, ty)
                                occupied.append((tx, ty, 3.0))
                                break
    # Utility poles along the kerbs of every street, skipping the intersections.
    for line in _street_lines():
        for side in (-1.0, 1.0):
            offset = rng.uniform(0, POLE_SPACING)
            for t in np.arange(-WORKSPACE_HALF + offset, WORKSPACE_HALF, POLE_SPACING):
                t = t + rng.uniform(-3.0, 3.0)
                if abs(t - round(t / STREET_PITCH) * STREET_PITCH) < STREET_HALF_WIDTH + 2.5:
                    continue  # inside an intersection
                for along_x in (True, False):  # a street along x (y = line) or along y
                    px, py = (t, line + side * POLE_OFFSET) if along_x else (line + side * POLE_OFFSET, t)
                    if rng.random() < 0.5 and _clear_of_start(px, py, 1.5):
                        prims += _pole(rng, px, py, along_x)
    return Layout("suburban", seed, tuple(prims))
