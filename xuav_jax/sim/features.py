"""The observation features: names, order and normalisation (one source of truth).

The depth grid has ``rows x cols`` cells (the camera's ``grid_rows`` and ``grid_cols``,
:class:`xuav_jax.sim.depth.CameraConfig`; the paper's 5 x 5 by default), and
:class:`FeatureLayout` derives everything that follows from it: the feature count
(``rows * cols + 4``: 29 for 5 x 5), the names and the indices.  Order (paper III-A): the
depth features ``Depth_11 .. Depth_55`` row-major (row 1 = top of the image, column 1 =
left; ``Depth_<r>_<c>`` when the grid has more than 9 rows or columns, so no name can be
read two ways), then the four UAV state features.

Depth feature (value in [0, 1]): ``f = (R - depth) / R`` for the closest planar depth
``depth`` (metres, along the optical axis) in the cell, and ``f = 0`` when nothing lies
within the camera's range ``R`` (``CameraConfig.depth_range``, :data:`DEPTH_RANGE` = 20 m by
default; vacant).  Larger means closer, and ``depth = R * (1 - f)`` maps a non-zero feature
back to metres exactly.  The range travels with the layout (``FeatureLayout.depth_range``,
:meth:`FeatureLayout.feature_to_depth`), so a reader of an observation takes it from there.

State features (paper III-A symbols), the last four of every layout:
  * ``2D Distance``  d_txy / GOAL_DISTANCE       (1.0 at the start, 0 at the goal)
  * ``Relative Yaw`` theta_t / pi, in [-1, 1]; positive = the goal lies to the right,
                     i.e. a positive (right, clockwise) yaw rate reduces it
  * ``Velocity``     planar speed v_txy / V_MAX, in [0, ~1]
  * ``Yaw Rate``     omega_t / OMEGA_MAX, in [-1, 1]; positive = turning right
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

DEPTH_RANGE = 20.0  # m, ZED 2 range used by the paper
GOAL_DISTANCE = 120.0  # m, start-to-goal distance (paper V-A)
FOV_H_DEG, FOV_V_DEG = 110.0, 70.0  # degrees, the ZED 2's field of view
FORWARD_OFFSET = 0.2  # m, the camera's mount ahead of the UAV's centre
V_MAX = 8.0  # m/s, DJI Matrice 300 planar speed limit
OMEGA_MAX = math.radians(80.0)  # rad/s, paper III-B (omega_max = 80 deg/s)

STATE_FEATURES = ("2D Distance", "Relative Yaw", "Velocity", "Yaw Rate")
DISTANCE, RELATIVE_YAW, VELOCITY, YAW_RATE = -4, -3, -2, -1
"""indices of the state features counted from the end: the same in every layout"""

ACTION_NAMES = ("Velocity", "Yaw Rate")
NUM_ACTIONS = 2


@dataclasses.dataclass(frozen=True)
class FeatureLayout:
    """The observation of a ``rows x cols`` depth grid: names, counts and indices.

    ``CameraConfig.layout`` gives the env's; every consumer of an observation (policy card,
    explanations, report, export, deploy) takes it from there rather than assuming 5 x 5 or 20 m.
    """

    rows: int = 5
    cols: int = 5
    depth_range: float = dataclasses.field(default=DEPTH_RANGE, compare=False)
    """metres: the camera's range, hence feature <-> metres (module docstring); two layouts are
    equal when their grids are (what a policy or a recording must match), whatever their ranges"""

    @property
    def num_depth(self) -> int:
        """depth features: ``rows * cols``"""
        return self.rows * self.cols

    @property
    def num_features(self) -> int:
        """observation size: the depth cells and the four state features"""
        return self.num_depth + len(STATE_FEATURES)

    @functools.cached_property
    def depth_names(self) -> tuple[str, ...]:
        """``Depth_<r><c>`` row-major (``Depth_<r>_<c>`` beyond 9 rows or columns)."""
        sep = "" if max(self.rows, self.cols) <= 9 else "_"
        return tuple(f"Depth_{r}{sep}{c}" for r in range(1, self.rows + 1) for c in range(1, self.cols + 1))

    @functools.cached_property
    def names(self) -> tuple[str, ...]:
        """All feature names in observation order."""
        return self.depth_names + STATE_FEATURES

    @property
    def distance(self) -> int:
        return self.num_depth + 0

    @property
    def relative_yaw(self) -> int:
        return self.num_depth + 1

    @property
    def velocity(self) -> int:
        return self.num_depth + 2

    @property
    def yaw_rate(self) -> int:
        return self.num_depth + 3

    @property
    def shape(self) -> tuple[int, int]:
        return self.rows, self.cols

    def __str__(self) -> str:
        return f"{self.rows}x{self.cols}"

    def is_depth(self, index: int) -> bool:
        """Whether feature ``index`` is a depth cell."""
        return 0 <= index < self.num_depth

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` (F,) float32: the values each feature can take (module docstring): depth
        cells in [0, 1], ``Relative Yaw`` in [-1, 1], ``2D Distance`` and ``Velocity`` >= 0, ``Yaw
        Rate`` any (wind can push the distance, speed and turn past any bound the physics guarantees)."""
        low = np.zeros(self.num_features, np.float32)
        high = np.full(self.num_features, np.inf, np.float32)
        high[: self.num_depth] = 1.0
        low[self.relative_yaw], high[self.relative_yaw] = -1.0, 1.0
        low[self.yaw_rate] = -np.inf
        return low, high

    def depth_cell(self, index: int) -> tuple[int, int]:
        """1-based (row, col) of depth feature ``index`` (0 .. num_depth - 1)."""
        if not self.is_depth(index):
            raise ValueError(f"{index} is not a depth feature index (0..{self.num_depth - 1})")
        return index // self.cols + 1, index % self.cols + 1

    def feature_to_depth(self, value):
        """Depth feature value(s) -> planar depth in metres (``inf`` for vacant, value 0)."""
        value = np.asarray(value, dtype=np.float64)
        return np.where(value > 0, self.depth_range * (1.0 - value), np.inf)

    def depth_to_feature(self, depth):
        """Planar depth(s) in metres -> depth feature value (0 beyond :attr:`depth_range`)."""
        depth = np.asarray(depth, dtype=np.float64)
        return np.where(depth < self.depth_range, (self.depth_range - depth) / self.depth_range, 0.0)


DEFAULT_LAYOUT = FeatureLayout()
"""the paper's 5 x 5 grid (``CameraConfig()``'s)"""


@dataclasses.dataclass(frozen=True)
class Contract:
    """What a policy's inputs mean: the env settings its features depend on, recorded on its card
    (``"contract"``) and compared with the env's at every load (:func:`xuav_jax.sac.checkpoint.check_contract`).

    The grid gives the cells and their order, the field of view and the mount what each cell
    sees, the range the depth encoding (``f = (R - depth) / R``), the goal distance the scale of
    ``2D Distance``.  ``EnvConfig.contract`` gives an env's; the defaults are ``EnvConfig()``'s.
    """

    grid_rows: int = 5
    grid_cols: int = 5
    depth_range: float = DEPTH_RANGE
    fov_h_deg: float = FOV_H_DEG
    fov_v_deg: float = FOV_V_DEG
    forward_offset: float = FORWARD_OFFSET
    goal_distance: float = GOAL_DISTANCE

    PATHS = {"grid_rows": "env.camera.grid_rows", "grid_cols": "env.camera.grid_cols",
             "depth_range": "env.camera.depth_range", "fov_h_deg": "env.camera.fov_h_deg",
             "fov_v_deg": "env.camera.fov_v_deg", "forward_offset": "env.camera.forward_offset",
             "goal_distance": "env.goal_distance"}
    """each field's path in the config tree (the ``--set`` that changes it)"""

    @property
    def layout(self) -> FeatureLayout:
        """The observation of this contract: its grid and depth encoding."""
        return FeatureLayout(self.grid_rows, self.grid_cols, float(self.depth_range))

    def differences(self, other: "Contract") -> list[str]:
        """The fields in which ``other`` differs from this contract, in field order."""
        return [f.name for f in dataclasses.fields(self) if getattr(self, f.name) != getattr(other, f.name)]

# The default layout's values, for code and tests about the shipped 5 x 5 policy only; code that
# reads an observation takes its layout from the camera config (``cfg.camera.layout``).
GRID_ROWS, GRID_COLS = DEFAULT_LAYOUT.shape
NUM_DEPTH = DEFAULT_LAYOUT.num_depth
DEPTH_FEATURES = DEFAULT_LAYOUT.depth_names
FEATURE_NAMES = DEFAULT_LAYOUT.names
NUM_FEATURES = DEFAULT_LAYOUT.num_features  # 29
IDX_DISTANCE = DEFAULT_LAYOUT.distance
IDX_RELATIVE_YAW = DEFAULT_LAYOUT.relative_yaw
IDX_VELOCITY = DEFAULT_LAYOUT.velocity
IDX_YAW_RATE = DEFAULT_LAYOUT.yaw_rate


def depth_cell(index: int) -> tuple[int, int]:
    """1-based (row, col) of depth feature ``index`` of the default 5 x 5 layout."""
    return DEFAULT_LAYOUT.depth_cell(index)


def feature_to_depth(value):
    """Depth feature value -> planar depth in metres (``inf`` for vacant, value 0), at the default 20 m range."""
    return DEFAULT_LAYOUT.feature_to_depth(value)


def depth_to_feature(depth):
    """Planar depth in metres -> depth feature value (0 beyond the default 20 m range)."""
    return DEFAULT_LAYOUT.depth_to_feature(depth)
