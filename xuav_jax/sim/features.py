"""The 29 observation features: names, order and normalisation (one source of truth).

Order (paper III-A): the 25 depth-grid features ``Depth_11 .. Depth_55`` row-major
(row 1 = top of the image, column 1 = left), then the four UAV state features.

Depth feature (value in [0, 1]): ``f = (DEPTH_RANGE - depth) / DEPTH_RANGE`` for the
closest planar depth ``depth`` (metres, along the optical axis) in the cell, and
``f = 0`` when nothing lies within ``DEPTH_RANGE`` (vacant).  Larger means closer,
and ``depth = DEPTH_RANGE * (1 - f)`` maps a non-zero feature back to metres exactly.

State features (paper III-A symbols):
  * ``2D Distance``  d_txy / GOAL_DISTANCE       (1.0 at the start, 0 at the goal)
  * ``Relative Yaw`` theta_t / pi, in [-1, 1]; positive = the goal lies to the right,
                     i.e. a positive (right, clockwise) yaw rate reduces it
  * ``Velocity``     planar speed v_txy / V_MAX, in [0, ~1]
  * ``Yaw Rate``     omega_t / OMEGA_MAX, in [-1, 1]; positive = turning right
"""

from __future__ import annotations

import math

GRID_ROWS = 5
GRID_COLS = 5
NUM_DEPTH = GRID_ROWS * GRID_COLS

DEPTH_RANGE = 20.0  # m, ZED 2 range used by the paper
GOAL_DISTANCE = 120.0  # m, start-to-goal distance (paper V-A)
V_MAX = 8.0  # m/s, DJI Matrice 300 planar speed limit
OMEGA_MAX = math.radians(80.0)  # rad/s, paper III-B (omega_max = 80 deg/s)

DEPTH_FEATURES = tuple(
    f"Depth_{r}{c}" for r in range(1, GRID_ROWS + 1) for c in range(1, GRID_COLS + 1)
)
STATE_FEATURES = ("2D Distance", "Relative Yaw", "Velocity", "Yaw Rate")
FEATURE_NAMES = DEPTH_FEATURES + STATE_FEATURES
NUM_FEATURES = len(FEATURE_NAMES)  # 29

IDX_DISTANCE = NUM_DEPTH + 0
IDX_RELATIVE_YAW = NUM_DEPTH + 1
IDX_VELOCITY = NUM_DEPTH + 2
IDX_YAW_RATE = NUM_DEPTH + 3

ACTION_NAMES = ("Velocity", "Yaw Rate")
NUM_ACTIONS = 2

assert NUM_FEATURES == 29


def depth_cell(index: int) -> tuple[int, int]:
    """1-based (row, col) of depth feature ``index`` (0..24)."""
    if not 0 <= index < NUM_DEPTH:
        raise ValueError(f"{index} is not a depth feature index (0..{NUM_DEPTH - 1})")
    return index // GRID_COLS + 1, index % GRID_COLS + 1


def feature_to_depth(value):
    """Depth feature value -> planar depth in metres (``inf`` for vacant, value 0)."""
    import numpy as np

    value = np.asarray(value, dtype=np.float64)
    return np.where(value > 0, DEPTH_RANGE * (1.0 - value), np.inf)


def depth_to_feature(depth):
    """Planar depth in metres -> depth feature value (0 beyond ``DEPTH_RANGE``)."""
    import numpy as np

    depth = np.asarray(depth, dtype=np.float64)
    return np.where(depth < DEPTH_RANGE, (DEPTH_RANGE - depth) / DEPTH_RANGE, 0.0)
