"""The exact depth cells (issue 15): against dense mujoco.mj_multiRay, thin bar and pole, the visual, bad settings."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from depth_reference import DenseReference, feature_depths, witness
from reference import surface_distance

from xuav_jax._quiet import mujoco
from xuav_jax.scenes.layout import Layout, Primitive
from xuav_jax.scenes.mjcf import layout_to_xml
from xuav_jax.sim import depth



EXACT = depth.CameraConfig()
RAYS = dataclasses.replace(EXACT, method="rays")
_grid = jax.jit(lambda tables, xy, yaw, cfg: depth.grid_features(tables, xy, yaw, cfg), static_argnums=3)


def _features(tables, xy, yaw, cfg=EXACT):
    g, overflow = _grid(tables, jnp.asarray(xy, jnp.float32), jnp.float32(yaw), cfg)
    assert not bool(overflow)
    return feature_depths(np.asarray(g), cfg.depth_range)


def _scene(prims):
    model = mujoco.MjModel.from_xml_string(layout_to_xml(Layout("test", 0, tuple(prims))))
    tables = depth.build_tables(model, EXACT, sample_poses=64)
    return model, tables.replace(k=tuple(int(tables.table(t).cells.shape[1]) for t in depth.PRIMITIVE_TYPES))  # cast all


def _check_against_reference(model, tables, xy, yaw, ref, window=None):
    """Exact cells vs the dense reference: never deeper, nothing it sees left vacant, and any
    cell more than 0.1 m nearer confirmed by a witness ray at the exact depth."""
    exact = _features(tables, xy, yaw)
    dense = ref.cells(xy, yaw)
    assert np.all(np.isfinite(exact[np.isfinite(dense)])), "a cell the reference sees reads vacant"
    both = np.isfinite(dense)
    assert np.all(exact[both] <= dense[both] + 1e-3), "deeper than a reference ray"
    odd = np.nonzero(np.isfinite(exact) & (~both | (exact < dense - 0.1)))[0]
    if len(odd):
        if window is None:
            window = jax.jit(lambda p, y, u, w: depth.exact_depth_window(tables, p, y, EXACT, u, w))
        for c in odd:
            _, hit = witness(ref, window, EXACT, xy, yaw, int(c))
            assert hit == pytest.approx(exact[c], abs=0.01), f"cell {c}: no obstacle at the exact depth"
    return exact, dense, len(odd)


def test_random_primitives_against_dense_mj_ray():
    """Boxes, capsules and spheres of random size and orientation (thin ones included) around
    the camera, seen from several headings."""
    rng = np.random.default_rng(0)
    prims = []
    for i in range(18):
        kind = depth.PRIMITIVE_TYPES[i % 3]
        rad, az = rng.uniform(4.0, 22.0), rng.uniform(-math.pi, math.pi)
        pos = (rad * math.cos(az), rad * math.sin(az), 20.0 + rng.uniform(-8.0, 8.0))
        q = rng.normal(size=4)
        q = tuple(q / np.linalg.norm(q))
        thin = rng.uniform() < 0.4
        if kind == "box":
            size = tuple(rng.uniform(0.05, 0.2) if thin and j > 0 else rng.uniform(0.3, 3.0) for j in range(3))
        elif kind == "capsule":
            size = (rng.uniform(0.04, 0.15) if thin else rng.uniform(0.3, 1.5), rng.uniform(0.5, 4.0))
        else:
            size = (rng.uniform(0.1, 0.3) if thin else rng.uniform(0.5, 3.0),)
        prims.append(Primitive(kind, pos, size, q, "test", "wood"))
    model, tables = _scene(prims)
    ref = DenseReference(model, EXACT)
    window = jax.jit(lambda p, y, u, w: depth.exact_depth_window(tables, p, y, EXACT, u, w))
    occupied, agree, cells = 0, 0, 0
    for yaw in np.linspace(-math.pi, math.pi, 6, endpoint=False) + 0.1:
        exact, dense, _ = _check_against_reference(model, tables, np.zeros(2), float(yaw), ref, window)
        occupied += int(np.isfinite(dense).sum())
        both = np.isfinite(exact) & np.isfinite(dense)
        close = (both & (np.abs(np.where(both, exact - dense, 0.0)) <= 0.1)) | (~np.isfinite(exact) & ~np.isfinite(dense))
        agree += int(close.sum())
        cells += exact.size
    assert occupied > 40
    assert agree / cells > 0.9


def test_thin_bar_and_pole_between_todays_rays():
    """A cross-arm-sized horizontal bar between two ray rows and a thin pole between two ray
    columns: the ray camera reads their cells vacant, the exact camera reads their front face."""
    az, slope = depth.ray_angles(RAYS)
    # Bar: 8 m ahead of the camera in grid column 3, its slope halfway between ray rows 6 and 7 (grid row 3).
    bar_x, bar_k = 8.0, 0.5 * (slope[6] + slope[7])
    bar = Primitive("box", (EXACT.forward_offset + bar_x, 0.0, 20.0 + bar_k * bar_x), (0.08, 1.3, 0.08),
                    label="crossarm", material="wood")
    # Pole: radius 0.05 m, 15 m away, halfway between ray columns 8 and 9 (grid column 1).
    a = 0.5 * (az[8] + az[9])
    pole_xy = (15.0 * math.cos(a), 15.0 * math.sin(a))
    pole = Primitive("capsule", (EXACT.forward_offset + pole_xy[0], pole_xy[1], 15.0), (0.05, 14.0), label="pole",
                     material="wood")
    model, tables = _scene([bar, pole])
    rays = _features(tables, np.zeros(2), 0.0, RAYS).reshape(5, 5)
    exact = _features(tables, np.zeros(2), 0.0).reshape(5, 5)
    assert not np.isfinite(rays[2, 2]), "today's rays step over the bar"
    assert not np.isfinite(rays[:, 0]).any(), "today's rays step over the pole"
    assert exact[2, 2] == pytest.approx(bar_x - 0.08, abs=1e-3)
    assert np.isfinite(exact).sum() == 1 + 5, "the bar's cell and the pole's column"
    np.testing.assert_allclose(exact[:, 0], pole_xy[0] - 0.05, atol=1e-3)
    _check_against_reference(model, tables, np.zeros(2), 0.0, DenseReference(model, EXACT))


@pytest.mark.parametrize("scene", ["suburban", "urban"])
def test_scene_poses_against_dense_mj_ray(scene, suburban_env, urban_env):
    env = suburban_env if scene == "suburban" else urban_env
    ref = DenseReference(env.scene_model, EXACT)
    rng = np.random.default_rng(1)
    obstacles = np.concatenate([a["pos"][:, :2] for a in env.obstacles.values()])
    occupied, poses = 0, 0
    while poses < 3:  # 6-14 m from an obstacle's centre, facing it, the camera in the clear
        target = obstacles[rng.integers(len(obstacles))]
        yaw = float(rng.uniform(-math.pi, math.pi))
        xy = target - rng.uniform(6.0, 14.0) * np.array([math.cos(yaw), math.sin(yaw)])
        yaw += float(rng.uniform(-0.5, 0.5))
        cam = np.array([*(xy + EXACT.forward_offset * np.array([math.cos(yaw), math.sin(yaw)])), 20.0])
        if surface_distance(env.obstacles, cam) < 0.5:
            continue
        poses += 1
        _, dense, _ = _check_against_reference(env.scene_model, env.tables, xy, yaw, ref)
        occupied += int(np.isfinite(dense).sum())
    assert occupied > 10


def test_camera_inside_an_obstacle_reads_depth_zero(urban_env):
    b = urban_env.obstacles["box"]
    tall = np.nonzero(b["pos"][:, 2] + b["extent"][:, 2] > 30.0)[0][0]  # a building above flight level
    xy = b["pos"][tall, :2] - EXACT.forward_offset * np.array([1.0, 0.0])
    np.testing.assert_array_equal(_features(urban_env.tables, xy, 0.0), 0.0)


def test_renderer_cells_equal_the_features(suburban_env):
    """The explanation's image: each grid cell's minimum over its pixels is the feature's depth."""
    from xuav_jax.explain.visual import Renderer, VisualConfig

    renderer = Renderer(suburban_env, VisualConfig())
    grid = jax.jit(suburban_env.depth_features)
    rng = np.random.default_rng(2)
    occupied = 0
    for _ in range(6):
        xy, yaw = rng.uniform(-100, 100, 2), rng.uniform(-math.pi, math.pi)
        image = renderer(xy, yaw)
        assert image.shape == (45, 180)
        feats, _ = grid(jnp.asarray(xy, jnp.float32), jnp.float32(yaw))
        want = feature_depths(np.asarray(feats), EXACT.depth_range)
        got = image.reshape(5, 9, 5, 36).min(axis=(1, 3)).reshape(-1)
        np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))
        np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], atol=1e-3)
        occupied += int(np.isfinite(want).sum())
    assert occupied > 10


def test_grid_features_compile_once_per_camera(suburban_env):
    f = jax.jit(lambda xy, yaw: depth.grid_features(suburban_env.tables, xy, yaw, EXACT))
    for i in range(3):
        f(jnp.asarray([i, 2.0 * i], jnp.float32), jnp.float32(0.1 * i))
    assert f._cache_size() == 1


@pytest.mark.parametrize("override", [
    {"fov_h_deg": 180.0}, {"fov_h_deg": 230.0}, {"fov_v_deg": 180.0}, {"fov_h_deg": 0.0},
    {"cols_per_cell": 0}, {"rows_per_cell": 0}, {"col_groups": 0}, {"depth_range": 0.0},
    {"method": "pinhole"}, {"selection": "closest"}, {"method": "rays", "col_groups": 7},
])
def test_camera_settings_it_cannot_honour_raise(override):
    from xuav_jax import tree
    from xuav_jax.sim.env import EnvConfig

    with pytest.raises(tree.ConfigError) as err:
        tree.validate(EnvConfig(camera=dataclasses.replace(EXACT, **override)))
    assert "\n" not in str(err.value) and str(err.value).startswith("camera.")


def test_image_shapes_it_cannot_honour_raise():
    with pytest.raises(ValueError, match="at least one row"):
        depth.image_edges(EXACT, 0, 5)


def test_strip_count_does_not_change_the_features(suburban_env):
    """Strips only cull: 1, 5 or 10 of them (10 splits each grid column in two) give the same cells."""
    rng = np.random.default_rng(4)
    xy = jnp.asarray(rng.uniform(-120, 120, (16, 2)), jnp.float32)
    yaw = jnp.asarray(rng.uniform(-math.pi, math.pi, 16), jnp.float32)
    out = {}
    for g in (1, 5, 10):
        cfg = dataclasses.replace(EXACT, col_groups=g)
        big = suburban_env.tables.replace(k=tuple(int(suburban_env.tables.table(t).cells.shape[1]) for t in depth.PRIMITIVE_TYPES))
        feats, overflow = jax.jit(jax.vmap(lambda p, y, cfg=cfg: depth.grid_features(big, p, y, cfg)))(xy, yaw)
        assert not np.asarray(overflow).any()
        out[g] = np.asarray(feats)
    assert (out[5] > 0).sum() > 20
    np.testing.assert_allclose(out[1], out[5], atol=1e-6)
    np.testing.assert_allclose(out[10], out[5], atol=1e-6)
