"""The depth grid as a config value (issue 25): each grid's features, exact camera, explanations,
report and policy card; bad grids are one line; the 5 x 5 default is the paper's 29 features."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from depth_reference import DenseReference, compare, feature_depths, witness

from xuav_jax import tree
from xuav_jax.explain import explain_window
from xuav_jax.explain.attribution import make_window_gradients
from xuav_jax.explain.text import explanation_line
from xuav_jax.explain.visual import VisualConfig, segments, visual_rgb
from xuav_jax.sim import depth, features
from xuav_jax.sim.features import FeatureLayout

GRIDS = [(3, 3), (5, 5), (7, 7), (3, 7)]
IDS = [f"{r}x{c}" for r, c in GRIDS]


def _camera(rows, cols):
    return dataclasses.replace(depth.CameraConfig(), grid_rows=rows, grid_cols=cols)


def test_the_default_is_the_papers_29_features():
    names = tuple(f"Depth_{r}{c}" for r in range(1, 6) for c in range(1, 6)) + (
        "2D Distance", "Relative Yaw", "Velocity", "Yaw Rate")
    assert depth.CameraConfig().layout == features.DEFAULT_LAYOUT == FeatureLayout(5, 5)
    assert features.FEATURE_NAMES == features.DEFAULT_LAYOUT.names == names
    assert (features.NUM_DEPTH, features.NUM_FEATURES) == (25, 29)
    assert (features.IDX_DISTANCE, features.IDX_RELATIVE_YAW, features.IDX_VELOCITY, features.IDX_YAW_RATE) == (25, 26, 27, 28)


@pytest.mark.parametrize("rows, cols", GRIDS, ids=IDS)
def test_layout_counts_names_and_cells(rows, cols):
    lay = _camera(rows, cols).layout
    assert (lay.rows, lay.cols, lay.num_depth, lay.num_features) == (rows, cols, rows * cols, rows * cols + 4)
    assert len(set(lay.names)) == lay.num_features and lay.names[-4:] == features.STATE_FEATURES
    assert lay.names[lay.relative_yaw] == "Relative Yaw" and lay.names[features.RELATIVE_YAW] == "Relative Yaw"
    assert lay.depth_names[-1] == f"Depth_{rows}{cols}"
    assert [lay.depth_cell(i) for i in (0, cols, lay.num_depth - 1)] == [(1, 1), (2, 1), (rows, cols)]
    with pytest.raises(ValueError):
        lay.depth_cell(lay.num_depth)


def test_names_beyond_nine_rows_or_columns_stay_unambiguous():
    lay = FeatureLayout(11, 3)
    assert lay.depth_names[:2] == ("Depth_1_1", "Depth_1_2") and "Depth_10_3" in lay.depth_names
    assert len(set(FeatureLayout(12, 12).names)) == 12 * 12 + 4


@pytest.mark.parametrize("changes, message", [
    ({"grid_rows": 0}, "grid_rows and grid_cols must be whole numbers >= 1"),
    ({"grid_cols": -3}, "got 5 x -3"),
    ({"grid_rows": 2.5}, "grid_rows and grid_cols must be whole numbers >= 1"),
    ({"grid_cols": 5000}, "more cells than the camera has pixels"),
    ({"grid_rows": 600}, "is larger than its sensor"),
    ({"grid_cols": 7, "method": "rays"}, "col_groups (5) must divide the ray columns of the 'rays' camera (7 grid columns"),
], ids=["zero", "negative", "fraction", "more-cells-than-pixels", "image-too-large", "rays-not-divisible"])
def test_grids_the_camera_cannot_honour_are_one_line(changes, message):
    with pytest.raises(tree.ConfigError) as err:
        tree.validate(dataclasses.replace(depth.CameraConfig(), **changes))
    assert message in str(err.value) and "\n" not in str(err.value)


_grid = jax.jit(lambda tables, xy, yaw, cfg: depth.grid_features(tables, xy, yaw, cfg), static_argnums=3)


def _poses(env, n, seed):
    """Poses 6-16 m from an obstacle's centre, facing it, the camera in the clear (as in test_depth_exact)."""
    from reference import surface_distance

    rng = np.random.default_rng(seed)
    obstacles = np.concatenate([a["pos"][:, :2] for a in env.obstacles.values()])
    out = []
    while len(out) < n:
        yaw = float(rng.uniform(-math.pi, math.pi))
        xy = obstacles[rng.integers(len(obstacles))] - rng.uniform(6.0, 16.0) * np.array([math.cos(yaw), math.sin(yaw)])
        yaw += float(rng.uniform(-0.5, 0.5))
        cam = np.array([*(xy + 0.2 * np.array([math.cos(yaw), math.sin(yaw)])), 20.0])
        if surface_distance(env.obstacles, cam) >= 0.5:
            out.append((xy, yaw))
    return out


@pytest.mark.parametrize("rows, cols", GRIDS[:3], ids=IDS[:3])
def test_exact_camera_matches_a_dense_reference(rows, cols, suburban_env):
    """Within 0.1 m of a dense mj_multiRay reference in >= 99% of cells and nothing within 10 m
    read vacant, at poses facing obstacles.  Where the exact camera reads nearer than every dense
    ray, a witness ray at the exact depth lowers the reference (the dense rays stepped over a
    sliver: :func:`depth_reference.witness`, as ``experiments.depth_fidelity``'s
    refined reference); the exact camera is never deeper.  The culling tables do not depend on
    the grid: the env's are reused."""
    cfg = _camera(rows, cols)
    ref = DenseReference(suburban_env.scene_model, cfg)
    window = jax.jit(lambda p, y, u, w: depth.exact_depth_window(suburban_env.tables, p, y, cfg, u, w))
    cam, dense = [], []
    for xy, yaw in _poses(suburban_env, 4, rows):
        g, overflow = _grid(suburban_env.tables, jnp.asarray(xy, jnp.float32), jnp.float32(yaw), cfg)
        assert g.shape == (rows * cols,) and not bool(overflow)
        exact, d = feature_depths(np.asarray(g), cfg.depth_range), ref.cells(xy, yaw)
        seen = np.isfinite(d)
        assert np.all(exact[seen] <= d[seen] + 1e-3), "deeper than a reference ray"
        for i in np.nonzero(np.isfinite(exact) & (~seen | (exact < d - 0.1)))[0]:
            _, hit = witness(ref, window, cfg, xy, yaw, int(i))
            d[i] = min(d[i], hit) if hit <= cfg.depth_range else d[i]
        cam.append(exact)
        dense.append(d)
    figures = compare(np.stack(cam), np.stack(dense))
    assert figures["reference_occupied_cells"] >= rows * cols, figures
    assert figures["within_0.1m_of_reference"] >= 0.99, figures
    assert figures["missed_within_10m"] == 0, figures


@pytest.mark.parametrize("rows, cols", GRIDS, ids=IDS)
def test_explanations_name_the_grids_cells(rows, cols):
    lay = FeatureLayout(rows, cols)
    last, first = lay.num_depth - 1, 0
    w = np.zeros((2, lay.num_features))
    w[0, [last, lay.relative_yaw, first]] = [-0.9, -0.5, -0.3]
    values = np.zeros(lay.num_features)
    values[last] = 0.5  # an obstacle at 10 m in the last cell; the first is vacant
    line, chosen = explanation_line("Velocity", "Gradual Decrease", w[0], values, lay)
    assert line == (f"Velocity Action : Gradual Decrease Due to : Obstacle at Grid ({rows},{cols}), Relative Yaw "
                    "and Vacant at Grid (1,1)")
    obs = np.tile(values, (6, 1)).astype(np.float32)
    act = np.stack([np.linspace(0.9, -0.9, 6), np.zeros(6)], 1)
    e = explain_window(make_window_gradients(lambda o: jnp.tanh(o @ jnp.asarray(w.T, jnp.float32))), obs, act, 0,
                       layout=lay)
    assert e.to_json()["chosen"]["Velocity"][0] == lay.depth_names[-1]
    assert set(e.to_json()["feature_values"]) == set(lay.names)
    with pytest.raises(ValueError, match="do not fit"):
        explain_window(lambda x: x, obs[:, 1:], act, 0, layout=lay)


@pytest.mark.parametrize("rows, cols", GRIDS, ids=IDS)
def test_visual_flood_fill_and_grid_lines_follow_the_grid(rows, cols):
    cam = _camera(rows, cols)
    h, w = cam.rows * 3, cam.cols * 3  # the Renderer's image: upscale 3
    image = np.full((h, w), np.inf)
    rh, cw = h // rows, w // cols
    image[(rows - 1) * rh + 2:(rows - 1) * rh + 5, (cols - 1) * cw + 3:(cols - 1) * cw + 9] = 8.0  # in the last cell
    lay = cam.layout
    values = np.zeros(lay.num_features)
    values[lay.num_depth - 1] = float(features.depth_to_feature(8.0))
    masks = segments(image, [lay.num_depth - 1, lay.relative_yaw], values, VisualConfig(), lay)
    assert list(masks) == [lay.num_depth - 1] and masks[lay.num_depth - 1].sum() == 18
    rgb = visual_rgb(image, masks, layout=lay)
    lines = [k * w // cols for k in range(1, cols)]
    assert (rgb[0, lines] == 0).all() and (rgb[[k * h // rows for k in range(1, rows)], 1] == 0).all()
    assert (rgb[0, [c for c in range(w) if c not in lines]] != 0).any(axis=1).all()


@pytest.mark.parametrize("rows, cols", GRIDS, ids=IDS)
def test_the_report_data_carries_the_grid(rows, cols, suburban_env):
    from xuav_jax.report.data import explain_episodes, payload

    cam = _camera(rows, cols)
    lay = cam.layout
    t = 8
    rng = np.random.default_rng(0)
    rec = {"obs": rng.uniform(0, 1, (t, 1, lay.num_features)).astype(np.float32),
           "action": np.stack([np.linspace(1, -1, t), np.zeros(t)], 1)[:, None].astype(np.float32),
           "xy": np.zeros((t + 1, 1, 2), np.float32), "yaw": np.zeros((t + 1, 1), np.float32),
           "goal": np.array([[120.0, 0.0]], np.float32), "outcome": np.array([1]), "length": np.array([t]),
           "outcome_names": np.array(["running", "success", "crash", "out_of_bounds", "time_limit"])}
    wts = jnp.asarray(rng.normal(size=(2, lay.num_features)), jnp.float32)
    explained = explain_episodes(lambda o: jnp.tanh(o @ wts.T), rec, [0], "gradient", layout=lay)
    assert len(explained[0]) == t - 4 and explained[0][0].gradients.shape == (2, lay.num_features)
    manifest, _ = payload(rec, explained, suburban_env.scene_model, {}, camera=cam)
    assert (manifest["constants"]["grid_rows"], manifest["constants"]["grid_cols"]) == (rows, cols)
    assert manifest["feature_names"] == list(lay.names)
    assert (manifest["camera"]["rows"], manifest["camera"]["cols"]) == (cam.rows * 3, cam.cols * 3)
    assert manifest["arrays"]["grad"]["shape"][1:] == [2, lay.num_features]


def _tiny_policy(tmp_path, rows, cols, name="p"):
    from xuav_jax.config import Config
    from xuav_jax.sac import export_policy

    lay = FeatureLayout(rows, cols)
    n = lay.num_features
    params = {"obs_mean": np.zeros(n, np.float32), "obs_std": np.ones(n, np.float32),
              "actor": {"params": {"hidden_0": {"kernel": np.zeros((n, 4), np.float32), "bias": np.zeros(4, np.float32)},
                                   "head": {"kernel": np.zeros((4, 4), np.float32), "bias": np.zeros(4, np.float32)}}}}
    config = tree.replace(Config(), {"env.camera.grid_rows": rows, "env.camera.grid_cols": cols})
    return export_policy(tmp_path / name, params, config, n, 2)


def test_a_policy_card_records_its_grid_and_refuses_another(tmp_path):
    from xuav_jax.flight import policy
    from xuav_jax.sac import GridMismatchError
    from xuav_jax.sac.checkpoint import policy_contract

    weights, card_path = _tiny_policy(tmp_path, 7, 7)
    card = json.loads(card_path.read_text())
    assert (card["grid_rows"], card["grid_cols"], card["obs_size"]) == (7, 7, 53)
    assert card["contract"] == dataclasses.asdict(features.Contract(grid_rows=7, grid_cols=7))
    fn, _ = policy.load("sac", str(weights), features.Contract(grid_rows=7, grid_cols=7))
    assert fn(jnp.zeros(53)).shape == (2,)
    with pytest.raises(GridMismatchError) as err:
        policy.load("sac", str(weights))  # the default env's 5 x 5
    assert str(err.value) == (f"policy {weights} was trained on a 7x7 depth grid but the environment has 5x5: pass --set "
                              "env.camera.grid_rows=7 env.camera.grid_cols=7, or a policy trained on 5x5")
    shipped = json.loads(policy.default_policy().with_suffix(".json").read_text())
    assert (shipped["grid_rows"], shipped["grid_cols"]) == (5, 5)
    old = {k: v for k, v in shipped.items() if not k.startswith("grid_")}
    assert policy_contract(old).layout == features.DEFAULT_LAYOUT  # a card from before grids: 5 x 5


def test_every_load_compares_the_whole_contract(tmp_path):
    """Grid, depth range, field of view, mount and goal distance: recorded on the card, compared at
    every load; a card from before contracts gives each from its config tree, else the default."""
    from xuav_jax.flight import policy
    from xuav_jax.sac import CheckpointError, ContractMismatchError, GridMismatchError
    from xuav_jax.sac.checkpoint import check_contract, policy_contract
    from xuav_jax.sim.env import EnvConfig

    assert EnvConfig().contract == features.Contract()
    shipped = json.loads(policy.default_policy().with_suffix(".json").read_text())
    assert "contract" not in shipped  # written before contracts: read from its config tree
    assert policy_contract(shipped) == features.Contract()
    assert policy_contract({"format": "x"}) == features.Contract()  # no config either: the defaults
    wide = {"config": {"env": {"camera": {"depth_range": 30, "fov_h_deg": 90.0}, "goal_distance": 100.0}}}
    assert policy_contract(wide) == features.Contract(depth_range=30.0, fov_h_deg=90.0, goal_distance=100.0)
    assert policy_contract({**wide, "contract": {"depth_range": 25.0}}).depth_range == 25.0  # the record first
    far = EnvConfig(camera=dataclasses.replace(depth.CameraConfig(), depth_range=30.0))
    with pytest.raises(ContractMismatchError) as err:
        check_contract("policy p", shipped, far.contract)
    assert not isinstance(err.value, GridMismatchError)
    assert str(err.value) == ("policy p was trained with env.camera.depth_range 20.0 but the environment has 30.0: its "
                              "features would mean something else; pass --set env.camera.depth_range=20.0, or a policy "
                              "trained for this env")
    moved = EnvConfig(goal_distance=100.0, camera=dataclasses.replace(depth.CameraConfig(), forward_offset=0.5, fov_v_deg=60.0))
    with pytest.raises(ContractMismatchError, match="env.camera.fov_v_deg 70.0, env.camera.forward_offset 0.2, "
                                                    "env.goal_distance 120.0 but the environment has 60.0, 0.5, 100.0"):
        policy.load("sac", None, moved.contract)
    for bad in ({"contract": {"depth_range": "far"}}, {"contract": {"goal_distance": float("nan")}},
                {"contract": {"grid_rows": 0}}, {"grid_cols": 2.5}):
        with pytest.raises(CheckpointError, match="a policy card records"):
            policy_contract(bad)


def test_a_recording_of_another_grid_is_refused(small_recording, tmp_path):
    from xuav_jax.explain import sources
    from xuav_jax.flight import recording

    rec = recording.read(small_recording)
    assert recording.layout(rec) == features.DEFAULT_LAYOUT
    with pytest.raises(recording.RecordingError, match="is of a 5x5 depth grid but the environment has 7x7"):
        sources.find("suburban", str(small_recording), layout=FeatureLayout(7, 7))
    three = tmp_path / "three.npz"
    np.savez(three, **{**rec, "obs": rec["obs"][..., -13:], "grid_rows": 3, "grid_cols": 3})
    assert recording.read(three)["obs"].shape[-1] == 13


@pytest.fixture(scope="module")
def env_3x7():
    """A non-square grid's env, its start tables cut down (they are not what is tested)."""
    from xuav_jax.sim.env import EnvConfig, make_env

    return make_env(tree.replace(EnvConfig(), {"camera.grid_rows": 3, "camera.grid_cols": 7, "heading_table": 16,
                                               "goal_table": 360, "starts.start_table": 16}))


def test_an_env_of_another_grid_resets_steps_and_faces_gymnasium(env_3x7):
    from xuav_jax.flight.baselines import straight_policy
    from xuav_jax.interop.gymnasium import UavNavEnv

    lay = env_3x7.layout
    assert (lay.rows, lay.cols, env_3x7.observation_size) == (3, 7, 25)
    gym = UavNavEnv(env_3x7)  # its jitted reset and step are the env's
    assert gym.observation_space.shape == (25,) and gym.observation_space.high[20] == 1.0
    obs, _ = gym.reset(seed=0)
    assert gym.observation_space.contains(obs) and obs[lay.distance] == pytest.approx(1.0)
    obs, *_ = gym.step(np.asarray(straight_policy(jnp.asarray(obs))))
    assert obs.shape == (25,) and np.isfinite(obs).all()


def test_the_explanations_and_the_noisy_cameras_images_split_into_the_grids_cells(env_3x7):
    """Seven columns and five culling strips: the explanation's image (27 x 252 pixels) and the
    camera's own (9 x 84, what depth noise perturbs) are exact per pixel (each pixel the minimum
    of sub-columns the strips divide), so each cell's minimum over its pixels is its feature."""
    from xuav_jax.explain.visual import Renderer

    renderer = Renderer(env_3x7, VisualConfig())
    grid, image = jax.jit(env_3x7.depth_features), jax.jit(env_3x7.camera.image)
    occupied = 0
    for xy, yaw in _poses(env_3x7, 2, 0):
        feats, _ = grid(jnp.asarray(xy, jnp.float32), jnp.float32(yaw))
        want = feature_depths(np.asarray(feats), 20.0)
        fine = renderer(xy, yaw)
        own = np.asarray(image(jnp.asarray(xy, jnp.float32), jnp.float32(yaw))[0])
        assert fine.shape == (27, 252) and own.shape == (9, 84)
        for img, (h, w) in ((fine, (9, 36)), (own, (3, 12))):
            got = img.reshape(3, h, 7, w).min(axis=(1, 3)).reshape(-1)
            np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))
            np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], atol=1e-3)
        occupied += int(np.isfinite(want).sum())
    assert occupied >= 4


@pytest.mark.parametrize("rows, cols", GRIDS, ids=IDS)
def test_a_depth_image_becomes_the_grids_features(rows, cols):
    """deploy.DepthGrid: a pinhole depth image -> one feature per cell of the camera's grid."""
    from xuav_jax.deploy import DepthGrid, Intrinsics

    grid = DepthGrid(Intrinsics.from_fov(640, 360), _camera(rows, cols))
    image = np.full((360, 640), np.inf, np.float32)
    image[-1, -1] = 8.0  # the bottom-right pixel: the last cell
    f = grid(image)
    assert f.shape == (rows * cols,)
    assert f[-1] == pytest.approx(0.6) and not f[:-1].any()
