"""The depth camera: MJX ray primitives, culled casting vs mujoco.mj_ray, the thin pole, the grid."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import surface_distance

from xuav_jax._quiet import mujoco, ray_geom
from xuav_jax.scenes.layout import Layout, Primitive
from xuav_jax.scenes.mjcf import layout_to_xml
from xuav_jax.sim import depth, features
from xuav_jax.sim.depth import geometry
from xuav_jax.sim.depth import tables as tables_mod

CAM = depth.CameraConfig()


@pytest.mark.parametrize("kind", depth.PRIMITIVE_TYPES)
def test_component_primitives_match_mjx_ray_geom(kind):
    rng = np.random.default_rng(0)
    n = 2000
    size = np.abs(rng.normal(2.0, 1.0, (n, 3))) + 0.1
    pnt = rng.normal(0, 6.0, (n, 3))
    # Aim roughly at the geom so that about half the rays hit it.
    vec = -pnt / np.linalg.norm(pnt, axis=1, keepdims=True) + rng.normal(0, 0.4, (n, 3))
    vec /= np.linalg.norm(vec, axis=1, keepdims=True)
    gtype = geometry._MJ_TYPE[kind]
    ref = jax.jit(jax.vmap(lambda s, p, v: ray_geom(s, p, v, gtype)))(size, pnt, vec)
    ours = depth.RAY_FUNCS[kind]([size[:, i] for i in range(3)], [pnt[:, i] for i in range(3)], [vec[:, i] for i in range(3)])
    ref, ours = np.asarray(ref), np.asarray(ours)
    inside = np.isfinite(ref) & (ref > 0)
    assert np.array_equal(np.isfinite(ref), np.isfinite(ours)), "same hits and misses"
    assert np.abs(ref[inside] - ours[inside]).max() < 1e-3  # both float32; grazing rays differ most
    assert inside.sum() > 100


def _mj_ray_distances(model, xy, yaw, dirs):
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    cam = np.array([xy[0] + CAM.forward_offset * c, xy[1] + CAM.forward_offset * s, 20.0])
    gid = np.zeros(1, np.int32)
    uav = model.body("uav").id
    out = np.full(len(dirs), np.inf)
    for i, d in enumerate(dirs):
        x = mujoco.mj_ray(model, data, cam, rot @ d, None, 1, uav, gid)
        if x >= 0:
            out[i] = x
    return out


@pytest.mark.parametrize("scene", ["suburban", "urban"])
def test_culled_cast_matches_mj_ray(scene, suburban_env, urban_env):
    env = suburban_env if scene == "suburban" else urban_env
    dirs = np.asarray(env.tables.dirs)
    cast = jax.jit(lambda xy, yaw: depth.cast(env.tables, xy, yaw, CAM))
    rng = np.random.default_rng(42)
    hits, worst = 0, 0.0
    for _ in range(6):
        xy, yaw = rng.uniform(-140, 140, 2), rng.uniform(-math.pi, math.pi)
        ours, overflow = cast(jnp.asarray(xy, jnp.float32), jnp.float32(yaw))
        assert not bool(overflow)
        ours = np.asarray(ours, np.float64)
        ref = _mj_ray_distances(env.scene_model, xy, yaw, dirs)
        in_range = ref * dirs[:, 0] <= CAM.depth_range
        assert np.all(np.isfinite(ours[in_range])), "missed obstacle"
        assert not np.any((ours * dirs[:, 0] <= CAM.depth_range) & ~in_range), "phantom obstacle"
        if in_range.any():
            worst = max(worst, float(np.abs(ours[in_range] - ref[in_range]).max()))
        hits += int(in_range.sum())
    assert hits > 200
    assert worst <= 1e-3


def test_ground_is_never_within_range():
    d = depth.ray_directions(CAM)
    down = d[:, 2] < 0
    planar_at_ground = 20.0 / -d[down, 2] * d[down, 0]
    assert planar_at_ground.min() > CAM.depth_range


def _single_pole_tables(distance, azimuth_deg, radius=0.2):
    a = math.radians(azimuth_deg)
    x, y = CAM.forward_offset + distance * math.cos(a), distance * math.sin(a)
    pole = Primitive("capsule", (x, y, 10.0), (radius, 10.0 - radius), label="pole", material="wood")
    model = mujoco.MjModel.from_xml_string(layout_to_xml(Layout("test", 0, (pole,))))
    return depth.build_tables(model, CAM, sample_poses=64)


def test_thin_pole_seen_at_10m_across_the_view():
    # A 0.2 m-radius pole whose surface is 10 m from the camera, at azimuths across the image,
    # including ones that fall between two ray columns at the centre of the view.
    az, _ = depth.ray_angles(CAM)
    half_step = math.degrees(az[0] - az[1]) / 2
    grid_of = jax.jit(lambda t: depth.depth_grid(depth.planar_depth(t, depth.cast(t, jnp.zeros(2), jnp.float32(0.0), CAM)[0], CAM), CAM))
    for azimuth in (0.0, half_step, 13.7, -27.3 + half_step, 41.0, -52.0):
        grid = np.asarray(grid_of(_single_pole_tables(10.0 + 0.2, azimuth)))
        assert grid.max() > 0, f"pole at {azimuth} deg missed"
        col = int((CAM.fov_h_deg / 2 - azimuth) // (CAM.fov_h_deg / 5))
        nearest = features.feature_to_depth(grid.reshape(5, 5)[:, col].max())
        # The pole's nearest surface point is 10 m away; a ray beside it meets the curved
        # surface at most one radius deeper.
        assert 10.0 * math.cos(math.radians(abs(azimuth))) - 0.3 <= nearest <= 10.0 + 0.2


def test_depth_grid_is_cell_minimum_and_round_trips():
    rng = np.random.default_rng(3)
    img = rng.uniform(1.0, 30.0, (CAM.rows, CAM.cols))
    img[img > 20.0] = np.inf
    img[: CAM.rows_per_cell, : CAM.cols_per_cell] = np.inf  # a vacant cell (1,1)
    grid = np.asarray(depth.depth_grid(jnp.asarray(img, jnp.float32), CAM))
    assert grid.shape == (25,) and grid[0] == 0.0
    for i in range(1, 25):
        r, c = divmod(i, 5)
        cell = img[r * CAM.rows_per_cell:(r + 1) * CAM.rows_per_cell, c * CAM.cols_per_cell:(c + 1) * CAM.cols_per_cell]
        assert features.feature_to_depth(grid[i]) == pytest.approx(cell.min(), abs=1e-4)
        assert features.depth_to_feature(cell.min()) == pytest.approx(grid[i], abs=1e-6)


def test_nearest_obstacle_is_exact(suburban_env):
    rng = np.random.default_rng(5)
    f = jax.jit(lambda p: depth.nearest_obstacle(suburban_env.tables, p))
    for _ in range(20):
        p = np.array([*rng.uniform(-140, 140, 2), 20.0])
        ref = surface_distance(suburban_env.obstacles, p)
        got = float(f(jnp.asarray(p, jnp.float32)))
        if ref < 30.0:  # candidates cover every geom within the camera's reach
            assert got == pytest.approx(ref, abs=1e-3)
        else:
            assert got >= 30.0 - 1e-3 or got == pytest.approx(ref, abs=1e-3)


def _six_plane_view(t, rows, cam, rot):
    """The view test as six planes per strip (the reference form of depth.tables._in_view)."""
    planes = jnp.asarray(depth.strip_planes(CAM), jnp.float32)
    normals = planes[..., :3] @ rot.T
    centre, ext = t.pos[rows] - cam, t.extent[rows]
    low = jnp.einsum("gpi,ci->gpc", normals, centre) - jnp.einsum("gpi,ci->gpc", jnp.abs(normals), ext)
    return jnp.all(low <= planes[..., 3:4], axis=1) & (rows < t.pos.shape[0] - 1)[None, :]


def test_view_test_and_selection_modes_agree(suburban_env):
    tables = suburban_env.tables
    rng = np.random.default_rng(11)
    first = dataclasses.replace(CAM, selection="first")
    nearest = dataclasses.replace(CAM, selection="nearest")
    cast_first = jax.jit(lambda xy, yaw: depth.cast(tables, xy, yaw, first))
    cast_nearest = jax.jit(lambda xy, yaw: depth.cast(tables, xy, yaw, nearest))

    @jax.jit  # both view tests of every primitive type at a pose, in one program (eagerly: op by op, 40 times)
    def views(xy, yaw):
        cam, rot = depth.camera_pose(xy, yaw, CAM)
        out = {}
        for kind in depth.PRIMITIVE_TYPES:
            t = tables.table(kind)
            rows = t.cells[depth.cell_index(tables, xy)]
            out[kind] = (tables_mod._in_view(t, rows, cam, rot, CAM)[0], _six_plane_view(t, rows, cam, rot))
        return out

    passed = 0
    for _ in range(40):
        xy = jnp.asarray(rng.uniform(-140, 140, 2), jnp.float32)
        yaw = jnp.float32(rng.uniform(-math.pi, math.pi))
        for kind, (ok, six) in views(xy, yaw).items():
            np.testing.assert_array_equal(np.asarray(ok), np.asarray(six), err_msg=kind)
            passed += int(ok.sum())
        (a, ov_a), (b, ov_b) = cast_first(xy, yaw), cast_nearest(xy, yaw)
        assert not bool(ov_a) and not bool(ov_b)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # the same geoms: the same minimum
    assert passed > 100


def test_first_k_takes_passing_rows_in_order_and_overflow_is_flagged(suburban_env):
    ok = jnp.asarray([[True, False, True, True], [False, False, False, False]])
    rows = jnp.asarray([7, 8, 9, 10])
    np.testing.assert_array_equal(np.asarray(tables_mod._first_k(ok, rows, 2, 99)), [[7, 9], [99, 99]])
    # K of one per type: somewhere a strip sees more, and cull says so
    small = suburban_env.tables.replace(k=(1, 1, 1))
    overflow = jax.jit(lambda xy: depth.cull(small, xy, jnp.float32(0.3), CAM)[1])
    overflowed = [bool(overflow(jnp.asarray(xy, jnp.float32))) for xy in ((0.0, 0.0), (40.0, -30.0), (-60.0, 70.0), (90.0, 10.0))]
    assert any(overflowed)


def test_one_camera_object_every_method_and_noise_on_its_own_image(suburban_env):
    """``Camera``: the brute-force rays equal the culled rays; depth noise perturbs the image of
    whichever method is chosen (a ray camera is not swapped for the exact one), and a noise
    setting that changes no pixel gives each method's noiseless grid."""
    from xuav_jax.sim.disturbances import DepthNoiseConfig

    env = suburban_env
    rng = np.random.default_rng(3)
    xy = jnp.asarray(rng.uniform(-60, 60, (6, 2)), jnp.float32)
    yaw = jnp.asarray(rng.uniform(-np.pi, np.pi, 6), jnp.float32)
    key = jax.random.PRNGKey(0)
    cams = {m: depth.Camera(dataclasses.replace(env.config.camera, method=m), env.tables, env.scene_model)
            for m in depth.METHODS}

    def grid(c, noise=None):  # jitted: eager vmap of a camera runs op by op (minutes on this CPU)
        one = (lambda p, y: c.features(p, y)[0]) if noise is None else (lambda p, y: c.features(p, y, noise, key)[0])
        return np.asarray(jax.jit(jax.vmap(one))(xy, yaw))

    plain = {m: grid(c) for m, c in cams.items()}
    np.testing.assert_allclose(plain["rays_bruteforce"], plain["rays"], atol=1e-4)
    assert np.abs(plain["exact"] - plain["rays"]).max() > 0 and plain["rays"].any()  # two methods, seen obstacles
    clamp_only = DepthNoiseConfig(max_range=1e3)  # enabled, but changes no pixel within the 20 m range
    noisy = DepthNoiseConfig(range_noise=0.01, dropout=0.3)
    changed = {}
    for m, c in cams.items():
        np.testing.assert_allclose(grid(c, clamp_only), plain[m], atol=1e-5, err_msg=m)
        changed[m] = grid(c, noisy)
        assert np.abs(changed[m] - plain[m]).max() > 1e-3, m
    assert not np.array_equal(changed["rays"], changed["exact"])
