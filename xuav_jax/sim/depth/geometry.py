"""The camera's settings and geometry: :class:`CameraConfig` (field of view, range, image
size, method), the ray directions, the image's cell edges, the camera pose and the view-volume planes
of each image strip."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from xuav_jax._quiet import mujoco
from xuav_jax.scenes.layout import FLIGHT_ALTITUDE
from xuav_jax.sim import features

BOX, CAPSULE, SPHERE = "box", "capsule", "sphere"
METHODS = ("exact", "rays", "rays_bruteforce")
PRIMITIVE_TYPES = (BOX, CAPSULE, SPHERE)
_MJ_TYPE = {
    BOX: int(mujoco.mjtGeom.mjGEOM_BOX),
    CAPSULE: int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    SPHERE: int(mujoco.mjtGeom.mjGEOM_SPHERE),
}


SENSOR_PIXELS = (1242, 2208)
"""rows and columns of the ZED 2's largest depth image: a grid, and the camera's image of
``rows_per_cell x cols_per_cell`` pixels per cell, must fit it"""


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """Depth camera settings."""

    fov_h_deg: float = features.FOV_H_DEG
    """horizontal field of view (ZED 2), degrees"""
    fov_v_deg: float = features.FOV_V_DEG
    """vertical field of view (ZED 2), degrees"""
    depth_range: float = features.DEPTH_RANGE
    """maximum planar depth in metres; beyond it a cell is vacant (feature 0)"""
    grid_rows: int = 5
    """rows of the depth grid (the paper's 5): the observation has grid_rows * grid_cols depth features"""
    grid_cols: int = 5
    """columns of the depth grid (the paper's 5)"""
    cols_per_cell: int = 12
    """image columns per grid column: the rays of the ray cameras, the pixels depth noise perturbs, the explanation's image"""
    rows_per_cell: int = 3
    """image rows per grid row: the rays of the ray cameras, the pixels depth noise perturbs, the explanation's image"""
    forward_offset: float = features.FORWARD_OFFSET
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
    """how a cell's depth is found (:class:`xuav_jax.sim.depth.Camera`): 'exact' (the closest planar
    depth of any obstacle point in the cell's view volume, found analytically: what an infinitely
    fine depth camera reports, :func:`exact_depth_image`), 'rays' (the minimum over
    ``rows_per_cell x cols_per_cell`` culled rays per cell, :func:`cast`) or 'rays_bruteforce'
    (the same rays by ``mjx.ray`` against every geom: the benchmark baseline)"""

    @property
    def layout(self) -> features.FeatureLayout:
        """The observation this grid gives: feature names, counts, indices and the depth encoding (range)."""
        return features.FeatureLayout(self.grid_rows, self.grid_cols, float(self.depth_range))

    @property
    def cols(self) -> int:
        """columns of the camera's image (rays, or the pixels depth noise perturbs)"""
        return self.grid_cols * self.cols_per_cell

    @property
    def rows(self) -> int:
        """rows of the camera's image"""
        return self.grid_rows * self.rows_per_cell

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
        grid = all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in (self.grid_rows, self.grid_cols))
        image = (ints and grid and min(self.cols_per_cell, self.rows_per_cell) >= 1
                 and self.rows <= SENSOR_PIXELS[0] and self.cols <= SENSOR_PIXELS[1])
        return [
            (grid, f"grid_rows and grid_cols must be whole numbers >= 1 (the depth grid's rows and columns), "
                   f"got {self.grid_rows} x {self.grid_cols}"),
            (not grid or self.grid_rows <= SENSOR_PIXELS[0] and self.grid_cols <= SENSOR_PIXELS[1],
             f"a {self.grid_rows} x {self.grid_cols} depth grid has more cells than the camera has pixels "
             f"({SENSOR_PIXELS[0]} x {SENSOR_PIXELS[1]}, rows x columns)"),
            (not grid or not ints or min(self.cols_per_cell, self.rows_per_cell) < 1 or image,
             f"the camera's image of {self.grid_rows} x {self.grid_cols} cells of {self.rows_per_cell} x "
             f"{self.cols_per_cell} pixels ({self.rows} x {self.cols}) is larger than its sensor "
             f"({SENSOR_PIXELS[0]} x {SENSOR_PIXELS[1]}): lower rows_per_cell or cols_per_cell"),
            (0.0 < self.fov_h_deg < 180.0, "fov_h_deg must be in (0, 180) degrees (the cells are cones in front of the camera)"),
            (0.0 < self.fov_v_deg < 180.0, "fov_v_deg must be in (0, 180) degrees (the cells are cones in front of the camera)"),
            (self.depth_range > 0.0, "depth_range must be a positive number of metres"),
            (ints and min(self.cols_per_cell, self.rows_per_cell, self.col_groups) >= 1,
             "cols_per_cell, rows_per_cell and col_groups must be >= 1"),
            (self.grid_cell > 0.0, "grid_cell must be > 0"),
            (self.k_margin >= 0, "k_margin must be >= 0"),
            (self.method in METHODS, f"method must be one of: {', '.join(METHODS)}"),
            (self.selection in ("first", "nearest"), "selection must be 'first' or 'nearest'"),
            (not grid or self.method != "rays" or self.cols % max(self.col_groups, 1) == 0,
             f"col_groups ({self.col_groups}) must divide the ray columns of the 'rays' camera "
             f"({self.grid_cols} grid columns x {self.cols_per_cell} = {self.cols})"),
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


def camera_pose(xy: jax.Array, yaw: jax.Array, cfg: CameraConfig):
    """World position (3,) of the camera and the body rotation (3, 3) for heading ``yaw``."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    rot = jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=jnp.float32)
    cam = jnp.stack([xy[0] + cfg.forward_offset * c, xy[1] + cfg.forward_offset * s,
                     jnp.asarray(FLIGHT_ALTITUDE, jnp.float32)])
    return cam, rot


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


def _check_image(cfg: CameraConfig, rows: int, cols: int) -> None:
    if int(rows) != rows or int(cols) != cols or rows < 1 or cols < 1:
        raise ValueError(f"an image needs at least one row and one column of cells, got {rows} x {cols}")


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
