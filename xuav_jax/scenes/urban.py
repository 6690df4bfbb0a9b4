"""Urban scene (the paper's unseen test scene, V-B): a street grid of tall buildings.

Blocks between streets hold one to four buildings (boxes, 25-150 m tall); some blocks hold a
round tower instead (a tall capsule, the castable stand-in for a cylinder).  Buildings are
the only obstacle type, as in the paper.  The origin is a street intersection.
"""

from __future__ import annotations

import math

import numpy as np

from xuav_jax.scenes.layout import START_CLEAR_RADIUS, WORKSPACE_HALF, Layout, Primitive, quat_yaw

STREET_PITCH = 50.0  # m between street centre lines
STREET_HALF_WIDTH = 11.0  # m, half the free width between building faces
BUILDING_HEIGHT = (25.0, 150.0)  # m
TOWER_PROB = 0.15  # probability that a block holds a round tower
SPLIT_PROB = 0.6  # probability that a block is split into several buildings


def generate(seed: int) -> Layout:
    """Urban layout for ``seed`` (deterministic)."""
    rng = np.random.default_rng(np.random.PCG64(seed))
    prims: list[Primitive] = []
    n = int(math.ceil(WORKSPACE_HALF / STREET_PITCH))
    centres = (np.arange(-n, n) + 0.5) * STREET_PITCH
    half_block = STREET_PITCH / 2 - STREET_HALF_WIDTH
    for bx in centres:
        for by in centres:
            if abs(bx) > WORKSPACE_HALF + half_block or abs(by) > WORKSPACE_HALF + half_block:
                continue
            if math.hypot(bx, by) < START_CLEAR_RADIUS + half_block * math.sqrt(2):
                continue
            u = rng.random()
            if u < TOWER_PROB:
                h = rng.uniform(80.0, BUILDING_HEIGHT[1])
                r = rng.uniform(0.6, 0.95) * half_block
                prims.append(Primitive("capsule", (bx, by, h / 2), (r, h / 2 - r), label="tower", material="glass"))
                continue
            if u < TOWER_PROB + SPLIT_PROB:
                nx, ny = rng.integers(1, 3), rng.integers(1, 3)
            else:
                nx, ny = 1, 1
            gap = 3.0  # m alleys between buildings of one block
            wx = (2 * half_block - gap * (nx - 1)) / nx
            wy = (2 * half_block - gap * (ny - 1)) / ny
            for i in range(nx):
                for j in range(ny):
                    cx = bx - half_block + wx / 2 + i * (wx + gap)
                    cy = by - half_block + wy / 2 + j * (wy + gap)
                    h = rng.uniform(*BUILDING_HEIGHT)
                    sx = wx / 2 * rng.uniform(0.8, 1.0)
                    sy = wy / 2 * rng.uniform(0.8, 1.0)
                    mat = ("concrete", "glass", "brick")[int(rng.integers(0, 3))]
                    prims.append(Primitive("box", (cx, cy, h / 2), (sx, sy, h / 2), quat_yaw(0.0), "building", mat))
    return Layout("urban", seed, tuple(prims))
