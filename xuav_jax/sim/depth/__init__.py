"""The depth camera: the closest-depth grid (``grid_rows x grid_cols``, the paper's 5x5), exact per cell or from culled MJX ray casting.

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

The room is split by job: :mod:`~xuav_jax.sim.depth.geometry` (the settings, rays, cell edges,
camera pose), :mod:`~xuav_jax.sim.depth.tables` (the scene's primitives and the culling),
:mod:`~xuav_jax.sim.depth.rays` (ray casting), :mod:`~xuav_jax.sim.depth.exact` (exact cells),
:mod:`~xuav_jax.sim.depth.nearest` (the nearest obstacle) and :mod:`~xuav_jax.sim.depth.camera`
(:class:`Camera`, the one object the env asks for its depth features).  Its public names are
importable from here (``from xuav_jax.sim import depth; depth.grid_features``).

Three methods give a cell its depth (``CameraConfig.method``; depth noise perturbs the image of
whichever is chosen):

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
  cell edges: the depth grid, and the explanation's finer image (each pixel a cell), whose
  cell minimum is then the feature.  A thin cross-arm or pole between two rays is seen.
* ``rays``: the minimum over each cell's ``rows_per_cell x
  cols_per_cell`` rays, cast as below;
* ``rays_bruteforce``: the same rays by ``mjx.ray`` against every geom, unculled (the benchmark baseline).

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

from xuav_jax.sim.depth.geometry import (  # noqa: F401  (the public names, importable from here)
    BOX, CAPSULE, CameraConfig, METHODS, PRIMITIVE_TYPES, SPHERE, camera_pose, image_edges, ray_angles, ray_directions, strip_planes)
from xuav_jax.sim.depth.tables import (  # noqa: F401  (the public names, importable from here)
    PrimitiveTable, SceneTables, build_tables, cell_index, cull, obstacle_arrays, visible_counts)
from xuav_jax.sim.depth.rays import (  # noqa: F401  (the public names, importable from here)
    BruteForce, RAY_FUNCS, cast, planar_depth, ray_box, ray_capsule, ray_sphere)
from xuav_jax.sim.depth.exact import (  # noqa: F401  (the public names, importable from here)
    EXACT_CONSTANTS, exact_depth_image, exact_depth_window)
from xuav_jax.sim.depth.nearest import (  # noqa: F401  (the public names, importable from here)
    nearest_geom, nearest_obstacle)
from xuav_jax.sim.depth.camera import (  # noqa: F401  (the public names, importable from here)
    Camera, depth_grid, encode_depth, grid_features)
